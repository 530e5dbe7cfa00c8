"""The summary of a sweep and its renderings: JSON-ready dict, markdown table, ``episodes.csv``.

Pure functions of the recorded episodes (and of the failures): the same episodes give the
same summary, whichever run, backend or order produced them. Every metric comes from
:mod:`robotenv.metrics`; this module only aggregates and formats.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from robotenv import metrics
from robotenv.metrics import Episode

__all__ = [
    "LONG_STANDSTILL_S",
    "SUMMARY_COLUMNS",
    "episodes_csv",
    "finite_or_none",
    "long_standstills",
    "summarize",
    "summary_markdown",
    "summary_table",
]

LONG_STANDSTILL_S = 3.0
"""A standstill at least this long [s] is counted in the summary (a robot that waits)."""


def finite_or_none(x: Any) -> Any:
    """JSON has no inf/NaN: write them as null (recursively)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Mapping):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
    if isinstance(x, np.generic):
        return finite_or_none(x.item())
    return x


def long_standstills(ep: Episode, min_duration: float = LONG_STANDSTILL_S) -> int:
    """Standstills of at least ``min_duration`` [s], over all robots.

    A standstill is as :func:`robotenv.metrics.standstills` defines it (at rest, or going
    nowhere over every averaging window); those that last ``min_duration`` or more count, and
    overlapping ones of one robot count once.
    """
    need = min_duration / ep.dt - 1e-9
    count = 0
    for runs in metrics.standstills(ep):
        end = -1
        for a, b in runs:  # sorted by start
            if b - a < need:
                continue
            if a >= end:
                count += 1
            end = max(end, b)
    return count


def _same_starts(episodes: Sequence[Episode]) -> bool:
    if len({ep.seed for ep in episodes}) < 2:
        return False
    p0, l0 = episodes[0].poses[0], episodes[0].leaders
    return all(
        ep.poses[0].shape == p0.shape and np.array_equal(ep.poses[0], p0)
        and ep.leaders.shape == l0.shape and np.array_equal(ep.leaders, l0)
        for ep in episodes
    )


