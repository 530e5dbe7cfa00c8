"""Global-best particle swarm optimisation over a box, batched over independent problems.

The optimizer knows nothing of robots. It minimises a vectorised objective over the box
``lower <= x <= upper``; an optional leading batch axis solves several independent problems in
lockstep with one objective call per iteration (e.g. one MPC problem per robot).

Problem protocol (pymoo style, see :class:`Problem`)::

    problem.n_dims: int
    problem.lower, problem.upper: ndarray (n_dims,)      # or (n_batch, n_dims) when batched
    problem.n_objectives: int                             # 1 for PSO (optional, default 1)
    problem.evaluate(X) -> F  or  (F, G)
        X: (n_particles, n_dims)            F, G: (n_particles,)
        X: (n_batch, n_particles, n_dims)   F, G: (n_batch, n_particles)

``G`` is the total constraint violation (``0`` feasible, ``> 0`` infeasible); comparisons are
feasibility-first (less violation wins, then lower ``F``). A plain callable plus bounds works too
(:class:`FunctionalProblem`, or ``minimize_pso(f, lower, upper)``).

API:
    - ``PSOOptions(...)``: frozen, validated options (see its fields).
    - ``PSO(options).minimize(problem, *, rng, init, repair, n_batch) -> PSOResult``: reuses its
      work arrays between calls of the same shape (the MPC use case). Not thread-safe.
    - ``minimize_pso(problem_or_f, lower=None, upper=None, *, options, rng, init, repair,
      n_batch) -> PSOResult``: one-shot convenience.
    - ``initial_swarm(...)``: the warm-start / uniform initialisation shared with MOPSO.
    - ``PSOResult(x, f, g, n_iter, n_evals, history)``.

Algorithm per iteration (one numba kernel, ``_kernels.pso_step``): personal and global bests
from the last evaluation (feasibility-first), ``v = w v + c1 r1 (p - x) + c2 r2 (g - x)`` with
``r1, r2`` uniform per particle and dimension, velocity clamp
``|v_d| <= v_max * (upper_d - lower_d)``, ``x += v``, then clip to the box; the velocity
component that hit a bound is reversed (``bound_velocity="reflect"``, default), zeroed
(``"absorb"``) or kept (``"clip"``). Then ``repair(X)`` (if given) and one ``evaluate`` call.
Initial swarm: see :func:`initial_swarm`; cold particles start with a velocity uniform in
``[-v_max, v_max] * width``, warm ones at rest.

How the overhead is kept to a few microseconds per iteration:
    - all work arrays are preallocated per (n_batch, n_particles, n_dims) and reused between
      solves of a :class:`PSO` instance; results are copies;
    - random numbers are raw 64-bit words from the caller's generator
      (``BitGenerator.random_raw``), drawn for the whole solve in one call (in blocks of at most
      1 MB): 16 bits per ``r1``/``r2``, so four coefficients per word -- a quarter of the
      generator work of ``Generator.random`` doubles;
    - the best update, the velocity/position update and the bound handling are one compiled,
      branch-free call per iteration; the initial swarm (uniform, seeds, Box-Muller cloud) is
      another single compiled call.
The same seed gives bit-identical results (for every numpy bit generator).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from agents.optim import _kernels

__all__ = [
    "PSO",
    "FunctionalProblem",
    "PSOOptions",
    "PSOResult",
    "Problem",
    "RepairFn",
    "as_generator",
    "as_problem",
    "initial_swarm",
    "minimize_pso",
]

RepairFn = Callable[[np.ndarray], "np.ndarray | None"]
"""``repair(X) -> X`` applied to every candidate before evaluation; may work in place."""

@runtime_checkable
class Problem(Protocol):
    """What the optimizers need from a problem (attributes are read once per solve)."""

    n_dims: int
    lower: np.ndarray
    upper: np.ndarray
    n_objectives: int

    def evaluate(self, X: np.ndarray) -> Any:
        """Return ``F`` or ``(F, G)`` for the batch of candidates ``X``."""


@dataclass(frozen=True)
class FunctionalProblem:
    """Adapter turning a vectorised callable and a box into a :class:`Problem`."""

    f: Callable[[np.ndarray], Any]
    """Objective ``f(X) -> F`` or ``-> (F, G)`` (see the module docstring for shapes)."""
    lower: np.ndarray
    """Lower bounds, shape (n_dims,) or (n_batch, n_dims)."""
    upper: np.ndarray
    """Upper bounds, same shape as ``lower``."""
    n_objectives: int = 1
    """Number of objectives: 1 for PSO, >= 2 for MOPSO."""

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=np.float64)
        upper = np.asarray(self.upper, dtype=np.float64)
        if lower.shape != upper.shape or lower.ndim not in (1, 2) or lower.shape[-1] < 1:
            raise ValueError(
                f"lower and upper must have the same shape (n_dims,) or (n_batch, n_dims), "
                f"got {lower.shape} and {upper.shape}"
            )
        if not callable(self.f):
            raise ValueError(f"f must be callable, got {type(self.f).__name__}")
        if self.n_objectives < 1:
            raise ValueError(f"n_objectives must be >= 1, got {self.n_objectives}")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @property
    def n_dims(self) -> int:
        """Number of decision variables."""
        return int(self.lower.shape[-1])

    def evaluate(self, X: np.ndarray) -> Any:
        """Call ``f(X)``."""
        return self.f(X)


def as_problem(problem: Any, lower: Any = None, upper: Any = None, n_objectives: int = 1) -> Any:
    """Return ``problem`` itself, or a :class:`FunctionalProblem` for a callable plus bounds."""
    if hasattr(problem, "evaluate"):
        if lower is not None or upper is not None:
            raise ValueError("lower/upper are taken from the problem object; do not pass them")
        return problem
    if not callable(problem):
        raise ValueError(
            f"problem must have evaluate(X) or be a callable f(X), got {type(problem).__name__}"
        )
    if lower is None or upper is None:
        raise ValueError("a callable objective needs lower and upper bounds")
    return FunctionalProblem(problem, lower, upper, n_objectives)


def as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    """Return ``rng`` if it is a Generator, else ``numpy.random.default_rng(rng)``."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise ValueError(f"rng must be a numpy.random.Generator, an int seed or None, got {rng!r}")


