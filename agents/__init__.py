"""Controllers that act in robotenv, all behind one interface.

NMPC agents (PSO, MOPSO, weighted sum), reference controllers (IPOPT NMPC, a tracking law) and
RL policies.

Example:
    >>> import agents, robotenv
    >>> ctrl = agents.make("mopso", "paper-fast", seed=0)
    >>> env = robotenv.parallel_env(scenario="paper-fast")
    >>> obs, infos = env.reset(seed=0); ctrl.reset(seed=0)
    >>> actions = ctrl.act(obs, infos)
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from agents.base import Controller, StepResult, WorldView, read_world

__all__ = [
    "Controller",
    "StepResult",
    "WorldView",
    "available",
    "load_class",
    "make",
    "read_world",
    "register",
    "target",
]

# name -> "module:attribute" of the controller class; imported lazily so that optional
# dependencies (casadi, torch) are only needed by the agents that use them.
_REGISTRY: dict[str, str] = {}


def register(name: str, target: str) -> None:
    """Make ``agents.make(name, ...)`` build the class at ``"module:Class"``."""
    _REGISTRY[name] = target


def available() -> list[str]:
    """Names accepted by :func:`make`."""
    return list(_REGISTRY)


def target(name: str) -> str:
    """The ``"module:Class"`` registered as ``name``."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown agent {name!r}; available: {', '.join(available())}")
    return _REGISTRY[name]


def load_class(name: str) -> type[Controller]:
    """Import and return the controller class registered as ``name`` (without building it)."""
    module, attr = target(name).split(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise ImportError(f"agent {name!r} cannot be imported ({module}): {exc}") from exc


def make(name: str, scenario: Any = None, **options: Any) -> Controller:
    """Build the controller ``name`` for ``scenario`` (preset name, TOML path or Scenario).

    Options are the controller class's keyword arguments; an unknown option fails at once.
    """
    cls = load_class(name)
    params = inspect.signature(cls.__init__).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        allowed = [k for k, p in params.items() if p.kind is p.KEYWORD_ONLY]
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise ValueError(
                f"unknown option(s) {unknown} for agent {name!r}; allowed: {', '.join(allowed)}"
            )
    return cls(scenario, **options)


# --- the known agents (in table order) ----------------------------------------------------
register("pso", "agents.mpc.pso_nmpc:PSONMPC")
register("mopso", "agents.mpc.mopso_nmpc:MOPSONMPC")
register("ws", "agents.mpc.ws_mompc:WSMOMPC")
register("ipopt", "agents.reference.ipopt_nmpc:IpoptNMPC")
register("ipopt-central", "agents.reference.ipopt_nmpc:CentralIpoptNMPC")
register("tracker", "agents.reference.tracker:KanayamaTracker")
register("ppo", "agents.rl.policy:PPOPolicy")
register("sac", "agents.rl.policy:SACPolicy")
register("td3", "agents.rl.policy:TD3Policy")
