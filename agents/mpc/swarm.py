"""agents.optim's PSO and MOPSO applied to an :class:`NMPCProblem`, generic or fused.

Both solvers accept ``backend="generic"`` -- the optimizer object of :mod:`agents.optim` calling
the problem's vectorised ``evaluate`` once per iteration -- or ``backend="fused"`` (default): the
same swarm initialisation and random words, then the iterations in one compiled call
(:func:`agents.mpc._kernels.pso_fused` / :func:`~agents.mpc._kernels.mopso_fused`) that runs the
optimizer's own step kernel. The tests check that both backends return the same result.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from agents.mpc import _kernels as K
from agents.mpc.problem import NMPCProblem
from agents.optim import _kernels as _optk
from agents.optim import mopso as _mopso
from agents.optim.mopso import MOPSO, MOPSOOptions, MOPSOResult
from agents.optim.pso import BOUND_VELOCITY, PSO, PSOOptions, _fill_initial, raw_drawer

__all__ = ["BACKENDS", "MultiNMPC", "PSOSolution", "ScalarNMPC", "SwarmMOPSO", "SwarmPSO"]

BACKENDS = ("fused", "generic")


class PSOSolution(NamedTuple):
    """Best plan of every sub-problem."""

    X: np.ndarray
    """``(B, n_dims)`` best decision vectors (repaired)."""
    f: np.ndarray
    """``(B,)`` their scalarised objective."""
    F: np.ndarray
    """``(B, C)`` their per-robot objectives."""
    G: np.ndarray
    """``(B, C)`` their hard violations [m]."""
    evaluations: int
    """Candidate evaluations over all sub-problems."""
    iterations: int
    """Iterations per sub-problem."""


class ScalarNMPC:
    """The :mod:`agents.optim` problem protocol for ``sum_c objw[b, c] (F_c + hard G_c)``.

    Batched: ``evaluate(X (B, P, n_dims)) -> F (B, P)``; the hard limits enter as a penalty.
    """

    n_objectives = 1

    def __init__(self, problem: NMPCProblem, objw: np.ndarray):
        self.problem = problem
        self.objw = np.ascontiguousarray(objw, dtype=np.float64)
        self.n_dims = problem.n_dims
        self.n_batch = problem.n_batch
        self.lower = np.broadcast_to(problem.lower, (self.n_batch, self.n_dims))
        self.upper = np.broadcast_to(problem.upper, (self.n_batch, self.n_dims))

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        """Scalarised objectives ``(B, P)`` of candidates ``(B, P, n_dims)``."""
        p = self.problem
        return K.evaluate_scalar(
            np.ascontiguousarray(X, dtype=np.float64), p.ctrl, p.x0, p.ref, p.u_prev, p.fixed,
            p.pair, p.obst, p.blk, p.n_blocks, p.prm, self.objw,
        )

    def repair(self, X: np.ndarray) -> np.ndarray:
        """In-place projection onto the wheel and angular-rate limits."""
        rb = self.problem.scenario.robot
        K.repair(X, rb.wheel_base, rb.max_wheel_speed, rb.max_angular_rate)
        return X


class SwarmPSO:
    """One PSO over all sub-problems of ``problem`` per call (decentralized or centralized).

    Args:
        problem: the NMPC problem; its state is read at every :meth:`solve`.
        options: :class:`agents.optim.PSOOptions` (swarm size, iterations, coefficients, warm
            start); ``stall_iters`` must be None with the fused backend.
        backend: ``"fused"`` or ``"generic"``.
    """

    def __init__(self, problem: NMPCProblem, options: PSOOptions, backend: str = "fused"):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if backend == "fused" and options.stall_iters is not None:
            raise ValueError("stall_iters is not supported by the fused backend; use 'generic'")
        self.problem = problem
        self.options = options
        self.backend = backend
        self._generic = PSO(options)
        B, D, P = problem.n_batch, problem.n_dims, options.n_particles
        self._lo = np.ascontiguousarray(np.broadcast_to(problem.lower, (B, D)), dtype=np.float64)
        self._hi = np.ascontiguousarray(np.broadcast_to(problem.upper, (B, D)), dtype=np.float64)
        self._vmax = options.v_max * (self._hi - self._lo)
        self._inertia = options.inertia_schedule()
        self._bounce = BOUND_VELOCITY[options.bound_velocity]
        self._ws = {
            name: np.empty(shape)
            for name, shape in (
                ("X", (B, P, D)), ("V", (B, P, D)), ("PX", (B, P, D)), ("PF", (B, P)),
                ("PG", (B, P)), ("GX", (B, D)), ("GF", (B,)), ("GG", (B,)), ("F", (B, P)),
            )
        }  # fmt: skip
        self._ws["G"] = np.zeros((B, P))
        self._ws["R"] = np.empty((2, B, P, D))
        self._scalar: ScalarNMPC | None = None

    def solve(
        self, seeds: np.ndarray, objw: np.ndarray, rng: np.random.Generator
    ) -> PSOSolution:
        """Minimise every sub-problem's scalarised objective.

        Args:
            seeds: ``(B, S, n_dims)`` warm-start solutions (e.g. the shifted plan, standstill).
            objw: ``(B, C)`` weights of the per-robot objectives.
            rng: the random generator (the only source of randomness).
        """
        sp = self._scalar
        if sp is None or not np.array_equal(sp.objw, objw):
            sp = self._scalar = ScalarNMPC(self.problem, objw)
        o = self.options
        if self.backend == "generic":
            res = self._generic.minimize(sp, rng=rng, init=seeds, repair=sp.repair)
            X, f, n_iter, n_evals = res.x, np.asarray(res.f), res.n_iter, res.n_evals
        else:
            X, f = self._fused(sp, seeds, rng)
            n_iter, n_evals = o.max_iter, o.n_particles * (o.max_iter + 1)
        F, G = self.problem.evaluate(X[:, None, :])
        B = self.problem.n_batch
        return PSOSolution(X, f, F[:, 0], G[:, 0], int(n_evals) * B, int(n_iter))

    def _fused(self, sp: ScalarNMPC, seeds: np.ndarray, rng: np.random.Generator):
        """``PSO.minimize`` 's initialisation and iterations, compiled, on the same draws."""
        o, ws, p = self.options, self._ws, self.problem
        B, D, P = p.n_batch, p.n_dims, o.n_particles
        draw = raw_drawer(rng)
        # the optimizer's own initialisation (same draws, same arrays)
        _fill_initial(draw, ws["X"], ws["V"], self._lo, self._hi, self._vmax, seeds,
                      o.warm_fraction, o.warm_spread, True)
        for name in ("PF", "PG", "GF", "GG"):
            ws[name].fill(np.inf)
        ws["PX"][...] = ws["X"]
        ws["GX"][...] = ws["X"][:, 0]
        T = o.max_iter
        n_raw = _optk.n_raw_pairs(B * P * D)
        raw = draw(T * n_raw).reshape(T, n_raw) if T else _NO_RAW
        K.pso_fused(
            ws["X"], ws["V"], ws["PX"], ws["PF"], ws["PG"], ws["GX"], ws["GF"], ws["GG"],
            ws["F"], ws["G"], raw, ws["R"], self._inertia, float(o.c1), float(o.c2), self._vmax,
            self._lo, self._hi, self._bounce, p.ctrl, p.x0, p.ref, p.u_prev, p.fixed, p.pair,
            p.obst, p.blk, p.n_blocks, p.prm, sp.objw,
        )  # fmt: skip
        return ws["GX"].copy(), ws["GF"].copy()


