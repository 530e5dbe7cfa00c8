"""MOPSO-NMPC: one centralized NMPC, one objective per robot, Coello's MOPSO (paper, section 3).

The decision vector holds every robot's wheel plan; objective ``i`` is robot ``i``'s cost ``J_i``
(eq. (7)) and the hard limits (obstacle margin, safety distance) are constraint violations
handled by feasibility-first dominance. MOPSO returns a repository (an approximate Pareto front)
and a decision rule applies one plan per step.

Coordination (``coordination=``, :mod:`agents.mpc.problem`): ``"priority"`` (default) keeps the
proximity and right-hand terms in robot ``i``'s objective only against robots of higher rank
(by default from the situation, ``priority="error"``: the robot that has tracked worse so far
has right of way; ``priority=None``: the higher index), so that the front holds the solutions in
which the robot of right of way continues and the other yields; ``"right-hand"`` is the
symmetric rule. Unlike PSO-NMPC, the situation's ranks also swap between two robots that meet
head-on when the yielding robot is pinned, with no room to step aside (next to an obstacle's
zone, or a third robot close by) and a running error above ``head_on_swap_error`` (0.25 m). It
only falls further behind there, and one centralized solve re-plans both robots at once when the
order turns, so the other one steps aside instead. Elsewhere the order of a head-on pair holds:
a give-way detour in the open (``paper``'s crossing) reaches running errors of 0.2-0.4 m, and
swapping there made both robots back off.
Where the two leaders of a head-on pair themselves meet within the safety distance, next to a
third robot or an obstacle, both references move half a lane to their passing side
(``MPCWeights.head_on_lanes``, default :data:`~agents.mpc.problem.HEAD_ON_LANES`), so the robot
of right of way leaves half the room instead of the yielding robot doing the whole deviation
where it has no room for it.

Decision rules (``decision=``):

* ``"stable"`` (default). Under ``"right-hand"``: among the members whose normalised distance
  to the utopia point is within ``decision_tolerance`` of the best, the one closest to the
  previous plan (shifted by a step). Under ``"priority"``: the lexicographic optimum in the
  priority order over the repository's per-robot sub-plans. The robot of highest rank takes
  the best sub-plan for its objective among the members and the shifted previous plan; each
  robot of lower rank then takes, among the same candidates' sub-plans, the best response to
  the sub-plans already fixed (its objective depends on nothing else; equal ranks share a
  stable compromise). The applied plan is added to the returned front (it is not dominated by
  any member) and ``chosen`` points at it. This costs one more batched evaluation per rank.
* ``"compromise"``: the member closest to the utopia point (normalised objectives).
* ``"knee"``: the knee point of the front.
* ``"weighted"``: achievement scalarisation with ``objective_weights``.
* ``"sum"``: the member of least ``sum_i objective_weights[i] J_i`` (equal weights by
  default), on the raw objectives: the robots' costs are in the same units, so no
  normalisation is needed (the decision of the ``paper`` variant).

Only members (candidates) with the least constraint violation are eligible.

Why the prioritized rule composes sub-plans instead of picking a member. Away from encounters
the robots' objectives are independent, so the true front is a single point and the
repository's spread is optimizer noise: normalising it stretches differences of 1e-5 in cost
over [0, 1], and any pick among the members mixes a good sub-plan of one robot with a mediocre
one of the other. At the crossing the repository is full of members in which the robot of right
of way helps the other a little (its grid truncation even drops the member that keeps the
previous plan), and a member-wise lexicographic pick, with or without an indifference band, let
it drift off its path step by step (on ``paper``, seeds 0-1: speed ratio down to 0.0-0.5,
TV(omega) 96-101 rad/s against 68 for the composed decision at the same settings).

Smoothness, measured (``paper``, one lap, seeds 0-4, mean over seeds, as
``scripts/reproduce_paper.py`` reports it). Before this design (right-hand rule, member-wise
stable pick, mutation rate 0.5) MOPSO-NMPC had the lower mean abs(du) (0.0065 vs 0.0073 m/s)
but the higher TV(omega) (117 vs 83 rad/s) than PSO-NMPC. The sources: (1) Coello's mutation,
which in the first half of the iterations re-draws one coordinate of nearly every particle over
the whole box and scatters the warm-started swarm (without it the right-hand controller's TV
drops to 89 rad/s on seeds 0-1); (2) the member switching at the crossing, where the front is a
real trade-off; (3) the member-wise picks above. The stable rule's tolerance hardly matters (0.3
or 1.5 instead of 0.1: within 5 %). With the prioritized decision, the shorter right-hand range
of the yielding robot (``MPCWeights.yield_range``) and no mutation: TV(omega) 52.1 vs 54.4 rad/s
and mean abs(du) 0.0031 vs 0.0033 m/s against PSO-NMPC (also prioritized) -- smoother on both,
by 4 % and 7 %; settled RMSE 0.095 m (worst robot 0.107 m) against 0.105 (0.110) before.
Without mutation the exploration comes from the fifth of the swarm started uniformly over the
box (``warm_fraction``) and from the warm start itself; with Coello's rate 0.5 the prioritized
controller measured TV 55 rad/s and a worst settled RMSE of 0.113 m (seeds 0-1), so mutation is
off by default (``mutation_rate=0.5`` restores it).

Search effort grows with the robots. With 4-6 robots the swarm moves in 32-48 dimensions and
the plans are coupled through the hard safety distance (a robot that fell behind after giving
way can only catch up if the robots in its way move aside in the same candidate). There the
imprecision is the search's, not the cost's: 16 times the budget brings MOPSO-NMPC to
WS-MOMPC's tracking. A higher inertia than Coello's 0.4 keeps the particles travelling longer
before they gather round the leaders, which measured much better there (``v1:train``); with
two robots (16 dimensions) 0.4 tracks better (``paper``: 0.6 measured a settled RMSE of 0.093
against 0.088 m), so the inertia grows from there: ``0.4 + 0.05 (n - 2)`` for ``n`` robots, up
to 0.6. (More iterations per robot, and leaders chosen per robot from the repository -- each
robot's coordinates following the member best in its objective -- measured no better.)

Defaults: 40 particles x 40 iterations, the inertia above, c1 = c2 = 1.25, no mutation,
repository of 30, 30 grid divisions, on blocks of 2, 3, 5 and 10 steps; the fused loop keeps
this within the time budget.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.mpc import _kernels as K
from agents.mpc.controller import MPCController, check_choice, check_float, check_int
from agents.mpc.estimator import POSE_GAIN
from agents.mpc.problem import HEAD_ON_LANES, PAPER_WEIGHTS, MPCWeights
from agents.mpc.swarm import SwarmMOPSO
from agents.optim import pareto
from agents.optim.mopso import MOPSOOptions
from agents.optim.pso import BOUND_VELOCITY
from robotenv.scenario import Scenario, get_scenario

__all__ = ["DECISIONS", "HEAD_ON_SWAP_ERROR", "MOPSONMPC", "PaperMOPSONMPC"]

BOUND_VELOCITIES = tuple(BOUND_VELOCITY)

DECISIONS = ("stable", "compromise", "knee", "weighted", "sum")

HEAD_ON_SWAP_ERROR = 0.25
"""Running tracking error [m] (RMS over about the last second) above which a pinned robot
giving way in a head-on encounter may take right of way (:meth:`MOPSONMPC._head_on_free`).
PSO-NMPC's counterpart, ``STUCK_ERROR``, is a mean squared error [m^2]."""

