"""Record the MPC controllers' actions in closed loop (run once; pins today's behaviour).

``python tests/mpc/record_actions.py`` writes ``tests/mpc/data/actions_v0.npz``: for each
controller, the wheel speeds it chose over a short ``paper-fast`` episode (seed 0, reset
noise). ``test_stale_info.py`` requires the same actions to the last bit with the
disturbances off, so the support for stale information changed nothing else. The fixture
predates the line-of-sight heading term, so the controllers are built with its two weights
(``heading_lookahead``, ``heading_gate``) at 0, which is exactly the older cost, and with the
1 s horizon in blocks of (2, 3, 5) steps (``mopso``'s default became 2 s later), and ``mopso``
with its inertia of then (:data:`PINNED`: 0.4, which the default still is on two robots).
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np

import agents
import robotenv
from agents.mpc.problem import MPCWeights
from robotenv.io import atomic_write_bytes

AGENTS = ("pso", "ws", "mopso")
STEPS = 12
OPTIONS = {"start_noise": 0.03, "heading_noise": 0.2}
PATH = Path(__file__).with_name("data") / "actions_v0.npz"
PINNED = {"mopso": {"inertia": 0.4}}
"""Options that have changed default since the fixture was recorded."""


def actions(name: str, steps: int = STEPS) -> np.ndarray:
    """``(steps, n, 2)`` actions of controller ``name`` on paper-fast, seed 0."""
    env = robotenv.parallel_env(scenario="paper-fast")
    v0 = dataclasses.replace(MPCWeights(), heading_lookahead=0.0, heading_gate=0.0)
    ctrl = agents.make(name, "paper-fast", seed=0, weights=v0, horizon=10,
                       move_blocking=(2, 3, 5), **PINNED.get(name, {}))
    obs, infos = env.reset(seed=0, options=OPTIONS)
    ctrl.reset(seed=0)
    out = []
    for _ in range(steps):
        act = ctrl.act(obs, infos)
        out.append(np.stack([act[a] for a in env.possible_agents]))
        obs, _, _, _, infos = env.step(act)
    return np.array(out)


def main() -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **{name: actions(name) for name in AGENTS})
    atomic_write_bytes(PATH, buf.getvalue())
    print(f"wrote {PATH}")


if __name__ == "__main__":
    main()
