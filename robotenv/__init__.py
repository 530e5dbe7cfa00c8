"""robotenv: differential-drive robots tracking virtual leaders, as a PettingZoo environment.

Example:
    >>> import robotenv
    >>> env = robotenv.parallel_env()          # the paper scenario
    >>> obs, infos = env.reset(seed=0)
"""

from __future__ import annotations

from typing import Any

from robotenv.env import RobotTrackingEnv
from robotenv.observations import ObservationLayout
from robotenv.scenario import (
    PRESETS,
    Disturbances,
    Lissajous,
    Obstacle,
    RewardWeights,
    RobotSpec,
    Scenario,
    get_scenario,
    load_scenario,
    preset_names,
)
from robotenv.suite import suite, suite_names  # noqa: E402  (after scenario: suite needs it)
from robotenv.vector import VectorRobotEnv, vector_env

__version__ = "0.1.0"

__all__ = [
    "PRESETS",
    "Disturbances",
    "Lissajous",
    "ObservationLayout",
    "Obstacle",
    "RewardWeights",
    "RobotSpec",
    "RobotTrackingEnv",
    "VectorRobotEnv",
    "Scenario",
    "env",
    "get_scenario",
    "load_scenario",
    "parallel_env",
    "preset_names",
    "raw_env",
    "suite",
    "suite_names",
    "vector_env",
]

ENV_ID = "robotenv/RobotTracking-v0"

raw_env = RobotTrackingEnv
"""The parallel environment class (``raw_env(**kwargs)`` builds it)."""


def parallel_env(**kwargs: Any) -> RobotTrackingEnv:
    """Build the parallel environment; see :class:`RobotTrackingEnv` for the arguments."""
    return RobotTrackingEnv(**kwargs)


def env(**kwargs: Any):
    """Build the AEC version (through PettingZoo's ``parallel_to_aec``)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(RobotTrackingEnv(**kwargs))


def _register() -> None:
    try:
        from pettingzoo import register
    except ImportError:  # older PettingZoo without a registry
        return
    import warnings

    from pettingzoo import aec_registry, parallel_registry

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if ENV_ID not in parallel_registry:
            register("parallel", ENV_ID, entry_point="robotenv:parallel_env")
        if ENV_ID not in aec_registry:
            register("aec", ENV_ID, entry_point="robotenv:env")


_register()
