"""A classical kinematic tracking law: Kanayama et al. (1990), with wheel-speed saturation.

Y. Kanayama, Y. Kimura, F. Miyazaki and T. Noguchi, "A stable tracking control method for an
autonomous mobile robot", Proc. IEEE International Conference on Robotics and Automation, 1990,
pp. 384-389.

The law feeds back the reference pose expressed in the robot frame,

    e_x     =  cos(theta) (x_r - x) + sin(theta) (y_r - y)
    e_y     = -sin(theta) (x_r - x) + cos(theta) (y_r - y)
    e_theta =  wrap(theta_r - theta)

    v     = v_r cos(e_theta) + k_x e_x
    omega = omega_r + v_r (k_y e_y + k_theta sin(e_theta))

where ``(x_r, y_r, theta_r)`` is the virtual leader's pose, ``v_r`` its speed and ``omega_r``
its angular rate (speed times the curvature of the Lissajous curve, computed analytically). The
result is mapped to wheel speeds and projected onto the feasible set with
:func:`robotenv.dynamics.saturate`, so the requested action never exceeds a limit. There is no
obstacle or collision avoidance: this is the floor every MPC agent must beat on safety.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from agents.base import Controller, StepResult, read_world
from robotenv import dynamics
from robotenv.leaders import LeaderParams, reference
from robotenv.scenario import Scenario

__all__ = ["KanayamaTracker", "leader_angular_rate"]


def leader_angular_rate(leaders: LeaderParams, t: float | np.ndarray) -> np.ndarray:
    """Angular rate of each Lissajous leader's heading at ``t`` [rad/s], shape ``(..., n)``.

    ``omega_r = (x' y'' - y' x'') / (x'^2 + y'^2)``, with the derivatives of
    ``x = cx + ax cos(w0 t + phase)`` and ``y = cy + ay sin(ratio w0 t + phase)``; 0 where the
    leader is (numerically) at rest.
    """
    t = np.asarray(t, dtype=np.float64)
    ax_arg = leaders.w0 * t + leaders.phase
    wy = leaders.ratio * leaders.w0
    ay_arg = wy * t + leaders.phase
    dx = -leaders.ax * leaders.w0 * np.sin(ax_arg)
    dy = leaders.ay * wy * np.cos(ay_arg)
    ddx = -leaders.ax * leaders.w0**2 * np.cos(ax_arg)
    ddy = -leaders.ay * wy**2 * np.sin(ay_arg)
    speed2 = dx * dx + dy * dy
    safe = np.where(speed2 > 1e-18, speed2, 1.0)
    return np.where(speed2 > 1e-18, (dx * ddy - dy * ddx) / safe, 0.0)


class KanayamaTracker(Controller):
    """Kanayama et al. (1990) tracking law for every robot, saturated to the wheel limits.

    Args:
        scenario: preset name, TOML path or :class:`~robotenv.scenario.Scenario`.
        kx: gain on the along-track error ``e_x`` [1/s].
        ky: gain on the cross-track error ``e_y`` [1/m^2].
        ktheta: gain on the heading error ``sin(e_theta)`` [1/m].
        seed: accepted for interface uniformity; the law is deterministic.

    The defaults are Kanayama's gains converted to metres (``k_y = k_theta^2 / 4`` gives a
    critically damped linearised cross-track error), with ``k_x`` halved so that
    ``k_x dt = 0.5`` stays well inside the discrete-time stability bound at ``dt = 0.1 s``.
    """

    name = "tracker"

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        kx: float = 5.0,
        ky: float = 64.0,
        ktheta: float = 16.0,
        seed: int | None = None,
    ):
        super().__init__(scenario)
        for name, value in (("kx", kx), ("ky", ky), ("ktheta", ktheta)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"KanayamaTracker {name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"KanayamaTracker {name} must be finite and > 0, got {value!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"KanayamaTracker seed must be an int or None, got {seed!r}")
        self.kx = float(kx)
        self.ky = float(ky)
        self.ktheta = float(ktheta)
        self._leaders = LeaderParams(self.scenario.leaders)

    def act(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]] | None = None
    ) -> dict[str, np.ndarray]:
        """Return the saturated Kanayama wheel speeds for every robot."""
        t0 = time.perf_counter()
        sc = self.scenario
        world = read_world(observations, infos, sc, self.layout)
        self._leaders.phase = world.phases
        pos, vel, heading = reference(self._leaders, world.time)
        v_r = np.hypot(vel[:, 0], vel[:, 1])
        omega_r = leader_angular_rate(self._leaders, world.time)
        x, y, th = world.pose[:, 0], world.pose[:, 1], world.pose[:, 2]
        c, s = np.cos(th), np.sin(th)
        dx, dy = pos[:, 0] - x, pos[:, 1] - y
        e_x = c * dx + s * dy
        e_y = -s * dx + c * dy
        e_th = np.angle(np.exp(1j * (heading - th)))
        v = v_r * np.cos(e_th) + self.kx * e_x
        omega = omega_r + v_r * (self.ky * e_y + self.ktheta * np.sin(e_th))
        rb = sc.robot
        wheels = dynamics.body_to_wheels(v, omega, rb.wheel_base)
        # a hair inside the limits, so that the float32 action the env receives is feasible too
        shrink = 1.0 - 1e-6
        wheels = dynamics.saturate(
            wheels, rb.wheel_base, rb.max_wheel_speed * shrink, rb.max_angular_rate * shrink
        ).wheels
        actions = self._actions_dict(wheels)
        # the env receives float32: report exactly what is sent
        sent = np.stack([actions[a] for a in self.agents]).astype(np.float64)
        self.last_result = StepResult(
            actions=sent,
            solve_time=time.perf_counter() - t0,
            extra={"error_robot_frame": np.column_stack([e_x, e_y, e_th])},
        )
        return actions
