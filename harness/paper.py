"""Reproduce the paper: its three controllers, Table 1, figures 1-3 and its claims, measured.

Merabti, Belarbi & Bouchachi, "Single and Multi Objective Predictive Control of Mobile Robots".
``python scripts/reproduce_paper.py --out results/paper`` (also ``make evaluate`` and
``python scripts/evaluate.py --paper``) runs PSO-NMPC (``pso``), MOPSO-NMPC (``mopso``) and
WS-MOMPC (``ws``), plus the Kanayama tracker as a reference row, on the ``paper`` scenario over
a few seeds, writes every output of :mod:`harness.evaluation` and ``paper.md``.

What the paper says, and how it is measured here (thresholds in :data:`THRESHOLDS`):

====================================  =============================================================
claim (paper, section 4)              measured check
====================================  =============================================================
both robots track their references    every robot's RMSE after settling, beyond the error the
                                      safety limits force (``metrics.unforced_tracking_rmse``),
                                      <= ``track_unforced_rmse_m``
... and avoid all fixed obstacles     no robot-obstacle contact (the minimum air gap is reported)
at the crossing one robot slows to    in every crossing window of every seed: one robot's speed
keep the safe distance, the other     drops below ``slow_ratio`` x its leader's, the other's does
continues (PSO-NMPC, MOPSO-NMPC)      not, and the robots stay >= the safety distance apart
under WS-MOMPC both robots deviate    in every crossing window both robots leave their path by
                                      more than ``deviate_m``, without contact
MOPSO-NMPC moves more smoothly than   mean total variation of omega and mean abs(u_k - u_k-1)
PSO-NMPC                              both lower for MOPSO-NMPC
PSO-NMPC is the fastest               median controller time per step lowest for PSO-NMPC
MOPSO-NMPC is still feasible          its longest step is shorter than the sampling time
control constraints always hold       no requested action outside eqs. (15)-(16)
====================================  =============================================================

A check is "not measured" when an agent it needs could not run, or when the episodes were cut
short before the first crossing.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.args import ArgumentParser, DefaultsHelpFormatter, agent_class, check_run_args
from harness.evaluation import RunResult, evaluate
from harness.report import summary_table
from harness.storage import OutputError, OutputFolder
from robotenv import metrics
from robotenv.io import atomic_write_text
from robotenv.metrics import Episode

__all__ = ["PAPER_AGENTS", "THRESHOLDS", "Check", "claims", "main", "paper_markdown", "reproduce"]

PAPER_AGENTS = ("pso", "mopso", "ws")
"""The paper's controllers, in its order."""
LABELS = {"pso": "PSO-NMPC", "mopso": "MOPSO-NMPC", "ws": "WS-MOMPC", "tracker": "Kanayama"}
"""Names as the paper prints them."""
TABLE1_MS = {"pso": ("<", 4.0), "mopso": ("<=", 11.0), "ws": ("<", 12.0)}
"""Table 1 of the paper: computation time per step [ms]."""
THRESHOLDS = {
    "track_unforced_rmse_m": 0.05,
    "slow_ratio": 0.5,
    "deviate_m": 0.05,
}
"""Thresholds of the checks: settled tracking RMSE beyond the error forced by the obstacles and
the other robot that counts as "good tracking" (the obstacle margin, 5 cm) [m]; speed
ratio (robot / own leader) below which a robot "slows" at a crossing; distance from the own
path beyond which a robot "deviates" [m]."""
DEFAULT_SEEDS = "0-4"
DEFAULT_AGENTS = (*PAPER_AGENTS, "tracker")


@dataclass(frozen=True)
class Check:
    """One claim of the paper, measured."""

    claim: str
    """The claim, as the paper makes it."""
    measured: str
    """What was measured, with numbers."""
    verdict: str
    """``"holds"``, ``"does not hold"`` or ``"not measured"`` (agent missing)."""


def _verdict(ok: bool | None) -> str:
    if ok is None:
        return "not measured"
    return "holds" if ok else "does not hold"


