"""Learning curves of RL trainings against wall time, with the MPC agents' levels drawn in.

Run: ``python scripts/plot_rl_curve.py --run LABEL=models/NAME/progress.csv [--run ...]
--mpc results/DIR/summary.json [--mpc ...] [--x timesteps] --out curve.png``.

Each ``--run`` is the ``progress.csv`` of ``scripts/train_rl.py`` (SB3's logger). Its periodic
evaluations (``eval/steady_rmse``, ``eval/collision_rate``, logged by
:class:`agents.rl.callbacks.MetricsEvalCallback`) are placed at the wall time of the training
at their timestep (linear interpolation of ``time/time_elapsed`` over
``time/total_timesteps``, which SB3 logs on the rollout rows only). Each ``--mpc`` is the
``summary.json`` of ``scripts/evaluate.py``; its agents' settled RMSE and collision rate
(collisions per episode) are horizontal lines. Both use the settled part from 10 % of the
episode on, but the training evaluates its own episodes: compare levels, not single points.
``--x timesteps`` puts the evaluations at their timestep instead (runs of different speeds
compared per sample).

A run warm-started from demonstrations (``train_rl.py --bc-agent``) spent ``bc.seconds`` of
its wall-time budget before PPO's clock started; when the run's JSON beside its folder
(``NAME.json`` next to ``NAME/progress.csv``) records that, the evaluations are shifted by it
and the cloned policy's own evaluation (``bc.eval``) is drawn at that time and timestep 0.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np


def _float(x: str | None) -> float:
    return float(x) if x not in (None, "") else float("nan")


def eval_curve(progress_csv: Path) -> dict[str, np.ndarray]:
    """Wall time [min], timesteps, settled RMSE [m], collision rate of the evaluations."""
    with open(progress_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    steps = np.array([_float(r.get("time/total_timesteps")) for r in rows])
    wall = np.array([_float(r.get("time/time_elapsed")) for r in rows])
    timed = np.isfinite(steps) & np.isfinite(wall)
    if timed.sum() < 2:
        raise ValueError(f"{progress_csv}: fewer than two rows with time/time_elapsed")
    ev = [r for r in rows if r.get("eval/steady_rmse")]
    if not ev:
        raise ValueError(f"{progress_csv}: no evaluation row (eval/steady_rmse)")
    es = np.array([_float(r.get("time/total_timesteps")) for r in ev])
    order = np.argsort(steps[timed])
    t = np.interp(es, steps[timed][order], wall[timed][order]) / 60.0
    rmse = np.array([_float(r["eval/steady_rmse"]) for r in ev])
    coll = np.array([_float(r.get("eval/collision_rate")) for r in ev])
    bc = _warm_start(progress_csv)
    if bc is not None:
        offset = float(bc["seconds"]) / 60.0
        t = t + offset
        if bc.get("eval"):
            t = np.r_[offset, t]
            es = np.r_[0.0, es]
            rmse = np.r_[_float(bc["eval"].get("steady_rmse")), rmse]
            coll = np.r_[_float(bc["eval"].get("collision_rate")), coll]
    return {"minutes": t, "timesteps": es, "steady_rmse": rmse, "collision_rate": coll}


def _warm_start(progress_csv: Path) -> dict | None:
    """The ``bc`` record of the run's JSON (``NAME.json`` beside ``NAME/``), if any."""
    run_dir = Path(progress_csv).parent
    meta_path = run_dir.parent / f"{run_dir.name}.json"
    if not meta_path.is_file():
        return None
    try:
        bc = json.loads(meta_path.read_text()).get("bc")
    except ValueError:
        return None
    return bc if isinstance(bc, dict) and "seconds" in bc else None


def main(argv: list[str] | None = None) -> int:
    """Draw the figure; returns 0 (2 on a bad argument)."""
    p = argparse.ArgumentParser(prog="plot_rl_curve.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="LABEL=PROGRESS_CSV")
    p.add_argument("--mpc", action="append", default=[], metavar="SUMMARY_JSON")
    p.add_argument("--x", choices=("minutes", "timesteps"), default="minutes",
                   help="horizontal axis: training wall time or timesteps")
    p.add_argument("--out", required=True, help="PNG to write")
    args = p.parse_args(argv)
    runs = {}
    for spec in args.run:
        label, sep, path = spec.partition("=")
        if not sep or not label or not path:
            p.error(f"--run takes LABEL=PROGRESS_CSV, got {spec!r}")
        try:
            runs[label] = eval_curve(Path(path))
        except (OSError, ValueError) as exc:
            p.error(f"--run {spec!r}: {exc}")
    levels = {}
    for path in args.mpc:
        try:
            summary = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            p.error(f"--mpc {path!r}: {exc}")
        for name, a in summary["agents"].items():
            levels[name] = (a["rmse_settled_m"], a["collisions"] / max(a["episodes"], 1),
                            a["episodes"])

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robotenv.io import atomic_write_bytes

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for label, c in runs.items():
        x = c["minutes"] if args.x == "minutes" else c["timesteps"] / 1e6
        ax1.plot(x, c["steady_rmse"], "o-", label=label)
        ax2.plot(x, c["collision_rate"], "o-", label=label)
    styles = iter(["--", ":", "-."] * 4)
    for name, (rmse, coll, n) in levels.items():
        ls = next(styles)
        ax1.axhline(rmse, color="k", ls=ls, lw=1, label=f"{name} ({n} episodes)")
        ax2.axhline(coll, color="k", ls=ls, lw=1, label=f"{name}")
    ax1.set_ylabel("settled RMSE [m]")
    ax1.set_yscale("log")
    ax2.set_ylabel("collision rate")
    ax2.set_xlabel("training wall time [min]" if args.x == "minutes" else "timesteps [millions]")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(Path(args.out), buf.getvalue())
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
