"""Reproduce the paper: its controllers in two variants, Table 1 and each claim with intervals.

Merabti, Belarbi & Bouchachi, "Single and Multi Objective Predictive Control of Mobile Robots".
``python scripts/reproduce_paper.py --out results/paper`` (also ``make evaluate`` and
``python scripts/evaluate.py --paper``) runs PSO-NMPC, MOPSO-NMPC and WS-MOMPC in both variants
(``pso``, ``mopso``, ``ws``: the project's controllers; ``pso:paper``, ``mopso:paper``,
``ws:paper``: the paper's formulation, ``docs/variants.md``), plus the Kanayama tracker as a
reference row, on one scenario (``paper`` by default) in several *situations*: the nominal one
(seed 0, no noise) and one per seed of ``--seeds`` with the start position, start heading and
leader phases perturbed (:class:`Situations`). The episodes go to ``<out>/nominal`` and
``<out>/noisy`` (each a harness output folder: summary, figures, episode records, ``--resume``);
``<out>/paper.md`` and ``<out>/paper.json`` hold the claims.

Every claim is measured per variant on all the episodes of its controllers. A check reduces
each episode to one number (or a yes/no), takes a statistic over the episodes (mean, worst case
or rate), and compares its 95 % interval (:func:`bootstrap_ci` over episodes, or
:func:`wilson_interval` for rates) with a threshold fixed in :class:`Thresholds`: the verdict
(:func:`verdict`) is "holds" only when the whole interval is on the claim's side, "does not
hold" when it is wholly on the other, and "inconclusive" otherwise (also when nothing could be
measured). What each verdict rests on (the coordination rule above all, since the default
variants' rules were built to produce the paper's crossing behaviour) is named next to it.
"""

from __future__ import annotations

import ast
import inspect
import json
import math
import os
import sys
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from harness.args import ArgumentParser, DefaultsHelpFormatter, agent_class, check_run_args
from harness.evaluation import RunResult, evaluate
from harness.report import summary_table
from harness.runner import EpisodeTask
from harness.stats import VERDICTS, bootstrap_ci, statistic, verdict, wilson_interval
from harness.storage import OutputError, OutputFolder, check_free, episode_key, key_id
from robotenv import metrics
from robotenv.metrics import Episode
from robotenv.scenario import MAX_MAGNITUDE, Scenario, get_scenario

__all__ = [
    "DEFAULT_AGENTS",
    "PAPER_AGENTS",
    "THRESHOLDS",
    "VARIANTS",
    "VERDICTS",
    "Check",
    "Measure",
    "Situations",
    "Thresholds",
    "agent_name",
    "bootstrap_ci",
    "claims",
    "main",
    "measures",
    "paper_json",
    "paper_markdown",
    "reproduce",
    "verdict",
    "wilson_interval",
]

PAPER_AGENTS = ("pso", "mopso", "ws")
"""The paper's controllers, in its order (the names of their default variants)."""
VARIANTS = ("default", "paper")
"""The variants every claim is measured for: the project's controllers and the paper's."""
REFERENCE = "tracker"
"""The reference row (no avoidance; in Table 1 and the metrics, not in the claims)."""
LABELS = {"pso": "PSO-NMPC", "mopso": "MOPSO-NMPC", "ws": "WS-MOMPC", "tracker": "Kanayama"}
"""Names as the paper prints them."""
TABLE1_MS = {"pso": ("<", 4.0), "mopso": ("<=", 11.0), "ws": ("<", 12.0)}
"""Table 1 of the paper: computation time per step [ms]."""
DEFAULT_SEEDS = "1-10"
"""Seeds of the perturbed situations (the nominal one always runs with seed 0)."""


def agent_name(base: str, variant: str) -> str:
    """The agent name of ``base`` in ``variant``: ``"mopso"`` or ``"mopso:paper"``."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    return base if variant == "default" else f"{base}:{variant}"


DEFAULT_AGENTS = (*(agent_name(a, v) for v in VARIANTS for a in PAPER_AGENTS), REFERENCE)
"""What ``reproduce_paper.py`` runs by default: both variants of the three, and the tracker."""


def _split(agent: str) -> tuple[str, str]:
    base, _, var = agent.partition(":")
    return base, var or "default"


def label(agent: str) -> str:
    """``"MOPSO-NMPC"`` or ``"MOPSO-NMPC (paper)"``."""
    base, var = _split(agent)
    text = LABELS.get(base, base)
    return text if var == "default" else f"{text} ({var})"


def _field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass, read from its source (one place for the why)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    out: dict[str, str] = {}
    for a, b in zip(body, body[1:], strict=False):
        if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                and isinstance(b.value.value, str)):
            out[a.target.id] = " ".join(b.value.value.split())
    return out


# --- what is measured, fixed before any result ---------------------------------------------
@dataclass(frozen=True)
class Thresholds:
    """The thresholds of the checks, each from the paper's words or a physical quantity.

    Nothing here was chosen from results. Quantities of the scenario itself (the safety
    distance, two body radii for contact, the sampling time) are read from the episodes.
    """

    track_rmse_m: float = 0.05
    """"Good tracking": the settled RMSE beyond the error the obstacles and the other robot
    force (metrics.unforced_tracking_rmse), averaged over episodes, at most the paper
    scenario's obstacle margin, 0.05 m, the smallest distance the scenario itself treats as
    significant (the value in use before issue 11, not re-tuned since)."""
    obstacle_gap_m: float = 0.0
    """"Avoid all fixed obstacles": the smallest air gap between a robot body and an obstacle
    above 0 (no contact), judged on the worst episode, not the mean."""
    slow_ratio: float = 0.5
    """"Avoids it by decreasing its velocity" / "continues its tracking": in a crossing window
    the yielding robot's 1-s mean speed drops below half its leader's, the other robot's never
    does. A halving is the plainest reading of a visible slowdown; the paper gives no number."""
    reverse_tol_m: float = 0.01
    """"Slows down" is not "drives backwards": the yielding robot drives at most 1 cm backwards
    in a crossing window (an eighth of its 0.08 m body radius, below what a plot shows)."""
    deviate_m: float = 0.08
    """"Each robot avoids the collision with the other" (WS-MOMPC): both robots leave their own
    path by more than the body radius, 0.08 m, so that the body itself moves off the path."""
    behaviour_rate: float = 0.5
    """A behaviour the paper reports from its one run ("it is observed that ...") holds when it
    happens in more than half of the situations (the Wilson interval of the rate above 0.5):
    the paper presents its run as the typical outcome, not as one of several."""
    smoother: float = 0.0
    """"More stable": the paired difference PSO-NMPC minus MOPSO-NMPC (same situation) of
    TV(omega), and of the mean wheel-speed change, above 0; the paper gives no magnitude."""
    faster_ms: float = 0.0
    """"PSO-NMPC outperforms the other algorithms": the paired difference of the median step
    times (other minus PSO-NMPC) above 0 ms; the paper's hardware is unknown, so only the
    ordering of Table 1 is tested, not its bounds."""
    constraint_requests: int = 0
    """"The constraints on the control signals are always satisfied": no requested wheel
    speed or angular rate beyond eqs. (15)-(16) (tolerance metrics.CONSTRAINT_TOL) in any
    episode (the worst episode)."""
    recovery_target_s: float = 5.0
    """Not a claim of the paper: the project's target for the return after a detour (issue 11,
    item 5: tracking error from 0.1 m back below 0.01 m), reported beside the recovery times."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise ValueError(f"Thresholds.{f.name} must be a finite number >= 0, got {v!r}")
        if not 0 < self.slow_ratio < 1:
            raise ValueError(f"Thresholds.slow_ratio must be in (0, 1), got {self.slow_ratio!r}")
        if not 0 < self.behaviour_rate < 1:
            raise ValueError("Thresholds.behaviour_rate must be in (0, 1), got "
                             f"{self.behaviour_rate!r}")

    @classmethod
    def rationale(cls) -> dict[str, str]:
        """Each field's docstring: why the threshold is what it is."""
        return _field_docs(cls)


