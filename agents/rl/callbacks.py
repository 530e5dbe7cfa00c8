"""SB3 callbacks: episode metrics to the logger, an evaluation that logs them too, a progress bar.

All of them read the :data:`~agents.rl.vec_env.EPISODE_METRICS` that the vector env puts in
the infos of an episode's last step.
"""

from __future__ import annotations

import math
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl._deps import require
from agents.rl.vec_env import EPISODE_METRICS

__all__ = [
    "EpisodeMetricsCallback",
    "MetricsEvalCallback",
    "ProgressBarCallback",
    "SaveVecNormalizeCallback",
    "StopAtTimestepsCallback",
    "StopFlagCallback",
    "WallTimeLimitCallback",
    "summarize_episodes",
]

_callbacks = require("stable_baselines3.common.callbacks")
BaseCallback = _callbacks.BaseCallback
EvalCallback = _callbacks.EvalCallback

# logger key -> (episode metric, reduction)
_LOGGED = {
    "tracking_rmse": "ep_tracking_rmse",
    "steady_rmse": "ep_steady_rmse",
    "collision_rate": "ep_collision",
    "min_robot_distance": "ep_min_robot_distance",
    "min_obstacle_clearance": "ep_min_obstacle_clearance",
    "env_return": "ep_env_return",
}


def summarize_episodes(episodes: list[dict[str, float]]) -> dict[str, float]:
    """Means of the logged metrics over per-robot episodes (NaN-aware; min distances as means)."""
    out: dict[str, float] = {}
    for key, metric in _LOGGED.items():
        vals = np.array([ep[metric] for ep in episodes if metric in ep], dtype=float)
        vals = vals[np.isfinite(vals)]
        out[key] = float(vals.mean()) if vals.size else float("nan")
    return out


def _episode_metrics(info: dict[str, Any]) -> dict[str, float] | None:
    if "ep_tracking_rmse" not in info:
        return None
    return {k: float(info[k]) for k in EPISODE_METRICS if k in info}


class EpisodeMetricsCallback(BaseCallback):
    """Log the means of the last ``window`` episodes' metrics under ``rollout/``.

    Logged keys: ``rollout/tracking_rmse``, ``steady_rmse`` [m], ``collision_rate`` (share of
    robot-episodes that ended in a contact), ``min_robot_distance``, ``min_obstacle_clearance``
    [m] and ``env_return`` (the env's own reward, whatever the training reward).
    """

    def __init__(self, window: int = 100, verbose: int = 0):
        super().__init__(verbose)
        self.episodes: deque[dict[str, float]] = deque(maxlen=window)

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        if dones is None:
            return True
        # the method, not np.any's dispatch: this runs at every vector step
        if not (dones.any() if isinstance(dones, np.ndarray) else np.any(dones)):
            return True
        infos = self.locals.get("infos", [])
        new = False
        for i in np.flatnonzero(dones):
            m = _episode_metrics(infos[i])
            if m is not None:
                self.episodes.append(m)
                new = True
        if new:
            for key, value in summarize_episodes(list(self.episodes)).items():
                if math.isfinite(value):
                    self.logger.record(f"rollout/{key}", value)
        return True


class MetricsEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that also logs the episode metrics under ``eval/``.

    After each evaluation :attr:`last_metrics` holds the metrics' means over its episodes.
    """

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self._eval_episodes: list[dict[str, float]] = []
        self.last_metrics: dict[str, float] = {}

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if locals_.get("done"):
            m = _episode_metrics(locals_.get("info", {}))
            if m is not None:
                self._eval_episodes.append(m)
                # recorded at every episode end: the values dumped are the means over all
                summary = summarize_episodes(self._eval_episodes)
                for key, value in summary.items():
                    if math.isfinite(value):
                        self.logger.record(f"eval/{key}", value)
                self.last_metrics = summary

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self._eval_episodes = []
        return super()._on_step()


class SaveVecNormalizeCallback(BaseCallback):
    """Save the training env's ``VecNormalize`` statistics to ``path`` (e.g. on a new best)."""

    def __init__(self, path: str | Path, verbose: int = 0):
        super().__init__(verbose)
        self.path = Path(path)

    def _on_step(self) -> bool:
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            vn.save(str(self.path))
        return True


class WallTimeLimitCallback(BaseCallback):
    """Stop training once ``seconds`` of wall time have passed since it started."""

    def __init__(self, seconds: float, verbose: int = 0):
        super().__init__(verbose)
        self.seconds = seconds
        self._t0 = 0.0
        self.stopped = False

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()

    def _on_step(self) -> bool:
        if time.perf_counter() - self._t0 < self.seconds:
            return True
        self.stopped = True
        return False


class StopAtTimestepsCallback(BaseCallback):
    """Stop training once ``total`` timesteps are done, to within one vector step.

    SB3's ``learn(total)`` finishes the rollout in progress, so PPO overshoots to a whole number
    of rollouts (``n_envs * n_robots * n_steps`` timesteps each). This stops at ``total``
    instead; an on-policy rollout that reaches ``total`` exactly at its last step still gets
    its update, while the steps of a last partial rollout are collected but not learned from.
    """

    def __init__(self, total: int, verbose: int = 0):
        super().__init__(verbose)
        self.total = total

    def _on_step(self) -> bool:
        if self.num_timesteps < self.total:
            return True
        n_steps, n_rollout = self.locals.get("n_steps"), self.locals.get("n_rollout_steps")
        if n_steps is not None and n_rollout is not None and n_steps + 1 >= n_rollout:
            return True  # last step of an on-policy rollout: let SB3 update and end
        return False


class StopFlagCallback(BaseCallback):
    """Stop training at the next step once ``flag["signal"]`` is set (by a signal handler)."""

    def __init__(self, flag: dict[str, Any], verbose: int = 0):
        super().__init__(verbose)
        self.flag = flag

    def _on_step(self) -> bool:
        return self.flag.get("signal") is None


class ProgressBarCallback(BaseCallback):
    """A tqdm progress bar over the run's timesteps (tqdm is a core dependency; rich is not)."""

    def __init__(self, total: int):
        super().__init__()
        self.total = total
        self._bar = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self._bar = tqdm(total=self.total, unit="step", unit_scale=True, dynamic_ncols=True)
        self._last = self.num_timesteps

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(self.num_timesteps - self._last)
            self._last = self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
