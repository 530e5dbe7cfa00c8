"""The NMPC problem of the paper (eqs. (5) and (7)) as a batched, compiled objective.

One :class:`NMPCProblem` holds ``B`` independent sub-problems that share the world: sub-problem
``b`` chooses the wheel speeds of the robots ``controlled[b]`` over the horizon, while the other
robots follow fixed predictions. The decentralized PSO-NMPC uses one sub-problem per robot
(``controlled = ((0,), (1,), ...)``); the centralized WS-MOMPC and MOPSO-NMPC use one sub-problem
that controls all robots (``controlled = ((0, 1, ...),)``).

Decision vector of a sub-problem (length ``n_dims``): for each controlled robot, for each block
of the horizon, the wheel speeds ``(v_r, v_l)`` held over that block (move blocking; with blocks
of one step each, ``move_blocking=None``, this is the paper's full sequence
``u(k), ..., u(k + N - 1)``). The controllers default to blocks of 2, 3 and 5 steps: 6 numbers
per robot instead of 20, on which a small swarm converges in a fraction of the evaluations.

Cost of robot ``i`` (one objective per controlled robot), with ``p_k`` its predicted position
after step ``k``, ``r_k`` its own leader's reference at ``t + k dt`` and ``u_k`` its wheels:

    J_i = sum_{k=1}^{N-1} q |p_k - r_k|^2 + q_N |p_N - r_N|^2            tracking, terminal F
        + w_head g(e_0) sum_{k=1}^{N} (1 - cos(theta_k - psi_k))           heading
        + sum_{k=0}^{N-1} r |u_k|^2 + r_d |u_k - u_{k-1}|^2                 effort, rate
        + w_obs  sum_k sum_m max(0, R_m + m_obs - |p_k - o_m,k|)^2        obstacle intrusion
        + w_prox sum_k sum_j max(0, d_soft,k - |p_k - p^j_k|)^2           robot proximity
        + w_side sum_k sum_j rhr(p_k, psi_k, p^j_k, psi^j_k)              right-hand rule

with ``psi_k`` the leader's direction of motion, ``o_m,k`` obstacle ``m``'s centre at
``t + k dt`` (moving obstacles follow the scenario's known motion, see
:meth:`NMPCProblem.obstacles_at`), ``R_m`` the contact radius (obstacle radius + robot
radius), ``u_{-1}`` the wheels applied in the last env step and ``p^j_k`` robot ``j``'s
prediction (the candidate's own if ``j`` is controlled by the same sub-problem, else the fixed
prediction) and ``d_soft,k = d_safe + m_prox`` (less up to ``m_prox`` where the two references
are closer than that, ``MPCWeights.pair_shrink``). The hard limits -- obstacle contact radius
plus the scenario's ``obstacle_margin`` and the robots' ``safety_distance`` -- are returned
separately as violations ``G`` [m summed over the horizon], for feasibility-first optimizers;
single-objective solvers add ``hard * G``.

The heading term is not in the paper's position-only cost: without it the heading is free
wherever the position error is small, and on the slow ``paper`` scenario the optimizer let the
robots spin idly in place (2.5x rougher wheel speeds). A fixed weight on the misalignment with
the leader's direction, though, fights every lateral correction (the robot must turn to move
sideways), which at the leader speeds of ``paper`` made the return from 0.1 m to 0.01 m after a
detour take 10-19 s. So the target ``psi_k`` is the leader's direction turned towards the path
by ``atan(lat_k / L)`` (line of sight, ``lat_k`` the reference's lateral offset from the
predicted position, ``L = heading_lookahead``), and the weight fades with the current tracking
error ``e_0``: ``g(e_0) = 1 / (1 + (e_0 / heading_gate)^2)``. On the reference the term holds
the heading as before; off it the robot is free to turn back. Measured on ``paper`` in
``docs/variants.md``.

Right-hand rule (the symmetry breaker at the head-on crossing). Two robots that meet head-on
on the same path under symmetric costs stop facing each other at the soft distance and wait:
every sideways move is as costly as its mirror image, and the passing manoeuvre is far from the
warm start. ``rhr`` asks an oncoming robot ahead to be on the left with the soft distance as
lateral clearance, like road traffic keeping right. In the frame of robot ``i``'s reference
direction ``psi_i`` (not its heading, which it could turn to dodge the term), with ``lon``,
``lat`` the position of ``j`` ahead and to the left, ``d`` their distance and
``onc = -cos(psi_i - psi_j)`` how much ``j``'s leader comes the other way:

    rhr = (1 - d / range) * onc * (lon / d) * ((d_prox - lat) / d_prox)^2
          for onc > 0, lon > 0, lat < d_prox and d < range, else 0.

Its slope at ``lat = 0`` makes both robots shift to their own right as soon as the encounter
enters the horizon, so they pass left side to left side in parallel lanes; robots that follow
or cross at right angles are not affected (``onc <= 0``), and the term vanishes once the other
robot is beside or behind. Every controller uses the same rule, so it also serves the
decentralized PSO-NMPC, which has no negotiation between robots. Keeping right is the
convention for robots that meet (nearly) head-on; robots that already pass each other right
side to right side keep that side instead (the mirrored rule, ``lat -> -lat``;
:meth:`NMPCProblem.sides`): a fixed keep-right rule made them cross through each other's path.

Coordination (``coordination=``, who gives way to whom at an encounter):

* ``"right-hand"``: symmetric; every robot keeps the soft distance (proximity term) to every
  other and follows the right-hand rule, so at the head-on crossing both robots shift right and
  both deviate (what the paper reports for WS-MOMPC).
* ``"lanes"``: symmetric like ``"right-hand"``, but the side is chosen in the reference, not by
  a penalty: while a leader comes the other way and the two leaders are near, each robot's
  reference moves half a lane (``(safety_distance + proximity_buffer) / 2``) to the right of its
  direction of motion (to the left if the leaders pass right side to right side;
  ``NMPCProblem._lane_offsets``) and the right-hand term is off. The shift
  depends on the leaders only, so it puts no barrier in the robots' way (the right-hand penalty
  grows as the robots approach, and in the centralized WS-MOMPC both robots waited at the edge of
  its range on ``paper``). Default of WS-MOMPC.
* ``"symmetric"``: the paper's plain avoidance: every robot keeps the soft distance to every
  other (proximity term) and nothing else; no side rule, no lanes, no priority. Two robots that
  meet head-on may stop facing each other (see the right-hand rule above). The ``paper``
  variant of every controller (``docs/variants.md``).
* ``"priority"``: prioritized avoidance. Each robot has a rank (``priority=``, default its
  index: the higher index has right of way, the paper's "the second robot continues its
  tracking while the first avoids it by decreasing its velocity"). Robot ``i``'s proximity and
  right-hand terms count only robots of higher (or equal) rank; the robot of highest rank tracks
  its leader and ignores the others in its soft cost. In the decentralized PSO-NMPC this is
  classic prioritized planning (the yielding robot plans against the other's broadcast plan);
  in the centralized MOPSO-NMPC it is applied per objective. The hard safety distance ``G``
  still counts every pair for every robot: it never binds while the yielding robot keeps its
  soft distance, and it makes the robot of right of way swerve if the other one cannot get out
  of its way. The yielding robot does the whole avoidance (about 0.3 m off its path instead of
  twice 0.15 m), so its tracking error at the crossing is larger than under the right-hand
  rule.

The yielding robot's right-hand rule acts below ``MPCWeights.yield_range`` (0.6 m) instead of
``right_hand_range`` (1 m). The long range serves the symmetric rule, where both robots have
to start shifting early; a robot that gives way to one that does not shift only has to pick its
side and clear the other's path, and over 1 m the fading term made it back away for about 3 s
before the encounter. Measured on ``paper`` (seeds 0-1, prioritized PSO-NMPC / MOPSO-NMPC with
mutation rate 0.5): the yielding robot's settled RMSE 0.109 / 0.106-0.113 m at 0.6 m against
0.117-0.122 / 0.119-0.121 m at 1 m, TV(omega) 54 / 55 against 56 / 68 rad/s (0.45 m: PSO about
the same, MOPSO's yielding robot 0.135 m). (Under the symmetric rule a
0.6 m range deadlocks WS-MOMPC for 11-12 s at the crossing, so ``right_hand_range`` stays 1 m.)

``avoidance`` gives the weights of robot ``i``'s soft pair terms against ``j``; the kernels read
them with the right-hand ranges as ``NMPCProblem.pair``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.base import WorldView
from agents.mpc import _kernels as K
from robotenv.leaders import LeaderParams, reference
from robotenv.obstacles import ObstacleMotion
from robotenv.scenario import Scenario

__all__ = ["ARC_FOLLOW", "COORDINATIONS", "HEAD_ON_LANES", "PAPER_WEIGHTS", "SIDE_ROOM",
           "MPCWeights", "NMPCProblem", "avoidance", "check_coordination", "make_blocks",
           "resolve_defaults", "resolve_side_room"]

LANE_FADE_BEHIND = 0.5
"""Fraction of the lane's ramp range kept once the other leader is behind (the lane ends sooner
after the robots have passed each other)."""

_TABLE = 256
"""Steps of reference kept in the table of :meth:`NMPCProblem._reference`."""

ARC_TIE = 0.1
"""Relative difference below which the two arcs round a zone count as equally near the
leader's passage (:meth:`NMPCProblem._passages`)."""

