"""Pareto utilities: dominance, non-dominated filtering, decision rules and hypervolume.

All objectives are minimised. Constraint violations ``G`` (>= 0, 0 feasible) give
feasibility-first dominance: a feasible point dominates an infeasible one, the smaller violation
dominates among infeasible ones, and Pareto dominance decides between equal violations.

Decision rules pick one index from a front ``F`` (n, n_obj). Each computes a score per member on
objectives normalised to ``[0, 1]`` by the front's ideal and nadir (or the ones passed), lowest
score wins. With ``previous`` (a decision vector) and ``X`` (the front's decision vectors), the
rule instead returns, among the members whose score is within ``tolerance`` of the best, the
one closest to ``previous`` in decision space: a stable pick for receding-horizon control
(see :func:`stable_compromise`).

API:
    - ``dominates(a, b, ga=None, gb=None)``, ``nondominated_mask(F, G=None)``
    - ``normalize(F, ideal=None, nadir=None)``
    - ``compromise``, ``knee``, ``weighted``, ``lexicographic``, ``stable_compromise``
    - ``hypervolume(F, ref)`` (moocore, or pymoo as fallback)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.optim import _kernels

__all__ = [
    "compromise",
    "dominates",
    "hypervolume",
    "knee",
    "lexicographic",
    "nondominated_mask",
    "normalize",
    "stable_compromise",
    "weighted",
]


def dominates(a: Any, b: Any, ga: Any = None, gb: Any = None) -> np.ndarray | bool:
    """Whether ``a`` dominates ``b`` (broadcast over leading axes; last axis = objectives).

    Args:
        a: Objective vectors (..., n_obj).
        b: Objective vectors (..., n_obj).
        ga: Constraint violations of ``a`` (...), optional (None: feasible).
        gb: Constraint violations of ``b`` (...), optional.

    Returns:
        Boolean (array) of the broadcast leading shape.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    pareto = np.all(a <= b, axis=-1) & np.any(a < b, axis=-1)
    if ga is None and gb is None:
        return pareto if pareto.ndim else bool(pareto)
    ga = np.zeros(a.shape[:-1]) if ga is None else np.maximum(np.asarray(ga, np.float64), 0.0)
    gb = np.zeros(b.shape[:-1]) if gb is None else np.maximum(np.asarray(gb, np.float64), 0.0)
    out = (ga < gb) | ((ga == gb) & pareto)
    return out if out.ndim else bool(out)


def nondominated_mask(F: Any, G: Any = None) -> np.ndarray:
    """Boolean mask of the rows of ``F`` (n, n_obj) that no other row dominates.

    Duplicated rows do not dominate each other, so all copies are kept. ``NaN`` rows are
    dominated by any row without NaN in that objective.
    """
    F = np.ascontiguousarray(F, dtype=np.float64)
    if F.ndim != 2:
        raise ValueError(f"F must have shape (n, n_obj), got {F.shape}")
    n = F.shape[0]
    G = np.zeros(n) if G is None else np.ascontiguousarray(G, dtype=np.float64).reshape(-1)
    if G.shape != (n,):
        raise ValueError(f"G must have shape ({n},), got {G.shape}")
    return _kernels.nondominated_mask(F, G)


def normalize(F: Any, ideal: Any = None, nadir: Any = None) -> np.ndarray:
    """Map each objective to ``(F - ideal) / (nadir - ideal)`` (constant objectives map to 0).

    ``ideal`` and ``nadir`` default to the per-objective minimum and maximum of ``F``.
    """
    F = np.asarray(F, dtype=np.float64)
    if F.ndim != 2 or F.shape[0] == 0:
        raise ValueError(f"F must have shape (n >= 1, n_obj), got {F.shape}")
    lo = F.min(axis=0) if ideal is None else np.asarray(ideal, dtype=np.float64)
    hi = F.max(axis=0) if nadir is None else np.asarray(nadir, dtype=np.float64)
    span = hi - lo
    span = np.where(span > 0.0, span, 1.0)
    return (F - lo) / span


