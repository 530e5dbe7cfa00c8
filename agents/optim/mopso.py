"""Multi-objective PSO of Coello, Pulido & Lechuga (2004), compiled for small per-call overhead.

C. A. Coello Coello, G. T. Pulido, M. S. Lechuga, "Handling multiple objectives with particle
swarm optimization", IEEE Trans. Evol. Comput. 8(3), 2004.

Problem protocol as in :mod:`agents.optim.pso` with ``n_objectives >= 2``:
``evaluate(X (n_particles, n_dims)) -> F (n_particles, n_obj)`` or ``-> (F, G)`` with ``G``
``(n_particles,)`` the total constraint violation. No batch axis.

Algorithm (faithful to the paper):
    1. Initialise the swarm (uniform, or warm-started like PSO), velocities zero, evaluate.
    2. Repository = non-dominated particles; adaptive hypercube grid over its objective values.
    3. Each iteration: every particle picks a leader by roulette wheel over the occupied
       hypercubes with fitness ``10 / members`` and then a uniformly random member of that cube;
       ``v = w v + c1 r1 (pbest - x) + c2 r2 (leader - x)``; ``x += v``; a component that leaves
       the box is set to the bound (its velocity reversed in the paper, see below).
    4. Mutation while ``gen < max_iter * p_mut``: each particle, with probability
       ``p = (1 - gen / (max_iter * p_mut)) ** 1.5``, redraws one random dimension uniformly in
       ``x -/+ p * (upper - lower)`` clipped to the box.
    5. Evaluate; insert non-dominated particles into the repository, removing members they
       dominate; the grid is rebuilt when a member falls outside it; if the repository exceeds
       its size, members are removed one at a time from the currently most crowded hypercube.
    6. Personal best: replaced when dominated by the new position, kept when it dominates it,
       coin flip otherwise.

Defaults: the paper's mechanisms and ``w = 0.4``, 30 divisions, ``p_mut = 0.5``, but
``c1 = c2 = 1.25`` and ``bound_velocity = "clip"`` (velocity kept at a bound) instead of the
paper's ``c1 = c2 = 1`` and reversed velocity. With the paper's values the swarm converges
slowly when optima lie on the bounds (ZDT: about 0.4-0.5 of the true front's hypervolume after
10,000 evaluations against 0.97 for these defaults and for NSGA-II); on a ZDT1 variant with an
interior optimum both reach 0.95-0.96. ``MOPSOOptions.paper()`` gives the paper's settings.

Dominance is feasibility-first (:mod:`agents.optim.pareto`): a feasible solution dominates an
infeasible one, less violation wins among infeasible ones, Pareto dominance among equals.

Speed: steps 3-6 (repository, grid, truncation, pbest, leaders, move, mutation) are one
``numba`` call per iteration; the random numbers of an iteration are one ``random_raw`` call on
the caller's generator; all arrays are preallocated and reused between solves.

API:
    - ``MOPSOOptions(...)``: frozen, validated options.
    - ``MOPSO(options).minimize(problem, *, rng, init, repair) -> MOPSOResult``.
    - ``minimize_mopso(problem_or_f, lower=None, upper=None, *, n_objectives, options, rng,
      init, repair) -> MOPSOResult``.
    - Building blocks exposed for tests and reuse: :func:`mutation_probability`,
      :func:`grid_indices`, :func:`select_leaders`, :func:`truncate_crowded`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from agents.optim import _kernels
from agents.optim.pso import (
    BOUND_VELOCITY,
    RepairFn,
    _bounds,
    _check_bound_velocity,
    _check_range,
    _fill_initial,
    as_generator,
    as_problem,
    raw_drawer,
)

__all__ = [
    "MOPSO",
    "MOPSOOptions",
    "MOPSOResult",
    "grid_indices",
    "minimize_mopso",
    "mutation_probability",
    "select_leaders",
    "truncate_crowded",
]


@dataclass(frozen=True)
class MOPSOOptions:
    """Options of :class:`MOPSO` (validated on construction; defaults follow the paper)."""

    n_particles: int = 100
    """Swarm size, >= 2."""
    max_iter: int = 100
    """Iterations after the initial evaluation, >= 0."""
    repository_size: int = 100
    """Maximum number of non-dominated solutions kept, >= 1."""
    n_div: int = 30
    """Grid divisions per objective, >= 1."""
    w: float = 0.4
    """Inertia weight, in [0, 2]."""
    c1: float = 1.25
    """Cognitive coefficient, in [0, 10] (the paper uses 1; see :meth:`paper`)."""
    c2: float = 1.25
    """Social coefficient, in [0, 10] (the paper uses 1)."""
    p_mut: float = 0.5
    """Mutation rate: mutation acts while ``gen < max_iter * p_mut``, in [0, 1]."""
    v_max: float | None = None
    """Optional velocity clamp as a fraction of the box width, in (0, 1]; None: no clamp."""
    bound_velocity: str = "clip"
    """Velocity of a component clipped to the box: "clip" (kept, as pyswarms' "nearest" and
    pymoo), "absorb" (zeroed) or "reflect" (reversed, as in the paper)."""
    grid_inflation: float = 0.0
    """Rebuilt grids span the repository's range widened by this fraction on each side, >= 0."""
    warm_fraction: float = 0.5
    """With ``init``: fraction of the swarm placed at and around the seeds, in [0, 1]."""
    warm_spread: float = 0.1
    """With ``init``: gaussian spread around the seeds relative to the box width, > 0."""

    @classmethod
    def paper(cls, **overrides: Any) -> MOPSOOptions:
        """The settings of Coello et al. (2004): ``c1 = c2 = 1``, velocity reversed at bounds."""
        values: dict[str, Any] = {"c1": 1.0, "c2": 1.0, "bound_velocity": "reflect"}
        values.update(overrides)
        return cls(**values)

    def __post_init__(self) -> None:
        for name, lo in (("n_particles", 2), ("max_iter", 0), ("repository_size", 1), ("n_div", 1)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
        _check_range("w", float(self.w), 0.0, 2.0)
        _check_range("c1", float(self.c1), 0.0, 10.0)
        _check_range("c2", float(self.c2), 0.0, 10.0)
        _check_range("p_mut", float(self.p_mut), 0.0, 1.0)
        if self.v_max is not None:
            _check_range("v_max", float(self.v_max), 0.0, 1.0, lo_open=True)
        _check_bound_velocity(self.bound_velocity)
        _check_range("grid_inflation", float(self.grid_inflation), 0.0, np.inf)
        _check_range("warm_fraction", float(self.warm_fraction), 0.0, 1.0)
        _check_range("warm_spread", float(self.warm_spread), 0.0, np.inf, lo_open=True)


class MOPSOResult(NamedTuple):
    """Final repository of a MOPSO solve."""

    X: np.ndarray
    """Repository positions, (n_rep, n_dims)."""
    F: np.ndarray
    """Repository objective values, (n_rep, n_obj)."""
    G: np.ndarray | None
    """Repository constraint violations, (n_rep,); None if the problem returned no ``G``."""
    n_iter: int
    """Iterations run after the initial evaluation."""
    n_evals: int
    """Candidate evaluations: ``n_particles * (n_iter + 1)``."""


def mutation_probability(gen: int, max_iter: int, p_mut: float) -> float:
    """Probability (and relative range) of Coello's mutation at generation ``gen`` (0-based).

    ``(1 - gen / (max_iter * p_mut)) ** 1.5`` while ``gen < max_iter * p_mut``, else 0.
    """
    horizon = max_iter * p_mut
    if horizon <= 0.0 or gen >= horizon:
        return 0.0
    return float((1.0 - gen / horizon) ** 1.5)


def grid_indices(
    F: np.ndarray, lower: np.ndarray, upper: np.ndarray, n_div: int
) -> np.ndarray:
    """Flat hypercube index of each row of ``F`` in the grid ``[lower, upper]`` per objective.

    Each objective range is split into ``n_div`` equal cells (values on or past an edge go to
    the edge cell); the flat index is ``sum_m cell_m * n_div ** m``.
    """
    Ft = np.ascontiguousarray(np.asarray(F, dtype=np.float64).T)
    out = np.empty(Ft.shape[1], dtype=np.int64)
    lo = np.ascontiguousarray(lower, dtype=np.float64)
    hi = np.ascontiguousarray(upper, dtype=np.float64)
    _kernels.grid_ids(Ft, Ft.shape[1], lo, hi, int(n_div), out)
    return out


def _groups(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    ids = np.ascontiguousarray(ids, dtype=np.int64)
    n = ids.shape[0]
    order = np.empty(n, np.int64)
    starts = np.empty(n, np.int64)
    counts = np.empty(n, np.int64)
    n_cubes = _kernels.cube_groups(ids, n, order, starts, counts)
    return order, starts, counts, n_cubes


def select_leaders(
    cube_ids: np.ndarray, n: int, rng: np.random.Generator | int | None
) -> np.ndarray:
    """Pick ``n`` member indices by roulette over hypercubes (fitness 10 / members).

    Args:
        cube_ids: Hypercube index of each repository member, (n_rep,).
        n: Number of picks (one per particle).
        rng: Generator or seed.

    Returns:
        Member indices, (n,).
    """
    order, starts, counts, n_cubes = _groups(cube_ids)
    if n_cubes == 0:
        raise ValueError("cube_ids is empty: no repository member to select")
    u = as_generator(rng).random((2, n))
    out = np.empty(n, np.int64)
    _kernels.roulette(order, starts, counts, n_cubes, u[0], u[1], out)
    return out


def truncate_crowded(
    cube_ids: np.ndarray, n_keep: int, rng: np.random.Generator | int | None
) -> np.ndarray:
    """Indices of the members kept when removing down to ``n_keep``, most crowded cube first.

    Each removal takes a uniformly random member of a currently most crowded hypercube (ties
    between cubes broken uniformly). Returns the kept indices in increasing order.
    """
    order, starts, counts, n_cubes = _groups(cube_ids)
    n = order.shape[0]
    n_remove = max(n - int(n_keep), 0)
    u = as_generator(rng).random(max(n_remove, 1))
    removed = np.zeros(n, np.bool_)
    _kernels.truncate_marks(order, starts, counts, n_cubes, n, n_remove, u, removed)
    return np.flatnonzero(~removed)


class _Workspace:
    def __init__(self, P: int, D: int, M: int, cap: int) -> None:
        self.shape = (P, D, M, cap)
        R = cap + P
        self.X = np.empty((P, D))
        self.V = np.empty((P, D))
        self.PX = np.empty((P, D))
        self.PF = np.empty((P, M))
        self.PG = np.empty(P)
        self.RX = np.empty((R, D))
        self.RFt = np.empty((M, R))  # objectives transposed: the dominance scan vectorises
        self.RG = np.empty(R)
        self.rids = np.empty(R, np.int64)
        self.order = np.empty(R, np.int64)
        self.starts = np.empty(R, np.int64)
        self.counts = np.empty(R, np.int64)
        self.removed = np.empty(R, np.bool_)
        self.code = np.empty(R, np.int8)
        self.leaders = np.empty(P, np.int64)
        self.lo = np.empty(M)
        self.hi = np.empty(M)
        self.newidx = np.empty(R, np.int64)
        self.n_raw = _kernels.n_raw_pairs(P * D) + (7 * P + 1) // 2
        self.U = np.empty(7 * P)
        self.R = np.empty((2, P, D))
        self.zeros = np.zeros(P)


class MOPSO:
    """Coello's MOPSO (see the module docstring); keeps work arrays between solves."""

    def __init__(self, options: MOPSOOptions | None = None) -> None:
        """Create the optimizer.

        Args:
            options: Algorithm options; ``MOPSOOptions()`` if None.
        """
        self.options = MOPSOOptions() if options is None else options
        if not isinstance(self.options, MOPSOOptions):
            raise ValueError(
                f"options must be a MOPSOOptions, got {type(self.options).__name__}"
            )
        self._ws: _Workspace | None = None

    def minimize(
        self,
        problem: Any,
        *,
        rng: np.random.Generator | int | None = None,
        init: Any = None,
        repair: RepairFn | None = None,
    ) -> MOPSOResult:
        """Approximate the Pareto front of ``problem``.

        Args:
            problem: A problem with ``n_dims``, ``lower``, ``upper`` (n_dims,), ``n_objectives``
                and ``evaluate(X) -> F | (F, G)``.
            rng: Generator or seed; the same seed gives bit-identical results.
            init: Warm start: seed solutions (n_dims,) or (n_seeds, n_dims), as for PSO.
            repair: ``repair(X) -> X`` applied to every candidate before evaluation (in place
                or returning the array); must keep candidates inside the box.

        Returns:
            A :class:`MOPSOResult` with the final repository.
        """
        o = self.options
        M = int(getattr(problem, "n_objectives", 0))
        if M < 2:
            raise ValueError(f"MOPSO needs problem.n_objectives >= 2, got {M}")
        if float(o.n_div) ** M >= 2.0**62:
            raise ValueError(f"n_div ** n_objectives must be < 2**62, got {o.n_div}**{M}")
        lower2, upper2 = _bounds(problem, None)
        lower, upper = lower2[0], upper2[0]
        D = lower.shape[0]
        P, cap = o.n_particles, o.repository_size
        gen = as_generator(rng)
        draw = raw_drawer(gen)
        ws = self._ws
        if ws is None or ws.shape != (P, D, M, cap):
            ws = self._ws = _Workspace(P, D, M, cap)
        X, V = ws.X, ws.V
        vmax = (
            np.full(D, np.inf) if o.v_max is None else np.float64(o.v_max) * (upper - lower)
        )

        # Velocities start at zero (as in the paper): vmax 0 for the initialisation.
        _fill_initial(
            draw, X[None], V[None], lower2, upper2, np.zeros_like(lower2), init,
            o.warm_fraction, o.warm_spread, False,
        )  # fmt: skip
        ws.PX[...] = X
        ws.PF.fill(np.inf)
        ws.PG.fill(np.inf)
        ws.lo.fill(np.inf)  # empty grid: rebuilt at the first insertion
        ws.hi.fill(-np.inf)

        constrained = False

        def evaluate() -> tuple[np.ndarray, np.ndarray]:
            nonlocal constrained
            if repair is not None:
                out = repair(X)
                if out is not None and out is not X:
                    X[...] = out
            out = problem.evaluate(X)
            if isinstance(out, tuple):
                F, G = out
                constrained = True
                G = np.ascontiguousarray(G, dtype=np.float64).reshape(-1)
                if G.shape != (P,):
                    raise ValueError(f"evaluate returned G of shape {np.shape(out[1])}, "
                                     f"expected ({P},)")
            else:
                F, G = out, ws.zeros
            F = np.ascontiguousarray(F, dtype=np.float64)
            if F.shape != (P, M):
                raise ValueError(f"evaluate returned F of shape {F.shape}, expected ({P}, {M})")
            return F, G

        step = _kernels.mopso_step
        n_rep = 0
        w, c1, c2, infl = float(o.w), float(o.c1), float(o.c2), float(o.grid_inflation)
        n_raw = ws.n_raw
        bounce = BOUND_VELOCITY[o.bound_velocity]
        F, G = evaluate()
        for t in range(o.max_iter + 1):
            move = t < o.max_iter
            raw = draw(n_raw)
            n_rep = step(
                X, V, F, G, ws.PX, ws.PF, ws.PG,
                ws.RX, ws.RFt, ws.RG, ws.rids, n_rep, ws.lo, ws.hi, o.n_div, infl, cap,
                raw, ws.R, ws.U, ws.order, ws.starts, ws.counts, ws.removed, ws.code, ws.newidx,
                ws.leaders,
                w, c1, c2, vmax, lower, upper,
                mutation_probability(t, o.max_iter, o.p_mut), move, bounce,
            )  # fmt: skip
            if move:
                F, G = evaluate()
        n_iter = o.max_iter
        return MOPSOResult(
            ws.RX[:n_rep].copy(),
            ws.RFt[:, :n_rep].T.copy(),
            ws.RG[:n_rep].copy() if constrained else None,
            n_iter,
            P * (n_iter + 1),
        )


def minimize_mopso(
    problem: Any,
    lower: Any = None,
    upper: Any = None,
    *,
    n_objectives: int | None = None,
    options: MOPSOOptions | None = None,
    rng: np.random.Generator | int | None = None,
    init: Any = None,
    repair: RepairFn | None = None,
) -> MOPSOResult:
    """One-shot MOPSO on a problem object, or on a callable ``f(X) -> F | (F, G)`` and a box.

    Args:
        problem: Problem object, or a vectorised callable (then give ``lower``, ``upper`` and
            ``n_objectives``).
        lower: Lower bounds (n_dims,) for a callable.
        upper: Upper bounds (n_dims,) for a callable.
        n_objectives: Number of objectives for a callable.
        options: Algorithm options.
        rng: Generator or seed.
        init: Warm start seeds, see :meth:`MOPSO.minimize`.
        repair: Repair hook, see :meth:`MOPSO.minimize`.

    Returns:
        A :class:`MOPSOResult`.
    """
    if not hasattr(problem, "evaluate") and n_objectives is None:
        raise ValueError("a callable objective needs n_objectives (>= 2)")
    prob = as_problem(problem, lower, upper, 2 if n_objectives is None else n_objectives)
    return MOPSO(options).minimize(prob, rng=rng, init=init, repair=repair)
