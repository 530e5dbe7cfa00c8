"""A single-agent Gymnasium view of robotenv: one robot learns, the others follow a controller.

Used to run Gymnasium's and SB3's environment checkers, and to train one robot against fixed
behaviour of the others. With the ``single`` preset it is the plain one-robot tracking task.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from agents.rl.rewards import ShapedReward
from agents.rl.vec_env import make_parallel_env
from robotenv.scenario import Scenario

__all__ = ["SingleAgentEnv"]

OthersPolicy = Callable[[dict[str, np.ndarray], dict[str, dict[str, Any]]], dict[str, Any]]


class SingleAgentEnv(gym.Env):
    """Robot ``agent`` of a robotenv parallel env as a ``gymnasium.Env``.

    Args:
        scenario: preset name, TOML path or Scenario.
        agent: the robot this env controls.
        others: ``(observations, infos) -> {agent: action}`` for the other robots (e.g. a
            controller's ``act``); default: they stand still.
        reset_options: options of every reset.
        shaping: training reward, or ``None`` for the env's reward.
        observation: ``"env"`` or ``"body"`` (see :mod:`agents.rl.features`).
        collision_mode: ``"terminate"`` or ``"continue"``.
        render_mode: passed to the env.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Scenario | None = "single",
        *,
        agent: str = "robot_0",
        others: OthersPolicy | None = None,
        reset_options: dict[str, float] | None = None,
        shaping: ShapedReward | None = None,
        observation: str = "env",
        collision_mode: str = "terminate",
        render_mode: str | None = None,
    ):
        self.par_env = make_parallel_env(
            scenario,
            collision_mode=collision_mode,
            shaping=shaping,
            observation=observation,
            render_mode=render_mode,
        )
        if agent not in self.par_env.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.par_env.possible_agents}")
        self.agent = agent
        self.others = others
        self.reset_options = dict(reset_options or {})
        self.render_mode = render_mode
        self.observation_space = self.par_env.observation_space(agent)
        self.action_space = self.par_env.action_space(agent)
        self._last: tuple[dict, dict] = ({}, {})

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):  # noqa: D102
        super().reset(seed=seed)
        opts = {**self.reset_options, **(options or {})}
        obs, infos = self.par_env.reset(seed=seed, options=opts)
        self._last = (obs, infos)
        return obs[self.agent], infos[self.agent]

    def step(self, action: np.ndarray):  # noqa: D102
        obs, infos = self._last
        actions: dict[str, Any] = {}
        rest = [a for a in self.par_env.possible_agents if a != self.agent]
        if rest:
            if self.others is not None:
                chosen = self.others(obs, infos)
                actions.update({a: chosen[a] for a in rest})
            else:
                actions.update({a: np.zeros(2, np.float32) for a in rest})
        actions[self.agent] = action
        obs, rewards, terms, truncs, infos = self.par_env.step(actions)
        self._last = (obs, infos)
        a = self.agent
        return obs[a], float(rewards[a]), bool(terms[a]), bool(truncs[a]), infos[a]

    def render(self):  # noqa: D102
        return self.par_env.render()

    def close(self) -> None:  # noqa: D102
        self.par_env.close()