def _by_agent(episodes: Sequence[Episode]) -> dict[str, list[Episode]]:
    out: dict[str, list[Episode]] = {}
    for ep in episodes:
        out.setdefault(ep.agent, []).append(ep)
    return out


def _crossing_slow(eps: Sequence[Episode], safety: float) -> tuple[bool | None, str]:
    th = THRESHOLDS["slow_ratio"]
    n_ok = n_all = 0
    worst_d = math.inf
    slow_min, fast_min = [], []
    for ep in eps:
        for b in metrics.crossing_behaviour(ep):
            n_all += 1
            r = np.sort(b.min_speed_ratio)
            slow_min.append(float(r[0]))
            fast_min.append(float(r[-1]))
            worst_d = min(worst_d, b.min_robot_distance)
            if r[0] < th <= r[-1] and b.min_robot_distance >= safety:
                n_ok += 1
    if not n_all:
        return None, "no crossing in the recorded episodes"
    text = (
        f"{n_ok} of {n_all} crossings; slower robot's min speed ratio "
        f"{min(slow_min):.2f}..{max(slow_min):.2f}, other robot's "
        f"{min(fast_min):.2f}..{max(fast_min):.2f} (threshold {th}); min distance "
        f"{worst_d:.3f} m (safety {safety:.2f} m)"
    )
    return n_ok == n_all, text


def _crossing_deviate(eps: Sequence[Episode], contact: float) -> tuple[bool | None, str]:
    th = THRESHOLDS["deviate_m"]
    n_ok = n_all = 0
    devs, worst_d = [], math.inf
    for ep in eps:
        for b in metrics.crossing_behaviour(ep):
            n_all += 1
            dev = np.sort(b.max_path_deviation)
            devs.append(float(dev[0]))
            worst_d = min(worst_d, b.min_robot_distance)
            if dev[0] > th and b.min_robot_distance >= contact:
                n_ok += 1
    if not n_all:
        return None, "no crossing in the recorded episodes"
    text = (
        f"{n_ok} of {n_all} crossings; the less deviating robot leaves its path by "
        f"{min(devs):.3f}..{max(devs):.3f} m (threshold {th} m); min distance {worst_d:.3f} m"
    )
    return n_ok == n_all, text