class MOPSONMPC(MPCController):
    """Centralized multi-objective NMPC solved by MOPSO (``agents.make("mopso", ...)``).

    Args:
        scenario: preset name, TOML path or Scenario.
        horizon: prediction horizon N [steps]; the default 20 (2 s, in move blocks of 2, 3, 5
            and 10 steps) sees past an obstacle's edge or a robot in the way, where 1 s left
            robots waiting in dense encounters of the suite's ``train`` split.
        move_blocking: ``None`` (every step free), a block length, or block lengths summing to
            ``horizon``.
        n_particles: swarm size.
        iterations: MOPSO iterations per step.
        weights: cost weights (default :class:`~agents.mpc.problem.MPCWeights`; a
            ``side_room`` of ``None`` stays off: the pinned head-on swap, ``_head_on_free``,
            acts in the same encounters; a ``head_on_lanes`` of ``None`` becomes
            :data:`~agents.mpc.problem.HEAD_ON_LANES`: both robots of a head-on pair whose
            leaders meet within the safety distance at a crowded point shift to their
            passing side).
        decision: decision rule, one of :data:`DECISIONS`.
        decision_tolerance: score band of the ``"stable"`` compromise (normalised objectives).
        coordination: ``"priority"``, ``"lanes"``, ``"right-hand"`` or ``"symmetric"`` (see the
            module docstring).
        priority: one rank per robot, the higher has right of way; ``None``: the index;
            ``"error"`` (default): from the situation, the robot that has tracked worse so
            far has right of way (:meth:`~agents.mpc.controller.MPCController._situation_ranks`).
        objective_weights: weights of the ``"weighted"`` rule (default equal).
        repository_size: MOPSO repository limit.
        n_div: grid divisions per objective.
        inertia: MOPSO inertia weight (constant, as in Coello et al.); ``None``: Coello's 0.4
            for two robots, 0.05 more per further robot up to 0.6 (see the module docstring).
        c1: cognitive coefficient.
        c2: social coefficient.
        mutation_rate: Coello's mutation rate p_M (default 0: off, see the module docstring).
        bound_velocity: velocity of a coordinate clipped to the box: ``"clip"`` (kept),
            ``"absorb"`` (zeroed) or ``"reflect"`` (reversed, as in Coello et al.).
        warm_fraction: fraction of the swarm started at and around the shifted plan and
            standstill (the rest uniform over the box).
        warm_spread: std of that cloud as a fraction of the box width.
        backend: ``"fused"`` (compiled loop) or ``"generic"`` (``agents.optim.MOPSO`` object).
        seed: seed of the controller's random generator.
        pose_gain: under observation noise, each robot's own pose is estimated from its
            odometry and this fraction of the innovation per step
            (:class:`~agents.mpc.estimator.PoseEstimator`); None: the observed pose.
        head_on_swap_error: with ``priority="error"``, the running tracking error [m] above
            which a pinned robot giving way in a head-on encounter may take right of way
            (:meth:`_head_on_free`); ``None``: never.
    """

    name = "mopso"
    default_head_on_lanes = HEAD_ON_LANES

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 20,
        move_blocking: int | Sequence[int] | None = (2, 3, 5, 10),
        n_particles: int = 40,
        iterations: int = 40,
        weights: MPCWeights | None = None,
        coordination: str = "priority",
        priority: Sequence[float] | str | None = "error",
        decision: str = "stable",
        decision_tolerance: float = 0.1,
        objective_weights: Sequence[float] | None = None,
        repository_size: int = 30,
        n_div: int = 30,
        inertia: float | None = None,
        c1: float = 1.25,
        c2: float = 1.25,
        mutation_rate: float = 0.0,
        bound_velocity: str = "clip",
        warm_fraction: float = 0.8,
        warm_spread: float = 0.01,
        backend: str = "fused",
        seed: int | None = None,
        pose_gain: float | None = POSE_GAIN,
        head_on_swap_error: float | None = HEAD_ON_SWAP_ERROR,
    ):
        if inertia is None:
            extra = max(get_scenario(scenario).n_robots - 2, 0)  # robots beyond two
            inertia = (8 + min(extra, 4)) / 20  # 0.4, 0.45, ..., 0.6
        super().__init__(
            scenario, controlled="all", horizon=horizon, move_blocking=move_blocking,
            weights=weights, n_particles=n_particles, iterations=iterations, seed=seed,
            pose_gain=pose_gain, coordination=coordination, priority=priority,
        )
        n = self.scenario.n_robots
        self.head_on_swap_error = (None if head_on_swap_error is None
                                   else check_float("head_on_swap_error", head_on_swap_error, 0.0))
        if decision not in DECISIONS:
            raise ValueError(f"decision must be one of {DECISIONS}, got {decision!r}")
        self.decision = decision
        self.decision_tolerance = check_float("decision_tolerance", decision_tolerance, 0.0, 10.0)
        if objective_weights is None:
            self.objective_weights = np.full(n, 1.0 / n)
        else:
            vals = list(objective_weights) if isinstance(objective_weights, Sequence) else []
            if len(vals) != n:
                raise ValueError(
                    f"objective_weights must hold {n} numbers (one per robot), got "
                    f"{objective_weights!r}"
                )
            w = np.array([check_float(f"objective_weights[{i}]", v, 0.0)
                          for i, v in enumerate(vals)])
            if w.sum() <= 0:
                raise ValueError("objective_weights must not all be zero")
            self.objective_weights = w / w.sum()
        opts = MOPSOOptions(
            n_particles=self.n_particles,
            max_iter=self.iterations,
            repository_size=check_int("repository_size", repository_size, 1, 10_000),
            n_div=check_int("n_div", n_div, 1, 1000),
            w=check_float("inertia", inertia, 0.0, 2.0),
            c1=check_float("c1", c1, 0.0, 10.0),
            c2=check_float("c2", c2, 0.0, 10.0),
            p_mut=check_float("mutation_rate", mutation_rate, 0.0, 1.0),
            bound_velocity=check_choice("bound_velocity", bound_velocity, BOUND_VELOCITIES),
            warm_fraction=check_float("warm_fraction", warm_fraction, 0.0, 1.0),
            warm_spread=check_float("warm_spread", warm_spread, 0.0, 10.0, open_lo=True),
        )
        if n < 2:
            raise ValueError(
                f"mopso needs a scenario with >= 2 robots (one objective each), got {n}"
            )
        self.solver = SwarmMOPSO(self.problem, opts, backend=backend)

    def _solve(self, prev: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        prob = self.problem
        warm = prob.to_blocks(prev)
        seeds = np.stack([warm, np.zeros(prob.n_dims)])
        res = self.solver.solve(seeds, self._rng)
        F, X, G = res.F, res.X, res.G
        if self.decision == "stable" and self.coordination == "priority" and len(F) > 1:
            F, X, G, k = self._compose(F, X, G, warm)
        else:
            eligible = np.flatnonzero(G <= G.min())
            k = int(eligible[self._pick(F[eligible], X[eligible], warm)])
        plans = prob.expand(X[k])
        rec = {
            "objectives": F[k].copy(),
            "iterations": res.n_iter,
            "evaluations": res.n_evals,
            "front_F": F,
            "front_X": X,
            "chosen": k,
            "extra": {"violation": float(G[k]), "front_G": G},
        }
        if G[k] > 0:
            rec["status"] = "infeasible"
        return plans, rec

    def _compose(
        self, F: np.ndarray, X: np.ndarray, G: np.ndarray, warm: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The ``"stable"`` decision under prioritized coordination (see the module docstring).

        Candidates are the repository members and the shifted previous plan. Robots are taken
        by decreasing rank: the robots of a rank try the sub-plans of every candidate, with the
        sub-plans already fixed for the robots of higher rank (and the candidate's own for the
        lower ones, which their objectives do not depend on); among the least violating, a
        robot alone on its rank takes the best objective, a group of equal rank the stable
        compromise of its objectives. Returns ``F, X, G`` of the front with the applied plan
        as a member (members it dominates are dropped) and the applied plan's index.
        """
        prob = self.problem
        C = prob.n_ctrl
        Fw, Gw = prob.evaluate(warm[None, None])
        Fa, Ga = np.vstack([F, Fw[0]]), np.append(G, Gw[0].sum())
        parts = np.vstack([X, warm]).reshape(len(Fa), C, -1)
        prev = warm.reshape(C, -1)
        ranks = np.asarray(self.priority, dtype=np.float64)
        fixed = np.zeros(C, dtype=bool)
        cand, cF, cG, chosen, k = parts, Fa, Ga, parts[-1], len(Fa) - 1
        for level in np.unique(ranks)[::-1]:
            group = np.flatnonzero(ranks == level)
            if fixed.any():
                cand = parts.copy()
                cand[:, fixed] = chosen[fixed]
                Fe, Ge = prob.evaluate(cand.reshape(1, len(cand), -1))
                cF, cG = Fe[0], Ge[0].sum(axis=1)
            ok = np.flatnonzero(cG <= cG.min())
            if len(group) == 1:
                k = int(ok[np.argmin(cF[ok, group[0]])])
            else:
                score = np.linalg.norm(pareto.normalize(cF[np.ix_(ok, group)]), axis=1)
                ok = ok[score <= score.min() + self.decision_tolerance]
                dist = np.sum((cand[ok][:, group] - prev[group]) ** 2, axis=(1, 2))
                k = int(ok[np.argmin(dist)])
            chosen = cand[k]
            fixed[group] = True
        x, f, g = chosen.reshape(-1), cF[k], cG[k]
        same = np.flatnonzero(np.all(X == x, axis=1))
        if len(same):
            return F, X, G, int(same[0])
        keep = ~np.asarray(pareto.dominates(f, F, g, G), dtype=bool)
        return (np.vstack([F[keep], f]), np.vstack([X[keep], x]), np.append(G[keep], g),
                int(keep.sum()))

    def _pick(self, F: np.ndarray, X: np.ndarray, warm: np.ndarray) -> int:
        if len(F) == 1:
            return 0
        if self.decision == "stable":
            return pareto.stable_compromise(F, X, warm, tolerance=self.decision_tolerance)
        if self.decision == "compromise":
            return pareto.compromise(F)
        if self.decision == "knee":
            return pareto.knee(F)
        if self.decision == "sum":
            return int(np.argmin(F @ self.objective_weights))
        return pareto.weighted(F, self.objective_weights)

    def _head_on_free(self, world, gap: np.ndarray) -> np.ndarray:
        """``[a, b]``: ``b`` is pinned and behind, so it may take right of way from ``a``.

        Pinned: within ``d = safety_distance + proximity_buffer`` of an obstacle's soft zone,
        or a third robot (not ``a``) within ``2 d``; behind: running error above
        :attr:`head_on_swap_error` (see the module docstring).
        """
        n = self.scenario.n_robots
        if self.head_on_swap_error is None:
            return np.zeros((n, n), dtype=bool)
        prob, w = self.problem, self.weights
        room = self.scenario.safety_distance + w.proximity_buffer
        crowd = gap < 2 * room  # a third robot this close takes the room
        np.fill_diagonal(crowd, False)
        by = crowd.sum(axis=1)[None, :] - crowd.T  # [a, b]: such robots other than a
        blocked = by > 0
        if len(prob.obst):
            o = prob.obst[:, 0]  # (M, 3): centres after one step, contact radii
            air = (np.linalg.norm(world.pose[:, None, :2] - o[None, :, :2], axis=-1)
                   - o[None, :, 2] - prob.prm[K.P_R_OBS])  # to each soft zone
            blocked |= (air.min(axis=1) < room)[None, :]
        return blocked & (self._ema > self.head_on_swap_error ** 2)[None, :]


class PaperMOPSONMPC(MOPSONMPC):
    """MOPSO-NMPC as the paper states it (``agents.make("mopso:paper", ...)``).

    The same arguments as :class:`MOPSONMPC` with the paper's defaults (``docs/variants.md``):
    the cost :data:`~agents.mpc.problem.PAPER_WEIGHTS`, the full control sequence, symmetric
    avoidance, MOPSO as Coello et al. (2004) (:meth:`agents.optim.MOPSOOptions.paper`: inertia
    0.4, ``c1 = c2 = 1``, mutation rate 0.5, velocities reflected at the bounds) and the applied
    plan the repository member of least equal-weight sum of the robots' costs
    (``decision="sum"``). ``weights=None`` means :data:`~agents.mpc.problem.PAPER_WEIGHTS`;
    every option passed explicitly replaces the paper's value.
    """

    name = "mopso:paper"
    variant = "paper"
    default_head_on_lanes = 0.0

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        move_blocking: int | Sequence[int] | None = None,
        n_particles: int = 40,
        iterations: int = 40,
        weights: MPCWeights | None = None,
        coordination: str = "symmetric",
        priority: Sequence[float] | None = None,
        decision: str = "sum",
        decision_tolerance: float = 0.1,
        objective_weights: Sequence[float] | None = None,
        repository_size: int = 30,
        n_div: int = 30,
        inertia: float = 0.4,
        c1: float = 1.0,
        c2: float = 1.0,
        mutation_rate: float = 0.5,
        bound_velocity: str = "reflect",
        warm_fraction: float = 0.8,
        warm_spread: float = 0.01,
        backend: str = "fused",
        seed: int | None = None,
        pose_gain: float | None = None,
    ):
        super().__init__(
            scenario, horizon=horizon, move_blocking=move_blocking, n_particles=n_particles,
            iterations=iterations, weights=PAPER_WEIGHTS if weights is None else weights,
            coordination=coordination, priority=priority, decision=decision,
            decision_tolerance=decision_tolerance, objective_weights=objective_weights,
            repository_size=repository_size, n_div=n_div, inertia=inertia, c1=c1, c2=c2,
            mutation_rate=mutation_rate, bound_velocity=bound_velocity,
            warm_fraction=warm_fraction, warm_spread=warm_spread, backend=backend, seed=seed,
            pose_gain=pose_gain,
        )
