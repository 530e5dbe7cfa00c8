"""Vectorized robotenv for Stable-Baselines3 with parameter sharing.

Every robot of every copy of the parallel environment is one slot of an SB3 ``VecEnv``: with
``n_envs`` copies of an ``n``-robot scenario the vector has ``n_envs * n`` slots, slot
``k * n + i`` being robot ``i`` of copy ``k``, and one policy acts for all of them from each
robot's own observation.

Three routes build it (:func:`make_vec_env`):

* ``"vector"`` (what ``scripts/train_rl.py`` uses by default):
  :class:`agents.rl.vector.VectorVecEnv` over :class:`robotenv.vector.VectorRobotEnv`, all
  copies stepped by one compiled call, with the same numbers as the next route (seeds,
  options, features, shaped reward, metrics) but empty infos on the steps that do not end an
  episode.
* ``"robotenv"`` (the default of :func:`make_vec_env`): :class:`ParallelVecEnv`, an SB3
  ``VecEnv`` over one parallel env per copy. It passes time-limit truncation as
  ``TimeLimit.truncated`` with the ``terminal_observation`` (so SB3 bootstraps from it), seeds
  every copy, applies the reset options (randomized starts) at every reset, including the
  automatic ones, and adds episode metrics to the last step's infos.
* ``"supersuit"``: SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``, with
  a PettingZoo wrapper (:class:`SuperSuitBridge`) that supplies what SuperSuit 3.11 drops: its
  SB3 wrapper reports truncations as plain ``dones`` (no ``TimeLimit.truncated``), resets
  without options, fails on ``seed()`` (``ConcatVecEnv`` has none) and returns ``dones`` as
  uint8. Kept for comparison; it steps at about half the speed of the second route.

The episode metrics, flat keys in the info of the step that ends an episode (one value per
robot), are listed in :data:`EPISODE_METRICS`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.rl._deps import require
from agents.rl.features import OBSERVATIONS, BodyFrameWrapper
from agents.rl.rewards import ShapedReward, ShapedRewardWrapper
from robotenv.scenario import Scenario, get_scenario

__all__ = [
    "EPISODE_METRICS",
    "ParallelVecEnv",
    "SuperSuitBridge",
    "make_parallel_env",
    "make_vec_env",
]

EPISODE_METRICS = (
    "ep_tracking_rmse",
    "ep_steady_rmse",
    "ep_collision",
    "ep_min_robot_distance",
    "ep_min_obstacle_clearance",
    "ep_env_return",
    "ep_length",
)
"""Per-robot episode metrics: tracking RMSE over the episode and from ``settle_time`` on
(default 10 % of the episode; NaN if the episode ended earlier) [m], 1 if the episode ended in
a contact or the robot touched something during it (``collision_mode="continue"``), smallest
distance to another robot and smallest obstacle clearance seen [m], return in the env's own
reward, length in steps."""

ROUTES = ("vector", "robotenv", "supersuit")
RESET_OPTIONS = ("start_noise", "heading_noise", "phase_noise")
"""The env's reset options (the env only warns about others; training fails on them)."""


