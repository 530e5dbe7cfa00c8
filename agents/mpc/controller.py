"""What the three NMPC controllers share: option checks, warm starts, safe actions, records.

The controllers themselves (:mod:`pso_nmpc`, :mod:`ws_mompc`, :mod:`mopso_nmpc`) only say which
problem they build and which optimizer solves it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.base import Controller, StepResult, read_world
from agents.mpc import _kernels as K
from agents.mpc.estimator import PoseEstimator, check_pose_gain
from agents.mpc.problem import MPCWeights, NMPCProblem, resolve_defaults
from agents.optim.pso import PSOOptions
from robotenv.leaders import reference
from robotenv.scenario import Scenario

RANK_TAU = 1.0
"""Time constant of the tracking-error average behind ``priority="error"`` [s]."""
RANK_HYSTERESIS = 0.25
"""Relative margin by which the averages must contradict the order before it changes."""

__all__ = [
    "MPCController", "check_choice", "check_float", "check_int", "pso_options", "safe_actions",
]


def check_int(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    """Return ``value`` if it is an int in ``[lo, hi]``, else raise naming the option."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an int, got {value!r}")
    if value < lo or (hi is not None and value > hi):
        rng = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValueError(f"{name} must be in {rng}, got {value!r}")
    return int(value)


def check_choice(name: str, value: Any, allowed: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise naming the option."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {tuple(allowed)}, got {value!r}")
    return value


