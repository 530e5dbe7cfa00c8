"""A quick closed-loop check of a controller, for training scripts and tests.

The full evaluation (recorded episodes, every metric, tables and figures) is
``scripts/evaluate.py``; this is the few numbers a training run reports at its end, with the
same conventions: steady state from 10 % of the episode on, a collision when the env reports a
contact.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np

from agents.base import Controller
from robotenv.scenario import Scenario, get_scenario

__all__ = ["EpisodeSummary", "rollout", "summarize"]


class EpisodeSummary(NamedTuple):
    """One closed-loop episode."""

    seed: int
    """Seed of ``env.reset`` and ``controller.reset``."""
    steps: int
    """Steps run."""
    collided: bool
    """Whether any contact occurred."""
    rmse: float
    """Tracking RMSE over all robots and steps [m]."""
    steady_rmse: float
    """Tracking RMSE over all robots from the settling time on [m] (NaN if never reached)."""
    min_robot_distance: float
    """Smallest centre-to-centre distance between robots [m]."""
    min_obstacle_clearance: float
    """Smallest air gap to an obstacle [m]."""
    env_return: float
    """Sum over steps of the robots' mean env reward."""


def rollout(
    controller: Controller,
    scenario: str | Scenario | None,
    seeds: Iterable[int],
    *,
    reset_options: dict[str, float] | None = None,
    collision_mode: str = "terminate",
    settling_fraction: float = 0.10,
) -> list[EpisodeSummary]:
    """Run ``controller`` for one episode per seed and summarize each."""
    import robotenv

    sc = get_scenario(scenario)
    env = robotenv.parallel_env(scenario=sc, collision_mode=collision_mode)
    t_settle = settling_fraction * sc.duration
    out = []
    for seed in seeds:
        obs, infos = env.reset(seed=int(seed), options=dict(reset_options or {}))
        controller.reset(seed=int(seed))
        sq: list[float] = []
        sq_steady: list[float] = []
        collided = False
        dmin = math.inf
        cmin = math.inf
        ret = 0.0
        steps = 0
        while env.agents:
            actions = controller.act(obs, infos)
            obs, rewards, terms, truncs, infos = env.step(actions)
            steps += 1
            ret += float(np.mean(list(rewards.values())))
            for info in infos.values():
                e2 = info["tracking_error"] ** 2
                sq.append(e2)
                if info["time"] >= t_settle - 1e-9:
                    sq_steady.append(e2)
                collided |= info["robot_collision"] or info["obstacle_collision"]
                dmin = min(dmin, info["robot_distance"])
                cmin = min(cmin, info["obstacle_clearance"])
        out.append(
            EpisodeSummary(
                seed=int(seed),
                steps=steps,
                collided=bool(collided),
                rmse=math.sqrt(np.mean(sq)) if sq else math.nan,
                steady_rmse=math.sqrt(np.mean(sq_steady)) if sq_steady else math.nan,
                min_robot_distance=dmin,
                min_obstacle_clearance=cmin,
                env_return=ret,
            )
        )
    env.close()
    return out


def summarize(episodes: list[EpisodeSummary]) -> dict[str, Any]:
    """Collision rate and the means of the other fields over episodes."""
    steady = [e.steady_rmse for e in episodes if not e.collided and math.isfinite(e.steady_rmse)]
    return {
        "episodes": len(episodes),
        "collision_rate": float(np.mean([e.collided for e in episodes])) if episodes else math.nan,
        "steady_rmse": float(np.mean([e.steady_rmse for e in episodes])) if episodes else math.nan,
        "steady_rmse_no_collision": float(np.mean(steady)) if steady else math.nan,
        "rmse": float(np.mean([e.rmse for e in episodes])) if episodes else math.nan,
        "min_robot_distance": min((e.min_robot_distance for e in episodes), default=math.nan),
        "min_obstacle_clearance": min(
            (e.min_obstacle_clearance for e in episodes), default=math.nan
        ),
        "mean_steps": float(np.mean([e.steps for e in episodes])) if episodes else math.nan,
    }