PASSAGE_WINDOW = 600
"""Steps of the leader's path before and after the current time in which
:meth:`NMPCProblem._passages` looks for where it enters and leaves an obstacle's zone (60 s at
dt = 0.1 s: a leader at 0.01 m/s crosses a zone of 0.5 m in 50 s)."""

SIDE_TIE = 0.05
"""Miss distance [m] within which two robots pass each other on the conventional side (keep
right); beyond it on the side they already pass on (:meth:`NMPCProblem.sides`)."""

_CONTROLLER_DEFAULTS = ("side_room", "head_on_lanes", "arc_follow")
"""The :class:`MPCWeights` fields whose ``None`` means the controller's own value."""

LANE_LOOKAHEAD = 128
"""Steps beyond the reference table over which an encounter's passing side is looked up, so
that an encounter cut by the table's end gets the side of its closest approach."""


@dataclass(frozen=True)
class MPCWeights:
    """Weights of the NMPC cost (see the module docstring for the formula)."""

    tracking: float = 1.0
    """q: squared tracking error at steps 1..N-1 [1/m^2]."""
    terminal: float = 5.0
    """q_N: squared tracking error at the last step, the terminal weight F [1/m^2]."""
    effort: float = 0.002
    """r: squared wheel speeds [s^2/m^2]."""
    rate: float = 0.5
    """r_d: squared change of the wheel speeds between steps [s^2/m^2]."""
    obstacle: float = 400.0
    """w_obs: squared intrusion into the obstacle zone [1/m^2]."""
    obstacle_buffer: float = 0.03
    """Extra clearance beyond the scenario's obstacle margin where w_obs starts [m]."""
    proximity: float = 400.0
    """w_prox: squared intrusion into the robot zone [1/m^2]."""
    proximity_buffer: float = 0.05
    """Extra distance beyond the scenario's safety distance where w_prox starts [m]."""
    heading: float = 0.02
    """w_head: misalignment ``1 - cos(theta_k - psi_k)`` with the target heading psi_k."""
    heading_lookahead: float = 0.03
    """Look-ahead L of the line-of-sight target heading [m]: ``psi_k`` is the leader's direction
    turned towards its path by ``atan(lat_k / L)`` (``lat_k`` the robot's lateral offset from
    the reference); 0 uses the leader's direction itself."""
    heading_gate: float = 0.01
    """e_g: the heading weight is ``w_head / (1 + (e / e_g)^2)`` with ``e`` the robot's current
    tracking error [m], so it holds the heading near the reference and leaves the robot free to
    turn towards it when it is off; 0 keeps the full weight everywhere."""
    right_hand: float = 1.0
    """w_side: weight of the right-hand rule (0 disables it)."""
    right_hand_range: float = 1.0
    """Distance below which the right-hand rule acts between robots that avoid each other [m]."""
    yield_range: float = 0.6
    """Distance below which the right-hand rule acts for a robot that gives way to one of higher
    priority (``coordination="priority"``) [m]."""
    side_room: float | None = None
    """Lateral step [m] a robot that gives way to an oncoming robot checks for room on its
    passing side (:meth:`NMPCProblem.room_sides`): if a third robot's or an obstacle's soft
    zone takes that spot and the other side is free, it passes on the other side for the
    rest of the encounter; 0 keeps the side of :meth:`NMPCProblem.sides`. Acts under
    ``coordination="priority"`` only. ``None``: the controller's default
    (:func:`resolve_side_room`: :data:`SIDE_ROOM` for PSO-NMPC and its IPOPT twin, 0 for
    MOPSO-NMPC and WS-MOMPC), so weights passed to one controller do not turn it on for
    another."""
    hard: float = 2000.0
    """Penalty per metre of hard violation (G) in single-objective solvers [1/m]."""
    detour: float = 1.0
    """Fraction in [0, 1] of the way by which reference points inside an obstacle's soft zone
    are moved onto its edge, around the obstacle (:meth:`NMPCProblem.detour`); 0 tracks the
    leader itself."""
    obstacle_hug: float = 0.075
    """Range [m] over which a robot's soft obstacle zone narrows as its leader comes out of
    the obstacle's hard zone (:meth:`NMPCProblem.hug`): full ``obstacle_buffer`` while the
    leader is deeper than this inside it, ``hug_buffer`` once the leader is at its edge; 0
    keeps the full buffer always."""
    hug_buffer: float = 0.005
    """The narrowest soft zone beyond the scenario's obstacle margin [m] (see
    ``obstacle_hug``); at most ``obstacle_buffer``."""
    detour_release: float = 0.5
    """Past the obstacle's centre (along the leader's direction) the detour fades out, to 0 at
    ``detour_release * R`` beyond it (smoothstep; ``R`` the soft zone's radius), as far as the
    robot itself has come past the centre too, so the robot goes round to the point of the zone
    nearest its leader, where the leader will leave it, instead of trailing the moved
    reference; 0 keeps the detour over the whole zone."""

    arc_follow: float | None = None
    """Time scale [s] over which an arc round an obstacle's zone (:meth:`NMPCProblem._passages`)
    follows the leader's angle round the centre, i.e. the point of the edge nearest the leader,
    instead of moving round at an even pace, on the passages that ``arc_follow_lobe`` and
    ``arc_follow_min_s`` let through; near the centre, where that angle swings, the arc keeps
    the even pace. 0 keeps the even pace everywhere. ``None``: the controller's default
    (:func:`resolve_defaults`: :data:`ARC_FOLLOW` for PSO-NMPC, WS-MOMPC and their IPOPT
    twins, 0 for MOPSO-NMPC, the paper variants and a bare :class:`NMPCProblem`)."""
    arc_follow_lobe: float = 0.5
    """Gate of ``arc_follow``: only a passage whose evenly paced arc is shorter than
    ``arc_follow_lobe`` times the leader's path through the zone (relative to the centre)
    follows the leader's angle: a slow lobe that enters the zone, goes round inside it and
    leaves near where it came in, on whose short arc the even pace hardly moves while the
    robot waits at the edge; the others keep the even pace. 0 follows on every passage."""
    arc_follow_min_s: float = 5.0
    """Gate of ``arc_follow`` [s]: a passage of the leader through the zone shorter than this
    keeps the even pace (too short to hold a robot for a standstill); 0 gates none."""
    pair_shrink: float = 0.0
    """Fraction in [0, 1] of the buffer beyond the safety distance that a pair's soft distance
    gives up where the two robots' references are themselves closer than the soft distance:
    at step ``k`` the soft distance is ``d_soft - pair_shrink * clip(d_soft - g_k, 0,
    proximity_buffer)`` with ``g_k`` the references' separation, so two robots are not held
    apart by more than the margin their references leave; 0 keeps ``d_soft`` always."""
    head_on_lanes: float | None = None
    """Fraction in [0, 1] of the lane shift of ``coordination="lanes"`` given under
    ``"priority"`` to the pairs whose leaders come towards each other and within the safety
    distance of each other where a third robot or an obstacle leaves no room to give way
    (:meth:`NMPCProblem._lane_offsets`): both references move to their passing side, so the
    robot of right of way gives half the room too; 0 leaves the whole deviation to the robot
    that gives way. ``None``: the controller's default
    (:func:`resolve_defaults`: :data:`HEAD_ON_LANES` for MOPSO-NMPC, 0 for the others)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None and f.name in _CONTROLLER_DEFAULTS:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                also = " or None" if f.name in _CONTROLLER_DEFAULTS else ""
                raise ValueError(f"MPCWeights.{f.name} must be a finite number{also}, got {v!r}")
            if v < 0:
                raise ValueError(f"MPCWeights.{f.name} must be >= 0, got {v!r}")
        for name in ("right_hand_range", "yield_range"):
            if getattr(self, name) <= 0:
                raise ValueError(f"MPCWeights.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("detour", "pair_shrink", "head_on_lanes"):
            if getattr(self, name) is not None and getattr(self, name) > 1:
                raise ValueError(
                    f"MPCWeights.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.hug_buffer > self.obstacle_buffer:
            raise ValueError(
                f"MPCWeights.hug_buffer must be in [0, obstacle_buffer={self.obstacle_buffer}], "
                f"got {self.hug_buffer!r}"
            )


PAPER_WEIGHTS = MPCWeights(rate=0.0, heading=0.0, heading_lookahead=0.0, heading_gate=0.0,
                           right_hand=0.0, detour=0.0, detour_release=0.0, obstacle_hug=0.0,
                           arc_follow=0.0, arc_follow_lobe=0.0, arc_follow_min_s=0.0,
                           side_room=0.0, head_on_lanes=0.0)
"""The cost of the ``paper`` variants: position tracking (with the terminal weight F of eq. (5)),
control effort, and the obstacle and robot zones; no rate, heading or right-hand term."""

SIDE_ROOM = 0.35
"""PSO-NMPC's ``MPCWeights.side_room`` [m] (and its IPOPT twin's), about one robot's soft
zone; MOPSO-NMPC leaves it off, its pinned head-on swap acts in the same encounters
(``docs/robustness.md``, fourth pass)."""


HEAD_ON_LANES = 1.0
"""MOPSO-NMPC's ``MPCWeights.head_on_lanes``; the other controllers leave it off
(``docs/robustness.md``, seventh session, ``pair``)."""

ARC_FOLLOW = 0.5
"""PSO-NMPC's and WS-MOMPC's ``MPCWeights.arc_follow`` [s] (and their IPOPT twins'), on the
slow lobes that the gates ``arc_follow_lobe`` and ``arc_follow_min_s`` let through;
MOPSO-NMPC leaves it off, it lost an episode on the fresh seeds (``docs/robustness.md``,
tenth session, ``gate``)."""


def resolve_defaults(weights: MPCWeights | None, *, side_room: float,
                     head_on_lanes: float, arc_follow: float = 0.0) -> MPCWeights:
    """``weights`` (default :class:`MPCWeights`) with the controller's values for ``None``.

    The fields that each controller sets for itself (``side_room``, ``head_on_lanes``,
    ``arc_follow``) are ``None`` in :class:`MPCWeights` unless given, so weights passed to
    one controller do not turn on another's rule.
    """
    weights = MPCWeights() if weights is None else weights
    if not isinstance(weights, MPCWeights):
        raise ValueError(f"weights must be an agents.mpc.MPCWeights, got {type(weights).__name__}")
    given = {"side_room": side_room, "head_on_lanes": head_on_lanes, "arc_follow": arc_follow}
    fill = {k: v for k, v in given.items() if getattr(weights, k) is None}
    return dataclasses.replace(weights, **fill) if fill else weights


def resolve_side_room(weights: MPCWeights | None, default: float) -> MPCWeights:
    """``weights`` with ``side_room=None`` replaced by ``default`` (the others: 0)."""
    return resolve_defaults(weights, side_room=default, head_on_lanes=0.0)


COORDINATIONS = ("priority", "right-hand", "lanes", "symmetric")
"""How robots share the road at an encounter (``coordination=``); see the module docstring."""


def check_coordination(
    coordination: str, priority: Sequence[float] | None, n: int
) -> tuple[str, tuple[float, ...]]:
    """Validated ``(coordination, priority ranks)`` for ``n`` robots.

    Raises:
        ValueError: naming ``coordination`` or ``priority`` if either is not allowed.
    """
    if coordination not in COORDINATIONS:
        raise ValueError(f"coordination must be one of {COORDINATIONS}, got {coordination!r}")
    if priority is None:
        return coordination, tuple(float(i) for i in range(n))
    try:
        ranks = tuple(float(r) for r in priority)
    except (TypeError, ValueError):
        ranks = ()
    if (len(ranks) != n or not all(math.isfinite(r) for r in ranks)
            or any(isinstance(r, bool) for r in priority)):
        raise ValueError(
            f"priority must hold {n} finite numbers (one rank per robot, higher has right of "
            f"way), got {priority!r}"
        )
    return coordination, ranks


def avoidance(coordination: str, priority: Sequence[float]) -> np.ndarray:
    """``(n, n)`` weights of robot ``i``'s soft proximity and right-hand terms against ``j``.

    1 for every pair under ``"right-hand"``, ``"lanes"`` and ``"symmetric"``; under
    ``"priority"`` 1 where ``priority[j] >= priority[i]`` (``i`` gives way to ``j``, equal
    ranks avoid each other), else 0. The diagonal is 0.
    """
    rank = np.asarray(priority, dtype=np.float64)
    if coordination in ("right-hand", "lanes", "symmetric"):
        out = np.ones((len(rank), len(rank)))
    else:
        out = (rank[None, :] >= rank[:, None]).astype(np.float64)
    np.fill_diagonal(out, 0.0)
    return out


def make_blocks(horizon: int, move_blocking: int | Sequence[int] | None) -> np.ndarray:
    """Block index of every horizon step.

    Args:
        horizon: N >= 1.
        move_blocking: ``None`` (every step free), an int ``m`` (blocks of ``m`` steps, the last
            one shorter) or a sequence of block lengths summing to ``horizon``.

    Returns:
        ``(N,)`` int64, non-decreasing from 0.
    """
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be an int >= 1, got {horizon!r}")
    if move_blocking is None:
        return np.arange(horizon, dtype=np.int64)
    if isinstance(move_blocking, (int, np.integer)) and not isinstance(move_blocking, bool):
        m = int(move_blocking)
        if not 1 <= m <= horizon:
            raise ValueError(
                f"move_blocking must be an int in [1, horizon={horizon}], got {move_blocking!r}"
            )
        return np.arange(horizon, dtype=np.int64) // m
    try:
        lengths = [int(x) for x in move_blocking]
    except (TypeError, ValueError):
        raise ValueError(
            "move_blocking must be None, an int or a sequence of block lengths, got "
            f"{move_blocking!r}"
        ) from None
    if not lengths or min(lengths) < 1 or sum(lengths) != horizon:
        raise ValueError(
            f"move_blocking lengths must be >= 1 and sum to horizon={horizon}, got {lengths} "
            f"(sum {sum(lengths)}); with another horizon give move_blocking too: None (every "
            "step free), one block length, or lengths that sum to the horizon"
        )
    return np.repeat(np.arange(len(lengths), dtype=np.int64), lengths)



def _path_directions(pos: np.ndarray, lead: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """``(n, N, 2)`` unit directions of motion along the paths ``pos (n, N, 2)`` where ``moved``.

    Central differences (one-sided at the ends); where a path does not move (its leader
    stopped) or ``moved`` is False, the leader's direction ``lead`` is kept.
    """
    d = np.empty_like(pos)
    if pos.shape[1] == 1:
        return np.array(lead, copy=True)
    d[:, 1:-1] = pos[:, 2:] - pos[:, :-2]
    d[:, 0] = pos[:, 1] - pos[:, 0]
    d[:, -1] = pos[:, -1] - pos[:, -2]
    norm = np.hypot(d[..., 0], d[..., 1])
    use = moved & (norm > 1e-9)
    out = np.array(lead, copy=True)
    out[use] = d[use] / norm[use, None]
    return out


def _follow_angle(th: np.ndarray, rel: np.ndarray, R: float, steps: float) -> np.ndarray:
    """Offsets ``(L,)`` [rad] that turn an evenly paced arc ``th`` towards the leader's angle.

    ``rel (L, 2)`` is the leader's position relative to the obstacle's centre at the arc's
    steps (the first and last on the zone's edge). Minimizes ``sum w_k (d_k - e_k)^2 +
    steps^2 sum (d_{k+1} - d_k)^2`` with ``d`` zero at both ends, ``e_k`` the leader's angle
    less ``th_k`` (wrapped to (-pi, pi]) and ``w_k = (r_k / R) max(cos e_k, 0) s_k``: the
    second-order weight of the squared distance ``|p(th) - rel_k|^2 / R^2`` from the edge
    point ``p(th)`` to the leader at radius ``r_k``, times the share ``s_k`` of the leader's
    motion that goes round the centre. So the arc follows the leader's angle where the leader
    goes round inside the zone (a slow lobe into the zone and back), and keeps the even pace
    where the leader runs in or out radially (following its fixed angle would hold the arc,
    and the robot, still), near the centre, or where the leader is on the far side. ``steps``
    is the smoothing length in steps at ``r = R``.
    """
    L = len(th)
    if L < 3:
        return np.zeros(L)
    e = np.angle(np.exp(1j * (np.arctan2(rel[:, 1], rel[:, 0]) - th)))
    r = np.hypot(rel[:, 0], rel[:, 1])
    # the share of the leader's motion that goes round the centre: a leader that runs
    # radially in or out keeps its angle, and following it would hold the arc still
    dl = np.gradient(rel, axis=0)
    tang = np.abs(rel[:, 0] * dl[:, 1] - rel[:, 1] * dl[:, 0]) / np.maximum(
        r * np.hypot(dl[:, 0], dl[:, 1]), 1e-12)
    w = r / R * np.maximum(np.cos(e), 0.0) * np.clip(tang, 0.0, 1.0)
    lam = float(steps * steps)
    # tridiagonal system over the inner points 1..L-2 (Thomas algorithm, on Python floats:
    # once per passage, a few hundred steps)
    diag = (w[1:-1] + 2.0 * lam).tolist()
    rhs = (w[1:-1] * e[1:-1]).tolist()
    m = L - 2
    cp = [0.0] * m
    dp = [0.0] * m
    cp[0] = -lam / diag[0]
    dp[0] = rhs[0] / diag[0]
    for k in range(1, m):
        den = diag[k] + lam * cp[k - 1]
        cp[k] = -lam / den
        dp[k] = (rhs[k] + lam * dp[k - 1]) / den
    d = [0.0] * L
    d[m] = dp[m - 1]
    for k in range(m - 2, -1, -1):
        d[k + 1] = dp[k] - cp[k] * d[k + 2]
    return np.array(d)


class NMPCProblem:
    """``B`` NMPC sub-problems evaluated together over batches of candidate plans.

    Call :meth:`update` once per env step with the world, then :meth:`evaluate` on candidate
    decision vectors ``X (B, P, n_dims)`` as often as the optimizer needs.

    Args:
        scenario: the world model (robots, leaders, obstacles, dt, safety distances).
        controlled: robots chosen by each sub-problem, e.g. ``((0,), (1,))`` or ``((0, 1),)``;
            every sub-problem controls the same number of robots.
        horizon: prediction horizon N in steps of ``scenario.dt``.
        move_blocking: see :func:`make_blocks`.
        weights: cost weights (default :class:`MPCWeights`).
        coordination: ``"right-hand"`` (every robot keeps its soft distance to every other and
            follows the right-hand rule), ``"lanes"`` (the side chosen in the reference),
            ``"symmetric"`` (the soft distance only) or ``"priority"`` (a robot keeps them only
            against robots of higher priority); see the module docstring. The hard safety
            distance holds for every pair in every mode.
        priority: with ``"priority"``, one rank per robot, the higher rank has right of way
            (equal ranks avoid each other); default ``(0, 1, ..., n - 1)``: the higher index
            has right of way.
    """

    def __init__(
        self,
        scenario: Scenario,
        controlled: Sequence[Sequence[int]],
        *,
        horizon: int = 10,
        move_blocking: int | Sequence[int] | None = None,
        weights: MPCWeights | None = None,
        coordination: str = "right-hand",
        priority: Sequence[float] | None = None,
    ):
        n = scenario.n_robots
        ctrl = [tuple(int(i) for i in c) for c in controlled]
        if not ctrl or len({len(c) for c in ctrl}) != 1 or not ctrl[0]:
            raise ValueError(
                f"controlled must be a non-empty sequence of equally long robot tuples, got "
                f"{controlled!r}"
            )
        for c in ctrl:
            if len(set(c)) != len(c) or min(c) < 0 or max(c) >= n:
                raise ValueError(
                    f"controlled entries must be distinct robot indices in [0, {n - 1}], got {c}"
                )
        weights = resolve_side_room(weights, 0.0)  # a bare problem: off unless asked for
        self.scenario = scenario
        self.weights = weights
        self.coordination, self.priority = check_coordination(coordination, priority, n)
        self._side = np.ones((n, n))
        self._room = np.zeros((n, n))
        """``(n, n)``: the side a yielding robot took for room (``side_room``), 0 where none."""
        self.pair = self._pairs()
        self.ctrl = np.array(ctrl, dtype=np.int64)
        self.blk = make_blocks(horizon, move_blocking)
        self.horizon = horizon
        self.n_blocks = int(self.blk[-1]) + 1
        self.block_start = np.searchsorted(self.blk, np.arange(self.n_blocks)).astype(np.int64)
        self.block_len = np.bincount(self.blk, minlength=self.n_blocks).astype(np.float64)
        rb = scenario.robot
        self._motion = ObstacleMotion(scenario.obstacles)
        obst = np.array(
            [[o.x, o.y, o.radius + rb.radius] for o in scenario.obstacles], dtype=np.float64
        ).reshape(-1, 1, 3)
        self.obst = np.ascontiguousarray(np.repeat(obst, horizon, axis=1))
        """``(M, N, 3)``: each obstacle's predicted centre after steps 1..N and its contact
        radius (obstacle + robot radius); set by :meth:`update` when obstacles move."""
        self._leaders = LeaderParams(scenario.leaders)
        self._table: tuple | None = None
        self._times = scenario.dt * np.arange(1, horizon + 1, dtype=np.float64)
        self.prm = self.packed()
        self._arc_sides: dict[tuple[int, int, int], tuple[float, int, np.ndarray | None]] = {}
        """The arc chosen for each passage (robot, obstacle, entry step): +1 counter-clockwise,
        -1 clockwise, the step the leader leaves and the offsets of ``MPCWeights.arc_follow``
        from the step before the leader enters to the step it leaves (see :meth:`_passages`)."""
        self._arc_clock: int | None = None
        self._span_tab: tuple | None = None
        self._span_cache: dict[tuple[int, int], tuple] = {}
        self._lead_tab: tuple | None = None
        # per-step state, set by update()
        self.x0 = np.array(scenario.starts, dtype=np.float64)
        self.ref = np.zeros((n, horizon, 4))
        self.ref_speed = np.zeros((n, horizon))
        """``(n, N)``: each leader's speed after steps 1..N (with :attr:`ref`)."""
        self.lead_dir = np.zeros((n, 2))
        """``(n, 2)`` each leader's direction of motion after the first step (set by
        :meth:`update` before the detour turns :attr:`ref`'s directions)."""
        self.u_prev = np.zeros((n, 2))
        self.fixed = np.zeros((n, horizon, 2))

    @property
    def fixed(self) -> np.ndarray:
        """``(B, n, N, 2)`` predicted positions of the robots a sub-problem does not control.

        Assign ``(n, N, 2|3)`` (every sub-problem sees the same predictions) or
        ``(B, n, N, 2|3)`` (sub-problem ``b`` sees row ``b``: stale or noisy information).
        """
        return self._fixed

    @fixed.setter
    def fixed(self, value: np.ndarray) -> None:
        v = np.asarray(value, dtype=np.float64)[..., :2]
        n, N, B = self.scenario.n_robots, self.horizon, self.n_batch
        if v.shape not in ((n, N, 2), (B, n, N, 2)):
            raise ValueError(
                f"fixed must have shape (n={n}, N={N}, 2|3) or (B={B}, n, N, 2|3), "
                f"got {np.shape(value)}"
            )
        self._fixed = np.ascontiguousarray(np.broadcast_to(v, (B, n, N, 2)))

    # --- sizes ---------------------------------------------------------------------------------
    @property
    def n_batch(self) -> int:
        """Number of sub-problems B."""
        return int(self.ctrl.shape[0])

    @property
    def n_ctrl(self) -> int:
        """Robots controlled per sub-problem C (= objectives per sub-problem)."""
        return int(self.ctrl.shape[1])

    @property
    def n_dims(self) -> int:
        """Length of one sub-problem's decision vector: C * n_blocks * 2."""
        return self.n_ctrl * self.n_blocks * 2

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of the decision vector (the wheel-speed limit, eq. (15))."""
        return np.full(self.n_dims, -self.scenario.robot.max_wheel_speed)

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of the decision vector."""
        return np.full(self.n_dims, self.scenario.robot.max_wheel_speed)

    def packed(self) -> np.ndarray:
        """The parameters as the flat array the kernels read (indices ``_kernels.P_*``)."""
        sc, w, rb = self.scenario, self.weights, self.scenario.robot
        p = np.zeros(K.N_PRM)
        p[K.P_WHEEL_BASE] = rb.wheel_base
        p[K.P_DT] = sc.dt
        p[K.P_VMAX] = rb.max_wheel_speed
        p[K.P_OMAX] = rb.max_angular_rate
        p[K.P_Q] = w.tracking
        p[K.P_QN] = w.terminal
        p[K.P_R] = w.effort
        p[K.P_RD] = w.rate
        p[K.P_W_OBS] = w.obstacle
        p[K.P_R_OBS] = sc.obstacle_margin + w.obstacle_buffer
        p[K.P_H_OBS] = sc.obstacle_margin
        p[K.P_W_PROX] = w.proximity
        p[K.P_D_PROX] = sc.safety_distance + w.proximity_buffer
        p[K.P_D_HARD] = sc.safety_distance
        # under "lanes" the side is chosen in the reference (see _reference_at), not by a term;
        # "symmetric" has no side rule at all
        p[K.P_W_SIDE] = 0.0 if self.coordination in ("lanes", "symmetric") else w.right_hand
        p[K.P_SIDE_RANGE] = max(w.right_hand_range, sc.safety_distance + w.proximity_buffer)
        p[K.P_W_HARD] = w.hard
        p[K.P_W_HEAD] = w.heading
        p[K.P_HEAD_LOOK] = w.heading_lookahead
        p[K.P_HEAD_GATE] = w.heading_gate
        p[K.P_PAIR_SHRINK] = w.pair_shrink
        return p

    def set_priority(self, priority: Sequence[float]) -> None:
        """Change the ranks of ``coordination="priority"`` (e.g. every step) and the pair terms."""
        self.coordination, self.priority = check_coordination(
            self.coordination, priority, self.scenario.n_robots
        )
        self.pair = self._pairs()

    def _pairs(self) -> np.ndarray:
        """``(n, n, 3)``: robot ``i``'s soft weight, right-hand range and side against ``j``."""
        w, sc = self.weights, self.scenario
        d_prox = sc.safety_distance + w.proximity_buffer
        rank = np.asarray(self.priority)
        yields = (self.coordination == "priority") & (rank[None, :] > rank[:, None])
        out = np.empty((sc.n_robots, sc.n_robots, 3))
        out[..., 0] = avoidance(self.coordination, self.priority)
        out[..., 1] = np.where(yields, max(w.yield_range, d_prox), max(w.right_hand_range, d_prox))
        out[..., 2] = self._side
        return out

    @staticmethod
    def sides(pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """``(n, n)`` passing side of every pair: +1 keep right, -1 keep left.

        ``m_ij = (p_j - p_i) x (v_j - v_i) / |v_j - v_i|`` is the signed miss distance of the
        two robots' relative motion (> 0: ``j`` passes on ``i``'s left; it is the same for
        ``(j, i)``, so both robots choose the same way of passing). Pairs whose miss distance
        is more than :data:`SIDE_TIE` to the right pass each other right side to right side
        (-1): a fixed keep-right rule would make them cross over, through each other's path,
        which in dense encounters sent a yielding robot round the other one or left two robots
        face to face. Otherwise, and for pairs moving alike, the convention (+1).

        Args:
            pos: ``(n, 2)`` positions, or ``(n, n, 2)``: row ``i`` as robot ``i`` knows them
                (decentralized, with stale information), its own on the diagonal.
            vel: ``(n, 2)`` velocities (the leaders': the motion the robots are to follow).
        """
        pos = np.asarray(pos, dtype=np.float64)
        if pos.ndim == 2:
            r = pos[None, :, :] - pos[:, None, :]  # r[i, j] = p_j - p_i
        else:
            own = pos[np.arange(len(pos)), np.arange(len(pos))]
            r = pos - own[:, None, :]
        v = vel[None, :, :] - vel[:, None, :]
        speed = np.hypot(v[..., 0], v[..., 1])
        cross = r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]
        miss = cross / np.where(speed > 1e-9, speed, 1.0)
        return np.where((speed > 1e-9) & (miss < -SIDE_TIE), -1.0, 1.0)

    # --- per step ------------------------------------------------------------------------------
    def update(
        self,
        world: WorldView,
        u_prev: np.ndarray | None = None,
        fixed: np.ndarray | None = None,
    ) -> None:
        """Set the current poses, the references over the horizon and the fixed predictions.

        Args:
            world: from :func:`agents.base.read_world`.
            u_prev: ``(n, 2)`` wheels applied in the last step (default: from
                ``world.velocity``).
            fixed: ``(n, N, 2|3)`` or ``(B, n, N, 2|3)`` predictions of robots a sub-problem
                does not control (see :attr:`fixed`).
        """
        self.x0 = np.ascontiguousarray(world.pose, dtype=np.float64)
        self.ref = self._reference(world.time, np.asarray(world.phases, dtype=np.float64))
        if not self._motion.static:
            self.obst = self.obstacles_at(world.time)
        if self.weights.obstacle_hug > 0 and len(self.obst):
            self.obst = self.hug(self.ref, self.obst)
        self.lead_dir = self.ref[:, 0, 2:4].copy()
        if self.weights.detour > 0 and len(self.obst):
            self.ref = self.detour(self.ref, self.x0, self.obst, time=world.time,
                                   phases=np.asarray(world.phases, dtype=np.float64))
        if u_prev is None:
            # wheels from the observed (v, omega), as robotenv.dynamics.body_to_wheels
            half = (0.5 * self.scenario.robot.wheel_base) * world.velocity[:, 1]
            u_prev = np.empty((len(half), 2))
            u_prev[:, 0] = world.velocity[:, 0] + half
            u_prev[:, 1] = world.velocity[:, 0] - half
        self.u_prev = np.ascontiguousarray(u_prev, dtype=np.float64)
        if fixed is not None:
            self.fixed = fixed
        self.set_sides(self.x0[:, :2])

    def set_sides(self, pos: np.ndarray) -> None:
        """Set the right-hand rule's side of every pair (:meth:`sides`) from ``pos``.

        ``pos``: ``(n, 2)`` where the robots are, or ``(n, n, 2)`` where each robot believes
        them (row ``i``: robot ``i``'s view; the decentralized PSO-NMPC passes its
        predictions of the others one step ahead). :meth:`update` calls it with the current
        poses. The leaders' velocities come from :attr:`lead_dir` (the leaders' directions
        before a detour turned the references') and :attr:`ref_speed`. No-op without a
        right-hand term.
        """
        if self.prm[K.P_W_SIDE] > 0 and self.scenario.n_robots > 1:
            vel = self.lead_dir * self.ref_speed[:, :1]
            self._side = self.sides(pos, vel)
            if self.weights.side_room > 0 and self.coordination == "priority":
                self._side = self.room_sides(pos, self._side)
            self.pair[..., 2] = self._side

    def room_sides(self, pos: np.ndarray, side: np.ndarray) -> np.ndarray:
        """``side`` with the yielding robots of blocked passing sides turned to the free side.

        For every pair in which robot ``i`` gives way to ``j`` (``coordination="priority"``)
        whose leaders come towards each other and which is within ``i``'s right-hand range,
        the spot ``side_room`` to ``i``'s passing side (across its leader's direction) is
        checked against the soft zones of the other robots (``safety_distance +
        proximity_buffer``) and obstacles: if it is taken and the mirror spot is free, ``i``
        passes ``j`` on that side instead (a robot beside it or an obstacle next to it left it
        facing the oncoming robot, which has right of way and does not step aside). The choice
        holds until the pair leaves the range. ``pos``: as :meth:`set_sides`.
        """
        w, sc = self.weights, self.scenario
        n = sc.n_robots
        pos = np.asarray(pos, dtype=np.float64)
        view = pos if pos.ndim == 3 else np.broadcast_to(pos, (n, n, 2))
        ii = np.arange(n)
        own = view[ii, ii]  # (n, 2): each robot where it is
        rank = np.asarray(self.priority)
        dist = np.hypot(*(view - own[:, None]).transpose(2, 0, 1))
        meet = ((rank[None, :] > rank[:, None]) & (-(self.lead_dir @ self.lead_dir.T) > 0)
                & (dist < self.pair[..., 1]))  # i gives way to oncoming j in range
        self._room[~meet] = 0.0
        out = np.where(self._room != 0, self._room, side)
        todo = meet & (self._room == 0)
        if not todo.any():
            return out
        d_prox = sc.safety_distance + w.proximity_buffer
        if len(self.obst):
            oc, orad = self.obst[:, 0, :2], self.obst[:, 0, 2] + self.prm[K.P_R_OBS]
        for i, j in zip(*np.nonzero(todo), strict=True):  # a few pairs at most
            others = np.delete(view[i], [i, j], axis=0)
            right = np.array([self.lead_dir[i, 1], -self.lead_dir[i, 0]])
            spots = own[i] + np.outer([side[i, j], -side[i, j]], w.side_room * right)  # here, there
            clear = np.full(2, np.inf)
            if len(others):
                clear = np.hypot(*(spots[:, None] - others).transpose(2, 0, 1)).min(1) - d_prox
            if len(self.obst):
                og = np.hypot(*(spots[:, None] - oc).transpose(2, 0, 1)) - orad
                clear = np.minimum(clear, og.min(axis=1))
            if clear[0] < 0 <= clear[1]:
                out[i, j] = self._room[i, j] = -side[i, j]
        return out

    def detour(self, ref: np.ndarray, x0: np.ndarray, obst: np.ndarray, *,
               time: float | None = None, phases: np.ndarray | None = None) -> np.ndarray:
        """References ``(n, N, 4)`` moved out of the obstacles' soft zones, around them.

        A leader whose path runs through an obstacle's zone (radius ``R`` = contact radius +
        margin + buffer, where the obstacle term starts) would pull its robot into the obstacle:
        the robot stops at the zone's edge and waits (a local minimum of the 1 s horizon) until
        the reference has gone far enough beyond it. Reference points inside the zone are moved
        onto its edge, ``MPCWeights.detour`` of the way:

        * on an arc (with ``time`` and ``phases``, when the leader's whole passage through the
          zone is in view, :meth:`_passages`): round the edge from where the leader enters to
          where it leaves, on one side chosen once per passage, at the leader's pace and
          turned towards the leader's angle round the centre (``arc_follow``). This goes
          round whatever the leader's path does in the zone (straight through the centre, a
          lobe that enters and turns back, a slow arc along the inside of the edge);
        * else sideways, in the frame of the leader's direction ``d`` with the lateral axis
          ``l`` (``d`` turned by +90 deg), ``c + lon d + side sqrt(R^2 - lon^2) l`` with
          ``lon`` its offset along ``d`` from the centre ``c``, continuous where the path
          enters and leaves the zone. ``side`` is the side of the deepest intruding point of
          the horizon, or, when that point is within ``R / 4`` of the centre line, the side the
          robot itself is on. Past the centre the move fades out over
          ``MPCWeights.detour_release * R`` (measured by the lesser of the reference's and the
          robot's own offset past the centre), so the leader pulls the robot round towards
          where it will leave the zone.

        Where a point was moved, the direction of motion (``ref[..., 2:]``, the target of the
        heading term) is that of the moved reference (:func:`_path_directions`), not the
        leader's: with the leader's direction into the obstacle, the heading term held a robot
        that tracked the moved reference closely facing the obstacle instead of along the edge.

        Args:
            ref: ``(n, N, 4)`` references (x, y, cos, sin) after steps 1..N.
            x0: ``(n, 3)`` current poses.
            obst: ``(M, N, 3)`` obstacle centres over the horizon and contact radii.
            time: the current time [s]; with ``phases``, the arcs of :meth:`_passages`.
            phases: ``(n,)`` the leaders' phases in use.
        """
        out = np.array(ref, dtype=np.float64, copy=True)
        moved = np.zeros(ref.shape[:2], dtype=bool)
        arcs = None
        if time is not None and phases is not None:
            now = round(time / self.scenario.dt)
            if self._arc_clock is not None and now < self._arc_clock:
                self.forget()  # time went back: a new episode
            self._arc_clock = now
            self._leader_path(now, phases)
            zone_r = obst[:, :, 2] + self.prm[K.P_R_OBS]  # (M, N)
            dd = np.hypot(ref[None, :, :, 0] - obst[:, None, :, 0],
                          ref[None, :, :, 1] - obst[:, None, :, 1])  # (M, n, N)
            need = (dd < zone_r[:, None, :]).any(axis=2)
            if need.any():
                arcs = self._passages(time, phases, x0, obst, need)
        frac = self.weights.detour
        release = self.weights.detour_release
        zone = self.prm[K.P_R_OBS]
        c, s = out[..., 2], out[..., 3]
        for m in range(obst.shape[0]):
            R = obst[m, :, 2] + zone  # (N,)
            dx = out[..., 0] - obst[None, m, :, 0]
            dy = out[..., 1] - obst[None, m, :, 1]
            d2 = dx * dx + dy * dy
            inside = d2 < R * R
            if not inside.any():
                continue
            lon = c * dx + s * dy
            lat = -s * dx + c * dy
            deep = np.argmin(d2, axis=1)  # (n,)
            rows = np.arange(out.shape[0])
            lat_deep = lat[rows, deep]
            # the robot's own side, in the frame of its reference at the deepest point
            rx = x0[:, 0] - obst[m, deep, 0]
            ry = x0[:, 1] - obst[m, deep, 1]
            lat_robot = -s[rows, deep] * rx + c[rows, deep] * ry
            side = np.where(np.abs(lat_deep) > 0.25 * R[deep], np.sign(lat_deep),
                            np.where(lat_robot < 0, -1.0, 1.0))
            lon_c = np.clip(lon, -R, R)
            off = side[:, None] * np.sqrt(np.maximum(R * R - lon_c * lon_c, 0.0))
            nx = obst[None, m, :, 0] + lon_c * c - off * s
            ny = obst[None, m, :, 1] + lon_c * s + off * c
            f = np.where(inside, frac, 0.0)
            if release > 0:
                # released only as far as the robot itself has come past the centre too: a
                # robot still behind the obstacle keeps the detour round it (else its leader
                # pulls it back into the local minimum in front of the obstacle)
                lon_robot = c * (x0[:, None, 0] - obst[None, m, :, 0]) + s * (
                    x0[:, None, 1] - obst[None, m, :, 1])
                x = np.clip(np.minimum(lon, lon_robot) / (release * R), 0.0, 1.0)
                f = f * (1.0 - x * x * (3.0 - 2.0 * x))
            if arcs is not None:
                on_arc, ax, ay = arcs[m]
                nx = np.where(on_arc, ax, nx)
                ny = np.where(on_arc, ay, ny)
                f = np.where(on_arc, frac, f)
            out[..., 0] += f * (nx - out[..., 0])
            out[..., 1] += f * (ny - out[..., 1])
            moved |= f > 0
        if moved.any():
            out[..., 2:] = _path_directions(out[..., :2], ref[..., 2:], moved)
        return out

    def _passages(self, t: float, phases: np.ndarray, x0: np.ndarray, obst: np.ndarray,
                  need: np.ndarray):
        """Per obstacle ``(on_arc (n, N) bool, x (n, N), y (n, N))``: the arc round its zone.

        A leader's passage through obstacle ``m``'s soft zone (radius ``R``) runs from the
        step it enters to the step it leaves; the leader's path over
        :data:`PASSAGE_WINDOW` steps before and after ``t`` shows both. Robot ``i``'s
        reference goes round the edge of its own soft zone instead (narrowed by :meth:`hug`
        while the leader comes out of the hard zone), from the point where the leader enters
        to the point where it leaves, at the leader's pace: the angle round the centre
        moves in proportion to the leader's distance travelled in the zone, turned towards
        the leader's own angle round the centre by :func:`_follow_angle`
        (``MPCWeights.arc_follow``; at an even pace the arc of a slow lobe that enters the
        zone and leaves it next to where it came in hardly moves, and its robot stood still
        for over 3 s while its leader went round inside the zone). Of the two arcs
        (counter-clockwise and clockwise) the one whose points stay nearer the leader's over
        the passage (summed squared distance) is taken; when the two sums are within
        :data:`ARC_TIE` of each other (a path through the centre), the one on the robot's side
        of the chord. Once chosen for a passage the arc is kept (:attr:`_arc_sides`), so that
        the robot's own motion cannot flip it. Horizon steps of passages that the
        window cuts (a leader too slow to see both ends) are not on an arc. Only the pairs
        ``need[m, i]`` (robot ``i``'s reference in obstacle ``m``'s zone over the horizon) are
        looked at.
        """
        n, N = x0.shape[0], self.horizon
        W = PASSAGE_WINDOW
        dt = self.scenario.dt
        now = round(t / dt)
        for key in [k for k, v in self._arc_sides.items() if v[1] < now]:
            del self._arc_sides[key]
        tab = self._leader_path(now, phases)
        j0 = now - W - tab[1]
        lead = tab[2][:, j0 : j0 + 2 * W + 1]  # (n, T, 2), index W <-> now
        T = lead.shape[1]
        M = obst.shape[0]
        cen_all = None
        zone = self.prm[K.P_R_OBS]
        hugged = obst.shape[2] > 3  # per-robot soft zones (NMPCProblem.hug)
        res = []
        for m in range(M):
            on = np.zeros((n, N), dtype=bool)
            ax = np.zeros((n, N))
            ay = np.zeros((n, N))
            res.append((on, ax, ay))
            if not need[m].any():
                continue
            if self._motion.static:
                cen = np.broadcast_to(obst[m, :1, :2], (T, 2))
            else:
                if cen_all is None:
                    pos, _ = self._motion.states(t + dt * np.arange(-W, W + 1, dtype=np.float64))
                    cen_all = pos.transpose(1, 0, 2)
                cen = cen_all[m]
            R = obst[m, 0, 2] + zone
            for i in np.flatnonzero(need[m]):
                if self._motion.static:
                    # the passages of a static zone are fixed for the episode (the leaders'
                    # table): found once, then only looked up
                    rel_all, spans = self._static_spans(tab, int(i), m, obst[m, 0, :2], R)
                    rel = rel_all[j0 : j0 + T]
                    lo_t, hi_t = j0 + W + 1, j0 + W + 1 + N
                    found = [(a_t - j0, b_t - j0, sp) for a_t, b_t, sp in spans
                             if a_t < hi_t and b_t > lo_t]
                else:
                    rel = lead[i] - cen  # (T, 2)
                    found = self._window_spans(rel, lead[i], R, W + 1, W + 1 + N)
                for a, b, sp in found:
                    if a <= 0 or b >= T:
                        continue  # the window cuts this passage: the lateral detour
                    th_in, th_out, ccw, frac_s = sp
                    key = (int(i), m, now - W + a)
                    if key not in self._arc_sides:
                        # the arc that keeps the robot nearer its leader over the passage; a
                        # tie (a path through the centre): the robot's side of the chord
                        cost = []
                        for sweep in (ccw, ccw - 2 * math.pi):
                            th = th_in + sweep * frac_s
                            cost.append(np.sum((R * np.cos(th) - rel[a - 1 : b + 1, 0]) ** 2
                                               + (R * np.sin(th) - rel[a - 1 : b + 1, 1]) ** 2))
                        if abs(cost[0] - cost[1]) > ARC_TIE * max(cost):
                            use_ccw = cost[0] < cost[1]
                        else:
                            ex = cen[a - 1, 0] + R * math.cos(th_in)
                            ey = cen[a - 1, 1] + R * math.sin(th_in)
                            xx = cen[b, 0] + R * math.cos(th_out)
                            xy = cen[b, 1] + R * math.sin(th_out)
                            cross = (xx - ex) * (x0[i, 1] - ey) - (xy - ey) * (x0[i, 0] - ex)
                            use_ccw = cross < 0  # the ccw arc lies right of the chord
                        follow = None
                        sweep = ccw if use_ccw else ccw - 2 * math.pi
                        if self.weights.arc_follow > 0 and self._follows(
                                rel[a - 1 : b + 1], R * abs(sweep), (b - a) * dt):
                            follow = _follow_angle(th_in + sweep * frac_s, rel[a - 1 : b + 1],
                                                   R, self.weights.arc_follow / dt)
                        self._arc_sides[key] = (1.0 if use_ccw else -1.0, now - W + b, follow)
                    side, _, follow = self._arc_sides[key]
                    sweep = ccw if side > 0 else ccw - 2 * math.pi
                    lo, hi = max(a, W + 1), min(b, W + 1 + N)
                    th = th_in + sweep * frac_s[lo - a + 1 : hi - a + 1]
                    if follow is not None:
                        th = th + follow[lo - a + 1 : hi - a + 1]
                    cols = np.arange(lo, hi) - (W + 1)
                    # on the edge of the robot's own soft zone at that step: narrower where
                    # its leader comes out of the hard zone (hug), the full R where the
                    # leader enters and leaves, so the arc meets the leader's path there
                    r_k = obst[m, cols, 2] + (obst[m, cols, 3 + i] if hugged else zone)
                    on[i, cols] = True
                    ax[i, cols] = cen[lo:hi, 0] + r_k * np.cos(th)
                    ay[i, cols] = cen[lo:hi, 1] + r_k * np.sin(th)
        return res

    def _follows(self, rel: np.ndarray, arc: float, duration: float) -> bool:
        """Whether a passage's arc follows the leader's angle (the gates of ``arc_follow``).

        ``rel (L, 2)``: the leader relative to the centre from the step before it enters to
        the step it leaves; ``arc`` [m] the evenly paced arc's length, ``duration`` [s] the
        passage's. A passage shorter than ``arc_follow_min_s`` keeps the even pace, and so
        does one whose arc is not shorter than ``arc_follow_lobe`` times the leader's path
        in the zone (if ``arc_follow_lobe > 0``).
        """
        w = self.weights
        if duration < w.arc_follow_min_s:
            return False
        if w.arc_follow_lobe > 0:
            path = float(np.sum(np.hypot(*np.diff(rel, axis=0).T)))
            return arc < w.arc_follow_lobe * path
        return True

    @staticmethod
    def _span_data(rel: np.ndarray, lead: np.ndarray, a: int, b: int) -> tuple:
        """``(th_in, th_out, ccw sweep, progress (b - a + 2,))`` of the passage ``[a, b)``.

        ``rel``: the leader relative to the centre, ``lead`` the leader, both ``(T, 2)``; the
        angles are those of the steps just outside (``a - 1`` and ``b``), the progress is the
        fraction of the leader's path length from step ``a - 1`` on.
        """
        th_in = math.atan2(rel[a - 1, 1], rel[a - 1, 0])
        th_out = math.atan2(rel[b, 1], rel[b, 0])
        ccw = (th_out - th_in) % (2 * math.pi)
        seg = np.hypot(*np.diff(lead[a - 1 : b + 1], axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        return th_in, th_out, ccw, cum / max(cum[-1], 1e-12)  # index 0 <-> step a - 1

    def _window_spans(self, rel: np.ndarray, lead: np.ndarray, R: float, k0: int,
                      k1: int) -> list:
        """``[(a, b, data)]``: the passages of ``rel (T, 2)`` that have a step in ``[k0, k1)``.

        A passage ``[a, b)`` runs through the zone of radius ``R``; ``data`` is from
        :meth:`_span_data`, or ``None`` where the window cuts it (``a == 0`` or ``b == T``).
        """
        T = rel.shape[0]
        ins = np.hypot(rel[:, 0], rel[:, 1]) < R
        out = []
        k = k0
        while k < k1:
            if not ins[k]:
                k += 1
                continue
            a = k
            while a > 0 and ins[a - 1]:
                a -= 1
            b = k
            while b < T and ins[b]:
                b += 1
            k = b
            out.append((a, b, None if a == 0 or b == T else self._span_data(rel, lead, a, b)))
        return out

    def _static_spans(self, tab: tuple, i: int, m: int, centre: np.ndarray,
                      R: float) -> tuple:
        """``(rel (S, 2), [(a, b, data)])``: leader ``i``'s passages through a static zone.

        ``rel`` is the leader relative to obstacle ``m``'s centre over the whole table of
        :meth:`_leader_path`, the passages are in table steps (``data`` as in
        :meth:`_window_spans`); computed once per table.
        """
        if self._span_tab is not tab:
            self._span_tab, self._span_cache = tab, {}
        hit = self._span_cache.get((i, m))
        if hit is None:
            lead = tab[2][i]
            rel = lead - centre
            ins = np.hypot(rel[:, 0], rel[:, 1]) < R
            S = len(ins)
            edge = np.flatnonzero(np.diff(np.concatenate([[0], ins.astype(np.int8), [0]])))
            spans = [(int(a), int(b),
                      None if a == 0 or b == S else self._span_data(rel, lead, int(a), int(b)))
                     for a, b in zip(edge[::2], edge[1::2], strict=True)]
            hit = self._span_cache[(i, m)] = (rel, spans)
        return hit

    def _leader_path(self, now: int, phases: np.ndarray) -> tuple:
        """``(phases, first step, (n, S, 2))``: the leaders' positions from ``now - W`` on.

        Built once per episode (at its first step, ahead of the episode's end by the window),
        so that the first passage does not pay for it; rebuilt when the phases change or the
        window leaves it.
        """
        W, N = PASSAGE_WINDOW, self.horizon
        tab = self._lead_tab
        if tab is None or not np.array_equal(tab[0], phases) or not (
                tab[1] <= now - W and now + W + N < tab[1] + tab[2].shape[1]):
            first = now - W
            steps = np.arange(first, max(self.scenario.max_steps, now) + W + N + 1)
            self._leaders.phase = phases
            pos, _, _ = reference(self._leaders, self.scenario.dt * steps[:, None])  # (S, n, 2)
            tab = self._lead_tab = (phases.copy(), first,
                                    np.ascontiguousarray(pos.transpose(1, 0, 2)))
        return tab

    def forget(self) -> None:
        """Drop the arcs chosen for passages (:meth:`_passages`), e.g. at a new episode."""
        self._arc_sides = {}
        self._arc_clock = None
        self._room[:] = 0.0

    def hug(self, ref: np.ndarray, obst: np.ndarray) -> np.ndarray:
        """``(M, N, 3 + n)``: ``obst`` with each robot's soft zone narrowed as its leader leaves.

        While a leader is inside an obstacle's hard zone (radius ``H`` = contact radius +
        margin) its robot waits on the edge of the soft zone, ``obstacle_buffer`` beyond it,
        and its tracking error is that gap plus the leader's depth. Where the leader is less
        than ``obstacle_hug`` deep (clearance ``c = H - |r_k - o_m,k|``), robot ``i``'s soft zone
        beyond the margin narrows smoothly, ``hug_buffer + (obstacle_buffer - hug_buffer)
        smoothstep(c / obstacle_hug)``, so the robot closes in on its leader while the leader
        comes out, instead of waiting for it a buffer's width away; outside the hard zone the
        zone widens back to full where the leader crosses the soft zone's edge. Robots whose
        leaders are elsewhere keep the full zone. The hard zone (margin) is never narrowed.
        The zones are read by the kernels from the extra columns.

        Args:
            ref: ``(n, N, 4)`` the leaders' references (before any detour).
            obst: ``(M, N, 3)`` (extra columns ignored) obstacle centres and contact radii.
        """
        w, sc = self.weights, self.scenario
        base = obst[..., :3]
        d = np.hypot(ref[None, :, :, 0] - base[:, None, :, 0],
                     ref[None, :, :, 1] - base[:, None, :, 1])  # (M, n, N)
        c = base[:, None, :, 2] + sc.obstacle_margin - d
        # inside: narrowest at the hard zone's edge; outside: back to full width at the soft
        # zone's edge, where the robot meets its leader
        x = np.clip(np.where(c >= 0, c / w.obstacle_hug,
                             -c / max(w.obstacle_buffer, 1e-9)), 0.0, 1.0)
        buf = w.hug_buffer + (w.obstacle_buffer - w.hug_buffer) * x * x * (3.0 - 2.0 * x)
        out = np.empty(base.shape[:2] + (3 + ref.shape[0],))
        out[..., :3] = base
        out[..., 3:] = (sc.obstacle_margin + buf).transpose(0, 2, 1)
        return np.ascontiguousarray(out)

    def obstacles_at(self, t: float) -> np.ndarray:
        """``(M, N, 3)`` obstacle centres after steps 1..N from time ``t`` and contact radii.

        Moving obstacles are predicted with the scenario's own motion
        (:func:`robotenv.obstacles.obstacle_states` at ``t + k dt``): the controller is built
        from the same :class:`~robotenv.scenario.Scenario` as the env, so the prediction is
        exact, including the turns of a ping-pong line and the curve of a Lissajous path that a
        constant-velocity extrapolation of the observed velocity would miss.
        """
        pos, _ = self._motion.states(t + self._times)  # (N, M, 2)
        out = np.empty(self.obst.shape[:2] + (3,))
        out[..., :2] = pos.transpose(1, 0, 2)
        out[..., 2] = self.obst[:, :1, 2]
        return out

    def _reference(self, t: float, phases: np.ndarray) -> np.ndarray:
        """``(n, N, 4)`` reference position and direction of motion after steps 1..N.

        The leaders are pure functions of time, so the values come from a table of
        :func:`robotenv.leaders.reference` over the next ``_TABLE`` steps, rebuilt when the
        time leaves it or the phases change (the env's time is a whole number of steps).
        """
        dt = self.scenario.dt
        k = t / dt
        step = round(k)
        N = self.horizon
        tab = self._table
        if (
            abs(k - step) > 1e-6
            or tab is None
            or not np.array_equal(tab[0], phases)
            or not tab[1] <= step < tab[1] + _TABLE - N
        ):
            if abs(k - step) > 1e-6:  # off the step grid: compute directly
                ref, self.ref_speed = self._reference_at(t + self._times, phases,
                                                         with_speed=True)
                return ref
            times = dt * np.arange(step + 1, step + 1 + _TABLE)
            tab = self._table = (phases.copy(), step,
                                 *self._reference_at(times, phases, with_speed=True))
        j = step - tab[1]
        self.ref_speed = np.ascontiguousarray(tab[3][:, j : j + N])
        return np.ascontiguousarray(tab[2][:, j : j + N])

    def _reference_at(
        self, times: np.ndarray, phases: np.ndarray, *, with_speed: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """``(n, T, 4)`` references at ``times`` (and ``(n, T)`` speeds with ``with_speed``)."""
        lanes = self.coordination == "lanes" or (
            self.coordination == "priority" and self.weights.head_on_lanes > 0)
        T = len(times)
        if lanes and T > 1:  # look further ahead for the passing side of each encounter
            step = times[-1] - times[-2]
            times = np.concatenate([times, times[-1] + step * np.arange(1, LANE_LOOKAHEAD + 1)])
        self._leaders.phase = phases
        pos, vel, _ = reference(self._leaders, times[:, None])  # (T, n, 2)
        ref = np.empty((self.scenario.n_robots, len(times), 4))
        ref[..., :2] = pos.transpose(1, 0, 2)
        speed = np.linalg.norm(vel, axis=-1).T
        safe = np.where(speed > 0, speed, 1.0)
        ref[..., 2] = np.where(speed > 0, vel[..., 0].T / safe, 1.0)  # heading of the velocity
        ref[..., 3] = np.where(speed > 0, vel[..., 1].T / safe, 0.0)
        if lanes:
            ref[..., :2] += self._lane_offsets(ref, vel.transpose(1, 0, 2), times=times)
        ref, speed = ref[:, :T], speed[:, :T]
        return (ref, speed) if with_speed else ref

    def _lane_offsets(self, ref: np.ndarray, vel: np.ndarray,
                      times: np.ndarray | None = None) -> np.ndarray:
        """``(n, T, 2)`` shift of each reference to the side it keeps, across its direction.

        Robot ``i``'s reference moves ``lane = (safety_distance + proximity_buffer) / 2``
        sideways while a leader comes the other way (``onc = -dir_i . dir_j > 0``) and the two
        leaders are closer than ``right_hand_range + 2 lane``, ramping in smoothly from there to
        full width at ``2 lane``. The side is that of :meth:`sides` at the leaders' closest
        approach in the encounter (a run of steps with a shift): to the right, so that two
        oncoming robots pass left side to left side in lanes ``2 lane`` apart, unless their
        leaders pass right side to right side anyway, then to the left (shifting right would
        make them cross through each other's path). Against several leaders the nearest shift
        wins. The shift depends on the leaders only (known in advance), so unlike a penalty on
        the robots' relative position it puts no barrier in the robots' way.

        Under ``coordination="priority"`` (with ``MPCWeights.head_on_lanes`` of the width) only
        the encounters whose leaders come within ``safety_distance`` of each other at their
        closest approach, at a point where a third body leaves the robot that gives way no room
        to step aside alone (:meth:`_crowded`), shift: there the robot of right of way gives
        half the room instead of none. In the open (``paper``'s crossings) the robot that gives
        way does the whole deviation, briefly, instead of both robots keeping a lane for the
        whole ramp.

        Args:
            ref: ``(n, T, 4)`` the leaders' positions and directions.
            vel: ``(n, T, 2)`` their velocities.
            times: ``(T,)`` the times of ``ref`` [s] (for the moving obstacles of
                :meth:`_crowded`; needed under ``"priority"``).
        """
        w, sc = self.weights, self.scenario
        lane = 0.5 * (sc.safety_distance + w.proximity_buffer)
        r_in, r_out = 2.0 * lane, 2.0 * lane + w.right_hand_range
        close_only = self.coordination != "lanes"  # "priority" with head_on_lanes
        n = ref.shape[0]
        amount = np.zeros(ref.shape[:2])
        side = np.ones(ref.shape[:2])
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                onc = -(ref[i, :, 2] * ref[j, :, 2] + ref[i, :, 3] * ref[j, :, 3])
                dx, dy = ref[j, :, 0] - ref[i, :, 0], ref[j, :, 1] - ref[i, :, 1]
                dist = np.hypot(dx, dy)
                # once j's leader is behind i's, the lane fades out over a shorter range
                lon = dx * ref[i, :, 2] + dy * ref[i, :, 3]
                s = np.clip(0.5 - lon / (2.0 * r_in), 0.0, 1.0)  # 0 ahead .. 1 behind
                r_o = r_out - s * s * (3.0 - 2.0 * s) * (1.0 - LANE_FADE_BEHIND) * (r_out - r_in)
                x = np.clip((r_o - dist) / (r_o - r_in), 0.0, 1.0)
                ramp = x * x * (3.0 - 2.0 * x)  # smoothstep
                a = np.maximum(onc, 0.0) * ramp
                on = a > 0
                if not on.any():
                    continue
                pass_side = np.ones(len(a))
                edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
                for k0, k1 in zip(edges[::2], edges[1::2], strict=True):
                    kc = k0 + int(np.argmin(dist[k0:k1]))
                    if close_only and (dist[kc] >= sc.safety_distance
                                       or not self._crowded(ref, i, j, kc, times[kc])):
                        a[k0:k1] = 0.0  # clear of each other, or room to give way: priority
                        continue
                    sd = self.sides(ref[[i, j], kc, :2], vel[[i, j], kc])[0, 1]
                    pass_side[k0:k1] = sd
                take = a > amount[i]
                amount[i] = np.where(take, a, amount[i])
                side[i] = np.where(take, pass_side, side[i])
        right = np.stack([ref[..., 3], -ref[..., 2]], axis=-1)  # direction turned by -90 deg
        if close_only:
            lane *= w.head_on_lanes
        return lane * (side * amount)[..., None] * right

    def _crowded(self, ref: np.ndarray, i: int, j: int, k: int, t: float) -> bool:
        """Whether a third body crowds the point where leaders ``i`` and ``j`` meet at step ``k``.

        Crowded: another leader within ``2 d_soft`` of the midpoint of the two (a robot there
        takes the side room the one giving way needs), or an obstacle's soft zone (the zone of
        the obstacle term) within ``d_soft`` of it, ``d_soft = safety_distance +
        proximity_buffer``. ``t``: the time of step ``k`` [s], for moving obstacles.
        """
        sc = self.scenario
        d_soft = sc.safety_distance + self.weights.proximity_buffer
        mid = 0.5 * (ref[i, k, :2] + ref[j, k, :2])
        others = np.delete(ref[:, k, :2], [i, j], axis=0)
        if len(others) and np.min(np.hypot(*(others - mid).T)) < 2.0 * d_soft:
            return True
        if not sc.obstacles:
            return False
        if self._motion.static:
            cen = np.array([[o.x, o.y] for o in sc.obstacles])
        else:
            cen = self._motion.states(np.array([t]))[0][0]
        zone = (np.array([o.radius for o in sc.obstacles]) + sc.robot.radius
                + self.prm[K.P_R_OBS])
        return bool(np.min(np.hypot(*(cen - mid).T) - zone) < d_soft)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Objectives and hard violations of candidates.

        Args:
            X: ``(B, P, n_dims)`` decision vectors (not repaired here; see :meth:`repair`).

        Returns:
            ``F (B, P, C)`` per-robot costs and ``G (B, P, C)`` per-robot violations [m].
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[0] != self.n_batch or X.shape[2] != self.n_dims:
            raise ValueError(
                f"X must have shape (B={self.n_batch}, P, n_dims={self.n_dims}), got {X.shape}"
            )
        return K.evaluate(
            X, self.ctrl, self.x0, self.ref, self.u_prev, self.fixed, self.pair, self.obst,
            self.blk, self.n_blocks, self.prm,
        )

    def scalarize(self, F: np.ndarray, G: np.ndarray, objw: np.ndarray) -> np.ndarray:
        """``sum_c objw[b, c] (F + hard * G)``: ``(B, P)`` single objectives."""
        return np.einsum("bpc,bc->bp", F + self.weights.hard * G, objw)

    def repair(self, X: np.ndarray) -> np.ndarray:
        """Project every wheel pair of ``X`` onto the limits (as :func:`dynamics.saturate`)."""
        out = np.array(X, dtype=np.float64, copy=True)
        rb = self.scenario.robot
        K.repair(out, rb.wheel_base, rb.max_wheel_speed, rb.max_angular_rate)
        return out

    # --- plans ---------------------------------------------------------------------------------
    def expand(self, X: np.ndarray) -> np.ndarray:
        """Decision vectors ``(..., n_dims)`` -> wheel plans ``(..., C, N, 2)``."""
        X = np.asarray(X, dtype=np.float64)
        blocks = X.reshape(X.shape[:-1] + (self.n_ctrl, self.n_blocks, 2))
        return blocks[..., self.blk, :]

    def to_blocks(self, plans: np.ndarray) -> np.ndarray:
        """Wheel plans ``(..., C, N, 2)`` -> decision vectors (mean over each block)."""
        plans = np.asarray(plans, dtype=np.float64)
        sums = np.add.reduceat(plans, self.block_start, axis=-2)
        blocks = sums / self.block_len[:, None]
        return blocks.reshape(plans.shape[:-3] + (self.n_dims,))

    @staticmethod
    def shift(plans: np.ndarray) -> np.ndarray:
        """Plans ``(..., N, 2)`` shifted by one step, the last step repeated (warm start)."""
        plans = np.asarray(plans, dtype=np.float64)
        return np.concatenate([plans[..., 1:, :], plans[..., -1:, :]], axis=-2)

    def predict(self, plans: np.ndarray, robots: Sequence[int] | None = None) -> np.ndarray:
        """Poses ``(n_r, N, 3)`` of ``robots`` (default all) under wheel plans ``(n_r, N, 2)``."""
        idx = np.arange(self.scenario.n_robots) if robots is None else np.asarray(robots)
        rb = self.scenario.robot
        return K.rollout(
            np.ascontiguousarray(self.x0[idx]), np.ascontiguousarray(plans, dtype=np.float64),
            rb.wheel_base, self.scenario.dt,
        )

    def hold(self) -> np.ndarray:
        """Plans ``(n, N, 2)`` that hold the last applied wheels (constant-velocity guess)."""
        return np.repeat(self.u_prev[:, None, :], self.horizon, axis=1)
