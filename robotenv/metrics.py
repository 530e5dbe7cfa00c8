"""Closed-loop metrics of a recorded episode, each defined once, as pure functions.

An :class:`Episode` holds everything recorded while a controller ran in the environment: the
poses after reset and after every step, the leaders' reference points, the wheel speeds the
controller requested and those the environment applied, rewards, controller times and, for
MOPSO, Pareto fronts at a few steps. Every metric below is a function of an :class:`Episode`
alone; :func:`episode_metrics` collects them into one flat record and :func:`aggregate` combines
records over seeds.

Conventions, stated once:

* Samples. ``times[k] = k dt`` for ``k = 0..T``; ``poses[k]`` is the state at ``times[k]``
  (``k = 0`` right after reset); ``wheels[k]`` is the action held over ``[t_k, t_{k+1})``.
  Tracking metrics use the states the controller produced, ``k = 1..T``.
* Settling time. Tracking "after settling" uses the samples with ``t_k >= t_settle``; by default
  ``t_settle`` is :data:`DEFAULT_SETTLING_FRACTION` (10 %) of the recorded duration, so it
  scales with the scenario (31.4 s of the 314 s ``paper`` lap, 3.1 s of ``paper-fast``).
* Contacts follow the environment: robots touch when their centres are closer than two body
  radii; a robot touches an obstacle when the air gap is negative (moving obstacles at their
  centres at the same sample, :attr:`Episode.obstacle_centres`). A *collision* is an event: a
  maximal run of consecutive samples in contact, counted once per robot pair or per
  (robot, obstacle). A *near miss* is a run below the safety distance (robots) or the obstacle
  margin (obstacles) that never reaches contact.
* Constraint violations are counted on the actions the controller *requested* (before the
  environment's saturation), per (step, robot), against eqs. (15)-(16) with an absolute
  tolerance :data:`CONSTRAINT_TOL` that absorbs the float32 rounding of actions.
* Times are reported in milliseconds; distances in metres.
"""

from __future__ import annotations

import functools
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np

from robotenv.dynamics import wheels_to_body
from robotenv.geometry import obstacle_clearance, pairwise_distances
from robotenv.leaders import LeaderParams, reference
from robotenv.scenario import Scenario

__all__ = [
    "CONSTRAINT_TOL",
    "DEFAULT_CROSSING_FACTOR",
    "DEFAULT_RECOVERY_FROM",
    "DEFAULT_RECOVERY_TO",
    "DEFAULT_SETTLING_FRACTION",
    "DEFAULT_SPEED_SMOOTHING",
    "DEFAULT_STANDSTILL_AVERAGING",
    "DEFAULT_STANDSTILL_PACE",
    "DEFAULT_STANDSTILL_SPEED",
    "WORST",
    "ConstraintReport",
    "CrossingBehaviour",
    "Episode",
    "StepTimes",
    "aggregate",
    "closed_loop_cost",
    "collisions",
    "constraint_violations",
    "crossing_behaviour",
    "crossing_windows",
    "episode_metrics",
    "forced_tracking_errors",
    "longest_standstill",
    "max_tracking_error",
    "mean_control_change",
    "min_obstacle_clearance",
    "min_robot_distance",
    "near_misses",
    "omega_total_variation",
    "path_deviation",
    "recovery_time",
    "recovery_times",
    "reference_speeds",
    "resolve_settling_time",
    "smoothness",
    "speeds",
    "standstills",
    "step_times",
    "tracking_errors",
    "tracking_rmse",
    "tracking_rmse_bound",
    "unforced_tracking_rmse",
]

DEFAULT_SETTLING_FRACTION = 0.10
"""Default settling time as a fraction of the recorded episode duration."""
DEFAULT_STANDSTILL_SPEED = 0.005
"""Default speed [m/s] below which a robot counts as standing still (:func:`standstills`)."""
DEFAULT_STANDSTILL_AVERAGING = 2.0
"""Default window [s] over which a robot's net displacement is compared with the standstill
speed (:func:`standstills`): long enough to average out wheel-speed jitter, short enough that a
3 s stall is seen."""
DEFAULT_STANDSTILL_PACE = 0.5
"""Default fraction of its leader's pace at or above which a robot does not stand still, however
slow both are (:func:`standstills`): under observation and actuation noise a robot that follows
a leader crawling at about the standstill speed jitters across that bar while it keeps up; 1 is
the measure without this part (the reports before the sixth session)."""
DEFAULT_CROSSING_FACTOR = 4.0
"""A crossing window lasts while the leaders are closer than this many safety distances."""
DEFAULT_SPEED_SMOOTHING = 1.0
"""Averaging time [s] of the speed ratio in :func:`crossing_behaviour`."""
CONSTRAINT_TOL = 1e-6
"""Absolute tolerance [m/s, rad/s] on the limits before a requested action counts as violating."""

_LEADER_FIELDS = ("w0", "phase", "ax", "ay", "ratio", "cx", "cy")