def _pick(score: np.ndarray, X: Any, previous: Any, tolerance: float) -> int:
    """Argmin of ``score``, or the member nearest ``previous`` within ``tolerance`` of it."""
    if tolerance < 0.0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance}")
    best = int(np.argmin(score))
    if previous is None:
        return best
    if X is None:
        raise ValueError("previous needs X, the front's decision vectors (n, n_dims)")
    X = np.asarray(X, dtype=np.float64)
    prev = np.asarray(previous, dtype=np.float64).reshape(-1)
    if X.ndim != 2 or X.shape[0] != score.shape[0] or X.shape[1] != prev.shape[0]:
        raise ValueError(
            f"X must have shape ({score.shape[0]}, {prev.shape[0]}) to match F and previous, "
            f"got {X.shape}"
        )
    cand = np.flatnonzero(score <= score[best] + tolerance)
    dist = np.sum((X[cand] - prev) ** 2, axis=1)
    return int(cand[np.argmin(dist)])


def compromise(
    F: Any,
    *,
    X: Any = None,
    previous: Any = None,
    tolerance: float = 0.0,
    p: float = 2.0,
    ideal: Any = None,
    nadir: Any = None,
) -> int:
    """Index of the member closest (``p``-norm) to the utopia point in normalised objectives.

    Args:
        F: Front objective values (n, n_obj).
        X: Front decision vectors (n, n_dims); needed with ``previous``.
        previous: Decision vector of the previous pick; see the module docstring.
        tolerance: Score band (normalised distance) within which ``previous`` decides.
        p: Norm order, >= 1 (``np.inf`` for Chebyshev).
        ideal: Normalisation ideal point (default: front minimum).
        nadir: Normalisation nadir point (default: front maximum).
    """
    if not p >= 1.0:
        raise ValueError(f"p must be >= 1, got {p}")
    Z = normalize(F, ideal, nadir)
    score = np.linalg.norm(Z, ord=p, axis=1)
    return _pick(score, X, previous, tolerance)


def stable_compromise(
    F: Any,
    X: Any,
    previous: Any = None,
    *,
    tolerance: float = 0.05,
    ideal: Any = None,
    nadir: Any = None,
) -> int:
    """Compromise pick that prefers the member nearest ``previous`` among near-best ones.

    Among members whose normalised distance to utopia is within ``tolerance`` of the best, pick
    the one closest to ``previous`` in decision space; the plain compromise if ``previous`` is
    None.
    """
    return compromise(F, X=X, previous=previous, tolerance=tolerance, ideal=ideal, nadir=nadir)


def knee(
    F: Any,
    *,
    X: Any = None,
    previous: Any = None,
    tolerance: float = 0.0,
    ideal: Any = None,
    nadir: Any = None,
) -> int:
    """Knee point: the member farthest below the hyperplane through the front's extremes.

    In normalised objectives the extreme points (minimum of each objective) span a hyperplane
    ``n . z = 1``; the score is ``(n . z - 1) / |n|`` (most negative = knee). A degenerate set of
    extremes (singular, or a plane with a non-positive intercept) falls back to ``sum(z) = 1``.
    """
    Z = normalize(F, ideal, nadir)
    n_obj = Z.shape[1]
    ext = Z[[int(np.lexsort((Z.sum(axis=1), Z[:, m]))[0]) for m in range(n_obj)]]
    normal = np.ones(n_obj)
    try:
        sol = np.linalg.solve(ext, np.ones(n_obj))
        # A proper plane through the extremes has positive intercepts in normalised space.
        if np.all(np.isfinite(sol)) and np.all(sol > 0.0):
            normal = sol
    except np.linalg.LinAlgError:
        pass
    score = (Z @ normal - 1.0) / np.linalg.norm(normal)
    return _pick(score, X, previous, tolerance)


