"""Intervals over episodes and the three-way verdict of a check against a threshold.

:func:`bootstrap_ci` (percentile bootstrap of a statistic over episodes, seeded),
:func:`wilson_interval` (a rate; the one of :mod:`harness.criteria`) and :func:`verdict`:
"holds" only when the whole interval is on the claim's side of the threshold, "does not hold"
when it is wholly on the other side, else "inconclusive". Used by :mod:`harness.paper`; pure
functions of their arguments.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from harness.criteria import wilson_interval  # the one Wilson interval (also for success rates)

__all__ = ["STATISTICS", "VERDICTS", "bootstrap_ci", "cluster_rate_ci", "statistic", "verdict",
           "wilson_interval"]

VERDICTS = ("holds", "does not hold", "inconclusive")
"""The possible verdicts of a check."""

_STATS: dict[str, Callable[..., np.ndarray]] = {
    "mean": np.mean, "median": np.median, "min": np.min, "max": np.max}
STATISTICS = tuple(_STATS)
"""The statistics :func:`bootstrap_ci` knows."""


def statistic(values: Sequence[float] | np.ndarray, name: str = "mean") -> float:
    """``name`` (one of :data:`STATISTICS`) of ``values``."""
    if name not in _STATS:
        raise ValueError(f"statistic must be one of {STATISTICS}, got {name!r}")
    return float(_STATS[name](np.asarray(values, dtype=np.float64)))


def _check_resampling(resamples: int, level: float) -> None:
    """The checks every bootstrap here shares."""
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 1:
        raise ValueError(f"resamples must be an int >= 1, got {resamples!r}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    statistic: str = "mean",
    *,
    resamples: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over the episodes' ``values``.

    ``resamples`` resamples of the values with replacement (drawn from
    ``numpy.random.default_rng(seed)``); the interval is the ``(1 - level) / 2`` and
    ``(1 + level) / 2`` quantiles of the statistic over them, read off the order statistics
    (``method="inverted_cdf"``, so infinite values stay usable). For the worst case (``min`` or
    ``max``) the interval has the observed worst case at its end once there are a handful of
    episodes. One value gives ``(v, v)``.
    """
    if statistic not in _STATS:
        raise ValueError(f"statistic must be one of {sorted(_STATS)}, got {statistic!r}")
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or not len(x):
        raise ValueError(f"values must be a non-empty 1-D sequence, got shape {x.shape}")
    if np.isnan(x).any():
        raise ValueError("values must not contain NaN")
    _check_resampling(resamples, level)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x), size=(resamples, len(x)))
    with np.errstate(invalid="ignore"):
        stats = _STATS[statistic](x[idx], axis=1)
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2], method="inverted_cdf")
    return float(lo), float(hi)


def cluster_rate_ci(
    successes: Sequence[int] | np.ndarray,
    trials: Sequence[int] | np.ndarray,
    *,
    resamples: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float]:
    """Percentile bootstrap interval of a pooled success rate, resampling whole clusters.

    ``successes[c]`` of ``trials[c]`` in cluster ``c`` (a scenario, whose seeds are
    correlated: a scenario that fails tends to fail for every seed). Each resample draws the
    clusters with replacement and pools them, so the interval reflects how many *scenarios*
    the rate rests on; with one trial per cluster it is the ordinary bootstrap of the rate.
    Clusters without a trial are dropped; none at all gives ``(nan, nan)``.
    """
    k = np.asarray(successes, dtype=np.float64)
    n = np.asarray(trials, dtype=np.float64)
    if k.shape != n.shape or k.ndim != 1:
        raise ValueError(f"successes and trials must be 1-D of one length, got {k.shape} and "
                         f"{n.shape}")
    if np.any(n < 0) or np.any(k < 0) or np.any(k > n) or not np.all(np.isfinite(n)):
        raise ValueError("trials must be finite and >= 0, with 0 <= successes <= trials")
    _check_resampling(resamples, level)
    keep = n > 0
    k, n = k[keep], n[keep]
    if not len(n):
        return math.nan, math.nan
    idx = np.random.default_rng(seed).integers(0, len(n), size=(resamples, len(n)))
    rates = k[idx].sum(axis=1) / n[idx].sum(axis=1)
    lo, hi = np.quantile(rates, [(1 - level) / 2, (1 + level) / 2], method="inverted_cdf")
    return float(lo), float(hi)


_OPS = ("<", "<=", ">", ">=")


def verdict(ci95: tuple[float, float] | None, op: str, threshold: float) -> str:
    """The verdict of a check from the interval of its statistic.

    "holds" if every point of ``ci95`` satisfies ``value op threshold``, "does not hold" if
    none does, else (or without an interval) "inconclusive".
    """
    if op not in _OPS:
        raise ValueError(f"op must be one of {_OPS}, got {op!r}")
    if ci95 is None:
        return "inconclusive"
    lo, hi = float(ci95[0]), float(ci95[1])
    if lo > hi:
        raise ValueError(f"ci95 must be (low, high) with low <= high, got {ci95!r}")
    ok = {"<": lambda x: x < threshold, "<=": lambda x: x <= threshold,
          ">": lambda x: x > threshold, ">=": lambda x: x >= threshold}[op]
    # the interval is convex and the condition a half-line: its ends decide
    if ok(lo) and ok(hi):
        return "holds"
    if not ok(lo) and not ok(hi):
        return "does not hold"
    return "inconclusive"
