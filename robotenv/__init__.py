"""robotenv: differential-drive robots tracking virtual leaders, as a PettingZoo environment.

Example:
    >>> import robotenv
    >>> env = robotenv.parallel_env()          # the paper scenario
    >>> obs, infos = env.reset(seed=0)
"""

from __future__ import annotations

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


def parallel_env(
    scenario: str | Scenario | None = None,
    render_mode: str | None = None,
    collision_mode: str = "terminate",
    max_cycles: int | None = None,
) -> RobotTrackingEnv:
    """Build the parallel environment.

    Args:
        scenario: preset name (``robotenv.preset_names()``), a suite name such as
            ``"suite:v1/test/7"``, a TOML path or a :class:`Scenario` (default ``"paper"``).
        render_mode: ``None``, ``"rgb_array"`` (``render()`` returns an RGB image) or
            ``"human"`` (a matplotlib window; a warning where none can open).
        collision_mode: ``"terminate"`` (a contact ends the episode) or ``"continue"``.
        max_cycles: episode length in steps, overriding the scenario's ``max_steps``.
    """
    return RobotTrackingEnv(scenario=scenario, render_mode=render_mode,
                            collision_mode=collision_mode, max_cycles=max_cycles)


def env(
    scenario: str | Scenario | None = None,
    render_mode: str | None = None,
    collision_mode: str = "terminate",
    max_cycles: int | None = None,
):
    """Build the AEC version (through ``parallel_to_aec``); arguments as :func:`parallel_env`."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario=scenario, render_mode=render_mode,
                                        collision_mode=collision_mode, max_cycles=max_cycles))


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
