"""A whole evaluation: sweep agents x seeds, store each episode at once, write the summary.

:func:`evaluate` ties the pieces together: :mod:`harness.sweep` runs the episodes,
:class:`harness.storage.OutputFolder` stores each one as it arrives (so an interrupt, a crash or
a failing episode keeps every finished one), and :func:`write_summary` writes ``summary.json``,
``summary.md``, ``episodes.csv``, figures and animations through a staging folder.

The summary covers every finished episode in the folder that shares this run's scenario (its
TOML hash), episode length, reset options and code fingerprint, whichever run wrote it:
re-running with other agents or seeds adds to it, re-running a key replaces that episode
(``resume`` reuses it instead). Episodes of other settings (and of other code) stay on disk
and are only counted.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness import report as rp
from harness.runner import EpisodeError, EpisodeTask
from harness.storage import OutputFolder, StoredEpisode, check_free, episode_key, key_id
from harness.sweep import Interrupted, run_sweep
from robotenv.metrics import Episode
from robotenv.scenario import Scenario, get_scenario

__all__ = ["SUITE_OUTPUTS", "SUMMARY_FILES", "RunCounts", "RunResult", "TaskRun", "evaluate",
           "run_tasks", "write_summary"]

SUMMARY_FILES = ("summary.json", "summary.md", "episodes.csv")
"""The summary outputs always written."""

SUITE_OUTPUTS = ("suite", "robustness", "figures/robustness_")
"""Prefixes of the suite and robustness reports (:mod:`harness.suite_eval`): a summary of one
scenario keeps them, and a suite report keeps the single-scenario summary."""

Report = Callable[[Path, dict[str, Any], list[dict[str, Any]], Sequence[Episode]], None]


@dataclass(frozen=True)
class RunCounts:
    """How a run over the storage went: shared by :class:`RunResult` and suite results."""

    planned: int
    """Episodes this run was asked for."""
    reused: int
    """Of those, finished episodes found in the folder and kept (``resume``)."""
    finished: int
    """Episodes run and finished by this run."""
    failed: int
    """Episodes of this run that failed."""
    interrupted: Interrupted | None
    """The signal that stopped the sweep, if any."""
    out: Path
    """The output folder."""

    @property
    def exit_code(self) -> int:
        """0 if all went well, 1 if an episode failed, 130/143 after SIGINT/SIGTERM."""
        if self.interrupted is not None:
            return self.interrupted.exit_code
        return 1 if self.failed else 0


@dataclass(frozen=True)
class RunResult(RunCounts):
    """What :func:`evaluate` did."""

    summary: dict[str, Any]
    """The summary written (:func:`harness.report.summarize`)."""


def _setting(key: Mapping[str, Any]) -> tuple[str, int, str, str]:
    return (key["scenario_sha256"], int(key["steps"]),
            json.dumps(key["reset_options"], sort_keys=True), str(key.get("code", "")))


def _option_label(key: Mapping[str, Any]) -> str:
    parts = []
    for k, v in key["options"].items():
        if k in key.get("option_files", {}):
            v = Path(str(v)).name
        parts.append(f"{k}={v}")
    return ",".join(parts)


def _select(folder: OutputFolder, setting: tuple[str, int, str, str], order: Sequence[str]):
    """The stored records of ``setting``, sorted (agent order, options, seed), and the rest."""
    stored = folder.stored_episodes()
    mine = [s for s in stored.values() if _setting(s.key) == setting]
    other = len(stored) - len(mine)
    rank = {a: i for i, a in enumerate(order)}

    def sort_key(s: StoredEpisode):
        a = s.key["agent"]
        return (rank.get(a, len(rank)), a, json.dumps(s.key["options"], sort_keys=True),
                json.dumps(s.key.get("option_files", {}), sort_keys=True), int(s.key["seed"]))

    mine.sort(key=sort_key)
    variants: dict[str, set[str]] = {}
    for s in mine:
        variants.setdefault(s.key["agent"], set()).add(
            json.dumps([s.key["options"], s.key.get("option_files", {})], sort_keys=True))
    labels = []
    for s in mine:
        a = s.key["agent"]
        labels.append(a if len(variants[a]) == 1 else f"{a}[{_option_label(s.key)}]")
    return mine, labels, other


def write_summary(
    folder: OutputFolder,
    *,
    setting: tuple[str, int, str, str],
    order: Sequence[str] = (),
    settling_time: float | None = None,
    skipped: Mapping[str, str] | None = None,
    figures: bool = True,
    animation: str | None = None,
    report: Report | None = None,
    keep_drawings: bool = False,
    progress: bool = False,
    say: Callable[[str], None] = lambda s: None,
) -> dict[str, Any]:
    """Summarize every stored episode of ``setting`` and write the outputs atomically.

    Each file is first written completely into a staging folder inside ``folder``; only then
    are they renamed into place one by one (see :meth:`OutputFolder.commit`). On any error,
    the staging folder is removed and the previous outputs stay as they were. With
    ``keep_drawings`` the previous figures and animations stay where none are drawn (after an
    interrupt, so that stopping a run is quick and costs no earlier figure). Each drawing
    stage shows a tqdm bar (``progress``) or says one line.
    """
    mine, labels, other = _select(folder, setting, order)
    ok, episodes, failures = [], [], []
    for s, lab in zip(mine, labels, strict=True):
        error = s.error
        if s.ok:
            try:
                episodes.append(folder.load_episode(s))
                ok.append((s, lab))
                continue
            except Exception as exc:  # noqa: BLE001 - damaged outside the tool: say so, go on
                why = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
                say(f"warning: {s.trajectory} is unreadable ({why}); left out of the summary "
                    "(--resume runs it again)")
                error = f"stored trajectory {s.trajectory} is unreadable ({why})"
        # the summary lists it with the failed ones, so that its absence is visible there
        failures.append({"agent": lab, "seed": s.key["seed"], "error": error,
                         "scenario": s.key["scenario"], "steps": s.key["steps"]})
    summary, records = rp.summarize(
        episodes, labels=[lab for _, lab in ok], failures=failures,
        settling_time=settling_time, skipped=skipped, other_episodes=other,
    )
    stage = folder.new_staging()
    try:
        from robotenv.io import atomic_write_text

        atomic_write_text(stage / "summary.json", json.dumps(summary, indent=2) + "\n")
        atomic_write_text(stage / "summary.md", rp.summary_markdown(summary))
        atomic_write_text(stage / "episodes.csv", rp.episodes_csv(records))
        first: dict[str, Episode] = {}
        for ep, (_, lab) in zip(episodes, ok, strict=True):
            first.setdefault(lab, ep)
        if (figures or animation) and first:
            import matplotlib

            matplotlib.use("Agg", force=False)
            from harness import figures as fg

            if figures:
                fg.write_figures(stage / "figures", first, progress=progress, say=say)
            if animation:
                fg.animate_all(stage / "animations", first, animation, progress=progress,
                               say=say)
        if report is not None:
            report(stage, summary, records, episodes)
        keep = list(SUITE_OUTPUTS)  # a suite report in the same folder is not this summary's
        if keep_drawings and not figures:
            keep.append("figures/")
        if keep_drawings and not animation:
            keep.append("animations/")
        folder.commit(stage, keep=keep)
    except BaseException:
        folder.drop_staging(stage)
        raise
    return summary


def evaluate(
    agents_: Sequence[str],
    scenario: str | Path | Scenario | None,
    seeds: Sequence[int],
    *,
    out: str | Path | OutputFolder,
    steps: int | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    reset_options: Mapping[str, Any] | None = None,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    settling_time: float | None = None,
    figures: bool = True,
    animation: str | None = None,
    skipped: Mapping[str, str] | None = None,
    progress: bool = False,
    report: Report | None = None,
    resume: bool = False,
    fail_fast: bool = False,
    say: Callable[[str], None] = lambda s: None,
) -> RunResult:
    """Sweep ``agents_ x seeds`` on ``scenario`` into ``out`` and write the summary.

    ``options`` maps agent names to controller keyword arguments. With ``resume``, finished
    episodes in ``out`` whose key matches are reused and only the others run. A failing
    episode is recorded as failed and the others go on (``fail_fast``: stop at the first).
    SIGINT/SIGTERM (raised as :class:`~harness.sweep.Interrupted` by
    :func:`harness.sweep.interrupts`) stop the sweep; the summary of what finished is written
    either way. ``progress`` shows tqdm bars on stderr.
    """
    sc = get_scenario(scenario)
    if not isinstance(out, OutputFolder):
        folder = OutputFolder(out)
        try:
            return evaluate(
                agents_, sc, seeds, out=folder, steps=steps, options=options,
                reset_options=reset_options, workers=workers, backend=backend,
                ray_address=ray_address, settling_time=settling_time, figures=figures,
                animation=animation, skipped=skipped, progress=progress, report=report,
                resume=resume, fail_fast=fail_fast, say=say,
            )
        finally:
            folder.close()
    folder = out
    for name in folder.removed_stale:
        say(f"removed the staging folder {name} of an earlier, killed run")
    extra = ["paper.md", "paper.json"] if report is not None else []
    if figures:
        from harness.storage import safe_name

        extra += ["figures/comparison.png"] + [
            f"figures/{safe_name(a)}{s}.png" for a in agents_ for s in ("", "_pareto")]
    if animation:
        from harness.storage import safe_name

        extra += [f"animations/{safe_name(a)}.{animation}" for a in agents_]
    check_free(folder, list(SUMMARY_FILES) + extra)
    options = options or {}
    tasks = [
        EpisodeTask(a, sc, int(s), steps, dict(options.get(a, {})), dict(reset_options or {}))
        for a in agents_
        for s in seeds
    ]
    ran = run_tasks(folder, tasks, workers=workers, backend=backend, ray_address=ray_address,
                    progress=progress, resume=resume, fail_fast=fail_fast, say=say)
    keys, interrupted = ran.keys, ran.interrupted
    setting = _setting(keys[0]) if keys else ("", 0, "{}", "")
    common = dict(setting=setting, order=list(dict.fromkeys(agents_)),
                  settling_time=settling_time, skipped=skipped, report=report,
                  progress=progress, say=say)
    try:
        summary = write_summary(
            folder, figures=figures and interrupted is None,
            animation=animation if interrupted is None else None,
            keep_drawings=interrupted is not None, **common,
        )
    except Interrupted as exc:  # stopped while drawing: the summary without new drawings
        if interrupted is not None:
            raise
        interrupted = exc
        summary = write_summary(folder, figures=False, animation=None, keep_drawings=True,
                                **common)
    return RunResult(planned=len(tasks), reused=ran.reused, finished=ran.finished,
                     failed=ran.failed, interrupted=interrupted, out=folder.path,
                     summary=summary)


@dataclass(frozen=True)
class TaskRun:
    """What :func:`run_tasks` did."""

    keys: list[dict[str, Any]]
    """The key of every task, in task order (:func:`harness.storage.episode_key`)."""
    reused: int
    """Tasks whose finished episode was found in the folder and kept (``resume``)."""
    finished: int
    """Episodes run and finished."""
    failed: int
    """Episodes that failed."""
    interrupted: Interrupted | None
    """The signal that stopped the sweep, if any."""


def run_tasks(
    folder: OutputFolder,
    tasks: Sequence[EpisodeTask],
    *,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    progress: bool = False,
    resume: bool = False,
    fail_fast: bool = False,
    say: Callable[[str], None] = lambda s: None,
) -> TaskRun:
    """Run ``tasks`` and store each episode in ``folder`` as it finishes (no summary).

    With ``resume``, tasks whose finished episode is in the folder are not run again. A
    failing episode is recorded as failed (``fail_fast``: the sweep stops). A signal ends the
    sweep; it is returned, not raised, so that the caller can still write its summary.
    ``progress`` shows one bar over all episodes (and one over steps when run serially).
    """
    keys = [episode_key(t) for t in tasks]
    stored = folder.stored_episodes() if resume else {}

    def reusable(k: Mapping[str, Any]) -> bool:
        s = stored.get(key_id(k))
        if s is None or not s.ok:
            return False
        why = folder.check_episode(s)
        if why is not None:
            say(f"warning: {s.trajectory} is damaged ({why}); running its episode again")
            return False
        return True

    todo = [i for i, k in enumerate(keys) if not reusable(k)]
    reused = len(tasks) - len(todo)
    if resume:
        say(f"resuming: {reused} of {len(tasks)} episodes already finished in {folder.path}")
    run = [tasks[i] for i in todo]
    for i in todo:  # a foreign file where an episode goes stops the run before it starts
        stem = folder.episode_stem(keys[i])
        check_free(folder, [f"trajectories/{stem}.npz", f"episodes/{stem}.json"])
    counts = {"finished": 0, "failed": 0}
    bar = step_bar = None
    if progress and run:
        from tqdm import tqdm

        bar = tqdm(total=len(run), desc="episodes", unit="ep", file=sys.stderr)
        if workers == 1 and backend == "process":
            step_bar = tqdm(total=sum(t.n_steps for t in run), desc="steps", unit="step",
                            file=sys.stderr, leave=False)

    def on_result(j: int, res: Episode | EpisodeError) -> None:
        task, key = run[j], keys[todo[j]]
        if isinstance(res, EpisodeError):
            folder.save_failure(key, res.summary, res.details)
            counts["failed"] += 1
            say(f"failed: {res.summary}")
        else:
            folder.save_episode(key, res)
            counts["finished"] += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{task.agent} s{task.seed}")

    interrupted: Interrupted | None = None
    try:
        run_sweep(run, workers=workers, backend=backend, ray_address=ray_address,
                  on_result=on_result, fail_fast=fail_fast,
                  step_progress=step_bar.update if step_bar is not None else None)
    except Interrupted as exc:
        interrupted = exc
    finally:
        if step_bar is not None:
            step_bar.close()
        if bar is not None:
            bar.close()
    return TaskRun(keys, reused, counts["finished"], counts["failed"], interrupted)
