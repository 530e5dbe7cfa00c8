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
others              4(n-1)      per other robot (or per slot, 4R with ``n_robot_obs = R``):
                                relative position [m], velocity [m/s] (0: padding)
obstacles           2M          nearest obstacles' centres minus own position [m] (0: padding)
obstacle_vel        2M          nearest obstacles' velocities [m/s] (0: static or padding)
==================  ==========  ===============================================================

The same function serves training (:class:`BodyFrameWrapper`) and the controllers
(:class:`agents.rl.policy.RLPolicy`), so both see the same vectors.

:class:`ObservationAdapter` re-lays an observation out for a policy trained with other slot
counts (``Scenario.n_robot_obs``, ``n_obstacle_obs``): a policy trained on the nearest robots of
several scenarios then acts in any scenario's env, whatever its own layout.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

from robotenv.observations import ObservationLayout

__all__ = [
    "OBSERVATIONS",
    "BodyFrameWrapper",
    "ObservationAdapter",
    "add_body_frame",
    "feature_size",
]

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


@functools.lru_cache(maxsize=64)
def _body_columns(shapes: tuple[tuple[str, tuple[int, ...]], ...]) -> tuple[Any, ...]:
    """Columns of the heading's cos and sin and of every rotated vector's x and y components.

    The vectors in :func:`add_body_frame`'s order: leader offset, leader velocity, the
    lookahead points, every other robot's offset, then their velocities, every obstacle's
    offset, then their velocities (the layout of ``shapes``, :attr:`ObservationLayout.shapes`).
    """
    starts: dict[str, int] = {}
    start = 0
    for name, shape in shapes:
        starts[name] = start
        start += math.prod(shape)
    dims = dict(shapes)
    xs: list[int] = [starts["leader_rel"], starts["leader_vel"]]
    xs += [starts["lookahead"] + 2 * j for j in range(dims["lookahead"][0])]
    n_other, w_other = dims["others"]
    for field in (0, 4):  # offsets (dx, dy), then velocities (vx, vy)
        xs += [starts["others"] + w_other * j + field for j in range(n_other)]
    n_obs, w_obs = dims["obstacles"]
    for field in (0, 2):  # centre offsets, then velocities
        xs += [starts["obstacles"] + w_obs * j + field for j in range(n_obs)]
    x = np.array(xs, dtype=np.intp)
    pose = starts["pose"]
    return x, x + 1, slice(pose + 2, pose + 3), slice(pose + 3, pose + 4)


def add_body_frame(obs: np.ndarray, layout: ObservationLayout) -> np.ndarray:
    """``(..., size)`` env observations -> ``(..., feature_size(layout, "body"))`` float32.

    The observation, then each world-frame vector ``(x, y)`` rotated by ``-theta``:
    ``(c x + s y, -s x + c y)`` with ``(c, s)`` the own heading's cosine and sine, in float32.
    """
    obs = np.asarray(obs, dtype=np.float32)
    size = layout.size
    if obs.shape[-1] != size:
        raise ValueError(f"observation has length {obs.shape[-1]}, this layout expects {size}")
    ix, iy, col_c, col_s = _body_columns(tuple(layout.shapes.items()))
    c = obs[..., col_c]
    s = obs[..., col_s]
    x = obs[..., ix]
    y = obs[..., iy]
    out = np.empty((*obs.shape[:-1], size + 2 * len(ix)), dtype=np.float32)
    out[..., :size] = obs
    out[..., size::2] = c * x + s * y
    out[..., size + 1 :: 2] = -s * x + c * y
    return out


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


class ObservationAdapter:
    """Observations of one layout as another layout of the same scenario would give them.

    ``source`` is the env's layout, ``target`` the policy's: the same scenario with other
    ``n_robot_obs`` / ``n_obstacle_obs``. The other robots: every other robot (``None``) becomes
    the R nearest by centre distance, padded, as the env's kernel lays them out (ties in agent
    order; the distances here come from the float32 offsets, the env's from float64 poses, so
    robots equidistant to within float32 rounding may swap slots); R' slots become the first R.
    The obstacles: the first M of the source's M' slots (both are nearest first), padded.
    What the source does not hold is refused (``ValueError``): more robot or obstacle slots
    than it has when the scenario has more robots or obstacles than it shows, or every robot
    in agent order from slots.

    Args:
        source: the layout of the observations given to :meth:`__call__`.
        target: the layout to produce.
        scenario: the scenario (its numbers of robots and obstacles).
    """

    def __init__(self, source: ObservationLayout, target: ObservationLayout, scenario: Any):
        self.source, self.target = source, target
        for name, shape in target.shapes.items():
            if name not in ("others", "obstacles") and source.shapes[name] != shape:
                raise ValueError(
                    f"observation field {name!r} has shape {source.shapes[name]} in the env, "
                    f"{shape} in the policy: only the robot and obstacle slots can be adapted"
                )
        n_others = scenario.n_robots - 1
        (rs, ws), (rt, wt) = source.shapes["others"], target.shapes["others"]
        if wt == 6 and (ws != 6 or rs != rt):
            raise ValueError(
                "the policy takes every other robot in agent order (n_robot_obs = None); the "
                f"env gives {rs} nearest-robot slots: build the env with n_robot_obs = None"
            )
        if wt == 7 and ws == 7 and rt > rs and n_others > rs:
            raise ValueError(
                f"the policy takes the {rt} nearest robots, the env shows {rs} of "
                f"{n_others}: build the env with n_robot_obs >= {min(rt, n_others)}"
            )
        (ms, _), (mt, _) = source.shapes["obstacles"], target.shapes["obstacles"]
        n_obst = len(scenario.obstacles)
        if mt > ms and n_obst > ms:
            raise ValueError(
                f"the policy takes the {mt} nearest obstacles, the env shows {ms} of {n_obst}: "
                f"build the env with n_obstacle_obs >= {min(mt, n_obst)}"
            )
        self.identity = source.shapes == target.shapes

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``(..., source.size)`` -> ``(..., target.size)`` float32."""
        obs = np.asarray(obs, dtype=np.float32)
        if self.identity:
            return obs
        f = self.source.decode(obs)
        lead = obs.shape[:-1]
        fields = {k: v for k, v in f.items() if k not in ("others", "obstacles")}
        rt, wt = self.target.shapes["others"]
        oth = f["others"]
        if wt == 7:
            if oth.shape[-1] == 6:  # every other robot, in agent order: sort by distance
                d = np.hypot(oth[..., 0].astype(np.float64), oth[..., 1].astype(np.float64))
                order = np.argsort(d, axis=-1, kind="stable")
                oth = np.take_along_axis(oth, order[..., None], axis=-2)
                oth = np.concatenate([oth, np.ones((*oth.shape[:-1], 1), np.float32)], axis=-1)
            oth = _fit_slots(oth, rt)
        fields["others"] = oth
        fields["obstacles"] = _fit_slots(f["obstacles"], self.target.shapes["obstacles"][0])
        out = np.empty((*lead, self.target.size), dtype=np.float32)
        for name, sl in self.target.slices.items():
            out[..., sl] = fields[name].reshape(*lead, -1)
        return out


def _fit_slots(rows: np.ndarray, k: int) -> np.ndarray:
    """The first ``k`` slots of ``rows (..., r, w)``, padded with zero rows up to ``k``."""
    r = rows.shape[-2]
    if r >= k:
        return rows[..., :k, :]
    pad = np.zeros((*rows.shape[:-2], k - r, rows.shape[-1]), dtype=rows.dtype)
    return np.concatenate([rows, pad], axis=-2)
