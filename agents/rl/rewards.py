"""A training reward for RL, as a PettingZoo wrapper: the environment's reward stays the task's.

Why the env's reward is not trained on directly: it is always negative,
``-(|e|^2 + 0.01 |u|^2 + prox + 10 coll)``, and with ``collision_mode="terminate"`` a collision
ends the episode. Early in training, when the tracking error is large, crashing at once (-10)
costs less than living out a lap of errors (about -1 per step for 314 steps), so a policy
learns to crash. And its proximity term is tiny next to the tracking term (at most 0.0025 per
step at obstacle contact, 0.02 at robot contact), while both leaders run straight through the
obstacles and meet head-on: the only signal that keeps a robot off an obstacle is the cliff of
the collision, and policies learn to skim obstacles and collide now and then.

:class:`ShapedReward` is, per robot and step,

``r = alive_bonus - min(cost, alive_bonus) - collision * coll``

``cost = tracking * min(|e|, cap)^2 + tracking_abs * min(|e|, cap) + effort * |u|^2
+ clearance * (i_obs^2 + i_rob^2)``

* ``e`` the distance to the own leader, capped at ``error_cap``; the linear term keeps a slope
  at zero error, where the quadratic one has gone flat;
* ``u`` the applied wheel speeds;
* ``i_obs = max(0, 1 - c / obstacle_buffer)`` with ``c`` the air gap to the nearest obstacle
  (1 at contact, 0 beyond the buffer), and ``i_rob = max(0, (robot_buffer - d) /
  (robot_buffer - 2 r))`` with ``d`` the distance to the nearest robot and ``r`` the body
  radius (1 at contact, 0 beyond the buffer);
* ``coll`` 1 in contact.

Every step survived is worth at least 0 and ending the episode forfeits the bonus of every step
left, so surviving always pays. The task's reward is kept in ``infos[agent]["env_reward"]``, so
monitoring can report both.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

__all__ = ["ShapedReward", "ShapedRewardWrapper"]


@dataclass(frozen=True)
class ShapedReward:
    """Weights of the training reward (see the module docstring for the formula)."""

    alive_bonus: float = 4.5
    """Reward for every step survived, before costs; the step cost is capped at it."""
    error_cap: float = 1.0
    """Distance to the leader beyond which the tracking terms stop growing [m]."""
    tracking: float = 1.0
    """Weight of the squared distance to the own leader [1/m^2] (the env's is 1)."""
    tracking_abs: float = 3.0
    """Weight of the distance to the own leader [1/m]: a slope at zero error."""
    effort: float = 0.01
    """Weight of the squared wheel speeds [s^2/m^2] (the env's is 0.01)."""
    clearance: float = 1.0
    """Weight of the squared normalized intrusions into the obstacle and robot buffers."""
    obstacle_buffer: float = 0.075
    """Air gap to an obstacle below which the clearance cost starts [m]."""
    robot_buffer: float = 0.45
    """Centre distance to another robot below which the clearance cost starts [m]."""
    collision: float = 10.0
    """Penalty for a step in contact (the episode ends there with the default collision mode)."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"ShapedReward.{name} must be a finite number >= 0, got {value!r}")
        if self.obstacle_buffer <= 0:
            raise ValueError(
                f"ShapedReward.obstacle_buffer must be > 0, got {self.obstacle_buffer}"
            )

    def __call__(self, info: dict[str, Any], robot_radius: float) -> float:
        """Training reward of one agent from its env ``info``."""
        e = min(info["tracking_error"], self.error_cap)
        wheels = info["wheels"]
        effort = float(wheels[0] * wheels[0] + wheels[1] * wheels[1])
        i_obs = max(0.0, 1.0 - info["obstacle_clearance"] / self.obstacle_buffer)
        contact = 2.0 * robot_radius
        span = self.robot_buffer - contact
        i_rob = max(0.0, (self.robot_buffer - info["robot_distance"]) / span) if span > 0 else 0.0
        i_obs = min(i_obs, 1.0)
        i_rob = min(i_rob, 1.0)
        cost = (
            self.tracking * e * e
            + self.tracking_abs * e
            + self.effort * effort
            + self.clearance * (i_obs * i_obs + i_rob * i_rob)
        )
        coll = info["robot_collision"] or info["obstacle_collision"]
        return self.alive_bonus - min(cost, self.alive_bonus) - self.collision * float(coll)

    def batch(self, infos: dict[str, Any], robot_radius: float) -> np.ndarray:
        """Training reward from arrays of infos (:class:`robotenv.vector.VectorRobotEnv`'s).

        The arithmetic of :meth:`__call__` in the same order, on ``(E, n)`` arrays, so the two
        give the same numbers (``tests/rl/test_rl_vector.py``).
        """
        e = np.minimum(infos["tracking_error"], self.error_cap)
        wheels = infos["wheels"]
        effort = wheels[..., 0] * wheels[..., 0] + wheels[..., 1] * wheels[..., 1]
        i_obs = np.maximum(0.0, 1.0 - infos["obstacle_clearance"] / self.obstacle_buffer)
        contact = 2.0 * robot_radius
        span = self.robot_buffer - contact
        if span > 0:
            i_rob = np.maximum(0.0, (self.robot_buffer - infos["robot_distance"]) / span)
        else:
            i_rob = np.zeros_like(e)
        i_obs = np.minimum(i_obs, 1.0)
        i_rob = np.minimum(i_rob, 1.0)
        cost = (
            self.tracking * e * e
            + self.tracking_abs * e
            + self.effort * effort
            + self.clearance * (i_obs * i_obs + i_rob * i_rob)
        )
        coll = infos["robot_collision"] | infos["obstacle_collision"]
        return (
            self.alive_bonus
            - np.minimum(cost, self.alive_bonus)
            - self.collision * coll.astype(np.float64)
        )


class ShapedRewardWrapper(BaseParallelWrapper):
    """Replace the env's rewards by a :class:`ShapedReward`; the env's go to ``infos``."""

    def __init__(self, env: Any, shaping: ShapedReward):
        super().__init__(env)
        self.shaping = shaping
        self._radius = env.unwrapped.scenario.robot.radius

    def step(self, actions: dict[str, Any]):  # noqa: D102
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        shaped = {}
        for agent, r in rewards.items():
            infos[agent]["env_reward"] = r
            shaped[agent] = self.shaping(infos[agent], self._radius)
        return obs, shaped, terms, truncs, infos