def summarize(
    episodes: Sequence[Episode],
    *,
    labels: Sequence[str] | None = None,
    failures: Sequence[Mapping[str, Any]] = (),
    settling_time: float | None = None,
    skipped: Mapping[str, str] | None = None,
    other_episodes: int = 0,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The summary of a sweep and one metrics record per episode (failures included).

    Per agent (``labels[i]``, default ``episodes[i].agent``), over its finished seeds:
    ``rmse_m``, ``rmse_settled_m``, ``smoothness`` are means; ``collisions`` and
    ``constraint_violations`` sums; ``min_robot_distance_m`` and ``min_obstacle_clearance_m`` the
    smallest over seeds (worst case); ``step_ms`` the median, 95th percentile and maximum of all
    steps of all seeds pooled; ``long_standstills`` the number of standstills of at least
    :data:`LONG_STANDSTILL_S`. ``stats`` gives mean, std and worst of every metric, ``robots``
    the per-robot detail. Failed episodes (``failures``: ``agent``, ``seed``, ``error``) are
    counted per agent and listed under ``failed``. The order of ``episodes`` is kept: pass them
    sorted for a deterministic summary. Non-finite numbers are ``null``.
    """
    labels = list(labels) if labels is not None else [ep.agent for ep in episodes]
    records = []
    for ep, label in zip(episodes, labels, strict=True):
        rec = metrics.episode_metrics(ep, settling_time=settling_time)
        rec["agent"] = label
        rec["long_standstills"] = long_standstills(ep)
        records.append({"agent": label, "scenario": rec["scenario"], "seed": rec["seed"],
                        "steps": rec["steps"], "status": "ok", "error": "", **rec})
    by_agent: dict[str, list[int]] = {}
    for i, label in enumerate(labels):
        by_agent.setdefault(label, []).append(i)
    failed: dict[str, list[dict[str, Any]]] = {}
    for f in failures:
        failed.setdefault(str(f["agent"]), []).append(
            {"seed": int(f["seed"]), "error": str(f["error"])})
    seeds = sorted({ep.seed for ep in episodes} | {int(f["seed"]) for f in failures})
    first = episodes[0] if episodes else None
    out: dict[str, Any] = {
        "scenario": first.scenario if first else (str(failures[0].get("scenario", ""))
                                                  if failures else ""),
        "seeds": seeds,
        "steps": first.n_steps if first else (int(failures[0].get("steps", 0))
                                              if failures else 0),
        "dt": first.dt if first else None,
        "settling_time_s": records[0]["settling_time_s"] if records else None,
        "episodes": len(episodes),
        "failed_episodes": sum(len(v) for v in failed.values()),
        "same_starts": _same_starts(episodes),
        "long_standstill_s": LONG_STANDSTILL_S,
        "agents": {},
    }
    for name, idx in by_agent.items():
        recs = [records[i] for i in idx]
        agg = metrics.aggregate(recs)
        st = metrics.step_times([episodes[i] for i in idx])
        s = agg["stats"]
        out["agents"][name] = {
            "episodes": len(idx),
            "failed": len(failed.get(name, [])),
            "rmse_m": s["rmse_m"]["mean"],
            "rmse_settled_m": s["rmse_settled_m"]["mean"],
            "collisions": int(s["collisions"]["worst"]),
            "min_robot_distance_m": s["min_robot_distance_m"]["worst"],
            "min_obstacle_clearance_m": s["min_obstacle_clearance_m"]["worst"],
            "constraint_violations": int(s["constraint_violations"]["worst"]),
            "smoothness": s["smoothness"]["mean"],
            "step_ms": {"median": st.median, "p95": st.p95, "max": st.max, "mean": st.mean},
            "max_error_settled_m": s["max_error_settled_m"]["worst"],
            "robot_collisions": int(s["robot_collisions"]["worst"]),
            "obstacle_collisions": int(s["obstacle_collisions"]["worst"]),
            "near_misses": int(s["near_misses"]["worst"]),
            "applied_violations": int(s["applied_violations"]["worst"]),
            "worst_wheel_excess": s["worst_wheel_excess"]["worst"],
            "worst_omega_excess": s["worst_omega_excess"]["worst"],
            "omega_tv": s["omega_tv"]["mean"],
            "cost": s["cost"]["mean"],
            "realtime_margin": st.margin,
            "deadline_misses": st.deadline_misses,
            "longest_standstill_s": s["longest_standstill_s"]["worst"],
            "long_standstills": int(sum(r["long_standstills"] for r in recs)),
            "crossing_standstill_s": s["crossing_standstill_s"]["worst"],
            "crossing_min_speed_ratio": s["crossing_min_speed_ratio"]["worst"],
            "crossing_max_path_deviation_m": s["crossing_max_path_deviation_m"]["worst"],
            "seeds": [episodes[i].seed for i in idx],
            "stats": s,
            "robots": agg["robots"],
        }
    if failed:
        out["failed"] = failed
        for f in failures:
            records.append({"agent": str(f["agent"]), "scenario": str(f.get("scenario", "")),
                            "seed": int(f["seed"]), "steps": int(f.get("steps", 0)),
                            "status": "failed", "error": str(f["error"])})
    if other_episodes:
        out["other_episodes"] = int(other_episodes)
    if skipped:
        out["skipped"] = dict(skipped)
    return finite_or_none(out), records


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    if isinstance(x, float):
        if not math.isfinite(x):
            return "-"
        return f"{x:.{digits}g}" if abs(x) < 1e-3 and x != 0 else f"{x:.{digits}f}"
    return str(x)


SUMMARY_COLUMNS: tuple[tuple[str, str], ...] = (
    ("agent", "agent"),
    ("episodes", "episodes"),
    ("failed", "failed"),
    ("rmse_m", "RMSE [m]"),
    ("rmse_settled_m", "RMSE settled [m]"),
    ("max_error_settled_m", "max err settled [m]"),
    ("collisions", "collisions"),
    ("near_misses", "near misses"),
    ("min_robot_distance_m", "min robot dist [m]"),
    ("min_obstacle_clearance_m", "min obst clearance [m]"),
    ("constraint_violations", "violations"),
    ("smoothness", "mean abs du [m/s]"),
    ("omega_tv", "TV(omega) [rad/s]"),
    ("longest_standstill_s", "longest standstill [s]"),
    ("long_standstills", "standstills >= 3 s"),
    ("step_median", "step median [ms]"),
    ("step_p95", "step p95 [ms]"),
    ("step_max", "step max [ms]"),
    ("realtime_margin", "RT margin"),
    ("cost", "cost"),
)
"""The columns of :func:`summary_table`: summary key and header."""


def summary_table(summary: Mapping[str, Any]) -> str:
    """The summary as a markdown table, one row per agent."""
    head = "| " + " | ".join(h for _, h in SUMMARY_COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in SUMMARY_COLUMNS) + "|"
    rows = [head, sep]
    for name, a in summary["agents"].items():
        cells = []
        for key, _ in SUMMARY_COLUMNS:
            if key == "agent":
                cells.append(name)
            elif key.startswith("step_"):
                cells.append(_fmt(a["step_ms"][key[5:]], 2))
            else:
                cells.append(_fmt(a.get(key)))
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def summary_markdown(summary: Mapping[str, Any]) -> str:
    """``summary.md``: the table, what each column means, failures and notes."""
    settle = summary.get("settling_time_s")
    lines = [
        f"# Evaluation on `{summary['scenario']}`",
        "",
        f"Seeds {summary['seeds']}, {summary['steps']} steps of {summary['dt']} s each.",
        "",
        summary_table(summary),
        "",
    ]
    if summary.get("same_starts"):
        lines += [
            "Every seed started from the same poses and leader phases (no reset noise: "
            "`--start-noise`, `--heading-noise`, `--phase-noise` were 0), so the seeds varied "
            "only the controllers' own randomness (and any noise the scenario's disturbances "
            "draw); a deterministic controller runs the same episode for every seed.",
            "",
        ]
    lines += [
        "Columns (defined in `robotenv.metrics`; aggregated over seeds):",
        "",
        "- RMSE: root-mean-square distance to the own leader over all robots and steps (mean "
        "over seeds); *settled*: only samples after "
        f"{_fmt(settle, 2)} s (10 % of the episode by default); max err settled: worst case.",
        "- failed: episodes that raised an error (listed below; not in the other columns).",
        "- collisions: contact events (robot pairs and robot-obstacle), summed over seeds; near "
        "misses: runs below the safety distance / obstacle margin that never touched.",
        "- min robot dist: smallest centre-to-centre distance; min obst clearance: smallest air "
        "gap between a robot body and an obstacle (negative: overlap); both worst over seeds.",
        "- violations: (step, robot) pairs where the *requested* wheel speeds exceed "
        "|v| <= vmax or |omega| <= wmax (summed over seeds).",
        "- mean abs du: mean |u_k - u_(k-1)| of the applied wheel speeds; TV(omega): total "
        "variation of the angular rate per robot (both: mean over seeds; lower is smoother).",
        "- longest standstill: the longest time any robot stood still (applied speed below "
        f"{metrics.DEFAULT_STANDSTILL_SPEED:g} m/s, or net displacement below that speed "
        f"over every {metrics.DEFAULT_STANDSTILL_AVERAGING:g} s window), worst over seeds; "
        "standstills >= "
        f"{summary.get('long_standstill_s', LONG_STANDSTILL_S):g} s: how many such waits, "
        "over all robots and seeds.",
        "- step: controller time per step, all steps of all seeds pooled; RT margin: "
        "1 - max / dt.",
        "- cost: closed-loop cost, the negated sum of the environment's rewards over robots and "
        "steps (mean over seeds).",
    ]
    if summary.get("failed"):
        lines += ["", "Failed episodes:", ""]
        for name, fails in summary["failed"].items():
            lines += [f"- `{name}` seed {f['seed']}: {f['error']}" for f in fails]
    if summary.get("other_episodes"):
        lines += ["", f"The folder holds {summary['other_episodes']} more episode record(s) of "
                  "other scenarios, steps, reset options or code versions; they are kept, not "
                  "summarized here."]
    if summary.get("skipped"):
        lines += ["", "Skipped agents:", ""]
        lines += [f"- `{k}`: {v}" for k, v in summary["skipped"].items()]
    return "\n".join(lines) + "\n"


_FIRST = ("agent", "scenario", "seed", "steps", "status", "error")


def episodes_csv(records: Sequence[Mapping[str, Any]]) -> str:
    """``episodes.csv``: one row per episode (status first), scalars then per-robot columns."""
    if not records:
        return ",".join(_FIRST) + "\n"
    records = [finite_or_none(r) for r in records]
    scalar_keys = list(_FIRST)
    robot_keys: list[str] = []
    for rec in records:
        scalar_keys += [k for k in rec if k != "robots" and k not in scalar_keys]
        for r, d in rec.get("robots", {}).items():
            robot_keys += [f"{r}.{k}" for k in d if f"{r}.{k}" not in robot_keys]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(scalar_keys + robot_keys)
    for rec in records:
        row = [rec.get(k, "") for k in scalar_keys]
        robots = rec.get("robots", {})
        for rk in robot_keys:
            r, k = rk.split(".", 1)
            row.append(robots.get(r, {}).get(k, ""))
        w.writerow(["" if v is None else repr(v) if isinstance(v, float) else v for v in row])
    return buf.getvalue()
