"""Closed-loop runs of a controller in robotenv and the behaviour measures of issue 4.

Used by the tests (``tests/mpc``) and the benchmark (``scripts/_bench_mpc.py``); the general
evaluation with tables and figures is ``scripts/evaluate.py``'s business.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from agents.base import Controller
from robotenv.env import RobotTrackingEnv
from robotenv.leaders import LeaderParams, reference
from robotenv.metrics import DEFAULT_CROSSING_FACTOR
from robotenv.scenario import Scenario

__all__ = ["STANDSTILL_SPEED", "EpisodeStats", "longest_run", "run_episode"]

STANDSTILL_SPEED = 0.005
"""A robot moving slower than this [m/s] over a step is at a standstill."""
ENCOUNTER_DISTANCE = 1.0
"""Robots closer than this [m] are in an encounter (the crossing)."""
RECOVERED_ERROR = 0.1
"""Tracking error [m] below which a robot is back with its leader after an obstacle."""


@dataclass(frozen=True)
class EpisodeStats:
    """Closed-loop measures of one episode (all robots)."""

    steps: int
    """Env steps run."""
    rmse: np.ndarray
    """``(n,)`` tracking RMSE per robot over the whole episode [m]."""
    rmse_settled: np.ndarray
    """``(n,)`` tracking RMSE after the first 10 % of the episode (start transient) [m]."""
    final_error: np.ndarray
    """``(n,)`` mean tracking error over the last 5 % of the episode [m]."""
    min_robot_distance: float
    """Smallest centre distance between two robots [m] (inf for one robot)."""
    min_obstacle_clearance: float
    """Smallest air gap between a robot body and an obstacle [m] (inf without obstacles)."""
    robot_collisions: int
    """Steps with robot-robot contact."""
    obstacle_collisions: int
    """Steps with robot-obstacle contact."""
    constraint_violations: int
    """Applied actions outside |v_r|, |v_l| <= limit or |omega| <= limit (env's check)."""
    smoothness: float
    """Mean |u_k - u_{k-1}| over steps, robots and wheels [m/s]."""
    crossing_standstill: float
    """Longest standstill of a robot while another robot or its leader is near [s]: robots within
    1 m, or robots or leaders closer than the crossing windows of robotenv.metrics."""
    obstacle_recovery: float
    """Longest time from a leader leaving an obstacle's blocked zone until its robot is back
    within 0.1 m of it [s] (inf if it never is; 0 without obstacles)."""
    solve_times: np.ndarray = field(repr=False)
    """Controller time per step [s] (``act`` wall time), first call excluded."""
    first_call: float = 0.0
    """Wall time of the first ``act`` (compile / cache load) [s]."""
    wheels: np.ndarray = field(default=None, repr=False)
    """``(T, n, 2)`` applied wheel speeds."""
    poses: np.ndarray = field(default=None, repr=False)
    """``(T, n, 3)`` poses after every step."""
    statuses: dict = field(default_factory=dict)
    """Count of each ``last_result.status``."""


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of True in a 1-D boolean array."""
    best = cur = 0
    for m in np.asarray(mask, dtype=bool):
        cur = cur + 1 if m else 0
        best = max(best, cur)
    return best


def run_episode(
    controller: Controller,
    scenario: Scenario,
    seed: int = 0,
    *,
    max_steps: int | None = None,
    reset_options: dict | None = None,
) -> EpisodeStats:
    """Run ``controller`` for one episode of ``scenario`` and measure the behaviour.

    The env runs with ``collision_mode="continue"`` so that contacts are counted, not hidden by
    an early end; ``seed`` seeds both the env and the controller, ``reset_options`` go to
    ``env.reset`` (e.g. ``{"start_noise": 0.02}``).
    """
    env = RobotTrackingEnv(scenario, collision_mode="continue", max_cycles=max_steps)
    sc = env.scenario
    obs, infos = env.reset(seed=seed, options=reset_options)
    controller.reset(seed=seed)
    agents = env.possible_agents
    n = len(agents)
    leaders = LeaderParams(sc.leaders)
    leaders.phase = np.array([infos[a]["leader_phase"] for a in agents], dtype=np.float64)
    times, poses, wheels, err, dist, clr = [], [], [], [], [], []
    rcoll = ocoll = viol = 0
    statuses: dict[str, int] = {}
    while env.agents:
        t0 = time.perf_counter()
        act = controller.act(obs, infos)
        times.append(time.perf_counter() - t0)
        res = controller.last_result
        if res is not None:
            statuses[res.status] = statuses.get(res.status, 0) + 1
        obs, _, _, _, infos = env.step(act)
        inf = [infos[a] for a in agents]
        poses.append([i["pose"] for i in inf])
        wheels.append([i["wheels"] for i in inf])
        err.append([i["tracking_error"] for i in inf])
        dist.append(min(i["robot_distance"] for i in inf))
        clr.append(min(i["obstacle_clearance"] for i in inf))
        rcoll += any(i["robot_collision"] for i in inf)
        ocoll += any(i["obstacle_collision"] for i in inf)
        viol += sum(
            i["saturation"]["wheel_excess"] > 0 or i["saturation"]["omega_excess"] > 0 for i in inf
        )
    T = len(err)
    err_a = np.asarray(err)
    poses_a = np.asarray(poses)
    wheels_a = np.asarray(wheels)
    k0 = T // 10
    kf = max(T - max(T // 20, 1), 0)
    du = np.abs(np.diff(wheels_a, axis=0)) if T > 1 else np.zeros((1, n, 2))
    # standstill while another robot is near
    start_xy = np.array(sc.starts)[None, :, :2]
    xy = np.concatenate([start_xy, poses_a[:, :, :2]], axis=0)
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=-1) / sc.dt  # (T, n)
    crossing = 0
    if n > 1:
        d = np.linalg.norm(xy[1:, :, None, :] - xy[1:, None, :, :], axis=-1)
        d[:, np.arange(n), np.arange(n)] = np.inf
        # an encounter as robotenv.metrics.crossing_windows sees one: robots or their leaders
        # closer than DEFAULT_CROSSING_FACTOR safety distances
        limit = DEFAULT_CROSSING_FACTOR * sc.safety_distance
        ref, _, _ = reference(leaders, (sc.dt * np.arange(1, T + 1))[:, None])
        dl = np.linalg.norm(ref[:, :, None, :] - ref[:, None, :, :], axis=-1)
        dl[:, np.arange(n), np.arange(n)] = np.inf
        near = (d.min(axis=2) < max(ENCOUNTER_DISTANCE, limit)) | (dl.min(axis=2) < limit)
        crossing = max(longest_run((speed[:, i] < STANDSTILL_SPEED) & near[:, i])
                       for i in range(n))
    return EpisodeStats(
        steps=T,
        rmse=np.sqrt(np.mean(err_a**2, axis=0)),
        rmse_settled=np.sqrt(np.mean(err_a[k0:] ** 2, axis=0)),
        final_error=err_a[kf:].mean(axis=0),
        min_robot_distance=float(min(dist)),
        min_obstacle_clearance=float(min(clr)),
        robot_collisions=int(rcoll),
        obstacle_collisions=int(ocoll),
        constraint_violations=int(viol),
        smoothness=float(du.mean()),
        crossing_standstill=crossing * sc.dt,
        obstacle_recovery=_obstacle_recovery(sc, leaders, err_a),
        solve_times=np.asarray(times[1:]),
        first_call=times[0],
        wheels=wheels_a,
        poses=poses_a,
        statuses=statuses,
    )


def _obstacle_recovery(sc: Scenario, leaders: LeaderParams, err: np.ndarray) -> float:
    """Longest delay from a leader leaving an obstacle's blocked zone to its robot's recovery."""
    if not sc.obstacles:
        return 0.0
    T = err.shape[0]
    t = sc.dt * np.arange(1, T + 1)
    ref, _, _ = reference(leaders, t[:, None])
    worst = 0.0
    for o in sc.obstacles:
        blocked = o.radius + sc.robot.radius + sc.obstacle_margin
        inside = np.hypot(ref[..., 0] - o.x, ref[..., 1] - o.y) < blocked  # (T, n)
        for i in range(inside.shape[1]):
            exits = np.flatnonzero(inside[:-1, i] & ~inside[1:, i]) + 1
            for k in exits:
                ok = np.flatnonzero(err[k:, i] < RECOVERED_ERROR)
                delay = math.inf if len(ok) == 0 else ok[0] * sc.dt
                if len(ok) == 0 and T - k < 10 / sc.dt:
                    delay = 0.0  # the episode ends right after the exit: nothing to judge
                worst = max(worst, delay)
    return worst
