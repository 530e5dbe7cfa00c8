"""The PettingZoo parallel environment: differential-drive robots tracking virtual leaders."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from robotenv._kernels import env_step_kernel
from robotenv.leaders import LeaderParams, reference
from robotenv.observations import ObservationLayout
from robotenv.obstacles import ObstacleMotion
from robotenv.scenario import Scenario, get_scenario

__all__ = ["RobotTrackingEnv"]

REWARD_TERMS = ("tracking", "effort", "proximity", "collision")
COLLISION_MODES = ("terminate", "continue")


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
    :meth:`decode_observation` splits a vector into its fields.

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

    ## Episode End
    Truncation after ``scenario.max_steps`` steps (or ``max_cycles``). With
    ``collision_mode="terminate"`` (default) any contact, robot-robot or robot-obstacle, ends
    the episode for all robots at once; with ``"continue"`` contacts are recorded in infos and
    the episode goes on.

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
            if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
                raise ValueError(f"max_cycles must be an int >= 1, got {max_cycles!r}")
            sc = sc.replace(max_steps=max_cycles)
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
        self._state_space = spaces.Box(-np.inf, np.inf, (self.state_size,), np.float32)
        # constant model data, as arrays
        self._motion = ObstacleMotion(sc.obstacles)
        self._obs_c = self._motion.start
        self._obs_v = np.zeros_like(self._obs_c)
        self._obs_r = self._motion.radius
        self._look_t = sc.lookahead_dt * np.arange(1, sc.n_lookahead + 1)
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
        """Start an episode; see the class docstring for ``options``."""
        if seed is not None or self._np_random is None:
            self._np_random = np.random.default_rng(seed)
            self._np_random_seed = seed
        opts = dict(options or {})
        allowed = ("start_noise", "heading_noise", "phase_noise")
        unknown = set(opts) - set(allowed)
        if unknown:
            # a warning, not an error: PettingZoo's own API checkers pass arbitrary options
            import gymnasium

            gymnasium.logger.warn(
                f"ignoring unknown reset option(s) {sorted(unknown)}; allowed: {allowed}"
            )
        noise = {}
        for k in allowed:
            v = opts.get(k, 0.0)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or v < 0
            ):
                raise ValueError(f"reset option {k} must be a finite number >= 0, got {v!r}")
            noise[k] = v
        sc = self.scenario
        n = sc.n_robots
        starts = np.array(sc.starts, dtype=np.float64)
        phases = np.array([lead.phase for lead in sc.leaders], dtype=np.float64)
        rng = self._np_random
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
                raise RuntimeError("could not draw start poses free of contact in 1000 tries")
        if noise["phase_noise"] > 0:
            phases = phases + rng.uniform(-1, 1, n) * noise["phase_noise"]
        self._leaders = LeaderParams(sc.leaders)
        self._leaders.phase = phases
        self._pose = starts
        self._wheels = np.zeros((n, 2))
        self._step = 0
        self._cum_sat = np.zeros(n, dtype=np.int64)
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
        try:
            req = np.array([actions[a] for a in self.possible_agents], dtype=np.float64)
        except (ValueError, TypeError):
            req = None
        if req is None or req.shape != (n, 2) or not np.all(np.isfinite(req)):
            raise ValueError(self._diagnose_actions(actions))
        self._step += 1
        truncated = self._step >= sc.max_steps
        obs, infos, collided, reward = self._advance(req)
        terminate = self.collision_mode == "terminate" and bool(collided.any())
        rewards = dict(zip(self.possible_agents, reward.tolist(), strict=True))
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
            try:
                arr = np.asarray(actions[a], dtype=np.float64)
            except (ValueError, TypeError):
                return (
                    f"action of {a} must be a length-2 array (v_r, v_l) [m/s], got {actions[a]!r}"
                )
            if arr.shape != (2,):
                return f"action of {a} must have shape (2,) = (v_r, v_l), got shape {arr.shape}"
            if not np.all(np.isfinite(arr)):
                return f"action of {a} is not finite: {actions[a]!r}"
        return "malformed actions"

    def _advance(self, req: np.ndarray | None):
        """Step (unless ``req`` is None) and observe: obs, infos, contact flags, rewards."""
        sc = self.scenario
        t = self._step * sc.dt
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
            self._robot_row,
            self._weight_row,
            sc.n_obstacle_obs,
            self.layout.size,
        )
        self._pose = pose
        if req is not None:
            self._wheels = wheels
        reward = -terms.sum(axis=1)
        collided = (scal[:, 3] + scal[:, 4]) > 0
        # python floats once per array: cheaper than per-element numpy scalar conversions
        sl, tl, el, phl = scal.tolist(), terms.tolist(), excess.tolist(), self._lead_rows[1]
        obs_d, infos = {}, {}
        for i, a in enumerate(self.possible_agents):
            obs_d[a] = obs[i]
            si, ti = sl[i], tl[i]
            infos[a] = {
                "time": t,
                "pose": pose[i],
                "reference": ref[i],
                "leader_phase": float(phl[i]),
                "tracking_error": si[0],
                "robot_distance": si[1],
                "obstacle_clearance": si[2],
                "robot_collision": si[3] > 0,
                "obstacle_collision": si[4] > 0,
                "wheels": self._wheels[i],
                "saturation": {"wheel_excess": el[i][0], "omega_excess": el[i][1]},
                "reward_terms": {
                    "tracking": ti[0],
                    "effort": ti[1],
                    "proximity": ti[2],
                    "collision": ti[3],
                },
            }
        return obs_d, infos, collided, reward

    def state(self) -> np.ndarray:
        """Global state: per robot (x, y, theta, leader x, leader y, v_r, v_l), then time."""
        if not self._reset_done:
            raise RuntimeError("state() called before reset()")
        t = self._step * self.scenario.dt
        ref, _, _ = reference(self._leaders, t)
        per = np.column_stack([self._pose, ref, self._wheels])
        return np.concatenate([per.ravel(), [t]]).astype(np.float32)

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
