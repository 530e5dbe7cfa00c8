"""A saved SB3 model as a controller: one shared policy acts for every robot.

Example:
    >>> import agents
    >>> ctrl = agents.make("ppo", "paper-fast", model="models/ppo_paper-fast_s0.zip")
    >>> actions = ctrl.act(observations, infos)   # deterministic

The model's ``VecNormalize`` statistics are loaded from ``<model>.vecnormalize.pkl`` beside
the ``.zip`` when present (as :func:`agents.rl.train.train` writes them).
"""

from __future__ import annotations

import json
import pickle
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Controller, StepResult
from agents.rl._deps import require
from agents.rl.features import OBSERVATIONS, ObservationAdapter, add_body_frame, feature_size
from robotenv.dynamics import saturate
from robotenv.observations import ObservationLayout
from robotenv.scenario import Scenario

__all__ = ["PPOPolicy", "RLPolicy", "SACPolicy", "TD3Policy", "model_paths"]


def model_paths(model: str | Path) -> tuple[Path, Path, Path]:
    """``(model.zip, model.vecnormalize.pkl, model.json)`` for a model path with or w/o .zip."""
    p = Path(model)
    stem = p.with_suffix("") if p.suffix == ".zip" else p
    return (
        stem.with_name(stem.name + ".zip"),
        stem.with_name(stem.name + ".vecnormalize.pkl"),
        stem.with_name(stem.name + ".json"),
    )


