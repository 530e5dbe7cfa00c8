"""Gradient-based NMPC reference: the PSO agents' problem solved by IPOPT through CasADi.

The problem is the one of :mod:`agents.mpc.problem` -- same horizon, cost terms, weights
(:class:`~agents.mpc.problem.MPCWeights`), limits and right-hand rule -- written as a smooth
nonlinear program in multiple-shooting form:

* decision variables per controlled robot: wheel speeds ``u_0..u_{N-1}`` and poses
  ``x_1..x_N``; each step is the exact unicycle arc of :mod:`robotenv.dynamics`
  (``sinc`` replaced by its Taylor polynomial near 0 so the derivatives exist everywhere);
* bounds ``|v_r|, |v_l| <= 0.7`` and the linear constraint ``|v_r - v_l| <= 5 b``
  (eqs. (15)-(16));
* the hard limits (obstacle contact radius plus ``obstacle_margin``; ``safety_distance``
  between robots) as elastic constraints ``d + s >= d_min`` with slacks ``s >= 0`` priced at
  ``MPCWeights.hard`` per metre: the exact-penalty twin of the PSO problem's ``hard * G``, and
  always feasible, so IPOPT never has to start from an infeasible point;
* the soft terms as in the PSO problem; ``sqrt`` of squared distances gets a tiny ``1e-9`` floor
  so the gradient exists at zero distance.

Smoothness notes: ``max(0, .)^2`` (obstacle and proximity zones) is C1, which IPOPT handles well;
the right-hand rule is only C0 where a robot crosses from ahead to beside, as in the PSO problem.

Built once per controller with CasADi's ``SX`` expression graph and ``nlpsol`` rather than the
``Opti`` stack: ``Opti`` builds the same NLP but hides the per-solve ``stats()`` (return status,
iteration count) behind ``to_function`` and evaluates an ``MX`` graph, which is slower for a
problem of this size. Warm-started from the previous solution shifted by one step.

Two variants: ``ipopt`` (decentralized, one NLP per robot, the other robots predicted from their
last broadcast plans exactly as in PSO-NMPC) and ``ipopt-central`` (one NLP over all robots
minimising the equal-weight sum, i.e. WS-MOMPC's problem solved by IPOPT).

CasADi is an optional dependency: ``pip install "robotenv[mpc-ref]"``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.base import Controller, StepResult, read_world
from agents.mpc import _kernels as K
from agents.mpc.controller import check_float, check_int, safe_actions
from agents.mpc.problem import (
    ARC_FOLLOW,
    SIDE_ROOM,
    MPCWeights,
    NMPCProblem,
    resolve_defaults,
)
from robotenv.dynamics import saturate
from robotenv.scenario import Scenario

__all__ = ["CentralIpoptNMPC", "IpoptNMPC"]


def _casadi():
    try:
        import casadi
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            'the ipopt agents need CasADi: pip install "robotenv[mpc-ref]" (or pip install casadi)'
        ) from exc
    return casadi


class _GroupNLP:
    """One NLP: the robots ``group`` choose their controls; the others follow fixed predictions.

    The cost is :func:`agents.mpc._kernels._eval_swarm` + ``_pair_costs`` term by term, with
    the elastic slacks in place of the hard violations ``G``.
    """

    def __init__(self, problem: NMPCProblem, group: tuple[int, ...], opts: dict[str, Any]):
        ca = _casadi()
        from agents.mpc import _kernels as K

        sc = problem.scenario
        rb = sc.robot
        w = problem.weights
        prm = problem.prm
        pair = problem.pair  # (n, n, 3): soft weight, right-hand range, side of i against j
        n, N, C = sc.n_robots, problem.horizon, len(group)
        dt, b = sc.dt, rb.wheel_base
        self.group, self.N, self.C, self.n = group, N, C, n
        u = [ca.SX.sym(f"u{c}", 2, N) for c in range(C)]
        x = [ca.SX.sym(f"x{c}", 3, N) for c in range(C)]
        # parameters: poses (3, n), references (4, N) per robot (position, direction of
        # motion), last wheels of the group (2, C), fixed predictions (2, N) per robot
        p_x0 = ca.SX.sym("x0", 3, n)
        p_ref = [ca.SX.sym(f"ref{j}", 4, N) for j in range(n)]
        p_up = ca.SX.sym("uprev", 2, C)
        p_fix = [ca.SX.sym(f"fix{j}", 2, N) for j in range(n)]
        # obstacle centres after steps 1..N (2, N) per obstacle: moving obstacles are predicted
        # by NMPCProblem.obstacles_at, as in the PSO problem
        obst = problem.obst
        p_obs = [ca.SX.sym(f"obs{m}", 2, N) for m in range(obst.shape[0])]
        # each robot's soft zone beyond the contact radius (N,) per obstacle: narrowed while its
        # leader leaves the obstacle (NMPCProblem.hug), else the constant margin + buffer
        p_zone = [ca.SX.sym(f"zone{m}", N, n) for m in range(obst.shape[0])]
        # the side each robot keeps against each other one (+1 right, -1 left), set every step
        # by NMPCProblem.update (NMPCProblem.sides)
        p_side = ca.SX.sym("side", n, n)
        params = ca.vertcat(
            ca.vec(p_x0), *[ca.vec(r) for r in p_ref], ca.vec(p_up), *[ca.vec(f) for f in p_fix],
            *[ca.vec(o) for o in p_obs], *[ca.vec(z) for z in p_zone], ca.vec(p_side),
        )
        self._problem = problem

        def sinc(h):
            return ca.if_else(ca.fabs(h) < 1e-3, 1 - h**2 / 6 + h**4 / 120, ca.sin(h) / h)

        def dist(dx, dy):
            return ca.sqrt(dx * dx + dy * dy + 1e-18)

        g, lbg, ubg, slacks = [], [], [], []

        slack_rows = []

        def elastic(expr, lower, name):
            # expr + s >= lower with s >= 0 priced at w.hard: the exact penalty of hard * G
            s = ca.SX.sym(name)
            slacks.append(s)
            slack_rows.append(sum(int(e.numel()) for e in g))
            g.append(expr + s)
            lbg.append(lower)
            ubg.append(ca.inf)
            return w.hard * s

        pos = []  # per c: (x_k, y_k, cos theta_k, sin theta_k) after step k
        for c, i in enumerate(group):
            prev = p_x0[:, i]
            pk = []
            for k in range(N):
                vr, vl = u[c][0, k], u[c][1, k]
                h = 0.5 * (vr - vl) / b * dt
                chord = 0.5 * (vr + vl) * dt * sinc(h)
                mid = prev[2] + h
                nxt = ca.vertcat(
                    prev[0] + chord * ca.cos(mid), prev[1] + chord * ca.sin(mid), prev[2] + 2 * h
                )
                g.append(x[c][:, k] - nxt)
                lbg += [0.0] * 3
                ubg += [0.0] * 3
                g.append(vr - vl)  # angular-rate limit (16), linear
                lbg.append(-rb.max_angular_rate * b)
                ubg.append(rb.max_angular_rate * b)
                prev = x[c][:, k]
                pk.append((prev[0], prev[1], ca.cos(prev[2]), ca.sin(prev[2])))
            pos.append(pk)

        h_obs = prm[K.P_H_OBS]
        d_prox, d_hard = float(prm[K.P_D_PROX]), float(prm[K.P_D_HARD])
        cost = 0
        for c, i in enumerate(group):
            up = p_up[:, c]
            ref = p_ref[i]
            w_head = w.heading
            if w.heading_gate > 0:  # as agents.mpc._kernels: the heading acts near the reference
                e2 = (p_x0[0, i] - ref[0, 0]) ** 2 + (p_x0[1, i] - ref[1, 0]) ** 2
                w_head = w.heading / (1 + e2 / w.heading_gate**2)
            for k in range(N):
                px, py, cc, ss = pos[c][k]
                ex, ey = px - ref[0, k], py - ref[1, k]
                cost += (w.terminal if k == N - 1 else w.tracking) * (ex * ex + ey * ey)
                rc, rs_ = ref[2, k], ref[3, k]
                if w.heading_lookahead > 0:  # line-of-sight heading, as agents.mpc._kernels
                    lat = ex * rs_ - ey * rc
                    inv = 1 / ca.sqrt(w.heading_lookahead**2 + lat * lat)
                    rc, rs_ = ((w.heading_lookahead * rc - lat * rs_) * inv,
                               (w.heading_lookahead * rs_ + lat * rc) * inv)
                cost += w_head * (1 - (cc * rc + ss * rs_))
                uk = u[c][:, k]
                cost += w.effort * ca.sumsqr(uk) + w.rate * ca.sumsqr(uk - up)
                up = uk
                for m in range(obst.shape[0]):
                    d = dist(px - p_obs[m][0, k], py - p_obs[m][1, k])
                    cost += w.obstacle * ca.fmax(0, obst[m, k, 2] + p_zone[m][k, i] - d) ** 2
                    cost += elastic(d, obst[m, k, 2] + h_obs, f"so{c}_{k}_{m}")
                for j in range(n):
                    if j == i:
                        continue
                    if j in group:
                        jx, jy = pos[group.index(j)][k][:2]
                    else:
                        jx, jy = p_fix[j][0, k], p_fix[j][1, k]
                    dx, dy = jx - px, jy - py
                    d = dist(dx, dy)
                    cost += elastic(d, d_hard, f"sr{c}_{k}_{j}")
                    soft, side_range = pair[i, j, :2]
                    if soft == 0:
                        continue
                    d_soft = d_prox
                    if w.pair_shrink > 0:  # as agents.mpc._kernels: references closer than d_prox
                        gap = dist(p_ref[j][0, k] - ref[0, k], p_ref[j][1, k] - ref[1, k])
                        d_soft = d_prox - w.pair_shrink * ca.fmin(ca.fmax(0, d_prox - gap),
                                                                   d_prox - d_hard)
                    prox = ca.fmax(0, d_soft - d) ** 2
                    side = 0
                    w_side = prm[K.P_W_SIDE]  # 0 under "lanes"
                    if w_side > 0:
                        # right-hand rule in the frame of the own reference direction
                        rc, rs_ = ref[2, k], ref[3, k]
                        onc = -(rc * p_ref[j][2, k] + rs_ * p_ref[j][3, k])
                        lon = rc * dx + rs_ * dy
                        lat = p_side[i, j] * (-rs_ * dx + rc * dy)
                        e = ca.fmax(0, (d_prox - lat) / d_prox)
                        fade = ca.fmax(0, 1 - d / side_range)
                        side = fade * ca.fmax(0, onc) * ca.fmax(0, lon) / d * e * e
                    cost += soft * ca.if_else(
                        d < side_range, w.proximity * prox + w.right_hand * side, 0
                    )

        wvec = ca.vertcat(*[ca.vec(uc) for uc in u], *[ca.vec(xc) for xc in x], *slacks)
        self.n_u, self.n_x, self.n_s = 2 * N * C, 3 * N * C, len(slacks)
        nlp = {"x": wvec, "p": params, "f": cost, "g": ca.vertcat(*g)}
        self._fg = ca.Function("fg", [wvec, params], [cost, nlp["g"]])
        self._slack_rows = np.array(slack_rows, dtype=np.int64)
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        vmax = rb.max_wheel_speed
        self.lbx = np.concatenate(
            [np.full(self.n_u, -vmax), np.full(self.n_x, -np.inf), np.zeros(self.n_s)]
        )
        self.ubx = np.concatenate(
            [np.full(self.n_u, vmax), np.full(self.n_x, np.inf), np.full(self.n_s, np.inf)]
        )
        self.lbg = np.array(lbg, float)
        self.ubg = np.array(ubg, float)

    def _pack(self, x0, ref, u_prev, fixed, plans, poses, obst=None):
        # CasADi's vec() stacks columns, so a (k, N) symbol matches a row-major (N, k) array
        grp = list(self.group)
        obst = self._problem.obst if obst is None else obst
        p = np.concatenate(
            [
                x0.ravel(),
                *[ref[j].ravel() for j in range(self.n)],
                u_prev[grp].ravel(),
                *[fixed[j].ravel() for j in range(self.n)],
                *[obst[m, :, :2].ravel() for m in range(obst.shape[0])],
                *[self._zone(obst, m).ravel() for m in range(obst.shape[0])],
                self._problem.pair[..., 2].T.ravel(),
            ]
        )
        w0 = np.concatenate(
            [
                *[plans[c].ravel() for c in range(self.C)],
                *[poses[c].ravel() for c in range(self.C)],
                np.zeros(self.n_s),
            ]
        )
        return w0, p

    def _zone(self, obst, m):
        """``(n, N)``: every robot's soft zone beyond obstacle ``m``'s contact radius [m]."""
        if obst.shape[2] > 3:
            return np.ascontiguousarray(obst[m, :, 3:].T)
        return np.full((self.n, obst.shape[1]), self._problem.prm[K.P_R_OBS])

    def cost(self, x0, ref, u_prev, fixed, plans, poses, obst=None) -> float:
        """NLP objective of plans ``(C, N, 2)`` with their poses, slacks at their optimum.

        ``obst (M, N, 3)``: the obstacles over the horizon (default the problem's current
        :attr:`~agents.mpc.problem.NMPCProblem.obst`).
        """
        w0, p = self._pack(x0, ref, u_prev, fixed, plans, poses, obst)
        g = np.asarray(self._fg(w0, p)[1]).ravel()
        s = np.maximum(self.lbg[self._slack_rows] - g[self._slack_rows], 0.0)
        w0[self.n_u + self.n_x :] = s
        return float(np.asarray(self._fg(w0, p)[0]).item())

    def solve(self, x0, ref, u_prev, fixed, plan_guess, pose_guess, obst=None):
        """Solve from the guesses; return plans ``(C, N, 2)``, poses, f, iterations, status."""
        w0, p = self._pack(x0, ref, u_prev, fixed, plan_guess, pose_guess, obst)
        sol = self.solver(x0=w0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        wv = np.asarray(sol["x"]).ravel()
        N, C = self.N, self.C
        plans = np.stack([wv[2 * N * c : 2 * N * (c + 1)].reshape(N, 2) for c in range(C)])
        off = self.n_u
        poses = np.stack(
            [wv[off + 3 * N * c : off + 3 * N * (c + 1)].reshape(N, 3) for c in range(C)]
        )
        return (
            plans,
            poses,
            float(sol["f"]),
            int(st.get("iter_count", 0)),
            st["return_status"],
            bool(st["success"]),
        )


class IpoptNMPC(Controller):
    """Decentralized NMPC solved by IPOPT (``agents.make("ipopt", ...)``).

    Communication model as in :class:`agents.mpc.pso_nmpc.PSONMPC`: robot ``i`` predicts robot
    ``j`` by rolling out ``j``'s plan broadcast at the previous step, shifted by one step, from
    ``j``'s observed pose (a constant-velocity guess before the first broadcast).

    Args:
        scenario: preset name, TOML path or Scenario.
        horizon: prediction horizon N [steps].
        weights: cost weights (default :class:`~agents.mpc.problem.MPCWeights`, the PSO agents').
        max_iter: IPOPT iteration limit per solve.
        max_cpu_time: IPOPT time limit per solve [s].
        tol: IPOPT convergence tolerance.
        coordination: ``"priority"``, ``"right-hand"`` or ``"lanes"`` (see
            :mod:`agents.mpc.problem`);
            default as the PSO agent of the same structure: ``"priority"`` like ``pso`` for
            ``ipopt``, ``"lanes"`` like ``ws`` for ``ipopt-central``.
        priority: one rank per robot with ``"priority"`` (default: the index).
        seed: unused (IPOPT is deterministic); accepted for a uniform interface.
    """

    name = "ipopt"
    _central = False
    _coordination = "priority"
    default_side_room = SIDE_ROOM
    """``MPCWeights.side_room`` [m] when the weights leave it ``None``: PSO-NMPC's."""
    default_arc_follow = ARC_FOLLOW
    """``MPCWeights.arc_follow`` [s] when the weights leave it ``None``: PSO-NMPC's (and
    WS-MOMPC's, the central twin's)."""

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        weights: MPCWeights | None = None,
        max_iter: int = 100,
        max_cpu_time: float = 0.1,
        tol: float = 1e-6,
        coordination: str | None = None,
        priority: Sequence[float] | None = None,
        seed: int | None = None,
    ):
        super().__init__(scenario)
        self.horizon = check_int("horizon", horizon, 1, 100)
        self.max_iter = check_int("max_iter", max_iter, 1, 100_000)
        self.max_cpu_time = check_float("max_cpu_time", max_cpu_time, 0.0, open_lo=True)
        self.tol = check_float("tol", tol, 0.0, 1.0, open_lo=True)
        if seed is not None:
            check_int("seed", seed, 0)
        weights = resolve_defaults(weights, side_room=self.default_side_room, head_on_lanes=0.0,
                                   arc_follow=self.default_arc_follow)
        n = self.scenario.n_robots
        groups = [tuple(range(n))] if self._central else [(i,) for i in range(n)]
        coordination = self._coordination if coordination is None else coordination
        self.problem = NMPCProblem(
            self.scenario,
            groups,
            horizon=self.horizon,
            weights=weights,
            coordination=coordination,
            priority=priority,
        )
        opts = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "ipopt.max_iter": self.max_iter,
            "ipopt.max_cpu_time": self.max_cpu_time,
            "ipopt.tol": self.tol,
            "error_on_fail": False,
        }
        self._nlps = [_GroupNLP(self.problem, g, opts) for g in groups]
        rb = self.scenario.robot
        self._limits = (rb.wheel_base, rb.max_wheel_speed, rb.max_angular_rate)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous plan (the warm start) and the detour arcs chosen."""
        super().reset(seed)
        self._plan: np.ndarray | None = None
        self.problem.forget()

    def act(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]] | None = None
    ) -> dict[str, np.ndarray]:
        """Solve the NLP(s) from the shifted previous solution; return every robot's wheels."""
        t0 = time.perf_counter()
        prob = self.problem
        prob.update(read_world(observations, infos, self.scenario, self.layout))
        prev = prob.hold() if self._plan is None else prob.shift(self._plan)
        prev_poses = prob.predict(prev)
        fixed = prev_poses[..., :2]
        if prob.n_ctrl == 1:  # decentralized: the passing sides one step ahead, as PSONMPC
            prob.set_sides(fixed[:, 0])
        plans = np.empty_like(prev)
        objs, iters, statuses = [], 0, []
        for nlp in self._nlps:
            grp = list(nlp.group)
            pl, _, f, it, status, ok = nlp.solve(
                prob.x0, prob.ref, prob.u_prev, fixed, prev[grp], prev_poses[grp]
            )
            iters += it
            objs.append(f)
            if not np.all(np.isfinite(pl)):
                pl = 0.5 * prev[grp]  # brake along the previous plan
                status = "fallback"
            elif not ok:
                status = f"best-iterate ({status})"
            else:
                status = "ok"
            statuses.append(status)
            plans[grp] = pl
        # IPOPT meets the bounds only to its tolerance: project exactly
        plans = saturate(plans, *self._limits).wheels
        self._plan = plans
        actions = safe_actions(plans[:, 0], *self._limits)
        plans = plans.copy()
        plans[:, 0] = actions
        worst = next((s for s in statuses if s != "ok"), "ok")
        self.last_result = StepResult(
            actions=actions.astype(np.float64),
            solve_time=time.perf_counter() - t0,
            plan=plans,
            predicted=prob.predict(plans),
            objectives=np.array(objs),
            iterations=iters,
            status=worst,
            extra={"statuses": statuses},
        )
        return self._actions_dict(actions)


class CentralIpoptNMPC(IpoptNMPC):
    """Centralized NMPC over all robots solved by IPOPT (``agents.make("ipopt-central", ...)``).

    Minimises the equal-weight sum of the robots' costs: WS-MOMPC's problem, solved by IPOPT.
    """

    name = "ipopt-central"
    _central = True
    _coordination = "lanes"
    default_side_room = 0.0  # WS-MOMPC's
