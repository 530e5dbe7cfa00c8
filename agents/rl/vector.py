"""SB3 ``VecEnv`` over :class:`robotenv.vector.VectorRobotEnv`: every robot of every world a slot.

The ``"vector"`` route of :func:`agents.rl.vec_env.make_vec_env`. With ``n_envs`` worlds of an
``n``-robot scenario the vector has ``n_envs * n`` slots, slot ``k * n + i`` being robot ``i`` of
world ``k`` (as in :class:`agents.rl.vec_env.ParallelVecEnv`, whose numbers it reproduces: the
same seeds give the same observations, rewards and dones). One compiled call steps all worlds;
the policy features (:func:`agents.rl.features.add_body_frame`), the shaped reward
(:meth:`agents.rl.rewards.ShapedReward.batch`) and the episode metrics are computed on arrays.

Infos follow SB3: the slots of a world whose episode ended get ``terminal_observation``,
``TimeLimit.truncated`` (True for a time-limit end, so SB3 bootstraps) and the
:data:`~agents.rl.vec_env.EPISODE_METRICS`; the other slots get an empty dict (building the
single env's per-robot dicts would cost more than the step). The batched infos of the last
step are in :attr:`VectorVecEnv.last_infos`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from agents.rl._deps import require
from agents.rl.features import OBSERVATIONS, add_body_frame, feature_size
from agents.rl.rewards import ShapedReward
from robotenv.scenario import Scenario, get_scenario
from robotenv.vector import VectorRobotEnv

__all__ = ["ConcatVecEnv", "VectorVecEnv"]

VecEnv = require("stable_baselines3.common.vec_env.base_vec_env").VecEnv


class _BatchStats:
    """Running per-world, per-robot sums for the episode metrics."""

    def __init__(self, e: int, n: int, settle_steps: int):
        self.settle_steps = settle_steps
        self.steps = np.zeros(e, dtype=np.int64)
        self.n_steady = np.zeros(e, dtype=np.int64)
        self.sq = np.zeros((e, n))
        self.sq_steady = np.zeros((e, n))
        self.min_robot = np.full((e, n), np.inf)
        self.min_obstacle = np.full((e, n), np.inf)
        self.env_return = np.zeros((e, n))
        self.contact = np.zeros((e, n), dtype=bool)

    def clear(self, idx: Any) -> None:
        self.steps[idx] = 0
        self.n_steady[idx] = 0
        self.sq[idx] = 0.0
        self.sq_steady[idx] = 0.0
        self.min_robot[idx] = np.inf
        self.min_obstacle[idx] = np.inf
        self.env_return[idx] = 0.0
        self.contact[idx] = False

    def add(self, infos: dict[str, Any], env_reward: np.ndarray) -> None:
        self.steps += 1
        steady = self.steps >= self.settle_steps
        self.n_steady += steady
        te = infos["tracking_error"]
        e2 = te * te
        self.sq += e2
        self.sq_steady += np.where(steady[:, None], e2, 0.0)
        np.minimum(self.min_robot, infos["robot_distance"], out=self.min_robot)
        np.minimum(self.min_obstacle, infos["obstacle_clearance"], out=self.min_obstacle)
        self.env_return += env_reward
        self.contact |= infos["robot_collision"] | infos["obstacle_collision"]

    def summary(self, k: int, i: int, collided: bool) -> dict[str, float]:
        n_steady = int(self.n_steady[k])
        steps = int(self.steps[k])
        steady = math.sqrt(self.sq_steady[k, i] / n_steady) if n_steady else float("nan")
        return {
            "ep_tracking_rmse": math.sqrt(self.sq[k, i] / max(steps, 1)),
            "ep_steady_rmse": steady,
            "ep_collision": float(collided or self.contact[k, i]),
            "ep_min_robot_distance": float(self.min_robot[k, i]),
            "ep_min_obstacle_clearance": float(self.min_obstacle[k, i]),
            "ep_env_return": float(self.env_return[k, i]),
            "ep_length": float(steps),
        }


class VectorVecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``n_envs`` worlds stepped together, one slot per robot.

    Args:
        scenario: preset name, TOML path or :class:`~robotenv.scenario.Scenario`.
        n_envs: worlds (``num_envs = n_envs * n_robots``).
        reset_options: options of every reset, automatic ones included; options given through
            ``set_options`` are merged on top for one reset (the same for every slot: the
            worlds share one set of options).
        shaping: training reward or ``None`` for the env's own reward.
        observation: ``"env"`` or ``"body"`` (see :mod:`agents.rl.features`).
        collision_mode: ``"terminate"`` or ``"continue"``.
        settle_time: start of the steady state for ``ep_steady_rmse`` [s]; default 10 % of
            the episode duration.
        stagger: after every :meth:`reset`, end world ``k``'s first episode after ``L_k``
            steps, ``L_k`` uniform in ``[1, max_steps]`` (drawn from the seed of :meth:`seed`),
            as a time limit (``TimeLimit.truncated``, so PPO bootstraps). All worlds start at
            step 0 together, so without it a short rollout of many worlds holds one slice of
            the episode (e.g. steps 0-31 of every world); staggered, the worlds run out of
            phase, as ``legged_gym`` randomizes its episode counters at the start.
    """

    def __init__(
        self,
        scenario: str | Scenario | None = "paper-fast",
        n_envs: int = 4,
        *,
        reset_options: dict[str, float] | None = None,
        shaping: ShapedReward | None = None,
        observation: str = "env",
        collision_mode: str = "terminate",
        settle_time: float | None = None,
        stagger: bool = False,
    ):
        from agents.rl.vec_env import _check_reset_options, _settle_steps

        if not isinstance(stagger, bool):
            raise ValueError(f"stagger must be True or False, got {stagger!r}")
        if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        sc = get_scenario(scenario)
        self.scenario = sc
        self.venv = VectorRobotEnv(n_envs, scenario=sc, collision_mode=collision_mode)
        self.reset_options = _check_reset_options(reset_options)
        self.venv.reset(options=self.reset_options)  # fail on a bad option value now
        self.shaping = shaping
        self.observation = observation
        self.n_agents = sc.n_robots
        self.n_copies = n_envs
        self._radius = sc.robot.radius
        self._layout = self.venv.layout
        size = feature_size(self._layout, observation)
        vmax = sc.robot.max_wheel_speed
        super().__init__(
            n_envs * sc.n_robots,
            spaces.Box(-np.inf, np.inf, (size,), np.float32),
            spaces.Box(-vmax, vmax, (2,), np.float32),
        )
        self._stats = _BatchStats(n_envs, sc.n_robots, _settle_steps(sc, settle_time))
        self._base_seed: int | None = None
        self.stagger = stagger
        self._stagger_rng = np.random.default_rng(np.random.SeedSequence())
        self._cut = np.zeros(n_envs, dtype=np.int64)  # 0: no early end pending
        self._actions: np.ndarray | None = None
        self.last_infos: dict[str, Any] = {}

    def _features(self, obs: np.ndarray) -> np.ndarray:
        flat = obs.reshape(-1, obs.shape[-1])
        if self.observation == "body":
            return add_body_frame(flat, self._layout)
        return flat

    # --- VecEnv API ----------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed world ``k`` with ``seed + k`` at the next reset (all robots of a world alike)."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._base_seed = seed
        self._seeds = [seed + s // self.n_agents for s in range(self.num_envs)]
        # the first episodes' lengths when staggering: a stream of its own, from the same seed
        self._stagger_rng = np.random.default_rng([seed, 1])
        return self._seeds

    def reset(self) -> np.ndarray:  # noqa: D102
        from agents.rl.vec_env import _check_reset_options

        extra = [_check_reset_options(o) for o in self._options]
        if any(o != extra[0] for o in extra):
            raise ValueError(
                "the vector route shares one set of reset options across its worlds; "
                f"set_options gave different ones per slot: {extra}"
            )
        opts = {**self.reset_options, **extra[0]}
        obs, infos = self.venv.reset(seed=self._base_seed, options=opts)
        self.venv.set_autoreset_options(self.reset_options)  # set_options: this reset only
        self._base_seed = None
        self._stats.clear(slice(None))
        if self.stagger:
            self._cut = self._stagger_rng.integers(
                1, self.scenario.max_steps, size=self.n_copies, endpoint=True
            )
        self.last_infos = infos
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return self._features(obs)

    def step_async(self, actions: np.ndarray) -> None:  # noqa: D102
        self._actions = np.asarray(actions)

    def step_wait(self):  # noqa: D102
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        acts = self._actions.reshape(self.n_copies, self.n_agents, -1)
        self._actions = None
        obs, env_reward, terminated, truncated, infos = self.venv.step(acts)
        done = terminated | truncated
        step_infos = infos["final_info"] if done.any() else infos
        cut = None
        if self.stagger:
            cut = (self._cut > 0) & (self._stats.steps + 1 >= self._cut) & ~done
            self._cut[done | cut] = 0  # only the first episode of each world is cut
            if cut.any():
                cut_obs = obs[cut].copy()  # the last observations of the cut episodes
                obs, _ = self.venv.reset_worlds(cut)
                truncated = truncated | cut
                done = done | cut
            else:
                cut = None
        self.last_infos = step_infos
        if self.shaping is None:
            reward = env_reward
        else:
            reward = self.shaping.batch(step_infos, self._radius)
        self._stats.add(step_infos, env_reward)
        n = self.n_agents
        rewards = reward.astype(np.float32).reshape(-1)
        dones = done.repeat(n)
        infos_out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            ended = np.flatnonzero(done)
            final = [
                cut_obs[int(cut[:k].sum())] if cut is not None and cut[k] else infos["final_obs"][k]
                for k in ended
            ]
            term_obs = self._features(np.stack(final))
            for j, k in enumerate(ended.tolist()):
                for i in range(n):
                    info = self._stats.summary(k, i, collided=bool(terminated[k]))
                    info["terminal_observation"] = term_obs[j * n + i]
                    info["TimeLimit.truncated"] = bool(truncated[k])
                    infos_out[k * n + i] = info
            self._stats.clear(ended)
        return self._features(obs), rewards, dones, infos_out

    def close(self) -> None:  # noqa: D102
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:  # noqa: D102
        return [None for _ in range(self.num_envs)]

    def _slots(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [int(indices)] if isinstance(indices, int) else [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:  # noqa: D102
        value = getattr(self.venv, attr_name)
        return [value for _ in self._slots(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:  # noqa: D102
        setattr(self.venv, attr_name, value)

    def env_method(  # noqa: D102
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        out = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [out for _ in self._slots(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:  # noqa: D102
        return [False for _ in self._slots(indices)]


class ConcatVecEnv(VecEnv):
    """Several SB3 ``VecEnv`` with the same spaces as one: the slots of all, in order.

    Trains one parameter-shared policy on several scenarios at once (one
    :class:`VectorVecEnv` per scenario): slot ``offset_j + s`` is slot ``s`` of part ``j``.
    Each part keeps its own episode lengths and automatic resets (a part's ``dones`` and
    ``TimeLimit.truncated`` are its own), so scenarios of different lengths mix freely.
    SuperSuit's ``concat_vec_envs_v1`` concatenates copies of one env and reports truncations
    as plain ``dones`` through its SB3 wrapper; this keeps SB3's infos as the parts give them.

    Args:
        parts: the vector envs (at least one), with equal observation and action spaces.
    """

    def __init__(self, parts: Sequence[Any]):
        parts = list(parts)
        if not parts:
            raise ValueError("ConcatVecEnv needs at least one vector env")
        first = parts[0]
        for j, p in enumerate(parts[1:], start=1):
            if p.observation_space != first.observation_space:
                raise ValueError(
                    f"ConcatVecEnv: part {j} observes {p.observation_space}, part 0 "
                    f"{first.observation_space}; give every scenario the same observation "
                    "size (Scenario.n_robot_obs, n_obstacle_obs)"
                )
            if p.action_space != first.action_space:
                raise ValueError(
                    f"ConcatVecEnv: part {j} acts in {p.action_space}, part 0 in "
                    f"{first.action_space} (the robots' wheel-speed limits differ)"
                )
        self.parts = parts
        sizes = [p.num_envs for p in parts]
        self._bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)
        self._actions: np.ndarray | None = None

    def _split(self, j: int) -> slice:
        return slice(int(self._bounds[j]), int(self._bounds[j + 1]))

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed part ``j`` with ``seed`` plus the number of worlds of the parts before it.

        Every world of every part gets its own seed (as in one :class:`VectorVecEnv`, world
        ``k`` of all the parts' worlds gets ``seed + k``).
        """
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        out: list[int | None] = []
        worlds = 0
        for p in self.parts:
            out.extend(p.seed(seed + worlds))
            worlds += getattr(p, "n_copies", p.num_envs)
        return out

    def reset(self) -> np.ndarray:  # noqa: D102
        for j, p in enumerate(self.parts):
            opts = self._options[self._split(j)]
            if any(opts):
                p.set_options(opts)
        obs = np.concatenate([p.reset() for p in self.parts])
        self.reset_infos = [info for p in self.parts for info in p.reset_infos]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:  # noqa: D102
        self._actions = np.asarray(actions)

    def step_wait(self):  # noqa: D102
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        acts, self._actions = self._actions, None
        results = [p.step(acts[self._split(j)]) for j, p in enumerate(self.parts)]
        obs = np.concatenate([r[0] for r in results])
        rewards = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos = [info for r in results for info in r[3]]
        return obs, rewards, dones, infos

    def close(self) -> None:  # noqa: D102
        for p in self.parts:
            p.close()

    def get_images(self) -> Sequence[np.ndarray | None]:  # noqa: D102
        return [None for _ in range(self.num_envs)]

    def _where(self, indices: Any) -> list[tuple[int, int]]:
        """(part, slot within the part) of each of ``indices``."""
        out = []
        for i in self._get_indices(indices):
            j = int(np.searchsorted(self._bounds, i, side="right")) - 1
            out.append((j, int(i - self._bounds[j])))
        return out

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:  # noqa: D102
        return [self.parts[j].get_attr(attr_name, s)[0] for j, s in self._where(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:  # noqa: D102
        for j, s in self._where(indices):
            self.parts[j].set_attr(attr_name, value, s)

    def env_method(  # noqa: D102
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        return [
            self.parts[j].env_method(method_name, *method_args, indices=s, **method_kwargs)[0]
            for j, s in self._where(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:  # noqa: D102
        return [
            self.parts[j].env_is_wrapped(wrapper_class, s)[0] for j, s in self._where(indices)
        ]
