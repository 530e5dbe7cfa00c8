"""WS-MOMPC: one centralized NMPC over all robots, weighted sum of their costs, PSO (eq. (10)).

The decision vector holds every robot's wheel plan; each candidate is rolled out for all robots
together, so the proximity terms see the candidate's own joint motion (no broadcast or
prediction of the others is needed). The scalar objective is ``sum_i w_i (J_i + hard G_i)``
with equal weights ``w_i = 1 / n`` by default, as in the paper. The coordination defaults to the
symmetric ``"lanes"`` of :mod:`agents.mpc.problem`: every robot's cost holds its proximity to
every other, and while an oncoming leader approaches each robot's reference moves half a lane to
the right, so at the head-on crossing both robots deviate, as the paper reports for WS-MOMPC.
(The penalty form, ``"right-hand"``, made both robots wait about 1 m apart for 10 s at the slow
``paper`` crossing -- a barrier at the edge of the rule's range in the joint cost -- measured
with :func:`robotenv.metrics.crossing_behaviour`; ``"lanes"`` passes with standstills of at most
1.6 s on seeds 0-1, both robots 0.16-0.19 m off their paths.)

Defaults: 48 particles x 36 iterations on blocks of 2, 3 and 5 steps, with the PSO settings of
:mod:`agents.mpc.pso_nmpc`. (Finer blocks, 1-1-2-3-3, tracked 4 % better on ``paper`` but
hesitated up to 3.9 s at the crossing on one seed, beyond the 3 s allowed.)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.mpc.controller import MPCController, check_float, pso_options
from agents.mpc.estimator import POSE_GAIN
from agents.mpc.problem import ARC_FOLLOW, PAPER_WEIGHTS, MPCWeights
from agents.mpc.swarm import SwarmPSO
from robotenv.scenario import Scenario

__all__ = ["PaperWSMOMPC", "WSMOMPC"]


class WSMOMPC(MPCController):
    """Centralized weighted-sum MOMPC solved by PSO (``agents.make("ws", ...)``).

    Args:
        scenario: preset name, TOML path or Scenario.
        horizon: prediction horizon N [steps].
        move_blocking: ``None`` (every step free), a block length, or block lengths summing to
            ``horizon``.
        n_particles: swarm size.
        iterations: PSO iterations per step.
        weights: cost weights (default :class:`~agents.mpc.problem.MPCWeights`).
        coordination: ``"lanes"`` (symmetric, the paper's WS-MOMPC: both robots deviate),
            ``"right-hand"``, ``"symmetric"`` or ``"priority"``; see :mod:`agents.mpc.problem`.
        priority: one rank per robot with ``"priority"`` (default: the index).
        objective_weights: ``w_i`` of the robots' costs, non-negative, normalised to sum 1
            (default equal).
        inertia: PSO inertia, a constant or ``(start, end)`` decreasing linearly.
        c1: cognitive coefficient.
        c2: social coefficient.
        velocity_clamp: PSO velocity limit as a fraction of the box width.
        warm_fraction: fraction of the swarm started at and around the shifted plan and
            standstill (the rest uniform over the box).
        warm_spread: std of that cloud as a fraction of the box width.
        backend: ``"fused"`` (compiled loop) or ``"generic"`` (``agents.optim.PSO`` object).
        seed: seed of the controller's random generator.
        pose_gain: under observation noise, each robot's own pose is estimated from its
            odometry and this fraction of the innovation per step
            (:class:`~agents.mpc.estimator.PoseEstimator`); None: the observed pose.
    """

    name = "ws"
    default_arc_follow = ARC_FOLLOW

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        move_blocking: int | Sequence[int] | None = (2, 3, 5),
        n_particles: int = 48,
        iterations: int = 36,
        weights: MPCWeights | None = None,
        coordination: str = "lanes",
        priority: Sequence[float] | None = None,
        objective_weights: Sequence[float] | None = None,
        inertia: float | tuple[float, float] = 0.5,
        c1: float = 1.5,
        c2: float = 1.5,
        velocity_clamp: float = 0.1,
        warm_fraction: float = 0.8,
        warm_spread: float = 0.01,
        backend: str = "fused",
        seed: int | None = None,
        pose_gain: float | None = POSE_GAIN,
    ):
        super().__init__(
            scenario, controlled="all", horizon=horizon, move_blocking=move_blocking,
            weights=weights, n_particles=n_particles, iterations=iterations, seed=seed,
            pose_gain=pose_gain,
            coordination=coordination, priority=priority,
        )
        n = self.scenario.n_robots
        if objective_weights is None:
            w = np.full(n, 1.0 / n)
        else:
            try:
                vals = list(objective_weights)
            except TypeError:
                vals = []
            if len(vals) != n:
                raise ValueError(
                    f"objective_weights must hold {n} numbers (one per robot), got "
                    f"{objective_weights!r}"
                )
            w = np.array([check_float(f"objective_weights[{i}]", v, 0.0) for i, v in
                          enumerate(vals)])
            if w.sum() <= 0:
                raise ValueError("objective_weights must not all be zero")
            w = w / w.sum()
        self.objective_weights = w
        self._objw = w[None, :]
        opts = pso_options(
            n_particles=self.n_particles, iterations=self.iterations, inertia=inertia, c1=c1,
            c2=c2, velocity_clamp=velocity_clamp, warm_fraction=warm_fraction,
            warm_spread=warm_spread,
        )
        self.solver = SwarmPSO(self.problem, opts, backend=backend)

    def _solve(self, prev: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        prob = self.problem
        seeds = np.stack([prob.to_blocks(prev), np.zeros(prob.n_dims)])[None]
        sol = self.solver.solve(seeds, self._objw, self._rng)
        plans = prob.expand(sol.X[0])
        rec = {
            "objectives": sol.F[0].copy(),
            "iterations": sol.iterations,
            "evaluations": sol.evaluations,
            "extra": {"violation": sol.G[0].copy(), "weighted_sum": float(sol.f[0])},
        }
        if np.any(sol.G > 0):
            rec["status"] = "infeasible"
        return plans, rec


class PaperWSMOMPC(WSMOMPC):
    """WS-MOMPC as the paper states it (``agents.make("ws:paper", ...)``).

    The same arguments as :class:`WSMOMPC` with the paper's defaults (``docs/variants.md``):
    equal weights (eq. (10)), the cost :data:`~agents.mpc.problem.PAPER_WEIGHTS`, the full
    control sequence, symmetric avoidance and the PSO update rule of :class:`PaperPSONMPC
    <agents.mpc.pso_nmpc.PaperPSONMPC>`. ``weights=None`` means
    :data:`~agents.mpc.problem.PAPER_WEIGHTS`; every option passed explicitly replaces the
    paper's value.
    """

    name = "ws:paper"
    variant = "paper"
    default_arc_follow = 0.0

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        move_blocking: int | Sequence[int] | None = None,
        n_particles: int = 48,
        iterations: int = 36,
        weights: MPCWeights | None = None,
        coordination: str = "symmetric",
        priority: Sequence[float] | None = None,
        objective_weights: Sequence[float] | None = None,
        inertia: float | tuple[float, float] = 0.4,
        c1: float = 1.0,
        c2: float = 1.0,
        velocity_clamp: float = 1.0,
        warm_fraction: float = 0.8,
        warm_spread: float = 0.01,
        backend: str = "fused",
        seed: int | None = None,
        pose_gain: float | None = None,
    ):
        super().__init__(
            scenario, horizon=horizon, move_blocking=move_blocking, n_particles=n_particles,
            iterations=iterations, weights=PAPER_WEIGHTS if weights is None else weights,
            coordination=coordination, priority=priority, objective_weights=objective_weights,
            inertia=inertia, c1=c1, c2=c2, velocity_clamp=velocity_clamp,
            warm_fraction=warm_fraction, warm_spread=warm_spread, backend=backend, seed=seed,
            pose_gain=pose_gain,
        )
