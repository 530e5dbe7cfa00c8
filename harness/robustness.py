"""The robustness report of a sweep over one disturbance or reset-noise level.

:func:`robustness_markdown` / :func:`harness.suite_report.rows_csv` render the per-(agent,
level) rows of :func:`harness.suite_report.agent_rows`; :func:`robustness_figure` draws the
success rate (with its Wilson interval as error bars) and the worst robot's settled RMSE (mean
over episodes, worst as a dashed line) against the level, one line per controller.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from harness.criteria import DEFAULT_CRITERIA, SuccessCriteria
from harness.suite_report import fmt, fmt_level

__all__ = ["ROBUSTNESS_COLUMNS", "robustness_figure", "robustness_markdown", "robustness_rows"]

ROBUSTNESS_COLUMNS = (
    "agent", "level", "episodes", "errors", "successes", "success_rate", "ci_low", "ci_high",
    "mean_worst_settled_rmse_m", "worst_settled_rmse_m", "contacts", "robot_contacts",
    "obstacle_contacts", "longest_standstill_s", "failed_contact", "failed_standstill",
    "failed_rmse",
)
"""Columns of ``robustness.csv`` (``level`` is the value of the swept field)."""


def robustness_rows(rows: Sequence[Mapping[str, Any]], field: str) -> list[dict[str, Any]]:
    """The robustness columns of :func:`harness.suite_report.agent_rows`, the field named."""
    return [{"field": field, **{k: r[k] for k in ROBUSTNESS_COLUMNS}} for r in rows]


def robustness_markdown(rows: Sequence[Mapping[str, Any]], *, field: str,
                        setting: Mapping[str, Any],
                        criteria: SuccessCriteria = DEFAULT_CRITERIA,
                        confidence: float = 0.95) -> str:
    """``robustness.md``: per agent and level, success rate with interval, RMSE, contacts."""
    pct = f"{confidence:.0%}"
    header = ["agent", field, "episodes", f"success rate [{pct} CI]",
              "worst-robot settled RMSE mean [m]", "worst [m]", "contacts",
              "longest standstill [s]", "errors"]
    body = []
    for r in rows:
        rate = "-" if not r["episodes"] else (
            f"{r['success_rate'] * 100:.1f} % [{r['ci_low'] * 100:.1f}, {r['ci_high'] * 100:.1f}]")
        body.append([r["agent"], fmt_level(r["level"]), str(r["episodes"]), rate,
                     fmt(r["mean_worst_settled_rmse_m"]), fmt(r["worst_settled_rmse_m"]),
                     str(r["contacts"]), fmt(r["longest_standstill_s"], 1), str(r["errors"])])
    lines = [f"# Robustness to `{field}`", ""]
    lines += [f"- {k}: {v}" for k, v in setting.items()]
    lines += [
        "",
        f"Success: {criteria.describe()}. Rates over finished episodes (scenarios x seeds) "
        f"with the {pct} Wilson score interval; RMSE: the worst robot's settled RMSE of each "
        "episode, its mean and its worst over episodes; contacts summed over episodes.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" for _ in header) + "|",
        *("| " + " | ".join(b) + " |" for b in body),
    ]
    return "\n".join(lines) + "\n"


def robustness_figure(rows: Sequence[Mapping[str, Any]], *, field: str,
                      criteria: SuccessCriteria = DEFAULT_CRITERIA, confidence: float = 0.95):
    """Success rate and settled RMSE against the level of ``field``, one line per controller."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from robotenv.rendering import COLORS

    fig = Figure(figsize=(11.0, 4.2), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax_s, ax_r = fig.subplots(1, 2)
    agents = list(dict.fromkeys(r["agent"] for r in rows))
    levels = sorted({float(r["level"]) for r in rows})
    span = (levels[-1] - levels[0]) or 1.0
    for k, agent in enumerate(agents):
        mine = sorted((r for r in rows if r["agent"] == agent and r["episodes"]),
                      key=lambda r: float(r["level"]))
        if not mine:
            continue
        # a small sideways offset per agent so that overlapping error bars stay readable
        x = [float(r["level"]) + (k - (len(agents) - 1) / 2) * 0.012 * span for r in mine]
        rate = [100 * r["success_rate"] for r in mine]
        err = [[100 * (r["success_rate"] - r["ci_low"]) for r in mine],
               [100 * (r["ci_high"] - r["success_rate"]) for r in mine]]
        color = COLORS[k % len(COLORS)]
        ax_s.errorbar(x, rate, yerr=err, marker="o", capsize=3, color=color, label=agent)
        mean = [r["mean_worst_settled_rmse_m"] for r in mine]
        worst = [r["worst_settled_rmse_m"] for r in mine]
        ax_r.plot(x, mean, marker="o", color=color, label=f"{agent} mean")
        if any(math.isfinite(w) for w in worst):
            ax_r.plot(x, worst, ls="--", marker=".", color=color, alpha=0.6,
                      label=f"{agent} worst")
    ax_s.set_xlabel(field)
    ax_s.set_ylabel(f"success rate [%] ({confidence:.0%} Wilson interval)")
    ax_s.set_ylim(-3, 103)
    ax_s.grid(alpha=0.3)
    ax_s.legend(fontsize=8)
    ax_s.set_title("(a) episodes that succeed")
    ax_r.axhline(criteria.max_settled_rmse_m, color="0.4", lw=0.8, ls=":",
                 label=f"threshold {criteria.max_settled_rmse_m:g} m")
    ax_r.set_xlabel(field)
    ax_r.set_ylabel("worst robot's settled RMSE [m]")
    ax_r.set_yscale("log")
    ax_r.grid(alpha=0.3, which="both")
    ax_r.legend(fontsize=7, ncol=2)
    ax_r.set_title("(b) tracking: mean (solid), worst (dashed)")
    for ax in (ax_s, ax_r):
        ax.set_xticks(levels)
        ax.set_xticklabels([f"{v:g}" for v in levels])
    return fig
