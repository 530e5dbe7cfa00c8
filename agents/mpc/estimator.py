"""Each robot's estimate of its own pose under observation noise (odometry + a fixed gain).

With observation noise the observed own pose jumps by about its standard deviation at every
step, while a slow leader moves a millimetre: an NMPC that replans from the raw pose reacts to
every draw. The estimate here is the steady-state form of a Kalman filter on the unicycle: the
last estimate is moved along the exact arc of the velocity the robot reports as applied (its
wheel odometry, the observation's ``velocity`` field, actuation noise included) and then
``gain`` of the way towards the observed pose (heading innovation wrapped to (-pi, pi]). The
estimate's error is then about ``sqrt(gain / (2 - gain))`` of the observation noise. With odometry
this exact the Kalman gain is set by what the odometry misses, not by the actuation noise: 0.05
for about 0.5 mm per step against 1 cm of noise.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from agents.base import WorldView
from agents.mpc import _kernels as K

POSE_GAIN: float | None = None
"""Default ``pose_gain`` of the PSO / MOPSO / WS NMPC controllers: None, the raw pose (0.05 and
0.2 tracked closer but did not pass more item-4 episodes: ``docs/robustness.md``, sixth
session)."""
AGREE = 1e-6
"""Innovation [m, rad] below which the observed pose is taken as it is: it agrees with the
odometry to float32 rounding (no observation noise), so there is nothing to filter."""

__all__ = ["AGREE", "POSE_GAIN", "PoseEstimator", "check_pose_gain"]


def check_pose_gain(value: object) -> float | None:
    """Return ``value`` if it is None or a number in (0, 1], else raise naming ``pose_gain``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"pose_gain must be None or a number in (0, 1], got {value!r}")
    g = float(value)
    if not math.isfinite(g) or not 0.0 < g <= 1.0:
        raise ValueError(f"pose_gain must be None or in (0, 1], got {value!r}")
    return g


class PoseEstimator:
    """Filtered own poses of ``n`` robots: odometry prediction, then ``gain`` of the innovation.

    Args:
        gain: fraction of the innovation (observed minus predicted pose) taken per step, in
            (0, 1]; 1 returns the observation.
        wheel_base: the nominal wheel base [m] (the odometry's (v, omega) -> wheels -> arc
            round trip is exact for any wheel base).
        dt: the control period [s].
    """

    def __init__(self, *, gain: float, wheel_base: float, dt: float):
        g = check_pose_gain(gain)
        if g is None:
            raise ValueError("gain must be a number in (0, 1], got None")
        self.gain = g
        self.wheel_base = float(wheel_base)
        self.dt = float(dt)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate (the next observation is taken as it is)."""
        self._est: np.ndarray | None = None
        self._time: float | None = None

    def update(self, pose: np.ndarray, velocity: np.ndarray, time: float) -> np.ndarray:
        """The estimate ``(n, 3)`` after observing ``pose`` ``(n, 3)`` at ``time`` [s].

        ``velocity`` ``(n, 2)``: the (v [m/s], omega [rad/s]) applied since the last call
        (over ``round((time - last time) / dt)`` steps, at least one). The first call, a
        call whose time is not later than the last one (a new episode), and a robot whose
        observation agrees with the prediction to :data:`AGREE` return the observation.
        """
        obs = np.asarray(pose, dtype=np.float64)
        if self._est is None or self._time is None or time <= self._time:
            est = obs.copy()
        else:
            b = self.wheel_base
            v = np.asarray(velocity[:, 0], dtype=np.float64)
            om = np.asarray(velocity[:, 1], dtype=np.float64)
            steps = max(1, round((time - self._time) / self.dt))
            wheels = np.repeat(np.stack([v + 0.5 * b * om, v - 0.5 * b * om], axis=-1)[:, None],
                               steps, axis=1)
            pred = K.rollout(np.ascontiguousarray(self._est), np.ascontiguousarray(wheels), b,
                             self.dt)[:, -1]
            dxy = obs[:, :2] - pred[:, :2]
            dth = np.arctan2(np.sin(obs[:, 2] - pred[:, 2]), np.cos(obs[:, 2] - pred[:, 2]))
            est = pred.copy()
            est[:, :2] += self.gain * dxy
            est[:, 2] += self.gain * dth
            agree = (np.hypot(dxy[:, 0], dxy[:, 1]) < AGREE) & (np.abs(dth) < AGREE)
            est[agree] = obs[agree]
        self._est, self._time = est, float(time)
        return est.copy()

    def apply(self, world: WorldView) -> WorldView:
        """``world`` with each robot's own pose (and its own entry in ``others``) estimated."""
        est = self.update(world.pose, world.velocity, world.time)
        others = world.others
        if others is not None:
            others = others.copy()
            idx = np.arange(len(est))
            others[idx, idx] = est
        return dataclasses.replace(world, pose=est, others=others)