def claims(
    summary: Mapping[str, Any],
    episodes: Sequence[Episode],
    skipped: Mapping[str, str] | None = None,
) -> list[Check]:
    """Every claim of the paper as a :class:`Check` on the recorded episodes."""
    skipped = dict(skipped or {})
    ag = summary["agents"]
    eps = _by_agent(episodes)
    have = [a for a in PAPER_AGENTS if a in ag]
    out: list[Check] = []

    def missing(*names: str) -> str | None:
        gone = [n for n in names if n not in ag]
        if not gone:
            return None
        return "; ".join(f"{LABELS[n]} not run ({skipped.get(n, 'not requested')})" for n in gone)

    # tracking and obstacles, per controller
    for a in PAPER_AGENTS:
        claim = f"{LABELS[a]}: both robots track their references and avoid all fixed obstacles"
        gone = missing(a)
        if gone:
            out.append(Check(claim, gone, "not measured"))
            continue
        rmse = max(r["rmse_settled_m_worst"] for r in ag[a]["robots"].values())
        unforced = max(r["rmse_unforced_settled_m_worst"] for r in ag[a]["robots"].values())
        obst = ag[a]["obstacle_collisions"]
        clr = ag[a]["min_obstacle_clearance_m"]
        ok = unforced <= THRESHOLDS["track_unforced_rmse_m"] and obst == 0
        out.append(Check(
            claim,
            f"worst robot RMSE after settling {rmse:.3f} m, of which not forced by the "
            f"obstacles and the other robot {unforced:.3f} m (threshold "
            f"{THRESHOLDS['track_unforced_rmse_m']} m); {obst} obstacle contacts, min air gap "
            f"{clr:.3f} m",
            _verdict(ok),
        ))
    # the crossing
    for a in ("pso", "mopso"):
        claim = (f"{LABELS[a]}: at the crossing one robot slows down to keep the safe distance "
                 "while the other continues")
        gone = missing(a)
        if gone:
            out.append(Check(claim, gone, "not measured"))
            continue
        ok, text = _crossing_slow(eps[a], eps[a][0].safety_distance)
        out.append(Check(claim, text, _verdict(ok)))
    claim = "WS-MOMPC: at the crossing both robots deviate to avoid each other"
    gone = missing("ws")
    if gone:
        out.append(Check(claim, gone, "not measured"))
    else:
        ok, text = _crossing_deviate(eps["ws"], 2 * eps["ws"][0].robot_radius)
        out.append(Check(claim, text, _verdict(ok)))
    # smoothness
    claim = "MOPSO-NMPC moves more smoothly (\"more stable\") than PSO-NMPC"
    gone = missing("pso", "mopso")
    if gone:
        out.append(Check(claim, gone, "not measured"))
    else:
        tv_p, tv_m = ag["pso"]["omega_tv"], ag["mopso"]["omega_tv"]
        du_p, du_m = ag["pso"]["smoothness"], ag["mopso"]["smoothness"]
        out.append(Check(
            claim,
            f"TV(omega) {tv_m:.2f} vs {tv_p:.2f} rad/s; mean abs du {du_m:.4f} vs {du_p:.4f} m/s "
            "(MOPSO-NMPC vs PSO-NMPC, mean over seeds)",
            _verdict(tv_m < tv_p and du_m < du_p),
        ))
    # timing
    claim = "PSO-NMPC is the fastest of the three"
    gone = missing(*PAPER_AGENTS)
    if gone:
        out.append(Check(claim, gone, "not measured"))
    else:
        med = {a: ag[a]["step_ms"]["median"] for a in PAPER_AGENTS}
        out.append(Check(
            claim,
            "median step " + ", ".join(f"{LABELS[a]} {med[a]:.2f} ms" for a in PAPER_AGENTS),
            _verdict(all(med["pso"] < med[a] for a in ("mopso", "ws"))),
        ))
    claim = "MOPSO-NMPC, although more time consuming, is still feasible in real time"
    gone = missing("mopso")
    if gone:
        out.append(Check(claim, gone, "not measured"))
    else:
        mx, dt = ag["mopso"]["step_ms"]["max"], 1e3 * summary["dt"]
        out.append(Check(claim, f"longest step {mx:.2f} ms vs sampling time {dt:.0f} ms",
                         _verdict(mx < dt)))
    claim = "The constraints on the control signals are always satisfied"
    if not have:
        out.append(Check(claim, missing(*PAPER_AGENTS) or "", "not measured"))
    else:
        parts = [
            f"{LABELS[a]} {ag[a]['constraint_violations']} requests over a limit (worst excess "
            f"{ag[a]['worst_wheel_excess']:.3g} m/s, {ag[a]['worst_omega_excess']:.3g} rad/s)"
            for a in have
        ]
        gone = missing(*PAPER_AGENTS)
        ok = all(ag[a]["constraint_violations"] == 0 for a in have)
        out.append(Check(claim, "; ".join(parts) + (f"; {gone}" if gone else ""),
                         _verdict(ok) if not gone else ("does not hold" if not ok
                                                        else "not measured")))
    return out


def table1(summary: Mapping[str, Any]) -> str:
    """Table 1 (computation time per step) beside the paper's numbers, as markdown."""
    rows = [
        "| controller | paper | median [ms] | p95 [ms] | max [ms] | median within | max within |",
        "|---|---|---|---|---|---|---|",
    ]
    for a, s in summary["agents"].items():
        st = s["step_ms"]
        if a in TABLE1_MS:
            op, bound = TABLE1_MS[a]

            def within(x: float, op=op, bound=bound) -> str:
                return "yes" if (x < bound if op == "<" else x <= bound) else "no"

            paper = f"{op} {bound:g} ms"
            w_med, w_max = within(st["median"]), within(st["max"])
        else:
            paper, w_med, w_max = "-", "-", "-"
        rows.append(
            f"| {LABELS.get(a, a)} | {paper} | {st['median']:.2f} | {st['p95']:.2f} | "
            f"{st['max']:.2f} | {w_med} | {w_max} |"
        )
    return "\n".join(rows)


