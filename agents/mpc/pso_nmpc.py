"""PSO-NMPC: one NMPC problem and one PSO per robot, decentralized (paper, section 2).

Communication model: at every step each robot broadcasts its chosen wheel plan over the horizon
(N pairs of wheel speeds). At the next step robot ``i`` observes every other robot's current pose
(from the env's observations) and predicts robot ``j`` by rolling out ``j``'s last broadcast plan
shifted by one step (the last step held) from that pose. Before the first broadcast, ``j`` is
assumed to keep its observed velocity. Nothing else is exchanged: there is no negotiation, and
each robot's problem treats the others' predictions as fixed. The right-hand rule of
:mod:`agents.mpc.problem` lets the robots pass each other head-on without deadlock.

All robots' problems are solved in one batched call (they are independent given the
broadcasts), by the fused compiled PSO of :func:`agents.mpc._kernels.pso_solve` (default) or by
the generic :class:`agents.optim.pso` driving :meth:`NMPCProblem.evaluate`
(``backend="generic"``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.mpc.controller import MPCController
from agents.mpc.problem import MPCWeights
from agents.mpc.swarm import SwarmOptions, solve_pso
from robotenv.scenario import Scenario

__all__ = ["PSONMPC"]


class PSONMPC(MPCController):
    """Decentralized PSO-NMPC (``agents.make("pso", ...)``).

    Args:
        scenario: preset name, TOML path or Scenario.
        horizon: prediction horizon N [steps].
        move_blocking: ``None``, block length or block lengths (see ``make_blocks``).
        n_particles: swarm size per robot.
        iterations: PSO iterations per step.
        weights: cost weights (default :class:`~agents.mpc.problem.MPCWeights`).
        inertia: PSO inertia, linearly from ``inertia[0]`` to ``inertia[1]`` over the iterations.
        c1: cognitive coefficient.
        c2: social coefficient.
        velocity_clamp: PSO velocity limit as a fraction of the box width.
        warm_spread: std of the swarm around the shifted plan, fraction of the wheel limit.
        uniform_fraction: fraction of the swarm drawn uniformly over the box each step.
        backend: ``"fused"`` (compiled PSO + problem) or ``"generic"`` (agents.optim.pso).
        seed: seed of the controller's random generator.
    """

    name = "pso"

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        move_blocking: int | Sequence[int] | None = (1, 1, 2, 3, 3),
        n_particles: int = 16,
        iterations: int = 10,
        weights: MPCWeights | None = None,
        inertia: tuple[float, float] = (0.7, 0.4),
        c1: float = 1.5,
        c2: float = 1.5,
        velocity_clamp: float = 0.25,
        warm_spread: float = 0.15,
        uniform_fraction: float = 0.1,
        backend: str = "fused",
        seed: int | None = None,
    ):
        self.swarm = SwarmOptions(
            inertia=inertia, c1=c1, c2=c2, velocity_clamp=velocity_clamp,
            warm_spread=warm_spread, uniform_fraction=uniform_fraction, backend=backend,
        )
        super().__init__(
            scenario, controlled="each", horizon=horizon, move_blocking=move_blocking,
            weights=weights, n_particles=n_particles, iterations=iterations, seed=seed,
        )
        self._objw = np.ones((self.scenario.n_robots, 1))

    def _solve(self, prev: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        prob = self.problem
        # the broadcasts: every robot's shifted plan rolled out from its observed pose
        prob.fixed = prob.predict(prev)[..., :2]
        sol = solve_pso(
            prob, prob.to_blocks(prev[:, None]), self._objw, n_particles=self.n_particles,
            iterations=self.iterations, options=self.swarm, seed=self._next_seed(),
        )
        plans = prob.expand(sol.X)[:, 0]
        rec = {
            "objectives": sol.F[:, 0].copy(),
            "iterations": sol.iterations * prob.n_batch,
            "evaluations": sol.evaluations,
            "extra": {"violation": sol.G[:, 0].copy()},
        }
        if np.any(sol.G > 0):
            rec["status"] = "infeasible"
        return plans, rec
