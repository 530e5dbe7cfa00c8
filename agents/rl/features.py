"""Policy features: the env's observation plus its relative vectors in the robot's own frame.

The env's observation is in the world frame (so that MPC can act from it). A policy that steers
a differential-drive robot needs the leader's offset in its own frame (ahead / to the left); an
MLP can learn that rotation, but giving it costs nothing and makes precise tracking much easier
to learn. :func:`add_body_frame` appends, rotated by ``-theta``:

==================  ==========  ===============================================================
field               size        meaning
==================  ==========  ===============================================================
leader_rel          2           own leader minus own position [m]
leader_vel          2           own leader's velocity [m/s]
lookahead           2K          future leader points minus own position [m]
others              4(n-1)      per other robot: relative position [m], velocity [m/s]
obstacles           2M          nearest obstacles' centres minus own position [m] (0: padding)
obstacle_vel        2M          nearest obstacles' velocities [m/s] (0: static or padding)
==================  ==========  ===============================================================

The same function serves training (:class:`BodyFrameWrapper`) and the controllers
(:class:`agents.rl.policy.RLPolicy`), so both see the same vectors.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

from robotenv.observations import ObservationLayout

__all__ = ["OBSERVATIONS", "BodyFrameWrapper", "add_body_frame", "feature_size"]

OBSERVATIONS = ("env", "body")
"""``"env"``: the env's vector as is; ``"body"``: with :func:`add_body_frame`'s fields."""


def feature_size(layout: ObservationLayout, observation: str) -> int:
    """Length of the policy's input for ``observation`` (see :data:`OBSERVATIONS`)."""
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
    if observation == "env":
        return layout.size
    k = layout.shapes["lookahead"][0]
    n_others = layout.shapes["others"][0]
    m = layout.shapes["obstacles"][0]
    return layout.size + 4 + 2 * k + 4 * n_others + 4 * m


def _rotate(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """World-frame vectors ``(..., p, 2)`` into the body frame of headings ``(cos, sin)``."""
    c = c[..., None]
    s = s[..., None]
    x, y = v[..., 0], v[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


def add_body_frame(obs: np.ndarray, layout: ObservationLayout) -> np.ndarray:
    """``(..., size)`` env observations -> ``(..., feature_size(layout, "body"))`` float32."""
    obs = np.asarray(obs, dtype=np.float32)
    f = layout.decode(obs)
    lead = obs.shape[:-1]
    c, s = f["pose"][..., 2], f["pose"][..., 3]
    others = f["others"]  # (..., n-1, 6): dx, dy, cos, sin, vx, vy
    vecs = np.concatenate(
        [
            f["leader_rel"][..., None, :],
            f["leader_vel"][..., None, :],
            f["lookahead"],
            others[..., 0:2],
            others[..., 4:6],
            f["obstacles"][..., 0:2],
            f["obstacles"][..., 2:4],
        ],
        axis=-2,
    )
    body = _rotate(vecs, c, s).reshape(*lead, -1)
    return np.concatenate([obs, body.astype(np.float32)], axis=-1)


class BodyFrameWrapper(BaseParallelWrapper):
    """PettingZoo wrapper whose observations carry :func:`add_body_frame`'s fields."""

    def __init__(self, env: Any):
        super().__init__(env)
        self._layout = ObservationLayout(env.unwrapped.scenario)
        size = feature_size(self._layout, "body")
        self._space = spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self._agents = list(env.possible_agents)

    def observation_space(self, agent: str) -> spaces.Box:  # noqa: D102
        self.env.observation_space(agent)  # checks the name
        return self._space

    def _convert(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        names = [a for a in self._agents if a in obs]
        if not names:
            return obs
        feats = add_body_frame(np.stack([obs[a] for a in names]), self._layout)
        return dict(zip(names, feats, strict=True))

    def reset(self, seed: int | None = None, options: dict | None = None):  # noqa: D102
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._convert(obs), infos

    def step(self, actions: dict[str, Any]):  # noqa: D102
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        return self._convert(obs), rewards, terms, truncs, infos
