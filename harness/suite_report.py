"""Tables of an evaluation over many scenarios: per episode, per scenario, per agent (and level).

Pure functions of per-episode records (:func:`episode_record`, :func:`failure_record`): the
success of each episode is decided by :class:`harness.criteria.SuccessCriteria` and rates carry
a Wilson score interval (:func:`harness.criteria.wilson_interval`). ``suite.md`` and
``suite.csv`` are written from :func:`scenario_rows` and :func:`agent_rows`; the robustness
table of a sweep (:mod:`harness.robustness`) is :func:`agent_rows` with one row per level.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

from harness.criteria import CAUSES, DEFAULT_CRITERIA, SuccessCriteria, wilson_interval
from harness.report import finite_or_none
from harness.stats import cluster_rate_ci
from robotenv import metrics
from robotenv.metrics import Episode

__all__ = [
    "agent_rows",
    "agent_table",
    "episode_record",
    "failure_record",
    "fmt",
    "fmt_level",
    "rows_csv",
    "scenario_rows",
    "scenario_table",
    "suite_markdown",
]


def episode_record(ep: Episode, *, level: Any = None, criteria: SuccessCriteria =
                   DEFAULT_CRITERIA, settling_time: float | None = None) -> dict[str, Any]:
    """One finished episode: its scenario, agent, seed, sweep level and verdict."""
    v = criteria.judge(ep, settling_time)
    return {
        "scenario": ep.scenario, "robots": ep.n_robots, "obstacles": int(len(ep.obstacles)),
        "agent": ep.agent, "seed": int(ep.seed), "level": level, "status": "ok", "error": "",
        "success": v.success, "causes": ";".join(v.causes), "contacts": v.contacts,
        "robot_contacts": v.robot_contacts, "obstacle_contacts": v.obstacle_contacts,
        "longest_standstill_s": v.longest_standstill_s,
        "worst_settled_rmse_m": v.worst_settled_rmse_m, "settling_time_s": v.settling_time_s,
        "settled_rmse_bound_m": metrics.tracking_rmse_bound(ep, v.settling_time_s),
    }


def failure_record(*, scenario: str, agent: str, seed: int, error: str, level: Any = None,
                   robots: int | None = None, obstacles: int | None = None) -> dict[str, Any]:
    """One episode that raised an error (it has no verdict and is left out of the rates)."""
    return {"scenario": scenario, "robots": robots, "obstacles": obstacles, "agent": agent,
            "seed": int(seed), "level": level, "status": "failed", "error": error}


def _ordered(values: Sequence[Any], order: Sequence[Any] | None) -> list[Any]:
    seen = list(dict.fromkeys(values))
    if not order:
        return seen
    rank = {v: i for i, v in enumerate(order)}
    return sorted(seen, key=lambda v: (rank.get(v, len(rank)), seen.index(v)))


def _group(records: Sequence[Mapping[str, Any]], keys: Sequence[str],
           orders: Mapping[str, Sequence[Any]]) -> list[tuple[tuple, list[Mapping[str, Any]]]]:
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    ranks = {k: {v: i for i, v in enumerate(_ordered([r[k] for r in records], orders.get(k)))}
             for k in keys}
    return sorted(groups.items(), key=lambda kv: tuple(ranks[k][v] for k, v in zip(keys, kv[0],
                                                                                      strict=True)))


def _finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def scenario_rows(records: Sequence[Mapping[str, Any]], *,
                  scenario_order: Sequence[str] | None = None,
                  agent_order: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """One row per (level, scenario, agent) over its seeds.

    ``successes`` of ``episodes`` (finished ones; ``errors`` counts the others), ``contacts``
    summed, ``longest_standstill_s`` and ``worst_settled_rmse_m`` the worst over seeds,
    ``mean_worst_settled_rmse_m`` the mean over seeds of the worst robot's settled RMSE,
    ``settled_rmse_bound_m`` the largest over seeds of the least worst-robot RMSE the safety
    limits allow (:func:`robotenv.metrics.tracking_rmse_bound`; from the leaders alone).
    """
    rows = []
    orders = {"scenario": scenario_order or [], "agent": agent_order or []}
    for (level, scenario, agent), recs in _group(records, ("level", "scenario", "agent"),
                                                 orders):
        ok = [r for r in recs if r["status"] == "ok"]
        rmse = _finite(r["worst_settled_rmse_m"] for r in ok)
        bound = _finite(r.get("settled_rmse_bound_m") for r in ok)
        rows.append({
            "level": level, "scenario": scenario, "robots": recs[0].get("robots"),
            "obstacles": recs[0].get("obstacles"), "agent": agent, "episodes": len(ok),
            "errors": len(recs) - len(ok), "successes": sum(bool(r["success"]) for r in ok),
            "contacts": sum(int(r["contacts"]) for r in ok),
            "longest_standstill_s": max((float(r["longest_standstill_s"]) for r in ok),
                                        default=math.nan),
            "worst_settled_rmse_m": max(rmse) if rmse else math.nan,
            "mean_worst_settled_rmse_m": sum(rmse) / len(rmse) if rmse else math.nan,
            "settled_rmse_bound_m": max(bound) if bound else math.nan,
            "causes": ";".join(sorted({c for r in ok for c in r["causes"].split(";") if c},
                                      key=CAUSES.index)),
        })
    return rows


def agent_rows(records: Sequence[Mapping[str, Any]], *, agent_order: Sequence[str] | None = None,
               confidence: float = 0.95) -> list[dict[str, Any]]:
    """One row per (agent, level) over all scenarios and seeds: the success rate and its causes.

    ``success_rate`` is successes / finished episodes with the Wilson score interval
    ``ci_low``-``ci_high`` at ``confidence`` (episodes treated as independent trials) and
    ``scenario_ci_low``-``scenario_ci_high``, a bootstrap interval that resamples whole
    scenarios (:func:`harness.stats.cluster_rate_ci`; seeds of a scenario are correlated);
    ``failed_<cause>`` counts episodes failing for each cause (one episode may count under
    several); ``errors`` episodes that raised (not in the rate).
    """
    rows = []
    for (agent, level), recs in _group(records, ("agent", "level"),
                                       {"agent": agent_order or []}):
        ok = [r for r in recs if r["status"] == "ok"]
        k, n = sum(bool(r["success"]) for r in ok), len(ok)
        lo, hi = wilson_interval(k, n, confidence)
        per = {}
        for r in ok:
            c = per.setdefault(r["scenario"], [0, 0])
            c[0] += bool(r["success"])
            c[1] += 1
        clo, chi = cluster_rate_ci([c[0] for c in per.values()], [c[1] for c in per.values()],
                                   level=confidence)
        rmse = _finite(r["worst_settled_rmse_m"] for r in ok)
        row = {
            "agent": agent, "level": level, "episodes": n, "errors": len(recs) - n,
            "successes": k, "success_rate": k / n if n else math.nan, "ci_low": lo,
            "ci_high": hi, "scenario_ci_low": clo, "scenario_ci_high": chi,
            "scenarios": len(per), "contacts": sum(int(r["contacts"]) for r in ok),
            "robot_contacts": sum(int(r["robot_contacts"]) for r in ok),
            "obstacle_contacts": sum(int(r["obstacle_contacts"]) for r in ok),
            "longest_standstill_s": max((float(r["longest_standstill_s"]) for r in ok),
                                        default=math.nan),
            "mean_worst_settled_rmse_m": sum(rmse) / len(rmse) if rmse else math.nan,
            "worst_settled_rmse_m": max(rmse) if rmse else math.nan,
        }
        for c in CAUSES:
            row[f"failed_{c}"] = sum(c in r["causes"].split(";") for r in ok)
        rows.append(row)
    return rows


def fmt(x: Any, digits: int = 3) -> str:
    """A table cell: numbers rounded, None/NaN as ``-``."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return "-" if not math.isfinite(x) else f"{x:.{digits}f}"
    return str(x)


