"""Differential-drive kinematics (paper eqs. (11)-(16)): pure functions batched over leading axes.

The environment steps with these functions and the MPC agents predict with them (or with a
compiled twin that the tests prove equal), so there is one model in the project.

State ``(x, y, theta)``, control ``(v_r, v_l)`` (right and left wheel speeds). With wheel base
``b``: ``v = (v_r + v_l) / 2`` and ``omega = (v_r - v_l) / b``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "Saturation",
    "body_to_wheels",
    "integrate",
    "rollout",
    "saturate",
    "step",
    "wheels_to_body",
]


def wheels_to_body(wheels: np.ndarray, wheel_base: float) -> tuple[np.ndarray, np.ndarray]:
    """Map wheel speeds ``(..., 2)`` = (v_r, v_l) to forward speed and angular rate."""
    w = np.asarray(wheels, dtype=np.float64)
    return 0.5 * (w[..., 0] + w[..., 1]), (w[..., 0] - w[..., 1]) / wheel_base


def body_to_wheels(v: np.ndarray, omega: np.ndarray, wheel_base: float) -> np.ndarray:
    """Inverse of :func:`wheels_to_body`: ``(..., 2)`` wheel speeds (v_r, v_l)."""
    half = 0.5 * wheel_base * np.asarray(omega, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v + half, v - half], axis=-1)


class Saturation(NamedTuple):
    """Result of :func:`saturate`: the feasible wheel speeds and how much was cut."""

    wheels: np.ndarray
    """Feasible wheel speeds ``(..., 2)``."""
    wheel_excess: np.ndarray
    """Largest amount a requested wheel speed exceeded the limit, ``(...)`` [m/s] (0 if none)."""
    omega_excess: np.ndarray
    """Amount the angular rate exceeded its limit after wheel clipping, ``(...)`` [rad/s]."""


def saturate(
    wheels: np.ndarray, wheel_base: float, max_wheel_speed: float, max_angular_rate: float
) -> Saturation:
    """Project requested wheel speeds onto the feasible set of eqs. (15)-(16).

    Each wheel is clipped to ``[-max_wheel_speed, max_wheel_speed]``; then, if the angular rate
    still exceeds ``max_angular_rate``, it is clipped while the forward speed is kept. Keeping
    ``v`` and shrinking ``|omega|`` cannot push a wheel back out of range, so the result always
    satisfies both limits. Feasible inputs are returned unchanged.
    """
    w = np.asarray(wheels, dtype=np.float64)
    clipped = np.clip(w, -max_wheel_speed, max_wheel_speed)
    wheel_excess = np.max(np.abs(w - clipped), axis=-1)
    v, omega = wheels_to_body(clipped, wheel_base)
    omega_c = np.clip(omega, -max_angular_rate, max_angular_rate)
    omega_excess = np.abs(omega - omega_c)
    out = np.where((omega_excess > 0)[..., None], body_to_wheels(v, omega_c, wheel_base), clipped)
    return Saturation(out, wheel_excess, omega_excess)


def integrate(state: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Exact unicycle motion over ``dt`` with constant ``v`` and ``omega``.

    The robot moves on a circular arc; its chord has length ``v dt sinc(omega dt / 2)`` and
    points along the mean heading ``theta + omega dt / 2``. Written with ``sinc`` the formula is
    exact for every ``omega`` and reduces to the straight line at ``omega = 0`` without any
    division by zero. Heading is not wrapped.

    Args:
        state: ``(..., 3)`` poses (x, y, theta).
        v: forward speeds broadcastable to ``state[..., 0]``.
        omega: angular rates broadcastable to ``state[..., 0]``.
        dt: duration [s].

    Returns:
        ``(..., 3)`` poses after ``dt``.
    """
    s = np.asarray(state, dtype=np.float64)
    half = 0.5 * np.asarray(omega, dtype=np.float64) * dt
    chord = np.asarray(v, dtype=np.float64) * dt * np.sinc(half / np.pi)
    mid = s[..., 2] + half
    out = np.empty(np.broadcast_shapes(s.shape, chord.shape + (3,)), dtype=np.float64)
    out[..., 0] = s[..., 0] + chord * np.cos(mid)
    out[..., 1] = s[..., 1] + chord * np.sin(mid)
    out[..., 2] = s[..., 2] + 2.0 * half
    return out


def step(state: np.ndarray, wheels: np.ndarray, wheel_base: float, dt: float) -> np.ndarray:
    """One step of eqs. (11)-(13) with wheel speeds ``(..., 2)`` held for ``dt`` (no saturation)."""
    v, omega = wheels_to_body(wheels, wheel_base)
    return integrate(state, v, omega, dt)


def rollout(state: np.ndarray, wheels: np.ndarray, wheel_base: float, dt: float) -> np.ndarray:
    """Predict poses under a control sequence.

    Args:
        state: ``(..., 3)`` initial poses.
        wheels: ``(..., N, 2)`` wheel speeds for N steps (leading axes broadcast with state's).
        wheel_base: b [m].
        dt: step [s].

    Returns:
        ``(..., N, 3)`` poses after each of the N steps.
    """
    w = np.asarray(wheels, dtype=np.float64)
    v, omega = wheels_to_body(w, wheel_base)
    half = 0.5 * omega * dt
    theta0 = np.asarray(state, dtype=np.float64)[..., 2:3]
    theta = theta0 + np.cumsum(2.0 * half, axis=-1)
    mid = theta - half
    chord = v * dt * np.sinc(half / np.pi)
    s = np.asarray(state, dtype=np.float64)
    x = s[..., 0:1] + np.cumsum(chord * np.cos(mid), axis=-1)
    y = s[..., 1:2] + np.cumsum(chord * np.sin(mid), axis=-1)
    return np.stack(np.broadcast_arrays(x, y, theta), axis=-1)
