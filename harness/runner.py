"""One closed-loop episode: run a controller in the environment and record everything.

:func:`run_episode` is a pure function of its arguments (so it can run in a worker process or
as a Ray task); :class:`EpisodeTask` holds those arguments in one picklable record and
:func:`run_task` runs it, turning any failure into an :class:`EpisodeError` that names the task.
"""

from __future__ import annotations

import gc
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robotenv import metrics
from robotenv.leaders import LeaderParams, reference
from robotenv.metrics import Episode
from robotenv.scenario import Scenario, get_scenario

__all__ = ["N_FRONT_STEPS", "EpisodeError", "EpisodeTask", "front_steps", "run_episode",
           "run_task"]

N_FRONT_STEPS = 5
"""Pareto fronts are recorded at this many steps per crossing window."""


def _leader_array(sc: Scenario, phases: np.ndarray) -> np.ndarray:
    rows = np.array(
        [[lead.w0, lead.phase, lead.ax, lead.ay, lead.ratio, lead.cx, lead.cy]
         for lead in sc.leaders],
        dtype=np.float64,
    )
    rows[:, 1] = phases
    return rows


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
    controller time; the recorded episode is the same with or without it. During the episode
    the objects alive before it are frozen out of Python's cyclic garbage collector
    (``gc.freeze``) and its automatic runs are off (restored after), as
    in a real-time control loop: one gen-2 collection inside an act cost 14-43 ms of CPU with
    mopso on a 6-robot suite scenario, against a longest solve of 8 ms with it off, and a full
    549-step episode leaves no cyclic garbage (``gc.collect()`` after it finds 0 objects).

    Args:
        agent_name: a name known to :func:`agents.make` (passed through unchanged, including
            any ``:variant`` suffix).
        scenario: preset name, TOML path or :class:`~robotenv.scenario.Scenario`.
        seed: seed of ``env.reset`` and ``controller.reset``.
        steps: episode length (default ``scenario.max_steps``).
        options: keyword arguments of the controller.
        reset_options: options of ``env.reset`` (``start_noise``, ``heading_noise``,
            ``phase_noise``, ...).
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
    cpu = np.empty(t_steps)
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
    gc.collect()
    gc.freeze()
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        for k in range(t_steps):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            actions = ctrl.act(obs, infos)
            wall[k] = time.perf_counter() - t0
            cpu[k] = time.thread_time() - c0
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
    finally:
        if gc_was_on:
            gc.enable()
        gc.unfreeze()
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
        act_cpu_times=cpu,
        status=tuple(status),
        iterations=iters,
        evaluations=evals,
        front_steps=np.array(f_steps, dtype=np.int64),
        fronts=tuple(fronts),
        front_chosen=np.array(chosen, dtype=np.int64),
        scenario_toml=sc.to_toml(),
    )


@dataclass(frozen=True)
class EpisodeTask:
    """The arguments of one :func:`run_episode` call (picklable, for workers and Ray)."""

    agent: str
    """Agent name as given to :func:`agents.make` (any ``:variant`` suffix included)."""
    scenario: Scenario
    """The scenario (already resolved)."""
    seed: int
    """Seed of the env and the controller."""
    steps: int | None = None
    """Episode length (``None``: the scenario's)."""
    options: Mapping[str, Any] = field(default_factory=dict)
    """Controller options."""
    reset_options: Mapping[str, Any] = field(default_factory=dict)
    """``env.reset`` options."""

    @property
    def n_steps(self) -> int:
        """The episode length that will run."""
        return int(self.steps) if self.steps is not None else int(self.scenario.max_steps)

    def describe(self) -> str:
        """``agent 'x', seed k`` (for messages)."""
        return f"agent {self.agent!r}, seed {self.seed}"


class EpisodeError(RuntimeError):
    """An episode failed; :attr:`summary` is one line, :attr:`details` the traceback."""

    def __init__(self, summary: str, details: str = ""):
        super().__init__(summary)
        self.summary = summary
        self.details = details

    def __reduce__(self):  # picklable across processes and Ray
        return (EpisodeError, (self.summary, self.details))


def run_task(task: EpisodeTask, progress: Callable[[int], None] | None = None) -> Episode:
    """Run one :class:`EpisodeTask`; failures become :class:`EpisodeError` naming the task."""
    try:
        return run_episode(
            task.agent, task.scenario, task.seed, task.steps, task.options,
            reset_options=task.reset_options, progress=progress,
        )
    except Exception as exc:
        raise EpisodeError(
            f"episode of {task.describe()} failed: {type(exc).__name__}: {exc}",
            traceback.format_exc(),
        ) from None
