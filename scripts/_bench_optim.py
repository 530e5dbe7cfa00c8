"""agents.optim beside pymoo's NSGA-II and pyswarms' GlobalBestPSO, plus our own overhead.

Run: ``python scripts/benchmark.py optim [--seeds N] [--quick | --smoke]`` or
``python scripts/_bench_optim.py``. Prints, in one run on this machine:

1. MOPSO vs NSGA-II (pymoo) on ZDT1/2/3 (30 variables) at the same evaluation budget: median
   hypervolume (reference point (1.1, 1.1)) as a fraction of pymoo's true front, and wall time.
2. Our PSO vs pyswarms' GlobalBestPSO (bounds handled by clipping: ``bh_strategy="nearest"``),
   swarm 40 x 20 dimensions, same inertia, coefficients, velocity clamp, iterations and
   objective: median final value and wall time per iteration.
3. The optimizers' own overhead per iteration with a trivial objective (PSO unbatched and in a
   batch of 2, MOPSO best and worst case) and the cost of a typical MPC solve.

Wall times are medians over repeats; the machine may be shared, so also the minimum is shown
for the overhead figures. Nothing is asserted: the figures are printed, with the targets of
issue 3 (HV within 2 % of NSGA-II on ZDT1 and ZDT2; PSO >= 5x faster per iteration).
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a file: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _bench_cli import ArgumentParser, UserError, positive_int  # noqa: E402
from _bench_cli import run as run_cli  # noqa: E402

from agents.optim import (  # noqa: E402
    MOPSO,
    PSO,
    FunctionalProblem,
    MOPSOOptions,
    PSOOptions,
    hypervolume,
)

REF = np.array([1.1, 1.1])


def _median_time(fn: Callable[[], object], repeats: int) -> tuple[float, float, object]:
    """(median, min) wall time of ``fn`` over ``repeats`` calls after one warm-up; last output."""
    out = fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), out


def _import_pyswarms():
    """Import pyswarms 1.3, with a shim for numpy aliases removed in numpy 1.24+ if needed."""
    try:
        import pyswarms
    except AttributeError:  # e.g. np.float / np.int used at import time by an old release
        for name, typ in (("float", float), ("int", int), ("bool", bool)):
            if not hasattr(np, name):
                setattr(np, name, typ)
        import pyswarms
    return pyswarms


# ---------------------------------------------------------------------------------------------
# 1. MOPSO vs NSGA-II
# ---------------------------------------------------------------------------------------------


def bench_mopso(seeds: int, budgets: list[int]) -> list[dict]:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    from pymoo.problems import get_problem

    rows = []
    print("\n[1] MOPSO vs NSGA-II (pymoo), ZDT 30 variables, HV ref (1.1, 1.1), "
          f"median over {seeds} seeds")
    print(f"{'problem':8} {'budget':>7} {'algorithm':24} {'evals':>7} {'HV':>8} {'HV/true':>8} "
          f"{'vs NSGA-II':>10} {'time [s]':>9}")
    for name in ("zdt1", "zdt2", "zdt3"):
        z = get_problem(name)
        prob = FunctionalProblem(lambda X, z=z: z.evaluate(X), z.xl, z.xu, 2)
        hv_true = hypervolume(z.pareto_front(), REF)
        for budget in budgets:
            results = {}
            # NSGA-II: population 100, stop at the evaluation budget.
            hv, ts, ev = [], [], []
            for s in range(seeds):
                t0 = time.perf_counter()
                res = minimize(z, NSGA2(pop_size=100), ("n_eval", budget), seed=s, verbose=False)
                ts.append(time.perf_counter() - t0)
                hv.append(hypervolume(res.F, REF))
                ev.append(res.algorithm.evaluator.n_eval)
            results["NSGA-II (pymoo)"] = (hv, ts, ev)
            for label, opts in (
                ("MOPSO (defaults)", MOPSOOptions(n_particles=100, max_iter=budget // 100 - 1)),
                ("MOPSO (paper settings)",
                 MOPSOOptions.paper(n_particles=100, max_iter=budget // 100 - 1)),
            ):
                m = MOPSO(opts)
                m.minimize(prob, rng=0)  # compile / warm the work arrays
                hv, ts, ev = [], [], []
                for s in range(seeds):
                    t0 = time.perf_counter()
                    res = m.minimize(prob, rng=s)
                    ts.append(time.perf_counter() - t0)
                    hv.append(hypervolume(res.F, REF))
                    ev.append(res.n_evals)
                results[label] = (hv, ts, ev)
            ref_hv = statistics.median(results["NSGA-II (pymoo)"][0])
            for label, (hv, ts, ev) in results.items():
                med = statistics.median(hv)
                rel = med / ref_hv if ref_hv > 0 else float("nan")  # tiny budgets: HV 0
                rows.append({"problem": name, "budget": budget, "algo": label, "hv": med,
                             "frac": med / hv_true, "rel": rel,
                             "time": statistics.median(ts)})
                print(f"{name:8} {budget:7d} {label:24} {int(statistics.median(ev)):7d} "
                      f"{med:8.4f} {med / hv_true:8.4f} {rel - 1:+10.2%} "
                      f"{statistics.median(ts):9.3f}")
    return rows


# ---------------------------------------------------------------------------------------------
# 2. PSO vs pyswarms
# ---------------------------------------------------------------------------------------------


def _sphere(X):
    return np.sum((X - 1.234) ** 2, axis=-1)


def _rastrigin(X):
    Z = X - 1.234
    return 10.0 * Z.shape[-1] + np.sum(Z**2 - 10.0 * np.cos(2.0 * np.pi * Z), axis=-1)


def bench_pso(seeds: int, iters: int, repeats: int) -> list[dict]:
    ps = _import_pyswarms()
    import logging

    logging.getLogger("pyswarms").setLevel(logging.ERROR)
    P, D, half = 40, 20, 5.0
    lower, upper = -half * np.ones(D), half * np.ones(D)
    w, c1, c2, vfrac = 0.7, 1.5, 1.5, 0.2
    vclamp = (-vfrac * 2 * half, vfrac * 2 * half)
    rows = []
    print(f"\n[2] PSO vs pyswarms GlobalBestPSO (bh_strategy='nearest' = clip), swarm {P} x {D}, "
          f"{iters} iterations, w={w}, c1={c1}, c2={c2}, velocity clamp {vfrac} x width")
    print(f"{'objective':10} {'optimizer':34} {'final f (median)':>17} {'us/iter':>9} "
          f"{'speed-up':>9} {'w/o objective':>14} {'speed-up':>9}")
    X = np.random.default_rng(0).uniform(lower, upper, (P, D))
    for fname, f in (("sphere", _sphere), ("rastrigin", _rastrigin)):
        def run_pyswarms(seed, f=f):
            np.random.seed(seed)  # pyswarms draws from numpy's global RNG
            opt = ps.single.GlobalBestPSO(
                n_particles=P, dimensions=D, options={"c1": c1, "c2": c2, "w": w},
                bounds=(lower, upper), bh_strategy="nearest", velocity_clamp=vclamp,
            )
            cost, _ = opt.optimize(f, iters=iters, verbose=False)
            return cost

        variants = {"pyswarms GlobalBestPSO": run_pyswarms}
        for bv in ("clip", "reflect"):
            pso = PSO(PSOOptions(n_particles=P, max_iter=iters, w=w, c1=c1, c2=c2,
                                 v_max=vfrac, bound_velocity=bv))
            prob = FunctionalProblem(f, lower, upper)
            variants[f"agents.optim PSO (bound {bv})"] = (
                lambda seed, pso=pso, prob=prob: pso.minimize(
                    prob, rng=np.random.default_rng(seed)).f
            )
        f_med, _, _ = _median_time(lambda f=f: [f(X) for _ in range(100)], 5)
        f_us = f_med / 100 * 1e6  # the objective's own cost per iteration (same for all)
        base = base_opt = None
        for label, run in variants.items():
            finals = [run(s) for s in range(seeds)]
            t_med, _, _ = _median_time(lambda run=run: run(0), repeats)
            us = t_med / iters * 1e6
            opt_us = us - f_us
            base = us if base is None else base
            base_opt = opt_us if base_opt is None else base_opt
            rows.append({"objective": fname, "optimizer": label, "f": statistics.median(finals),
                         "us_iter": us, "speedup": base / us, "speedup_opt": base_opt / opt_us})
            print(f"{fname:10} {label:34} {statistics.median(finals):17.3e} {us:9.1f} "
                  f"{base / us:8.1f}x {opt_us:14.1f} {base_opt / opt_us:8.1f}x")
        print(f"{'':10} (the objective itself: {f_us:.1f} us per call)")
    return rows


# ---------------------------------------------------------------------------------------------
# 3. Overhead with a trivial objective
# ---------------------------------------------------------------------------------------------


def bench_overhead(repeats: int, iters: int = 100) -> None:
    print(f"\n[3] Optimizer overhead per iteration, trivial objective, {iters} iterations, "
          f"median (min) over {repeats} solves")
    print(f"{'case':58} {'us/iter':>16} {'objective us':>13}")

    def line(label, solve, f, X):
        med, mn, _ = _median_time(solve, repeats)
        # Subtract what the objective itself costs (one call per iteration plus the initial one).
        f_med, _, _ = _median_time(lambda: [f(X) for _ in range(100)], 5)
        f_us = f_med / 100 * 1e6
        per = (med / iters * 1e6 - f_us * (iters + 1) / iters)
        per_min = (mn / iters * 1e6 - f_us * (iters + 1) / iters)
        print(f"{label:58} {per:8.2f} ({per_min:5.2f}) {f_us:13.2f}")

    for B, P, D in ((None, 40, 20), (2, 40, 20), (None, 100, 40), (2, 100, 40)):
        def triv(X):
            return X[..., 0]

        prob = FunctionalProblem(triv, -np.ones(D), np.ones(D))
        pso = PSO(PSOOptions(n_particles=P, max_iter=iters))
        X = np.zeros((P, D) if B is None else (B, P, D))
        label = f"PSO {P} x {D}" + ("" if B is None else f", batch of {B}")
        gen = np.random.default_rng(0)
        line(label, lambda pso=pso, prob=prob, B=B, gen=gen: pso.minimize(prob, rng=gen, n_batch=B),
             triv, X)

    for P, cap, M, D, kind in ((100, 100, 2, 30, "plane"), (100, 100, 2, 30, "point"),
                               (50, 50, 3, 30, "plane"), (40, 50, 2, 20, "plane")):
        if kind == "plane":  # all candidates mutually non-dominated: truncation every iteration
            def triv(X, M=M):
                return np.column_stack([X[:, : M - 1], -X[:, : M - 1].sum(axis=1)])
        else:  # a single optimum: the repository collapses
            def triv(X, M=M):
                return X[:, :M]
        prob = FunctionalProblem(triv, np.zeros(D), np.ones(D), M)
        m = MOPSO(MOPSOOptions(n_particles=P, repository_size=cap, max_iter=iters))
        X = np.random.default_rng(0).random((P, D))
        what = ("worst case: all non-dominated" if kind == "plane"
                else "best case: one optimum")
        gen = np.random.default_rng(0)
        line(f"MOPSO {P} x {D}, {M} obj, repository {cap} ({what})",
             lambda m=m, prob=prob, gen=gen: m.minimize(prob, rng=gen), triv, X)

    # A real run: ZDT1 (30 variables) in plain numpy, whose own cost is subtracted.
    def zdt1(X):
        f1 = X[:, 0]
        g = 1.0 + 9.0 / 29.0 * X[:, 1:].sum(axis=1)
        return np.column_stack([f1, g * (1.0 - np.sqrt(f1 / g))])

    prob = FunctionalProblem(zdt1, np.zeros(30), np.ones(30), 2)
    m = MOPSO(MOPSOOptions(n_particles=100, repository_size=100, max_iter=iters))
    gen = np.random.default_rng(0)
    line("MOPSO 100 x 30, 2 obj, repository 100 (ZDT1, numpy objective)",
         lambda: m.minimize(prob, rng=gen), zdt1, np.random.default_rng(0).random((100, 30)))

    # A typical MPC solve: two robots' problems in one call, 40 particles x 20 dims x 20 iters.
    prob = FunctionalProblem(lambda X: X[..., 0], -np.ones(20), np.ones(20))
    pso = PSO(PSOOptions(n_particles=40, max_iter=20))
    init = np.zeros((2, 20))
    gen = np.random.default_rng(0)
    med, mn, _ = _median_time(lambda: pso.minimize(prob, rng=gen, n_batch=2, init=init), repeats)
    print(f"{'PSO solve 2 x (40 x 20), 20 iterations, warm start, trivial objective':58} "
          f"{med * 1e6:8.1f} ({mn * 1e6:5.1f}) us per solve")


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the tables; returns 0."""
    p = ArgumentParser(prog="benchmark.py optim", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=positive_int, default=5,
                   help="seeds per configuration (medians)")
    p.add_argument("--pso-iters", type=positive_int, default=200, help="PSO iterations")
    p.add_argument("--repeats", type=positive_int, default=20, help="timing repeats")
    p.add_argument("--budgets", type=positive_int, nargs="+", default=[10_000, 20_000],
                   help="MOPSO / NSGA-II evaluation budgets (multiples of 100, >= 200)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="2 seeds, 10,000 evaluations only")
    size.add_argument("--smoke", action="store_true",
                      help="a second or two of work: checks it runs, the figures mean nothing")
    args = p.parse_args(argv)
    overhead_iters = 100
    if args.quick:
        args.seeds, args.budgets, args.repeats = 2, [10_000], 5
    if args.smoke:
        args.seeds, args.budgets, args.repeats, args.pso_iters = 1, [200], 1, 5
        overhead_iters = 5
    bad = [b for b in args.budgets if b % 100 or b < 200]
    if bad:
        p.error(f"--budgets must be multiples of 100 and >= 200, got {bad}")
    for name in ("pymoo", "pyswarms"):
        try:
            importlib.import_module(name)
        except ImportError:
            raise UserError(f'{name} is not installed: pip install "robotenv[bench]"') from None

    mo = bench_mopso(args.seeds, args.budgets)
    so = bench_pso(args.seeds, args.pso_iters, args.repeats)
    bench_overhead(args.repeats, overhead_iters)

    if args.smoke:
        print("\nSmoke run: the sizes are too small for the figures to mean anything.")
        return 0
    print("\nTargets (issue 3):")
    for r in mo:
        if r["algo"] == "MOPSO (defaults)" and r["problem"] in ("zdt1", "zdt2"):
            ok = r["rel"] >= 0.98
            print(f"  HV within 2 % of NSGA-II, {r['problem']} @ {r['budget']}: "
                  f"{r['rel'] - 1:+.2%} {'met' if ok else 'NOT met'}")
    for r in so:
        if r["optimizer"].startswith("agents.optim PSO (bound clip)"):
            ok = r["speedup"] >= 5.0
            print(f"  PSO >= 5x faster per iteration than pyswarms ({r['objective']}): "
                  f"{r['speedup']:.1f}x {'met' if ok else 'NOT met'} "
                  f"(optimizer alone, objective cost removed: {r['speedup_opt']:.1f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli("benchmark.py optim", main, None))
