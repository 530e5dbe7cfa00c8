"""Lazy imports of the optional RL dependencies, failing with the install hint."""

from __future__ import annotations

import importlib
from types import ModuleType

INSTALL_HINT = 'pip install "robotenv[rl]"'


def require(module: str) -> ModuleType:
    """Import ``module`` (torch, stable_baselines3, supersuit, ...) or say how to install it.

    Raises:
        ImportError: naming the missing package and the install command.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        raise ImportError(
            f"the RL agents need {top!r}, which is not installed ({exc}); install the RL extra "
            f"with `{INSTALL_HINT}` (install torch's CPU wheel first to avoid a CUDA build)"
        ) from exc


def versions() -> dict[str, str | None]:
    """Versions of the packages a training run depends on (``None`` if not installed)."""
    import platform
    from importlib import metadata

    out: dict[str, str | None] = {"python": platform.python_version()}
    for dist in (
        "robotenv",
        "numpy",
        "torch",
        "stable-baselines3",
        "supersuit",
        "gymnasium",
        "pettingzoo",
        "tensorboard",
    ):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out