def paper_markdown(
    summary: Mapping[str, Any],
    checks: Sequence[Check],
    *,
    workers: int,
    figures: Sequence[str],
) -> str:
    """The text of ``paper.md``."""
    n_ok = sum(c.verdict == "holds" for c in checks)
    lines = [
        "# The paper, reproduced",
        "",
        "Merabti, Belarbi & Bouchachi, *Single and Multi Objective Predictive Control of Mobile "
        "Robots*. Scenario `{}`, seeds {}, {} steps of {} s (one lap of the figure-8 unless cut "
        "short).".format(summary["scenario"], summary["seeds"], summary["steps"], summary["dt"]),
        "",
        f"**{n_ok} of {len(checks)} checks hold.**",
        "",
        "## The paper's claims, measured",
        "",
        "| claim | measured | verdict |",
        "|---|---|---|",
    ]
    lines += [f"| {c.claim} | {c.measured} | **{c.verdict}** |" for c in checks]
    lines += [
        "",
        "Thresholds: " + ", ".join(f"`{k}` = {v}" for k, v in THRESHOLDS.items())
        + " (see `harness.paper`). Crossing windows are the times when the two leaders are "
        f"closer than {metrics.DEFAULT_CROSSING_FACTOR:g} safety distances; metrics are "
        "defined in `robotenv.metrics`.",
        "",
        "## Table 1: computation time per step",
        "",
        table1(summary),
        "",
        f"Measured on this machine ({os.cpu_count()} CPUs) with {workers} episode(s) running at "
        "once; the paper does not state its hardware, so only the ordering is comparable.",
        "",
        "## All metrics",
        "",
        summary_table(summary),
        "",
        "Column definitions: `summary.md`.",
        "",
        "## Figures 1-3",
        "",
    ]
    caption = {
        "pso": "Fig. 1 equivalent: two PSO-NMPC controllers",
        "mopso": "Fig. 2 equivalent: MOPSO-NMPC",
        "ws": "Fig. 3 equivalent: WS-MOMPC",
        "tracker": "Reference: Kanayama tracker (no avoidance)",
        "comparison": "All controllers: inter-robot distance and tracking error",
        "mopso_pareto": "MOPSO-NMPC: Pareto fronts around the crossing, applied member marked",
    }
    for f in figures:
        stem = Path(f).stem
        lines += [f"**{caption.get(stem, stem)}** (seed {summary['seeds'][0]})", "",
                  f"![{stem}]({f})", ""]
    return "\n".join(lines) + "\n"


