"""Env step rate of robotenv beside PettingZoo MPE2's simple_spread_v3, same agents, one process.

Run: ``python scripts/benchmark.py env [--steps N] [--repeats R]``. Actions are drawn in advance
so that only ``step`` (and ``reset`` at episode ends) is timed; rendering off.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def _rate(make_env, n_steps: int, seed: int = 0) -> float:
    env = make_env()
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    rng = np.random.default_rng(seed)
    acts = []
    for _ in range(256):
        acts.append({a: env.action_space(a).sample() for a in agents})
    del rng
    done = 0
    t0 = time.perf_counter()
    while done < n_steps:
        if not env.agents:
            env.reset()
        env.step(acts[done % 256])
        done += 1
    return n_steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="benchmark.py env", description=__doc__)
    p.add_argument("--steps", type=int, default=20000, help="steps per measurement")
    p.add_argument("--repeats", type=int, default=5, help="alternating measurements per env")
    p.add_argument("--agents", type=int, default=2, help="number of agents (robots)")
    args = p.parse_args(argv)

    import robotenv

    if args.agents == 2:
        scenario = "paper"
    else:
        scenario = f"ring-{args.agents}"
        if scenario not in robotenv.preset_names():
            p.error(f"--agents {args.agents}: no preset; choose 2 or one of ring-3, ring-4")

    def ours():
        return robotenv.parallel_env(scenario=scenario, collision_mode="continue")

    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        print('mpe2 is not installed: pip install "robotenv[bench]"')
        return 1

    def mpe():
        return simple_spread_v3.parallel_env(
            N=args.agents, continuous_actions=True, max_cycles=10**9
        )

    r_ours, r_mpe = [], []
    _rate(ours, 500)
    _rate(mpe, 500)  # warm up both
    for _ in range(args.repeats):  # alternate so machine noise hits both alike
        r_ours.append(_rate(ours, args.steps))
        r_mpe.append(_rate(mpe, args.steps))
    mo, mm = statistics.median(r_ours), statistics.median(r_mpe)
    print(
        f"parallel env step rate, {args.agents} agents, {args.steps} steps x {args.repeats} "
        "alternating runs (median [min, max])"
    )
    print(f"{'env':32s} {'steps/s':>10s} {'min':>10s} {'max':>10s}")
    print(f"{'robotenv ' + scenario:32s} {mo:10.0f} {min(r_ours):10.0f} {max(r_ours):10.0f}")
    print(f"{'mpe2 simple_spread_v3':32s} {mm:10.0f} {min(r_mpe):10.0f} {max(r_mpe):10.0f}")
    print(f"ratio robotenv / simple_spread: {mo / mm:.2f}x (target >= 3x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
