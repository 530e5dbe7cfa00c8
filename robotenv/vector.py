"""E worlds of one scenario stepped by one compiled call: the batched twin of the parallel env.

:func:`vector_env` builds a :class:`VectorRobotEnv`. World ``k`` seeded with ``seed + k`` is
bit for bit the episode of ``robotenv.parallel_env()`` reset with ``seed + k`` under the same
actions (observations, rewards, infos), because both draw their resets with
:func:`robotenv.env.draw_reset` and step with :func:`robotenv._kernels.world_step`.

Arrays, with ``E = num_envs``, ``n`` robots and ``d = ObservationLayout(scenario).size``:

================  ===============  ==========================================================
returned          shape, dtype     meaning
================  ===============  ==========================================================
``obs``           (E, n, d) f32    every robot's observation (layout of the single env)
``rewards``       (E, n) f64       the env's reward per robot
``terminated``    (E,) bool        a contact ended the world's episode (``"terminate"`` mode)
``truncated``     (E,) bool        the world reached ``max_cycles`` steps
``infos``         dict of arrays   the single env's info keys with a leading E axis (below)
================  ===============  ==========================================================

``infos`` keys: ``time (E,)``, ``pose (E, n, 3)``, ``reference (E, n, 2)``, ``leader_phase``,
``tracking_error``, ``robot_distance``, ``obstacle_clearance`` ``(E, n)`` float,
``robot_collision``, ``obstacle_collision`` ``(E, n)`` bool, ``wheels (E, n, 2)``,
``saturation`` ``{"wheel_excess", "omega_excess"}`` and ``reward_terms`` ``{"tracking",
"effort", "proximity", "collision"}`` of ``(E, n)`` arrays. The caller owns everything it is
returned: each call hands out arrays that the env never writes again (the kernel writes a fresh
set per call, so nothing is copied; some info arrays are views of one fresh block, e.g. the
four reward terms are the rows of one ``(4, E, n)`` array, each row contiguous).

Moving obstacles: each world's obstacle centres and velocities at its own time are computed in
the compiled call by :func:`robotenv._kernels.obstacle_state_one`, the env's own definition.
Disturbances (``scenario.disturbances`` or the reset options of the same name): each world
has a :class:`robotenv.env.DisturbanceChannel`, the env's own code, fed the world's own
generator in the env's draw order. The actuation is batched (:func:`robotenv.env.actuate_wheels`,
elementwise; only the noise draws are per world); the sensing runs per world in Python (the
kernel call stays one batched call), which makes a step with sensing disturbances cost O(E)
numpy calls.
The infos then gain the env's keys with a leading world axis: ``saturation["accel_excess"]
(E, n)``, ``disturbances`` (``actuation_noise (E, n, 2)``, ``wheel_base (E, n)`` and with
sensing ``obs_noise (E, n, 3)``, ``others_noise (E, n, n, 3)``, ``dropped (E, n, n)``) and
with sensing ``observed`` (``pose (E, n, 3)``, ``others_pose (E, n, n, 3)``,
``others_velocity (E, n, n, 2)``, ``others_age (E, n, n)``). All worlds share one disturbance
model between two :meth:`VectorRobotEnv.reset` calls.

Autoreset: Gymnasium 1.x's ``AutoresetMode.SAME_STEP`` (``metadata["autoreset_mode"]``). A world
whose episode ends in ``step`` is reset in the same call: ``obs[k]`` and the infos of world k
are those of its new episode, while ``infos["final_obs"]`` (an object array of E entries,
``None`` for the worlds that did not end) and ``infos["final_info"]`` (the step's infos, all
worlds) hold the last step; ``infos["_final_obs"]`` and ``infos["_final_info"]`` are the masks
of the worlds that ended, as in ``gymnasium.vector.SyncVectorEnv``. The automatic reset draws
from the world's own generator (as ``env.reset()`` without a seed would) with the options of
the last :meth:`VectorRobotEnv.reset`.
"""

