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
    "DEFAULT_VARIANT",
    "Controller",
    "StepResult",
    "WorldView",
    "available",
    "load_class",
    "make",
    "read_world",
    "register",
    "resolve",
    "target",
    "variants",
]

# name -> "module:attribute" of the controller class; imported lazily so that optional
# dependencies (casadi, torch) are only needed by the agents that use them. A name of the form
# "base:variant" registers a variant of "base" (see variants()).
_REGISTRY: dict[str, str] = {}
DEFAULT_VARIANT = "default"
"""The variant a bare name means (the project's improved controllers)."""


def register(name: str, target: str) -> None:
    """Make ``agents.make(name, ...)`` build the class at ``"module:Class"``.

    ``name = "base:variant"`` registers a variant of the already registered ``base``.
    """
    base, _, var = name.partition(":")
    if var and base not in _REGISTRY:
        raise ValueError(f"register {base!r} before its variant {name!r}")
    if var == DEFAULT_VARIANT:
        raise ValueError(f"{name!r}: the {DEFAULT_VARIANT!r} variant is the bare name {base!r}")
    _REGISTRY[name] = target


def available(with_variants: bool = False) -> list[str]:
    """Names accepted by :func:`make`: the agents, and with ``with_variants`` their variants."""
    return [k for k in _REGISTRY if with_variants or ":" not in k]


def variants(name: str) -> list[str]:
    """The variants of agent ``name`` (``"default"`` first), e.g. ``["default", "paper"]``."""
    base = name.partition(":")[0]
    if base not in _REGISTRY:
        raise ValueError(f"unknown agent {base!r}; available: {', '.join(available())}")
    return [DEFAULT_VARIANT] + [k.partition(":")[2] for k in _REGISTRY
                                if k.partition(":")[0] == base and ":" in k]


def resolve(name: str, variant: str | None = None) -> str:
    """The registered name of ``name`` (``"mopso"`` or ``"mopso:paper"``) in ``variant``.

    ``resolve("mopso", "paper") == resolve("mopso:paper") == "mopso:paper"``;
    ``resolve("mopso:default") == "mopso"``.

    Raises:
        ValueError: for an unknown agent or variant (listing the allowed ones), or a variant
            given both in the name and as ``variant`` that differ.
    """
    if not isinstance(name, str):
        raise ValueError(f"agent name must be a string, got {name!r}")
    base, _, var = name.partition(":")
    if variant is not None and var and variant != var:
        raise ValueError(f"agent {name!r} names variant {var!r} but variant={variant!r} was given")
    var = var or (DEFAULT_VARIANT if variant is None else variant)
    allowed = variants(base)
    if var not in allowed:
        raise ValueError(
            f"unknown variant {var!r} of agent {base!r}; allowed: {', '.join(allowed)}"
        )
    return base if var == DEFAULT_VARIANT else f"{base}:{var}"


def target(name: str) -> str:
    """The ``"module:Class"`` registered as ``name`` (``"base"`` or ``"base:variant"``)."""
    return _REGISTRY[resolve(name)]


def load_class(name: str) -> type[Controller]:
    """Import and return the controller class registered as ``name`` (without building it)."""
    module, attr = target(name).split(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise ImportError(f"agent {name!r} cannot be imported ({module}): {exc}") from exc


def make(name: str, scenario: Any = None, *, variant: str | None = None,
         **options: Any) -> Controller:
    """Build the controller ``name`` for ``scenario`` (preset name, TOML path or Scenario).

    ``name`` may carry a variant, ``"mopso:paper"``, or the variant be given as ``variant=``
    (``"default"`` when neither is). The variant sets the defaults of the options; options are
    the controller class's keyword arguments, and every one passed explicitly replaces the
    variant's value. An unknown option fails at once.
    """
    full = resolve(name, variant)
    cls = load_class(full)
    params = inspect.signature(cls.__init__).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        allowed = [k for k, p in params.items() if p.kind is p.KEYWORD_ONLY]
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise ValueError(
                f"unknown option(s) {unknown} for agent {full!r}; allowed: {', '.join(allowed)}"
            )
    return cls(scenario, **options)


# --- the known agents (in table order) ----------------------------------------------------
register("pso", "agents.mpc.pso_nmpc:PSONMPC")
register("mopso", "agents.mpc.mopso_nmpc:MOPSONMPC")
register("ws", "agents.mpc.ws_mompc:WSMOMPC")
register("pso:paper", "agents.mpc.pso_nmpc:PaperPSONMPC")
register("mopso:paper", "agents.mpc.mopso_nmpc:PaperMOPSONMPC")
register("ws:paper", "agents.mpc.ws_mompc:PaperWSMOMPC")
register("ipopt", "agents.reference.ipopt_nmpc:IpoptNMPC")
register("ipopt-central", "agents.reference.ipopt_nmpc:CentralIpoptNMPC")
register("tracker", "agents.reference.tracker:KanayamaTracker")
register("ppo", "agents.rl.policy:PPOPolicy")
register("sac", "agents.rl.policy:SACPolicy")
register("td3", "agents.rl.policy:TD3Policy")
