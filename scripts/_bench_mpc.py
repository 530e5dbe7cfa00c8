"""Benchmark of the NMPC controllers: time per env step beside the paper's Table 1, with quality.

For each controller (``pso``, ``ws``, ``mopso``) on the ``paper`` scenario: the controller time
per env step for both robots together (``act`` wall time: median, p95, max) with its default
settings, beside the paper's Table 1 and this project's target (a tenth of it); the first-call
time in a fresh process (imports + numba cache load + first ``act``); and the closed-loop quality
of the same run (tracking RMSE per robot, smallest robot distance and obstacle clearance,
collisions, constraint violations, smoothness = mean |u_k - u_{k-1}| and the total variation of
omega, closed-loop cost, longest standstill at the crossing). The same controller at 40 particles
x 40 iterations (the quality reference of issue 4, at the controller's own horizon) runs beside
it, and once more without move blocking (the paper's full decision vector).

The gradient-based references run in the same process on the same episode: ``ipopt`` (one IPOPT
NLP per robot, like ``pso``) and ``ipopt-central`` (one NLP over both robots, like ``ws``), each
at the horizon of the controller it is compared with, and
the script prints the ratios of controller time (median and max) and of closed-loop quality
(cost, RMSE) of each PSO agent to its IPOPT counterpart.

Episodes are run by :func:`harness.runner.run_episode` and measured by
:func:`robotenv.metrics.episode_metrics`, exactly as ``scripts/evaluate.py`` does.

With ``--suite v1:test`` it measures instead how the controllers scale with the number of
robots (issue #10 item 5): on the suite's scenarios with the fewest and the most robots (2 and
6 in v1), each controller's ``act`` wall time per step divided by the number of robots (target:
6-robot median no more than 1.5x the 2-robot one), and MOPSO-NMPC's longest step as a fraction
of dt (target < 30 %).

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

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from _bench_cli import ArgumentParser, UserError, positive_int, run  # noqa: E402

PAPER_MS = {"pso": "< 4", "mopso": "<= 11", "ws": "< 12"}
TARGET_MS = {"pso": 0.4, "mopso": 1.1, "ws": 1.2}
REFERENCE = {"n_particles": 40, "iterations": 40}
CONFIGS = (
    ("default", {}),
    ("40x40", REFERENCE),
    ("40x40 unblocked", {**REFERENCE, "move_blocking": None}),
)
IPOPT_TWIN = {"pso": "ipopt", "ws": "ipopt-central", "mopso": "ipopt-central"}
"""The gradient-based solver of the same problem: decentralized for pso, centralized otherwise."""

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


def _run(name, sc, seed, steps, opts):
    from harness.runner import run_episode
    from robotenv import metrics

    t0 = time.perf_counter()
    ep = run_episode(name, sc, seed, steps=steps, options={"seed": seed, **opts})
    wall = time.perf_counter() - t0
    return ep, metrics.episode_metrics(ep), wall


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the tables; returns 0."""
    ap = ArgumentParser(prog="benchmark.py mpc", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper",
                    help="scenario: preset name or TOML file (default: paper)")
    ap.add_argument("--steps", type=positive_int, default=None,
                    help="env steps per run (default: a lap)")
    ap.add_argument("--seed", type=_seed, default=0, help="env and controller seed (>= 0)")
    ap.add_argument("--controllers", default="pso,ws,mopso", help="comma-separated names")
    ap.add_argument("--no-reference", action="store_true", help="skip the 40x40 references")
    ap.add_argument("--no-ipopt", action="store_true", help="skip the IPOPT references")
    ap.add_argument("--no-cold", action="store_true", help="skip the fresh-process timing")
    ap.add_argument("--suite", default=None, metavar="VERSION:SPLIT[:ITEMS]",
                    help="time per robot per step on the suite's 2- vs 6-robot scenarios "
                    "(e.g. v1:test) instead of the paper table")
    ap.add_argument("--max-scenarios", type=positive_int, default=None,
                    help="with --suite: at most this many scenarios per robot count")
    ap.add_argument("--smoke", action="store_true",
                    help="3 steps, defaults only, no fresh process: checks it runs, not its speed")
    args = ap.parse_args(argv)
    if args.smoke:
        args.steps, args.no_reference, args.no_cold = 3, True, True
        args.max_scenarios = 1
    if args.suite is not None:
        return suite_scaling(args, ap)

    from robotenv.scenario import get_scenario

    try:
        sc = get_scenario(args.scenario)
    except (ValueError, OSError) as exc:
        raise UserError(f"--scenario {args.scenario!r}: {exc}") from None
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    unknown = [n for n in names if n not in PAPER_MS]
    if not names:
        ap.error(f"--controllers: name at least one of {', '.join(PAPER_MS)}")
    if unknown:
        ap.error(f"--controllers: unknown {unknown}; choose from {', '.join(PAPER_MS)}")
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
            ep, m, wall = _run(name, sc, args.seed, args.steps, opts)
            rows.append((name, label, ep, m))
            print(f"  {name:13s} {label:16s} done in {wall:.1f} s", flush=True)
    import agents

    horizons = {n: agents.make(n, sc).horizon for n in names}
    ipopt_rows = {}
    if not args.no_ipopt:
        try:
            import casadi  # noqa: F401
        except ImportError:
            print('  IPOPT references skipped: pip install "robotenv[mpc-ref]"')
        else:
            # the twin of each controller at that controller's horizon (mopso's is longer)
            need = dict.fromkeys((IPOPT_TWIN[n], horizons[n]) for n in names)
            for twin, h in need:
                ep, m, wall = _run(twin, sc, args.seed, args.steps, {"horizon": h})
                ipopt_rows[(twin, h)] = m
                rows.append((twin, f"N={h}", ep, m))
                print(f"  {twin:13s} {f'N={h}':16s} done in {wall:.1f} s", flush=True)

    print()
    print("Controller time per env step, both robots together [ms] (act wall time)")
    hdr = (f"{'controller':13s} {'config':16s} {'median':>7s} {'p95':>7s} {'max':>7s} "
           f"{'p95/med':>7s} {'paper T1':>9s} {'target':>7s} {'evals/step':>10s}")
    print(hdr)
    print("-" * len(hdr))
    for name, label, _ep, m in rows:
        med, p95, mx = m["step_ms_median"], m["step_ms_p95"], m["step_ms_max"]
        paper = PAPER_MS.get(name, "-")
        target = f"<= {TARGET_MS[name]}" if name in TARGET_MS else "-"
        evals = _evals(name, label, sc) if name in PAPER_MS else "-"
        print(f"{name:13s} {label:16s} {med:7.3f} {p95:7.3f} {mx:7.3f} {p95 / med:7.2f} "
              f"{paper:>9s} {target:>7s} {evals!s:>10s}")
    print()
    print("Closed-loop quality of the same runs")
    hdr = (f"{'controller':13s} {'config':16s} {'RMSE r0':>8s} {'RMSE r1':>8s} {'settled':>8s} "
           f"{'d_min':>6s} {'clear_min':>9s} {'coll':>5s} {'viol':>5s} {'smooth':>7s} "
           f"{'TV(om)':>7s} {'cost':>7s} {'cross_s':>7s}")
    print(hdr)
    print("-" * len(hdr))
    for name, label, _ep, m in rows:
        r = m["robots"]
        print(f"{name:13s} {label:16s} {r['robot_0']['rmse_m']:8.4f} "
              f"{r[f'robot_{len(r) - 1}']['rmse_m']:8.4f} {m['rmse_settled_m']:8.4f} "
              f"{m['min_robot_distance_m']:6.3f} {m['min_obstacle_clearance_m']:9.3f} "
              f"{m['collisions']:5d} {m['constraint_violations']:5d} {m['smoothness']:7.4f} "
              f"{m['omega_tv']:7.1f} {m['cost']:7.2f} {m['crossing_standstill_s']:7.1f}")
    if ipopt_rows:
        print()
        print("PSO agents vs IPOPT on the same problem, same run (ratio = PSO agent / IPOPT)")
        hdr = (f"{'controller':10s} {'vs':13s} {'median t':>9s} {'max t':>8s} {'cost':>7s} "
               f"{'RMSE':>7s}")
        print(hdr)
        print("-" * len(hdr))
        for name, label, _ep, m in rows:
            if label != "default" or name not in IPOPT_TWIN:
                continue
            ip = ipopt_rows[(IPOPT_TWIN[name], horizons[name])]
            print(f"{name:10s} {IPOPT_TWIN[name]:13s} "
                  f"{m['step_ms_median'] / ip['step_ms_median']:9.3f} "
                  f"{m['step_ms_max'] / ip['step_ms_max']:8.3f} {m['cost'] / ip['cost']:7.3f} "
                  f"{m['rmse_m'] / ip['rmse_m']:7.3f}")
    print()
    print("RMSE [m]: tracking error per robot over the run; settled: over robots after the "
          "first 10 %; d_min: smallest centre distance (safety distance "
          f"{sc.safety_distance} m); clear_min: smallest body-obstacle gap (margin "
          f"{sc.obstacle_margin} m); smooth: mean |u_k - u_(k-1)| [m/s]; TV(om): total "
          "variation of omega [rad/s]; cost: closed-loop cost (negated env rewards); cross_s: "
          "longest standstill at a crossing [s].")
    return 0