# --- the record ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Episode:
    """Everything recorded in one closed-loop episode (``T`` steps, ``n`` robots)."""

    agent: str
    """Controller name (as given to :func:`agents.make`)."""
    scenario: str
    """Scenario name."""
    seed: int
    """Seed given to ``env.reset`` and ``controller.reset``."""
    dt: float
    """Sampling time [s]."""
    wheel_base: float
    """Wheel base b [m]."""
    robot_radius: float
    """Body radius [m]."""
    max_wheel_speed: float
    """Wheel-speed limit [m/s] (eq. 15)."""
    max_angular_rate: float
    """Angular-rate limit [rad/s] (eq. 16)."""
    safety_distance: float
    """Robot-robot safety distance, centre to centre [m]."""
    obstacle_margin: float
    """Clearance to keep from obstacles [m]."""
    obstacles: np.ndarray
    """``(m, 3)`` obstacle centre x, y (at t = 0) and radius [m]."""
    leaders: np.ndarray
    """``(n, 7)`` leader parameters in use: w0, phase, ax, ay, ratio, cx, cy."""
    times: np.ndarray
    """``(T + 1,)`` sample times [s]."""
    poses: np.ndarray
    """``(T + 1, n, 3)`` robot poses (x, y, theta)."""
    references: np.ndarray
    """``(T + 1, n, 2)`` leader positions [m]."""
    wheels: np.ndarray
    """``(T, n, 2)`` applied (saturated) wheel speeds (v_r, v_l) [m/s]."""
    requested: np.ndarray
    """``(T, n, 2)`` wheel speeds the controller requested [m/s]."""
    rewards: np.ndarray
    """``(T, n)`` rewards returned by the environment."""
    solve_times: np.ndarray
    """``(T,)`` controller time per step [s] (``StepResult.solve_time``, else the wall time)."""
    act_times: np.ndarray | None = None
    """``(T,)`` wall time of ``controller.act`` measured by the evaluator [s]."""
    act_cpu_times: np.ndarray | None = None
    """``(T,)`` CPU time of the evaluating thread during ``controller.act`` [s]
    (``time.thread_time``): the work, without the time the thread was pre-empted."""
    status: tuple[str, ...] = ()
    """Solver status per step (empty if not recorded)."""
    iterations: np.ndarray | None = None
    """``(T,)`` optimizer iterations per step (``StepResult.iterations``)."""
    evaluations: np.ndarray | None = None
    """``(T,)`` candidate evaluations per step (``StepResult.evaluations``)."""
    front_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """``(K,)`` steps at which a Pareto front was recorded."""
    fronts: tuple[np.ndarray, ...] = ()
    """``K`` arrays ``(n_rep, n_obj)``: the repository's objective values at those steps."""
    front_chosen: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """``(K,)`` index of the applied member in each front (-1 if unknown)."""
    scenario_toml: str = ""
    """The full scenario as TOML, so the episode can be re-simulated or redrawn."""
    obstacle_paths: np.ndarray | None = None
    """``(T + 1, m, 2)`` obstacle centres at each sample time [m]; None: computed when needed
    (static at :attr:`obstacles`, or the motion read from :attr:`scenario_toml`)."""

    # --- derived -------------------------------------------------------------------------
    @property
    def n_robots(self) -> int:
        """Number of robots."""
        return int(self.poses.shape[1])

    @property
    def n_steps(self) -> int:
        """Number of steps T."""
        return int(self.wheels.shape[0])

    @property
    def duration(self) -> float:
        """Recorded duration T dt [s]."""
        return self.n_steps * self.dt

    @functools.cached_property
    def obstacle_centres(self) -> np.ndarray:
        """``(T + 1, m, 2)`` obstacle centres at every sample time [m] (moving obstacles too).

        :attr:`obstacle_paths` if recorded; else the t = 0 centres held still, unless the
        scenario TOML has moving obstacles, whose motion is then evaluated at :attr:`times`
        (episodes written before moving obstacles load and measure as before).
        """
        if self.obstacle_paths is not None:
            return np.asarray(self.obstacle_paths, dtype=np.float64)
        static = np.broadcast_to(self.obstacles[:, :2], (len(self.times), len(self.obstacles), 2))
        if not len(self.obstacles) or "motion =" not in self.scenario_toml:
            return static
        from robotenv.obstacles import obstacle_states

        sc = self.rebuild_scenario()
        if len(sc.obstacles) != len(self.obstacles):
            raise ValueError(
                f"episode has {len(self.obstacles)} obstacles but its scenario_toml "
                f"{len(sc.obstacles)}"
            )
        pos, _ = obstacle_states(sc.obstacles, self.times)
        return pos

    @property
    def leader_params(self) -> LeaderParams:
        """The leaders as :class:`~robotenv.leaders.LeaderParams` (with the phases in use)."""
        lp = LeaderParams([])
        lp.__setstate__({k: self.leaders[:, i].astype(float) for i, k in enumerate(_LEADER_FIELDS)})
        return lp

    def rebuild_scenario(self) -> Scenario:
        """The scenario the episode ran in, read back from :attr:`scenario_toml`."""
        import sys

        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover
            import tomli as tomllib
        if not self.scenario_toml:
            raise ValueError("this episode was recorded without its scenario (scenario_toml)")
        return Scenario.from_dict(tomllib.loads(self.scenario_toml), source="episode")

    # --- construction from a trajectory --------------------------------------------------
    @classmethod
    def from_trajectory(
        cls,
        scenario: Scenario,
        poses: np.ndarray,
        wheels: np.ndarray,
        *,
        requested: np.ndarray | None = None,
        references: np.ndarray | None = None,
        rewards: np.ndarray | None = None,
        solve_times: np.ndarray | None = None,
        agent: str = "manual",
        seed: int = 0,
        phases: Sequence[float] | None = None,
    ) -> Episode:
        """Build an episode from poses and actions, with the scenario's limits and leaders.

        Missing pieces default to: ``requested = wheels``, references from the leaders at
        ``k dt``, zero rewards and zero solve times.
        """
        poses = np.asarray(poses, dtype=np.float64)
        wheels = np.asarray(wheels, dtype=np.float64)
        t_steps = wheels.shape[0]
        if poses.shape != (t_steps + 1, scenario.n_robots, 3):
            raise ValueError(
                f"poses must have shape (T + 1, n, 3) = ({t_steps + 1}, {scenario.n_robots}, 3) "
                f"for wheels of shape {wheels.shape}, got {poses.shape}"
            )
        leaders = np.array(
            [[getattr(lead, k) for k in _LEADER_FIELDS] for lead in scenario.leaders], float
        )
        if phases is not None:
            leaders[:, 1] = np.asarray(phases, dtype=np.float64)
        times = scenario.dt * np.arange(t_steps + 1)
        if references is None:
            lp = LeaderParams(scenario.leaders)
            lp.phase = leaders[:, 1].copy()
            references, _, _ = reference(lp, times[:, None])
        return cls(
            agent=agent,
            scenario=scenario.name,
            seed=seed,
            dt=scenario.dt,
            wheel_base=scenario.robot.wheel_base,
            robot_radius=scenario.robot.radius,
            max_wheel_speed=scenario.robot.max_wheel_speed,
            max_angular_rate=scenario.robot.max_angular_rate,
            safety_distance=scenario.safety_distance,
            obstacle_margin=scenario.obstacle_margin,
            obstacles=np.array(
                [[o.x, o.y, o.radius] for o in scenario.obstacles], float
            ).reshape(-1, 3),
            leaders=leaders,
            times=times,
            poses=poses,
            references=np.asarray(references, dtype=np.float64),
            wheels=wheels,
            requested=wheels.copy() if requested is None else np.asarray(requested, float),
            rewards=np.zeros(wheels.shape[:2]) if rewards is None else np.asarray(rewards, float),
            solve_times=np.zeros(t_steps) if solve_times is None else np.asarray(solve_times),
            scenario_toml=scenario.to_toml(),
            obstacle_paths=_obstacle_paths(scenario, times),
        )

    # --- storage -------------------------------------------------------------------------
    def to_npz_bytes(self) -> bytes:
        """Serialise to the bytes of a compressed ``.npz`` (see :meth:`from_npz`)."""
        arrays: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "fronts":
                for k, front in enumerate(v):
                    arrays[f"front_{k}"] = np.asarray(front, dtype=np.float64)
            elif f.name == "status":
                arrays["status"] = np.array(v, dtype=str)
            elif v is None:
                continue
            else:
                arrays[f.name] = np.asarray(v)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        return buf.getvalue()

    @classmethod
    def from_npz(cls, source: Any) -> Episode:
        """Read an episode written by :meth:`to_npz_bytes` (a path or a file object)."""
        with np.load(source, allow_pickle=False) as z:
            kwargs: dict[str, Any] = {}
            for f in fields(cls):
                if f.name == "fronts":
                    k = len(z["front_steps"]) if "front_steps" in z else 0
                    kwargs["fronts"] = tuple(z[f"front_{i}"] for i in range(k))
                elif f.name not in z:
                    continue
                elif f.name == "status":
                    kwargs["status"] = tuple(str(s) for s in z["status"])
                elif f.name in ("agent", "scenario", "scenario_toml"):
                    kwargs[f.name] = str(z[f.name])
                elif f.name == "seed":
                    kwargs[f.name] = int(z[f.name])
                elif z[f.name].ndim == 0:
                    kwargs[f.name] = float(z[f.name])
                else:
                    kwargs[f.name] = z[f.name]
        return cls(**kwargs)


