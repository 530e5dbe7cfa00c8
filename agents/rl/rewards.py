"""A training reward for RL, as a PettingZoo wrapper: the environment's reward stays the task's.

Why the env's reward is not trained on directly: it is always negative,
``-(|e|^2 + 0.01 |u|^2 + prox + 10 coll)``, and with ``collision_mode="terminate"`` a collision
ends the episode. Early in training, when the tracking error is large, crashing at once
(-10) costs less than living out a lap of errors (about -1 per step for 314 steps), so a
policy learns to crash. :class:`ShapedReward` keeps the same terms but caps the error at
``error_cap`` and adds a bonus for every step alive, larger than the largest step cost, so that
every step survived is worth more than ending the episode; a contact costs ``collision`` once.
It also adds a linear error term, whose slope at zero error keeps pulling the robot onto its
leader where the quadratic one has gone flat:

``r = alive_bonus - tracking * min(|e|, cap)^2 - tracking_abs * min(|e|, cap)
- effort * |u|^2 - proximity * prox - collision * coll``

with ``e``, ``u``, ``prox`` and ``coll`` the environment's quantities (the same as in
``infos[agent]["reward_terms"]``, unweighted). With the defaults the step reward before the
contact penalty stays above ``2.5 - 1 - 1 - 0.01 * 0.98 - prox > 0.3`` (``prox`` below 0.15 in
the presets). The task's reward is kept in
``infos[agent]["env_reward"]``, so monitoring can report both.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from pettingzoo.utils.wrappers import BaseParallelWrapper

__all__ = ["ShapedReward", "ShapedRewardWrapper"]


@dataclass(frozen=True)
class ShapedReward:
    """Weights of the training reward (see the module docstring for the formula)."""

    alive_bonus: float = 2.5
    """Reward for every step survived; above the largest step cost, so surviving always pays."""
    error_cap: float = 1.0
    """Distance to the leader beyond which the tracking terms stop growing [m]."""
    tracking: float = 1.0
    """Weight of the squared distance to the own leader [1/m^2] (the env's is 1)."""
    tracking_abs: float = 1.0
    """Weight of the distance to the own leader [1/m]: a slope at zero error."""
    effort: float = 0.01
    """Weight of the squared wheel speeds [s^2/m^2] (the env's is 0.01)."""
    proximity: float = 1.0
    """Weight of the squared intrusion into the safety distances [1/m^2] (the env's is 1)."""
    collision: float = 10.0
    """Penalty for a step in contact (the episode ends there with the default collision mode)."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"ShapedReward.{name} must be a finite number >= 0, got {value!r}")

    def __call__(self, info: dict[str, Any], weights: Any) -> float:
        """Training reward of one agent from its env ``info`` and the scenario's weights."""
        e = min(info["tracking_error"], self.error_cap)
        terms = info["reward_terms"]
        wheels = info["wheels"]
        effort = float(wheels[0] * wheels[0] + wheels[1] * wheels[1])
        prox = terms["proximity"] / weights.proximity if weights.proximity > 0 else 0.0
        coll = info["robot_collision"] or info["obstacle_collision"]
        return (
            self.alive_bonus
            - self.tracking * e * e
            - self.tracking_abs * e
            - self.effort * effort
            - self.proximity * prox
            - self.collision * float(coll)
        )


class ShapedRewardWrapper(BaseParallelWrapper):
    """Replace the env's rewards by a :class:`ShapedReward`; the env's go to ``infos``."""

    def __init__(self, env: Any, shaping: ShapedReward):
        super().__init__(env)
        self.shaping = shaping
        self._weights = env.unwrapped.scenario.weights

    def step(self, actions: dict[str, Any]):  # noqa: D102
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        shaped = {}
        for agent, r in rewards.items():
            infos[agent]["env_reward"] = r
            shaped[agent] = self.shaping(infos[agent], self._weights)
        return obs, shaped, terms, truncs, infos