from __future__ import annotations

import operator
from typing import Any

import numpy as np
from gymnasium import spaces

from robotenv._kernels import vec_step_kernel, vec_step_kernel_threaded
from robotenv.env import (
    DisturbanceChannel,
    RobotTrackingEnv,
    actuate_wheels,
    check_reset_options,
    draw_reset,
    resolve_disturbances,
)
from robotenv.scenario import Scenario

__all__ = ["MAX_WORLD_BYTES", "VectorRobotEnv", "vector_env", "world_bytes"]

try:  # Gymnasium >= 1.1 names the modes
    from gymnasium.vector import AutoresetMode

    _SAME_STEP: Any = AutoresetMode.SAME_STEP
except ImportError:  # pragma: no cover
    _SAME_STEP = "SameStep"


def _seed_value(seed: Any) -> int | None:
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be None or an int >= 0, got {seed!r}")
    if seed < 0:
        raise ValueError(f"seed must be None or an int >= 0, got {seed!r}")
    return int(seed)


MAX_WORLD_BYTES = 16 * 2**30
"""Largest estimated memory of a vector env's arrays (:func:`world_bytes` x worlds) [bytes]."""


def world_bytes(n_robots: int, obs_size: int) -> int:
    """Lower estimate of the memory one world of :class:`VectorRobotEnv` takes [bytes].

    Per observation entry: the float32 observation and the spaces' float32 bounds and bool
    masks (gymnasium's ``Box`` holds them at full shape), 14 bytes; per robot about 40 float64
    values of state, step outputs and infos.
    """
    return int(n_robots) * (14 * int(obs_size) + 8 * 40) + 64


_THREADED_MIN_WORLDS = 64
"""Fewer worlds than this in one call (e.g. an automatic reset of a few) run on one thread:
waking the others would cost more than it saves."""


def _check_threads(num_threads: Any) -> int:
    from numba import config

    top = int(config.NUMBA_NUM_THREADS)
    if (
        isinstance(num_threads, (bool, np.bool_))
        or not isinstance(num_threads, (int, np.integer))
        or not 1 <= num_threads <= top
    ):
        raise ValueError(
            f"num_threads must be an int in [1, {top}] (numba.config.NUMBA_NUM_THREADS), "
            f"got {num_threads!r}"
        )
    return int(num_threads)