def _obstacle_paths(scenario: Scenario, times: np.ndarray) -> np.ndarray | None:
    """Obstacle centres ``(T + 1, m, 2)`` at ``times`` if any obstacle moves, else None."""
    from robotenv.obstacles import obstacle_states

    if all(o.is_static for o in scenario.obstacles):
        return None
    pos, _ = obstacle_states(scenario.obstacles, times)
    return pos


# --- tracking ------------------------------------------------------------------------------
def tracking_errors(ep: Episode) -> np.ndarray:
    """Distance from each robot to its leader at every sample, ``(T + 1, n)`` [m]."""
    d = ep.references - ep.poses[..., :2]
    return np.sqrt(np.sum(d * d, axis=-1))


def resolve_settling_time(ep: Episode, settling_time: float | None = None) -> float:
    """The settling time in use [s]: ``settling_time``, or 10 % of the recorded duration."""
    if settling_time is None:
        return DEFAULT_SETTLING_FRACTION * ep.duration
    if not math.isfinite(settling_time) or settling_time < 0:
        raise ValueError(f"settling_time must be a finite number >= 0, got {settling_time!r}")
    return float(settling_time)


def _after(ep: Episode, after: float) -> np.ndarray:
    """Mask over samples ``k = 1..T`` with ``t_k >= after`` (within 1e-9 s)."""
    mask = ep.times >= after - 1e-9
    mask[0] = False
    return mask


def tracking_rmse(ep: Episode, after: float = 0.0) -> np.ndarray:
    """Root-mean-square tracking error of each robot over the samples with ``t >= after``.

    ``rmse_i = sqrt(mean_k |p_ref,i(t_k) - p_i(t_k)|^2)`` over ``k >= 1`` with
    ``t_k >= after``; ``(n,)`` [m], NaN when no sample qualifies. ``after = 0`` is the whole
    episode; pass :func:`resolve_settling_time` for the settled value.
    """
    e = tracking_errors(ep)[_after(ep, after)]
    if not len(e):
        return np.full(ep.n_robots, np.nan)
    return np.sqrt(np.mean(e * e, axis=0))


def max_tracking_error(ep: Episode, after: float = 0.0) -> np.ndarray:
    """Largest tracking error of each robot over the samples with ``t >= after``, ``(n,)`` [m]."""
    e = tracking_errors(ep)[_after(ep, after)]
    if not len(e):
        return np.full(ep.n_robots, np.nan)
    return e.max(axis=0)


