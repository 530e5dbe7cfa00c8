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
from typing import Any

import numpy as np

from agents.base import Controller, StepResult, read_world
from agents.mpc.controller import check_float, check_int, safe_actions
from agents.mpc.problem import MPCWeights, NMPCProblem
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
    """One NLP: the robots ``group`` choose their controls; the others follow fixed predictions."""

    def __init__(self, problem: NMPCProblem, group: tuple[int, ...], opts: dict[str, Any]):
        ca = _casadi()
        sc = problem.scenario
        rb = sc.robot
        w = problem.weights
        prm = problem.prm
        from agents.mpc import _kernels as K

        n, N, C = sc.n_robots, problem.horizon, len(group)
        dt, b = sc.dt, rb.wheel_base
        self.group, self.N, self.C = group, N, C
        u = [ca.SX.sym(f"u{c}", 2, N) for c in range(C)]
        x = [ca.SX.sym(f"x{c}", 3, N) for c in range(C)]
        # parameters: x0 (n*3), ref of the group (C*N*2), u_prev of the group (C*2), fixed (n*N*2)
        p_x0 = ca.SX.sym("x0", 3, n)
        p_ref = [ca.SX.sym(f"ref{c}", 2, N) for c in range(C)]
        p_up = ca.SX.sym("uprev", 2, C)
        p_fix = [ca.SX.sym(f"fix{j}", 2, N) for j in range(n)]
        params = ca.vertcat(
            ca.vec(p_x0), *[ca.vec(r) for r in p_ref], ca.vec(p_up), *[ca.vec(f) for f in p_fix]
        )

        def sinc(h):
            return ca.if_else(
                ca.fabs(h) < 1e-3, 1 - h**2 / 6 + h**4 / 120, ca.sin(h) / (h + 1e-300)
            )

        g, lbg, ubg = [], [], []
        slacks = []
        cost = 0
        pos = []  # per c: list of (x_k, y_k, cos, sin) after step k
        for c, i in enumerate(group):
            prev = p_x0[:, i]
            pk = []
            for k in range(N):
                vr, vl = u[c][0, k], u[c][1, k]
                v = 0.5 * (vr + vl)
                h = 0.5 * (vr - vl) / b * dt
                chord = v * dt * sinc(h)
                mid = prev[2] + h
                nxt = ca.vertcat(
                    prev[0] + chord * ca.cos(mid), prev[1] + chord * ca.sin(mid), prev[2] + 2 * h
                )
                g.append(x[c][:, k] - nxt)
                lbg += [0.0] * 3
                ubg += [0.0] * 3
                # angular-rate limit (16) as a linear constraint
                g.append(vr - vl)
                lbg.append(-rb.max_angular_rate * b)
                ubg.append(rb.max_angular_rate * b)
                prev = x[c][:, k]
                pk.append((prev[0], prev[1], ca.cos(prev[2]), ca.sin(prev[2])))
            pos.append(pk)

        obst = problem.obst
        r_obs, h_obs = prm[K.P_R_OBS], prm[K.P_H_OBS]
        d_prox, d_hard = prm[K.P_D_PROX], prm[K.P_D_HARD]
        side_range = prm[K.P_SIDE_RANGE]

        def dist(dx, dy):
            return ca.sqrt(dx * dx + dy * dy + 1e-18)

        for c, i in enumerate(group):
            up = p_up[:, c]
            for k in range(N):
                px, py, cc, ss = pos[c][k]
                ex, ey = px - p_ref[c][0, k], py - p_ref[c][1, k]
                cost += (w.terminal if k == N - 1 else w.tracking) * (ex * ex + ey * ey)
                uk = u[c][:, k]
                cost += w.effort * ca.sumsqr(uk) + w.rate * ca.sumsqr(uk - up)
                up = uk
                for m in range(obst.shape[0]):
                    d = dist(px - obst[m, 0], py - obst[m, 1])
                    cost += w.obstacle * ca.fmax(0, obst[m, 2] + r_obs - d) ** 2
                    s = ca.SX.sym(f"so{c}_{k}_{m}")
                    slacks.append(s)
                    g.append(d + s)
                    lbg.append(obst[m, 2] + h_obs)
                    ubg.append(ca.inf)
                    cost += w.hard * s
                for j in range(n):
                    if j == i:
                        continue
                    if j in group:
                        cj = group.index(j)
                        jx, jy = pos[cj][k][0], pos[cj][k][1]
                    else:
                        jx, jy = p_fix[j][0, k], p_fix[j][1, k]
                    dx, dy = jx - px, jy - py
                    d = dist(dx, dy)
                    cost += w.proximity * ca.fmax(0, d_prox - d) ** 2
                    s = ca.SX.sym(f"sr{c}_{k}_{j}")
                    slacks.append(s)
                    g.append(d + s)
                    lbg.append(d_hard)
                    ubg.append(ca.inf)
                    cost += w.hard * s
                    if w.right_hand > 0:
                        lon = cc * dx + ss * dy
                        lat = -ss * dx + cc * dy
                        fade = ca.fmax(0, 1 - d / side_range)
                        cost += w.right_hand * fade * ca.fmax(0, lon) / d * (0.5 - 0.5 * lat / d)

        wvec = ca.vertcat(*[ca.vec(uc) for uc in u], *[ca.vec(xc) for xc in x], *slacks)
        self.n_u = 2 * N * C
        self.n_x = 3 * N * C
        self.n_s = len(slacks)
        nlp = {"x": wvec, "p": params, "f": cost, "g": ca.vertcat(*g)}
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
        self.n = n

    def solve(self, x0, ref, u_prev, fixed, plan_guess, pose_guess):
        """Solve from the guesses; return plans ``(C, N, 2)``, poses, f, iterations, status."""
        grp = list(self.group)
        # CasADi's vec() stacks columns, so a (k, N) symbol matches a row-major (N, k) array
        p = np.concatenate(
            [
                x0.ravel(),
                *[ref[i].ravel() for i in grp],
                u_prev[grp].ravel(),
                *[fixed[j].ravel() for j in range(self.n)],
            ]
        )
        w0 = np.concatenate(
            [
                *[plan_guess[c].ravel() for c in range(self.C)],
                *[pose_guess[c].ravel() for c in range(self.C)],
                np.zeros(self.n_s),
            ]
        )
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
        seed: unused (IPOPT is deterministic); accepted for a uniform interface.
    """

    name = "ipopt"
    _central = False

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        weights: MPCWeights | None = None,
        max_iter: int = 100,
        max_cpu_time: float = 0.1,
        tol: float = 1e-6,
        seed: int | None = None,
    ):
        super().__init__(scenario)
        self.horizon = check_int("horizon", horizon, 1, 100)
        self.max_iter = check_int("max_iter", max_iter, 1, 100_000)
        self.max_cpu_time = check_float("max_cpu_time", max_cpu_time, 0.0, open_lo=True)
        self.tol = check_float("tol", tol, 0.0, 1.0, open_lo=True)
        if seed is not None:
            check_int("seed", seed, 0)
        if weights is not None and not isinstance(weights, MPCWeights):
            raise ValueError(
                f"weights must be an agents.mpc.MPCWeights, got {type(weights).__name__}"
            )
        n = self.scenario.n_robots
        groups = [tuple(range(n))] if self._central else [(i,) for i in range(n)]
        self.problem = NMPCProblem(self.scenario, groups, horizon=self.horizon, weights=weights)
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
        """Forget the previous plan (the warm start)."""
        super().reset(seed)
        self._plan: np.ndarray | None = None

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
        plans = np.empty_like(prev)
        objs, iters, statuses = [], 0, []
        for nlp in self._nlps:
            grp = list(nlp.group)
            pl, _, f, it, status, ok = nlp.solve(
                prob.x0, prob.ref[..., :2], prob.u_prev, fixed, prev[grp], prev_poses[grp]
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