THRESHOLDS = Thresholds()
"""The thresholds in use."""


@dataclass(frozen=True)
class Situations:
    """How the episodes of a claim vary the situation (``env.reset`` options).

    The nominal situation is the scenario as given (seed :attr:`nominal_seed`, no noise); every
    other seed draws its own start offsets and leader phases at the levels below.
    """

    start_noise: float = 0.05
    """Std of the Gaussian offset of each start position [m] (over half a body radius)."""
    heading_noise: float = 0.3
    """Half-width of the uniform offset of each start heading [rad] (about 17 degrees)."""
    phase_noise: float = 0.2
    """Half-width of the uniform offset of each leader's phase [rad]; on ``paper`` it moves the
    meeting by up to 10 s and keeps the leaders' closest approach below 0.18 m, so the
    crossing stays a conflict (closer than the 0.3 m safety distance)."""
    nominal_seed: int = 0
    """Seed of the nominal episode (optimizer draws only)."""

    def __post_init__(self) -> None:
        for name in ("start_noise", "heading_noise", "phase_noise"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not 0 <= v <= MAX_MAGNITUDE:
                raise ValueError(f"Situations.{name} must be a finite number >= 0 (at most "
                                 f"{MAX_MAGNITUDE:g}), got {v!r}")
        if isinstance(self.nominal_seed, bool) or not isinstance(self.nominal_seed, int) \
                or self.nominal_seed < 0:
            raise ValueError(f"Situations.nominal_seed must be an int >= 0, got "
                             f"{self.nominal_seed!r}")

    @property
    def reset_options(self) -> dict[str, float]:
        """The ``env.reset`` options of the perturbed situations."""
        return {"start_noise": float(self.start_noise), "heading_noise": float(self.heading_noise),
                "phase_noise": float(self.phase_noise)}


BOOTSTRAP = {"resamples": 2000, "seed": 0, "level": 0.95,
             "method": "percentile (order statistics of the resampled statistic)"}
"""How :func:`harness.stats.bootstrap_ci` is called for every check."""


# --- the checks ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Check:
    """One claim of the paper, measured for one variant."""

    claim: str
    """The claim, as the paper makes it."""
    variant: str
    """``"default"`` or ``"paper"``: which variant of the controllers was measured."""
    verdict: str
    """One of :data:`VERDICTS`."""
    measured: str
    """What was measured, with numbers (or why nothing could be)."""
    n: int
    """Episodes the verdict rests on (pairs for a comparison; 0 when nothing was measured)."""
    value: float | None = None
    """The statistic (``None`` when nothing was measured)."""
    ci95: tuple[float, float] | None = None
    """Its 95 % interval over episodes (bootstrap, or Wilson for a rate)."""
    statistic: str = ""
    """What :attr:`value` is: ``"mean"``, ``"min"``/``"max"`` (the worst episode), ``"rate"``,
    ``"mean paired difference"``."""
    op: str = ""
    """The claim's side: ``value op threshold`` holds."""
    threshold: float | None = None
    """The threshold (:class:`Thresholds`, or a quantity of the scenario)."""
    unit: str = ""
    """Unit of :attr:`value`."""
    agents: tuple[str, ...] = ()
    """The agents measured."""
    rests_on: str = ""
    """The design choices of those agents that the verdict rests on."""
    details: Mapping[str, Any] = field(default_factory=dict)
    """Further measures behind the verdict, each ``{"value", "ci95", "n", "unit"}`` or a number."""

    def to_json(self) -> dict[str, Any]:
        """The check as a JSON object (``ci95`` a two-element list)."""
        d = asdict(self)
        d["ci95"] = None if self.ci95 is None else [float(self.ci95[0]), float(self.ci95[1])]
        d["agents"] = list(self.agents)
        d["details"] = _finite(dict(self.details))
        d["value"] = _finite(self.value)
        return d


@dataclass(frozen=True)
class Measure:
    """A reported quantity that is not a claim of the paper (e.g. the recovery after a detour)."""

    measure: str
    """What is measured."""
    agent: str
    """The agent."""
    variant: str
    """``"default"`` or ``"paper"`` (``"reference"`` for the tracker)."""
    value: float | None
    """The mean over episodes (``None`` when no episode has it)."""
    ci95: tuple[float, float] | None
    """Its bootstrap interval over episodes."""
    n: int
    """Episodes measured."""
    unit: str
    """Unit."""
    worst: float | None = None
    """The worst episode."""
    target: float | None = None
    """A target to compare with, if any (e.g. :attr:`Thresholds.recovery_target_s`)."""

    def to_json(self) -> dict[str, Any]:
        """The measure as a JSON object."""
        d = asdict(self)
        d["ci95"] = None if self.ci95 is None else [float(self.ci95[0]), float(self.ci95[1])]
        return _finite(d)


def _finite(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else (None if math.isnan(x) else
                                                  ("inf" if x > 0 else "-inf"))
    if isinstance(x, np.integer):
        return int(x)
    return x


def _boot(values: Sequence[float], stat: str = "mean") -> tuple[float, tuple[float, float]]:
    x = np.asarray(values, dtype=np.float64)
    value = statistic(x, stat)
    ci = bootstrap_ci(x, stat, resamples=BOOTSTRAP["resamples"], seed=BOOTSTRAP["seed"],
                      level=BOOTSTRAP["level"])
    return value, ci


def _summary(values: Sequence[float], unit: str, statistic: str = "mean") -> dict[str, Any]:
    if not len(values):
        return {"value": None, "ci95": None, "n": 0, "unit": unit}
    v, ci = _boot(values, statistic)
    return {"value": v, "ci95": [ci[0], ci[1]], "n": len(values), "unit": unit,
            "statistic": statistic, "range": [float(np.min(values)), float(np.max(values))]}


def _cell(text: Any) -> str:
    """Text for a markdown table cell (``|`` escaped)."""
    return str(text).replace("|", "\\|")


def _fmt_ci(value: float | str | None, ci: Sequence[float | str] | None, digits: int = 3) -> str:
    """``value [lo, hi]``; ``"inf"`` as JSON writes an infinite value is read back as one."""
    if value is None or ci is None:
        return "-"
    v, lo, hi = (float(x) for x in (value, ci[0], ci[1]))
    return f"{v:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]"


def _numeric(claim, variant, agents_, values, *, statistic, op, threshold, unit, rests_on,
             measured, details=None) -> Check:
    value, ci = _boot(values, "mean" if statistic.startswith("mean") else statistic)
    return Check(claim, variant, verdict(ci, op, threshold), measured, len(values), value, ci,
                 statistic, op, float(threshold), unit, tuple(agents_), rests_on,
                 dict(details or {}))


def _rate(claim, variant, agents_, oks, *, threshold, rests_on, measured, details=None) -> Check:
    k, n = int(sum(bool(o) for o in oks)), len(oks)
    ci = wilson_interval(k, n)
    return Check(claim, variant, verdict(ci, ">", threshold), f"{k} of {n} episodes; {measured}",
                 n, k / n, ci, "rate", ">", float(threshold), "", tuple(agents_), rests_on,
                 dict(details or {}))


def _missing(claim, variant, agents_, why, rests_on="") -> Check:
    return Check(claim, variant, "inconclusive", why, 0, agents=tuple(agents_),
                 rests_on=rests_on)


def _by_agent(episodes: Sequence[Episode]) -> dict[str, dict[int, Episode]]:
    """``{agent: {situation seed: episode}}`` (one episode per agent and situation)."""
    out: dict[str, dict[int, Episode]] = {}
    for ep in episodes:
        out.setdefault(ep.agent, {})[ep.seed] = ep
    return out


def _yield_measures(b: metrics.CrossingBehaviour) -> tuple[int, float, float, float, float, float]:
    """The yielding robot of a crossing and what it did.

    Returns (index, its least smoothed speed ratio, least forward speed, distance driven
    backwards, largest reverse speed, the other robots' least speed ratio).
    """
    y = int(b.yielding)
    others = np.delete(np.asarray(b.min_speed_ratio), y)
    return (y, float(b.min_speed_ratio[y]), float(b.min_speed[y]),
            float(b.reverse_distance[y]), float(b.max_reverse_speed[y]),
            float(others.min()) if len(others) else math.nan)


def _crossing_table(
    eps: Sequence[Episode], crossings: Mapping[int, list]
) -> dict[str, list[float]]:
    """Per episode with a crossing, the worst over its crossings (for the claim) of each measure.

    The yielding robot's speed ratio is the largest over the crossings, the other robot's the
    smallest, the distance the smallest, distances driven backwards and speeds the largest.
    """
    cols: dict[str, list[float]] = {k: [] for k in (
        "yield_ratio", "yield_min_speed", "yield_reverse", "yield_max_reverse", "other_ratio",
        "min_distance", "less_deviation", "standstill", "seed", "crossings")}
    for ep in eps:
        cross = crossings[id(ep)]
        if not cross:
            continue
        ys = [_yield_measures(b) for b in cross]
        cols["yield_ratio"].append(max(y[1] for y in ys))
        cols["yield_min_speed"].append(min(y[2] for y in ys))
        cols["yield_reverse"].append(max(y[3] for y in ys))
        cols["yield_max_reverse"].append(max(y[4] for y in ys))
        cols["other_ratio"].append(min(y[5] for y in ys))
        cols["min_distance"].append(min(b.min_robot_distance for b in cross))
        cols["less_deviation"].append(min(float(np.min(b.max_path_deviation)) for b in cross))
        cols["standstill"].append(max(float(np.max(b.longest_standstill)) for b in cross))
        cols["seed"].append(ep.seed)
        cols["crossings"].append(len(cross))
    return cols


def _crossing_details(c: Mapping[str, list[float]]) -> dict[str, Any]:
    return {
        "yielding_min_forward_speed_mps": _summary(c["yield_min_speed"], "m/s"),
        "yielding_reverse_distance_m": _summary(c["yield_reverse"], "m"),
        "yielding_max_reverse_speed_mps": _summary(c["yield_max_reverse"], "m/s"),
        "yielding_min_speed_ratio": _summary(c["yield_ratio"], ""),
        "other_min_speed_ratio": _summary(c["other_ratio"], ""),
        "min_robot_distance_m": _summary(c["min_distance"], "m", "min"),
        "less_deviating_robot_deviation_m": _summary(c["less_deviation"], "m"),
        "longest_standstill_s": _summary(c["standstill"], "s", "max"),
        "crossings": int(sum(c["crossings"])),
    }


def _crossing_text(c: Mapping[str, list[float]]) -> str:
    def rng(key: str, digits: int = 3) -> str:
        v = c[key]
        return f"{min(v):.{digits}f}..{max(v):.{digits}f}"

    return (f"yielding robot: smallest forward speed {rng('yield_min_speed')} m/s, driven "
            f"backwards {rng('yield_reverse')} m at up to {rng('yield_max_reverse')} m/s; "
            f"speed ratio yielding {rng('yield_ratio', 2)}, other {rng('other_ratio', 2)}; "
            f"min distance {min(c['min_distance']):.3f} m")


def claims(
    episodes: Sequence[Episode],
    *,
    thresholds: Thresholds = THRESHOLDS,
    design: Mapping[str, str] | None = None,
    skipped: Mapping[str, str] | None = None,
    variants: Sequence[str] = VARIANTS,
) -> list[Check]:
    """Every claim of the paper as a :class:`Check`, per variant, on the recorded episodes.

    ``episodes`` are those of every situation (one per agent and seed); comparisons pair the
    episodes of two controllers by seed (the same situation). ``design`` maps agent names to
    the design choices their verdicts rest on (:func:`design_choices`); ``skipped`` to why an
    agent did not run.
    """
    th = thresholds
    design = dict(design or {})
    skipped = dict(skipped or {})
    eps = _by_agent(episodes)
    crossings = {id(ep): metrics.crossing_behaviour(ep) for ep in episodes
                 if _split(ep.agent)[0] in PAPER_AGENTS}
    out: list[Check] = []
    for var in variants:
        names = {a: agent_name(a, var) for a in PAPER_AGENTS}

        def rests(*bases: str, names=names) -> str:
            return "; ".join(f"{names[b]}: {design.get(names[b], 'as built')}" for b in bases)

        def gone(*bases: str, names=names) -> str | None:
            miss = [names[b] for b in bases if names[b] not in eps]
            if not miss:
                return None
            return "; ".join(f"{m} not run ({skipped.get(m, 'not requested')})" for m in miss)

        # tracking and obstacles, per controller
        for a in PAPER_AGENTS:
            ag = names[a]
            claim = f"{LABELS[a]}: both robots track their references"
            why = gone(a)
            if why:
                out.append(_missing(claim, var, [ag], why, rests(a)))
            else:
                e = list(eps[ag].values())
                unf = [float(np.max(metrics.unforced_tracking_rmse(
                    x, metrics.resolve_settling_time(x)))) for x in e]
                raw = [float(np.max(metrics.tracking_rmse(x, metrics.resolve_settling_time(x))))
                       for x in e]
                out.append(_numeric(
                    claim, var, [ag], unf, statistic="mean", op="<=",
                    threshold=th.track_rmse_m, unit="m", rests_on=rests(a),
                    measured=(f"worst robot's settled RMSE beyond the forced error "
                              f"{min(unf):.3f}..{max(unf):.3f} m (raw settled RMSE "
                              f"{min(raw):.3f}..{max(raw):.3f} m)"),
                    details={"raw_settled_rmse_m": _summary(raw, "m")}))
            claim = f"{LABELS[a]}: the robots avoid all fixed obstacles"
            if why:
                out.append(_missing(claim, var, [ag], why, rests(a)))
            else:
                gaps = [float(np.min(metrics.min_obstacle_clearance(x))) for x in e]
                contacts = sum(metrics.collisions(x)["obstacle"] for x in e)
                out.append(_numeric(
                    claim, var, [ag], gaps, statistic="min", op=">",
                    threshold=th.obstacle_gap_m, unit="m", rests_on=rests(a),
                    measured=(f"smallest air gap to an obstacle {min(gaps):.3f} m (worst "
                              f"episode), {contacts} obstacle contacts"),
                    details={"obstacle_contacts": int(contacts)}))
        # the crossing: one robot slows down, the other continues
        for a in ("pso", "mopso"):
            ag = names[a]
            claim = (f"{LABELS[a]}: at the crossing one robot slows down (without reversing) "
                     "to keep the safe distance while the other continues")
            why = gone(a)
            if why:
                out.append(_missing(claim, var, [ag], why, rests(a)))
                continue
            e = list(eps[ag].values())
            c = _crossing_table(e, crossings)
            if not c["seed"]:
                out.append(_missing(claim, var, [ag], "no crossing in the recorded episodes "
                                    "(cut short before the leaders meet?)", rests(a)))
                continue
            safety = e[0].safety_distance
            oks = []
            for ep in e:
                cross = crossings[id(ep)]
                if not cross:
                    continue
                ok = True
                for b in cross:
                    _, r_y, _, rev, _, r_o = _yield_measures(b)
                    ok &= (r_y < th.slow_ratio and rev <= th.reverse_tol_m
                           and r_o >= th.slow_ratio and b.min_robot_distance >= safety)
                oks.append(ok)
            out.append(_rate(
                claim, var, [ag], oks, threshold=th.behaviour_rate, rests_on=rests(a),
                measured=(_crossing_text(c) + f" (slow: ratio < {th.slow_ratio}, backwards "
                          f"<= {th.reverse_tol_m} m; other >= {th.slow_ratio}; distance >= "
                          f"{safety:.2f} m)"),
                details=_crossing_details(c)))
        # the crossing under WS-MOMPC: both deviate
        ag = names["ws"]
        claim = "WS-MOMPC: at the crossing each robot avoids the other (both deviate)"
        why = gone("ws")
        if why:
            out.append(_missing(claim, var, [ag], why, rests("ws")))
        else:
            e = list(eps[ag].values())
            c = _crossing_table(e, crossings)
            if not c["seed"]:
                out.append(_missing(claim, var, [ag], "no crossing in the recorded episodes "
                                    "(cut short before the leaders meet?)", rests("ws")))
            else:
                contact = 2 * e[0].robot_radius
                oks = []
                for ep in e:
                    cross = crossings[id(ep)]
                    if cross:
                        oks.append(all(float(np.min(b.max_path_deviation)) > th.deviate_m
                                       and b.min_robot_distance >= contact for b in cross))
                dev = c["less_deviation"]
                out.append(_rate(
                    claim, var, [ag], oks, threshold=th.behaviour_rate, rests_on=rests("ws"),
                    measured=(f"the less deviating robot leaves its path by "
                              f"{min(dev):.3f}..{max(dev):.3f} m (threshold {th.deviate_m} m); "
                              f"longest standstill {max(c['standstill']):.1f} s; "
                              + _crossing_text(c)),
                    details=_crossing_details(c)))
        # smoothness: paired by situation
        for what, fn, unit in (
            ("TV(omega)", lambda x: float(np.mean(metrics.omega_total_variation(x))), "rad/s"),
            ("mean |du|", metrics.smoothness, "m/s"),
        ):
            claim = f"MOPSO-NMPC moves more smoothly (\"more stable\") than PSO-NMPC: {what}"
            why = gone("pso", "mopso")
            if why:
                out.append(_missing(claim, var, [names["pso"], names["mopso"]], why,
                                    rests("pso", "mopso")))
                continue
            common = sorted(set(eps[names["pso"]]) & set(eps[names["mopso"]]))
            p = [fn(eps[names["pso"]][s]) for s in common]
            m = [fn(eps[names["mopso"]][s]) for s in common]
            diff = [x - y for x, y in zip(p, m, strict=True)]
            out.append(_numeric(
                claim, var, [names["pso"], names["mopso"]], diff,
                statistic="mean paired difference", op=">", threshold=th.smoother, unit=unit,
                rests_on=rests("pso", "mopso"),
                measured=(f"{what} PSO-NMPC minus MOPSO-NMPC per situation; means "
                          f"{np.mean(p):.4g} vs {np.mean(m):.4g} {unit}"),
                details={"pso": _summary(p, unit), "mopso": _summary(m, unit)}))
        # timing
        for other in ("mopso", "ws"):
            claim = f"PSO-NMPC is faster than {LABELS[other]} (Table 1)"
            why = gone("pso", other)
            if why:
                out.append(_missing(claim, var, [names["pso"], names[other]], why))
                continue
            common = sorted(set(eps[names["pso"]]) & set(eps[names[other]]))

            def med(x: Episode) -> float:
                return 1e3 * float(np.median(x.solve_times))

            p = [med(eps[names["pso"]][s]) for s in common]
            o = [med(eps[names[other]][s]) for s in common]
            diff = [y - x for x, y in zip(p, o, strict=True)]
            out.append(_numeric(
                claim, var, [names["pso"], names[other]], diff,
                statistic="mean paired difference", op=">", threshold=th.faster_ms, unit="ms",
                rests_on="machine-dependent: controller time per step on this machine",
                measured=(f"median step {LABELS[other]} minus PSO-NMPC per situation; means "
                          f"{np.mean(o):.2f} vs {np.mean(p):.2f} ms"),
                details={"pso_median_ms": _summary(p, "ms"),
                         f"{other}_median_ms": _summary(o, "ms")}))
        claim = "MOPSO-NMPC, although more time consuming, is still feasible in real time"
        ag = names["mopso"]
        why = gone("mopso")
        if why:
            out.append(_missing(claim, var, [ag], why))
        else:
            e = list(eps[ag].values())
            mx = [1e3 * float(np.max(x.solve_times)) for x in e]
            dt_ms = 1e3 * e[0].dt
            out.append(_numeric(
                claim, var, [ag], mx, statistic="max", op="<", threshold=dt_ms, unit="ms",
                rests_on="machine-dependent: controller time per step on this machine",
                measured=f"longest step {max(mx):.2f} ms wall clock (worst episode; the longest "
                         f"CPU time of any step {_max_cpu_ms(e)} ms) vs sampling time "
                         f"{dt_ms:.0f} ms"))
        claim = "The constraints on the control signals are always satisfied"
        have = [a for a in PAPER_AGENTS if names[a] in eps]
        if not have:
            out.append(_missing(claim, var, list(names.values()), gone(*PAPER_AGENTS) or ""))
        else:
            counts, parts = [], []
            for a in have:
                reps = [metrics.constraint_violations(x) for x in eps[names[a]].values()]
                counts += [r.count for r in reps]
                parts.append(f"{LABELS[a]} {sum(r.count for r in reps)} requests over a limit "
                             f"(worst excess {max(r.worst_wheel_excess for r in reps):.3g} m/s, "
                             f"{max(r.worst_omega_excess for r in reps):.3g} rad/s)")
            miss = gone(*PAPER_AGENTS)
            out.append(_numeric(
                claim, var, [names[a] for a in have], counts, statistic="max", op="<=",
                threshold=th.constraint_requests, unit="requests per episode",
                rests_on="the limits of eqs. 15-16 as each controller's box and projection",
                measured="; ".join(parts) + (f"; {miss}" if miss else "")))
    return out


def _recovery(ep: Episode) -> float:
    """The longest return after a detour that ends after the settling time [s] (NaN if none).

    The initial convergence from the start pose is left out: it is not a detour around an
    obstacle or the other robot.
    """
    after = metrics.resolve_settling_time(ep)
    worst = [r for per in metrics.recovery_times(ep) for t, r in per if t >= after]
    return max(worst) if worst else math.nan


def measures(episodes: Sequence[Episode], *, thresholds: Thresholds = THRESHOLDS) -> list[Measure]:
    """Quantities reported beside the claims: the recovery after a detour, per agent."""
    out = []
    for ag, by_seed in _by_agent(episodes).items():
        base, var = _split(ag)
        if base not in PAPER_AGENTS:
            var = "reference"
        rec = [_recovery(x) for x in by_seed.values()]
        vals = [r for r in rec if not math.isnan(r)]
        if vals:
            v, ci = _boot(vals, "mean")
            worst = max(vals)
        else:
            v, ci, worst = None, None, None
        out.append(Measure(
            "recovery after a detour (tracking error from 0.1 m back below 0.01 m, after the "
            "settling time), longest per episode", ag, var, v, ci, len(vals), "s", worst,
            thresholds.recovery_target_s))
    return out


COORDINATION_TEXT = {
    "priority": "prioritized: one robot has right of way, the other gives way; "
                "built to produce the paper's PSO/MOPSO crossing",
    "lanes": "each robot's reference shifts half a lane to its right while the leaders meet; "
             "built to produce the paper's WS-MOMPC crossing",
    "right-hand": "a right-hand-rule penalty for both robots",
    "symmetric": "the paper's plain avoidance: both robots keep the safety distance, no rule",
}
"""What each coordination rule of :mod:`agents.mpc.problem` does, for the verdicts' texts."""


def design_choices(agent: str, scenario: Scenario | str | None = None) -> str:
    """The design choices a verdict on ``agent``'s behaviour rests on, read off the controller.

    Builds the controller (no episode) and names its coordination, MOPSO decision rule,
    heading and rate terms and move blocking, where it has them.
    """
    import agents

    ctrl = agents.make(agent, get_scenario(scenario))
    parts = []
    coord = getattr(ctrl, "coordination", None)
    if coord is not None:
        parts.append(f"coordination={coord!r}" + (f" ({COORDINATION_TEXT[coord]})"
                                                   if coord in COORDINATION_TEXT else ""))
        if coord == "priority":
            parts.append("right of way to the robot that has tracked worse so far "
                         "(priority='error')" if getattr(ctrl, "situation", False)
                         else "right of way by robot index")
    dec = getattr(ctrl, "decision", None)
    if dec is not None:
        parts.append(f"decision={dec!r}")
    w = getattr(ctrl, "weights", None)
    if w is not None:
        parts.append(f"heading term {w.heading:g}" if w.heading else "no heading term")
        if w.rate:
            parts.append(f"rate term {w.rate:g}")
    problem = getattr(ctrl, "problem", None)
    if problem is not None and hasattr(problem, "n_blocks"):
        parts.append("full control sequence" if problem.n_blocks == problem.horizon
                     else f"{problem.n_blocks} move blocks over {problem.horizon} steps")
    return ", ".join(parts) or "no avoidance"


# --- Table 1 and the texts -----------------------------------------------------------------
def _max_cpu_ms(episodes: Iterable[Episode]) -> str:
    """The longest act's thread CPU time over ``episodes`` [ms], ``-`` if none recorded it."""
    c = [float(np.max(x.act_cpu_times)) for x in episodes
         if x.act_cpu_times is not None and len(x.act_cpu_times)]
    return f"{1e3 * max(c):.2f}" if c else "-"


def table1(episodes: Sequence[Episode], order: Sequence[str] = DEFAULT_AGENTS) -> str:
    """Table 1 (computation time per step, all episodes pooled) beside the paper's, markdown.

    The times are wall clock; the longest step's CPU time of the controller's thread stands
    beside them, so that a wall-clock maximum set by pre-emption on a shared machine can be
    told from the controller's own work.
    """
    by = _by_agent(episodes)
    rows = [
        "| controller | agent | paper | median [ms] | p95 [ms] | max [ms] | max CPU [ms] |"
        " median within | max within |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for a in [x for x in order if x in by] + [x for x in by if x not in order]:
        st = metrics.step_times(list(by[a].values()))
        base, _ = _split(a)
        if base in TABLE1_MS:
            op, bound = TABLE1_MS[base]

            def within(x: float, op=op, bound=bound) -> str:
                return "yes" if (x < bound if op == "<" else x <= bound) else "no"

            paper, w_med, w_max = f"{op} {bound:g} ms", within(st.median), within(st.max)
        else:
            paper, w_med, w_max = "-", "-", "-"
        rows.append(f"| {label(a)} | `{a}` | {paper} | {st.median:.2f} | {st.p95:.2f} | "
                    f"{st.max:.2f} | {_max_cpu_ms(by[a].values())} | {w_med} | {w_max} |")
    return "\n".join(rows)


def _verdict_lines(checks: Sequence[Check]) -> list[str]:
    """One line per claim: each variant's verdict next to the choice it rests on."""
    by: dict[str, list[Check]] = {}
    for c in checks:
        by.setdefault(c.claim, []).append(c)
    lines = []
    for claim, cs in by.items():
        parts = []
        for c in cs:
            on = f" with {c.rests_on}" if c.rests_on else ""
            parts.append(f"**{c.verdict}**{on} (variant {c.variant})")
        lines.append(f"- {claim}: " + "; ".join(parts) + ".")
    return lines


def paper_markdown(data: Mapping[str, Any], *, figures: Sequence[str] = (),
                   metric_tables: Mapping[str, str] | None = None) -> str:
    """The text of ``paper.md`` from the content of ``paper.json`` (:func:`paper_json`)."""
    checks = [Check(**{**c, "ci95": tuple(c["ci95"]) if c["ci95"] else None,
                       "agents": tuple(c["agents"])}) for c in data["checks"]]
    sit = data["situations"]
    lines = [
        "# The paper, reproduced",
        "",
        "Merabti, Belarbi & Bouchachi, *Single and Multi Objective Predictive Control of Mobile "
        f"Robots*. Scenario `{data['scenario']}`, {data['steps']} steps of {data['dt']} s, "
        f"written by `{data['command']}`.",
        "",
        f"Every claim rests on {data['episodes_per_agent']} episode(s) per controller: the "
        f"nominal situation (seed {sit['nominal_seed']}, no noise) and "
        f"{len(sit['seeds'])} perturbed ones (seeds {_seed_text(sit['seeds'])}; `env.reset` "
        f"options start_noise = {sit['start_noise']} m (std of the start position offset), "
        f"heading_noise = {sit['heading_noise']} rad and phase_noise = {sit['phase_noise']} rad "
        "(half-widths of uniform offsets of the start heading and of each leader's phase)).",
        "",
        "A verdict is **holds** only when the whole 95 % interval is on the claim's side of the "
        "threshold, **does not hold** when it is wholly on the other side, else "
        f"**inconclusive**. Intervals: percentile bootstrap over episodes "
        f"({data['bootstrap']['resamples']} resamples, seed {data['bootstrap']['seed']}) for "
        "means, worst cases and paired differences; Wilson for rates.",
        "",
    ]
    for var in data["variants"]:
        cs = [c for c in checks if c.variant == var]
        lines.append(f"**Variant `{var}`: {sum(c.verdict == 'holds' for c in cs)} of {len(cs)} "
                     "checks hold**" + (f", {sum(c.verdict == 'does not hold' for c in cs)} do "
                                        f"not, {sum(c.verdict == 'inconclusive' for c in cs)} "
                                        "inconclusive." if cs else "."))
        lines.append("")
    lines += ["## Verdicts and what they rest on", "",
              "The default variants use coordination rules (`priority`, `lanes`) built to "
              "produce the paper's crossing behaviour; the paper variants use the same "
              "symmetric avoidance for both robots (`docs/variants.md`).", ""]
    lines += _verdict_lines(checks)
    lines += ["", "## The checks", "",
              "| claim | variant | verdict | value [95 % interval] | threshold | n | measured |",
              "|---|---|---|---|---|---|---|"]
    for c in checks:
        thr = "-" if c.threshold is None else f"{c.statistic} {c.op} {c.threshold:g} {c.unit}"
        lines.append(f"| {_cell(c.claim)} | {c.variant} | **{c.verdict}** | "
                     f"{_fmt_ci(c.value, c.ci95)} | {thr} | {c.n} | {_cell(c.measured)} |")
    lines += ["", "## At the crossing: slowing, reversing, deviating", "",
              "Per episode the worst over its crossings (mean [95 % interval] over episodes); "
              "the yielding robot is the one of least smoothed speed ratio "
              "(`metrics.CrossingBehaviour.yielding`)."
              + (HEAD_ON if str(data["scenario"]).startswith("paper") else ""), "",
              "| agent | smallest forward speed [m/s] | driven backwards [m] | largest reverse "
              "speed [m/s] | other robot's least speed ratio | less deviating robot off its "
              "path [m] | min distance [m] (worst) | n |",
              "|---|---|---|---|---|---|---|---|"]
    seen = set()
    for c in checks:
        if "yielding_reverse_distance_m" not in c.details or c.agents[0] in seen:
            continue
        seen.add(c.agents[0])
        d = c.details

        def f(key: str, d=d) -> str:
            return _fmt_ci(d[key]["value"], d[key]["ci95"])

        lines.append(f"| `{c.agents[0]}` | {f('yielding_min_forward_speed_mps')} | "
                     f"{f('yielding_reverse_distance_m')} | "
                     f"{f('yielding_max_reverse_speed_mps')} | {f('other_min_speed_ratio')} | "
                     f"{f('less_deviating_robot_deviation_m')} | "
                     f"{d['min_robot_distance_m']['value']:.3f} | "
                     f"{d['min_robot_distance_m']['n']} |")
    lines += ["", "## Recovery after a detour (not a claim of the paper)", "",
              "Per episode the longest return from a tracking error above 0.1 m to below "
              "0.01 m, over the detours that end after the settling time "
              "(`metrics.recovery_times`); the project's target is "
              f"{data['thresholds']['recovery_target_s']['value']:g} s (issue 11).", "",
              "| agent | variant | mean [95 % interval] [s] | worst [s] | n |",
              "|---|---|---|---|---|"]
    for m in data["measures"]:
        val = _fmt_ci(m["value"], m["ci95"]) if m["value"] is not None else "-"
        worst = "-" if m["worst"] is None else f"{m['worst']}" if isinstance(m["worst"], str) \
            else f"{m['worst']:.2f}"
        lines.append(f"| `{m['agent']}` | {m['variant']} | {val} | {worst} | {m['n']} |")
    lines += ["", "## Thresholds", "", "| name | value | why |", "|---|---|---|"]
    for k, t in data["thresholds"].items():
        lines.append(f"| `{k}` | {t['value']} | {_cell(t['why'])} |")
    lines += ["", "Also from the scenario: the safety distance (kept at the crossing), two body "
              "radii (contact), the sampling time (real time). Crossing windows: the leaders "
              f"closer than {metrics.DEFAULT_CROSSING_FACTOR:g} safety distances.", "",
              "## Table 1: computation time per step", "", data["table1"], "",
              f"All episodes of each controller pooled; measured on this machine "
              f"({data['machine']['cpus']} CPUs, load average {data['machine']['load']} at the "
              f"end of the run) with {data['workers']} episode(s) at once. Timings are "
              "machine-dependent; the paper does not state its hardware, so only the ordering "
              "is comparable.", ""]
    for name, table in (metric_tables or {}).items():
        lines += [f"## All metrics: {name} situation(s)", "", table, "",
                  f"Column definitions: `{name}/summary.md`.", ""]
    if figures:
        lines += ["## Figures 1-3 (nominal situation)", ""]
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
        base = stem.replace("-paper", "")
        cap = caption.get(base, stem) + (" (paper variant)" if stem.endswith("-paper")
                                         or "-paper_" in stem else "")
        lines += [f"**{cap}**", "", f"![{stem}]({f})", ""]
    return "\n".join(lines) + "\n"


HEAD_ON = (
    " On `paper` (and `paper-fast`) the leaders run the same figure-8 in opposite directions "
    "(phases 0 and pi: leader 2 is at the point of leader 1's curve with parameter pi - w0 t) "
    "and meet head-on on the same track; the paper does not give the phase. A yielding robot "
    "that only slows down on its path therefore cannot keep the safety distance from one that "
    "continues on its own: it has to step aside or back up.")
"""A note on the geometry of the ``paper`` scenarios' crossing, for ``paper.md``."""


def _seed_text(seeds: Sequence[int]) -> str:
    s = sorted(seeds)
    if not s:
        return "none"
    if s == list(range(s[0], s[-1] + 1)) and len(s) > 2:
        return f"{s[0]}-{s[-1]}"
    return ", ".join(map(str, s))


def paper_json(
    checks: Sequence[Check],
    meas: Sequence[Measure],
    *,
    scenario: str,
    steps: int,
    dt: float,
    seeds: Sequence[int],
    situations: Situations,
    episodes_per_agent: int,
    table1_md: str,
    command: str,
    workers: int,
    thresholds: Thresholds = THRESHOLDS,
    variants: Sequence[str] = VARIANTS,
) -> dict[str, Any]:
    """The content of ``paper.json``: checks, measures, thresholds with their why, settings."""
    why = Thresholds.rationale()
    try:
        load = round(os.getloadavg()[0], 2)
    except OSError:
        load = None
    return {
        "format": 2,
        "command": command,
        "scenario": scenario,
        "steps": int(steps),
        "dt": float(dt),
        "variants": list(variants),
        "situations": {**asdict(situations), "seeds": [int(s) for s in seeds]},
        "episodes_per_agent": int(episodes_per_agent),
        "bootstrap": dict(BOOTSTRAP),
        "thresholds": {f.name: {"value": getattr(thresholds, f.name), "why": why.get(f.name, "")}
                       for f in fields(thresholds)},
        "checks": [c.to_json() for c in checks],
        "measures": [m.to_json() for m in meas],
        "table1": table1_md,
        "workers": int(workers),
        "machine": {"cpus": os.cpu_count(), "load": load},
    }


# --- the run -------------------------------------------------------------------------------
def _load(folder: OutputFolder, tasks: Sequence[EpisodeTask]) -> list[Episode]:
    """The finished episodes of exactly these tasks in ``folder`` (in task order)."""
    stored = folder.stored_episodes()
    out = []
    for t in tasks:
        s = stored.get(key_id(episode_key(t)))
        if s is not None and s.ok:
            try:
                out.append(folder.load_episode(s))
            except Exception:  # noqa: BLE001 - unreadable: left out (the summary warns)
                continue
    return out


@dataclass(frozen=True)
class PaperRun:
    """What :func:`reproduce` did."""

    runs: Mapping[str, RunResult]
    """``{"nominal": ..., "noisy": ...}``: the harness runs (a run not started is absent)."""
    checks: list[Check]
    """Every check."""
    measures: list[Measure]
    """The reported measures."""
    out: Path
    """The output folder."""

    @property
    def interrupted(self):
        """The signal that stopped a run, if any."""
        for r in self.runs.values():
            if r.interrupted is not None:
                return r.interrupted
        return None

    @property
    def failed(self) -> int:
        """Failed episodes over both runs."""
        return sum(r.failed for r in self.runs.values())

    @property
    def exit_code(self) -> int:
        """As :attr:`harness.evaluation.RunResult.exit_code` over both runs."""
        if self.interrupted is not None:
            return self.interrupted.exit_code
        return 1 if self.failed else 0


def reproduce(
    out: str | Path = "results/paper",
    *,
    scenario: str | Path | Scenario = "paper",
    seeds: Sequence[int] = tuple(range(1, 11)),
    situations: Situations = Situations(),  # noqa: B008 - frozen, immutable
    steps: int | None = None,
    workers: int = 2,
    agents_: Sequence[str] = DEFAULT_AGENTS,
    progress: bool = False,
    animation: str | None = None,
    quiet: bool = False,
    resume: bool = False,
    fail_fast: bool = False,
    command: str = "",
    thresholds: Thresholds = THRESHOLDS,
) -> PaperRun:
    """Run the controllers in every situation, write the harness outputs, ``paper.md``/``.json``.

    The nominal situation goes to ``<out>/nominal`` (with figures), the perturbed ones (one
    per seed in ``seeds``, reset options :attr:`Situations.reset_options`) to ``<out>/noisy``.
    Agents whose module cannot be imported are skipped and their checks are "inconclusive"
    with the reason. ``paper.md`` is written also after an interrupt (of what finished).
    """
    sc = get_scenario(scenario)
    seeds = [int(s) for s in seeds]
    if situations.nominal_seed in seeds:
        raise ValueError(f"seeds must not contain the nominal seed {situations.nominal_seed} "
                         f"(it runs without noise), got {seeds}")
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
    top = OutputFolder(out)
    try:
        check_free(top, ["paper.md", "paper.json"])
        design = {}
        for a in run:
            try:
                design[a] = design_choices(a, sc)
            except Exception as exc:  # noqa: BLE001 - the text only; the episode will tell
                design[a] = f"unknown ({type(exc).__name__})"
        plan = [("nominal", [situations.nominal_seed], {}, True, animation)]
        if seeds:
            plan.append(("noisy", seeds, situations.reset_options, False, None))
        runs: dict[str, RunResult] = {}
        episodes: list[Episode] = []
        tables: dict[str, str] = {}
        for name, sd, ropts, figs, anim in plan:
            say(f"{name} situation(s): {len(run)} agents x {len(sd)} seed(s)"
                + (f", reset options {ropts}" if ropts else ""))
            sub = OutputFolder(Path(out) / name)
            try:
                res = evaluate(run, sc, sd, out=sub, steps=steps, reset_options=ropts,
                               workers=workers, skipped=skipped, progress=progress,
                               figures=figs, animation=anim, resume=resume,
                               fail_fast=fail_fast, say=say)
                runs[name] = res
                tasks = [EpisodeTask(a, sc, s, steps, {}, dict(ropts)) for a in run for s in sd]
                episodes += _load(sub, tasks)
                tables[name] = summary_table(res.summary)
            finally:
                sub.close()
            if res.interrupted is not None or (fail_fast and res.failed):
                break
        say("checking the paper's claims")
        checks = claims(episodes, thresholds=thresholds, design=design, skipped=skipped)
        meas = measures(episodes, thresholds=thresholds)
        n_steps = int(steps) if steps is not None else int(sc.max_steps)
        per_agent = max((len(v) for v in _by_agent(episodes).values()), default=0)
        data = paper_json(checks, meas, scenario=sc.name, steps=n_steps, dt=sc.dt, seeds=seeds,
                          situations=situations, episodes_per_agent=per_agent,
                          table1_md=table1(episodes, run), command=command
                          or "harness.paper.reproduce", workers=workers, thresholds=thresholds)
        figs = []
        fig_dir = Path(out) / "nominal" / "figures"
        if fig_dir.is_dir():
            from harness.storage import safe_name

            for a in run:
                if (fig_dir / f"{safe_name(a)}.png").exists():
                    figs.append(f"nominal/figures/{safe_name(a)}.png")
            for extra in ("comparison", "mopso_pareto", "mopso-paper_pareto"):
                if (fig_dir / f"{extra}.png").exists():
                    figs.append(f"nominal/figures/{extra}.png")
        top.write_text("paper.json", json.dumps(data, indent=2) + "\n")
        top.write_text("paper.md", paper_markdown(data, figures=figs, metric_tables=tables))
    finally:
        top.close()
    return PaperRun(runs, checks, meas, Path(out))


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Command line of ``scripts/reproduce_paper.py`` (exit codes as ``harness.cli``)."""
    from harness.sweep import Interrupted, interrupts

    p = ArgumentParser(
        prog=prog, description=__doc__.split("\n\n")[0],
        formatter_class=DefaultsHelpFormatter,
    )
    sit = Situations()
    p.add_argument("--out", default="results/paper",
                   help="output folder (only files this tool wrote there are replaced)")
    p.add_argument("--scenario", default="paper", help="preset name or TOML file")
    p.add_argument("--seeds", default=DEFAULT_SEEDS,
                   help="seeds of the perturbed situations, one each ('1-10' or '1,3,5'); the "
                   f"nominal situation (no noise) always runs with seed {sit.nominal_seed}")
    p.add_argument("--start-noise", type=float, default=sit.start_noise,
                   help="perturbed situations: std of the start position offset [m]")
    p.add_argument("--heading-noise", type=float, default=sit.heading_noise,
                   help="perturbed situations: half-width of the start heading offset [rad]")
    p.add_argument("--phase-noise", type=float, default=sit.phase_noise,
                   help="perturbed situations: half-width of each leader's phase offset [rad]")
    p.add_argument("--steps", type=int, default=None,
                   help="cut the lap short (steps; for tests: the claims need the whole lap)")
    p.add_argument("--workers", type=int, default=2, help="episodes run in parallel")
    p.add_argument("--agents", nargs="+", default=list(DEFAULT_AGENTS),
                   help="controllers to run (the paper's three in both variants, and the "
                   "tracker reference)")
    p.add_argument("--max-episodes", type=int, default=None,
                   help="refuse to start more episodes than this (default: 1000)")
    p.add_argument("--resume", action="store_true",
                   help="reuse the finished episodes in --out, run only the rest")
    p.add_argument("--fail-fast", action="store_true", help="stop at the first failed episode")
    p.add_argument("--gif", action="store_true", help="animate one episode per agent")
    p.add_argument("--quiet", action="store_true", help="no progress bars, no printed claims")
    try:
        with interrupts():
            args = p.parse_args(None if argv is None else list(argv))
            _check_agents(p, args.agents)
            seeds = check_run_args(p, args, n_agents=len(args.agents))
            if sit.nominal_seed in seeds:
                p.error(f"--seeds must not contain {sit.nominal_seed}: that seed is the nominal "
                        "situation (no noise)")
            try:
                situations = Situations(start_noise=args.start_noise,
                                        heading_noise=args.heading_noise,
                                        phase_noise=args.phase_noise)
                sc = get_scenario(args.scenario)
            except (ValueError, FileNotFoundError, KeyError) as exc:
                p.error(str(exc))
            _check_agents_build(p, args.agents, sc)
            cmd = " ".join([prog or "scripts/reproduce_paper.py",
                            *(sys.argv[1:] if argv is None else list(argv))])
            try:
                res = reproduce(
                    args.out, scenario=sc, seeds=seeds, situations=situations,
                    steps=args.steps, workers=args.workers, agents_=args.agents,
                    progress=not args.quiet and sys.stderr.isatty(),
                    animation="gif" if args.gif else None, quiet=args.quiet,
                    resume=args.resume, fail_fast=args.fail_fast, command=cmd,
                )
            except OutputError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            except OSError as exc:
                print(f"error: writing to {args.out!r} failed: {exc}; the episodes that "
                      "finished are kept (run again with --resume)", file=sys.stderr)
                return 1
    except Interrupted as exc:
        print(f"interrupted by {exc}; episodes that finished are kept in --out (run again "
              "with --resume)", file=sys.stderr)
        return exc.exit_code
    if res.interrupted is not None:
        done = sum(r.finished + r.reused for r in res.runs.values())
        print(f"interrupted by {res.interrupted}: {done} episodes finished; paper.md of those "
              f"written to {str(res.out)!r}; run again with --resume to finish", file=sys.stderr)
        return res.exit_code
    if not args.quiet:
        for c in res.checks:
            print(f"[{c.verdict}] ({c.variant}) {c.claim}: {_fmt_ci(c.value, c.ci95)} "
                  f"{c.unit} (n = {c.n}); {c.measured}")
        for m in res.measures:
            print(f"[measure] {m.agent}: {m.measure}: {_fmt_ci(m.value, m.ci95)} {m.unit} "
                  f"(n = {m.n})")
        print(f"wrote {Path(args.out) / 'paper.md'}", file=sys.stderr)
    if res.failed:
        print(f"error: {res.failed} episode(s) failed (see the summary.md files in "
              f"{str(res.out)!r})", file=sys.stderr)
    return res.exit_code


def _check_agents_build(p: ArgumentParser, names: Sequence[str], sc: Scenario) -> None:
    """Refuse, before any episode, an agent that does not accept ``sc`` (mopso: one robot)."""
    import agents

    for a in names:
        try:
            agents.make(a, sc)
        except ValueError as exc:
            p.error(f"agent {a!r} cannot run on scenario {sc.name!r}: {exc}")


def _check_agents(p: ArgumentParser, names: Sequence[str]) -> None:
    """Refuse unknown agent names (a known agent in an unknown variant too)."""
    import agents

    bad = []
    for a in names:
        try:
            agents.resolve(a)  # "mopso" or "mopso:paper"
        except ValueError:
            bad.append(a)
    if bad:
        p.error(f"unknown agent(s) {bad}; valid: {', '.join(agents.available())} (pso, mopso, "
                "ws also as NAME:paper)")