def fmt_level(level: Any) -> str:
    """A sweep level as given (``0.01``, ``2``), ``-`` without a sweep."""
    if level is None:
        return "-"
    return f"{level:g}" if isinstance(level, float) else str(level)


def _level_label(field: str | None, level: Any) -> str:
    return "-" if level is None else f"{field}={level}" if field else str(level)


def _md(header: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
            *("| " + " | ".join(r) + " |" for r in body)]


def agent_table(rows: Sequence[Mapping[str, Any]], *, field: str | None = None,
                confidence: float = 0.95) -> str:
    """The per-agent summary as a markdown table (a level column when there is a sweep)."""
    sweep = any(r["level"] is not None for r in rows)
    pct = f"{confidence:.0%}"
    header = ["agent", *([field or "level"] if sweep else []), "episodes", "success",
              f"success rate [{pct} CI]", f"[{pct} CI, scenarios resampled]", "contacts",
              "longest standstill [s]",
              "worst-robot settled RMSE mean / worst [m]",
              *(f"failed: {c}" for c in CAUSES), "errors"]
    body = []
    for r in rows:
        body.append([
            r["agent"], *([fmt_level(r["level"])] if sweep else []), str(r["episodes"]),
            f"{r['successes']}/{r['episodes']}",
            f"{fmt(r['success_rate'] * 100 if r['episodes'] else None, 1)} % "
            f"[{r['ci_low'] * 100:.1f}, {r['ci_high'] * 100:.1f}]",
            _pct_interval(r.get("scenario_ci_low"), r.get("scenario_ci_high")),
            str(r["contacts"]), fmt(r["longest_standstill_s"], 1),
            f"{fmt(r['mean_worst_settled_rmse_m'])} / {fmt(r['worst_settled_rmse_m'])}",
            *(str(r[f"failed_{c}"]) for c in CAUSES), str(r["errors"]),
        ])
    return "\n".join(_md(header, body))