def _vecnormalize_candidates(zip_path: Path) -> list[Path]:
    """Where the statistics of a model are: ``train``'s naming, then SB3 checkpoints'."""
    out = [model_paths(zip_path)[1]]
    m = re.fullmatch(r"(.*)_(\d+)_steps", zip_path.stem)
    if m:  # CheckpointCallback: <prefix>_<n>_steps.zip + <prefix>_vecnormalize_<n>_steps.pkl
        out.append(zip_path.with_name(f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl"))
    return out


class RLPolicy(Controller):
    """A trained SB3 policy as a :class:`~agents.base.Controller` (deterministic actions).

    Args:
        scenario: the scenario the controller acts in (its observation size must match the
            model's, after re-laying out the robot and obstacle slots to the counts the run's
            JSON records, ``config.n_robot_obs`` / ``n_obstacle_obs``: see
            :class:`~agents.rl.features.ObservationAdapter`).
        model: path of the saved model (``.zip``; the suffix may be left out).
        seed: unused by a deterministic policy; accepted for the common interface.
        vecnormalize: path of the ``VecNormalize`` statistics; default ``<model>.vecnormalize.pkl``
            (or an SB3 checkpoint's ``<prefix>_vecnormalize_<n>_steps.pkl``) if it exists, and
            an error if it does not while the run's JSON says it normalized. ``False`` to
            ignore them.
        deterministic: act with the policy's mean action (default) or sample.
        project: project the policy's action onto the wheel-speed and angular-rate limits
            with the env's own :func:`robotenv.dynamics.saturate`, so that the controller
            requests only feasible actions (as the MPC agents do). The closed loop is the same
            either way, since the env applies that projection; the raw action is kept in
            ``last_result.extra["raw_actions"]``.
        device: torch device.
        n_threads: torch CPU threads to use (``None`` leaves torch's setting alone).
    """

    name = "rl"
    algo: str = ""

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        model: str | Path | None = None,
        seed: int | None = None,
        vecnormalize: str | Path | bool | None = None,
        deterministic: bool = True,
        project: bool = True,
        device: str = "cpu",
        n_threads: int | None = 1,
    ):
        super().__init__(scenario)
        if model is None:
            raise ValueError(
                f"agent {self.name!r} needs model=<path to the saved .zip>, e.g. "
                f"agents.make({self.name!r}, scenario, "
                f"model='models/{self.algo}_paper-fast_s0.zip'); "
                "train one with scripts/train_rl.py"
            )
        zip_path, vn_default, json_path = model_paths(model)
        if not zip_path.is_file():
            raise FileNotFoundError(
                f"no model at {str(zip_path)!r}; train one with "
                f"`python scripts/train_rl.py --algo {self.algo} --scenario "
                f"{self.scenario.name} --out {zip_path.parent}`"
            )
        torch = require("torch")
        sb3 = require("stable_baselines3")
        if n_threads is not None:
            torch.set_num_threads(n_threads)
        cls = getattr(sb3, self.algo.upper())
        self.model = cls.load(str(zip_path), device=device)
        self.model_path = zip_path
        self.metadata: dict[str, Any] = (
            json.loads(json_path.read_text()) if json_path.is_file() else {}
        )
        obs_shape = self.model.observation_space.shape
        config = self.metadata.get("config", {})
        # the slot counts the policy was trained with (train's n_robot_obs, n_obstacle_obs):
        # the env's observations are re-laid out to them
        override = {
            k: config[k] for k in ("n_robot_obs", "n_obstacle_obs") if config.get(k) is not None
        }
        self.policy_layout = (
            ObservationLayout(self.scenario.replace(**override)) if override else self.layout
        )
        """The layout of the observations the policy was trained on."""
        self._adapt = ObservationAdapter(self.layout, self.policy_layout, self.scenario)
        # the policy's input: from the run's config, else told apart by its length
        observation = config.get("observation")
        if observation is None:
            observation = next(
                (o for o in OBSERVATIONS if (feature_size(self.layout, o),) == obs_shape), "env"
            )
        self.observation = observation
        expected = (feature_size(self.policy_layout, observation),)
        if obs_shape != expected:
            raise ValueError(
                f"model {str(zip_path)!r} takes observations of shape {obs_shape}, scenario "
                f"{self.scenario.name!r} gives {expected} ({observation!r} features): use the "
                "scenario it was trained on (or one with as many robots, look-ahead points and "
                "obstacles)"
            )
        if vecnormalize is False:
            vn_path = None
        elif vecnormalize is None or vecnormalize is True:
            vn_path = next((p for p in _vecnormalize_candidates(zip_path) if p.is_file()), None)
            trained_with = self.metadata.get("config", {}).get("normalize")
            if vn_path is None and (vecnormalize is True or trained_with):
                raise FileNotFoundError(
                    f"no VecNormalize statistics at {str(vn_default)!r} (the model was trained "
                    "with normalized observations); pass vecnormalize=<path>"
                )
        else:
            vn_path = Path(vecnormalize)
            if not vn_path.is_file():
                raise FileNotFoundError(f"no VecNormalize statistics at {str(vn_path)!r}")
        self._normalizer = None
        if vn_path is not None:
            require("stable_baselines3.common.vec_env")
            with open(vn_path, "rb") as f:
                self._normalizer = pickle.load(f)
            self._normalizer.training = False
        self.vecnormalize_path = vn_path
        self.deterministic = deterministic
        self.project = project

    def reset(self, seed: int | None = None) -> None:  # noqa: D102
        super().reset(seed)
        if seed is not None:
            self.model.set_random_seed(seed)

    def act(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]] | None = None
    ) -> dict[str, np.ndarray]:
        """One action per robot from its own observation, through the shared policy."""
        t0 = time.perf_counter()
        self.check_inputs(observations, infos)
        obs = np.stack([np.asarray(observations[a], dtype=np.float32) for a in self.agents])
        obs = self._adapt(obs)
        if self.observation == "body":
            obs = add_body_frame(obs, self.policy_layout)
        if self._normalizer is not None:
            obs = self._normalizer.normalize_obs(obs).astype(np.float32)
        actions, _ = self.model.predict(obs, deterministic=self.deterministic)
        raw = np.asarray(actions, dtype=np.float64).reshape(len(self.agents), 2)
        actions = raw
        if self.project:
            rb = self.scenario.robot
            actions = saturate(raw, rb.wheel_base, rb.max_wheel_speed, rb.max_angular_rate).wheels
        self.last_result = StepResult(
            actions=actions,
            solve_time=time.perf_counter() - t0,
            status="ok",
            extra={"raw_actions": raw},
        )
        return self._actions_dict(actions)


class PPOPolicy(RLPolicy):
    """A saved Stable-Baselines3 PPO model as a controller."""

    name = "ppo"
    algo = "ppo"


class SACPolicy(RLPolicy):
    """A saved Stable-Baselines3 SAC model as a controller."""

    name = "sac"
    algo = "sac"


class TD3Policy(RLPolicy):
    """A saved Stable-Baselines3 TD3 model as a controller."""

    name = "td3"
    algo = "td3"