def _check_reset_options(options: dict[str, float] | None) -> dict[str, float]:
    opts = dict(options or {})
    unknown = sorted(set(opts) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; allowed: {RESET_OPTIONS}")
    return opts


_base_vec_env = require("stable_baselines3.common.vec_env.base_vec_env")
VecEnv = _base_vec_env.VecEnv


def make_parallel_env(
    scenario: str | Scenario | None,
    *,
    collision_mode: str = "terminate",
    shaping: ShapedReward | None = None,
    observation: str = "env",
    render_mode: str | None = None,
) -> Any:
    """One robotenv parallel env, with the training reward and the policy features wrapped on.

    ``shaping=None`` keeps the env's reward; ``observation`` is one of
    :data:`agents.rl.features.OBSERVATIONS`.
    """
    import robotenv

    if observation not in OBSERVATIONS:
        raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
    env = robotenv.parallel_env(
        scenario=get_scenario(scenario), collision_mode=collision_mode, render_mode=render_mode
    )
    if shaping is not None:
        env = ShapedRewardWrapper(env, shaping)
    if observation == "body":
        env = BodyFrameWrapper(env)
    return env


SETTLING_FRACTION = 0.10
"""Default start of the steady state, as a fraction of the episode duration."""


def _settle_steps(scenario: Scenario, settle_time: float | None) -> int:
    """First step counted in the steady state: ``t_k = k dt >= settle_time``."""
    if settle_time is None:
        settle_time = SETTLING_FRACTION * scenario.duration
    if not math.isfinite(settle_time) or settle_time < 0:
        raise ValueError(f"settle_time must be a finite number >= 0 [s], got {settle_time!r}")
    return max(int(math.ceil(settle_time / scenario.dt - 1e-9)), 1)


class _EpisodeStats:
    """Running per-robot sums for :data:`EPISODE_METRICS` in one env copy."""

    def __init__(self, n: int, settle_steps: int):
        self.n = n
        self.settle_steps = settle_steps
        self.clear()

    def clear(self) -> None:
        n = self.n
        self.steps = 0
        self.sq = np.zeros(n)
        self.sq_steady = np.zeros(n)
        self.n_steady = 0
        self.min_robot = np.full(n, np.inf)
        self.min_obstacle = np.full(n, np.inf)
        self.env_return = np.zeros(n)
        self.contact = np.zeros(n, dtype=bool)

    def add(self, agents: Sequence[str], rewards: dict, infos: dict) -> None:
        self.steps += 1
        steady = self.steps >= self.settle_steps
        self.n_steady += steady
        for i, a in enumerate(agents):
            info = infos[a]
            e2 = info["tracking_error"] ** 2
            self.sq[i] += e2
            if steady:
                self.sq_steady[i] += e2
            self.min_robot[i] = min(self.min_robot[i], info["robot_distance"])
            self.min_obstacle[i] = min(self.min_obstacle[i], info["obstacle_clearance"])
            self.env_return[i] += info.get("env_reward", rewards[a])
            self.contact[i] |= bool(info["robot_collision"] or info["obstacle_collision"])

    def summary(self, i: int, collided: bool) -> dict[str, float]:
        steady = math.sqrt(self.sq_steady[i] / self.n_steady) if self.n_steady else float("nan")
        return {
            "ep_tracking_rmse": math.sqrt(self.sq[i] / max(self.steps, 1)),
            "ep_steady_rmse": steady,
            "ep_collision": float(collided or self.contact[i]),
            "ep_min_robot_distance": float(self.min_robot[i]),
            "ep_min_obstacle_clearance": float(self.min_obstacle[i]),
            "ep_env_return": float(self.env_return[i]),
            "ep_length": float(self.steps),
        }


class ParallelVecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``n_envs`` copies of a robotenv parallel env, one slot per robot.

    Args:
        scenario: preset name, TOML path or :class:`~robotenv.scenario.Scenario`.
        n_envs: copies of the parallel env (``num_envs = n_envs * n_robots``).
        reset_options: options of every reset (e.g. ``{"start_noise": 0.1, "phase_noise":
            3.14}``); options given through ``set_options`` are merged on top for one reset.
        shaping: training reward (:class:`~agents.rl.rewards.ShapedReward`) or ``None`` for the
            env's own reward.
        observation: ``"env"`` (the env's vector) or ``"body"`` (plus body-frame features,
            :mod:`agents.rl.features`).
        collision_mode: passed to the env (``"terminate"`` or ``"continue"``).
        settle_time: start of the steady state for ``ep_steady_rmse`` [s]; default 10 % of
            the episode duration (as ``robotenv.metrics`` settles).
        render_mode: passed to the env.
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
        render_mode: str | None = None,
    ):
        if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
        sc = get_scenario(scenario)
        settle_steps = _settle_steps(sc, settle_time)
        self.scenario = sc
        self.envs = [
            make_parallel_env(
                sc,
                collision_mode=collision_mode,
                shaping=shaping,
                observation=observation,
                render_mode=render_mode,
            )
            for _ in range(n_envs)
        ]
        self.reset_options = _check_reset_options(reset_options)
        self.agents = list(self.envs[0].possible_agents)
        self.n_agents = len(self.agents)
        self.n_copies = n_envs
        # fail on a bad option value now rather than at the first reset
        self.envs[0].reset(options=self.reset_options)
        first = self.agents[0]
        super().__init__(
            n_envs * self.n_agents,
            self.envs[0].observation_space(first),
            self.envs[0].action_space(first),
        )
        self._stats = [_EpisodeStats(self.n_agents, settle_steps) for _ in self.envs]
        self._obs = np.zeros((self.num_envs, *self.observation_space.shape), np.float32)
        self._rew = np.zeros(self.num_envs, np.float32)
        self._done = np.zeros(self.num_envs, bool)
        self._actions: np.ndarray | None = None

    # --- helpers -----------------------------------------------------------------------------
    def _write_obs(self, k: int, obs: dict[str, np.ndarray]) -> None:
        base = k * self.n_agents
        for i, a in enumerate(self.agents):
            self._obs[base + i] = obs[a]

    def _reset_copy(self, k: int, seed: int | None, options: dict | None) -> None:
        opts = {**self.reset_options, **_check_reset_options(options)}
        obs, infos = self.envs[k].reset(seed=seed, options=opts)
        self._write_obs(k, obs)
        self._stats[k].clear()
        base = k * self.n_agents
        for i, a in enumerate(self.agents):
            self.reset_infos[base + i] = infos[a]

    def _copies(self, indices: Any) -> list[int]:
        """Env copies holding the slots ``indices`` (each copy once)."""
        if indices is None:
            return list(range(self.n_copies))
        if isinstance(indices, int):
            indices = [indices]
        return sorted({int(i) // self.n_agents for i in indices})

    def _slots(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [int(indices)] if isinstance(indices, int) else [int(i) for i in indices]

    # --- VecEnv API ----------------------------------------------------------------------
    def reset(self) -> np.ndarray:  # noqa: D102
        for k in range(self.n_copies):
            slot = k * self.n_agents
            self._reset_copy(k, self._seeds[slot], self._options[slot])
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed copy ``k`` with ``seed + k`` at the next reset (all robots of a copy alike)."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._seeds = [seed + s // self.n_agents for s in range(self.num_envs)]
        return self._seeds

    def step_async(self, actions: np.ndarray) -> None:  # noqa: D102
        self._actions = np.asarray(actions)

    def step_wait(self):  # noqa: D102
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        acts = self._actions.reshape(self.n_copies, self.n_agents, -1)
        self._actions = None
        n = self.n_agents
        infos_out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for k, env in enumerate(self.envs):
            obs, rewards, terms, truncs, infos = env.step(
                {a: acts[k, i] for i, a in enumerate(self.agents)}
            )
            stats = self._stats[k]
            stats.add(self.agents, rewards, infos)
            base = k * n
            terminated = any(terms.values())
            truncated = any(truncs.values()) and not terminated
            done = terminated or truncated
            for i, a in enumerate(self.agents):
                self._rew[base + i] = rewards[a]
                self._done[base + i] = done
                info = infos[a]
                if done:
                    info["terminal_observation"] = obs[a]
                    info["TimeLimit.truncated"] = truncated
                    info.update(stats.summary(i, collided=terminated))
                infos_out[base + i] = info
            if done:
                self._reset_copy(k, None, None)
            else:
                self._write_obs(k, obs)
        return self._obs.copy(), self._rew.copy(), self._done.copy(), infos_out

    def close(self) -> None:  # noqa: D102
        for env in self.envs:
            env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:  # noqa: D102
        return [env.render() for env in self.envs]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:  # noqa: D102
        return [getattr(self.envs[s // self.n_agents], attr_name) for s in self._slots(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:  # noqa: D102
        for k in self._copies(indices):
            setattr(self.envs[k], attr_name, value)

    def env_method(  # noqa: D102
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        return [
            getattr(self.envs[s // self.n_agents], method_name)(*method_args, **method_kwargs)
            for s in self._slots(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:  # noqa: D102
        return [False for _ in self._slots(indices)]


# --- the SuperSuit route -------------------------------------------------------------------
def _bridge_base():
    return require("pettingzoo.utils.wrappers").BaseParallelWrapper


class SuperSuitBridge(_bridge_base()):
    """PettingZoo wrapper that gives SuperSuit's SB3 vector env what it does not pass on.

    Adds ``TimeLimit.truncated`` and the episode metrics to the infos of an episode's last
    step, applies ``reset_options`` at every reset (SuperSuit resets without options) and seeds
    the first reset with ``seed`` (SuperSuit's ``seed()`` fails).
    """

    def __init__(
        self,
        env: Any,
        *,
        reset_options: dict[str, float] | None = None,
        seed: int | None = None,
        settle_time: float | None = None,
    ):
        super().__init__(env)
        self.reset_options = _check_reset_options(reset_options)
        self._seed = seed
        sc = env.unwrapped.scenario
        self._agents = list(env.possible_agents)
        self._stats = _EpisodeStats(len(self._agents), _settle_steps(sc, settle_time))

    def reset(self, seed: int | None = None, options: dict | None = None):  # noqa: D102
        if seed is None:
            seed, self._seed = self._seed, None
        self._stats.clear()
        return self.env.reset(seed=seed, options={**self.reset_options, **(options or {})})

    def step(self, actions: dict[str, Any]):  # noqa: D102
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        self._stats.add(self._agents, rewards, infos)
        terminated = any(terms.values())
        truncated = any(truncs.values()) and not terminated
        if terminated or truncated:
            for i, a in enumerate(self._agents):
                infos[a]["TimeLimit.truncated"] = truncated
                infos[a].update(self._stats.summary(i, collided=terminated))
        return obs, rewards, terms, truncs, infos


def _make_supersuit(
    scenario: Scenario,
    n_envs: int,
    *,
    seed: int | None,
    reset_options: dict[str, float] | None,
    shaping: ShapedReward | None,
    observation: str,
    collision_mode: str,
    settle_time: float | None,
) -> Any:
    ss = require("supersuit")
    envs = []
    for k in range(n_envs):
        par = make_parallel_env(
            scenario, collision_mode=collision_mode, shaping=shaping, observation=observation
        )
        par = SuperSuitBridge(
            par,
            reset_options=reset_options,
            seed=None if seed is None else seed + k,
            settle_time=settle_time,
        )
        envs.append(ss.pettingzoo_env_to_vec_env_v1(par))
    # concat_vec_envs_v1 copies one env n times by pickling; each copy needs its own seed, so
    # build the copies here and let the concatenation take them one by one
    it = iter(envs)
    first = envs[0]
    vec_cls = require("supersuit.vector").ConcatVecEnv
    sb3_wrap = require("supersuit.vector.sb3_vector_wrapper").SB3VecEnvWrapper
    venv = vec_cls([lambda: next(it) for _ in envs], first.observation_space, first.action_space)

    class _SB3Wrapper(sb3_wrap):
        def seed(self, seed: int | None = None) -> list[None]:
            # ConcatVecEnv has no seed(); the bridges seed their first reset instead
            return [None] * self.num_envs

        def step_wait(self):
            obs, rewards, dones, infos = super().step_wait()
            return obs, rewards, dones.astype(bool), infos  # SuperSuit's are uint8

    out = _SB3Wrapper(venv)
    out.scenario = scenario
    return out


def make_vec_env(
    scenario: str | Scenario | Sequence[str | Scenario] | None = "paper-fast",
    n_envs: int = 4,
    *,
    seed: int | None = None,
    reset_options: dict[str, float] | None = None,
    shaping: ShapedReward | None = None,
    observation: str = "env",
    collision_mode: str = "terminate",
    settle_time: float | None = None,
    route: str = "robotenv",
    monitor: bool = True,
    monitor_file: str | None = None,
    stagger: bool = False,
) -> Any:
    """Build the parameter-sharing vector env (see the module docstring for the two routes).

    Args:
        scenario: preset name, TOML path or Scenario; or a list of them (``"vector"`` route
            only): one :class:`~agents.rl.vector.VectorVecEnv` of ``n_envs`` worlds per
            scenario, concatenated by :class:`~agents.rl.vector.ConcatVecEnv` (their
            observations must have one size: see ``Scenario.n_robot_obs``).
        n_envs: copies of the parallel env (per scenario); the vector has
            ``n_envs * n_robots`` slots (summed over the scenarios).
        seed: seed of the first reset (copy ``k`` gets ``seed + k``, counting the copies of
            all the scenarios in order); ``None`` for entropy.
        reset_options: env reset options applied at every reset (randomized starts).
        shaping: training reward, or ``None`` for the env's reward.
        observation: ``"env"`` or ``"body"`` (see :mod:`agents.rl.features`).
        collision_mode: ``"terminate"`` or ``"continue"``.
        settle_time: start of the steady state for ``ep_steady_rmse`` [s] (default 10 % of
            the episode).
        route: ``"vector"`` (:class:`agents.rl.vector.VectorVecEnv`), ``"robotenv"``
            (:class:`ParallelVecEnv`) or ``"supersuit"``.
        monitor: wrap in SB3's ``VecMonitor`` (episode return and length, and the
            :data:`EPISODE_METRICS` in ``monitor_file`` if given).
        monitor_file: CSV file for ``VecMonitor`` (``None``: no file).
        stagger: ``"vector"`` route only: cut every world's first episode after a random
            number of steps so the worlds run out of phase (see
            :class:`~agents.rl.vector.VectorVecEnv`).

    Returns:
        An SB3 ``VecEnv``.
    """
    if route not in ROUTES:
        raise ValueError(f"route must be one of {ROUTES}, got {route!r}")
    if not isinstance(stagger, bool):
        raise ValueError(f"stagger must be True or False, got {stagger!r}")
    if stagger and route != "vector":
        raise ValueError(f"stagger needs the 'vector' route, got route={route!r}")
    kw = dict(reset_options=reset_options, shaping=shaping, observation=observation,
              collision_mode=collision_mode, settle_time=settle_time)
    vkw = {"stagger": True} if stagger else {}
    if isinstance(scenario, (list, tuple)):
        if not scenario:
            raise ValueError("scenario: an empty list of scenarios")
        if len(scenario) > 1 and route != "vector":
            raise ValueError(
                f"several scenarios train on the 'vector' route only, got route={route!r}"
            )
        if len(scenario) == 1:
            scenario = scenario[0]
    if isinstance(scenario, (list, tuple)):
        from agents.rl.vector import ConcatVecEnv, VectorVecEnv

        venv = ConcatVecEnv(
            [VectorVecEnv(get_scenario(s), n_envs, **kw, **vkw) for s in scenario]
        )
        venv.seed(seed)
    elif route in ("vector", "robotenv"):
        if route == "vector":
            from agents.rl.vector import VectorVecEnv as cls
        else:
            cls = ParallelVecEnv
        venv = cls(get_scenario(scenario), n_envs, **kw, **vkw)
        venv.seed(seed)
    else:
        venv = _make_supersuit(get_scenario(scenario), n_envs, seed=seed, **kw)
    if monitor:
        vec_monitor = require("stable_baselines3.common.vec_env").VecMonitor
        venv = vec_monitor(venv, filename=monitor_file, info_keywords=EPISODE_METRICS)
    return venv