_WIDE_BITGENS = (np.random.PCG64, np.random.PCG64DXSM, np.random.Philox, np.random.SFC64)
_U64_MAX = np.iinfo(np.uint64).max


def raw_drawer(rng: np.random.Generator) -> Callable[[int], np.ndarray]:
    """Return ``draw(n) -> uint64 (n,)`` of full 64-bit random words from ``rng``.

    Uses ``BitGenerator.random_raw`` for bit generators with 64-bit output (all numpy's but
    MT19937, whose raw output is 32 bits) and ``Generator.integers`` otherwise.
    """
    bg = rng.bit_generator
    if isinstance(bg, _WIDE_BITGENS):
        return bg.random_raw

    def draw(n: int) -> np.ndarray:
        return rng.integers(0, _U64_MAX, size=n, dtype=np.uint64, endpoint=True)

    return draw


def _bounds(problem: Any, n_batch: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Bounds broadcast to fresh (B, D) float64 C arrays (one numba signature), validated."""
    lower = problem.lower
    upper = problem.upper
    n_dims = int(problem.n_dims)
    B = 1 if n_batch is None else n_batch
    lo = np.empty((B, n_dims))
    hi = np.empty((B, n_dims))
    try:
        lo[...] = lower
        hi[...] = upper
    except ValueError:
        raise ValueError(
            f"lower/upper of shape {np.shape(lower)}/{np.shape(upper)} do not fit "
            f"n_dims={n_dims}" + ("" if n_batch is None else f" and n_batch={n_batch}")
        ) from None
    width = hi - lo  # inf or NaN if a bound is not finite
    if not np.isfinite(width).all():
        raise ValueError("lower and upper must be finite")
    if (width < 0.0).any():
        raise ValueError("lower must be <= upper in every dimension")
    return lo, hi


def _seeds(init: Any, B: int, D: int, batched: bool) -> np.ndarray:
    """Normalise ``init`` to seeds of shape (B, S, D)."""
    s = np.asarray(init, dtype=np.float64)
    if not batched:
        if s.ndim == 1:
            s = s[None, None, :]
        elif s.ndim == 2:
            s = s[None]
        else:
            s = s.reshape(0)  # force the shape error below
    else:
        if s.ndim == 1:
            s = np.broadcast_to(s, (B, 1, s.shape[0]))
        elif s.ndim == 2:
            s = s[:, None, :]
        elif s.ndim != 3:
            s = s.reshape(0)
    if s.ndim != 3 or s.shape[0] != B or s.shape[2] != D or s.shape[1] < 1:
        want = "(n_dims,) or (n_seeds, n_dims)"
        if batched:
            want = "(n_dims,), (n_batch, n_dims) or (n_batch, n_seeds, n_dims)"
        raise ValueError(
            f"init must have shape {want} with n_dims={D}"
            + (f", n_batch={B}" if batched else "")
            + f", got {np.shape(init)}"
        )
    if not np.all(np.isfinite(s)):
        raise ValueError("init must be finite")
    return s


def _fill_initial(
    rng_draw: Callable[[int], np.ndarray],
    X: np.ndarray,
    V: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    vmax: np.ndarray,
    init: Any,
    warm_fraction: float,
    warm_spread: float,
    batched: bool,
) -> int:
    """Fill X, V (B, P, D) in place (see :func:`initial_swarm`); return n_warm."""
    B, P, D = X.shape
    if init is None:
        seeds, n_warm = np.zeros((B, 0, D)), 0
    else:
        seeds = np.ascontiguousarray(_seeds(init, B, D, batched))
        S = seeds.shape[1]
        if S > P:
            raise ValueError(f"init has {S} seed solutions but n_particles is {P}")
        n_warm = min(P, max(S, int(round(warm_fraction * P))))
    raw = rng_draw(B * P * ((D + 1) // 2))
    _kernels.init_swarm(X, V, seeds, n_warm, lower, upper, float(warm_spread), vmax, raw)
    return n_warm


def initial_swarm(
    rng: np.random.Generator,
    lower: np.ndarray,
    upper: np.ndarray,
    n_particles: int,
    *,
    init: Any = None,
    warm_fraction: float = 0.5,
    warm_spread: float = 0.1,
    batched: bool = True,
) -> tuple[np.ndarray, int]:
    """Initial positions: seeds, gaussian cloud around them, the rest uniform in the box.

    This is the initialisation of :class:`PSO` and :class:`~agents.optim.mopso.MOPSO`.

    Args:
        rng: Random generator.
        lower: Lower bounds (B, D), or (D,) for B = 1.
        upper: Upper bounds, same shape.
        n_particles: Swarm size P.
        init: None (all uniform) or seed solutions, see :meth:`PSO.minimize`.
        warm_fraction: Fraction of the swarm placed at or around the seeds (>= one per seed).
        warm_spread: Standard deviation of the cloud relative to the box width per dimension.
        batched: Whether ``init`` carries a batch axis (shape interpretation only).

    Returns:
        ``(X, n_warm)``: ``X`` (B, P, D) inside the box; the first ``n_warm`` particles of each
        batch member are the seeds (clipped to the box), then the cloud around them (seed
        ``k % n_seeds`` for cloud particle ``k``); the rest are uniform in the box.
    """
    lower = np.array(np.atleast_2d(lower), dtype=np.float64, order="C")
    upper = np.array(np.atleast_2d(upper), dtype=np.float64, order="C")
    if lower.ndim != 2 or lower.shape != upper.shape:
        raise ValueError(f"lower/upper must be (B, D) or (D,), got {lower.shape}/{upper.shape}")
    B, D = lower.shape
    X = np.empty((B, n_particles, D))
    V = np.empty_like(X)
    n_warm = _fill_initial(
        raw_drawer(rng), X, V, lower, upper, np.zeros((B, D)), init, warm_fraction,
        warm_spread, batched,
    )  # fmt: skip
    return X, n_warm


BOUND_VELOCITY = {"reflect": 1.0, "absorb": 0.0, "clip": -1.0}
"""Bound handling: a clipped component's velocity becomes ``-factor * v``."""


def _check_bound_velocity(value: str) -> None:
    if value not in BOUND_VELOCITY:
        raise ValueError(f"bound_velocity must be one of {sorted(BOUND_VELOCITY)}, got {value!r}")


def _check_range(name: str, value: float, lo: float, hi: float, lo_open: bool = False) -> None:
    ok = (value > lo if lo_open else value >= lo) and value <= hi
    if not ok or value != value:
        left = "(" if lo_open else "["
        raise ValueError(f"{name} must be in {left}{lo}, {hi}], got {value}")


@dataclass(frozen=True)
class PSOOptions:
    """Options of :class:`PSO` (validated on construction)."""

    n_particles: int = 40
    """Swarm size per batch member, >= 2."""
    max_iter: int = 100
    """Iterations after the initial evaluation, >= 0 (0 only evaluates the initial swarm)."""
    w: float | tuple[float, float] = (0.9, 0.4)
    """Inertia: a constant, or ``(w_start, w_end)`` decreasing linearly over ``max_iter``."""
    c1: float = 1.5
    """Cognitive coefficient (pull to the personal best), >= 0."""
    c2: float = 1.5
    """Social coefficient (pull to the global best), >= 0."""
    v_max: float = 0.2
    """Velocity clamp as a fraction of the box width per dimension, in (0, 1]."""
    bound_velocity: str = "reflect"
    """Velocity of a component clipped to the box: "reflect" (reversed), "absorb" (zeroed)
    or "clip" (kept, as pyswarms' "nearest" and pymoo)."""
    warm_fraction: float = 0.5
    """With ``init``: fraction of the swarm placed at and around the seeds, in [0, 1]."""
    warm_spread: float = 0.1
    """With ``init``: gaussian spread around the seeds relative to the box width, > 0."""
    stall_iters: int | None = None
    """Stop after this many consecutive iterations without improvement (None: never), >= 1."""
    stall_tol: float = 1e-9
    """An improvement counts if ``f_old - f_new > stall_tol * (1 + |f_old|)``, >= 0."""
    record_history: bool = False
    """Keep the best value after every iteration in the result."""

    def __post_init__(self) -> None:
        if not isinstance(self.n_particles, (int, np.integer)) or self.n_particles < 2:
            raise ValueError(f"n_particles must be an int >= 2, got {self.n_particles!r}")
        if not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 0:
            raise ValueError(f"max_iter must be an int >= 0, got {self.max_iter!r}")
        w = self.w
        if isinstance(w, (tuple, list)):
            if len(w) != 2:
                raise ValueError(f"w must be a float or a (w_start, w_end) pair, got {w!r}")
            object.__setattr__(self, "w", (float(w[0]), float(w[1])))
            _check_range("w[0] (w_start)", float(w[0]), 0.0, 2.0)
            _check_range("w[1] (w_end)", float(w[1]), 0.0, 2.0)
        else:
            _check_range("w", float(w), 0.0, 2.0)
        _check_range("c1", float(self.c1), 0.0, 10.0)
        _check_range("c2", float(self.c2), 0.0, 10.0)
        _check_range("v_max", float(self.v_max), 0.0, 1.0, lo_open=True)
        _check_bound_velocity(self.bound_velocity)
        _check_range("warm_fraction", float(self.warm_fraction), 0.0, 1.0)
        _check_range("warm_spread", float(self.warm_spread), 0.0, np.inf, lo_open=True)
        if self.stall_iters is not None and (
            not isinstance(self.stall_iters, (int, np.integer)) or self.stall_iters < 1
        ):
            raise ValueError(f"stall_iters must be None or an int >= 1, got {self.stall_iters!r}")
        _check_range("stall_tol", float(self.stall_tol), 0.0, np.inf)

    def inertia_schedule(self) -> np.ndarray:
        """Inertia of each move, (max_iter,): constant, or linear from w_start to w_end."""
        if not isinstance(self.w, tuple):
            return np.full(self.max_iter, float(self.w))
        return np.linspace(self.w[0], self.w[1], self.max_iter)


class PSOResult(NamedTuple):
    """Outcome of a PSO solve. Batched solves carry a leading ``n_batch`` axis."""

    x: np.ndarray
    """Best position, (n_dims,) or (n_batch, n_dims)."""
    f: float | np.ndarray
    """Best objective value, float or (n_batch,)."""
    g: float | np.ndarray | None
    """Constraint violation at ``x`` (None if the problem returned no ``G``)."""
    n_iter: int
    """Iterations run after the initial evaluation (< max_iter after a stall stop)."""
    n_evals: int
    """Candidate evaluations per batch member: ``n_particles * (n_iter + 1)``."""
    history: np.ndarray | None
    """Best value after each evaluation, (n_iter + 1,) or (n_iter + 1, n_batch); or None."""


def _repair(repair: RepairFn, X: np.ndarray) -> None:
    out = repair(X)
    if out is not None and out is not X:
        X[...] = out


class _Workspace:
    """Preallocated arrays for one (B, P, D) shape."""

    def __init__(self, B: int, P: int, D: int, max_iter: int, history: bool) -> None:
        self.shape = (B, P, D)
        self.X = np.empty((B, P, D))
        self.V = np.empty((B, P, D))
        self.PX = np.empty((B, P, D))
        self.PF = np.empty((B, P))
        self.PG = np.empty((B, P))
        self.GX = np.empty((B, D))
        self.GF = np.empty(B)
        self.GG = np.empty(B)
        self.zeros = np.zeros((B, P))
        self.no_raw = np.zeros(1, dtype=np.uint64)
        self.R = np.empty((2, B, P, D))
        self.hist = np.empty((max_iter + 1, B)) if history else None


class PSO:
    """Global-best PSO (see the module docstring); keeps work arrays between solves."""

    def __init__(self, options: PSOOptions | None = None) -> None:
        """Create the optimizer.

        Args:
            options: Algorithm options; ``PSOOptions()`` if None.
        """
        self.options = PSOOptions() if options is None else options
        if not isinstance(self.options, PSOOptions):
            raise ValueError(f"options must be a PSOOptions, got {type(self.options).__name__}")
        self._ws: _Workspace | None = None
        self._inertia = self.options.inertia_schedule().tolist()

    def _workspace(self, B: int, P: int, D: int) -> _Workspace:
        o = self.options
        ws = self._ws
        if (
            ws is None
            or ws.shape != (B, P, D)
            or (ws.hist is None) == o.record_history
            or (ws.hist is not None and ws.hist.shape[0] != o.max_iter + 1)
        ):
            ws = self._ws = _Workspace(B, P, D, o.max_iter, o.record_history)
        return ws

    def minimize(
        self,
        problem: Any,
        *,
        rng: np.random.Generator | int | None = None,
        init: Any = None,
        repair: RepairFn | None = None,
        n_batch: int | None = None,
    ) -> PSOResult:
        """Minimise ``problem`` over its box.

        Args:
            problem: A :class:`Problem` (``n_dims``, ``lower``, ``upper``, ``evaluate``).
            rng: Generator or seed; the same seed gives bit-identical results.
            init: Warm start: seed solutions of shape (n_dims,) or (n_seeds, n_dims); batched
                also (n_batch, n_dims) or (n_batch, n_seeds, n_dims). Each seed (clipped to the
                box) is one particle; ``warm_fraction`` of the swarm is gaussian around them.
            repair: ``repair(X) -> X`` applied to every candidate before evaluation, in place
                or returning the repaired array (same shape as given to ``evaluate``). It must
                keep candidates inside the box.
            n_batch: Number of independent problems solved in lockstep (None: unbatched).
                If None: ``problem.n_batch`` if the problem has it, else ``len(problem.lower)``
                if the bounds are 2-D (n_batch, n_dims), else unbatched.

        Returns:
            A :class:`PSOResult`.
        """
        o = self.options
        if n_batch is None:
            n_batch = getattr(problem, "n_batch", None)
        if n_batch is None and np.ndim(problem.lower) == 2:
            n_batch = int(np.shape(problem.lower)[0])
        if n_batch is not None and (not isinstance(n_batch, (int, np.integer)) or n_batch < 1):
            raise ValueError(f"n_batch must be None or an int >= 1, got {n_batch!r}")
        n_obj = getattr(problem, "n_objectives", 1)
        if n_obj != 1:
            raise ValueError(f"PSO needs n_objectives == 1, got {n_obj}; use MOPSO")
        batched = n_batch is not None
        lower, upper = _bounds(problem, n_batch)
        B, D = lower.shape
        P = o.n_particles
        gen = as_generator(rng)
        draw = raw_drawer(gen)
        ws = self._workspace(B, P, D)
        X, V, PX, PF, PG, GX, GF, GG = ws.X, ws.V, ws.PX, ws.PF, ws.PG, ws.GX, ws.GF, ws.GG
        R = ws.R
        vmax = o.v_max * (upper - lower)

        # Cold particles start with a random velocity, seeds and their cloud at rest.
        _fill_initial(draw, X, V, lower, upper, vmax, init, o.warm_fraction, o.warm_spread, batched)
        PF.fill(np.inf)
        PG.fill(np.inf)
        GF.fill(np.inf)
        GG.fill(np.inf)
        PX[...] = X
        GX[...] = X[:, 0]

        Xv = X if batched else X[0]
        fshape = (B, P)
        n_f = B * P
        zeros = ws.zeros
        n_raw = _kernels.n_raw_pairs(B * P * D)
        # All random words of the solve in one call, in blocks of at most ~1 MB.
        block = max(1, min(o.max_iter, (1 << 17) // max(n_raw, 1)))
        raw_all = ws.no_raw
        c1, c2, tol = float(o.c1), float(o.c2), float(o.stall_tol)
        bounce = BOUND_VELOCITY[o.bound_velocity]
        hist = ws.hist
        stall_iters = o.stall_iters
        stalled = 0
        constrained = False
        step = _kernels.pso_step
        evaluate = problem.evaluate
        inertia = self._inertia

        def fg(out: Any) -> tuple[np.ndarray, np.ndarray]:
            nonlocal constrained
            if type(out) is tuple:
                F, G = out
                constrained = True
                G = np.ascontiguousarray(G, dtype=np.float64)
                if G.size != n_f:
                    raise ValueError(f"evaluate returned G of shape {G.shape}, expected {fshape}")
                G = G.reshape(fshape)
            else:
                F, G = out, zeros
            F = np.ascontiguousarray(F, dtype=np.float64)
            if F.size != n_f:
                raise ValueError(f"evaluate returned F of shape {F.shape}, expected {fshape}")
            return F.reshape(fshape), G

        if repair is not None:
            _repair(repair, Xv)
        F, G = fg(evaluate(Xv))
        n_iter = 0
        for t in range(o.max_iter):
            j = t % block
            if j == 0:
                raw_all = draw(n_raw * min(block, o.max_iter - t))
            n_imp = step(
                X, V, F, G, PX, PF, PG, GX, GF, GG, raw_all[j * n_raw : (j + 1) * n_raw], R,
                inertia[t], c1, c2, vmax, lower, upper, tol, bounce, True, True,
            )  # fmt: skip
            if hist is not None:
                hist[t] = GF
            if stall_iters is not None:
                stalled = 0 if n_imp else stalled + 1
                if stalled >= stall_iters:
                    break
            if repair is not None:
                _repair(repair, Xv)
            F, G = fg(evaluate(Xv))
            n_iter = t + 1
        else:
            step(
                X, V, F, G, PX, PF, PG, GX, GF, GG, ws.no_raw, R, 0.0, c1, c2, vmax, lower, upper,
                tol, bounce, True, False,
            )  # fmt: skip
            if hist is not None:
                hist[n_iter] = GF

        history = None
        if hist is not None:
            history = hist[: n_iter + 1].copy()
            if not batched:
                history = history[:, 0]
        g = GG.copy() if constrained else None
        if batched:
            return PSOResult(GX.copy(), GF.copy(), g, n_iter, P * (n_iter + 1), history)
        return PSOResult(
            GX[0].copy(),
            float(GF[0]),
            None if g is None else float(g[0]),
            n_iter,
            P * (n_iter + 1),
            history,
        )


def minimize_pso(
    problem: Any,
    lower: Any = None,
    upper: Any = None,
    *,
    options: PSOOptions | None = None,
    rng: np.random.Generator | int | None = None,
    init: Any = None,
    repair: RepairFn | None = None,
    n_batch: int | None = None,
) -> PSOResult:
    """Minimise a :class:`Problem`, or a callable ``f(X) -> F | (F, G)`` over ``[lower, upper]``.

    One-shot form of ``PSO(options).minimize(...)``; see :meth:`PSO.minimize` for the arguments.
    Use a :class:`PSO` instance in a control loop to reuse its work arrays.
    """
    return PSO(options).minimize(
        as_problem(problem, lower, upper, 1), rng=rng, init=init, repair=repair, n_batch=n_batch
    )