def reproduce(
    out: str | Path | OutputFolder = "results/paper",
    *,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    steps: int | None = None,
    workers: int = 2,
    agents_: Sequence[str] = DEFAULT_AGENTS,
    progress: bool = False,
    animation: str | None = None,
    quiet: bool = False,
    resume: bool = False,
    fail_fast: bool = False,
) -> tuple[RunResult, list[Check]]:
    """Run the paper's controllers on ``paper``, write all outputs and ``paper.md``.

    Agents whose module cannot be imported are skipped and their claims reported as
    "not measured". Returns what :func:`harness.evaluation.evaluate` did and the checks (of
    every finished episode in ``out``, also after an interrupt).
    """
    run, skipped = [], {}
    for a in agents_:
        try:
            agent_class(a)
        except Exception as exc:  # noqa: BLE001 - report any import failure by name
            skipped[a] = f"{type(exc).__name__}: {exc}"
            continue
        run.append(a)
    say = (lambda s: None) if quiet else (lambda s: print(s, file=sys.stderr))
    for a, why in skipped.items():
        say(f"skipping {a}: {why}")
    if not run:
        raise RuntimeError(f"none of the agents {list(agents_)} can be imported: {skipped}")
    result: dict[str, Any] = {}

    def report(stage: Path, summary, records, episodes) -> None:
        say("checking the paper's claims")
        checks = claims(summary, episodes, skipped)
        figs = [f"figures/{a}.png" for a in run if (stage / "figures" / f"{a}.png").exists()]
        for extra in ("comparison", "mopso_pareto"):
            if (stage / "figures" / f"{extra}.png").exists():
                figs.append(f"figures/{extra}.png")
        text = paper_markdown(summary, checks, workers=workers, figures=figs)
        atomic_write_text(stage / "paper.md", text)
        atomic_write_text(
            stage / "paper.json",
            json.dumps({"checks": [c.__dict__ for c in checks], "thresholds": THRESHOLDS},
                       indent=2) + "\n",
        )
        result["checks"] = checks

    res = evaluate(
        run, "paper", seeds, out=out, steps=steps, workers=workers, skipped=skipped,
        progress=progress, animation=animation, report=report, resume=resume,
        fail_fast=fail_fast, say=say,
    )
    return res, result["checks"]


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command line of ``scripts/reproduce_paper.py`` (exit codes as ``harness.cli``)."""
    from harness.sweep import Interrupted, interrupts

    p = ArgumentParser(
        prog=prog, description=__doc__.split("\n\n")[0],
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--out", default="results/paper",
                   help="output folder (only files this tool wrote there are replaced)")
    p.add_argument("--seeds", default=DEFAULT_SEEDS, help="seeds: '0-2' or '0,3,5'")
    p.add_argument("--steps", type=int, default=None, help="cut the lap short (steps)")
    p.add_argument("--workers", type=int, default=2, help="episodes run in parallel")
    p.add_argument("--agents", nargs="+", default=list(DEFAULT_AGENTS),
                   help="controllers to run (the paper's three plus the tracker reference)")
    p.add_argument("--max-episodes", type=int, default=None,
                   help="refuse to start more episodes than this (default: 1000)")
    p.add_argument("--resume", action="store_true",
                   help="reuse the finished episodes in --out, run only the rest")
    p.add_argument("--fail-fast", action="store_true", help="stop at the first failed episode")
    p.add_argument("--gif", action="store_true", help="animate one episode per agent")
    p.add_argument("--quiet", action="store_true", help="no progress bars, no printed table")
    try:
        with interrupts():
            args = p.parse_args(None if argv is None else list(argv))
            import agents

            bad = [a for a in args.agents if a not in agents.available()]
            if bad:
                p.error(f"unknown agent(s) {bad}; valid: {', '.join(agents.available())}")
            seeds = check_run_args(p, args, n_agents=len(args.agents))
            try:
                folder = OutputFolder(args.out)
                res, checks = reproduce(
                    folder, seeds=seeds, steps=args.steps, workers=args.workers,
                    agents_=args.agents, progress=not args.quiet and sys.stderr.isatty(),
                    animation="gif" if args.gif else None, quiet=args.quiet,
                    resume=args.resume, fail_fast=args.fail_fast,
                )
            except OutputError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            except OSError as exc:
                print(f"error: writing to {args.out!r} failed: {exc}; the episodes that "
                      "finished are kept (run again with --resume)", file=sys.stderr)
                return 1
            finally:
                if "folder" in locals():
                    folder.close()
    except Interrupted as exc:
        print(f"interrupted by {exc}; episodes that finished are kept in --out (run again "
              "with --resume)", file=sys.stderr)
        return exc.exit_code
    if res.interrupted is not None:
        print(f"interrupted by {res.interrupted}: {res.finished + res.reused} of {res.planned} "
              f"episodes finished; paper.md of those written to {str(res.out)!r}; run again "
              "with --resume to finish", file=sys.stderr)
        return res.exit_code
    if not args.quiet:
        for c in checks:
            print(f"[{c.verdict}] {c.claim}: {c.measured}")
        print(f"wrote {Path(args.out) / 'paper.md'}", file=sys.stderr)
    if res.failed:
        print(f"error: {res.failed} episode(s) failed (see {str(res.out / 'summary.md')!r})",
              file=sys.stderr)
    return res.exit_code
