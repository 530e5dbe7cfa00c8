"""Run controllers in the environment, record the episodes, and report metrics, tables, figures.

Library part of ``scripts/evaluate.py`` (also ``robotenv-evaluate`` and
``python -m robotenv.evaluate``)::

    python scripts/evaluate.py --agent mopso                      # paper scenario, seed 0
    python scripts/evaluate.py --agent pso mopso ws --seeds 0-19 --scenario paper --out results/x
    python scripts/evaluate.py --agent all --scenario my.toml --workers 2 --gif
    python scripts/evaluate.py --agent ppo --model models/ppo_paper.zip

Pieces, each usable alone:

* :func:`run_episode` -- one closed-loop episode of one agent and seed, a pure function of its
  arguments (so it can run in a worker process or as a Ray task); returns an
  :class:`~robotenv.metrics.Episode`.
* :func:`run_sweep` -- many :class:`EpisodeTask` in order, serially, in local processes
  (``workers``) or as Ray tasks (``backend="ray"``); results do not depend on the backend
  (except the measured controller times).
* :func:`summarize` -- the summary (the JSON of issue 6) and one metrics record per episode.
* :func:`write_results` -- every output file, written into a staging folder and moved into
  place so that a re-run never mixes old and new files.
* :func:`main` -- the command line.

Outputs in ``--out``: ``summary.json``, ``summary.md``, ``episodes.csv``,
``trajectories/<agent>_seed<k>.npz``, ``figures/<agent>.png`` (the paper's panels, first seed),
``figures/comparison.png``, ``figures/<agent>_pareto.png`` (agents that report Pareto fronts),
``animations/<agent>.gif`` (with ``--gif``; ``.mp4`` with ``--video``) and ``manifest.json``
(the list of files, written last).
"""

from __future__ import annotations

import argparse
import csv
import importlib
import inspect
import io
import json
import math
import os
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from robotenv import metrics
from robotenv.io import atomic_write_bytes, atomic_write_text
from robotenv.leaders import LeaderParams, reference
from robotenv.metrics import Episode
from robotenv.scenario import Scenario, get_scenario, preset_names

__all__ = [
    "EpisodeTask",
    "build_parser",
    "evaluate",
    "main",
    "parse_seeds",
    "run_episode",
    "run_sweep",
    "summarize",
    "write_results",
]

RL_AGENTS = ("ppo", "sac", "td3")
"""Agents that need a saved model (``--model``); left out of ``--agent all`` without one."""
OUTPUTS = (
    "summary.json",
    "summary.md",
    "episodes.csv",
    "paper.md",
    "paper.json",
    "manifest.json",
    "trajectories",
    "figures",
    "animations",
)
"""Top-level names in an output folder that belong to an evaluation run (replaced on re-run)."""
N_FRONT_STEPS = 5
"""Pareto fronts are recorded at this many steps per crossing window."""


# --- one episode ---------------------------------------------------------------------------
def _leader_array(sc: Scenario, phases: np.ndarray) -> np.ndarray:
    rows = np.array(
        [[lead.w0, lead.phase, lead.ax, lead.ay, lead.ratio, lead.cx, lead.cy]
         for lead in sc.leaders],
        dtype=np.float64,
    )
    rows[:, 1] = phases
    return rows