def check_float(
    name: str, value: Any, lo: float, hi: float = math.inf, *, open_lo: bool = False
) -> float:
    """Return ``value`` as float if it is finite and in the range, else raise naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    bad = not math.isfinite(v) or v > hi or (v <= lo if open_lo else v < lo)
    if bad:
        left = "(" if open_lo else "["
        raise ValueError(f"{name} must be in {left}{lo}, {hi}], got {value!r}")
    return v


def _check_inertia(inertia: Any) -> float | tuple[float, float]:
    if isinstance(inertia, (tuple, list)):
        if len(inertia) != 2:
            raise ValueError(f"inertia must be a number or a (start, end) pair, got {inertia!r}")
        return (
            check_float("inertia[0]", inertia[0], 0.0, 2.0),
            check_float("inertia[1]", inertia[1], 0.0, 2.0),
        )
    return check_float("inertia", inertia, 0.0, 2.0)


def pso_options(
    *, n_particles: int, iterations: int, inertia: Any, c1: Any, c2: Any, velocity_clamp: Any,
    warm_fraction: Any, warm_spread: Any,
) -> PSOOptions:
    """The :class:`agents.optim.PSOOptions` of a PSO-based controller, checked by option name."""
    return PSOOptions(
        n_particles=n_particles,
        max_iter=iterations,
        w=_check_inertia(inertia),
        c1=check_float("c1", c1, 0.0, 10.0),
        c2=check_float("c2", c2, 0.0, 10.0),
        v_max=check_float("velocity_clamp", velocity_clamp, 0.0, 1.0, open_lo=True),
        bound_velocity="reflect",
        warm_fraction=check_float("warm_fraction", warm_fraction, 0.0, 1.0),
        warm_spread=check_float("warm_spread", warm_spread, 0.0, 10.0, open_lo=True),
    )


def safe_actions(wheels: np.ndarray, wheel_base: float, vmax: float, omax: float) -> np.ndarray:
    """Float32 wheel speeds that satisfy both limits exactly after the env's float64 cast.

    Float32 rounding could lift ``|v_r - v_l| / b`` a hair above ``omax``; such a pair is pulled
    towards its mean until the float64 check holds. Anything non-finite becomes standstill.
    """
    out = np.empty(np.shape(wheels), dtype=np.float32)
    K.safe_actions(np.ascontiguousarray(wheels, dtype=np.float64), wheel_base, vmax, omax, out)
    return out


class MPCController(Controller):
    """Base of the NMPC controllers: the receding-horizon loop around one optimizer call.

    ``controlled="each"`` builds one sub-problem per robot (decentralized), ``"all"`` one
    sub-problem over all robots (centralized); ``coordination`` and ``priority`` say which
    robots give way to which (:class:`~agents.mpc.problem.NMPCProblem`). Subclasses implement
    :meth:`_solve`, which returns the chosen plans ``(n, N, 2)`` and the record fields.
    """

    name = "mpc"
    variant = "default"
    """``"default"`` (the improved controller) or ``"paper"`` (the paper's formulation)."""
    default_side_room = 0.0
    """``MPCWeights.side_room`` [m] of this controller when the weights leave it ``None``."""
    default_head_on_lanes = 0.0
    """``MPCWeights.head_on_lanes`` of this controller when the weights leave it ``None``."""
    default_arc_follow = 0.0
    """``MPCWeights.arc_follow`` [s] of this controller when the weights leave it ``None``."""

    def __init__(
        self,
        scenario: str | Scenario | None,
        *,
        controlled: str,
        horizon: int,
        move_blocking: int | Sequence[int] | None,
        weights: MPCWeights | None,
        n_particles: int,
        iterations: int,
        seed: int | None,
        coordination: str = "right-hand",
        priority: Sequence[float] | str | None = None,
        pose_gain: float | None = None,
    ):
        super().__init__(scenario)
        self.pose_gain = check_pose_gain(pose_gain)
        rb = self.scenario.robot
        self._estimator = (None if self.pose_gain is None else PoseEstimator(
            gain=self.pose_gain, wheel_base=rb.wheel_base, dt=self.scenario.dt))
        self.situation = isinstance(priority, str) and priority == "error"
        if self.situation:
            priority = None  # ranks from the tracking errors, set every step (_situation_ranks)
        self.horizon = check_int("horizon", horizon, 1, 100)
        self.n_particles = check_int("n_particles", n_particles, 2, 10_000)
        self.iterations = check_int("iterations", iterations, 0, 10_000)
        if seed is not None:
            check_int("seed", seed, 0)
        weights = resolve_defaults(weights, side_room=self.default_side_room,
                                   head_on_lanes=self.default_head_on_lanes,
                                   arc_follow=self.default_arc_follow)
        n = self.scenario.n_robots
        groups = [(i,) for i in range(n)] if controlled == "each" else [tuple(range(n))]
        try:
            self.problem = NMPCProblem(
                self.scenario, groups, horizon=self.horizon, move_blocking=move_blocking,
                weights=weights, coordination=coordination, priority=priority,
            )
        except ValueError as exc:
            raise ValueError(f"{type(self).__name__}: {exc}") from None
        self.weights = self.problem.weights
        self.coordination = self.problem.coordination
        self.priority = self.problem.priority
        self.seed = seed
        rb = self.scenario.robot
        self._limits = (rb.wheel_base, rb.max_wheel_speed, rb.max_angular_rate)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Forget the plans and reseed (``seed=None`` keeps the constructor's seed)."""
        super().reset(seed)
        s = self.seed if seed is None else check_int("seed", seed, 0)
        self._rng = np.random.default_rng(s)
        self._plan: np.ndarray | None = None
        self.problem.forget()
        self._cmd: np.ndarray | None = None  # the wheels commanded at the last step
        if self._estimator is not None:
            self._estimator.reset()
        self._check: NMPCProblem | None = None
        n = self.scenario.n_robots
        self._ema = np.zeros(n)  # running mean of each robot's squared tracking error [m^2]
        if self.situation:
            self._set_ranks(np.arange(n, dtype=np.float64))

    def act(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]] | None = None
    ) -> dict[str, np.ndarray]:
        """Solve the NMPC problem(s) for the current step and return every robot's wheels."""
        t0 = time.perf_counter()
        world = read_world(observations, infos, self.scenario, self.layout)
        if self._estimator is not None and world.others is not None:
            # observed values (disturbances on): the own pose is estimated (estimator.py)
            world = self._estimator.apply(world)
        self.world = world  # for _solve: what each robot knows of the others
        prob = self.problem
        # the rate term compares with the wheels this controller commanded last step, not the
        # ones the env reports as applied: under actuation noise those carry the noise, and a
        # rate penalty against them makes the commands follow the noise (a random walk)
        prob.update(world, u_prev=self._cmd)
        if self.situation:
            self._situation_ranks(world)
        prev = prob.hold() if self._plan is None else prob.shift(self._plan)
        plans, rec = self._solve(prev)
        status = rec.pop("status", "ok")
        if status != "ok" or not np.all(np.isfinite(plans)):
            plans, replaced = self._safest(plans, prev)
            if replaced:
                status = "fallback"
        self._plan = plans
        actions = safe_actions(plans[:, 0], *self._limits)
        self._cmd = actions.astype(np.float64)
        plans = plans.copy()
        plans[:, 0] = actions
        self.last_result = StepResult(
            actions=actions.astype(np.float64),
            solve_time=time.perf_counter() - t0,
            plan=plans,
            predicted=prob.predict(plans),
            status=status,
            **rec,
        )
        return self._actions_dict(actions)

    def _set_ranks(self, ranks: np.ndarray) -> None:
        self.problem.set_priority(ranks)
        self.priority = self.problem.priority
        if self._check is not None:
            self._check.set_priority(ranks)

    def _situation_ranks(self, world) -> None:
        """``priority="error"``: the robot that has tracked worse gets right of way.

        Each robot's squared error to its leader is averaged with a time constant of
        :data:`RANK_TAU` seconds (the robots broadcast it with their plans); the ranks follow
        that average, so a robot that gave way and fell behind is given way to in turn (within
        about a second, also in the middle of an encounter) and the deviations are shared
        instead of piling up on the lowest index. The order changes only when it contradicts the
        averages by more than
        :data:`RANK_HYSTERESIS` (relative), by swaps of robots adjacent in rank, and not for a
        pair in a head-on encounter (closer than the right-hand range, leaders coming towards
        each other): a swap there made both robots back off at ``paper``'s first crossing.
        Robots that follow each other or run side by side may swap, so that two leaders closer
        than the safety distance for a long time share the deviation by turns; the other
        pairs swap even while one pair is head-on (dense 5-6 robot encounters). A head-on
        pair swaps only where :meth:`_head_on_free` says so (never here; PSO-NMPC: a yielding
        robot that is stuck; MOPSO-NMPC: one that is pinned and behind).
        """
        prob = self.problem
        lp = prob._leaders
        lp.phase = np.asarray(world.phases, dtype=np.float64)
        lead, _, _ = reference(lp, np.array([[world.time]]))
        e2 = np.sum((world.pose[:, :2] - lead[0]) ** 2, axis=1)
        # at most a full step towards e2: with dt > RANK_TAU the average overshot, turned
        # negative, diverged (dt = 3 s: 1e16), and the swap loop below could cycle for ever
        self._ema += min(self.scenario.dt / RANK_TAU, 1.0) * (e2 - self._ema)
        r = np.asarray(self.priority)
        ema = self._ema
        wrong = (r[:, None] > r[None, :]) & (ema[None, :] > (1 + RANK_HYSTERESIS) * ema[:, None]
                                             + 1e-4)
        if wrong.any():
            # adjacent swaps in rank order (bubble sort): each swap changes the order of that
            # one pair only, so a pair in a head-on encounter (closer than the right-hand
            # range, leaders coming towards each other) keeps its order without freezing the
            # swaps of every other pair
            gap = np.linalg.norm(world.pose[:, None, :2] - world.pose[None, :, :2], axis=-1)
            head = prob.lead_dir  # the leaders' directions, not the detoured ones
            w = self.weights
            near = (gap <= max(w.right_hand_range, w.yield_range)) & (-(head @ head.T) > 0)
            pinned = self._head_on_free(world, gap)  # [a, b]: b may swap with a
            seq = list(np.argsort(-r, kind="stable"))  # highest rank (right of way) first
            changed, passes = True, 0
            while changed and passes < len(seq) ** 2:  # a cap: never a hang on odd numbers
                changed, passes = False, passes + 1
                for k in range(len(seq) - 1):
                    a, b = seq[k], seq[k + 1]
                    if (ema[b] > (1 + RANK_HYSTERESIS) * ema[a] + 1e-4
                            and (not near[a, b] or pinned[a, b])):
                        seq[k], seq[k + 1] = b, a
                        changed = True
            if seq != list(np.argsort(-r, kind="stable")):
                ranks = np.empty(len(ema))
                ranks[np.array(seq)] = np.arange(len(ema) - 1, -1, -1, dtype=np.float64)
                self._set_ranks(ranks)

    def _head_on_free(self, world, gap: np.ndarray) -> np.ndarray:
        """``(n, n)`` bool: ``[a, b]`` if ``b`` may take right of way from ``a`` when head-on.

        ``gap``: the robots' ``(n, n)`` distances. None here.
        """
        n = self.scenario.n_robots
        return np.zeros((n, n), dtype=bool)

    def _safest(self, plans: np.ndarray, prev: np.ndarray) -> tuple[np.ndarray, bool]:
        """Safe fallback when the solve found nothing feasible (or returned non-finite plans).

        Among the solver's plans, the shifted previous plans, those at half speed (braking
        along the previous plan) and standstill, each sub-problem keeps the candidate with the
        least hard violation over the horizon; ties keep the solver's plan. Returns the plans
        and whether any were replaced.
        """
        prob = self.problem
        good = np.isfinite(plans).all(axis=(1, 2))
        cands = np.stack([np.where(np.isfinite(plans), plans, 0.0), prev, 0.5 * prev,
                          np.zeros_like(prev)])  # (4, n, N, 2)
        if self._check is None:  # the same groups, one block per step: plans as they are
            groups = [tuple(c) for c in prob.ctrl.tolist()]
            self._check = NMPCProblem(self.scenario, groups, horizon=self.horizon,
                                      weights=self.weights, coordination=self.coordination,
                                      priority=self.priority)
        chk = self._check
        chk.x0, chk.ref, chk.u_prev, chk.fixed = prob.x0, prob.ref, prob.u_prev, prob.fixed
        chk.obst = prob.obst
        chk.pair = prob.pair  # the same ranks (set_priority) and the sides of this step
        X = cands[:, prob.ctrl].transpose(1, 0, 2, 3, 4).reshape(prob.n_batch, 4, -1)
        _, G = chk.evaluate(X)
        viol = G.sum(axis=2)  # (B, 4)
        viol[:, 0] = np.where(good[prob.ctrl].all(axis=1), viol[:, 0], np.inf)
        pick = np.argmin(viol, axis=1)
        out = plans.copy()
        for b, k in enumerate(pick):
            out[prob.ctrl[b]] = cands[k, prob.ctrl[b]]
        return out, bool(np.any(pick > 0))

    def _solve(self, prev: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        raise NotImplementedError