_NO_RAW = np.zeros((1, 1), dtype=np.uint64)


class MultiNMPC:
    """The :mod:`agents.optim` problem protocol for the centralized multi-objective NMPC.

    ``evaluate(X (P, n_dims)) -> (F (P, C), G (P,))``: one objective per robot, the summed hard
    violations as the constraint of feasibility-first dominance.
    """

    def __init__(self, problem: NMPCProblem):
        if problem.n_batch != 1:
            raise ValueError("MultiNMPC needs a single (centralized) sub-problem")
        self.problem = problem
        self.n_objectives = problem.n_ctrl
        self.n_dims = problem.n_dims
        self.lower = problem.lower
        self.upper = problem.upper

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-robot objectives and total violation of candidates ``(P, n_dims)``."""
        F, G = self.problem.evaluate(np.asarray(X)[None])
        return F[0], G[0].sum(axis=1)

    def repair(self, X: np.ndarray) -> np.ndarray:
        """In-place projection onto the wheel and angular-rate limits."""
        rb = self.problem.scenario.robot
        K.repair(X, rb.wheel_base, rb.max_wheel_speed, rb.max_angular_rate)
        return X


class SwarmMOPSO:
    """Coello's MOPSO over the centralized problem, generic or fused.

    Args:
        problem: a centralized :class:`NMPCProblem` (one sub-problem, one objective per robot).
        options: :class:`agents.optim.MOPSOOptions`.
        backend: ``"fused"`` or ``"generic"``.
    """

    def __init__(self, problem: NMPCProblem, options: MOPSOOptions, backend: str = "fused"):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.problem = problem
        self.options = options
        self.backend = backend
        self.mp = MultiNMPC(problem)
        self._generic = MOPSO(options)
        D = problem.n_dims
        self._lo2 = np.ascontiguousarray(problem.lower[None], dtype=np.float64)
        self._hi2 = np.ascontiguousarray(problem.upper[None], dtype=np.float64)
        width = self._hi2[0] - self._lo2[0]
        self._vmax = np.full(D, np.inf) if options.v_max is None else options.v_max * width
        self._mut = np.array([
            _mopso.mutation_probability(t, options.max_iter, options.p_mut)
            for t in range(options.max_iter + 1)
        ])
        self._bounce = BOUND_VELOCITY[options.bound_velocity]
        self._ws: _MOPSOWorkspace | None = None

    def solve(self, seeds: np.ndarray, rng: np.random.Generator) -> MOPSOResult:
        """The final repository; ``G`` is always an array (zeros when all feasible).

        Args:
            seeds: ``(S, n_dims)`` warm-start solutions.
            rng: the random generator (the only source of randomness).
        """
        if self.backend == "generic":
            res = self._generic.minimize(self.mp, rng=rng, init=seeds, repair=self.mp.repair)
            G = np.zeros(len(res.X)) if res.G is None else res.G
            return res._replace(G=G)
        return self._fused(np.ascontiguousarray(seeds, dtype=np.float64), rng)

    def _fused(self, seeds: np.ndarray, rng: np.random.Generator) -> MOPSOResult:
        """``MOPSO.minimize`` 's initialisation and steps, compiled, on the same draws."""
        o, p = self.options, self.problem
        P, D, M, cap = o.n_particles, p.n_dims, p.n_ctrl, o.repository_size
        if seeds.ndim != 2 or seeds.shape[1] != D or not 1 <= seeds.shape[0] <= P:
            raise ValueError(f"seeds must have shape (1..{P}, {D}), got {seeds.shape}")
        ws = self._ws
        if ws is None:
            ws = self._ws = _MOPSOWorkspace(P, D, M, cap)
        draw = raw_drawer(rng)
        _fill_initial(draw, ws.X[None], ws.V[None], self._lo2, self._hi2,
                      np.zeros_like(self._lo2), seeds, o.warm_fraction, o.warm_spread, False)
        T = o.max_iter
        raw = draw((T + 1) * ws.n_raw).reshape(T + 1, ws.n_raw)
        ws.PX[...] = ws.X
        ws.PF.fill(np.inf)
        ws.PG.fill(np.inf)
        ws.lo.fill(np.inf)
        ws.hi.fill(-np.inf)
        n_rep = K.mopso_fused(
            ws.X, ws.V, ws.PX, ws.PF, ws.PG, ws.RX, ws.RFt, ws.RG, ws.rids, ws.lo, ws.hi,
            o.n_div, float(o.grid_inflation), cap, raw, ws.R, ws.U, ws.order, ws.starts,
            ws.counts, ws.removed, ws.code, ws.newidx, ws.leaders, float(o.w), float(o.c1),
            float(o.c2), self._vmax, self._lo2[0], self._hi2[0], self._mut, self._bounce,
            ws.F, ws.G, p.ctrl, p.x0, p.ref, p.u_prev, p.fixed, p.pair, p.obst, p.blk,
            p.n_blocks, p.prm,
        )  # fmt: skip
        return MOPSOResult(
            ws.RX[:n_rep].copy(), ws.RFt[:, :n_rep].T.copy(), ws.RG[:n_rep].copy(), T,
            P * (T + 1),
        )


class _MOPSOWorkspace(_mopso._Workspace):
    """``MOPSO.minimize`` 's work arrays plus the objective buffers of the fused loop."""

    def __init__(self, P: int, D: int, M: int, cap: int) -> None:
        super().__init__(P, D, M, cap)
        self.F = np.empty((P, M))
        self.G = np.empty(P)


_NO_VMAX = np.zeros((0, 0))