class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Show defaults, except ``None`` and ``False`` (the help text says what those mean)."""

    def _get_help_string(self, action):
        if action.default in (None, False):
            return action.help
        return super()._get_help_string(action)

def front_steps(sc: Scenario, phases: np.ndarray, n_steps: int, per_window: int = N_FRONT_STEPS):
    """Steps at which to record Pareto fronts: evenly over each crossing window of the leaders.

    Falls back to ``per_window`` steps evenly over the episode when the leaders never come
    closer than :data:`robotenv.metrics.DEFAULT_CROSSING_FACTOR` safety distances.
    """
    lp = LeaderParams(sc.leaders)
    lp.phase = np.asarray(phases, dtype=np.float64)
    t = sc.dt * np.arange(n_steps)
    steps: list[int] = []
    if sc.n_robots > 1 and n_steps:
        ref, _, _ = reference(lp, t[:, None])
        d = ref[:, :, None, :] - ref[:, None, :, :]
        dist = np.sqrt(np.sum(d * d, axis=-1))
        idx = np.arange(sc.n_robots)
        dist[:, idx, idx] = np.inf
        near = dist.min(axis=(1, 2)) < metrics.DEFAULT_CROSSING_FACTOR * sc.safety_distance
        for a, b in metrics._runs(near):
            k = a + int(np.argmin(dist.min(axis=(1, 2))[a:b]))
            steps += np.linspace(a, b - 1, per_window).round().astype(int).tolist() + [k]
    if not steps and n_steps:
        steps = np.linspace(0, n_steps - 1, per_window).round().astype(int).tolist()
    return sorted(set(steps))


def run_episode(
    agent_name: str,
    scenario: str | Path | Scenario | None,
    seed: int,
    steps: int | None = None,
    options: Mapping[str, Any] | None = None,
    *,
    reset_options: Mapping[str, Any] | None = None,
    warmup: bool = True,
    progress: Callable[[int], None] | None = None,
) -> Episode:
    """Run one closed-loop episode and record everything.

    The environment runs with ``collision_mode="continue"`` (contacts are recorded, the
    episode goes on). Both the environment and the controller are reset with ``seed``. With
    ``warmup`` the controller acts once on the initial observation and is reset again before
    the recorded episode, so that one-off costs (JIT compilation, caches) do not count as
    controller time; the recorded episode is the same with or without it.

    Args:
        agent_name: a name known to :func:`agents.make`.
        scenario: preset name, TOML path or :class:`~robotenv.scenario.Scenario`.
        seed: seed of ``env.reset`` and ``controller.reset``.
        steps: episode length (default ``scenario.max_steps``).
        options: keyword arguments of the controller.
        reset_options: options of ``env.reset`` (``start_noise``, ``heading_noise``,
            ``phase_noise``).
        warmup: act once before the episode (see above).
        progress: called with 1 after every step (for progress bars).

    Returns:
        The recorded :class:`~robotenv.metrics.Episode`.
    """
    import agents
    from robotenv.env import RobotTrackingEnv

    sc = get_scenario(scenario)
    if steps is not None:
        sc = sc.replace(max_steps=int(steps))
    ctrl = agents.make(agent_name, sc, **dict(options or {}))
    env = RobotTrackingEnv(sc, collision_mode="continue")
    ropts = dict(reset_options or {})
    names = env.possible_agents
    if warmup:
        obs, infos = env.reset(seed=seed, options=ropts)
        ctrl.reset(seed)
        ctrl.act(obs, infos)
    obs, infos = env.reset(seed=seed, options=ropts)
    ctrl.reset(seed)
    n, t_steps = sc.n_robots, sc.max_steps
    phases = np.array([infos[a]["leader_phase"] for a in names], dtype=np.float64)
    record_fronts = set(front_steps(sc, phases, t_steps))
    poses = np.empty((t_steps + 1, n, 3))
    refs = np.empty((t_steps + 1, n, 2))
    wheels = np.empty((t_steps, n, 2))
    requested = np.empty((t_steps, n, 2))
    rewards = np.empty((t_steps, n))
    solve = np.empty(t_steps)
    wall = np.empty(t_steps)
    status: list[str] = []
    iters = np.zeros(t_steps, dtype=np.int64)
    evals = np.zeros(t_steps, dtype=np.int64)
    f_steps: list[int] = []
    fronts: list[np.ndarray] = []
    chosen: list[int] = []

    def _record_state(k: int, infos: Mapping[str, Mapping[str, Any]]) -> None:
        for i, a in enumerate(names):
            poses[k, i] = infos[a]["pose"]
            refs[k, i] = infos[a]["reference"]

    _record_state(0, infos)
    for k in range(t_steps):
        t0 = time.perf_counter()
        actions = ctrl.act(obs, infos)
        wall[k] = time.perf_counter() - t0
        res = ctrl.last_result
        requested[k] = np.stack([np.asarray(actions[a], dtype=np.float64) for a in names])
        solve[k] = wall[k] if res is None or res.solve_time is None else float(res.solve_time)
        status.append(str(res.status) if res is not None else "ok")
        if res is not None:
            iters[k], evals[k] = int(res.iterations), int(res.evaluations)
        if res is not None and k in record_fronts and res.front_F is not None:
            f_steps.append(k)
            fronts.append(np.asarray(res.front_F, dtype=np.float64))
            chosen.append(-1 if res.chosen is None else int(res.chosen))
        obs, rew, _, _, infos = env.step(actions)
        for i, a in enumerate(names):
            wheels[k, i] = infos[a]["wheels"]
            rewards[k, i] = rew[a]
        _record_state(k + 1, infos)
        if progress is not None:
            progress(1)
    env.close()
    rb = sc.robot
    return Episode(
        agent=agent_name,
        scenario=sc.name,
        seed=int(seed),
        dt=sc.dt,
        wheel_base=rb.wheel_base,
        robot_radius=rb.radius,
        max_wheel_speed=rb.max_wheel_speed,
        max_angular_rate=rb.max_angular_rate,
        safety_distance=sc.safety_distance,
        obstacle_margin=sc.obstacle_margin,
        obstacles=np.array([[o.x, o.y, o.radius] for o in sc.obstacles], float).reshape(-1, 3),
        leaders=_leader_array(sc, phases),
        times=sc.dt * np.arange(t_steps + 1),
        poses=poses,
        references=refs,
        wheels=wheels,
        requested=requested,
        rewards=rewards,
        solve_times=solve,
        act_times=wall,
        status=tuple(status),
        iterations=iters,
        evaluations=evals,
        front_steps=np.array(f_steps, dtype=np.int64),
        fronts=tuple(fronts),
        front_chosen=np.array(chosen, dtype=np.int64),
        scenario_toml=sc.to_toml(),
    )


# --- sweeps --------------------------------------------------------------------------------
@dataclass(frozen=True)
class EpisodeTask:
    """The arguments of one :func:`run_episode` call (picklable, for workers and Ray)."""

    agent: str
    """Agent name."""
    scenario: Scenario
    """The scenario (already resolved)."""
    seed: int
    """Seed."""
    steps: int | None = None
    """Episode length (``None``: the scenario's)."""
    options: Mapping[str, Any] = field(default_factory=dict)
    """Controller options."""
    reset_options: Mapping[str, Any] = field(default_factory=dict)
    """``env.reset`` options."""


class EpisodeError(RuntimeError):
    """An episode failed; the message names the agent and seed and holds the traceback."""


def run_task(task: EpisodeTask, progress: Callable[[int], None] | None = None) -> Episode:
    """Run one :class:`EpisodeTask`; failures become :class:`EpisodeError` naming the task."""
    try:
        return run_episode(
            task.agent, task.scenario, task.seed, task.steps, task.options,
            reset_options=task.reset_options, progress=progress,
        )
    except Exception as exc:
        raise EpisodeError(
            f"episode of agent {task.agent!r}, seed {task.seed} failed: "
            f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
        ) from None


BACKENDS = ("process", "ray")


def run_sweep(
    tasks: Sequence[EpisodeTask],
    *,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    progress: Callable[[EpisodeTask], None] | None = None,
    step_progress: Callable[[int], None] | None = None,
) -> list[Episode]:
    """Run every task and return the episodes in task order.

    ``workers == 1`` with the process backend runs in this process; more workers use a
    ``ProcessPoolExecutor`` with the ``spawn`` start method (safe with threads and compiled
    code). ``backend="ray"`` submits :func:`run_task` as Ray tasks to the cluster at
    ``ray_address`` (or a local one). ``progress`` is called with each finished task;
    ``step_progress`` after every step, in serial runs only.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    results: list[Episode | None] = [None] * len(tasks)
    if backend == "ray":
        return _run_ray(tasks, workers, ray_address, progress)
    if workers == 1 or len(tasks) <= 1:
        for i, task in enumerate(tasks):
            results[i] = run_task(task, step_progress)
            if progress is not None:
                progress(task)
        return results  # type: ignore[return-value]
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx) as pool:
        futures = {pool.submit(run_task, task): i for i, task in enumerate(tasks)}
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                if progress is not None:
                    progress(tasks[i])
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    return results  # type: ignore[return-value]


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            "the ray backend needs Ray: pip install ray (or pip install 'ray[default]')"
        ) from exc
    return ray


def _run_ray(tasks, workers, ray_address, progress) -> list[Episode]:
    ray = _import_ray()
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if ray_address:
            kwargs["address"] = ray_address
        else:
            kwargs["num_cpus"] = workers
        ray.init(**kwargs)
    remote = ray.remote(run_task)
    refs = [remote.remote(t) for t in tasks]
    index = {r: i for i, r in enumerate(refs)}
    results: list[Episode | None] = [None] * len(tasks)
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for r in done:
            i = index[r]
            results[i] = ray.get(r)
            if progress is not None:
                progress(tasks[i])
    return results  # type: ignore[return-value]


# --- summary -------------------------------------------------------------------------------
def _finite_or_none(x: Any) -> Any:
    """JSON has no inf/NaN: write them as null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Mapping):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, np.generic):
        return _finite_or_none(x.item())
    return x