def suite_scaling(args, ap) -> int:
    """``--suite``: controller time per robot per step, fewest vs most robots; MOPSO's max/dt."""
    import numpy as np

    from harness.suite_eval import parse_suite

    if args.scenario != "paper":
        ap.error("give --suite or --scenario, not both")
    try:
        title, scenarios = parse_suite(args.suite)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    unknown = [n for n in names if n not in PAPER_MS]
    if not names or unknown:
        ap.error(f"--controllers: unknown {unknown}; choose from {', '.join(PAPER_MS)}")
    counts = sorted({sc.n_robots for sc in scenarios})
    ends = [counts[0], counts[-1]] if len(counts) > 1 else counts
    chosen = {n: [sc for sc in scenarios if sc.n_robots == n][:args.max_scenarios]
              for n in ends}
    steps = args.steps or 100
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    which = ", ".join(f"{len(v)} scenarios with {k} robots" for k, v in chosen.items())
    print(f"NMPC controllers on {title}: {which}, "
          f"{steps} steps each, seed {args.seed}, default settings, {os.cpu_count()} cores, "
          f"load average {load:.2f} at start")
    import gc

    gc_start: dict[int, float] = {}
    gc_ms: list[float] = []  # CPU time of each cyclic garbage collection [ms]

    def _gc(phase: str, info: dict) -> None:
        if phase == "start":
            gc_start[info["generation"]] = time.thread_time()
        elif info["generation"] in gc_start:
            gc_ms.append(1e3 * (time.thread_time() - gc_start.pop(info["generation"])))

    gc.callbacks.append(_gc)
    per: dict[tuple[str, int], list[float]] = {}
    worst: dict[tuple[str, int], tuple[float, str]] = {}
    whole: dict[tuple[str, int], tuple[list[float], list[float]]] = {}  # step wall, CPU [ms]
    worst_cpu: dict[tuple[str, int], tuple[float, str]] = {}
    dt = scenarios[0].dt
    for name in names:
        for n, scs in chosen.items():
            for sc in scs:
                ep, _m, wall = _run(name, sc, args.seed, min(steps, sc.max_steps), {})
                ms = 1e3 * np.asarray(ep.act_times)
                per.setdefault((name, n), []).extend((ms / n).tolist())
                mx = float(ms.max())
                if mx > worst.get((name, n), (-1.0, ""))[0]:
                    worst[(name, n)] = (mx, sc.name)
                cpu = 1e3 * np.asarray(ep.act_cpu_times)
                w_all, c_all = whole.setdefault((name, n), ([], []))
                w_all.extend(ms.tolist())
                c_all.extend(cpu.tolist())
                k = int(np.argmax(cpu))
                if cpu[k] > worst_cpu.get((name, n), (-1.0, ""))[0]:
                    worst_cpu[(name, n)] = (float(cpu[k]), f"{sc.name} step {k}")
                dt = sc.dt
                print(f"  {name:6s} {sc.name:18s} {n} robots done in {wall:.1f} s", flush=True)
    print()
    print("Controller time per robot per env step [ms] (act wall time / robots, all steps of "
          "all scenarios pooled)")
    hdr = (f"{'controller':10s} {'robots':>6s} {'steps':>6s} {'median':>8s} {'p95':>8s} "
           f"{'max step [ms]':>14s} {'max/dt':>7s}  longest in")
    print(hdr)
    print("-" * len(hdr))
    for name in names:
        for n in chosen:
            v = np.asarray(per[(name, n)])
            mx, where = worst[(name, n)]
            print(f"{name:10s} {n:6d} {len(v):6d} {np.median(v):8.3f} "
                  f"{np.percentile(v, 95):8.3f} {mx:14.2f} {mx / 1e3 / dt:7.1%}  {where}")
    print()
    if len(ends) == 2:
        lo, hi = ends
        print(f"Ratio of the median time per robot per step, {hi} robots / {lo} robots "
              "(target <= 1.5x):")
        for name in names:
            r = np.median(per[(name, hi)]) / np.median(per[(name, lo)])
            rc = (np.median(whole[(name, hi)][1]) / hi) / (np.median(whole[(name, lo)][1]) / lo)
            print(f"  {name:6s} {r:.2f}x by the wall time, {rc:.2f}x by the CPU time")
    print()
    print("Whole step [ms], wall time against the CPU time of the thread (time.thread_time): "
          "a wall time far above the CPU time is pre-emption by other processes, not work")
    hdr = (f"{'controller':10s} {'robots':>6s} {'wall med':>9s} {'wall max':>9s} {'/dt':>6s} "
           f"{'CPU med':>8s} {'CPU max':>8s} {'/dt':>6s}  longest CPU step in")
    print(hdr)
    print("-" * len(hdr))
    for name in names:
        for n in chosen:
            w_all, c_all = (np.asarray(v) for v in whole[(name, n)])
            cm, where = worst_cpu[(name, n)]
            print(f"{name:10s} {n:6d} {np.median(w_all):9.2f} {w_all.max():9.2f} "
                  f"{w_all.max() / 1e3 / dt:6.1%} {np.median(c_all):8.2f} {cm:8.2f} "
                  f"{cm / 1e3 / dt:6.1%}  {where}")
    gc.callbacks.remove(_gc)
    if gc_ms:
        print(f"Python's cyclic garbage collector ran {len(gc_ms)} times during the runs, the "
              f"longest {max(gc_ms):.1f} ms CPU: one that lands inside an act counts as its CPU "
              "time (work of the interpreter, not of the controller)")
    print()
    if "mopso" in names:
        mx, where = max(worst[("mopso", n)] for n in chosen)
        cm, cwhere = max(worst_cpu[("mopso", n)] for n in chosen)
        print(f"MOPSO-NMPC's longest step: {mx:.1f} ms wall = {mx / 1e3 / dt:.1%} of dt = {dt} s "
              f"(on {where}; target < 30 %); CPU {cm:.1f} ms = {cm / 1e3 / dt:.1%} of dt "
              f"(on {cwhere})")
    print("Wall times on a shared machine: the ratios, measured in one run, say more than the "
          "absolute figures.")
    return 0


def _evals(name: str, label: str, sc) -> int:
    import agents

    opts = dict(CONFIGS)[label]
    c = agents.make(name, sc, **opts)
    per = c.n_particles * (c.iterations + 1)
    return per * (c.problem.n_batch)


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


if __name__ == "__main__":
    sys.exit(run("benchmark.py mpc", main, None))
