"""RL baselines: Stable-Baselines3 training in robotenv, trained policies as controllers.

Everything here needs the ``rl`` extra (``pip install "robotenv[rl]"``); it is imported lazily,
so ``import agents.rl`` works without it and the first use names what to install.

* :mod:`agents.rl.vec_env`: the parameter-sharing vector env (one slot per robot).
* :mod:`agents.rl.vector`: its ``"vector"`` route, all copies in one compiled call.
* :mod:`agents.rl.rewards`: the shaped training reward (a PettingZoo wrapper).
* :mod:`agents.rl.callbacks`: episode metrics to SB3's logger, evaluation, progress bar.
* :mod:`agents.rl.train`: :class:`TrainConfig` and :func:`train`.
* :mod:`agents.rl.lean_ppo`: ``LeanPPO``, SB3's PPO with the same update and less overhead.
* :mod:`agents.rl.fast_update`: PPO's update (and optionally the rollout's policy call) for
  the default MLP policy written out without autograd: the same algorithm, not the same bits.
* :mod:`agents.rl.policy`: :class:`PPOPolicy`, :class:`SACPolicy`, :class:`TD3Policy`.
* :mod:`agents.rl.single`: a single-agent Gymnasium adapter (for SB3's ``check_env``).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "INSTALL_HINT",
    "PPOPolicy",
    "SACPolicy",
    "ShapedReward",
    "TD3Policy",
    "TrainConfig",
    "VectorVecEnv",
    "make_vec_env",
    "train",
]

INSTALL_HINT = 'pip install "robotenv[rl]"'

_LAZY = {
    "PPOPolicy": "agents.rl.policy",
    "SACPolicy": "agents.rl.policy",
    "TD3Policy": "agents.rl.policy",
    "ShapedReward": "agents.rl.rewards",
    "TrainConfig": "agents.rl.train",
    "train": "agents.rl.train",
    "make_vec_env": "agents.rl.vec_env",
    "VectorVecEnv": "agents.rl.vector",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'agents.rl' has no attribute {name!r}")