def summarize(
    episodes: Sequence[Episode],
    *,
    settling_time: float | None = None,
    skipped: Mapping[str, str] | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The summary of a sweep (the keys of issue 6, plus more) and one record per episode.

    Per agent, over its seeds: ``rmse_m``, ``rmse_settled_m``, ``smoothness`` are means;
    ``collisions`` and ``constraint_violations`` sums; ``min_robot_distance_m`` and
    ``min_obstacle_clearance_m`` the smallest over seeds (worst case); ``step_ms`` the median,
    95th percentile and maximum of all steps of all seeds pooled. ``stats`` gives mean, std and
    worst of every metric, ``robots`` the per-robot detail. Non-finite numbers (a distance to
    no other robot, a metric that is undefined) are ``null``.
    """
    records = [
        metrics.episode_metrics(ep, settling_time=settling_time) for ep in episodes
    ]
    by_agent: dict[str, list[int]] = {}
    for i, ep in enumerate(episodes):
        by_agent.setdefault(ep.agent, []).append(i)
    seeds = sorted({ep.seed for ep in episodes})
    out: dict[str, Any] = {
        "scenario": episodes[0].scenario if episodes else "",
        "seeds": seeds,
        "steps": episodes[0].n_steps if episodes else 0,
        "dt": episodes[0].dt if episodes else None,
        "settling_time_s": records[0]["settling_time_s"] if records else None,
        "agents": {},
    }
    for name, idx in by_agent.items():
        recs = [records[i] for i in idx]
        agg = metrics.aggregate(recs)
        st = metrics.step_times([episodes[i] for i in idx])
        s = agg["stats"]
        out["agents"][name] = {
            "episodes": len(idx),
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
            "crossing_standstill_s": s["crossing_standstill_s"]["worst"],
            "crossing_min_speed_ratio": s["crossing_min_speed_ratio"]["worst"],
            "crossing_max_path_deviation_m": s["crossing_max_path_deviation_m"]["worst"],
            "seeds": [episodes[i].seed for i in idx],
            "stats": s,
            "robots": agg["robots"],
        }
    if skipped:
        out["skipped"] = dict(skipped)
    return _finite_or_none(out), records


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
    ("step_median", "step median [ms]"),
    ("step_p95", "step p95 [ms]"),
    ("step_max", "step max [ms]"),
    ("realtime_margin", "RT margin"),
    ("cost", "cost"),
)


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
    """``summary.md``: the table and what each column means."""
    settle = summary.get("settling_time_s")
    lines = [
        f"# Evaluation on `{summary['scenario']}`",
        "",
        f"Seeds {summary['seeds']}, {summary['steps']} steps of {summary['dt']} s each.",
        "",
        summary_table(summary),
        "",
        "Columns (defined in `robotenv.metrics`; aggregated over seeds):",
        "",
        "- RMSE: root-mean-square distance to the own leader over all robots and steps (mean "
        "over seeds); *settled*: only samples after "
        f"{_fmt(settle, 2)} s (10 % of the episode by default); max err settled: worst case.",
        "- collisions: contact events (robot pairs and robot-obstacle), summed over seeds; near "
        "misses: runs below the safety distance / obstacle margin that never touched.",
        "- min robot dist: smallest centre-to-centre distance; min obst clearance: smallest air "
        "gap between a robot body and an obstacle (negative: overlap); both worst over seeds.",
        "- violations: (step, robot) pairs where the *requested* wheel speeds exceed "
        "|v| <= vmax or |omega| <= wmax (summed over seeds).",
        "- mean abs du: mean |u_k - u_(k-1)| of the applied wheel speeds; TV(omega): total "
        "variation of the angular rate per robot (both: mean over seeds; lower is smoother).",
        "- step: controller time per step, all steps of all seeds pooled; RT margin: "
        "1 - max / dt.",
        "- cost: closed-loop cost, the negated sum of the environment's rewards over robots and "
        "steps (mean over seeds).",
    ]
    if summary.get("skipped"):
        lines += ["", "Skipped agents:", ""]
        lines += [f"- `{k}`: {v}" for k, v in summary["skipped"].items()]
    return "\n".join(lines) + "\n"


def episodes_csv(records: Sequence[Mapping[str, Any]]) -> str:
    """``episodes.csv``: one row per agent x seed, scalars then per-robot columns."""
    if not records:
        return ""
    scalar_keys = [k for k in records[0] if k != "robots"]
    robot_keys = [
        f"{r}.{k}" for r, d in records[0]["robots"].items() for k in d
    ]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(scalar_keys + robot_keys)
    for rec in records:
        row = [rec[k] for k in scalar_keys]
        row += [rec["robots"][rk.split(".")[0]][rk.split(".", 1)[1]] for rk in robot_keys]
        w.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return buf.getvalue()


# --- writing -------------------------------------------------------------------------------
class _Staging:
    """A folder beside the outputs; :meth:`commit` replaces the known outputs with its files."""

    def __init__(self, out: Path):
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self.path = out / f".staging-{os.getpid()}-{time.time_ns()}"
        self.path.mkdir()

    def commit(self) -> list[str]:
        out = self.out
        old_manifest = out / "manifest.json"
        old: list[str] = []
        if old_manifest.exists():
            try:
                old = list(json.loads(old_manifest.read_text()).get("files", []))
            except (ValueError, OSError):
                old = []
            old_manifest.unlink()
        # first remove every old output, then move the new ones in: never a mix
        for name in set(OUTPUTS) | {p.split("/")[0] for p in old}:
            target = out / name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            elif target.exists() or target.is_symlink():
                target.unlink()
        files = sorted(
            str(p.relative_to(self.path)) for p in self.path.rglob("*") if p.is_file()
        )
        for entry in sorted(self.path.iterdir()):
            os.replace(entry, out / entry.name)
        self.path.rmdir()
        manifest = {"files": files + ["manifest.json"], "written": datetime.now().isoformat()}
        atomic_write_text(old_manifest, json.dumps(manifest, indent=1) + "\n")
        return manifest["files"]

    def abort(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def write_results(
    out: str | Path,
    episodes: Sequence[Episode],
    *,
    settling_time: float | None = None,
    skipped: Mapping[str, str] | None = None,
    figures: bool = True,
    animation: str | None = None,
    report: Callable[[Path, dict[str, Any], list[dict[str, Any]], Sequence[Episode]], None]
    | None = None,
) -> dict[str, Any]:
    """Write every output of a sweep into ``out`` and return the summary.

    Files are first written (each atomically) into a staging folder inside ``out``; then the
    known outputs of an earlier run (:data:`OUTPUTS` and the files of its ``manifest.json``)
    are removed and the new ones moved in, and ``manifest.json`` is written last. Other files
    in ``out`` are left alone.

    Args:
        out: output folder (created if missing).
        episodes: the recorded episodes.
        settling_time: see :func:`robotenv.metrics.resolve_settling_time`.
        skipped: agents left out and why (reported in the summary).
        figures: draw the PNG figures.
        animation: ``None``, ``"gif"`` or ``"mp4"``: animate the first seed of every agent.
        report: an extra writer ``report(staging_dir, summary, records, episodes)`` (used by
            :mod:`robotenv.paper` for ``paper.md``).
    """
    out = Path(out)
    summary, records = summarize(episodes, settling_time=settling_time, skipped=skipped)
    stage = _Staging(out)
    try:
        d = stage.path
        atomic_write_text(d / "summary.json", json.dumps(summary, indent=2) + "\n")
        atomic_write_text(d / "summary.md", summary_markdown(summary))
        atomic_write_text(d / "episodes.csv", episodes_csv(_finite_or_none(records)))
        for ep in episodes:
            atomic_write_bytes(
                d / "trajectories" / f"{ep.agent}_seed{ep.seed}.npz", ep.to_npz_bytes()
            )
        first: dict[str, Episode] = {}
        for ep in episodes:
            first.setdefault(ep.agent, ep)
        if figures and first:
            _write_figures(d / "figures", first)
        if animation and first:
            from robotenv.plots import write_animation

            for name, ep in first.items():
                write_animation(ep, d / "animations" / f"{name}.{animation}")
        if report is not None:
            report(d, summary, records, episodes)
        stage.commit()
    except BaseException:
        stage.abort()
        raise
    return summary


def _write_figures(d: Path, first: Mapping[str, Episode]) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from robotenv import plots

    for name, ep in first.items():
        sc = ep.rebuild_scenario()
        plots.save_figure(plots.episode_figure(ep, sc), d / f"{name}.png")
        fig = plots.pareto_figure(ep)
        if fig is not None:
            plots.save_figure(fig, d / f"{name}_pareto.png")
    plots.save_figure(plots.comparison_figure(first), d / "comparison.png")


# --- the whole run -------------------------------------------------------------------------
def evaluate(
    agents_: Sequence[str],
    scenario: str | Path | Scenario | None,
    seeds: Sequence[int],
    *,
    out: str | Path,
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
    report: Callable[..., None] | None = None,
) -> dict[str, Any]:
    """Sweep ``agents_ x seeds`` on ``scenario``, write all outputs to ``out``, return the summary.

    ``options`` maps agent names to controller keyword arguments. ``progress`` shows tqdm bars
    (over episodes, and over steps in serial runs) on stderr.
    """
    sc = get_scenario(scenario)
    options = options or {}
    tasks = [
        EpisodeTask(a, sc, int(s), steps, dict(options.get(a, {})), dict(reset_options or {}))
        for a in agents_
        for s in seeds
    ]
    bar = step_bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc="episodes", unit="ep", file=sys.stderr)
        if workers == 1 and backend == "process":
            step_bar = tqdm(total=len(tasks) * (steps or sc.max_steps), desc="steps",
                            unit="step", file=sys.stderr, leave=False)
    try:
        episodes = run_sweep(
            tasks,
            workers=workers,
            backend=backend,
            ray_address=ray_address,
            progress=(lambda t: (bar.update(1), bar.set_postfix_str(f"{t.agent} s{t.seed}")))
            if bar is not None else None,
            step_progress=step_bar.update if step_bar is not None else None,
        )
    finally:
        if step_bar is not None:
            step_bar.close()
        if bar is not None:
            bar.close()
    return write_results(
        out, episodes, settling_time=settling_time, skipped=skipped, figures=figures,
        animation=animation, report=report,
    )


# --- command line --------------------------------------------------------------------------
def check_run_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[int]:
    """Check ``--seeds``, ``--steps`` and ``--workers`` (shared with ``robotenv.paper``).

    Returns the seeds; a bad value ends the program through ``parser.error``.
    """
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        parser.error(str(exc))
    if args.steps is not None and args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    return seeds


def parse_seeds(text: str) -> list[int]:
    """Parse ``"0-19"``, ``"0,3,5"`` or a mix (``"0-3,7"``) into sorted unique seeds >= 0."""
    seeds: set[int] = set()
    hint = "use a list or inclusive range of integers >= 0, e.g. '0-19', '0,3,5' or '0-3,7'"
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(not p for p in parts):
        raise ValueError(f"bad --seeds {text!r}: {hint}")
    for p in parts:
        lo, sep, hi = p.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"bad --seeds {text!r}: {p!r} is not an integer or a range; "
                             f"{hint}") from None
        if a < 0 or b < 0:
            raise ValueError(f"bad --seeds {text!r}: seeds must be >= 0; {hint}")
        if b < a:
            raise ValueError(f"bad --seeds {text!r}: range {p!r} runs backwards; {hint}")
        seeds.update(range(a, b + 1))
    return sorted(seeds)


def _agent_class(name: str):
    """Import the class registered as ``name`` (raises ImportError/AttributeError on failure)."""
    import agents

    target = agents.target(name)
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr), target


def _required_options(cls) -> list[str]:
    """Keyword arguments of a controller class without a default (besides the scenario)."""
    params = list(inspect.signature(cls).parameters.values())[1:]
    return [
        p.name for p in params
        if p.default is inspect.Parameter.empty
        and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]


def _parse_models(values: Sequence[str] | None) -> tuple[str | None, dict[str, str]]:
    bare: str | None = None
    named: dict[str, str] = {}
    for v in values or []:
        name, sep, path = v.partition("=")
        if sep and name in RL_AGENTS:
            named[name] = path
        else:
            if bare is not None:
                raise ValueError("give one bare --model PATH, or NAME=PATH per RL agent")
            bare = v
    return bare, named


def _model_exists(path: str) -> bool:
    p = Path(path)
    return p.exists() or p.with_name(p.name + ".zip").exists()


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The argument parser of :func:`main`."""
    import agents

    names = agents.available()
    p = argparse.ArgumentParser(
        prog=prog,
        description="Run controllers in the robotenv environment and report metrics, tables "
        "and figures.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--agent", nargs="+", required=True, metavar="NAME",
                   help=f"one or more of: {', '.join(names)} (pso, mopso, ws also as "
                   "NAME:paper, the paper's formulation); or 'all' (every agent that can "
                   "be built; ppo/sac/td3 only with --model NAME=PATH)")
    p.add_argument("--scenario", default="paper",
                   help=f"preset ({', '.join(preset_names())}) or a .toml file")
    p.add_argument("--seeds", default="0", help="seeds: '0-19', '0,3,5' or '0-3,7'")
    p.add_argument("--steps", type=int, default=None,
                   help="episode length in steps (default: the scenario's)")
    p.add_argument("--out", default=None,
                   help="output folder (default: results/<timestamp>/)")
    p.add_argument("--workers", type=int, default=1, help="episodes run in parallel processes")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="'process' (local processes) or 'ray' (Ray tasks; pip install ray)")
    p.add_argument("--ray-address", default=None,
                   help="address of a running Ray cluster (default: start a local one)")
    anim = p.add_mutually_exclusive_group()
    anim.add_argument("--gif", action="store_true", help="animate one episode per agent (GIF)")
    anim.add_argument("--video", action="store_true",
                      help="animate one episode per agent (MP4; needs imageio-ffmpeg)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--settling-time", type=float, default=None,
                   help="settling time [s] for the settled metrics (default: 10%% of the "
                   "episode)")
    p.add_argument("--model", action="append", default=None, metavar="[NAME=]PATH",
                   help="saved policy of an RL agent (ppo, sac); NAME=PATH with --agent all")
    for k, h in (("start-noise", "std of the start position offset [m]"),
                 ("heading-noise", "half-width of the start heading offset [rad]"),
                 ("phase-noise", "half-width of the leader phase offset [rad]")):
        p.add_argument(f"--{k}", type=float, default=0.0, help=f"env.reset option: {h}")
    p.add_argument("--paper", action="store_true",
                   help="reproduce the paper instead (robotenv.paper; its own options: "
                   "--out --seeds --steps --workers --agents --gif --quiet)")
    p.add_argument("--quiet", action="store_true", help="no progress bars, no table")
    p.add_argument("--json", action="store_true",
                   help="print the summary as JSON on stdout (and nothing else there)")
    return p


