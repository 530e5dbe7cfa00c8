"""The PettingZoo parallel environment: differential-drive robots tracking virtual leaders."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from robotenv._kernels import env_step_kernel
from robotenv.dynamics import saturate
from robotenv.leaders import LeaderParams, reference
from robotenv.observations import ObservationLayout
from robotenv.obstacles import ObstacleMotion
from robotenv.scenario import (
    MAX_MAGNITUDE,
    Disturbances,
    FieldError,
    Scenario,
    describe,
    get_scenario,
    is_int,
    is_real,
)

__all__ = [
    "RESET_OPTIONS",
    "DisturbanceChannel",
    "actuate_wheels",
    "RobotTrackingEnv",
    "check_reset_options",
    "draw_reset",
    "resolve_disturbances",
]


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi) (pi itself maps to -pi)."""
    w = np.mod(np.asarray(theta, dtype=np.float64) + math.pi, 2.0 * math.pi) - math.pi
    return np.where(w >= math.pi, w - 2.0 * math.pi, w)


def _real_action(x: Any) -> bool:
    """True for a real numeric array or a list / tuple of real numbers (no bool, str, complex)."""
    if isinstance(x, np.ndarray):
        return x.dtype.kind in "fiu"
    return isinstance(x, (list, tuple)) and all(is_real(v) for v in x)

REWARD_TERMS = ("tracking", "effort", "proximity", "collision")
NOISE_OPTIONS = ("start_noise", "heading_noise", "phase_noise")
DISTURBANCE_OPTIONS = tuple(f.name for f in dataclasses.fields(Disturbances))
COLLISION_MODES = ("terminate", "continue")
RESET_OPTIONS = NOISE_OPTIONS + DISTURBANCE_OPTIONS
"""Reset options of the env (and of :class:`robotenv.vector.VectorRobotEnv`)."""


def check_reset_options(options: dict[str, Any] | None) -> dict[str, float]:
    """Validated start noise levels of :data:`NOISE_OPTIONS` (0 when absent); unknown keys warn.

    The disturbance options are checked by :func:`resolve_disturbances`.
    """
    if options is not None and not isinstance(options, Mapping):
        raise ValueError(
            f"reset options must be None or a dict {{name: value}} of {RESET_OPTIONS}, got "
            f"{describe(options)}"
        )
    opts = dict(options or {})
    unknown = set(opts) - set(RESET_OPTIONS)
    if unknown:
        # a warning, not an error: PettingZoo's own API checkers pass arbitrary options
        import gymnasium

        gymnasium.logger.warn(
            f"ignoring unknown reset option(s) {sorted(unknown)}; allowed: {RESET_OPTIONS}"
        )
    noise = {}
    for k in NOISE_OPTIONS:
        v = opts.get(k, 0.0)
        if not is_real(v) or not math.isfinite(v) or not 0 <= v <= MAX_MAGNITUDE:
            raise ValueError(
                f"reset option {k} must be a finite number >= 0 (at most {MAX_MAGNITUDE:g}), "
                f"got {v!r}"
            )
        noise[k] = float(v)
    return noise


def resolve_disturbances(base: Disturbances, options: dict[str, Any] | None) -> Disturbances:
    """``base`` (the scenario's disturbances) with the reset options of the same name applied."""
    opts = options or {}
    dist = base
    over = {k: opts[k] for k in DISTURBANCE_OPTIONS if k in opts}
    if over:
        try:
            dist = dataclasses.replace(dist, **over)
        except FieldError as exc:
            raise ValueError(
                f"reset option {exc.field} must be {exc.expected}, got {describe(exc.value)}"
            ) from None
    if dist.active:  # Python numbers from here on (numpy float32 options stay float64)
        dist = Disturbances(**{
            f.name: (int if f.name == "delay_steps" else float)(getattr(dist, f.name))
            for f in dataclasses.fields(Disturbances)
        })
    return dist