def _pct_interval(lo: Any, hi: Any) -> str:
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        return "-"
    return f"[{lo * 100:.1f}, {hi * 100:.1f}]"


def scenario_table(rows: Sequence[Mapping[str, Any]], *, field: str | None = None) -> str:
    """The per-scenario table in markdown: one row per (level, scenario, agent)."""
    sweep = any(r["level"] is not None for r in rows)
    header = [*([field or "level"] if sweep else []), "scenario", "robots", "obstacles", "agent",
              "success", "contacts", "longest standstill [s]", "worst-robot settled RMSE [m]",
              "RMSE bound [m]", "failed for"]
    body = [[*([fmt_level(r["level"])] if sweep else []), r["scenario"], fmt(r["robots"]),
             fmt(r["obstacles"]), r["agent"], f"{r['successes']}/{r['episodes']}"
             + (f" ({r['errors']} errors)" if r["errors"] else ""), str(r["contacts"]),
             fmt(r["longest_standstill_s"], 1), fmt(r["worst_settled_rmse_m"]),
             fmt(r.get("settled_rmse_bound_m")), r["causes"] or "-"] for r in rows]
    return "\n".join(_md(header, body))


def suite_markdown(*, title: str, setting: Mapping[str, Any], agents: Sequence[Mapping[str, Any]],
                   scenarios: Sequence[Mapping[str, Any]], failures: Sequence[Mapping[str, Any]],
                   criteria: SuccessCriteria = DEFAULT_CRITERIA, field: str | None = None,
                   confidence: float = 0.95) -> str:
    """``suite.md``: the definition, the per-agent summary, the per-scenario table, errors."""
    lines = [f"# {title}", ""]
    lines += [f"- {k}: {v}" for k, v in setting.items()]
    lines += [
        "",
        f"Success ({type(criteria).__name__} in `harness/criteria.py`): {criteria.describe()}.",
        f"Rates are over finished episodes (scenarios x seeds), with the {confidence:.0%} "
        "Wilson score interval (episodes counted as independent trials: scenarios are not "
        "weighted, and seeds of one scenario are correlated, so read the interval as a "
        "lower bound on the uncertainty) and a bootstrap interval that resamples whole "
        "scenarios with all their seeds (2000 resamples, seed 0; it says how much the rate "
        "rests on which scenarios were drawn). An episode may fail for several causes at once; "
        "errors (episodes that raised) are not in the rates.",
        "",
        "## Per agent",
        "",
        agent_table(agents, field=field, confidence=confidence),
        "",
        "## Per scenario",
        "",
        "Over the seeds of each scenario: successes / episodes, contacts summed, longest "
        "standstill and worst robot's settled RMSE the worst over seeds.",
        "",
        scenario_table(scenarios, field=field),
    ]
    if failures:
        lines += ["", "## Errors", ""]
        lines += [f"- `{f['agent']}` on `{f['scenario']}` seed {f['seed']}"
                  + (f" ({_level_label(field, f['level'])})" if f["level"] is not None else "")
                  + f": {f['error']}" for f in failures]
    return "\n".join(lines) + "\n"


def rows_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows as CSV (columns from the first row, then any new ones; NaN/None empty)."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys)
    for r in rows:
        r = finite_or_none(dict(r))
        w.writerow(["" if r.get(k) is None else repr(r[k]) if isinstance(r[k], float)
                    else r[k] for k in keys])
    return buf.getvalue()