class VectorRobotEnv:
    """``num_envs`` worlds of one scenario, stepped together (see the module docstring).

    Args:
        num_envs: number of worlds E (>= 1; more than ``MAX_WORLD_BYTES`` would take, by
            :func:`world_bytes`, is refused before anything is allocated).
        scenario: preset name, TOML path or :class:`~robotenv.scenario.Scenario` (default
            ``"paper"``).
        collision_mode: ``"terminate"`` (a contact ends that world's episode) or ``"continue"``.
        max_cycles: overrides the episode length in steps.
        num_threads: threads of the compiled step (1: the calling thread only). With more, the
            worlds are split into ``num_threads`` consecutive slices stepped in numba's threads
            (same bits as one thread; calls with fewer than 64 worlds stay on one thread); at
            most ``numba.config.NUMBA_NUM_THREADS`` (the cores). It pays only on cores that
            nothing else uses: each step waits for its slowest slice, and on a 2-core machine
            busy with other jobs 2 threads were slower than 1.
    """

    render_mode = None
    """No rendering (one figure per world would defeat the purpose)."""

    metadata = {
        "name": "robotenv_tracking_vector_v0",
        "render_modes": [],
        "autoreset_mode": _SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        *,
        scenario: str | Scenario | None = None,
        collision_mode: str = "terminate",
        max_cycles: int | None = None,
        num_threads: int = 1,
    ):
        self.num_threads: int = _check_threads(num_threads)
        if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        num_envs = operator.index(num_envs)
        if num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if isinstance(max_cycles, np.integer) and not isinstance(max_cycles, np.bool_):
            max_cycles = int(max_cycles)
        # the single env validates the arguments and holds the constant model arrays
        self._env = RobotTrackingEnv(
            scenario=scenario, collision_mode=collision_mode, max_cycles=max_cycles
        )
        env = self._env
        sc = env.scenario
        per_world = world_bytes(sc.n_robots, env.layout.size)
        if num_envs * per_world > MAX_WORLD_BYTES:
            raise ValueError(
                f"num_envs must be an int in [1, {MAX_WORLD_BYTES // per_world}] for this "
                f"scenario: {num_envs} worlds would take about "
                f"{num_envs * per_world / 2**30:.3g} GiB (limit {MAX_WORLD_BYTES / 2**30:g} GiB)"
            )
        self.scenario: Scenario = sc
        self.collision_mode = collision_mode
        self.layout = env.layout
        self.num_envs: int = num_envs
        self.n_robots: int = sc.n_robots
        self.possible_agents = list(env.possible_agents)
        n, d, e = sc.n_robots, env.layout.size, num_envs
        vmax = sc.robot.max_wheel_speed
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (n, d), np.float32)
        self.single_action_space = spaces.Box(-vmax, vmax, (n, 2), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (e, n, d), np.float32)
        self.action_space = spaces.Box(-vmax, vmax, (e, n, 2), np.float32)
        rows = ("w0", "phase", "ax", "ay", "ratio", "cx", "cy")
        self._lead_base = np.array([[getattr(lead, k) for lead in sc.leaders] for k in rows], float)
        # state, one row per world (updated in place: the int64 views alias it)
        self._pose = np.zeros((e, n, 3))
        self._req = np.zeros((e, n, 2))
        self._lead = np.repeat(self._lead_base[None], e, axis=0)
        self._lead_bits = self._lead.view(np.int64)
        self._steps = np.zeros(e, dtype=np.int64)
        self._t = np.zeros(e)
        self._t_bits = self._t.view(np.int64)
        self._wheels = np.zeros((e, n, 2))
        m = len(sc.obstacles)
        mo = env._motion
        self._moving = not mo.static
        self._motion = (mo._kind, mo.start, mo._vm, mo._travel_m, mo._path_m)
        self._obs_c0 = np.ascontiguousarray(mo.start, dtype=float).reshape(m, 2)
        self._obs_v0 = np.zeros((m, 2))
        self._out: tuple[np.ndarray, ...] = self._new_out()
        self._all = np.arange(e, dtype=np.int64)
        self._rngs: list[np.random.Generator] | None = None
        self._noise = check_reset_options(None)
        self._dist = resolve_disturbances(sc.disturbances, None)
        self._row = env._robot_row  # the kernel's robot row while stepping (true model)
        self._channels: list[DisturbanceChannel | None] = [None] * e
        self._act_noise = np.zeros((e, n, 2))  # this step's actuation draws, 0 after a reset
        self._act_accel = np.zeros((e, n))
        self._sensed: list[dict[str, np.ndarray] | None] = [None] * e
        self._reset_done = False

    # --- episode ---------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every world: world ``k`` from ``seed + k`` (``None``: continue, or entropy).

        ``options`` are the single env's reset options (``start_noise``, ``heading_noise``,
        ``phase_noise`` and the disturbance fields); they also apply to every automatic reset
        until the next call.
        """
        seed = _seed_value(seed)
        noise = check_reset_options(options)
        dist = resolve_disturbances(self.scenario.disturbances, options)
        if seed is not None:
            self._rngs = [np.random.default_rng(seed + k) for k in range(self.num_envs)]
        elif self._rngs is None:
            root = np.random.SeedSequence()
            self._rngs = [np.random.default_rng(s) for s in root.spawn(self.num_envs)]
        self._noise = noise
        self._dist = dist
        self._row = DisturbanceChannel(
            self.scenario, self.layout, self._env._robot_row, dist
        ).true_row if dist.actuation else self._env._robot_row
        self._out = self._new_out()
        self._reset_worlds(self._all)
        self._reset_done = True
        return self._out[0], self._infos()

    def set_autoreset_options(self, options: dict[str, Any] | None) -> None:
        """Use ``options`` for the automatic resets from now on (:meth:`reset` sets its own).

        The disturbances they resolve to must be those of the last :meth:`reset` (every world
        shares one model); to change them, call :meth:`reset` with the new options.
        """
        noise = check_reset_options(options)
        dist = resolve_disturbances(self.scenario.disturbances, options)
        if dist != self._dist:
            raise ValueError(
                "set_autoreset_options cannot change the disturbances (all worlds share one "
                f"model): {dist} differs from the last reset's {self._dist}; call "
                "reset(options=...) instead"
            )
        self._noise = noise

    def reset_worlds(self, worlds: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """End the episodes of ``worlds`` now and start new ones, as an automatic reset does.

        ``worlds``: indices ``(m,)`` or a mask ``(E,)``. Each of them draws its new episode from
        its own generator with the automatic resets' options; the other worlds are untouched.
        Returns the observations and infos of every world (new arrays; what earlier calls
        returned is not written). For training code that ends episodes early, e.g. to put the
        worlds' episodes out of phase.
        """
        if not self._reset_done:
            raise RuntimeError("reset_worlds() called before reset(): call venv.reset() first")
        a = np.asarray(worlds)
        if a.dtype == bool:
            if a.shape != (self.num_envs,):
                raise ValueError(
                    f"worlds: a mask must have shape ({self.num_envs},), got {a.shape}"
                )
            idx = np.flatnonzero(a)
        elif a.ndim == 1 and (a.size == 0 or np.issubdtype(a.dtype, np.integer)):
            idx = a.astype(np.intp)
            if idx.size and (idx.min() < 0 or idx.max() >= self.num_envs):
                raise ValueError(
                    f"worlds: indices must be in [0, {self.num_envs - 1}], got {a.tolist()}"
                )
            if np.unique(idx).size != idx.size:
                raise ValueError(f"worlds: indices must be distinct, got {a.tolist()}")
        else:
            raise ValueError(
                f"worlds must be 1-D integer indices or a bool mask of shape ({self.num_envs},), "
                f"got dtype {a.dtype} and shape {a.shape}"
            )
        self._out = tuple(x.copy() for x in self._out)
        if idx.size:
            self._reset_worlds(np.sort(idx))
        return self._out[0], self._infos()

    def _reset_worlds(self, idx: np.ndarray) -> None:
        """Draw new episodes for the worlds ``idx`` and observe them."""
        assert self._rngs is not None
        for k in idx.tolist():
            starts, phases = draw_reset(self.scenario, self._rngs[k], self._noise)
            self._pose[k] = starts
            self._lead[k, 1] = phases
            if self._dist.active:
                self._channels[k] = DisturbanceChannel(
                    self.scenario, self.layout, self._env._robot_row, self._dist
                )
        self._steps[idx] = 0
        self._t[idx] = 0.0
        self._act_noise[idx] = 0.0
        self._act_accel[idx] = 0.0
        self._kernel(idx, False, self._env._robot_row)
        if self._dist.sensing:
            self._sense(idx)

    def _sense(self, idx: np.ndarray) -> None:
        """The sensing disturbances of the worlds ``idx``, per world in Python (see below)."""
        obs = self._out[0]
        for k in idx.tolist():
            self._sensed[k] = self._channels[k].sense(
                self._pose[k], self._wheels[k], obs[k], int(self._steps[k]), self._rngs[k]
            )

    def _new_out(self) -> tuple[np.ndarray, ...]:
        """Fresh output arrays for one call (the caller owns what it is returned: no copies).

        ``(obs, rewards, pose, reference, wheels, excess (2, E, n), terms (4, E, n),
        scal (3, E, n), hits (2, E, n) bool, contact (E,) bool)``: the kernel writes every
        element of the rows it processes.
        """
        e, n, d = self.num_envs, self.n_robots, self.layout.size
        return (
            np.empty((e, n, d), dtype=np.float32),
            np.empty((e, n)),
            np.empty((e, n, 3)),
            np.empty((e, n, 2)),
            np.empty((e, n, 2)),
            np.empty((2, e, n)),
            np.empty((4, e, n)),
            np.empty((3, e, n)),
            np.empty((2, e, n), dtype=bool),
            np.empty(e, dtype=bool),
        )

    def _kernel(self, idx: np.ndarray, do_step: bool, robot_row: np.ndarray) -> None:
        env = self._env
        threads = self.num_threads
        if threads > 1 and idx.shape[0] >= _THREADED_MIN_WORLDS:
            import numba

            numba.set_num_threads(threads)
            kernel, head = vec_step_kernel_threaded, (threads,)
        else:
            kernel, head = vec_step_kernel, ()
        kernel(
            *head,
            idx,
            do_step,
            self._req,
            self._t,
            self._t_bits,
            self._lead,
            self._lead_bits,
            env._look_t,
            self._moving,
            self._motion,
            self._obs_c0,
            self._obs_v0,
            env._obs_r,
            robot_row,
            env._weight_row,
            self.scenario.n_obstacle_obs,
            env._robot_slots,
            self._pose,
            self._wheels,
            *self._out,
        )

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply wheel speeds ``(E, n, 2)`` (v_r, v_l) [m/s] to every world for one step."""
        if not self._reset_done:
            raise RuntimeError("step() called before reset(): call venv.reset(seed=...) first")
        self._req[...] = self._check_actions(actions)
        sc = self.scenario
        dist = self._dist
        act = None
        if dist.actuation:  # the draws per world, the rest batched (elementwise: same bits)
            noise = None
            if dist.actuation_noise > 0:
                pairs = zip(self._channels, self._rngs, strict=True)
                noise = np.stack([c.draw_actuation_noise(r) for c, r in pairs])
            act = actuate_wheels(self._req, self._wheels, noise, sc, dist)
            self._req[...] = act["wheels"]
            self._act_noise[...] = act["noise"]
            self._act_accel[...] = act["accel_excess"]
        self._steps += 1
        np.multiply(self._steps, sc.dt, out=self._t)
        out = self._out = self._new_out()
        self._kernel(self._all, True, self._row)
        if act is not None:  # the controller-level saturation, not the physical clip
            np.copyto(out[5], np.moveaxis(act["excess"], 2, 0))
        if dist.sensing:
            self._sense(self._all)
        obs, rewards, collided = out[0], out[1], out[9]
        if self.collision_mode == "terminate":
            terminated = collided
        else:
            terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = (self._steps >= sc.max_steps) & ~terminated
        done = terminated | truncated
        if not done.any():
            return obs, rewards, terminated, truncated, self._infos()
        ended = np.flatnonzero(done)
        final_info = self._infos()
        final_obs = np.full(self.num_envs, None, dtype=object)
        for k in ended.tolist():
            final_obs[k] = obs[k].copy()
        # the new episodes' rows over a copy of the step's outputs (final_info keeps those)
        self._out = tuple(a.copy() for a in out)
        self._reset_worlds(ended)
        infos = self._infos()
        infos["final_obs"] = final_obs
        infos["_final_obs"] = done.copy()
        infos["final_info"] = final_info
        infos["_final_info"] = done.copy()
        return self._out[0], rewards, terminated, truncated, infos

    def _check_actions(self, actions: Any) -> np.ndarray:
        shape = (self.num_envs, self.n_robots, 2)
        try:
            arr = np.asarray(actions)
        except (ValueError, TypeError) as exc:
            raise ValueError(
                f"actions must be a numeric array of shape {shape} (worlds, robots, (v_r, v_l)) "
                f"[m/s]: {exc}"
            ) from None
        if arr.dtype.kind not in "iuf":
            raise ValueError(
                f"actions must be a real numeric array of shape {shape} (worlds, robots, "
                f"(v_r, v_l)) [m/s], got dtype {arr.dtype}"
            )
        if arr.shape != shape:
            raise ValueError(
                f"actions must have shape {shape} (worlds, robots, (v_r, v_l)), got {arr.shape}"
            )
        arr = arr.astype(np.float64, copy=False)
        finite = np.isfinite(arr)
        if not finite.all():
            k, i, _ = np.argwhere(~finite)[0]
            raise ValueError(
                f"action of robot_{i} in world {k} is not finite: {arr[k, i].tolist()!r}"
            )
        return arr

    def _infos(self) -> dict[str, Any]:
        """The single env's infos as arrays with a leading world axis.

        They are the current output arrays (fresh for each call, never written again by the
        env: the caller owns them) and copies of the state (time, leader phases).
        """
        _, _, pose, ref, wheels, ex, terms, scal, hits, _ = self._out
        infos = {
            "time": self._t.copy(),
            "pose": pose,
            "reference": ref,
            "leader_phase": self._lead[:, 1].copy(),
            "tracking_error": scal[0],
            "robot_distance": scal[1],
            "obstacle_clearance": scal[2],
            "robot_collision": hits[0],
            "obstacle_collision": hits[1],
            "wheels": wheels,
            "saturation": {"wheel_excess": ex[0], "omega_excess": ex[1]},
            "reward_terms": {
                "tracking": terms[0],
                "effort": terms[1],
                "proximity": terms[2],
                "collision": terms[3],
            },
        }
        if self._dist.active:
            self._disturbance_infos(infos)
        return infos

    def _disturbance_infos(self, infos: dict[str, Any]) -> None:
        """The single env's disturbance infos, stacked over the worlds (copies)."""
        n = self.n_robots
        infos["saturation"]["accel_excess"] = self._act_accel.copy()
        rep = {
            "actuation_noise": self._act_noise.copy(),
            "wheel_base": np.stack([np.full(n, c.true_b) for c in self._channels]),
        }
        if self._dist.sensing:
            sn = self._sensed
            infos["observed"] = {
                "pose": np.stack([x["own"] for x in sn]),
                "others_pose": np.stack([x["others"] for x in sn]),
                "others_velocity": np.stack([x["vel"] for x in sn]),
                "others_age": np.stack([x["age"] for x in sn]),
            }
            rep["obs_noise"] = np.stack([x["e_own"] for x in sn])
            rep["others_noise"] = np.stack([x["e_oth"] for x in sn])
            rep["dropped"] = np.stack([x["dropped"] for x in sn])
        infos["disturbances"] = rep

    @property
    def time(self) -> np.ndarray:
        """Time since each world's reset ``(E,)`` [s]."""
        return self._t.copy()

    def decode_observation(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Split observations ``(..., d)`` into their named fields (see the layout)."""
        return self.layout.decode(obs)

    def close(self) -> None:
        """Nothing to release (no renderer); kept for the Gymnasium interface."""

    def __repr__(self) -> str:
        return (
            f"VectorRobotEnv(num_envs={self.num_envs}, scenario={self.scenario.name!r}, "
            f"collision_mode={self.collision_mode!r}, max_cycles={self.scenario.max_steps}, "
            f"num_threads={self.num_threads})"
        )


def vector_env(
    num_envs: int,
    *,
    scenario: str | Scenario | None = None,
    collision_mode: str = "terminate",
    max_cycles: int | None = None,
    num_threads: int = 1,
) -> VectorRobotEnv:
    """Build ``num_envs`` worlds of one scenario stepped together (:class:`VectorRobotEnv`)."""
    return VectorRobotEnv(
        num_envs,
        scenario=scenario,
        collision_mode=collision_mode,
        max_cycles=max_cycles,
        num_threads=num_threads,
    )
