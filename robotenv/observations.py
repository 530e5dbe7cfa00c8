"""The per-agent observation vector: a documented, named layout and its decoder.

Every quantity is in the world frame (metres, seconds, radians) so that a model-predictive
controller can act from observations alone: own absolute pose and time, the own leader's phase
(from which, with the scenario's ``w0``, its whole future is known), the other robots' poses and
velocities, and the nearest obstacles with their velocities.

With :class:`~robotenv.scenario.Disturbances` on, every field is computed from what the robot
observes (its noisy own pose; the last received, noisy poses of the others), not the truth.

For robot ``i`` with ``n`` robots, ``K = scenario.n_lookahead``, ``M = scenario.n_obstacle_obs``
and ``R = scenario.n_robot_obs``:

=====================  ==========  =============================================================
field                  size        meaning [unit]
=====================  ==========  =============================================================
``pose``               4           own x [m], y [m], cos(theta), sin(theta)
``velocity``           2           own forward speed v [m/s] and angular rate omega [rad/s]
                                   applied in the last step (0 after reset)
``time``               1           time since reset t [s]
``leader_phase``       2           cos, sin of the own leader's x-argument ``w0 t + phase``
``leader_rel``         2           own leader's position minus own position [m]
``leader_vel``         2           own leader's velocity [m/s]
``lookahead``          2K          leader position at ``t + k * lookahead_dt`` (k = 1..K)
                                   minus own position [m]
``others``             6(n-1)      ``R = None`` (default): for every other robot j (in agent
                                   order, skipping i): x_j - x, y_j - y [m], cos, sin of
                                   theta_j, velocity vx_j, vy_j [m/s]
                       or 7R       ``R`` an int: the R nearest other robots by centre distance
                                   (nearest first, ties in agent order), each the six values
                                   above and present (1) or padding (0, with every field 0);
                                   the same size for any number of robots
``obstacles``          6M          nearest obstacles by clearance (at their current centres):
                                   centre minus own position (dx, dy) [m], the obstacle's
                                   velocity (vx, vy) [m/s] (0 for static ones), radius [m],
                                   present (1) or padding (0, with every field 0)
=====================  ==========  =============================================================
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from robotenv.scenario import Scenario

__all__ = ["ObservationLayout"]


class ObservationLayout:
    """Slices of the named fields in one observation vector for a scenario.

    Example:
        >>> layout = ObservationLayout(scenario)
        >>> fields = layout.decode(obs)           # dict of named arrays
        >>> fields["others"].shape                # (n - 1, 6), or (R, 7) with n_robot_obs = R
        >>> fields["obstacles"].shape             # (M, 6): dx, dy, vx, vy, radius, present
    """

    def __init__(self, scenario: Scenario):
        n, k, m = scenario.n_robots, scenario.n_lookahead, scenario.n_obstacle_obs
        r = scenario.n_robot_obs
        self.shapes: dict[str, tuple[int, ...]] = {
            "pose": (4,),
            "velocity": (2,),
            "time": (1,),
            "leader_phase": (2,),
            "leader_rel": (2,),
            "leader_vel": (2,),
            "lookahead": (k, 2),
            "others": (n - 1, 6) if r is None else (r, 7),
            "obstacles": (m, 6),
        }
        self.slices: dict[str, slice] = {}
        start = 0
        for name, shape in self.shapes.items():
            size = int(np.prod(shape))
            self.slices[name] = slice(start, start + size)
            start += size
        self.size: int = start
        """Length of the observation vector."""

    def decode(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Split an observation ``(..., size)`` into its named fields (views, not copies)."""
        obs = np.asarray(obs)
        if obs.shape[-1] != self.size:
            raise ValueError(
                f"observation has length {obs.shape[-1]}, this layout expects {self.size}"
            )
        lead = obs.shape[:-1]
        return {
            name: obs[..., self.slices[name]].reshape(lead + shape)
            for name, shape in self.shapes.items()
        }

    def encode(self, fields: Mapping[str, np.ndarray]) -> np.ndarray:
        """Inverse of :meth:`decode` for one observation (float32)."""
        out = np.zeros(self.size, dtype=np.float32)
        for name, sl in self.slices.items():
            out[sl] = np.asarray(fields[name], dtype=np.float32).ravel()
        return out

    def names(self) -> list[str]:
        """Field names in layout order."""
        return list(self.shapes)
