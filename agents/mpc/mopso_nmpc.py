"""MOPSO-NMPC: one centralized NMPC, one objective per robot, Coello's MOPSO (paper, section 3).

The decision vector holds every robot's wheel plan; objective ``i`` is robot ``i``'s cost ``J_i``
(eq. (7)) and the hard limits (obstacle margin, safety distance) are constraint violations
handled by feasibility-first dominance. MOPSO returns a repository (an approximate Pareto front)
and a decision rule applies one member per step.

Decision rules (``decision=``):

* ``"stable"`` (default): among the members whose normalised distance to the utopia point is
  within ``decision_tolerance`` of the best, the one closest to the previous plan (shifted by a
  step). A plain compromise pick jumps between members of similar quality from step to step
  and makes the wheel speeds rough; the stable pick keeps to one branch of the front unless
  another is clearly better.
* ``"compromise"``: the member closest to the utopia point (normalised objectives).
* ``"knee"``: the knee point of the front.
* ``"weighted"``: achievement scalarisation with ``objective_weights``.

Only members with the least constraint violation of the repository are eligible.

Defaults: 40 particles x 40 iterations (Coello's inertia 0.4, c1 = c2 = 1.25, mutation rate 0.5,
repository of 30, 30 grid divisions) on blocks of 2, 3 and 5 steps; the fused loop keeps this
within the time budget (1.1 ms per env step).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.mpc.controller import MPCController, check_float, check_int
from agents.mpc.problem import MPCWeights
from agents.mpc.swarm import SwarmMOPSO
from agents.optim import pareto
from agents.optim.mopso import MOPSOOptions
from robotenv.scenario import Scenario

__all__ = ["DECISIONS", "MOPSONMPC"]

DECISIONS = ("stable", "compromise", "knee", "weighted")


class MOPSONMPC(MPCController):
    """Centralized multi-objective NMPC solved by MOPSO (``agents.make("mopso", ...)``).

    Args:
        scenario: preset name, TOML path or Scenario.
        horizon: prediction horizon N [steps].
        move_blocking: ``None`` (every step free), a block length, or block lengths summing to
            ``horizon``.
        n_particles: swarm size.
        iterations: MOPSO iterations per step.
        weights: cost weights (default :class:`~agents.mpc.problem.MPCWeights`).
        decision: decision rule, one of :data:`DECISIONS`.
        decision_tolerance: score band of the ``"stable"`` rule (normalised objectives).
        objective_weights: weights of the ``"weighted"`` rule (default equal).
        repository_size: MOPSO repository limit.
        n_div: grid divisions per objective.
        inertia: MOPSO inertia weight (constant, as in Coello et al.).
        c1: cognitive coefficient.
        c2: social coefficient.
        mutation_rate: Coello's mutation rate p_M.
        warm_fraction: fraction of the swarm started at and around the shifted plan and
            standstill (the rest uniform over the box).
        warm_spread: std of that cloud as a fraction of the box width.
        backend: ``"fused"`` (compiled loop) or ``"generic"`` (``agents.optim.MOPSO`` object).
        seed: seed of the controller's random generator.
    """

    name = "mopso"

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        move_blocking: int | Sequence[int] | None = (2, 3, 5),
        n_particles: int = 40,
        iterations: int = 40,
        weights: MPCWeights | None = None,
        coordination: str = "right-hand",
        priority: Sequence[float] | None = None,
        decision: str = "stable",
        decision_tolerance: float = 0.1,
        objective_weights: Sequence[float] | None = None,
        repository_size: int = 30,
        n_div: int = 30,
        inertia: float = 0.4,
        c1: float = 1.25,
        c2: float = 1.25,
        mutation_rate: float = 0.5,
        warm_fraction: float = 0.8,
        warm_spread: float = 0.01,
        backend: str = "fused",
        seed: int | None = None,
    ):
        super().__init__(
            scenario, controlled="all", horizon=horizon, move_blocking=move_blocking,
            weights=weights, n_particles=n_particles, iterations=iterations, seed=seed,
            coordination=coordination, priority=priority,
        )
        n = self.scenario.n_robots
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
        G = res.G
        eligible = np.flatnonzero(G <= G.min())
        k = eligible[self._pick(res.F[eligible], res.X[eligible], warm)]
        plans = prob.expand(res.X[k])
        rec = {
            "objectives": res.F[k].copy(),
            "iterations": res.n_iter,
            "evaluations": res.n_evals,
            "front_F": res.F,
            "front_X": res.X,
            "chosen": int(k),
            "extra": {"violation": float(G[k]), "front_G": G},
        }
        if G[k] > 0:
            rec["status"] = "infeasible"
        return plans, rec

    def _pick(self, F: np.ndarray, X: np.ndarray, warm: np.ndarray) -> int:
        if len(F) == 1:
            return 0
        if self.decision == "stable":
            return pareto.stable_compromise(F, X, warm, tolerance=self.decision_tolerance)
        if self.decision == "compromise":
            return pareto.compromise(F)
        if self.decision == "knee":
            return pareto.knee(F)
        return pareto.weighted(F, self.objective_weights)
