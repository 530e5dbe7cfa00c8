"""Record reference trajectories of the env (run once; the fixture pins today's behaviour).

``python tests/env/record_trajectories.py`` writes ``tests/env/data/trajectories_v0.npz``:
for each case (scenario, seed, reset options) the observations, rewards and true poses of a
rollout under random wheel speeds drawn from ``numpy.random.default_rng(seed + 1000)``.
``test_disturbances.py`` replays the same actions and requires bit-identical results with
every disturbance off.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

import robotenv
from robotenv.io import atomic_write_bytes

CASES = [
    ("paper-fast", 0, {}),
    ("paper-fast", 3, {"start_noise": 0.05, "heading_noise": 0.5, "phase_noise": 0.3}),
    ("ring-3", 1, {"start_noise": 0.02}),
    ("single", 2, {}),
]
STEPS = 120
PATH = Path(__file__).with_name("data") / "trajectories_v0.npz"


def rollout(scenario: str, seed: int, options: dict, steps: int = STEPS) -> dict[str, np.ndarray]:
    """Observations, rewards, poses and actions of one rollout (collisions continue)."""
    env = robotenv.parallel_env(scenario=scenario, collision_mode="continue")
    obs, infos = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(seed + 1000)
    n = len(env.possible_agents)
    acts = rng.uniform(-0.8, 0.8, (steps, n, 2)).astype(np.float32)
    o, p, r, w = [np.stack([obs[a] for a in env.possible_agents])], [], [], []
    p.append(np.stack([np.array(infos[a]["pose"]) for a in env.possible_agents]))
    for k in range(steps):
        obs, rew, _, _, infos = env.step(dict(zip(env.possible_agents, acts[k], strict=True)))
        o.append(np.stack([obs[a] for a in env.possible_agents]))
        p.append(np.stack([np.array(infos[a]["pose"]) for a in env.possible_agents]))
        w.append(np.stack([np.array(infos[a]["wheels"]) for a in env.possible_agents]))
        r.append([rew[a] for a in env.possible_agents])
    return {"obs": np.array(o), "poses": np.array(p), "wheels": np.array(w),
            "rewards": np.array(r), "actions": acts}


def main() -> None:
    arrays = {}
    for k, (sc, seed, opts) in enumerate(CASES):
        for name, arr in rollout(sc, seed, opts).items():
            arrays[f"{k}_{name}"] = arr
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(PATH, buf.getvalue())
    print(f"wrote {PATH} ({len(buf.getvalue())} bytes)")


if __name__ == "__main__":
    main()