@dataclass
class _Plan:
    agents: list[str]
    options: dict[str, dict[str, Any]]
    skipped: dict[str, str]
    scenario: Scenario
    seeds: list[int]
    out: Path


def _plan(args: argparse.Namespace, parser: argparse.ArgumentParser) -> _Plan:
    """Check every argument before anything runs; ``parser.error`` on the first bad one."""
    import agents

    names = agents.available()
    try:
        sc = get_scenario(args.scenario)
    except ValueError as exc:
        parser.error(str(exc))
    seeds = check_run_args(parser, args)
    if args.settling_time is not None and not (
        math.isfinite(args.settling_time) and args.settling_time >= 0
    ):
        parser.error(f"--settling-time must be a number >= 0, got {args.settling_time}")
    for k in ("start_noise", "heading_noise", "phase_noise"):
        v = getattr(args, k)
        if not (math.isfinite(v) and v >= 0):
            parser.error(f"--{k.replace('_', '-')} must be a number >= 0, got {v}")
    if args.backend == "ray":
        try:
            _import_ray()
        except ImportError as exc:
            parser.error(str(exc))
    if args.video:
        try:
            import imageio  # noqa: F401
        except ImportError:
            parser.error("--video needs imageio and ffmpeg: pip install imageio imageio-ffmpeg "
                         "(or use --gif)")
    unknown = [a for a in args.agent
               if a != "all" and a not in agents.available(with_variants=True)]
    if unknown:
        parser.error(f"unknown agent(s) {', '.join(map(repr, unknown))}; valid: "
                     f"{', '.join(names)}, all")
    try:
        bare, named = _parse_models(args.model)
    except ValueError as exc:
        parser.error(str(exc))
    use_all = "all" in args.agent
    explicit = [a for a in dict.fromkeys(args.agent) if a != "all"]
    if bare is not None:
        rl_named = [a for a in explicit if a in RL_AGENTS]
        if not rl_named:
            parser.error("a bare --model PATH needs an RL agent named in --agent (ppo, sac); "
                         "with --agent all give --model ppo=PATH or --model sac=PATH")
        named.update(dict.fromkeys(rl_named, bare))
    for a, path in named.items():
        if not _model_exists(path):
            parser.error(f"--model for {a}: file {path!r} not found")
    chosen: list[str] = []
    options: dict[str, dict[str, Any]] = {}
    skipped: dict[str, str] = {}
    for name in (names if use_all else explicit):
        opts = {"model": named[name]} if name in named else {}
        try:
            cls, target = _agent_class(name)
        except Exception as exc:  # noqa: BLE001 - any import failure is reported by name
            msg = (f"its module ({_target(name)}) cannot be imported: "
                   f"{type(exc).__name__}: {exc}")
            if use_all and name not in explicit:
                skipped[name] = msg
                continue
            parser.error(f"agent {name!r} cannot be loaded: {msg}")
        missing = [o for o in _required_options(cls) if o not in opts]
        if name in RL_AGENTS and "model" not in opts:
            missing = sorted(set(missing) | {"model"})
        if missing:
            if use_all and name not in explicit:
                skipped[name] = f"needs {', '.join(missing)} (give --model {name}=PATH)"
                continue
            parser.error(f"agent {name!r} needs {', '.join('--' + m for m in missing)} "
                         "(--model PATH: a saved policy)")
        try:
            inspect.signature(cls).bind(sc, **opts)
        except TypeError as exc:
            parser.error(f"agent {name!r}: bad options {sorted(opts)}: {exc}")
        if use_all and name not in explicit:
            # 'all' means every agent that can actually be built here
            try:
                agents.make(name, sc, **opts)
            except Exception as exc:  # noqa: BLE001
                skipped[name] = f"cannot be built: {type(exc).__name__}: {exc}"
                continue
        chosen.append(name)
        if opts:
            options[name] = opts
    if not chosen:
        parser.error(f"no agent can run; skipped: {skipped}")
    out = Path(args.out) if args.out else Path("results") / datetime.now().strftime(
        "%Y%m%d-%H%M%S"
    )
    return _Plan(chosen, options, skipped, sc, seeds, out)


def _target(name: str) -> str:
    import agents

    return agents.target(name) if name in agents.available(with_variants=True) else "?"


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """The command line (see the module docstring); returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--paper" in argv:
        from robotenv.paper import main as paper_main

        return paper_main([a for a in argv if a != "--paper"], prog=prog)
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    plan = _plan(args, parser)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    for name, why in plan.skipped.items():
        say(f"skipping {name}: {why}")
    show_bars = not args.quiet and sys.stderr.isatty()
    reset_options = {
        k: getattr(args, k) for k in ("start_noise", "heading_noise", "phase_noise")
        if getattr(args, k) > 0
    }
    try:
        summary = evaluate(
            plan.agents, plan.scenario, plan.seeds, out=plan.out, steps=args.steps,
            options=plan.options, reset_options=reset_options, workers=args.workers,
            backend=args.backend, ray_address=args.ray_address,
            settling_time=args.settling_time, figures=not args.no_figures,
            animation="gif" if args.gif else "mp4" if args.video else None,
            skipped=plan.skipped, progress=show_bars,
        )
    except EpisodeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary, indent=2))
    elif not args.quiet:
        print(summary_table(summary))
    say(f"wrote {plan.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
