"""Virtual leaders: the reference position, velocity and heading as pure functions of time."""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction

import numpy as np

from robotenv.scenario import Lissajous

__all__ = ["LeaderParams", "closed_period", "reference"]


class LeaderParams:
    """The parameters of several Lissajous leaders as arrays, for batched evaluation.

    Attributes are ``(n,)`` float arrays: ``w0, phase, ax, ay, ratio, cx, cy``.
    """

    __slots__ = ("ax", "ay", "cx", "cy", "phase", "ratio", "w0")

    def __init__(self, leaders: Sequence[Lissajous]):
        for name in self.__slots__:
            setattr(self, name, np.array([getattr(lead, name) for lead in leaders], float))

    def __getstate__(self):
        return {k: getattr(self, k) for k in self.__slots__}

    def __setstate__(self, state):
        for k, v in state.items():
            setattr(self, k, v)


def reference(
    leaders: LeaderParams | Sequence[Lissajous], t: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and heading of every leader at times ``t``.

    ``x = cx + ax cos(w0 t + phase)``, ``y = cy + ay sin(ratio w0 t + phase)``.

    Args:
        leaders: n leaders (or their :class:`LeaderParams`).
        t: times [s] of any shape ``T``, broadcast against the leader axis as ``(..., n)``;
            pass ``t[..., None]`` to get one value per leader for each time.

    Returns:
        ``pos (..., n, 2)``, ``vel (..., n, 2)``, ``heading (..., n)`` where heading is the
        direction of the velocity [rad].
    """
    p = leaders if isinstance(leaders, LeaderParams) else LeaderParams(leaders)
    t = np.asarray(t, dtype=np.float64)
    ax_arg = p.w0 * t + p.phase
    ay_arg = p.ratio * p.w0 * t + p.phase
    pos = np.stack([p.cx + p.ax * np.cos(ax_arg), p.cy + p.ay * np.sin(ay_arg)], axis=-1)
    vel = np.stack([-p.ax * p.w0 * np.sin(ax_arg), p.ay * p.ratio * p.w0 * np.cos(ay_arg)], axis=-1)
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    return pos, vel, heading


def closed_period(lead: Lissajous, max_denominator: int = 16) -> float:
    """Time after which the curve closes [s]: ``2 pi q / w0`` for ``ratio = p / q`` in lowest terms.

    The x component repeats every ``2 pi / w0``; with ratio 1.5 = 3/2 the whole curve needs two
    of those. Irrational ratios are approximated with denominators up to ``max_denominator``.
    """
    q = Fraction(float(lead.ratio)).limit_denominator(max_denominator).denominator
    return 2.0 * math.pi * q / lead.w0
