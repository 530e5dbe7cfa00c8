"""Benchmark of the NMPC controllers: time per env step beside the paper's Table 1, with quality.

For each controller (``pso``, ``ws``, ``mopso``) on the ``paper`` scenario: the controller time
per env step for both robots together (``act`` wall time: median, p95, max) with its default
settings, beside the paper's Table 1 and this project's target (a tenth of it); the first-call
time in a fresh process (imports + numba cache load + first ``act``); and the closed-loop quality
of the same run (tracking RMSE per robot, smallest robot distance and obstacle clearance,
collisions, smoothness = mean |u_k - u_{k-1}|, longest standstill at the crossing). The same
controller at 40 particles x 40 iterations x N = 10 (the quality reference of issue 4) runs
beside it, and the same once more without move blocking (the paper's full decision vector).

Run alone (``python scripts/_bench_mpc.py [--steps N]``) or as ``scripts/benchmark.py mpc``.
Timings are wall times on a shared machine: run it when the machine is quiet, or read the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PAPER_MS = {"pso": "< 4", "mopso": "<= 11", "ws": "< 12"}
TARGET_MS = {"pso": 0.4, "mopso": 1.1, "ws": 1.2}
REFERENCE = {"n_particles": 40, "iterations": 40, "horizon": 10}
CONFIGS = (
    ("default", {}),
    ("40x40xN10", REFERENCE),
    ("40x40 unblocked", {**REFERENCE, "move_blocking": None}),
)

_COLD = """
import json, time
t0 = time.perf_counter()
import agents, robotenv
ctrl = agents.make({name!r}, {scenario!r}, seed=0)
env = robotenv.parallel_env(scenario={scenario!r})
obs, infos = env.reset(seed=0)
t1 = time.perf_counter()
ctrl.act(obs, infos)
t2 = time.perf_counter()
ctrl.act(obs, infos)
t3 = time.perf_counter()
print(json.dumps({{"setup": t1 - t0, "first_act": t2 - t1, "second_act": t3 - t2}}))
"""


def cold_start(name: str, scenario: str) -> dict[str, float]:
    """Import, build and act twice in a fresh interpreter (numba loads its cache)."""
    code = _COLD.format(name=name, scenario=scenario)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the tables; returns 0."""
    ap = argparse.ArgumentParser(prog="_bench_mpc", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper", help="scenario preset (default: paper)")
    ap.add_argument("--steps", type=int, default=None, help="env steps per run (default: a lap)")
    ap.add_argument("--seed", type=int, default=0, help="env and controller seed")
    ap.add_argument("--controllers", default="pso,ws,mopso", help="comma-separated names")
    ap.add_argument("--no-reference", action="store_true", help="skip the 40x40 references")
    ap.add_argument("--no-cold", action="store_true", help="skip the fresh-process timing")
    args = ap.parse_args(argv)

    import agents
    from agents.mpc.episode import run_episode
    from robotenv.scenario import get_scenario

    sc = get_scenario(args.scenario)
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    configs = CONFIGS[:1] if args.no_reference else CONFIGS
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    steps = args.steps or sc.max_steps
    print(f"NMPC controllers on '{sc.name}', {steps} steps, seed {args.seed}, "
          f"{os.cpu_count()} cores, load average {load:.2f} at start")

    rows = []
    for name in names:
        if not args.no_cold:
            c = cold_start(name, sc.name)
            print(f"  {name}: fresh process: imports + build {c['setup']:.2f} s, first act "
                  f"(numba cache load) {c['first_act'] * 1e3:.1f} ms, second act "
                  f"{c['second_act'] * 1e3:.2f} ms", flush=True)
        for label, opts in configs:
            ctrl = agents.make(name, sc, seed=args.seed, **opts)
            t0 = time.perf_counter()
            st = run_episode(ctrl, sc, seed=args.seed, max_steps=args.steps)
            wall = time.perf_counter() - t0
            t = st.solve_times * 1e3
            rows.append((name, label, st, t, wall))
            print(f"  {name:5s} {label:16s} done in {wall:.1f} s", flush=True)

    print()
    print("Controller time per env step, both robots together [ms] (act wall time)")
    hdr = (f"{'controller':10s} {'config':16s} {'median':>7s} {'p95':>7s} {'max':>7s} "
           f"{'p95/med':>7s} {'paper T1':>9s} {'target':>7s} {'evals/step':>10s}")
    print(hdr)
    print("-" * len(hdr))
    for name, label, _st, t, _ in rows:
        ctrl_evals = _evals(name, label, sc)
        print(f"{name:10s} {label:16s} {np.median(t):7.3f} {np.percentile(t, 95):7.3f} "
              f"{t.max():7.3f} {np.percentile(t, 95) / np.median(t):7.2f} "
              f"{PAPER_MS[name]:>9s} {'<= ' + str(TARGET_MS[name]):>7s} {ctrl_evals:10d}")
    print()
    print("Closed-loop quality of the same runs")
    hdr = (f"{'controller':10s} {'config':16s} {'RMSE r0':>8s} {'RMSE r1':>8s} {'settled':>8s} "
           f"{'d_min':>6s} {'clear_min':>9s} {'coll':>5s} {'viol':>5s} {'smooth':>7s} "
           f"{'cross_s':>7s}")
    print(hdr)
    print("-" * len(hdr))
    for name, label, st, _, _ in rows:
        r = st.rmse
        print(f"{name:10s} {label:16s} {r[0]:8.4f} {r[-1]:8.4f} {st.rmse_settled.mean():8.4f} "
              f"{st.min_robot_distance:6.3f} {st.min_obstacle_clearance:9.3f} "
              f"{st.robot_collisions + st.obstacle_collisions:5d} {st.constraint_violations:5d} "
              f"{st.smoothness:7.4f} {st.crossing_standstill:7.1f}")
    print()
    print("RMSE [m]: tracking error per robot over the run; settled: mean over robots after the "
          "first 10 %; d_min: smallest centre distance (safety distance "
          f"{sc.safety_distance} m); clear_min: smallest body-obstacle gap (margin "
          f"{sc.obstacle_margin} m); smooth: mean |u_k - u_(k-1)| [m/s]; cross_s: longest "
          "standstill with another robot within 1 m [s].")
    return 0


def _evals(name: str, label: str, sc) -> int:
    import agents

    opts = dict(CONFIGS)[label]
    c = agents.make(name, sc, **opts)
    per = c.n_particles * (c.iterations + 1)
    return per * (c.problem.n_batch)


if __name__ == "__main__":
    sys.exit(main())