def draw_reset(
    scenario: Scenario, rng: np.random.Generator, noise: dict[str, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Draw an episode's start poses ``(n, 3)`` and leader phases ``(n,)`` from ``rng``.

    The one definition of the random part of a reset, shared by :class:`RobotTrackingEnv` and
    :class:`robotenv.vector.VectorRobotEnv` so that a world of the vector env seeded like the
    env is the same episode. ``noise`` comes from :func:`check_reset_options`. Start poses are
    redrawn (up to 1000 times) until no two bodies and no body and obstacle touch; a
    ``ValueError`` naming ``start_noise`` says when none of the 1000 draws is free.
    """
    sc = scenario
    n = sc.n_robots
    starts = np.array(sc.starts, dtype=np.float64)
    phases = np.array([lead.phase for lead in sc.leaders], dtype=np.float64)
    if noise["start_noise"] > 0 or noise["heading_noise"] > 0:
        for _ in range(1000):
            cand = starts.copy()
            cand[:, :2] += rng.normal(0.0, noise["start_noise"], (n, 2))
            cand[:, 2] += rng.uniform(-1, 1, n) * noise["heading_noise"]
            try:
                sc.check_poses(cand[:, :2].tolist(), what="starts")
            except ValueError:
                continue
            starts = cand
            break
        else:
            raise ValueError(
                f"reset option start_noise = {noise['start_noise']:g} m: could not draw start "
                f"poses free of contact in 1000 tries for the {n} robots of scenario "
                f"{sc.name!r} ({_crowding(sc)}); lower start_noise or space the starts"
            )
    if noise["phase_noise"] > 0:
        phases = phases + rng.uniform(-1, 1, n) * noise["phase_noise"]
    return starts, phases


def _crowding(sc: Scenario) -> str:
    """The tightest gap between the nominal starts and between a start and an obstacle."""
    xy = np.array([s[:2] for s in sc.starts])
    parts = []
    if len(xy) > 1:
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        d[np.diag_indices(len(xy))] = np.inf
        parts.append(f"closest starts {d.min():.3f} m apart, bodies need "
                     f"{2 * sc.robot.radius:.3f} m")
    if sc.obstacles:
        gap = min(math.hypot(x - o.x, y - o.y) - o.radius - sc.robot.radius
                  for x, y in xy for o in sc.obstacles)
        parts.append(f"smallest start-obstacle gap {gap:.3f} m")
    return "; ".join(parts) or "one robot"


def actuate_wheels(req: np.ndarray, last_wheels: np.ndarray, noise: np.ndarray | None,
                   scenario: Scenario, dist: Disturbances) -> dict[str, np.ndarray]:
    """The applied wheels of disturbed actuation, batched over leading axes ``(..., n, 2)``.

    Nominal saturation (its cut is what the env reports), then the wheel acceleration limit
    against ``last_wheels``, then the additive ``noise`` (drawn by the caller; None: none).
    Elementwise, so a batch of worlds gets the bits each world would get alone.
    """
    sc = scenario
    rb = sc.robot
    sat = saturate(req, rb.wheel_base, rb.max_wheel_speed, rb.max_angular_rate)
    w = sat.wheels
    accel = np.zeros(w.shape[:-1])
    if dist.wheel_accel_limit > 0:
        lim = dist.wheel_accel_limit * sc.dt
        limited = last_wheels + np.clip(w - last_wheels, -lim, lim)
        accel = np.max(np.abs(w - limited), axis=-1)
        w = limited
    if noise is None:
        noise = np.zeros(w.shape)
    else:
        w = w + noise
    return {
        "wheels": np.ascontiguousarray(w),
        "excess": np.stack([sat.wheel_excess, sat.omega_excess], axis=-1),
        "accel_excess": accel,
        "noise": noise,
    }


class DisturbanceChannel:
    """One world's disturbances (see the env's class docstring): the true model, the buffers.

    Built at each reset of a disturbed episode and fed the world's own generator, so that
    :class:`RobotTrackingEnv` and every world of :class:`robotenv.vector.VectorRobotEnv` draw
    the same values in the same order.

    Args:
        scenario: the world's scenario.
        layout: its observation layout.
        robot_row: the kernel's nominal robot row (see :func:`robotenv._kernels.env_step_kernel`).
        dist: the episode's disturbances (from :func:`resolve_disturbances`).
    """

    def __init__(self, scenario: Scenario, layout: ObservationLayout, robot_row: np.ndarray,
                 dist: Disturbances):
        sc, n = scenario, scenario.n_robots
        self.scenario, self.layout, self.dist = sc, layout, dist
        rb = sc.robot
        self.true_b = rb.wheel_base * dist.wheel_base_factor
        """The true wheel base [m]."""
        # the kernel integrates with the true wheel base; the angular-rate limit is applied
        # beforehand with the nominal model (it is the controller's limit), so none here
        self.true_row = robot_row.copy()
        """The kernel's robot row of the true model (used when actuation is disturbed)."""
        self.true_row[0] = self.true_b
        self.true_row[3] = np.inf
        self._history: list[tuple[np.ndarray, np.ndarray]] = []
        self._held_pose = np.zeros((n, n, 3))
        self._held_vel = np.zeros((n, n, 2))
        self._held_stamp = np.zeros((n, n), dtype=np.int64)
        self._others_idx = np.array([[j for j in range(n) if j != i] for i in range(n)],
                                    dtype=np.int64).reshape(n, n - 1)

    def actuate(self, req: np.ndarray, last_wheels: np.ndarray,
                rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Nominal saturation, then the wheel acceleration limit, then actuation noise.

        ``last_wheels`` ``(n, 2)``: the wheels applied in the last step (zeros after a reset).
        """
        return actuate_wheels(req, last_wheels, self.draw_actuation_noise(rng), self.scenario,
                              self.dist)

    def draw_actuation_noise(self, rng: np.random.Generator) -> np.ndarray | None:
        """This step's additive wheel noise ``(n, 2)`` [m/s] (None when it is off)."""
        if self.dist.actuation_noise > 0:
            return rng.normal(0.0, self.dist.actuation_noise, (self.scenario.n_robots, 2))
        return None

    def sense(self, pose: np.ndarray, wheels: np.ndarray, obs: np.ndarray, step: int,
              rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Noisy own pose, delayed / dropped / noisy others; rewrites ``obs`` in place.

        ``step``: steps since the reset (0 at the reset itself).
        """
        dist = self.dist
        n, k = self.scenario.n_robots, dist.delay_steps
        b = self.true_b
        body = np.column_stack([0.5 * (wheels[:, 0] + wheels[:, 1]),
                                (wheels[:, 0] - wheels[:, 1]) / b])
        if step == 0:
            body[:] = 0.0  # at reset the kernel reports no motion
        self._history.append((pose.copy(), body))
        del self._history[: max(len(self._history) - (k + 1), 0)]
        stamp = max(step - k, 0)
        src_pose, src_vel = self._history[stamp - step - 1]
        if step == 0:
            recv = np.ones((n, n), dtype=bool)
        elif dist.drop_prob > 0:
            recv = rng.random((n, n)) >= dist.drop_prob
        else:
            recv = np.ones((n, n), dtype=bool)
        np.fill_diagonal(recv, True)
        self._held_pose = np.where(recv[..., None], src_pose[None], self._held_pose)
        self._held_vel = np.where(recv[..., None], src_vel[None], self._held_vel)
        self._held_stamp = np.where(recv, stamp, self._held_stamp)
        age = step - self._held_stamp
        own_sd = np.array([dist.obs_noise, dist.obs_noise, dist.obs_heading_noise])
        e_own = np.zeros((n, 3))
        if np.any(own_sd > 0):
            e_own = rng.normal(0.0, 1.0, (n, 3)) * own_sd
        oth_sd = np.array([dist.others_noise, dist.others_noise, dist.others_heading_noise])
        e_oth = np.zeros((n, n, 3))
        if np.any(oth_sd > 0):
            e_oth = rng.normal(0.0, 1.0, (n, n, 3)) * oth_sd
        eye = np.eye(n, dtype=bool)
        e_oth[eye] = 0.0
        own = pose + e_own
        others = self._held_pose + e_oth
        others[eye] = own
        vel = self._held_vel.copy()
        vel[eye] = body
        age[eye] = 0
        # the observation as computed from the observed values
        L, sl = self.layout, self.layout.slices
        f = obs.astype(np.float64)
        shift = e_own[:, :2]
        f[:, sl["pose"]] = np.column_stack([own[:, :2], np.cos(own[:, 2]), np.sin(own[:, 2])])
        f[:, sl["leader_rel"]] -= shift
        f[:, sl["lookahead"]] -= np.tile(shift, L.shapes["lookahead"][0])
        slots = self.scenario.n_robot_obs
        if n > 1 and slots != 0:
            idx = self._others_idx
            if slots is not None:  # the kernel's choice: the nearest by the true distance
                d = pose[idx, :2] - pose[:, None, :2]
                near = np.argsort(np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]),
                                  axis=1, kind="stable")
                idx = np.take_along_axis(idx, near, axis=1)[:, :slots]
            rows = np.arange(n)[:, None]
            oj = others[rows, idx]  # (n, n-1 or the slots in use, 3)
            vj = self._held_vel[rows, idx]
            th = self._held_pose[rows, idx, 2]
            blk = np.stack([oj[..., 0] - own[:, None, 0], oj[..., 1] - own[:, None, 1],
                            np.cos(oj[..., 2]), np.sin(oj[..., 2]),
                            vj[..., 0] * np.cos(th), vj[..., 0] * np.sin(th)], axis=-1)
            if slots is None:
                f[:, sl["others"]] = blk.reshape(n, -1)
            else:  # present flags and padding stay as the kernel wrote them
                ot = f[:, sl["others"]].reshape(n, slots, 7)
                ot[:, : blk.shape[1], :6] = blk
                f[:, sl["others"]] = ot.reshape(n, -1)
        m, width = L.shapes["obstacles"]
        if m:
            # per slot dx, dy, vx, vy, radius, present: shift the offsets, padding stays zero
            ob = f[:, sl["obstacles"]].reshape(n, m, width)
            ob[..., :2] -= shift[:, None, :] * ob[..., width - 1 : width]
            f[:, sl["obstacles"]] = ob.reshape(n, -1)
        obs[:] = f
        return {"own": own, "others": others, "vel": vel, "age": age, "e_own": e_own,
                "e_oth": e_oth, "dropped": ~recv}

    def report(self, infos: dict, agents: list[str], act: dict | None,
               sensed: dict | None) -> None:
        """Add the drawn and applied disturbance values to ``infos`` (documented in the class)."""
        n = self.scenario.n_robots
        noise = act["noise"] if act is not None else np.zeros((n, 2))
        accel = act["accel_excess"].tolist() if act is not None else [0.0] * n
        for i, a in enumerate(agents):
            info = infos[a]
            info["saturation"]["accel_excess"] = accel[i]
            rep = {"actuation_noise": noise[i].copy(), "wheel_base": self.true_b}
            if sensed is not None:
                info["observed"] = {
                    "pose": sensed["own"][i].copy(),
                    "others_pose": sensed["others"][i].copy(),
                    "others_velocity": sensed["vel"][i].copy(),
                    "others_age": sensed["age"][i].copy(),
                }
                rep["obs_noise"] = sensed["e_own"][i].copy()
                rep["others_noise"] = sensed["e_oth"][i].copy()
                rep["dropped"] = sensed["dropped"][i].copy()
            info["disturbances"] = rep


class RobotTrackingEnv(ParallelEnv):
    """Differential-drive robots that track virtual leaders on Lissajous curves.

    ## Description
    The task of Merabti, Belarbi & Bouchachi, "Single and Multi Objective Predictive Control of
    Mobile Robots": each robot ``i`` follows its own virtual leader on a figure-8
    ``x = cos(w0 t + phi_i)``, ``y = sin(2 w0 t + phi_i)`` while avoiding circular obstacles
    (static, or moving on a line or on their own Lissajous curve: see :mod:`robotenv.obstacles`)
    and the other robots. In the ``paper`` scenario the two leaders run the same
    figure-8 in opposite directions and meet head-on at the origin.

    ## Action Space
    Per agent ``Box(-vmax, vmax, (2,), float32)``: right and left wheel speeds ``(v_r, v_l)``
    [m/s] (``vmax = 0.7``). Requests outside the box or with ``|omega| > max_angular_rate`` are
    projected onto the feasible set (see :func:`robotenv.dynamics.saturate`) and the cut is
    reported in ``infos[agent]["saturation"]``.

    ## Observation Space
    Per agent a float32 ``Box`` of length ``ObservationLayout(scenario).size`` (37 for the paper
    scenario); the named layout is documented in :mod:`robotenv.observations` and
    :meth:`decode_observation` splits a vector into its fields. ``Scenario.n_robot_obs = R``
    replaces the block of every other robot by the R nearest ones (padded, with a present
    flag), so that scenarios with different numbers of robots give vectors of one size.

    ## Rewards
    ``reward_i = -(w_track * |e_i|^2 + w_effort * |u_i|^2 + w_prox * prox_i + w_coll * coll_i)``
    with ``e_i`` the distance to the own leader, ``u_i`` the applied wheel speeds, ``prox_i`` the
    squared intrusion into the safety distance to other robots plus the squared intrusion into
    the obstacle margin, and ``coll_i`` 1 while in contact. The weighted terms are in
    ``infos[agent]["reward_terms"]``.

    ## Starting State
    The scenario's start poses; with reset options ``start_noise`` (std of a Gaussian offset of
    the start position [m]), ``heading_noise`` (half-width of a uniform heading offset [rad]) and
    ``phase_noise`` (half-width of a uniform offset of each leader's phase [rad]), drawn from the
    env's own generator. The leader phases in use are in ``infos[agent]["leader_phase"]``.

    ## Disturbances
    :class:`~robotenv.scenario.Disturbances` (``scenario.disturbances``, each field also a reset
    option of the same name; all off by default, and then the env is bit-identical to the
    undisturbed one). A step applies, in this order: the nominal saturation (reported in
    ``saturation``), the wheel acceleration limit ``|dv| <= wheel_accel_limit * dt`` per wheel
    against the wheels applied in the last step (the cut in ``saturation["accel_excess"]``
    [m/s]), additive actuation noise, the physical wheel-speed limit, and the motion with the
    true wheel base ``wheel_base_factor * robot.wheel_base``. The observation is computed from
    the *observed* values: the own pose plus noise (every field relative to the own position
    shifts with it; the nearest obstacles, and with ``n_robot_obs`` the nearest robots, are still
    chosen by the true distance), and for each
    other robot the last received pose and velocity plus noise. A message about robot ``j``
    carries its state of ``delay_steps`` steps ago (the start state before that) and is lost
    with probability ``drop_prob`` per step and (observer, robot) pair; the last received one
    is then kept. ``infos[a]["pose"]`` stays the true pose; with any sensing disturbance on,
    ``infos[a]["observed"]`` holds ``pose`` (3,) the observed own pose, ``others_pose`` (n, 3)
    the observed pose of every robot (row ``a``'s own index: the observed own pose),
    ``others_velocity`` (n, 2) their received (v [m/s], omega [rad/s]) and ``others_age`` (n,)
    how many steps old that information is (0 for the own row). ``infos[a]["disturbances"]``
    reports the draws: ``actuation_noise`` (2,) [m/s], ``wheel_base`` (the true one) [m], and
    with sensing disturbances ``obs_noise`` (3,), ``others_noise`` (n, 3) and ``dropped`` (n,)
    (updates lost this step). Draw order per step: actuation noise, drops, own noise, others'
    noise, each only when its field is non-zero.

    ## Episode End
    Truncation after ``scenario.max_steps`` steps (or ``max_cycles``). With
    ``collision_mode="terminate"`` (default) any contact, robot-robot or robot-obstacle, ends
    the episode for all robots at once; with ``"continue"`` contacts are recorded in infos and
    the episode goes on.

    ## Inputs and outputs
    Actions must be real numbers (numpy arrays of a float or int dtype, or lists / tuples of
    Python or numpy numbers); strings, bools and complex values are refused with a
    ``ValueError`` naming the agent. ``reset(seed=...)`` takes ``None`` or an int >= 0 and the
    reset options any finite real number >= 0, numpy scalars included. Every array in the
    returned infos is a fresh copy the caller owns (changing it does not move a robot).
    ``state()`` is float64 with the headings wrapped to [-pi, pi); ``infos[a]["pose"]`` keeps
    the integrated, unwrapped heading.

    ## Arguments
    ``scenario``: preset name, TOML path or :class:`~robotenv.scenario.Scenario` (default
    ``"paper"``); ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"``;
    ``collision_mode``: ``"terminate"`` or ``"continue"``; ``max_cycles``: overrides the
    episode length.

    ## Version History
    * v0: initial release.
    """

    metadata = {
        "name": "robotenv_tracking_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        render_mode: str | None = None,
        collision_mode: str = "terminate",
        max_cycles: int | None = None,
    ):
        sc = get_scenario(scenario)
        if max_cycles is not None:
            if not is_int(max_cycles) or max_cycles < 1:
                raise ValueError(f"max_cycles must be an int >= 1, got {max_cycles!r}")
            sc = sc.replace(max_steps=int(max_cycles))
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if collision_mode not in COLLISION_MODES:
            raise ValueError(
                f"collision_mode must be one of {COLLISION_MODES}, got {collision_mode!r}"
            )
        self.scenario: Scenario = sc
        self.render_mode = render_mode
        self.collision_mode = collision_mode
        self.layout = ObservationLayout(sc)
        self.possible_agents = [f"robot_{i}" for i in range(sc.n_robots)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        vmax = sc.robot.max_wheel_speed
        self._action_space = spaces.Box(-vmax, vmax, (2,), np.float32)
        self._observation_space = spaces.Box(-np.inf, np.inf, (self.layout.size,), np.float32)
        self.action_spaces = {a: self._action_space for a in self.possible_agents}
        self.observation_spaces = {a: self._observation_space for a in self.possible_agents}
        low = np.full(self.state_size, -np.inf)
        low[2:-1:7] = -math.pi
        self._state_space = spaces.Box(low, -low, (self.state_size,), np.float64)
        # constant model data, as arrays
        self._motion = ObstacleMotion(sc.obstacles)
        self._obs_c = self._motion.start
        self._obs_v = np.zeros_like(self._obs_c)
        self._obs_r = self._motion.radius
        self._look_t = sc.lookahead_dt * np.arange(1, sc.n_lookahead + 1)
        self._robot_slots = -1 if sc.n_robot_obs is None else int(sc.n_robot_obs)
        """The kernel's ``n_robot_slots`` (-1: every other robot, in agent order)."""
        rb = sc.robot
        self._robot_row = np.array(
            [
                rb.wheel_base,
                rb.radius,
                rb.max_wheel_speed,
                rb.max_angular_rate,
                sc.dt,
                sc.safety_distance,
                sc.obstacle_margin,
            ]
        )
        w = sc.weights
        self._weight_row = np.array([w.tracking, w.effort, w.proximity, w.collision])
        self._zero_req = np.zeros((sc.n_robots, 2))
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._renderer = None
        self._reset_done = False
        self.agents: list[str] = []

    # --- spaces ----------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:  # noqa: D102
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:  # noqa: D102
        self._check_agent(agent)
        return self._action_space

    @property
    def state_space(self) -> spaces.Box:
        """Space of :meth:`state`."""
        return self._state_space

    @property
    def state_size(self) -> int:
        """Length of :meth:`state`: per robot pose (3), leader position (2), wheels (2); then t."""
        return 7 * self.scenario.n_robots + 1

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    # --- episode ---------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; see the class docstring for ``options``.

        ``seed``: ``None`` (keep the generator, or draw a fresh one on the first reset) or an
        int >= 0 (Python or numpy).
        """
        if seed is not None and (not is_int(seed) or seed < 0):
            raise ValueError(f"seed must be None or an int >= 0, got {seed!r}")
        if seed is not None or self._np_random is None:
            seed = None if seed is None else int(seed)
            self._np_random = np.random.default_rng(seed)
            self._np_random_seed = seed
        noise = check_reset_options(options)
        sc = self.scenario
        dist = resolve_disturbances(sc.disturbances, options)
        n = sc.n_robots
        starts, phases = draw_reset(sc, self._np_random, noise)
        self._leaders = LeaderParams(sc.leaders)
        self._leaders.phase = phases
        self._pose = starts
        self._wheels = np.zeros((n, 2))
        self._step = 0
        self._cum_sat = np.zeros(n, dtype=np.int64)
        self._dist = dist
        self._dist_flags = (dist.actuation, dist.sensing)
        self._channel = (
            DisturbanceChannel(sc, self.layout, self._robot_row, dist) if dist.active else None
        )
        self.agents = self.possible_agents[:]
        self._reset_done = True
        self._ended = False
        if self._renderer is not None:
            self._renderer.reset()
        self._lead_rows = np.array(
            [getattr(self._leaders, k) for k in ("w0", "phase", "ax", "ay", "ratio", "cx", "cy")]
        )
        obs, infos, _, _ = self._advance(None)
        if self.render_mode == "human":
            self.render()
        return obs, infos

    @property
    def time(self) -> float:
        """Time since reset [s]."""
        return self._step * self.scenario.dt

    def step(self, actions: dict[str, Any]):
        """Apply every live agent's wheel speeds for one sampling time."""
        if not self._reset_done:
            raise RuntimeError("step() called before reset(): call env.reset(seed=...) first")
        if not self.agents:
            raise RuntimeError(
                "step() called after the episode ended (no live agents): call env.reset()"
            )
        sc = self.scenario
        n = sc.n_robots
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict {{agent: (v_r, v_l)}}, got {type(actions)}")
        if len(actions) != n or any(a not in self._index for a in actions):
            unknown = [a for a in actions if a not in self._index]
            if unknown:
                raise ValueError(f"unknown agent(s) {unknown}; agents are {self.agents}")
            missing = [a for a in self.agents if a not in actions]
            raise ValueError(f"missing action(s) for {missing}; every live agent must act")
        acts = [actions[a] for a in self.possible_agents]
        req = None
        # only real numbers: numpy would turn "0.5" and True into 0.5 and 1.0, and drop the
        # imaginary part of complex values. Fast path: every action a plain real ndarray (what
        # the spaces and the agents give); anything else is checked element by element.
        fast = True
        for x in acts:
            if type(x) is not np.ndarray or x.dtype.kind not in "fiu":
                fast = False
                break
        if fast or all(_real_action(x) for x in acts):
            try:
                req = np.array(acts, dtype=np.float64)
            except (ValueError, TypeError):
                req = None
        if req is None or req.shape != (n, 2) or not np.all(np.isfinite(req)):
            raise ValueError(self._diagnose_actions(actions))
        self._step += 1
        truncated = self._step >= sc.max_steps
        obs, infos, collided, reward = self._advance(req)
        terminate = self.collision_mode == "terminate" and collided
        rewards = dict(zip(self.possible_agents, reward, strict=True))
        terms = dict.fromkeys(self.possible_agents, terminate)
        truncs = dict.fromkeys(self.possible_agents, truncated and not terminate)
        if terminate or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def _diagnose_actions(self, actions: dict[str, Any]) -> str:
        """Name the first agent whose action is malformed (slow path, errors only)."""
        for a in self.possible_agents:
            x = actions[a]
            if not _real_action(x):
                if isinstance(x, np.ndarray) and x.dtype.kind not in "fiu":
                    return (
                        f"action of {a} must be real wheel speeds (v_r, v_l) [m/s], got an "
                        f"array of dtype {x.dtype}"
                    )
                return (
                    f"action of {a} must be a length-2 array of real numbers (v_r, v_l) [m/s] "
                    f"(not strings, bools or complex), got {x!r}"
                )
            try:
                arr = np.asarray(x, dtype=np.float64)
            except (ValueError, TypeError):
                return f"action of {a} must be a length-2 array (v_r, v_l) [m/s], got {x!r}"
            if arr.shape != (2,):
                return f"action of {a} must have shape (2,) = (v_r, v_l), got shape {arr.shape}"
            if not np.all(np.isfinite(arr)):
                return f"action of {a} is not finite: {actions[a]!r}"
        return "malformed actions"

    def _advance(self, req: np.ndarray | None):
        """Step (unless ``req`` is None) and observe: obs, infos, any contact, rewards (list)."""
        sc = self.scenario
        t = self._step * sc.dt
        actuation, sensing = self._dist_flags
        robot_row = self._robot_row
        act = None
        if req is not None and actuation:
            act = self._channel.actuate(req, self._wheels, self._np_random)
            req, robot_row = act["wheels"], self._channel.true_row
        if self._motion.static:
            centres, velocities = self._obs_c, self._obs_v
        else:
            centres, velocities = self._motion.state_at(t)
        pose, wheels, excess, obs, terms, scal, ref = env_step_kernel(
            self._pose,
            self._zero_req if req is None else req,
            req is not None,
            t,
            self._lead_rows,
            self._look_t,
            centres,
            velocities,
            self._obs_r,
            robot_row,
            self._weight_row,
            sc.n_obstacle_obs,
            self._robot_slots,
            self.layout.size,
        )
        self._pose = pose
        if req is not None:
            self._wheels = wheels
        if act is not None:  # report the controller-level saturation, not the physical clip
            excess = act["excess"]
        sensed = (
            self._channel.sense(pose, wheels, obs, self._step, self._np_random)
            if sensing
            else None
        )
        # python floats once per array: cheaper than per-element numpy scalar conversions
        sl, tl, el = scal.tolist(), terms.tolist(), excess.tolist()
        # the rewards as numpy's -terms.sum(axis=1) gives them (a left-to-right sum of four
        # terms, bit for bit), without a reduction per step
        reward = [-(ti[0] + ti[1] + ti[2] + ti[3]) for ti in tl]
        collided = any(si[3] > 0 or si[4] > 0 for si in sl)
        phl = self._lead_rows[1].tolist()
        # the caller owns what it gets: copies of the env's pose and wheels, never views
        pose_c, wheels_c = pose.copy(), self._wheels.copy()
        obs_d, infos = {}, {}
        for i, a in enumerate(self.possible_agents):
            obs_d[a] = obs[i]
            si, ti = sl[i], tl[i]
            infos[a] = {
                "time": t,
                "pose": pose_c[i],
                "reference": ref[i],
                "leader_phase": phl[i],
                "tracking_error": si[0],
                "robot_distance": si[1],
                "obstacle_clearance": si[2],
                "robot_collision": si[3] > 0,
                "obstacle_collision": si[4] > 0,
                "wheels": wheels_c[i],
                "saturation": {"wheel_excess": el[i][0], "omega_excess": el[i][1]},
                "reward_terms": {
                    "tracking": ti[0],
                    "effort": ti[1],
                    "proximity": ti[2],
                    "collision": ti[3],
                },
            }
        if actuation or sensing:
            self._channel.report(infos, self.possible_agents, act, sensed)
        return obs_d, infos, collided, reward

    def state(self) -> np.ndarray:
        """Global state, float64: per robot (x, y, theta, leader x, leader y, v_r, v_l), then t.

        theta is wrapped to [-pi, pi) here (the integrated heading in ``infos[a]["pose"]`` is
        not wrapped, so that it stays continuous); float64 keeps its resolution over long
        episodes.
        """
        if not self._reset_done:
            raise RuntimeError("state() called before reset()")
        t = self._step * self.scenario.dt
        ref, _, _ = reference(self._leaders, t)
        per = np.column_stack([self._pose, ref, self._wheels])
        per[:, 2] = wrap_angle(per[:, 2])
        return np.concatenate([per.ravel(), [t]])

    def decode_observation(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Split an observation into its named fields (see :mod:`robotenv.observations`)."""
        return self.layout.decode(obs)

    # --- rendering -------------------------------------------------------------------------
    def render(self):
        """Draw the scene: ``rgb_array`` returns an ``(H, W, 3)`` uint8 image."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; nothing drawn")
            return None
        if not self._reset_done:
            raise RuntimeError("render() called before reset()")
        if self._renderer is None:
            from robotenv.rendering import Renderer

            self._renderer = Renderer(self.scenario, human=self.render_mode == "human")
        ref, _, _ = reference(self._leaders, self._step * self.scenario.dt)
        img = self._renderer.draw(self._pose, ref, self._step * self.scenario.dt, self._leaders)
        return img if self.render_mode == "rgb_array" else None

    def close(self) -> None:  # noqa: D102
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_renderer"] = None
        return d
