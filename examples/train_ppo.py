"""Train PPO briefly, then compare it with the MPC agents in one table.

The training is the project's (``agents.rl.train``: parameter sharing over robots, shaped
reward, normalized observations; ``scripts/train_rl.py`` is its command line). The budget
here is a first look only: the trained models the README reports use millions of timesteps.

    python examples/train_ppo.py                        # 200k timesteps, seeds 0-1
    python examples/train_ppo.py --timesteps 4096 --steps 60 --seeds 1   # a smoke run
"""

import argparse
import sys
from pathlib import Path

from agents.rl.train import TrainConfig, train
from harness import report
from harness.evaluation import evaluate

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--scenario", default="paper-fast")
p.add_argument("--timesteps", type=int, default=200_000, help="PPO budget (default: 200000)")
p.add_argument("--seeds", type=int, default=2, help="evaluation seeds 0..N-1 (default: 2)")
p.add_argument("--steps", type=int, default=None, help="episode length (default: full)")
p.add_argument("--out", default="results/examples/train_ppo")
args = p.parse_args()

small = args.timesteps < 50_000  # smoke budgets: shorter rollouts, no periodic evaluation
config = TrainConfig(
    algo="ppo",
    scenario=args.scenario,
    timesteps=args.timesteps,
    n_envs=2,
    out=str(Path(args.out) / "models"),
    eval_freq=0 if small else 50_000,
    checkpoint_freq=0,
    progress_bar=sys.stderr.isatty(),
    # 3e-4: the default 1e-4 is chosen for runs of millions of timesteps (docs/rl.md)
    hyperparams={"learning_rate": 3e-4,
                 **({"n_steps": 256, "batch_size": 256, "n_epochs": 2} if small else {})},
)
print(f"training PPO on {args.scenario} for {args.timesteps} timesteps")
trained = train(config)
print(f"model: {trained.model_path} ({trained.wall_time:.0f} s, "
      f"{trained.env_steps_per_second:.0f} env steps/s)")

res = evaluate(["ppo", "pso", "mopso", "ws"], args.scenario, range(args.seeds),
               out=Path(args.out) / "eval", steps=args.steps,
               options={"ppo": {"model": str(trained.model_path)}}, figures=False, say=print)
print(report.summary_table(res.summary))
