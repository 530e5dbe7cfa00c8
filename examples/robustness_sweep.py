"""A scenario file of your own and a robustness sweep over one disturbance.

``examples/scenario.toml`` is the paper-fast crossing with a third obstacle moving back and
forth across the lower loop, sensor noise and a one-step communication delay (every field
commented). This script runs the agents on it at several levels of one disturbance field,
given as a reset option (every ``[disturbances]`` field is one), and prints one table:

    python examples/robustness_sweep.py                                   # actuation_noise
    python examples/robustness_sweep.py --field delay_steps --levels 0 2 5
    python examples/robustness_sweep.py --steps 60 --levels 0 0.05        # a quick look
"""

import argparse
from pathlib import Path

from harness import report
from harness.evaluation import evaluate
from robotenv import load_scenario
from robotenv.scenario import Disturbances

HERE = Path(__file__).resolve().parent
COLUMNS = ("rmse_settled_m", "collisions", "near_misses", "min_robot_distance_m",
           "min_obstacle_clearance_m")

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--scenario", default=str(HERE / "scenario.toml"))
p.add_argument("--field", default="actuation_noise",
               choices=list(Disturbances.__dataclass_fields__))
p.add_argument("--levels", type=float, nargs="+", default=[0.0, 0.02, 0.05, 0.1])
p.add_argument("--agents", nargs="+", default=["pso", "mopso"])
p.add_argument("--seeds", type=int, default=2, help="seeds 0..N-1 (default: 2)")
p.add_argument("--steps", type=int, default=None, help="episode length (default: full)")
p.add_argument("--out", default="results/examples/robustness_sweep")
args = p.parse_args()

scenario = load_scenario(args.scenario)
integer = args.field == "delay_steps"
rows = []
for level in args.levels:
    value = int(level) if integer else level
    res = evaluate(args.agents, scenario, range(args.seeds), out=Path(args.out) / f"{value}",
                   steps=args.steps, reset_options={args.field: value}, figures=False)
    for agent, s in res.summary["agents"].items():
        rows.append([f"{value:g}", agent] + [f"{s.get(k):.3g}" for k in COLUMNS])
    print(f"{args.field} = {value:g}: {res.summary['episodes']} episodes in {res.out}")

header = dict(report.SUMMARY_COLUMNS)
head = [args.field, "agent", *(header[k] for k in COLUMNS)]
print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
print("\n".join("| " + " | ".join(r) + " |" for r in rows))
