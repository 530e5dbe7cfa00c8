"""PSO options and the one call that solves every sub-problem of an :class:`NMPCProblem`.

:func:`solve_pso` runs either the fused compiled PSO (:func:`agents.mpc._kernels.pso_solve`) or
the generic :mod:`agents.optim.pso` over :meth:`NMPCProblem.evaluate`; both start from the same
swarm (the warm plan, standstill, a uniform fraction and a cloud around the warm plan).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from agents.mpc import _kernels as K
from agents.mpc.problem import NMPCProblem

__all__ = ["BACKENDS", "PSOSolution", "SwarmOptions", "solve_pso"]

BACKENDS = ("fused", "generic")


@dataclass(frozen=True)
class SwarmOptions:
    """PSO settings shared by the PSO-based controllers."""

    inertia: tuple[float, float] = (0.7, 0.4)
    """Inertia weight, linearly from the first to the second value over the iterations."""
    c1: float = 1.5
    """Cognitive coefficient (pull to the personal best)."""
    c2: float = 1.5
    """Social coefficient (pull to the global best)."""
    velocity_clamp: float = 0.25
    """Velocity limit as a fraction of the box width."""
    warm_spread: float = 0.15
    """Std of the initial cloud around the warm plan, as a fraction of the wheel limit."""
    uniform_fraction: float = 0.1
    """Fraction of the swarm drawn uniformly over the box at every step."""
    backend: str = "fused"
    """``"fused"`` (compiled PSO + problem) or ``"generic"`` (agents.optim.pso)."""

    def __post_init__(self) -> None:
        try:
            w = tuple(float(x) for x in self.inertia)
        except (TypeError, ValueError):
            w = ()
        if len(w) != 2 or not all(math.isfinite(x) and 0.0 <= x <= 1.5 for x in w):
            raise ValueError(
                f"inertia must be a pair (start, end) of numbers in [0, 1.5], got "
                f"{self.inertia!r}"
            )
        object.__setattr__(self, "inertia", w)
        for name, lo, hi in (
            ("c1", 0.0, 4.0),
            ("c2", 0.0, 4.0),
            ("velocity_clamp", 1e-9, 1.0),
            ("warm_spread", 0.0, 2.0),
            ("uniform_fraction", 0.0, 1.0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and lo <= v <= hi
            ):
                raise ValueError(f"{name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")

    def packed(self) -> np.ndarray:
        """The settings as the flat array of the kernel (indices ``_kernels.S_*``)."""
        s = np.zeros(K.N_SPRM)
        s[K.S_W_START], s[K.S_W_END] = self.inertia
        s[K.S_C1] = self.c1
        s[K.S_C2] = self.c2
        s[K.S_VCLAMP] = self.velocity_clamp
        s[K.S_SIGMA] = self.warm_spread
        s[K.S_UNIFORM] = self.uniform_fraction
        return s


class PSOSolution(NamedTuple):
    """Best plan of every sub-problem."""

    X: np.ndarray
    """``(B, n_dims)`` best decision vectors (repaired)."""
    F: np.ndarray
    """``(B, C)`` their per-robot objectives."""
    G: np.ndarray
    """``(B, C)`` their hard violations [m]."""
    evaluations: int
    """Candidate evaluations over all sub-problems."""
    iterations: int
    """Iterations per sub-problem."""


def solve_pso(
    problem: NMPCProblem,
    warm: np.ndarray,
    objw: np.ndarray,
    *,
    n_particles: int,
    iterations: int,
    options: SwarmOptions,
    seed: int,
) -> PSOSolution:
    """Minimise ``sum_c objw[b, c] (F_c + hard G_c)`` of every sub-problem ``b`` with PSO.

    Args:
        problem: updated for the current step.
        warm: ``(B, n_dims)`` warm-start decision vectors (the shifted previous plans).
        objw: ``(B, C)`` weights of the per-robot objectives.
        n_particles: swarm size per sub-problem.
        iterations: PSO iterations.
        options: PSO settings.
        seed: seed of this solve's random numbers.
    """
    B, D, C = problem.n_batch, problem.n_dims, problem.n_ctrl
    if options.backend == "generic":
        return _solve_generic(problem, warm, objw, n_particles, iterations, options, seed)
    out_X = np.empty((B, D))
    out_F = np.empty((B, C))
    out_G = np.empty((B, C))
    n_eval = K.pso_solve(
        problem.ctrl, problem.x0, problem.ref, problem.u_prev, problem.fixed, problem.obst,
        problem.blk, problem.n_blocks, problem.prm, np.ascontiguousarray(objw, dtype=np.float64),
        np.ascontiguousarray(warm, dtype=np.float64), n_particles, iterations, options.packed(),
        seed, out_X, out_F, out_G,
    )
    return PSOSolution(out_X, out_F, out_G, int(n_eval), iterations)


def initial_swarm(
    problem: NMPCProblem, warm: np.ndarray, n_particles: int, options: SwarmOptions,
    rng: np.random.Generator,
) -> np.ndarray:
    """The starting swarm ``(B, P, n_dims)``: warm plan, standstill, uniform, cloud (repaired)."""
    B, D = warm.shape
    vmax = problem.scenario.robot.max_wheel_speed
    n_uni = int(options.uniform_fraction * n_particles + 0.5)
    X = warm[:, None, :] + options.warm_spread * vmax * rng.standard_normal((B, n_particles, D))
    X[:, 0] = warm
    X[:, 1] = 0.0
    k = min(2 + n_uni, n_particles)
    X[:, 2:k] = rng.uniform(-vmax, vmax, (B, k - 2, D))
    return problem.repair(np.clip(X, -vmax, vmax))


def _solve_generic(problem, warm, objw, n_particles, iterations, options, seed) -> PSOSolution:
    from agents.optim import pso as gpso  # the generic optimizer (its own issue)

    rng = np.random.default_rng(seed)
    X0 = initial_swarm(problem, warm, n_particles, options, rng)
    hard = problem.weights.hard

    def f(X):
        F, G = problem.evaluate(X)
        return np.einsum("bpc,bc->bp", F + hard * G, objw)

    res = gpso.minimize(
        f, problem.lower, problem.upper, n_particles=n_particles, iterations=iterations,
        init=X0, repair=problem.repair, inertia=options.inertia, c1=options.c1, c2=options.c2,
        velocity_clamp=options.velocity_clamp, rng=rng,
    )
    X = np.asarray(res.x, dtype=np.float64).reshape(problem.n_batch, problem.n_dims)
    F, G = problem.evaluate(X[:, None, :])
    return PSOSolution(X, F[:, 0], G[:, 0], int(res.evaluations), int(res.iterations))