def _obstacle_intrusion(ep: Episode, ref: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """``(K, n)`` depth of the points ``ref (K, n, 2)`` inside the obstacles' margin disks.

    ``max(0, max_m (R_m + r + margin - |ref_i - o_m|))`` with the centres ``(K, m, 2)`` [m].
    """
    out = np.zeros(ref.shape[:2])
    if len(ep.obstacles):
        d = np.sqrt(np.sum((ref[:, :, None, :] - centres[:, None]) ** 2, axis=-1))
        need = ep.obstacles[:, 2] + ep.robot_radius + ep.obstacle_margin - d
        out = np.maximum(out, need.max(axis=-1))
    return out


def forced_tracking_errors(ep: Episode) -> np.ndarray:
    """The part of the tracking error the safety limits force, ``(T + 1, n)`` [m].

    A robot that keeps the obstacle margin and the safety distance cannot be closer to its
    leader than the leader's intrusion into the forbidden disks (triangle inequality):

    ``e_forced,i = max(0, max_m (R_m + r + margin - |ref_i - o_m|),
    max_j (d_safe - |ref_i - p_j|))``

    with ``R_m`` the obstacle radius, ``r`` the body radius and ``p_j`` the other robots'
    recorded positions. It is zero wherever the leader is clear of every forbidden disk.
    """
    ref = ep.references
    forced = _obstacle_intrusion(ep, ref, ep.obstacle_centres)
    n = ep.n_robots
    for i in range(n):
        for j in range(n):
            if i != j:
                d = np.sqrt(np.sum((ref[:, i] - ep.poses[:, j, :2]) ** 2, axis=-1))
                forced[:, i] = np.maximum(forced[:, i], ep.safety_distance - d)
    return forced


def unforced_tracking_rmse(ep: Episode, after: float = 0.0) -> np.ndarray:
    """RMSE of the tracking error beyond what the safety limits force, ``(n,)`` [m].

    ``sqrt(mean_k max(0, e_i(t_k) - e_forced,i(t_k))^2)`` over the samples with ``t >= after``
    (see :func:`forced_tracking_errors`): how well a robot tracks wherever tracking is
    possible, with the unavoidable detours around obstacles and other robots taken out.
    """
    mask = _after(ep, after)
    e = np.maximum(tracking_errors(ep) - forced_tracking_errors(ep), 0.0)[mask]
    if not len(e):
        return np.full(ep.n_robots, np.nan)
    return np.sqrt(np.mean(e * e, axis=0))


def tracking_rmse_bound(ep: Episode, after: float = 0.0) -> float:
    """Least worst-robot tracking RMSE the safety limits allow any controller, [m].

    A lower bound from the leaders alone, whatever the robots do: a robot that keeps the
    obstacle margin is at least ``f_i = max(0, max_m (R_m + r + margin - |ref_i - o_m|))``
    from its leader, and of two robots that keep the safety distance one is at least
    ``b_ij = max(0, (d_safe - |ref_i - ref_j|) / 2)`` from its own (``e_i + e_j >= 2 b_ij``,
    so ``max(sum e_i^2, sum e_j^2) >= sum b_ij^2``). Returns the larger of
    ``max_i sqrt(mean f_i^2)`` and ``max_ij sqrt(mean b_ij^2)`` over the samples with
    ``t >= after``; NaN when no sample qualifies. A worst-robot RMSE far above it is the
    controller's, not the scenario's.
    """
    mask = _after(ep, after)
    if not mask.any():
        return math.nan
    ref = ep.references[mask]
    f = _obstacle_intrusion(ep, ref, ep.obstacle_centres[mask])
    bound = float(np.sqrt(np.mean(f * f, axis=0)).max())
    for i in range(ep.n_robots):
        for j in range(i + 1, ep.n_robots):
            d = np.sqrt(np.sum((ref[:, i] - ref[:, j]) ** 2, axis=-1))
            b = np.maximum(0.5 * (ep.safety_distance - d), 0.0)
            bound = max(bound, float(np.sqrt(np.mean(b * b))))
    return bound


def final_tracking_error(ep: Episode, fraction: float = 0.05) -> np.ndarray:
    """Mean tracking error of each robot over the last ``fraction`` of the samples, ``(n,)`` [m].

    Says whether the robots are back with their leaders at the end of the episode.
    """
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    e = tracking_errors(ep)[1:]
    k = max(int(round(fraction * len(e))), 1)
    return e[-k:].mean(axis=0)


def obstacle_recovery_time(ep: Episode, recovered: float = 0.1) -> float:
    """Longest delay from a leader leaving an obstacle's blocked disk to its robot's return [s].

    The blocked disk of an obstacle is its radius plus the body radius plus the obstacle margin:
    while the leader is inside, the robot cannot be on it. After every exit, the delay is the
    time until the robot's tracking error drops below ``recovered``; ``inf`` if it never does,
    unless the episode ends within 10 s of the exit (nothing to judge). 0 without obstacles.
    """
    if not len(ep.obstacles):
        return 0.0
    err = tracking_errors(ep)
    ref = ep.references
    worst = 0.0
    n_samples = len(ep.times)
    centres = ep.obstacle_centres
    for k, r in enumerate(ep.obstacles[:, 2]):
        blocked = r + ep.robot_radius + ep.obstacle_margin
        ox, oy = centres[:, k, 0:1], centres[:, k, 1:2]  # (T + 1, 1): moving obstacles too
        inside = np.hypot(ref[..., 0] - ox, ref[..., 1] - oy) < blocked  # (T + 1, n)
        for i in range(ep.n_robots):
            for k in np.flatnonzero(inside[:-1, i] & ~inside[1:, i]) + 1:
                ok = np.flatnonzero(err[k:, i] < recovered)
                if len(ok):
                    worst = max(worst, float(ok[0] * ep.dt))
                elif (n_samples - k) * ep.dt >= 10.0:
                    worst = math.inf
    return worst


DEFAULT_RECOVERY_FROM = 0.1
"""Tracking error [m] above which a robot is off its leader (a detour), :func:`recovery_times`."""
DEFAULT_RECOVERY_TO = 0.01
"""Tracking error [m] below which a robot is back with its leader for :func:`recovery_times`."""


def recovery_times(
    ep: Episode, high: float = DEFAULT_RECOVERY_FROM, low: float = DEFAULT_RECOVERY_TO
) -> list[list[tuple[float, float]]]:
    """How long each robot takes to get back to its leader after every detour [s].

    A detour ends at the last sample with tracking error ``> high`` before the error next
    drops below ``low``; its recovery time is the time from that sample to the first later
    sample with error ``< low``. An error that comes down from ``high`` but rises above it
    again before reaching ``low`` belongs to the next detour, so each return to the leader is
    counted once, from the last time the robot was ``high`` off. The initial convergence from
    the start pose counts like any other detour. A detour after which the error never drops
    below ``low`` has recovery ``inf`` if at least 10 s of the episode remain after it, else it
    is left out (nothing to judge).

    Returns:
        Per robot, a list of ``(t_end, recovery)``: the time of the detour's last sample above
        ``high`` and the recovery time, in time order.
    """
    if not 0 < low < high:
        raise ValueError(f"need 0 < low < high, got low={low!r}, high={high!r}")
    err = tracking_errors(ep)
    out: list[list[tuple[float, float]]] = []
    t_last = float(ep.times[-1])
    for i in range(ep.n_robots):
        e = err[:, i]
        events = np.flatnonzero((e > high) | (e < low))
        res = []
        for n, a in enumerate(events):
            b = events[n + 1] if n + 1 < len(events) else -1
            if e[a] <= high:  # a sample below low: not the end of a detour
                continue
            if b >= 0 and e[b] < low:  # the next decisive sample is a return: a <= the last
                res.append((float(ep.times[a]), float(ep.times[b] - ep.times[a])))
            elif b < 0 and t_last - float(ep.times[a]) >= 10.0:
                res.append((float(ep.times[a]), math.inf))
        out.append(res)
    return out


def recovery_time(
    ep: Episode, high: float = DEFAULT_RECOVERY_FROM, low: float = DEFAULT_RECOVERY_TO
) -> np.ndarray:
    """The longest recovery of each robot over its detours (:func:`recovery_times`), ``(n,)`` [s].

    NaN for a robot that never was more than ``high`` off its leader (or whose only detour
    ends less than 10 s before the end of the episode without a return).
    """
    return np.array([max((r for _, r in rt), default=math.nan) for rt in
                     recovery_times(ep, high, low)])


# --- safety --------------------------------------------------------------------------------
def _pair_distances(ep: Episode) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Centre distances ``(T + 1, n_pairs)`` for every robot pair ``i < j``."""
    n = ep.n_robots
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    if not pairs:
        return np.zeros((len(ep.times), 0)), pairs
    dist = pairwise_distances(ep.poses[..., :2])
    return np.stack([dist[:, i, j] for i, j in pairs], axis=1), pairs


def _obstacle_clearances(ep: Episode) -> np.ndarray:
    """Air gap of every robot to every obstacle ``(T + 1, n, m)`` [m]."""
    if not len(ep.obstacles):
        return np.zeros((len(ep.times), ep.n_robots, 0))
    return obstacle_clearance(
        ep.poses[..., :2], ep.obstacle_centres, ep.obstacles[:, 2], ep.robot_radius
    )


def min_robot_distance(ep: Episode) -> np.ndarray:
    """Smallest centre distance from each robot to any other robot, ``(n,)`` [m] (inf alone)."""
    if ep.n_robots < 2:
        return np.full(ep.n_robots, np.inf)
    return pairwise_distances(ep.poses[..., :2]).min(axis=(0, 2))


def min_obstacle_clearance(ep: Episode) -> np.ndarray:
    """Smallest air gap from each robot body to any obstacle, ``(n,)`` [m] (inf if none).

    Negative values mean the robot overlapped an obstacle.
    """
    c = _obstacle_clearances(ep)
    if c.shape[-1] == 0:
        return np.full(ep.n_robots, np.inf)
    return c.min(axis=(0, 2))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``[start, stop)`` of True in a 1-D boolean array."""
    m = np.concatenate(([False], np.asarray(mask, bool), [False]))
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _events(below: np.ndarray, contact: np.ndarray) -> tuple[int, int]:
    """Contact events and near-miss events of one pair's time series."""
    n_contact = len(_runs(contact))
    n_near = sum(1 for a, b in _runs(below) if not contact[a:b].any())
    return n_contact, n_near


def collisions(ep: Episode) -> dict[str, int]:
    """Number of contact events: ``{"robot": ..., "obstacle": ..., "total": ...}``.

    A robot-robot event is a maximal run of samples with the pair's centre distance below two
    body radii, counted once per pair; an obstacle event a run with negative air gap, counted
    once per (robot, obstacle).
    """
    return _safety_events(ep)[0]


def near_misses(ep: Episode) -> dict[str, int]:
    """Number of near-miss events: ``{"robot": ..., "obstacle": ..., "total": ...}``.

    A robot-robot near miss is a maximal run of samples with the pair's distance below
    ``safety_distance`` that never reaches contact; an obstacle near miss a run with air gap
    below ``obstacle_margin`` that never reaches contact.
    """
    return _safety_events(ep)[1]


def _safety_events(ep: Episode) -> tuple[dict[str, int], dict[str, int]]:
    pair_d, pairs = _pair_distances(ep)
    rc = rn = 0
    for p in range(len(pairs)):
        c, m = _events(pair_d[:, p] < ep.safety_distance, pair_d[:, p] < 2 * ep.robot_radius)
        rc, rn = rc + c, rn + m
    clr = _obstacle_clearances(ep)
    oc = on = 0
    for i in range(clr.shape[1]):
        for k in range(clr.shape[2]):
            c, m = _events(clr[:, i, k] < ep.obstacle_margin, clr[:, i, k] < 0)
            oc, on = oc + c, on + m
    return (
        {"robot": rc, "obstacle": oc, "total": rc + oc},
        {"robot": rn, "obstacle": on, "total": rn + on},
    )


# --- constraints ---------------------------------------------------------------------------
class ConstraintReport(NamedTuple):
    """Violations of the control limits (15)-(16) by the requested actions."""

    count: int
    """(step, robot) pairs where a requested wheel speed or angular rate exceeds its limit."""
    wheel_count: int
    """Of those, pairs with a wheel speed over the limit."""
    omega_count: int
    """Of those, pairs with the angular rate over the limit."""
    worst_wheel_excess: float
    """Largest requested ``|v_wheel| - max_wheel_speed`` [m/s] (0 if none)."""
    worst_omega_excess: float
    """Largest requested ``|omega| - max_angular_rate`` [rad/s] (0 if none)."""
    applied_count: int
    """(step, robot) pairs where the *applied* action exceeds a limit (an env bug if > 0)."""


def _excess(ep: Episode, wheels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w_ex = np.maximum(np.abs(wheels) - ep.max_wheel_speed, 0.0).max(axis=-1)
    _, omega = wheels_to_body(wheels, ep.wheel_base)
    o_ex = np.maximum(np.abs(omega) - ep.max_angular_rate, 0.0)
    return w_ex, o_ex


def constraint_violations(ep: Episode, tol: float = CONSTRAINT_TOL) -> ConstraintReport:
    """Count and size the requested actions outside ``|v_r|, |v_l| <= vmax``, ``|omega| <= wmax``.

    The environment projects every request onto the feasible set, so the applied actions
    satisfy the limits by construction; what a controller is judged on is what it asked for.
    ``tol`` absorbs float32 rounding.
    """
    w_ex, o_ex = _excess(ep, ep.requested)
    bad_w, bad_o = w_ex > tol, o_ex > tol
    aw, ao = _excess(ep, ep.wheels)
    return ConstraintReport(
        count=int(np.sum(bad_w | bad_o)),
        wheel_count=int(np.sum(bad_w)),
        omega_count=int(np.sum(bad_o)),
        worst_wheel_excess=float(w_ex.max(initial=0.0)),
        worst_omega_excess=float(o_ex.max(initial=0.0)),
        applied_count=int(np.sum((aw > tol) | (ao > tol))),
    )


# --- smoothness ----------------------------------------------------------------------------
def mean_control_change(ep: Episode) -> np.ndarray:
    """Mean ``|u_k - u_{k-1}|`` per robot, ``(n,)`` [m/s per step].

    ``u_k`` are the applied wheel speeds (v_r, v_l) and ``|.|`` the Euclidean norm, over
    ``k = 1..T-1`` (the start from rest is not counted); 0 for fewer than two steps.
    """
    if ep.n_steps < 2:
        return np.zeros(ep.n_robots)
    du = np.diff(ep.wheels, axis=0)
    return np.sqrt(np.sum(du * du, axis=-1)).mean(axis=0)


def smoothness(ep: Episode) -> float:
    """The episode's control smoothness: :func:`mean_control_change` averaged over robots.

    Lower is smoother (the paper's "more stable" movement).
    """
    return float(np.mean(mean_control_change(ep)))


def omega_total_variation(ep: Episode) -> np.ndarray:
    """Total variation of the applied angular rate, ``sum_k |omega_k - omega_{k-1}|``, ``(n,)``.

    In rad/s, over ``k = 1..T-1``.
    """
    _, omega = wheels_to_body(ep.wheels, ep.wheel_base)
    return np.abs(np.diff(omega, axis=0)).sum(axis=0)


# --- timing --------------------------------------------------------------------------------
class StepTimes(NamedTuple):
    """Controller time per step and the real-time margin."""

    mean: float
    """Mean [ms]."""
    median: float
    """Median [ms]."""
    p95: float
    """95th percentile [ms]."""
    max: float
    """Maximum [ms]."""
    margin: float
    """Real-time margin ``1 - max / dt``: the fraction of the sampling time left in the worst
    step (negative when a step overran)."""
    deadline_misses: int
    """Steps whose controller time exceeded ``dt``."""


def step_times(ep: Episode | Sequence[Episode]) -> StepTimes:
    """Statistics of the controller time per step, pooled over one or several episodes."""
    eps = [ep] if isinstance(ep, Episode) else list(ep)
    s = np.concatenate([np.asarray(e.solve_times, float) for e in eps])
    dt = eps[0].dt
    if not len(s):
        return StepTimes(math.nan, math.nan, math.nan, math.nan, math.nan, 0)
    ms = 1e3 * s
    return StepTimes(
        mean=float(ms.mean()),
        median=float(np.median(ms)),
        p95=float(np.percentile(ms, 95)),
        max=float(ms.max()),
        margin=float(1.0 - s.max() / dt),
        deadline_misses=int(np.sum(s > dt)),
    )


# --- cost ----------------------------------------------------------------------------------
def closed_loop_cost(ep: Episode) -> np.ndarray:
    """Closed-loop cost of each robot: the negated sum of the env's rewards, ``(n,)``.

    The reward is ``-(w_track |e|^2 + w_effort |u|^2 + w_prox prox + w_coll contact)`` per
    step (see :class:`robotenv.env.RobotTrackingEnv`), so this is the accumulated weighted
    tracking error, effort, intrusion into the safety distances and contact penalty.
    """
    return -np.sum(ep.rewards, axis=0)


# --- motion and the crossing ---------------------------------------------------------------
def speeds(ep: Episode) -> np.ndarray:
    """Applied forward speed ``v = (v_r + v_l) / 2`` over each step, ``(T, n)`` [m/s]."""
    v, _ = wheels_to_body(ep.wheels, ep.wheel_base)
    return v


def reference_speeds(ep: Episode) -> np.ndarray:
    """Speed of each leader at every sample, ``(T + 1, n)`` [m/s]."""
    _, vel, _ = reference(ep.leader_params, ep.times[:, None])
    return np.hypot(vel[..., 0], vel[..., 1])


def _window_steps(ep: Episode, window: tuple[float, float] | None) -> np.ndarray:
    """Mask over steps ``k = 0..T-1`` whose start time lies in ``window`` (all if None)."""
    t = ep.times[:-1]
    if window is None:
        return np.ones(len(t), bool)
    return (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)


def standstills(
    ep: Episode,
    threshold: float = DEFAULT_STANDSTILL_SPEED,
    averaging: float = DEFAULT_STANDSTILL_AVERAGING,
    pace: float = DEFAULT_STANDSTILL_PACE,
) -> list[list[tuple[int, int]]]:
    """The standstills of each robot: per robot, a list of step intervals ``[a, b)``.

    A robot stands still over an interval of steps when it goes (almost) nowhere while its
    leader goes on, judged two ways, so that neither a clean stop nor a stall under noise is
    missed:

    * *at rest*: a maximal run of steps whose applied forward speed is ``|v| < threshold``
      [m/s] (a controller that commands zero) while its leader moves at least ``threshold``;
    * *going nowhere*: a maximal interval, at least ``averaging`` [s] long, in which every
      sub-interval of ``averaging`` seconds moves the robot's true position (the recorded
      poses) by less than ``threshold * averaging`` and its leader by at least that: its mean
      speed over any such window is below the threshold, however much its wheel speeds jitter
      back and forth (actuation and observation noise make an MPC that holds its place command
      0.05 m/s one way, then the other).

    In both, the robot must also be slower than ``pace`` times its leader (at rest: step by
    step; going nowhere: over the window): one that keeps up with a leader crawling at about
    ``threshold`` is not standing still, and under noise a perfect tracker of such a leader
    jitters across the bar (``pace = 1`` drops this part). The leader's part keeps a robot that
    follows a leader slowing down to (almost) nothing, as on the turning points of some
    Lissajous curves, from being a standstill: a perfect tracker has none. A robot driving
    steadily at a speed above ``threshold`` has none. The edges of a stop between fast motion
    blur by less than ``threshold * averaging / v`` (v the
    speed before and after). Intervals of the two kinds may overlap; each is listed.
    """
    if threshold < 0 or not math.isfinite(threshold):
        raise ValueError(f"threshold must be a finite number >= 0, got {threshold!r}")
    if not averaging > 0 or not math.isfinite(averaging):
        raise ValueError(f"averaging must be a finite number > 0 [s], got {averaging!r}")
    if not 0 < pace <= 1 or not math.isfinite(pace):
        raise ValueError(f"pace must be a number in (0, 1], got {pace!r}")
    n_steps, n = ep.n_steps, ep.n_robots
    ref = np.asarray(ep.references, dtype=np.float64)
    lead_speed = np.hypot(*np.moveaxis(np.diff(ref, axis=0), -1, 0)) / ep.dt  # (T, n)
    slow = np.minimum(threshold, pace * lead_speed * (1 - 1e-9))  # pace 1: the threshold
    rest = (np.abs(speeds(ep)) < slow) & (lead_speed >= threshold)  # (T, n)
    w = max(1, int(round(averaging / ep.dt)))
    pos = ep.poses[:, :, :2]
    if n_steps >= w:
        net = np.hypot(*np.moveaxis(pos[w:] - pos[:-w], -1, 0))  # (T - w + 1, n)
        lead = np.hypot(*np.moveaxis(ref[w:] - ref[:-w], -1, 0))
        # a relative margin far above rounding: a net displacement of exactly the bar is not below
        bar = threshold * w * ep.dt * (1 - 1e-9)
        nowhere = (net < np.minimum(bar, pace * lead * (1 - 1e-9))) & (lead >= bar)
    else:
        nowhere = np.zeros((0, n), bool)
    out = []
    for i in range(n):
        runs = _runs(rest[:, i])
        # consecutive windows k = a..b-1 (window k covers steps k..k+w-1)
        runs += [(a, b - 1 + w) for a, b in _runs(nowhere[:, i])]
        out.append(sorted(runs))
    return out


def longest_standstill(
    ep: Episode,
    threshold: float = DEFAULT_STANDSTILL_SPEED,
    window: tuple[float, float] | None = None,
    averaging: float = DEFAULT_STANDSTILL_AVERAGING,
    pace: float = DEFAULT_STANDSTILL_PACE,
) -> np.ndarray:
    """Longest time each robot stood still, ``(n,)`` [s].

    The standstills are those of :func:`standstills` (at rest, or going nowhere over every
    ``averaging`` seconds); the duration is the number of steps times ``dt``. With
    ``window = (t0, t1)`` only steps starting in that interval count (e.g. a window from
    :func:`crossing_windows`).
    """
    inside = _window_steps(ep, window)
    out = np.zeros(ep.n_robots)
    for i, runs in enumerate(standstills(ep, threshold, averaging, pace)):
        out[i] = round(max((int(inside[a:b].sum()) for a, b in runs), default=0) * ep.dt, 9)
    return out


def crossing_windows(
    ep: Episode, factor: float = DEFAULT_CROSSING_FACTOR
) -> list[tuple[float, float, float]]:
    """Time windows in which robots of different leaders meet: ``[(t0, t_cross, t1)]``.

    A window is a maximal interval in which the smallest distance between any two leaders, or
    between any two robots, is below ``factor * safety_distance``, and which contains a time
    when the leaders are that close (so a robot lagging behind its leader is still inside the
    window when it meets the other, and robots that merely start close are not a crossing).
    ``t_cross`` is the time of the leaders' closest approach in the window. Windows are read off
    the recorded episode, so an episode cut short before a crossing has none. Empty for a
    single robot.
    """
    if ep.n_robots < 2:
        return []
    limit = factor * ep.safety_distance
    d_ref = pairwise_distances(ep.references).min(axis=(1, 2))
    d_rob = pairwise_distances(ep.poses[..., :2]).min(axis=(1, 2))
    out = []
    for a, b in _runs((d_ref < limit) | (d_rob < limit)):
        if not (d_ref[a:b] < limit).any():
            continue
        k = a + int(np.argmin(d_ref[a:b]))
        out.append((float(ep.times[a]), float(ep.times[k]), float(ep.times[b - 1])))
    return out


def path_deviation(ep: Episode, spacing: float = 0.002) -> np.ndarray:
    """Distance from each robot to its leader's *path* (the whole curve), ``(T + 1, n)`` [m].

    Unlike the tracking error, a robot that waits on its path has zero path deviation: this
    separates slowing down from swerving. The curve is sampled over one period of the x
    component and the recorded time span, at about ``spacing`` metres.
    """
    lp = ep.leader_params
    t_end = max(float(np.max(2 * np.pi / lp.w0)), float(ep.times[-1]))
    _, vel, _ = reference(lp, np.linspace(0.0, t_end, 64)[:, None])
    length = float(np.max(np.hypot(vel[..., 0], vel[..., 1]))) * t_end
    m = int(min(max(length / spacing, 100), 20000))
    curve, _, _ = reference(lp, np.linspace(0.0, t_end, m)[:, None])  # (m, n, 2)
    out = np.empty((len(ep.times), ep.n_robots))
    for i in range(ep.n_robots):
        out[:, i] = _nearest_distance(ep.poses[:, i, :2], curve[:, i, :])
    return out


def _nearest_distance(points: np.ndarray, curve: np.ndarray, seg: int = 32) -> np.ndarray:
    """Distance from each of ``points`` ``(T, 2)`` to the nearest of ``curve`` ``(m, 2)``.

    Exact, and equal to the brute-force ``sqrt(min_k |p - c_k|^2)``: the curve is cut into
    segments of ``seg`` points around a centre point; a segment whose lower bound
    (distance to its centre minus its radius) exceeds the nearest centre cannot hold the
    nearest point and is skipped, the others are searched point by point with the same
    arithmetic. A full lap is searched in milliseconds instead of seconds.
    """
    m = len(curve)
    n_seg = -(-m // seg)
    idx = np.minimum(np.arange(n_seg * seg).reshape(n_seg, seg), m - 1)  # (S, seg)
    centre = idx[:, seg // 2]
    cpts = curve[centre]  # (S, 2)
    radius = np.sqrt(np.max(np.sum((curve[idx] - cpts[:, None, :]) ** 2, axis=-1), axis=1))
    dc = np.sqrt((points[:, None, 0] - cpts[None, :, 0]) ** 2
                 + (points[:, None, 1] - cpts[None, :, 1]) ** 2)  # (T, S)
    upper = dc.min(axis=1)
    # a margin far above rounding keeps the segment of the true nearest point
    rows, segs = np.nonzero(dc - radius[None, :] <= upper[:, None] + 1e-9)
    cand = idx[segs]  # (K, seg)
    dx = points[rows, 0:1] - curve[cand, 0]
    dy = points[rows, 1:2] - curve[cand, 1]
    best = np.full(len(points), np.inf)
    np.minimum.at(best, rows, np.min(dx * dx + dy * dy, axis=1))
    return np.sqrt(best)


class CrossingBehaviour(NamedTuple):
    """How each robot behaved in one crossing window (arrays are ``(n,)``)."""

    window: tuple[float, float, float]
    """``(t0, t_cross, t1)`` [s]."""
    min_speed_ratio: np.ndarray
    """Smallest ratio of the robot's speed to its own leader's, both averaged over
    :data:`DEFAULT_SPEED_SMOOTHING` seconds (so that step-to-step jitter is not a slowdown);
    negative when the robot backs up."""
    mean_speed_ratio: np.ndarray
    """Mean of the unsmoothed ratio over the window."""
    max_path_deviation: np.ndarray
    """Largest distance from the own leader's path [m] (swerving)."""
    max_tracking_error: np.ndarray
    """Largest distance from the own leader [m] (lag or swerve)."""
    longest_standstill: np.ndarray
    """Longest standstill [s] (see :func:`longest_standstill`)."""
    min_robot_distance: float
    """Smallest centre distance between any two robots in the window [m]."""
    min_speed: np.ndarray
    """Smallest forward speed, averaged over :data:`DEFAULT_SPEED_SMOOTHING` seconds [m/s];
    negative when the robot drives backwards."""
    reverse_distance: np.ndarray
    """Distance driven backwards, ``sum_k max(0, -v_k) dt`` of the applied speed [m]."""
    max_reverse_speed: np.ndarray
    """Largest backward speed of that averaged speed, ``max(0, -min_speed)`` [m/s]."""
    yielding: int
    """The robot that gave way: the one of least ``min_speed_ratio`` (-1 with one robot)."""


def _moving_mean(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving mean along axis 0 over ``width`` samples (shorter at the ends)."""
    if width <= 1 or len(x) == 0:
        return x
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    k = np.arange(len(x))
    lo = np.clip(k - width // 2, 0, len(x))
    hi = np.clip(k - width // 2 + width, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))


def crossing_behaviour(
    ep: Episode,
    factor: float = DEFAULT_CROSSING_FACTOR,
    standstill_speed: float = DEFAULT_STANDSTILL_SPEED,
    smoothing: float | None = None,
) -> list[CrossingBehaviour]:
    """Per crossing window (:func:`crossing_windows`): speeds, deviations and distances.

    ``smoothing`` is the averaging time of the speed ratio and of the speeds behind
    ``min_speed`` and ``max_reverse_speed`` [s] (default :data:`DEFAULT_SPEED_SMOOTHING`), so
    that step-to-step jitter is neither a slowdown nor reversing; ``reverse_distance`` is the
    exact distance driven backwards. The yielding robot's values tell slowing down
    (``min_speed >= 0``) from backing up (``reverse_distance > 0``).
    """
    smoothing = DEFAULT_SPEED_SMOOTHING if smoothing is None else smoothing
    width = max(1, int(round(smoothing / ep.dt)))
    out = []
    if ep.n_steps == 0:
        return out
    v = speeds(ep)
    v_ref = reference_speeds(ep)[:-1]
    dev = path_deviation(ep)
    err = tracking_errors(ep)
    dist = pairwise_distances(ep.poses[..., :2]).min(axis=2)
    for w in crossing_windows(ep, factor):
        steps = _window_steps(ep, (w[0], w[2]))
        samples = (ep.times >= w[0] - 1e-9) & (ep.times <= w[2] + 1e-9)
        if not steps.any():
            continue
        ratio = v[steps] / np.maximum(v_ref[steps], 1e-12)
        v_smooth = _moving_mean(v[steps], width)
        smooth = v_smooth / np.maximum(_moving_mean(v_ref[steps], width), 1e-12)
        slowest = v_smooth.min(axis=0)
        out.append(
            CrossingBehaviour(
                window=w,
                min_speed_ratio=smooth.min(axis=0),
                mean_speed_ratio=ratio.mean(axis=0),
                max_path_deviation=dev[samples].max(axis=0),
                max_tracking_error=err[samples].max(axis=0),
                longest_standstill=longest_standstill(ep, standstill_speed, (w[0], w[2])),
                min_robot_distance=float(dist[samples].min()),
                min_speed=slowest,
                reverse_distance=np.maximum(-v[steps], 0.0).sum(axis=0) * ep.dt,
                max_reverse_speed=np.maximum(-slowest, 0.0),
                yielding=int(np.argmin(smooth.min(axis=0))) if ep.n_robots > 1 else -1,
            )
        )
    return out


# --- one record per episode, and the aggregate ---------------------------------------------
WORST: dict[str, str] = {
    "rmse_m": "max",
    "rmse_settled_m": "max",
    "rmse_unforced_settled_m": "max",
    "max_error_settled_m": "max",
    "min_robot_distance_m": "min",
    "min_obstacle_clearance_m": "min",
    "collisions": "sum",
    "robot_collisions": "sum",
    "obstacle_collisions": "sum",
    "near_misses": "sum",
    "constraint_violations": "sum",
    "applied_violations": "sum",
    "worst_wheel_excess": "max",
    "worst_omega_excess": "max",
    "smoothness": "max",
    "omega_tv": "max",
    "cost": "max",
    "step_ms_mean": "max",
    "step_ms_median": "max",
    "step_ms_p95": "max",
    "step_ms_max": "max",
    "realtime_margin": "min",
    "deadline_misses": "sum",
    "longest_standstill_s": "max",
    "crossing_standstill_s": "max",
    "crossing_min_speed_ratio": "min",
    "crossing_max_path_deviation_m": "max",
    "crossing_yield_min_speed_mps": "min",
    "crossing_yield_reverse_m": "max",
    "crossing_yield_max_reverse_mps": "max",
    "recovery_time_s": "max",
}
"""How each scalar of :func:`episode_metrics` is combined over seeds into the headline value:
``sum`` (counts), ``min`` (distances and margins: the worst case) or ``max`` (the worst case of
errors and times). :func:`aggregate` also gives mean, std and worst of every one of them."""

_PER_ROBOT = (
    "rmse_m",
    "rmse_settled_m",
    "rmse_unforced_settled_m",
    "max_error_settled_m",
    "min_robot_distance_m",
    "min_obstacle_clearance_m",
    "smoothness",
    "omega_tv",
    "cost",
    "longest_standstill_s",
    "recovery_time_s",
)


def episode_metrics(
    ep: Episode,
    settling_time: float | None = None,
    standstill_speed: float = DEFAULT_STANDSTILL_SPEED,
) -> dict[str, Any]:
    """Every metric of one episode as a flat record of scalars, plus ``"robots"`` detail.

    Scalars over robots: RMSE is the root mean square over all robots and samples, minima are
    the smallest over robots, smoothness and ``omega_tv`` the mean over robots, cost the sum,
    ``recovery_time_s`` the longest over robots and detours (:func:`recovery_time`; NaN if no
    robot was ever 0.1 m off). The ``crossing_yield_*`` values are those of the robot that gave
    way in each crossing (:attr:`CrossingBehaviour.yielding`), the worst over crossings.
    """
    settle = resolve_settling_time(ep, settling_time)
    rmse = tracking_rmse(ep)
    rmse_s = tracking_rmse(ep, settle)
    rmse_u = unforced_tracking_rmse(ep, settle)
    max_s = max_tracking_error(ep, settle)
    d_min = min_robot_distance(ep)
    c_min = min_obstacle_clearance(ep)
    col = collisions(ep)
    near = near_misses(ep)
    cons = constraint_violations(ep)
    mcc = mean_control_change(ep)
    tv = omega_total_variation(ep)
    st = step_times(ep)
    cost = closed_loop_cost(ep)
    still = longest_standstill(ep, standstill_speed)
    cross = crossing_behaviour(ep, standstill_speed=standstill_speed)
    recovery = recovery_time(ep)
    yielder = [(c, c.yielding) for c in cross if c.yielding >= 0]
    rec: dict[str, Any] = {
        "agent": ep.agent,
        "scenario": ep.scenario,
        "seed": ep.seed,
        "steps": ep.n_steps,
        "settling_time_s": settle,
        "rmse_m": float(np.sqrt(np.mean(rmse**2))),
        "rmse_settled_m": float(np.sqrt(np.mean(rmse_s**2))),
        "rmse_unforced_settled_m": float(np.sqrt(np.mean(rmse_u**2))),
        "max_error_settled_m": float(np.max(max_s)),
        "min_robot_distance_m": float(np.min(d_min)),
        "min_obstacle_clearance_m": float(np.min(c_min)),
        "collisions": col["total"],
        "robot_collisions": col["robot"],
        "obstacle_collisions": col["obstacle"],
        "near_misses": near["total"],
        "constraint_violations": cons.count,
        "applied_violations": cons.applied_count,
        "worst_wheel_excess": cons.worst_wheel_excess,
        "worst_omega_excess": cons.worst_omega_excess,
        "smoothness": float(np.mean(mcc)),
        "omega_tv": float(np.mean(tv)),
        "cost": float(np.sum(cost)),
        "step_ms_mean": st.mean,
        "step_ms_median": st.median,
        "step_ms_p95": st.p95,
        "step_ms_max": st.max,
        "realtime_margin": st.margin,
        "deadline_misses": st.deadline_misses,
        "longest_standstill_s": float(np.max(still)),
        "crossings": len(cross),
        "crossing_standstill_s": max(
            (float(np.max(c.longest_standstill)) for c in cross), default=math.nan
        ),
        "crossing_min_speed_ratio": min(
            (float(np.min(c.min_speed_ratio)) for c in cross), default=math.nan
        ),
        "crossing_max_path_deviation_m": max(
            (float(np.max(c.max_path_deviation)) for c in cross), default=math.nan
        ),
        "crossing_yield_min_speed_mps": min(
            (float(c.min_speed[i]) for c, i in yielder), default=math.nan
        ),
        "crossing_yield_reverse_m": max(
            (float(c.reverse_distance[i]) for c, i in yielder), default=math.nan
        ),
        "crossing_yield_max_reverse_mps": max(
            (float(c.max_reverse_speed[i]) for c, i in yielder), default=math.nan
        ),
        "recovery_time_s": max((float(r) for r in recovery if not math.isnan(r)),
                               default=math.nan),
    }
    per = {
        "rmse_m": rmse,
        "rmse_settled_m": rmse_s,
        "rmse_unforced_settled_m": rmse_u,
        "max_error_settled_m": max_s,
        "min_robot_distance_m": d_min,
        "min_obstacle_clearance_m": c_min,
        "smoothness": mcc,
        "omega_tv": tv,
        "cost": cost,
        "longest_standstill_s": still,
        "recovery_time_s": recovery,
    }
    rec["robots"] = {
        f"robot_{i}": {k: float(per[k][i]) for k in _PER_ROBOT} for i in range(ep.n_robots)
    }
    return rec


def _combine(values: Sequence[float], how: str) -> float:
    v = np.asarray(values, dtype=np.float64)
    finite = v[~np.isnan(v)]
    if not len(finite):
        return math.nan
    if how == "sum":
        return float(finite.sum())
    if how == "min":
        return float(finite.min())
    if how == "max":
        return float(finite.max())
    return float(finite.mean())


def aggregate(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Combine :func:`episode_metrics` records of one agent over seeds.

    Returns ``{"episodes": k, "stats": {metric: {"mean", "std", "worst"}}, "robots": {...}}``
    where ``worst`` follows :data:`WORST` (sum for counts); the per-robot detail holds the mean
    over seeds of each per-robot metric and its worst case. NaN values (undefined, e.g. no
    crossing in the episode) are ignored.
    """
    recs = list(records)
    stats: dict[str, dict[str, float]] = {}
    for key, how in WORST.items():
        vals = np.array([r[key] for r in recs if key in r], dtype=np.float64)
        if not len(vals):
            continue
        finite = vals[~np.isnan(vals)]
        with np.errstate(invalid="ignore"):  # inf - inf in the std of unbounded distances
            stats[key] = {
                "mean": float(finite.mean()) if len(finite) else math.nan,
                "std": float(finite.std()) if len(finite) else math.nan,
                "worst": _combine(vals, how),
            }
    robots: dict[str, dict[str, Any]] = {}
    for name in recs[0]["robots"] if recs else []:
        robots[name] = {}
        for key in _PER_ROBOT:
            vals = [r["robots"][name][key] for r in recs]
            how = WORST.get(key, "max")
            robots[name][key] = _combine(vals, "mean")
            robots[name][f"{key}_worst"] = _combine(vals, "max" if how == "sum" else how)
    return {"episodes": len(recs), "stats": stats, "robots": robots}
