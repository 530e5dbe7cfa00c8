"""Evaluation over many scenarios (a suite split), optionally swept over one disturbance level.

:func:`evaluate_suite` runs levels x scenarios x agents x seeds through the same machinery as
:func:`harness.evaluation.evaluate` (:func:`harness.evaluation.run_tasks`: each episode keyed,
stored at once, reused by ``resume``, run in worker processes or Ray), then judges every
episode with :class:`harness.criteria.SuccessCriteria` and writes ``suite.md``, ``suite.csv``
(per scenario and agent), ``suite_episodes.csv``, ``suite.json`` and, for a sweep,
``robustness.md``, ``robustness.csv`` and ``figures/robustness_<field>.png``.

The parsers here (:func:`parse_suite`, :func:`parse_reset_noise`, :func:`parse_disturbances`,
:func:`parse_sweep`) turn the command-line texts into scenarios and reset options; every
value is checked (a bad one raises ``ValueError`` naming it) before anything runs.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness import suite_report as sr
from harness.criteria import DEFAULT_CRITERIA, SuccessCriteria
from harness.evaluation import SUITE_OUTPUTS, RunCounts, run_tasks
from harness.runner import EpisodeTask
from harness.storage import OutputFolder, check_free, key_id, safe_name
from robotenv.scenario import MAX_MAGNITUDE, Disturbances, FieldError, Scenario

__all__ = [
    "NOISE_OPTIONS",
    "SWEEP_FIELDS",
    "SuiteResult",
    "evaluate_suite",
    "parse_disturbances",
    "parse_reset_noise",
    "parse_suite",
    "parse_sweep",
    "reset_option_value",
]

NOISE_OPTIONS = {"start": "start_noise", "heading": "heading_noise", "phase": "phase_noise"}
"""Short names of the env's reset-noise options (``start_noise`` [m] std of the start offset,
``heading_noise`` [rad] and ``phase_noise`` [rad] half-widths of uniform offsets)."""
DISTURBANCE_FIELDS = tuple(f.name for f in dataclasses.fields(Disturbances))
"""Every :class:`robotenv.scenario.Disturbances` field (each is also a reset option)."""
SWEEP_FIELDS = tuple(NOISE_OPTIONS.values()) + DISTURBANCE_FIELDS
"""What ``--sweep`` can vary: a reset-noise option or a disturbance field."""


def _pairs(text: str, what: str) -> list[tuple[str, str]]:
    out = []
    for part in str(text).split(","):
        name, sep, value = part.strip().partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ValueError(f"bad {what} {text!r}: expected NAME=VALUE[,NAME=VALUE...], got "
                             f"{part.strip()!r}")
        out.append((name.strip(), value.strip()))
    return out


def reset_option_value(name: str, text: str | float) -> float | int:
    """``text`` as the value of reset option ``name``, checked (``ValueError`` names both)."""
    if name not in SWEEP_FIELDS:
        raise ValueError(f"unknown reset option {name!r}; choose a reset-noise option "
                         f"({', '.join(NOISE_OPTIONS.values())}) or a Disturbances field "
                         f"({', '.join(DISTURBANCE_FIELDS)})")
    try:
        value: float | int = (int(text) if name == "delay_steps" else float(text))
    except (TypeError, ValueError):
        kind = "an integer" if name == "delay_steps" else "a number"
        raise ValueError(f"{name}={text!r}: expected {kind}") from None
    if name in NOISE_OPTIONS.values():
        if not math.isfinite(value) or not 0 <= value <= MAX_MAGNITUDE:
            raise ValueError(f"{name}={text!r}: must be a finite number >= 0 (at most "
                             f"{MAX_MAGNITUDE:g})")
        return value
    try:
        Disturbances(**{name: value})
    except FieldError as exc:
        raise ValueError(f"{name}={text!r}: must be {exc.expected}") from None
    except ValueError as exc:
        raise ValueError(f"{name}={text!r}: {exc}") from None
    return value


def parse_reset_noise(text: str) -> dict[str, float]:
    """``"start=0.05,heading=0.3,phase=0.2"`` (or the full ``start_noise=...`` names)."""
    out: dict[str, float] = {}
    for name, value in _pairs(text, "--reset-noise"):
        full = NOISE_OPTIONS.get(name, name)
        if full not in NOISE_OPTIONS.values():
            raise ValueError(f"--reset-noise: unknown {name!r}; use start (std of the start "
                             "offset, m), heading (half-width, rad), phase (half-width, rad)")
        if full in out:
            raise ValueError(f"--reset-noise: {name!r} given twice")
        out[full] = float(reset_option_value(full, value))
    return out


def parse_disturbances(texts: Sequence[str]) -> dict[str, float | int]:
    """``["obs_noise=0.01", "actuation_noise=0.02,delay_steps=1"]`` as reset options."""
    out: dict[str, float | int] = {}
    for text in texts:
        for name, value in _pairs(text, "--disturbance"):
            if name not in DISTURBANCE_FIELDS:
                raise ValueError(f"--disturbance: unknown field {name!r}; choose from "
                                 f"{', '.join(DISTURBANCE_FIELDS)}")
            if name in out:
                raise ValueError(f"--disturbance: {name!r} given twice")
            out[name] = reset_option_value(name, value)
    return out


def parse_sweep(text: str) -> tuple[str, list[float | int]]:
    """``"obs_noise=0,0.01,0.02"`` -> ``("obs_noise", [0.0, 0.01, 0.02])`` (levels checked)."""
    name, sep, values = str(text).partition("=")
    name = NOISE_OPTIONS.get(name.strip(), name.strip())
    if not sep or not values.strip():
        raise ValueError(f"bad --sweep {text!r}: expected FIELD=V1,V2,... (one field), e.g. "
                         "obs_noise=0,0.01,0.02")
    if name not in SWEEP_FIELDS:
        raise ValueError(f"--sweep: unknown field {name!r}; choose from {', '.join(SWEEP_FIELDS)}")
    levels = [reset_option_value(name, v.strip()) for v in values.split(",")]
    if len(set(levels)) != len(levels):
        raise ValueError(f"--sweep {text!r}: a level is given twice")
    return name, levels


def parse_suite(text: str) -> tuple[str, list[Scenario]]:
    """``"v1:test"`` (a whole split) or ``"v1:train:0-3"`` (items by index, seed syntax)."""
    from harness.args import parse_seeds
    from robotenv.suite import SPLITS, suite

    parts = str(text).split(":")
    if len(parts) not in (2, 3) or not all(parts):
        raise ValueError(f"bad --suite {text!r}: expected VERSION:SPLIT or VERSION:SPLIT:ITEMS, "
                         f"e.g. v1:test or v1:train:0-3 (splits: {', '.join(SPLITS)})")
    scenarios = suite(parts[0], split=parts[1])
    if len(parts) == 3:
        try:
            idx = parse_seeds(parts[2])
        except ValueError as exc:
            raise ValueError(f"bad --suite items {parts[2]!r}: "
                             f"{str(exc).split(': ', 1)[-1]}") from None
        bad = [i for i in idx if i >= len(scenarios)]
        if bad:
            raise ValueError(f"--suite {text!r}: item(s) {bad} out of range (the split has "
                             f"{len(scenarios)}: 0-{len(scenarios) - 1})")
        scenarios = [scenarios[i] for i in idx]
    return str(text), scenarios


@dataclass(frozen=True)
class SuiteResult(RunCounts):
    """What :func:`evaluate_suite` did and found."""

    agents: list[dict[str, Any]]
    """Per (agent, level) rows (:func:`harness.suite_report.agent_rows`)."""
    scenarios: list[dict[str, Any]]
    """Per (level, scenario, agent) rows (:func:`harness.suite_report.scenario_rows`)."""
    episodes: list[dict[str, Any]]
    """One record per episode in the report (finished or failed)."""


def _outputs(sweep_field: str | None, figures: bool) -> list[str]:
    files = ["suite.md", "suite.csv", "suite_episodes.csv", "suite.json"]
    if sweep_field is not None:
        files += ["robustness.md", "robustness.csv"]
        if figures:
            files.append(f"figures/robustness_{safe_name(sweep_field)}.png")
    return files


def evaluate_suite(
    agents_: Sequence[str],
    scenarios: Sequence[Scenario],
    seeds: Sequence[int],
    *,
    out: str | Path | OutputFolder,
    title: str = "suite",
    steps: int | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    reset_options: Mapping[str, Any] | None = None,
    sweep: tuple[str, Sequence[float | int]] | None = None,
    criteria: SuccessCriteria = DEFAULT_CRITERIA,
    confidence: float = 0.95,
    settling_time: float | None = None,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    figures: bool = True,
    progress: bool = False,
    resume: bool = False,
    fail_fast: bool = False,
    say: Callable[[str], None] = lambda s: None,
) -> SuiteResult:
    """Run ``levels x scenarios x agents_ x seeds`` into ``out`` and write the suite report.

    ``reset_options`` apply to every episode; ``sweep = (field, levels)`` adds ``field=level``
    for each level in turn (``field`` must not be in ``reset_options``). The report covers
    exactly the episodes asked for (run now, or reused with ``resume``); a signal stops the
    run and the report of what finished is written.
    """
    if not isinstance(out, OutputFolder):
        folder = OutputFolder(out)
        try:
            return evaluate_suite(
                agents_, scenarios, seeds, out=folder, title=title, steps=steps,
                options=options, reset_options=reset_options, sweep=sweep, criteria=criteria,
                confidence=confidence, settling_time=settling_time, workers=workers,
                backend=backend, ray_address=ray_address, figures=figures, progress=progress,
                resume=resume, fail_fast=fail_fast, say=say,
            )
        finally:
            folder.close()
    folder = out
    base = dict(reset_options or {})
    field, levels = (sweep[0], list(sweep[1])) if sweep is not None else (None, [None])
    if field is not None:
        if field in base:
            raise ValueError(f"sweep field {field!r} is also a fixed reset option; give it once")
        if not levels:
            raise ValueError("a sweep needs at least one level")
    if not scenarios:
        raise ValueError("no scenarios to evaluate")
    files = _outputs(field, figures)
    check_free(folder, files)
    options = options or {}
    tasks, levels_of = [], []
    for level in levels:
        ropts = base if field is None else {**base, field: level}
        for sc in scenarios:
            for a in agents_:
                for s in seeds:
                    tasks.append(EpisodeTask(a, sc, int(s), steps, dict(options.get(a, {})),
                                             dict(ropts)))
                    levels_of.append(level)
    say(f"{len(tasks)} episodes: {len(levels)} level(s) x {len(scenarios)} scenario(s) x "
        f"{len(agents_)} agent(s) x {len(seeds)} seed(s)")
    ran = run_tasks(folder, tasks, workers=workers, backend=backend, ray_address=ray_address,
                    progress=progress, resume=resume, fail_fast=fail_fast, say=say)
    stored = folder.stored_episodes()
    records, failures = [], []
    counts = {sc.name: (sc.n_robots, len(sc.obstacles)) for sc in scenarios}
    for task, key, level in zip(tasks, ran.keys, levels_of, strict=True):
        s = stored.get(key_id(key))
        if s is None:
            continue  # not run (interrupted or fail-fast)
        robots, obstacles = counts.get(task.scenario.name, (None, None))
        ep, error = None, s.error
        if s.ok:
            try:
                ep = folder.load_episode(s)
            except Exception as exc:  # noqa: BLE001 - damaged outside the tool: say so, go on
                why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
                say(f"warning: {s.trajectory} is unreadable ({why}); reported as failed "
                    "(--resume runs it again)")
                error = f"stored trajectory {s.trajectory} is unreadable ({why})"
        if ep is not None:
            rec = sr.episode_record(ep, level=level, criteria=criteria,
                                    settling_time=settling_time)
            rec["agent"] = task.agent  # as given (with any :variant), like the key
        else:
            rec = sr.failure_record(scenario=task.scenario.name, agent=task.agent,
                                    seed=task.seed, error=error, level=level, robots=robots,
                                    obstacles=obstacles)
            failures.append(rec)
        records.append(rec)
    order = list(dict.fromkeys(agents_))
    agent_rows = sr.agent_rows(records, agent_order=order, confidence=confidence)
    scen_rows = sr.scenario_rows(records, scenario_order=[sc.name for sc in scenarios],
                                 agent_order=order)
    setting = {
        "scenarios": f"{title} ({len(scenarios)})",
        "agents": ", ".join(order),
        "seeds": _seed_text(seeds),
        "steps": "each scenario's" if steps is None else str(steps),
        "reset options": json.dumps(base, sort_keys=True) if base else "none",
        "settling time": (f"{settling_time:g} s" if settling_time is not None else
                          f"{criteria.settling_fraction:.0%} of each episode"),
    }
    if field is not None:
        setting["sweep"] = f"{field} = {', '.join(map(str, levels))}"
    if ran.interrupted is not None:
        setting["note"] = (f"interrupted by {ran.interrupted}: {len(records)} of {len(tasks)} "
                           "episodes in this report (run again with --resume)")
    _write(folder, files=files, field=field, title=title, setting=setting, criteria=criteria,
           confidence=confidence, agent_rows=agent_rows, scen_rows=scen_rows, records=records,
           failures=failures, figures=figures and ran.interrupted is None, say=say)
    return SuiteResult(planned=len(tasks), reused=ran.reused, finished=ran.finished,
                       failed=ran.failed, interrupted=ran.interrupted, out=folder.path,
                       agents=agent_rows, scenarios=scen_rows, episodes=records)


def _seed_text(seeds: Sequence[int]) -> str:
    s = sorted(int(x) for x in seeds)
    if s and s == list(range(s[0], s[-1] + 1)) and len(s) > 2:
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s))


def _write(folder: OutputFolder, *, files, field, title, setting, criteria, confidence,
           agent_rows, scen_rows, records, failures, figures, say) -> None:
    from harness import robustness as rb
    from harness.report import finite_or_none
    from robotenv.io import atomic_write_text

    stage = folder.new_staging()
    try:
        data = {"title": title, "setting": setting, "criteria": dataclasses.asdict(criteria),
                "confidence": confidence, "sweep_field": field, "agents": agent_rows,
                "scenarios": scen_rows, "episodes": records}
        atomic_write_text(stage / "suite.json", json.dumps(finite_or_none(data), indent=1) + "\n")
        atomic_write_text(stage / "suite.md", sr.suite_markdown(
            title=f"Evaluation over {title}", setting=setting, agents=agent_rows,
            scenarios=scen_rows, failures=failures, criteria=criteria, field=field,
            confidence=confidence))
        atomic_write_text(stage / "suite.csv", sr.rows_csv(scen_rows))
        atomic_write_text(stage / "suite_episodes.csv", sr.rows_csv(records))
        if field is not None:
            rows = rb.robustness_rows(agent_rows, field)
            atomic_write_text(stage / "robustness.md", rb.robustness_markdown(
                agent_rows, field=field, setting=setting, criteria=criteria,
                confidence=confidence))
            atomic_write_text(stage / "robustness.csv", sr.rows_csv(rows))
            if figures and any(r["episodes"] for r in agent_rows):
                import matplotlib

                matplotlib.use("Agg", force=False)
                from harness.figures import save_figure

                name = next(f for f in files if f.startswith("figures/robustness_"))
                say(f"drawing {name}")
                (stage / "figures").mkdir(exist_ok=True)
                save_figure(rb.robustness_figure(agent_rows, field=field, criteria=criteria,
                                                 confidence=confidence), stage / name)
        # the single-scenario summary (summary.json, figures/<agent>.png ...) is not ours
        keep = [f for f in folder.files if not f.startswith(SUITE_OUTPUTS)]
        if not figures:  # no new figure drawn: the previous one (same field) stays
            keep += [f for f in folder.files if f.startswith("figures/robustness_")]
        folder.commit(stage, keep=keep)
    except BaseException:
        folder.drop_staging(stage)
        raise