def weighted(
    F: Any,
    weights: Any,
    *,
    X: Any = None,
    previous: Any = None,
    tolerance: float = 0.0,
    rho: float = 1e-6,
    ideal: Any = None,
    nadir: Any = None,
) -> int:
    """Achievement scalarisation: ``max_m w_m z_m + rho * sum_m w_m z_m`` on normalised ``z``.

    A larger weight makes its objective matter more (its normalised value is penalised more).

    Args:
        F: Front objective values (n, n_obj).
        weights: Non-negative weights (n_obj,), not all zero.
        X: Front decision vectors; needed with ``previous``.
        previous: Previous decision vector; see the module docstring.
        tolerance: Score band within which ``previous`` decides.
        rho: Augmentation that breaks ties towards Pareto-optimal members, >= 0.
        ideal: Normalisation ideal point.
        nadir: Normalisation nadir point.
    """
    Z = normalize(F, ideal, nadir)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (Z.shape[1],) or np.any(w < 0) or not np.any(w > 0):
        raise ValueError(
            f"weights must be {Z.shape[1]} non-negative numbers, not all zero, got {weights!r}"
        )
    if rho < 0:
        raise ValueError(f"rho must be >= 0, got {rho}")
    wz = Z * w
    score = wz.max(axis=1) + rho * wz.sum(axis=1)
    return _pick(score, X, previous, tolerance)


def lexicographic(
    F: Any,
    order: int | Sequence[int],
    *,
    X: Any = None,
    previous: Any = None,
    tolerance: float = 0.0,
    ideal: Any = None,
    nadir: Any = None,
) -> int:
    """Objective ``order[0]`` first: best normalised value within ``tolerance``, then the rest.

    Among the members within ``tolerance`` of the best normalised value of the first objective,
    ``previous`` (if given) picks the nearest; otherwise the remaining objectives of ``order``,
    then all others in index order, break ties lexicographically.

    Args:
        F: Front objective values (n, n_obj).
        order: An objective index, or a priority sequence of indices.
        X: Front decision vectors; needed with ``previous``.
        previous: Previous decision vector.
        tolerance: Normalised band on the first objective.
        ideal: Normalisation ideal point.
        nadir: Normalisation nadir point.
    """
    Z = normalize(F, ideal, nadir)
    n_obj = Z.shape[1]
    seq = [order] if isinstance(order, (int, np.integer)) else list(order)
    if not seq or any(not (0 <= int(i) < n_obj) for i in seq) or len(set(seq)) != len(seq):
        raise ValueError(f"order must be distinct objective indices in [0, {n_obj}), got {order}")
    seq = [int(i) for i in seq] + [m for m in range(n_obj) if m not in seq]
    score = Z[:, seq[0]]
    if previous is not None:
        return _pick(score, X, previous, tolerance)
    if tolerance < 0.0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance}")
    cand = np.flatnonzero(score <= score.min() + tolerance)
    # np.lexsort's primary key is the last one: seq[1], then seq[2], ..., then seq[0].
    keys = [score[cand]] + [Z[cand, m] for m in reversed(seq[1:])]
    return int(cand[np.lexsort(keys)[0]])


def hypervolume(F: Any, ref: Any) -> float:
    """Hypervolume dominated by ``F`` (n, n_obj) up to ``ref`` (minimisation).

    Rows that do not strictly dominate ``ref`` contribute nothing. Uses ``moocore`` (preferred) or
    ``pymoo``; raises ImportError with an install hint if neither is available.
    """
    F = np.asarray(F, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64).reshape(-1)
    if F.ndim != 2 or F.shape[1] != ref.shape[0]:
        raise ValueError(f"F must have shape (n, {ref.shape[0]}) to match ref, got {F.shape}")
    F = F[np.all(F < ref, axis=1)]
    if F.shape[0] == 0:
        return 0.0
    try:
        import moocore
    except ImportError:
        moocore = None
    if moocore is not None:
        return float(moocore.hypervolume(F, ref=ref))
    try:
        from pymoo.indicators.hv import HV
    except ImportError:
        raise ImportError(
            'hypervolume needs moocore (or pymoo): pip install moocore  (or "robotenv[dev]")'
        ) from None
    return float(HV(ref_point=ref)(F))
