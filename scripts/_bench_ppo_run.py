"""One PPO training timed in a fresh process: the worker of ``benchmark.py vector``'s PPO table.

Run: ``python scripts/_bench_ppo_run.py '<json>'`` with ``PYTHONPATH`` pointing at the source
tree to measure (this worktree, or a checkout of an older commit such as the baseline of
``--ppo-baseline``). The JSON holds ``TrainConfig`` keyword arguments, only fields that the
measured tree knows (a tree without ``check_distributions`` keeps torch's default: checks on).
It prints one JSON line: ``sps`` (timesteps per second of wall time in ``learn``, as
``TrainResult.steps_per_second``), ``cpu_rollouts`` and ``cpu_updates`` (process CPU seconds
per 1,000 timesteps in SB3's ``collect_rollouts`` and ``train``), ``timesteps`` and ``source``
(the directory ``agents`` was imported from, so a wrong ``PYTHONPATH`` shows).

Every run gets a fresh process so none inherits another's compiled kernels, torch state or
allocator; the env kernels are loaded (one reset and step of a parallel env) before the clock
starts, so a numba cache load does not count against one tree and not the other. SB3's
fallback logger (``learn()`` on a model without ``set_logger``, in a tree that trains so) would
leave an empty ``/tmp/SB3-<date>`` folder per run; ``$SB3_LOGDIR`` points it into the run's
temporary folder.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    """Run the training described by ``argv[0]`` (JSON) and print the result line."""
    spec = json.loads(argv[0])

    import torch
    from stable_baselines3 import PPO

    import agents
    import robotenv
    from agents.rl.train import TrainConfig, train

    env = robotenv.parallel_env(scenario=spec.get("scenario", "paper-fast"))
    env.reset(seed=0)
    env.step({a: env.action_space(a).sample() * 0.0 for a in env.agents})
    cpu = {"collect_rollouts": 0.0, "train": 0.0}
    depth = {name: 0 for name in cpu}

    def timed(name, original):
        def wrapper(self, *args, **kwargs):
            depth[name] += 1  # LeanPPO's may call PPO's: count the time once
            t0 = time.process_time()
            try:
                return original(self, *args, **kwargs)
            finally:
                depth[name] -= 1
                if depth[name] == 0:
                    cpu[name] += time.process_time() - t0

        return wrapper

    for name in cpu:
        setattr(PPO, name, timed(name, getattr(PPO, name)))
    try:
        from agents.rl.lean_ppo import LeanPPO
    except ImportError:  # a tree from before the lean update
        pass
    else:  # it overrides PPO.train (and, since the lean rollout, collect_rollouts)
        for name in cpu:
            if name in vars(LeanPPO):
                setattr(LeanPPO, name, timed(name, vars(LeanPPO)[name]))
    with tempfile.TemporaryDirectory() as out:
        os.environ["SB3_LOGDIR"] = str(Path(out) / "sb3-fallback-log")
        res = train(TrainConfig(out=out, **spec))
    per_k = 1000.0 / max(res.timesteps, 1)
    print(
        json.dumps(
            {
                "sps": res.steps_per_second,
                "cpu_rollouts": cpu["collect_rollouts"] * per_k,
                "cpu_updates": cpu["train"] * per_k,
                "timesteps": res.timesteps,
                "source": str(Path(agents.__file__).resolve().parent.parent),
                "threads": torch.get_num_threads(),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
