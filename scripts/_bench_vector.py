"""Batched env step rate against num_envs beside VMAS on CPU, and PPO training throughput.

Run: ``python scripts/benchmark.py vector [--num-envs 1,4,...] [--seconds S] [--repeats R]
[--ppo-timesteps T | --no-ppo] [--smoke]``; ``--smoke`` (1 and 16 worlds for 0.05 s, no PPO)
checks that it runs with the installed versions, not its speed.

Step rate: robot-steps/s (worlds x robots x steps per second) of
:func:`robotenv.vector_env` (``paper``, 2 robots, ``collision_mode="continue"``, automatic
resets included) beside VMAS ``navigation`` (2 agents, ``device="cpu"``, continuous actions)
with the same ``num_envs`` in the same process, and the single parallel env. Both get the
same treatment: random actions drawn before the timed loop (a pool of 8 batches, cycled),
only ``step`` timed, measurements alternated so machine noise hits both alike; the median of
``--repeats`` is reported. ``--threads 1,2`` gives a row per thread count: robotenv's
``num_threads`` (the worlds split over numba threads) and VMAS's ``torch.set_num_threads``
alike, so each ratio compares equal thread budgets (default: 1 thread each; on the loaded
2-core machine torch's 2 threads once made VMAS ten times slower, 14k against 155k
robot-steps/s at 1,024 worlds).
The ``robotenv vector`` column resets without noise: every world has the scenario's leader
phases, and the kernel computes the leader terms (ten of a robot's fifteen sin/cos) once per
step for all worlds at the same time. The ``noisy resets`` column resets with start, heading
and phase noise (every world its own phases, so nothing is shared): the rate of a training
run on randomized starts.

PPO: end-to-end training throughput (robot-steps/s including rollouts and updates) of
``agents.rl.train.train`` with the default PPO hyperparameters, no evaluation, checkpoints or
progress bar, torch on ``--ppo-threads`` threads (``1,2``: every row, the baseline's too, once
per count, so each count's table compares equal thread budgets, and a last table puts each row
on more threads against itself on the first count); every training runs in a fresh process
(``_bench_ppo_run.py``) and the rows are alternated. ``--ppo-rows default`` keeps only the
baseline, the lean update, the default (the fast update), the fast update with the NumPy
policy call in the rollout (``TrainConfig.numpy_rollouts``) and the wide default rows.
``--ppo-baseline PATH`` adds a first row: the training pipeline of an older checkout (its own
``agents`` and ``robotenv``, its default route), e.g. the commit issue 15 was filed at::

    git worktree add /tmp/base303 303c608
    python scripts/benchmark.py vector --num-envs 1 --no-vmas --seconds 0.05 --repeats 1 \
        --ppo-baseline /tmp/base303 --ppo-timesteps 20480 --ppo-repeats 3
    git worktree remove /tmp/base303

``--ppo-compare PATH`` adds, after it, the default row (vector route, lean update and rollout)
of another source tree, e.g. an export of ``main`` (``git archive main | tar -x -C /tmp/m``),
to measure a change of this tree end to end against the same code before it, in the same runs.

The other rows are this tree: the ``"robotenv"`` route (one parallel env per copy) as it
trained before ``TrainConfig.check_distributions``, ``fused_optimizer``, ``lean_update`` and
``lean_rollouts`` (``torch.distributions``' argument checks on, Adam's per-tensor loop, SB3's
own ``PPO.train`` and ``collect_rollouts``) and with the defaults (checks off, fused Adam, the
lean update and rollout: the same numbers as SB3's), and the ``"vector"`` route (the default)
with Adam's loop and fused, with SB3's update, the lean update with SB3's rollout, and both
lean, the default (the fast update of :mod:`agents.rl.fast_update` with the lean rollout),
and the same with the rollout's policy call in NumPy, same ``n_envs`` and everything else
equal. The last rows run the vector route with
``--ppo-wide`` times more worlds and as many times fewer ``n_steps``, with SB3's update, the
lean update (with SB3's and with the lean rollout), and the fast update with the lean rollout
(the only wide row of ``--ppo-rows default``): the same samples per update (``n_envs * n_robots
* n_steps``) and every other hyperparameter equal, but fewer, wider policy calls per rollout
(``n_steps`` changes, so this is not the default).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _bench_cli import ArgumentParser

POOL = 8


def _timed(step, actions, seconds: float, robots_per_step: int) -> float:
    """Robot-steps/s of ``step(actions[i % POOL])`` run for at least ``seconds``."""
    done = 0
    t0 = time.perf_counter()
    while True:
        for _ in range(8):
            step(actions[done % POOL])
            done += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return done * robots_per_step / elapsed


NOISY = {"start_noise": 0.1, "heading_noise": 0.5, "phase_noise": 0.5}
"""Reset options of the "noisy resets" column: every world has its own leader phases."""


def _ours(
    num_envs: int, seconds: float, seed: int, options: dict | None = None, threads: int = 1
):
    import robotenv

    venv = robotenv.vector_env(
        num_envs, scenario="paper", collision_mode="continue", num_threads=threads
    )
    venv.reset(seed=seed, options=options)
    n = venv.n_robots
    vmax = venv.scenario.robot.max_wheel_speed
    rng = np.random.default_rng(seed)
    acts = [rng.uniform(-vmax, vmax, (num_envs, n, 2)) for _ in range(POOL)]
    _timed(venv.step, acts, 0.05, n * num_envs)  # warm up
    return lambda: _timed(venv.step, acts, seconds, n * num_envs)


def _vmas(num_envs: int, seconds: float, seed: int, threads: int = 1):
    import torch
    import vmas

    torch.set_num_threads(threads)
    env = vmas.make_env(
        scenario="navigation",
        num_envs=num_envs,
        device="cpu",
        continuous_actions=True,
        n_agents=2,
        seed=seed,
    )
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    acts = [
        [torch.rand(num_envs, 2, generator=gen) * 2 - 1 for _ in range(env.n_agents)]
        for _ in range(POOL)
    ]
    _timed(env.step, acts, 0.05, env.n_agents * num_envs)

    def run():
        torch.set_num_threads(threads)
        return _timed(env.step, acts, seconds, env.n_agents * num_envs)

    return run


def _single(seconds: float, seed: int):
    import robotenv

    env = robotenv.parallel_env(scenario="paper", collision_mode="continue")
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    vmax = env.scenario.robot.max_wheel_speed
    rng = np.random.default_rng(seed)
    acts = [{a: rng.uniform(-vmax, vmax, 2) for a in agents} for _ in range(POOL)]

    def step(a):
        if not env.agents:
            env.reset()
        env.step(a)

    _timed(step, acts, 0.05, len(agents))
    return lambda: _timed(step, acts, seconds, len(agents))


def _ppo_rate(tree: Path, spec: dict) -> tuple[float, float, float]:
    """Robot-steps/s of one training, and CPU seconds per 1,000 timesteps in rollouts / updates.

    The training runs in a fresh process (``_bench_ppo_run.py``) with ``tree`` first on
    ``PYTHONPATH``, so an older checkout is measured with its own ``agents`` and ``robotenv``
    and every run, old or new, starts alike. The split times SB3's ``collect_rollouts`` and
    ``train`` (the update) with the process's CPU clock, which other jobs on the machine do
    not inflate as they do wall time.
    """
    path = [str(tree)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).with_name("_bench_ppo_run.py")), json.dumps(spec)],
        env=env, capture_output=True, text=True, check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"PPO run in {tree} failed:\n{proc.stderr[-3000:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    if Path(res["source"]) != tree.resolve():
        raise RuntimeError(f"PPO run meant for {tree} imported agents from {res['source']}")
    return res["sps"], res["cpu_rollouts"], res["cpu_updates"]


def _git_label(tree: Path) -> str:
    """``tree``'s short commit (``tree`` if it is not a git checkout)."""
    proc = subprocess.run(
        ["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
        capture_output=True, text=True, check=False,
    )
    return proc.stdout.strip() if proc.returncode == 0 else str(tree)


def _ppo_table(args: argparse.Namespace) -> None:
    """Alternate the PPO trainings of every row ``--ppo-repeats`` times and print the medians."""
    from agents.rl.train import DEFAULT_HYPERPARAMS

    here = Path(__file__).resolve().parents[1]
    n_steps = DEFAULT_HYPERPARAMS["ppo"]["n_steps"]
    wide = args.ppo_wide
    common = {
        "algo": "ppo",
        "scenario": "paper-fast",
        "timesteps": args.ppo_timesteps,
        "eval_freq": 0,
        "checkpoint_freq": 0,
        "progress_bar": False,
    }
    # label -> (tree, TrainConfig fields beyond `common`, the threads and the seed)
    rows: dict[str, tuple[Path, dict]] = {}
    if args.ppo_baseline is not None:
        base = Path(args.ppo_baseline).resolve()
        rows[f"baseline {_git_label(base)}: its default route robotenv, checks as then (on)"] = (
            base, {"route": "robotenv", "n_envs": args.ppo_n_envs}
        )
    n = args.ppo_n_envs
    head = f"n_envs={n}, n_steps={n_steps}"
    if args.ppo_compare is not None:
        other = Path(args.ppo_compare).resolve()
        rows[f"compare {_git_label(other)}: route vector, {head}, lean update + rollout"] = (
            other, {"route": "vector", "n_envs": n}
        )
    sb3 = {"lean_update": False}
    lean = {"fast_update": False}  # the lean update (SB3's bit for bit), not the fast one
    sb3_roll = {"lean_rollouts": False, **lean}
    every = args.ppo_rows == "all"
    if every:
        rows[f"route robotenv, {head}, checks on, Adam loop, SB3 update"] = (
            here,
            {"route": "robotenv", "n_envs": n, "check_distributions": True,
             "fused_optimizer": False, **sb3},
        )
        rows[f"route robotenv, {head}, checks off, Adam fused, lean update + rollout"] = (
            here, {"route": "robotenv", "n_envs": n, **lean}
        )
        rows[f"route vector, {head}, checks off, Adam loop, SB3 update"] = (
            here, {"route": "vector", "n_envs": n, "fused_optimizer": False, **sb3}
        )
        rows[f"route vector, {head}, checks off, Adam fused, SB3 update"] = (
            here, {"route": "vector", "n_envs": n, **sb3}
        )
        rows[f"route vector, {head}, checks off, Adam fused, lean update, SB3 rollout"] = (
            here, {"route": "vector", "n_envs": n, **sb3_roll}
        )
    rows[f"route vector, {head}, checks off, Adam fused, lean update + rollout"] = (
        here, {"route": "vector", "n_envs": n, **lean}
    )
    rows[f"route vector, {head}, checks off, fast update, lean rollout (default)"] = (
        here, {"route": "vector", "n_envs": n}
    )
    rows[f"route vector, {head}, checks off, fast update, lean rollout, NumPy policy call"] = (
        here, {"route": "vector", "n_envs": n, "numpy_rollouts": True}
    )
    if wide > 1 and n_steps % wide == 0:
        wide_steps = n_steps // wide
        wide_head = f"n_envs={n * wide}, n_steps={wide_steps}"
        wide_spec = {"route": "vector", "n_envs": n * wide, "hyperparams": {"n_steps": wide_steps}}
        if every:
            rows[f"route vector, {wide_head}, checks off, Adam fused, SB3 update"] = (
                here, {**wide_spec, **sb3}
            )
            rows[f"route vector, {wide_head}, checks off, Adam fused, lean update, SB3 rollout"] = (
                here, {**wide_spec, **sb3_roll}
            )
            rows[f"route vector, {wide_head}, checks off, Adam fused, lean update + rollout"] = (
                here, {**wide_spec, **lean}
            )
        rows[f"route vector, {wide_head}, checks off, fast update, lean rollout"] = (
            here, wide_spec
        )
    threads = args.ppo_thread_counts
    runs = {(key, t): (tree, {**extra, "n_threads": t}) for t in threads for key, (tree, extra)
            in rows.items()}
    rates: dict[tuple[str, int], list[tuple[float, float, float]]] = {k: [] for k in runs}
    load0 = os.getloadavg()[0]
    for rep in range(args.ppo_repeats):
        for key, (tree, extra) in runs.items():
            rates[key].append(_ppo_rate(tree, {**common, **extra, "seed": rep}))
    med = {k: statistics.median(r[0] for r in v) for k, v in rates.items()}
    cpu_roll = {k: statistics.median(r[1] for r in v) for k, v in rates.items()}
    cpu_upd = {k: statistics.median(r[2] for r in v) for k, v in rates.items()}
    cpu = {k: cpu_roll[k] + cpu_upd[k] for k in runs}
    keys = list(rows)
    ref = keys[0]
    # the per-copy route with checks on (the old settings) when it runs, else the first line
    per_copy = next((k for k in keys if k.startswith("route robotenv") and "checks on" in k),
                    keys[0])
    print(
        f"\nPPO end to end (paper-fast, default hyperparameters, {args.ppo_timesteps} "
        f"timesteps, torch on {', '.join(map(str, threads))} thread(s), {args.ppo_repeats} "
        f"alternating runs each in a fresh process, median; load average {load0:.1f} -> "
        f"{os.getloadavg()[0]:.1f}): robot-steps/s including updates and its ratio to the "
        "first line and to the per-copy route with checks on (of the same thread count); CPU "
        "seconds per 1,000 timesteps in rollouts / updates (all threads of the process), and "
        "the first line's CPU total (rollouts + updates) over the row's, which the other jobs "
        "on the machine inflate much less than wall time:"
    )
    for t in threads:
        if len(threads) > 1:
            print(f" torch on {t} thread(s):")
        for key in keys:
            k = (key, t)
            print(
                f"  {key:78s} {med[k]:9,.0f}  {med[k] / med[ref, t]:5.2f}x "
                f"{med[k] / med[per_copy, t]:5.2f}x   "
                f"rollouts {cpu_roll[k]:.3f} s, updates {cpu_upd[k]:.3f} s, "
                f"CPU {cpu[ref, t] / cpu[k]:4.2f}x",
                flush=True,
            )
    if len(threads) > 1:
        t0 = threads[0]
        print(
            f" each row on more threads against the same row on {t0}: robot-steps/s ratio "
            "(wall), and CPU seconds per 1,000 timesteps (all threads) ratio, "
            f"{t0}-thread CPU over this one's (below 1: the threads cost more CPU than they save)"
        )
        for t in threads[1:]:
            for key in keys:
                k, k0 = (key, t), (key, t0)
                print(
                    f"  {key:78s} {t} vs {t0} threads: wall {med[k] / med[k0]:4.2f}x, "
                    f"CPU {cpu[k0] / cpu[k]:4.2f}x",
                    flush=True,
                )
    print(
        "  target: >= 3x the first line (the pipeline as trained when issue 15 was filed"
        + (")" if args.ppo_baseline is not None else ": give it with --ppo-baseline PATH)")
    )


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="benchmark.py vector", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", default="1,4,16,64,256,1024,4096", help="comma-separated")
    p.add_argument("--seconds", type=float, default=1.0, help="time per measurement [s]")
    p.add_argument("--repeats", type=int, default=3, help="alternating measurements per env")
    p.add_argument("--no-vmas", action="store_true", help="skip VMAS")
    p.add_argument("--no-ppo", action="store_true", help="skip the PPO throughput")
    p.add_argument("--ppo-timesteps", type=int, default=3 * 4096, help="timesteps per PPO run")
    p.add_argument("--ppo-n-envs", type=int, default=4, help="env copies of both PPO routes")
    p.add_argument("--ppo-repeats", type=int, default=2, help="alternating PPO runs per route")
    p.add_argument(
        "--ppo-wide", type=int, default=16, help="worlds factor of the wide vector run (1: skip)"
    )
    p.add_argument(
        "--ppo-baseline", default=None, metavar="PATH",
        help="a checkout of an older commit (e.g. git worktree add /tmp/base 303c608) whose "
        "training pipeline (its default route) is timed first, alternating with ours",
    )
    p.add_argument(
        "--ppo-compare", default=None, metavar="PATH",
        help="another source tree (e.g. an export of main) whose default row (vector route, "
        "lean update and rollout) runs alongside ours",
    )
    p.add_argument(
        "--ppo-threads", default="1",
        help="torch CPU threads of PPO, comma-separated: every row once per count (alternated), "
        "each count's table against the baseline on as many threads",
    )
    p.add_argument(
        "--ppo-rows", choices=("all", "default"), default="all",
        help="PPO rows: every pipeline variant, or only the baseline, the default (vector, "
        "n_envs worlds, default n_steps) and the wide default (--ppo-wide)",
    )
    p.add_argument(
        "--threads", default="1",
        help="comma-separated thread counts: a row per count, robotenv's num_threads and VMAS's "
        "torch threads alike",
    )
    p.add_argument("--smoke", action="store_true",
                   help="a second or two of work (1 and 16 worlds, 0.05 s, 1 repeat, no PPO): "
                   "checks it runs, not its speed")
    args = p.parse_args(argv)
    if args.smoke:
        args.num_envs, args.seconds, args.repeats, args.no_ppo = "1,16", 0.05, 1, True
    try:
        sizes = [int(s) for s in args.num_envs.split(",") if s.strip()]
    except ValueError:
        p.error(f"--num-envs takes comma-separated integers, got {args.num_envs!r}")
    for flag, tree in (("--ppo-baseline", args.ppo_baseline), ("--ppo-compare", args.ppo_compare)):
        if tree is not None and not Path(tree, "agents", "rl", "train.py").is_file():
            p.error(f"{flag} {tree!r} holds no agents/rl/train.py")
    try:
        thread_counts = [int(s) for s in args.threads.split(",") if s.strip()]
    except ValueError:
        p.error(f"--threads takes comma-separated integers, got {args.threads!r}")
    try:
        args.ppo_thread_counts = [int(s) for s in args.ppo_threads.split(",") if s.strip()]
    except ValueError:
        p.error(f"--ppo-threads takes comma-separated integers, got {args.ppo_threads!r}")
    if not args.ppo_thread_counts or min(args.ppo_thread_counts) < 1 or len(
        set(args.ppo_thread_counts)
    ) != len(args.ppo_thread_counts):
        p.error(f"--ppo-threads must list distinct integers >= 1, got {args.ppo_threads!r}")
    from numba import config

    if not thread_counts or not all(1 <= t <= config.NUMBA_NUM_THREADS for t in thread_counts):
        p.error(
            f"--threads must list integers in [1, {config.NUMBA_NUM_THREADS}] (the cores), "
            f"got {args.threads!r}"
        )
    if not sizes or min(sizes) < 1:
        p.error(f"--num-envs must list integers >= 1, got {args.num_envs!r}")
    for name in (
        "seconds",
        "repeats",
        "ppo_timesteps",
        "ppo_n_envs",
        "ppo_repeats",
        "ppo_wide",
    ):
        if getattr(args, name) <= 0:
            p.error(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")

    use_vmas = not args.no_vmas
    if use_vmas:
        try:
            import torch
            import vmas  # noqa: F401
        except ImportError:
            print('vmas is not installed (pip install "robotenv[bench]"); VMAS column skipped')
            use_vmas = False
        else:
            print(
                f"VMAS {vmas.__version__} on CPU, torch {torch.__version__}; each row gives "
                "VMAS as many torch threads as robotenv's num_threads"
            )

    single = _single(args.seconds, 0)
    r_single = statistics.median(single() for _ in range(args.repeats))
    print(
        f"\nrobot-steps/s against num_envs ({args.repeats} alternating runs of "
        f"{args.seconds:g} s, median; load average {os.getloadavg()[0]:.1f}); single parallel "
        f"env (paper, 1 thread): {r_single:,.0f}"
    )
    print(
        f"{'num_envs':>8s} {'threads':>7s} {'robotenv vector':>16s} {'VMAS navigation':>16s}"
        f" {'ratio':>7s} {'vs single env':>13s} {'noisy resets':>13s} {'ratio':>7s}"
    )
    for e in sizes:
        for th in thread_counts:
            ours = _ours(e, args.seconds, 0, threads=th)
            noisy = _ours(e, args.seconds, 0, NOISY, threads=th)
            theirs = _vmas(e, args.seconds, 0, threads=th) if use_vmas else None
            r_o, r_n, r_v = [], [], []
            for _ in range(args.repeats):
                r_o.append(ours())
                r_n.append(noisy())
                if theirs is not None:
                    r_v.append(theirs())
            mo, mn = statistics.median(r_o), statistics.median(r_n)
            mv = statistics.median(r_v) if r_v else float("nan")
            ratio = f"{mo / mv:6.1f}x" if r_v else "    n/a"
            ratio_n = f"{mn / mv:6.1f}x" if r_v else "    n/a"
            vm = f"{mv:16,.0f}" if r_v else f"{'n/a':>16s}"
            print(
                f"{e:8d} {th:7d} {mo:16,.0f} {vm} {ratio} {mo / r_single:12.1f}x {mn:13,.0f} "
                f"{ratio_n}",
                flush=True,
            )
        if use_vmas:
            import torch

            torch.set_num_threads(1)
    if use_vmas and 1024 in sizes:
        print("target: robotenv vector >= 10x VMAS at 1,024 worlds")

    if not args.no_ppo:
        _ppo_table(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
