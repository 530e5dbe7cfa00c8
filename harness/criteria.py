"""What counts as a successful episode, in one place, and the interval reported with a rate.

:class:`SuccessCriteria` holds the thresholds of issue #10 ("no contact, no standstill over
3 s, worst robot's settled RMSE <= 0.2 m"); :meth:`SuccessCriteria.judge` turns a recorded
:class:`~robotenv.metrics.Episode` into a :class:`Verdict` that names every cause of failure.
Every report of success rates (the suite tables, the robustness sweeps, the robust
controllers' checks) uses these, so the definition cannot drift between them.
:func:`wilson_interval` is the confidence interval of a success rate over episodes.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

import numpy as np

from robotenv import metrics
from robotenv.metrics import Episode

__all__ = ["CAUSES", "DEFAULT_CRITERIA", "SuccessCriteria", "Verdict", "wilson_interval"]

CAUSES = ("contact", "standstill", "rmse")
"""Failure causes, in the order they are reported: a contact, a standstill too long, tracking
not good enough after settling. An episode can fail for several at once."""


@dataclass(frozen=True)
class Verdict:
    """The measured quantities of one episode and whether it passed :class:`SuccessCriteria`."""

    success: bool
    """True if no cause of failure applies."""
    causes: tuple[str, ...]
    """The failure causes that apply (a subset of :data:`CAUSES`, in that order)."""
    robot_contacts: int
    """Robot-robot contact events (:func:`robotenv.metrics.collisions`)."""
    obstacle_contacts: int
    """Robot-obstacle contact events (moving obstacles where they were at each sample)."""
    longest_standstill_s: float
    """Longest time any robot stood still (:func:`robotenv.metrics.longest_standstill`) [s]."""
    worst_settled_rmse_m: float
    """Largest per-robot tracking RMSE after the settling time [m] (NaN: nothing after it)."""
    settling_time_s: float
    """The settling time used [s]."""

    @property
    def contacts(self) -> int:
        """All contact events, robot-robot and robot-obstacle."""
        return self.robot_contacts + self.obstacle_contacts


@dataclass(frozen=True)
class SuccessCriteria:
    """Thresholds of a successful episode (defaults: issue #10, items 3 and 4).

    An episode succeeds when it has at most :attr:`max_contacts` contact events, no robot
    stands still for longer than :attr:`max_standstill_s`, and every robot's tracking RMSE
    after the settling time is at most :attr:`max_settled_rmse_m`.
    """

    max_contacts: int = 0
    """Largest number of contact events (robot-robot plus robot-obstacle) allowed; issue #10
    asks for "no contact" (item 3) and "0 contacts" (item 4)."""
    max_standstill_s: float = 3.0
    """Longest standstill allowed for any robot [s]; issue #10: "no standstill over 3 s" (a
    robot that waits longer has stalled, the failure the issue opens with: 2.5-6 s waits)."""
    max_settled_rmse_m: float = 0.2
    """Largest settled tracking RMSE allowed for the worst robot [m]; issue #10: "worst
    robot's settled RMSE <= 0.2 m" (about twice the 0.095-0.101 m the controllers reach on
    ``paper``)."""
    standstill_speed: float = metrics.DEFAULT_STANDSTILL_SPEED
    """A robot stands still while its applied speed, or its net speed over every
    :attr:`standstill_averaging_s` window, is below this [m/s] and its leader's is not; the
    metrics' definition (:func:`robotenv.metrics.standstills`)."""
    standstill_averaging_s: float = metrics.DEFAULT_STANDSTILL_AVERAGING
    """Window of the net-speed test of a standstill [s]
    (:data:`robotenv.metrics.DEFAULT_STANDSTILL_AVERAGING`)."""
    standstill_pace: float = metrics.DEFAULT_STANDSTILL_PACE
    """A robot that moves at least this fraction of its leader's distance is not standing
    still, however slow both are [-] (:data:`robotenv.metrics.DEFAULT_STANDSTILL_PACE`); 1:
    the measure of the reports before the sixth session."""
    settling_fraction: float = metrics.DEFAULT_SETTLING_FRACTION
    """The settled RMSE counts samples after this fraction of the episode [-]; the metrics'
    default (:data:`robotenv.metrics.DEFAULT_SETTLING_FRACTION`, 10 %)."""

    def __post_init__(self) -> None:
        if isinstance(self.max_contacts, bool) or not isinstance(self.max_contacts, int) \
                or self.max_contacts < 0:
            raise ValueError(f"SuccessCriteria.max_contacts must be an int >= 0, got "
                             f"{self.max_contacts!r}")
        for name in ("max_standstill_s", "max_settled_rmse_m", "standstill_speed"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"SuccessCriteria.{name} must be a finite number >= 0, got "
                                 f"{v!r}")
        v = self.standstill_averaging_s
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"SuccessCriteria.standstill_averaging_s must be a finite number "
                             f"> 0, got {v!r}")
        v = self.standstill_pace
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 1:
            raise ValueError(f"SuccessCriteria.standstill_pace must be in (0, 1], got {v!r}")
        f = self.settling_fraction
        if not isinstance(f, (int, float)) or not 0 <= f < 1:
            raise ValueError(f"SuccessCriteria.settling_fraction must be in [0, 1), got {f!r}")

    def describe(self) -> str:
        """The definition in one sentence (for report headers)."""
        return (f"at most {self.max_contacts} contacts (robot-robot or "
                f"robot-obstacle), no standstill (applied speed, or net speed over every "
                f"{self.standstill_averaging_s:g} s, below {self.standstill_speed:g} m/s while "
                f"its leader's is not, and below {self.standstill_pace:g} of its leader's) "
                f"longer "
                f"than {self.max_standstill_s:g} s, and every robot's settled tracking RMSE "
                f"(after the first {self.settling_fraction:.0%} of the episode) <= "
                f"{self.max_settled_rmse_m:g} m")

    def settling_time(self, ep: Episode, settling_time: float | None = None) -> float:
        """``settling_time`` if given, else :attr:`settling_fraction` of the episode [s]."""
        if settling_time is not None:
            return metrics.resolve_settling_time(ep, settling_time)
        return self.settling_fraction * ep.duration

    def judge(self, ep: Episode, settling_time: float | None = None) -> Verdict:
        """Measure ``ep`` and check it against the thresholds."""
        settle = self.settling_time(ep, settling_time)
        col = metrics.collisions(ep)
        still = float(np.max(metrics.longest_standstill(
            ep, self.standstill_speed, averaging=self.standstill_averaging_s,
            pace=self.standstill_pace)))
        rmse = metrics.tracking_rmse(ep, settle)
        worst = float(np.max(rmse)) if not np.all(np.isnan(rmse)) else math.nan
        return self.verdict(robot_contacts=int(col["robot"]),
                            obstacle_contacts=int(col["obstacle"]),
                            longest_standstill_s=still, worst_settled_rmse_m=worst,
                            settling_time_s=settle)

    def verdict(self, *, robot_contacts: int, obstacle_contacts: int,
                longest_standstill_s: float, worst_settled_rmse_m: float,
                settling_time_s: float = math.nan) -> Verdict:
        """The verdict on already measured quantities (an RMSE of NaN fails: nothing settled)."""
        causes = []
        if robot_contacts + obstacle_contacts > self.max_contacts:
            causes.append("contact")
        if longest_standstill_s > self.max_standstill_s + 1e-9:
            causes.append("standstill")
        if not (worst_settled_rmse_m <= self.max_settled_rmse_m):  # NaN fails too
            causes.append("rmse")
        return Verdict(not causes, tuple(causes), int(robot_contacts), int(obstacle_contacts),
                       float(longest_standstill_s), float(worst_settled_rmse_m),
                       float(settling_time_s))


DEFAULT_CRITERIA = SuccessCriteria()
"""The criteria of issue #10."""


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a success rate ``successes / n``.

    ``(p + z^2/2n -+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)`` with ``z`` the
    two-sided normal quantile of ``confidence``; unlike the normal (Wald) interval it stays in
    [0, 1] and is not empty at 0 or n successes. ``n = 0`` gives ``(0, 1)`` (nothing known).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be an int >= 0, got {n!r}")
    if isinstance(successes, bool) or not isinstance(successes, (int, np.integer)) \
            or not 0 <= successes <= n:
        raise ValueError(f"successes must be an int in [0, n={n}], got {successes!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if n == 0:
        return 0.0, 1.0
    z = statistics.NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    if successes == 0:
        lo = 0.0
    if successes == n:
        hi = 1.0
    return lo, hi
