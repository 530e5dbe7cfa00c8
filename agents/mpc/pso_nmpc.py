"""PSO-NMPC: one NMPC problem and one PSO per robot, decentralized (paper, section 2).

Communication model: at every step each robot broadcasts its chosen wheel plan over the horizon
(N pairs of wheel speeds). At the next step robot ``i`` observes every other robot's current pose
(from the env's observations) and predicts robot ``j`` by rolling out ``j``'s last broadcast plan
shifted by one step (the last step held) from that pose. Before the first broadcast, ``j`` is
assumed to keep its observed velocity. Nothing else is exchanged: there is no negotiation, and
each robot's problem treats the others' predictions as fixed.

Coordination (:mod:`agents.mpc.problem`). Default ``"priority"``: classic prioritized planning.
The robot of highest rank tracks its leader and ignores the others in its soft cost (ranks by
default from the situation, ``priority="error"``: the robot that has tracked worse lately, by a
running mean of its squared error that each robot broadcasts with its plan, has right of way, so
the detours are shared instead of piling up on one robot; ``priority=None`` ranks by index), so
its broadcast plan is simply its tracking plan; a robot of lower rank keeps the soft distance
(and the right-hand rule, which picks its side) against the broadcast plans of higher-ranked
robots. With ``priority=None``, at the paper's head-on crossing robot 1 continues at its
leader's speed while robot 0 backs off and steps aside, as the paper reports for PSO-NMPC; the
hard safety distance still binds both. Measured on ``paper`` (one lap, seeds 0-4, as
``scripts/reproduce_paper.py`` reports it): all 10 crossings so, robot 1 at its leader's speed
(smoothed ratio 1.00), robot 0 backing off (ratio -1.5..-1.0), never closer than 0.328 m;
settled RMSE 0.097 m over both robots (0.095 before, under the right-hand rule), of which the
yielding robot 0.109-0.116 m (it makes the whole 0.3 m detour at the crossing; the robot of
right of way 0.082 m); TV(omega) 54 rad/s and mean abs(du) 0.0033 m/s against 83 and 0.0073
under the right-hand rule, where both robots hesitate and deviate. ``"right-hand"`` (both robots
avoid each other and keep right) is still available and passes head-on without deadlock too.

Three rules keep prioritized planning from locking up in dense encounters. A robot that gives
way in a head-on encounter and cannot (pinned between the other robot and an obstacle, or
pushed back along the other's path) takes right of way once it has fallen far behind its
leader (``stuck_error``), although the roles otherwise hold during head-on encounters. A
robot of right of way checks its hard distance to the robots that give way to it at where
they are, not along their broadcast plans (``hold_yielding``): against the plans, the two
stopped and started by turns for seconds without passing. And a robot that gives way to an
oncoming one passes it on the other side when a third robot or an obstacle takes the room on
its own (``MPCWeights.side_room``, :meth:`~agents.mpc.problem.NMPCProblem.room_sides`): in 4-6
robot scenes of the suite it otherwise faced the oncoming robot, which does not step aside,
for seconds.

Stale information (env disturbances ``delay_steps`` / ``drop_prob``): if robot ``i``'s
information on ``j`` is ``a`` steps old, ``i`` predicts ``j`` from the pose it received (the one
of ``a`` steps ago) with the plan ``j`` broadcast ``a`` steps before the usual one, rolled out
over ``a + N`` steps (the last step held) and shifted by ``a``; ``a = 0`` is the rule above. If
that plan is older than the first broadcast (or than :data:`KEEP_PLANS` steps), ``j`` is
assumed to keep the velocity ``i`` received.

The robots' problems are independent given the broadcasts, so all of them are solved in one
batched PSO call (:class:`agents.mpc.swarm.SwarmPSO`).

Defaults: 24 particles x 20 iterations per robot on blocks of 2, 3 and 5 steps, constant inertia
0.5, velocity clamp 0.1 and most of the swarm in a tight cloud (1 % of the box) around the
shifted plan and standstill. They were chosen for the time budget (0.4 ms per env step for both
robots); on fixed NMPC problems they come within 0.2 % of the cost a 100 x 100 swarm reaches, and
in closed loop they track as well as the same controller with 40 particles x 40 iterations.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.mpc import _kernels as K
from agents.mpc.controller import MPCController, check_float, pso_options
from agents.mpc.estimator import POSE_GAIN
from agents.mpc.problem import ARC_FOLLOW, PAPER_WEIGHTS, SIDE_ROOM, MPCWeights
from agents.mpc.swarm import SwarmPSO
from robotenv.scenario import Scenario

__all__ = ["KEEP_PLANS", "PSONMPC", "PaperPSONMPC", "STUCK_ERROR"]

KEEP_PLANS = 64
"""Broadcast plans kept for robots whose information arrives late [steps]."""

STUCK_ERROR = 0.15
"""Running mean squared tracking error [m^2] (about 0.39 m RMS over the last second) beyond
which a robot that gives way in a head-on encounter may take right of way
(:meth:`PSONMPC._head_on_free`). At ``paper``'s crossings the yielding robot reaches at most
0.12 on seeds 0 and 11-20, where the roles hold; on the reported seeds it fired at one crossing
(``docs/robustness.md``). Stuck robots pass it within seconds."""


class PSONMPC(MPCController):
    """Decentralized PSO-NMPC (``agents.make("pso", ...)``).

    Args:
        scenario: preset name, TOML path or Scenario.
        horizon: prediction horizon N [steps].
        move_blocking: ``None`` (every step free), a block length, or block lengths summing to
            ``horizon``.
        n_particles: swarm size per robot.
        iterations: PSO iterations per step.
        weights: cost weights (default :class:`~agents.mpc.problem.MPCWeights`; a
            ``side_room`` of ``None`` becomes :data:`~agents.mpc.problem.SIDE_ROOM`).
        coordination: ``"priority"`` (robots give way to robots of higher rank; the paper's
            crossing), ``"lanes"``, ``"right-hand"`` or ``"symmetric"``; see
            :mod:`agents.mpc.problem`.
        priority: one rank per robot, the higher has right of way; ``None``: the index;
            ``"error"`` (default): from the situation, the robot that has tracked worse so
            far has right of way (:meth:`~agents.mpc.controller.MPCController._situation_ranks`).
        inertia: PSO inertia, a constant or ``(start, end)`` decreasing linearly.
        c1: cognitive coefficient.
        c2: social coefficient.
        velocity_clamp: PSO velocity limit as a fraction of the box width.
        warm_fraction: fraction of the swarm started at and around the shifted plan and
            standstill (the rest uniform over the box).
        warm_spread: std of that cloud as a fraction of the box width.
        backend: ``"fused"`` (compiled loop) or ``"generic"`` (``agents.optim.PSO`` object).
        seed: seed of the controller's random generator.
        pose_gain: under observation noise, each robot's own pose is estimated from its
            odometry and this fraction of the innovation per step
            (:class:`~agents.mpc.estimator.PoseEstimator`); None: the observed pose.
        stuck_error: with ``priority="error"``, the running mean squared error [m^2] beyond
            which a robot giving way may take right of way also in a head-on encounter
            (:meth:`_head_on_free`); ``None``: never.
        hold_yielding: under ``"priority"``, a robot checks its hard distance to the robots
            that give way to it at where they are, not along their plans
            (:meth:`_hold_yielding`).
    """

    name = "pso"
    default_side_room = SIDE_ROOM
    default_arc_follow = ARC_FOLLOW

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        move_blocking: int | Sequence[int] | None = (2, 3, 5),
        n_particles: int = 24,
        iterations: int = 20,
        weights: MPCWeights | None = None,
        coordination: str = "priority",
        priority: Sequence[float] | str | None = "error",
        inertia: float | tuple[float, float] = 0.5,
        c1: float = 1.5,
        c2: float = 1.5,
        velocity_clamp: float = 0.1,
        warm_fraction: float = 0.8,
        warm_spread: float = 0.01,
        backend: str = "fused",
        seed: int | None = None,
        pose_gain: float | None = POSE_GAIN,
        stuck_error: float | None = STUCK_ERROR,
        hold_yielding: bool = True,
    ):
        super().__init__(
            scenario, controlled="each", horizon=horizon, move_blocking=move_blocking,
            weights=weights, n_particles=n_particles, iterations=iterations, seed=seed,
            pose_gain=pose_gain,
            coordination=coordination, priority=priority,
        )
        opts = pso_options(
            n_particles=self.n_particles, iterations=self.iterations, inertia=inertia, c1=c1,
            c2=c2, velocity_clamp=velocity_clamp, warm_fraction=warm_fraction,
            warm_spread=warm_spread,
        )
        self.stuck_error = (None if stuck_error is None
                            else check_float("stuck_error", stuck_error, 0.0))
        if not isinstance(hold_yielding, bool):
            raise ValueError(f"hold_yielding must be a bool, got {hold_yielding!r}")
        self.hold_yielding = hold_yielding
        self.solver = SwarmPSO(self.problem, opts, backend=backend)
        self._objw = np.ones((self.scenario.n_robots, 1))

    def reset(self, seed: int | None = None) -> None:
        """Forget the plans and broadcasts and reseed."""
        super().reset(seed)
        self._sent: list[np.ndarray] = []  # plans broadcast at past steps, the last one last

    def _solve(self, prev: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        prob = self.problem
        if self._plan is not None:
            self._sent.append(self._plan)
            del self._sent[:-KEEP_PLANS]
        if self.world.others is None:
            # the broadcasts: every robot's shifted plan rolled out from its observed pose
            prob.fixed = prob.predict(prev)[..., :2]
        else:
            prob.fixed = self._stale_predictions()
        # the passing sides from what each robot knows: its predictions of the others one step
        # ahead (its own shifted plan on the diagonal), not their true current poses
        prob.set_sides(prob.fixed[:, :, 0])
        if self.hold_yielding and self.coordination == "priority":
            prob.fixed = self._hold_yielding(prob.fixed)
        seeds = np.stack([prob.to_blocks(prev[:, None]), np.zeros((prob.n_batch, prob.n_dims))], 1)

        sol = self.solver.solve(seeds, self._objw, self._rng)
        plans = prob.expand(sol.X)[:, 0]
        rec = {
            "objectives": sol.F[:, 0].copy(),
            "iterations": sol.iterations * prob.n_batch,
            "evaluations": sol.evaluations,
            "extra": {"violation": sol.G[:, 0].copy()},
        }
        if np.any(sol.G > 0):
            rec["status"] = "infeasible"
        return plans, rec

    def _hold_yielding(self, fixed: np.ndarray) -> np.ndarray:
        """``fixed`` with every robot that gives way held, in the rows of robots it gives way to.

        Sub-problem ``i`` sees robot ``j`` of lower rank where ``i`` predicts it one step
        ahead, held there over the horizon, instead of along ``j``'s broadcast plan. Robot
        ``i`` has no soft term against ``j`` (``j`` gives way), so this changes only its hard
        distance: with the plan, a yielding robot that had planned to move on (against ``i``'s
        previous, hesitant plan) made ``i`` hesitate in turn, and the two stopped and started
        by turns for seconds without passing. ``j``'s own hard distance against ``i``'s
        broadcast still holds.
        """
        fx = np.array(fixed)  # (B = n, n, N, 2): sub-problem i controls robot i
        r = np.asarray(self.priority)
        ii, jj = np.nonzero(r[None, :] < r[:, None])  # j gives way to i
        fx[ii, jj] = fx[ii, jj, :1]
        return fx

    def _head_on_free(self, world, gap: np.ndarray) -> np.ndarray:
        """``[a, b]``: ``b`` is stuck, its running mean squared error > stuck_error (any ``a``).

        The head-on rule of :meth:`~agents.mpc.controller.MPCController._situation_ranks`
        keeps the roles while two robots meet head-on, so that a swap does not make both back
        off. A robot that gives way and cannot (pinned between the other robot and an
        obstacle, or pushed back along the other's path) falls behind its leader for as long
        as the encounter lasts; once its running mean squared error passes ``stuck_error`` it
        may take right of way in the encounter too, by the usual margin over the other's.
        """
        n = self.scenario.n_robots
        if self.stuck_error is None:
            return np.zeros((n, n), dtype=bool)
        return np.broadcast_to((self._ema > self.stuck_error)[None, :], (n, n))

    def _stale_predictions(self) -> np.ndarray:
        """``(n, n, N, 2)``: robot ``i``'s prediction of robot ``j`` from what it received."""
        w, prob = self.world, self.problem
        n, N = self.scenario.n_robots, prob.horizon
        b, dt = self.scenario.robot.wheel_base, self.scenario.dt
        age = w.others_age
        amax = int(age.max())
        plans = np.empty((n, n, N + amax, 2))
        for i in range(n):
            for j in range(n):
                a = int(age[i, j])
                if a < len(self._sent):
                    plan = prob.shift(self._sent[-1 - a][j])
                else:  # nothing broadcast that early: the velocity received, held
                    v, om = w.others_velocity[i, j]
                    plan = np.tile([v + 0.5 * b * om, v - 0.5 * b * om], (N, 1))
                plans[i, j, :N] = plan
                plans[i, j, N:] = plan[-1]
        poses = K.rollout(np.ascontiguousarray(w.others.reshape(n * n, 3)),
                          plans.reshape(n * n, N + amax, 2), b, dt).reshape(n, n, N + amax, 3)
        rows = age[..., None] + np.arange(N)  # drop the first a predicted steps
        return np.take_along_axis(poses[..., :2], rows[..., None], axis=2)

class PaperPSONMPC(PSONMPC):
    """PSO-NMPC as the paper states it (``agents.make("pso:paper", ...)``).

    The same arguments as :class:`PSONMPC` with the paper's defaults (``docs/variants.md``):
    the cost :data:`~agents.mpc.problem.PAPER_WEIGHTS` (position tracking and effort), the
    full control sequence (no move blocking), symmetric avoidance and the update rule of the
    paper's eq. (8) with the global best as leader: constant inertia, ``c1 = c2 = 1``, no
    velocity clamp (1 = the box width), velocities reflected at the bounds. ``weights=None``
    means :data:`~agents.mpc.problem.PAPER_WEIGHTS`; every option passed explicitly replaces
    the paper's value.
    """

    name = "pso:paper"
    variant = "paper"
    default_side_room = 0.0
    default_arc_follow = 0.0

    def __init__(
        self,
        scenario: str | Scenario | None = None,
        *,
        horizon: int = 10,
        move_blocking: int | Sequence[int] | None = None,
        n_particles: int = 24,
        iterations: int = 20,
        weights: MPCWeights | None = None,
        coordination: str = "symmetric",
        priority: Sequence[float] | None = None,
        inertia: float | tuple[float, float] = 0.4,
        c1: float = 1.0,
        c2: float = 1.0,
        velocity_clamp: float = 1.0,
        warm_fraction: float = 0.8,
        warm_spread: float = 0.01,
        backend: str = "fused",
        seed: int | None = None,
        pose_gain: float | None = None,
    ):
        super().__init__(
            scenario, horizon=horizon, move_blocking=move_blocking, n_particles=n_particles,
            iterations=iterations, weights=PAPER_WEIGHTS if weights is None else weights,
            coordination=coordination, priority=priority, inertia=inertia, c1=c1, c2=c2,
            velocity_clamp=velocity_clamp, warm_fraction=warm_fraction,
            warm_spread=warm_spread, backend=backend, seed=seed,
            pose_gain=pose_gain,
        )
