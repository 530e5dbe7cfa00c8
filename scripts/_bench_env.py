"""Env step rate of robotenv beside PettingZoo MPE2's simple_spread, same agents, one process.

Run: ``python scripts/benchmark.py env [--steps N] [--repeats R] [--smoke]``. MPE2's
``simple_spread_v4`` is used (mpe2 >= 1.2 renamed it), else ``simple_spread_v3``; the one used
is printed. Actions are drawn in advance so that only ``step`` (and ``reset`` at episode ends)
is timed; rendering off.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a file: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _bench_cli import ArgumentParser, UserError, positive_int, run  # noqa: E402


def _rate(make_env, n_steps: int, seed: int = 0) -> float:
    env = make_env()
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    for i, a in enumerate(agents):  # the actions are drawn from the spaces' own generators
        env.action_space(a).seed(seed + i)
    acts = [{a: env.action_space(a).sample() for a in agents} for _ in range(256)]
    done = 0
    t0 = time.perf_counter()
    while done < n_steps:
        if not env.agents:
            env.reset()
        env.step(acts[done % 256])
        done += 1
    return n_steps / (time.perf_counter() - t0)


def simple_spread():
    """``(name, module)`` of MPE2's simple_spread: ``simple_spread_v4`` (mpe2 >= 1.2), else v3."""
    try:
        import mpe2
    except ImportError:
        raise UserError('mpe2 is not installed: pip install "robotenv[bench]"') from None
    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            return name, importlib.import_module(f"mpe2.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"mpe2.{name}":
                raise
    version = getattr(mpe2, "__version__", "?")
    raise UserError(
        f"mpe2 {version} has neither simple_spread_v4 nor simple_spread_v3; "
        'install the tested version: pip install -c constraints.txt "robotenv[bench]"'
    )


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table; returns 0."""
    p = ArgumentParser(prog="benchmark.py env", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=positive_int, default=20000, help="steps per measurement")
    p.add_argument("--repeats", type=positive_int, default=5,
                   help="alternating measurements per env")
    p.add_argument("--agents", type=int, default=2, choices=(2, 3, 4),
                   help="number of agents (robots): the paper scenario, ring-3 or ring-4")
    p.add_argument("--smoke", action="store_true",
                   help="a second of work (200 steps, 1 repeat): checks it runs, not its speed")
    args = p.parse_args(argv)
    warmup = 500
    if args.smoke:
        args.steps, args.repeats, warmup = 200, 1, 20

    import robotenv

    scenario = "paper" if args.agents == 2 else f"ring-{args.agents}"
    if scenario not in robotenv.preset_names():
        raise UserError(f"--agents {args.agents}: no preset {scenario!r}")

    def ours():
        return robotenv.parallel_env(scenario=scenario, collision_mode="continue")

    spread_name, spread = simple_spread()
    print(f"MPE2: mpe2 {importlib.metadata.version('mpe2')} {spread_name}")

    def mpe():
        return spread.parallel_env(N=args.agents, continuous_actions=True, max_cycles=10**9)

    r_ours, r_mpe = [], []
    _rate(ours, warmup)
    _rate(mpe, warmup)  # warm up both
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
    print(f"{'mpe2 ' + spread_name:32s} {mm:10.0f} {min(r_mpe):10.0f} {max(r_mpe):10.0f}")
    print(f"ratio robotenv / simple_spread: {mo / mm:.2f}x (target >= 3x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(run("benchmark.py env", main, None))
