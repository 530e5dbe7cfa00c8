"""The NMPC problem: compiled twin of the dynamics, repair, blocks, warm start, cost terms."""

import dataclasses
import math

import numpy as np
import pytest

from agents.base import WorldView
from agents.mpc import _kernels as K
from agents.mpc.problem import MPCWeights, NMPCProblem, avoidance, make_blocks
from robotenv import dynamics
from robotenv.leaders import reference
from robotenv.scenario import Lissajous, Obstacle, Scenario, get_scenario

B, VMAX, OMAX = 0.15, 0.7, 5.0


# --- twin of robotenv.dynamics ---------------------------------------------------------------
@pytest.mark.parametrize("scale", [0.7, 3.0])  # inside the limits, and far beyond (big omega)
def test_rollout_twin_equals_dynamics(scale):
    rng = np.random.default_rng(1)
    state = rng.normal(size=(200, 3)) * [1, 1, 10]
    wheels = rng.uniform(-scale, scale, (200, 25, 2))
    wheels[0] = 0.0  # standstill
    wheels[1, :, 1] = wheels[1, :, 0]  # straight lines (omega = 0)
    wheels[2, :, 1] = -wheels[2, :, 0]  # pure rotation
    twin = K.rollout(state, wheels, B, 0.1)
    ref = dynamics.rollout(state, wheels, B, 0.1)
    np.testing.assert_allclose(twin, ref, rtol=0, atol=1e-9)


def test_rollout_twin_analytic_circle():
    # v = 0.2, omega = 1: a circle of radius 0.2 closes after 2 pi seconds
    vr, vl = 0.2 + 0.5 * B, 0.2 - 0.5 * B
    n = round(2 * math.pi / 0.01)
    wheels = np.tile([vr, vl], (1, n, 1))
    out = K.rollout(np.zeros((1, 3)), wheels, B, 2 * math.pi / n)
    np.testing.assert_allclose(out[0, -1], [0.0, 0.0, 2 * math.pi], atol=1e-9)


def test_cost_rollout_positions_match_twin():
    """The cost kernel's internal rollout (with move blocking) is the twin's."""
    sc = get_scenario("paper")
    prob = NMPCProblem(sc, [(0, 1)], horizon=10, move_blocking=(1, 1, 2, 3, 3))
    rng = np.random.default_rng(2)
    X = prob.repair(rng.uniform(-VMAX, VMAX, (1, 5, prob.n_dims)))
    # tracking-only weights: F = q_N |p_N - r_N|^2 with r = 0 isolates the terminal position
    w = MPCWeights(tracking=0, terminal=1, effort=0, rate=0, obstacle=0, proximity=0,
                   right_hand=0, heading=0)
    prob = NMPCProblem(sc.replace(obstacles=()), [(0, 1)], horizon=10,
                       move_blocking=(1, 1, 2, 3, 3), weights=w)
    prob.ref[:] = 0.0
    F, _ = prob.evaluate(X)
    plans = prob.expand(X[0])  # (5, 2, 10, 2)
    for p in range(5):
        poses = dynamics.rollout(prob.x0, plans[p], B, sc.dt)
        np.testing.assert_allclose(F[0, p], np.sum(poses[:, -1, :2] ** 2, axis=-1), atol=1e-9)


# --- repair ------------------------------------------------------------------------------------
def test_repair_is_bitwise_saturate():
    rng = np.random.default_rng(3)
    W = np.concatenate([rng.uniform(-2, 2, (5000, 2)), rng.uniform(-0.7, 0.7, (5000, 2))])
    W[:4] = [[0.7, -0.7], [-0.7, 0.7], [0.7, 0.7], [0.375, 0.0]]
    out = W.copy()
    K.repair(out, B, VMAX, OMAX)
    np.testing.assert_array_equal(out, dynamics.saturate(W, B, VMAX, OMAX).wheels)
    sat = dynamics.saturate(out, B, VMAX, OMAX)
    assert np.all(sat.wheel_excess == 0) and np.all(sat.omega_excess == 0)


# --- blocks, warm start ------------------------------------------------------------------------
def test_make_blocks():
    np.testing.assert_array_equal(make_blocks(4, None), [0, 1, 2, 3])
    np.testing.assert_array_equal(make_blocks(5, 2), [0, 0, 1, 1, 2])
    np.testing.assert_array_equal(make_blocks(5, (1, 4)), [0, 1, 1, 1, 1])


@pytest.mark.parametrize(
    "horizon, blocking, match",
    [
        (0, None, "horizon"),
        (4, 0, "move_blocking"),
        (4, 5, "move_blocking"),
        (4, (1, 2), "sum to horizon"),
        (4, (0, 4), ">= 1"),
        (4, "ab", "move_blocking"),
    ],
)
def test_make_blocks_rejects(horizon, blocking, match):
    with pytest.raises(ValueError, match=match):
        make_blocks(horizon, blocking)


def test_expand_to_blocks_roundtrip_and_shift():
    sc = get_scenario("paper")
    prob = NMPCProblem(sc, [(0, 1)], horizon=10, move_blocking=(1, 1, 2, 3, 3))
    X = np.arange(prob.n_dims, dtype=float)
    np.testing.assert_array_equal(prob.to_blocks(prob.expand(X)), X)
    plan = np.arange(20, dtype=float).reshape(10, 2)
    sh = NMPCProblem.shift(plan)
    np.testing.assert_array_equal(sh[:-1], plan[1:])
    np.testing.assert_array_equal(sh[-1], plan[-1])


def test_weights_validation():
    with pytest.raises(ValueError, match="MPCWeights.rate"):
        MPCWeights(rate=-1.0)
    with pytest.raises(ValueError, match="MPCWeights.tracking"):
        MPCWeights(tracking=float("nan"))
    with pytest.raises(ValueError, match="MPCWeights.yield_range"):
        MPCWeights(yield_range=0.0)
    with pytest.raises(ValueError, match="controlled"):
        NMPCProblem(get_scenario("paper"), [(0,), (0, 1)])
    with pytest.raises(ValueError, match="robot indices"):
        NMPCProblem(get_scenario("paper"), [(2,)])


# --- cost terms --------------------------------------------------------------------------------
def _world(sc, poses, t=0.0, phases=None):
    n = len(poses)
    ph = np.array([lead.phase for lead in sc.leaders]) if phases is None else phases
    return WorldView(np.array(poses, float), np.zeros((n, 2)), t, ph)


def _straight(v, n_steps=10):
    return np.tile([v, v], n_steps)


def test_tracking_prefers_following_the_leader():
    sc = get_scenario("single")
    prob = NMPCProblem(sc, [(0,)])
    lead = sc.leaders[0]
    # robot on the leader at t = 0, heading along it: x = 1, y = 0, moving +y at 2 w0
    prob.update(_world(sc, [(lead.ax, 0.0, math.pi / 2)]))
    speed = 2 * lead.w0
    X = np.stack([_straight(speed), _straight(0.0), _straight(-speed)])[None]
    F, G = prob.evaluate(X)
    assert F[0, 0, 0] < F[0, 1, 0] < F[0, 2, 0]
    assert np.all(G == 0)


def test_obstacle_terms_and_hard_violation():
    sc = Scenario(
        leaders=(Lissajous(w0=0.2),), starts=((0.0, 0.0, 0.0),),
        obstacles=(Obstacle(0.5, 0.0, 0.1),), max_steps=10,
    )
    prob = NMPCProblem(sc, [(0,)], weights=MPCWeights(tracking=0, terminal=0, heading=0))
    prob.update(_world(sc, [(0.0, 0.0, 0.0)]))
    X = np.stack([_straight(0.0), _straight(0.2), _straight(0.7)])[None]
    F, G = prob.evaluate(X)
    assert G[0, 0, 0] == 0 and G[0, 1, 0] == 0  # stays short of the margin
    assert G[0, 2, 0] > 0  # drives into the obstacle
    assert F[0, 2, 0] > F[0, 1, 0] > 0 or F[0, 1, 0] == 0


@pytest.mark.parametrize("t", [0.0, 1.3])
def test_moving_obstacle_predicted_over_the_horizon(t):
    """A line obstacle approaching a robot at rest: its predicted centre is the scenario's
    motion at t + k dt, and standing still violates the margin only in the steps it arrives."""
    from robotenv.obstacles import obstacle_states

    moving = Obstacle(1.0 + 0.2 * t, 0.0, 0.1, motion="line", vx=-0.2, vy=0.0)
    sc = Scenario(
        leaders=(Lissajous(w0=0.2),), starts=((0.0, 0.0, 0.0),), obstacles=(moving,),
        max_steps=10,
    )
    prob = NMPCProblem(sc, [(0,)], horizon=40, weights=MPCWeights(tracking=0, terminal=0))
    prob.update(_world(sc, [(0.0, 0.0, 0.0)], t=t))
    pos, _ = obstacle_states(sc.obstacles, t + sc.dt * np.arange(1, 41))
    np.testing.assert_array_equal(prob.obst[0, :, :2], pos[:, 0])
    # centre at 1.0 - 0.2 (k + 1) dt: contact radius 0.1 + robot radius, plus the margin
    rh = 0.1 + sc.robot.radius + sc.obstacle_margin
    k = np.arange(1, 41)
    d = 1.0 - 0.2 * k * sc.dt
    want = np.sum(np.maximum(rh - d, 0.0))
    assert want > 0
    _, G = prob.evaluate(np.zeros((1, 1, prob.n_dims)))
    assert G[0, 0, 0] == pytest.approx(want, rel=1e-9)
    # the same obstacle held static at its centre at t never reaches the robot
    still = sc.replace(obstacles=(Obstacle(moving.x - 0.2 * t, 0.0, 0.1),))
    prob = NMPCProblem(still, [(0,)], horizon=40, weights=MPCWeights(tracking=0, terminal=0))
    prob.update(_world(still, [(0.0, 0.0, 0.0)], t=t))
    assert prob.evaluate(np.zeros((1, 1, prob.n_dims)))[1][0, 0, 0] == 0.0


@pytest.mark.parametrize("lat,robot_y,side", [(0.1, 0.0, 1.0), (-0.1, 0.5, -1.0),
                                               (0.0, -0.3, -1.0), (0.0, 0.3, 1.0)])
def test_detour_moves_reference_onto_the_zone_edge(lat, robot_y, side):
    """A straight reference along +x past an obstacle at the origin: the points inside the soft
    zone go onto its edge at the same x, on the path's side (or the robot's when the path runs
    through the centre line); the others stay."""
    sc = Scenario(leaders=(Lissajous(w0=0.2),), starts=((-0.6, 0.0, 0.0),),
                  obstacles=(Obstacle(0.0, 0.0, 0.1),), max_steps=10)
    prob = NMPCProblem(sc, [(0,)], horizon=21, weights=MPCWeights(detour=1.0, detour_release=0))
    R = 0.1 + sc.robot.radius + sc.obstacle_margin + prob.weights.obstacle_buffer
    x = np.linspace(-0.5, 0.5, 21)
    ref = np.zeros((1, 21, 4))
    ref[0, :, 0], ref[0, :, 1], ref[0, :, 2] = x, lat, 1.0
    out = prob.detour(ref, np.array([[-0.6, robot_y, 0.0]]), prob.obst)
    inside = x**2 + lat**2 < R**2
    assert inside.sum() >= 5
    np.testing.assert_array_equal(out[0, ~inside], ref[0, ~inside])
    np.testing.assert_allclose(out[0, inside, 0], x[inside], atol=1e-12)
    np.testing.assert_allclose(out[0, inside, 1], side * np.sqrt(R**2 - x[inside] ** 2),
                               atol=1e-12)
    # the direction of motion follows the moved reference: along the edge (perpendicular to
    # the radius, within the central differences' error), forwards; elsewhere the leader's
    np.testing.assert_array_equal(out[0, ~inside, 2:], ref[0, ~inside, 2:])
    d = out[0, inside, 2:]
    np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), 1.0, atol=1e-12)
    radial = out[0, inside, :2] / R
    assert np.all(np.abs(np.sum(d * radial, axis=1)) < 0.35)
    assert np.all(d[:, 0] > 0)
    half = NMPCProblem(sc, [(0,)], horizon=21, weights=MPCWeights(detour=0.5, detour_release=0))
    mid = half.detour(ref, np.array([[-0.6, robot_y, 0.0]]), half.obst)
    np.testing.assert_allclose(mid[..., :2], 0.5 * (ref + out)[..., :2], atol=1e-12)
    # with a release the move fades out past the centre for a robot that is past it too:
    # untouched before it, gone from release * R on, partial in between; a robot still in
    # front of the obstacle keeps the whole detour
    rel = NMPCProblem(sc, [(0,)], horizon=21,
                      weights=MPCWeights(detour=1.0, detour_release=0.5))
    np.testing.assert_array_equal(rel.detour(ref, np.array([[-0.6, robot_y, 0.0]]), rel.obst),
                                  out)
    got = rel.detour(ref, np.array([[0.6, robot_y, 0.0]]), rel.obst)
    before, gone = inside & (x <= 0), x >= 0.5 * R
    np.testing.assert_allclose(got[0, before, :2], out[0, before, :2], atol=1e-12)
    np.testing.assert_array_equal(got[0, gone], ref[0, gone])
    between = inside & (x > 0) & (x < 0.5 * R)
    assert between.any()
    lat_out = np.abs(out[0, between, 1] - lat)
    lat_got = np.abs(got[0, between, 1] - lat)
    assert np.all(lat_got < lat_out) and np.all(lat_got > 0)


def test_detour_off_and_bounds():
    sc = get_scenario("paper")
    off = NMPCProblem(sc, [(0,), (1,)], weights=MPCWeights(detour=0.0))
    on = NMPCProblem(sc, [(0,), (1,)])
    world = _world(sc, [tuple(p) for p in sc.starts], t=0.0)
    for prob in (off, on):
        prob.update(world)
    np.testing.assert_array_equal(off.ref, off._reference(0.0, world.phases))
    with pytest.raises(ValueError, match=r"MPCWeights.detour must be in \[0, 1\], got 1.5"):
        MPCWeights(detour=1.5)


def test_proximity_and_right_hand_rule():
    """Two robots head-on: passing on the own right is cheaper than passing on the left."""
    sc = get_scenario("paper")
    w = MPCWeights(tracking=0, terminal=0, heading=0, effort=0, rate=0)
    t = math.pi / (2 * sc.leaders[0].w0)  # the leaders meet at the origin
    _, vel, _ = reference(sc.leaders, t)
    d0 = vel[0] / np.linalg.norm(vel[0])  # robot 0's direction; robot 1's is -d0
    h0 = math.atan2(d0[1], d0[0])
    me, other = -0.3 * d0, 0.3 * d0
    turn = 0.5 * B * 1.0  # wheel offset for omega = 1 rad/s
    right = np.tile([0.1 - turn, 0.1 + turn], 10)
    left = np.tile([0.1 + turn, 0.1 - turn], 10)
    costs = []
    for weights in (w, MPCWeights(tracking=0, terminal=0, heading=0, effort=0, rate=0,
                                  right_hand=0)):
        prob = NMPCProblem(sc, [(0,)], weights=weights)
        prob.update(_world(sc, [(*me, h0), (*other, h0 + math.pi)], t=t))
        prob.fixed = np.tile(other, (2, 10, 1))  # the other robot stands still
        F, _ = prob.evaluate(np.stack([right, left])[None])
        costs.append(F[0, :, 0])
    assert costs[0][0] < costs[0][1]  # the rule prefers the right
    assert costs[1][0] == pytest.approx(costs[1][1], rel=1e-6)  # symmetric without it


def test_mirrored_right_hand_rule_is_the_mirror_image():
    """With the side -1 (keep left) the rule costs a plan what the mirror plan costs under +1;
    straight references make the head-on encounter exactly mirror-symmetric."""
    sc = get_scenario("paper").replace(obstacles=())
    w = MPCWeights(tracking=0, terminal=0, heading=0, effort=0, rate=0)
    prob = NMPCProblem(sc, [(0,)], weights=w, coordination="right-hand")
    prob.update(_world(sc, [(-0.3, 0.0, 0.0), (0.3, 0.0, math.pi)]))
    prob.ref[0, :, 2:4] = [1.0, 0.0]
    prob.ref[1, :, 2:4] = [-1.0, 0.0]
    prob.fixed = np.tile([0.3, 0.0], (2, 10, 1))  # the other robot stands still
    turn = 0.5 * B * 1.0
    right = np.tile([0.1 - turn, 0.1 + turn], 10)
    left = np.tile([0.1 + turn, 0.1 - turn], 10)
    X = np.stack([right, left])[None]
    prob.pair[..., 2] = 1.0
    keep_right = prob.evaluate(X)[0][0, :, 0]
    prob.pair[..., 2] = -1.0
    keep_left = prob.evaluate(X)[0][0, :, 0]
    assert keep_right[0] < keep_right[1] and keep_left[1] < keep_left[0]
    np.testing.assert_allclose(keep_left, keep_right[::-1], rtol=1e-9)


@pytest.mark.parametrize("lat,side", [(0.2, 1.0), (-0.2, -1.0), (-0.02, 1.0), (0.0, 1.0)])
def test_sides_follow_the_miss_distance(lat, side):
    """Robots whose relative motion passes right side to right side keep that side (-1), the
    others keep right (+1, also within SIDE_TIE of head-on); both robots of a pair agree."""
    pos = np.array([[0.0, 0.0], [2.0, lat], [0.0, 1.0]])
    vel = np.array([[0.3, 0.0], [-0.2, 0.0], [0.3, 0.0]])  # robot 2 moves like robot 0
    out = NMPCProblem.sides(pos, vel)
    assert out[0, 1] == out[1, 0] == side
    assert out[0, 2] == out[2, 0] == 1.0
    # every robot's own view (row i), here all the same: the same sides
    np.testing.assert_array_equal(NMPCProblem.sides(np.broadcast_to(pos, (3, 3, 2)), vel), out)


@pytest.mark.parametrize("lat", [0.2, -0.2])
def test_lanes_shift_apart_on_the_side_the_leaders_pass(lat):
    """Leaders passing left side to left side shift to their right, right side to right side
    to their left: either way the two references move apart, never across each other."""
    sc = get_scenario("paper")
    prob = NMPCProblem(sc, [(0, 1)], coordination="lanes")
    x = 0.1 * np.arange(60)  # 1 m/s in steps of 0.1 s
    ref = np.zeros((2, 60, 4))
    ref[0, :, 0], ref[0, :, 2] = -3.0 + x, 1.0
    ref[1, :, 0], ref[1, :, 1], ref[1, :, 2] = 3.0 - x, lat, -1.0
    vel = np.zeros((2, 60, 2))
    vel[0, :, 0], vel[1, :, 0] = 1.0, -1.0
    off = prob._lane_offsets(ref, vel)
    k = 30  # the leaders meet
    assert abs(off[0, k, 1]) > 0.1 and abs(off[1, k, 1]) > 0.1
    assert np.sign(off[0, k, 1]) == -np.sign(lat) and np.sign(off[1, k, 1]) == np.sign(lat)
    assert np.all(np.sign(off[0, :, 1]) * np.sign(lat) <= 0)  # one side over the encounter


def test_centralized_proximity_uses_the_candidates_joint_motion():
    sc = get_scenario("paper").replace(obstacles=())
    w = MPCWeights(tracking=0, terminal=0, heading=0, effort=0, rate=0, right_hand=0)
    prob = NMPCProblem(sc, [(0, 1)], weights=w)
    prob.update(_world(sc, [(-0.5, 0.0, 0.0), (0.5, 0.0, math.pi)]))
    apart = np.concatenate([_straight(-0.3), _straight(-0.3)])
    meet = np.concatenate([_straight(0.5), _straight(0.5)])
    F, G = prob.evaluate(np.stack([apart, meet])[None])
    assert np.all(F[0, 0] == 0) and np.all(G[0, 0] == 0)
    assert np.all(F[0, 1] > 0) and np.all(G[0, 1] > 0)
    np.testing.assert_allclose(F[0, 1, 0], F[0, 1, 1])  # the same encounter for both


# --- coordination ------------------------------------------------------------------------------
def test_avoidance_matrix():
    np.testing.assert_array_equal(avoidance("right-hand", (0, 1, 2)), 1 - np.eye(3))
    # priority: robot i keeps its distance to robots of higher rank (default: higher index)
    np.testing.assert_array_equal(avoidance("priority", (0, 1, 2)), np.triu(np.ones((3, 3)), 1))
    np.testing.assert_array_equal(avoidance("priority", (2, 0, 2)),
                                  [[0, 0, 1], [1, 0, 1], [1, 0, 0]])  # equal ranks: mutual


def test_pair_parameters():
    """Soft-term weights and right-hand ranges per ordered pair (i gives way to j)."""
    sc = get_scenario("ring-3")
    w = MPCWeights(right_hand_range=1.0, yield_range=0.6)
    rh = NMPCProblem(sc, [(0,), (1,), (2,)], weights=w).pair
    np.testing.assert_array_equal(rh[..., 0], 1 - np.eye(3))
    assert np.all(rh[..., 1] == 1.0)
    pr = NMPCProblem(sc, [(0,), (1,), (2,)], weights=w, coordination="priority",
                     priority=(0, 1, 1)).pair
    np.testing.assert_array_equal(pr[..., 0], [[0, 1, 1], [0, 0, 1], [0, 1, 0]])
    np.testing.assert_array_equal(pr[..., 1], [[1.0, 0.6, 0.6], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    # the range never falls below the soft distance
    short = NMPCProblem(sc, [(0,)], weights=MPCWeights(yield_range=0.1), coordination="priority")
    assert short.pair[0, 1, 1] == pytest.approx(sc.safety_distance + w.proximity_buffer)


@pytest.mark.parametrize(
    "coordination, priority, match",
    [("left-hand", None, "coordination"), ("priority", (0,), "priority"),
     ("priority", (0, float("nan")), "priority"), ("priority", "ab", "priority")],
)
def test_coordination_rejects(coordination, priority, match):
    with pytest.raises(ValueError, match=match):
        NMPCProblem(get_scenario("paper"), [(0,), (1,)], coordination=coordination,
                    priority=priority)


@pytest.mark.parametrize("centralized", [False, True])
def test_priority_keeps_the_soft_terms_against_higher_priority_only(centralized):
    """Robot 1 (right of way) ignores robot 0 in its soft cost; the hard distance binds both."""
    sc = get_scenario("paper").replace(obstacles=())
    w = MPCWeights(tracking=0, terminal=0, heading=0, effort=0, rate=0)
    groups = [(0, 1)] if centralized else [(0,), (1,)]
    world = _world(sc, [(-0.14, 0.0, 0.0), (0.14, 0.0, math.pi)])  # 0.28 m apart, head-on
    X = np.concatenate([_straight(0.0), _straight(0.0)])
    out = {}
    for coordination in ("right-hand", "priority"):
        prob = NMPCProblem(sc, groups, weights=w, coordination=coordination)
        prob.update(world)
        prob.fixed = prob.predict(np.zeros((2, 10, 2)))[..., :2]
        Xb = X[None, None] if centralized else X.reshape(2, 1, -1)
        F, G = prob.evaluate(Xb)
        out[coordination] = (F.reshape(2), G.reshape(2))
    (f_rh, g_rh), (f_pr, g_pr) = out["right-hand"], out["priority"]
    assert f_rh[0] > 0 and f_rh[1] > 0
    assert f_pr[0] == pytest.approx(f_rh[0]) and f_pr[1] == 0.0
    np.testing.assert_allclose(g_pr, g_rh)
    assert np.all(g_pr > 0)  # 0.28 m < the 0.30 m safety distance, for both robots


@pytest.mark.parametrize("gate", [0.0, 0.01])
def test_heading_line_of_sight_and_gate(gate):
    """Standing 0.05 m to the right of the reference: the heading target turns left by
    atan(0.05 / L), and the weight is w_head / (1 + (0.05 / gate)^2)."""
    sc = Scenario(leaders=(Lissajous(w0=0.2),), starts=((0.0, 0.0, 0.0),), max_steps=10)
    L, w_head = 0.03, 0.7
    w = MPCWeights(tracking=0, terminal=0, effort=0, rate=0, heading=w_head,
                   heading_lookahead=L, heading_gate=gate)
    prob = NMPCProblem(sc, [(0,)], weights=w)
    N = prob.horizon
    prob.ref = np.zeros((1, N, 4))
    prob.ref[..., 2] = 1.0  # the reference at the origin, moving along +x
    turn = math.atan2(0.05, L)
    weight = w_head / (1 + (0.05 / gate) ** 2) if gate else w_head
    still = np.zeros((1, 1, prob.n_dims))
    for theta, expected in ((turn, 0.0), (0.0, N * weight * (1 - math.cos(turn)))):
        prob.x0 = np.array([[0.0, -0.05, theta]])
        F, _ = prob.evaluate(still)
        assert F[0, 0, 0] == pytest.approx(expected, abs=1e-12)
    # without the look-ahead the target is the leader's direction
    prob = NMPCProblem(sc, [(0,)], weights=dataclasses.replace(w, heading_lookahead=0.0))
    prob.ref = np.zeros((1, N, 4))
    prob.ref[..., 2] = 1.0
    prob.x0 = np.array([[0.0, -0.05, 0.0]])
    assert prob.evaluate(still)[0][0, 0, 0] == pytest.approx(0.0, abs=1e-12)


def test_symmetric_coordination_has_no_side_rule_and_no_lanes():
    sc = get_scenario("paper")
    prob = NMPCProblem(sc, [(0,), (1,)], coordination="symmetric")
    np.testing.assert_array_equal(prob.pair[..., 0], 1 - np.eye(2))
    assert prob.prm[K.P_W_SIDE] == 0.0 and prob.weights.right_hand > 0
    times = np.linspace(70.0, 90.0, 21)  # the leaders meet head-on at t = 78.5 s
    plain = NMPCProblem(sc, [(0,), (1,)], coordination="right-hand")
    np.testing.assert_array_equal(prob._reference_at(times, np.zeros(2)),
                                  plain._reference_at(times, np.zeros(2)))


def test_hug_narrows_the_soft_zone_as_the_leader_comes_out():
    """Robot 0's soft zone beyond contact is margin + buffer while its leader is deep in the
    hard zone, margin + hug_buffer with the leader at the hard zone's edge, and full again at
    the soft zone's edge; a robot standing between the two radii pays the obstacle term only
    in the first case, and the hard limit (margin) never moves."""
    sc = Scenario(leaders=(Lissajous(w0=0.2),), starts=((-0.6, 0.0, 0.0),),
                  obstacles=(Obstacle(0.0, 0.0, 0.1),), max_steps=10)
    w = MPCWeights(tracking=0, terminal=0, heading=0, effort=0, rate=0, obstacle_hug=0.075,
                   hug_buffer=0.005)
    prob = NMPCProblem(sc, [(0,)], horizon=3, weights=w)
    H = 0.1 + sc.robot.radius + sc.obstacle_margin
    ref = np.zeros((1, 3, 4))
    ref[0, :, 2] = 1.0
    ref[0, :, 0] = [H - 0.1, H, H + w.obstacle_buffer]  # deep, at the hard edge, at the soft
    out = prob.hug(ref, prob.obst)
    assert out.shape == (1, 3, 4)
    np.testing.assert_array_equal(out[..., :3], prob.obst)
    m = sc.obstacle_margin
    np.testing.assert_allclose(out[0, :, 3], [m + w.obstacle_buffer, m + w.hug_buffer,
                                              m + w.obstacle_buffer], atol=1e-12)
    # the kernel reads the column: a robot standing at H + 0.01 (inside the full zone,
    # outside the narrow one)
    X = np.zeros((1, 1, prob.n_dims))
    prob.x0 = np.array([[0.0, H + 0.01, 0.0]])
    costs = []
    for depth in (0.1, 0.0):
        z = out.copy()
        z[0, :, 3] = out[0, 0 if depth else 1, 3]
        prob.obst = z
        F, G = prob.evaluate(X)
        assert G[0, 0, 0] == 0.0
        costs.append(F[0, 0, 0])
    assert costs[0] == pytest.approx(3 * w.obstacle * (w.obstacle_buffer - 0.01) ** 2)
    assert costs[1] == 0.0
    with pytest.raises(ValueError, match=r"MPCWeights.hug_buffer must be in \[0, "):
        MPCWeights(hug_buffer=0.05)


def test_hug_off_keeps_three_columns():
    sc = get_scenario("paper")
    prob = NMPCProblem(sc, [(0,), (1,)], weights=MPCWeights(obstacle_hug=0.0))
    prob.update(_world(sc, [tuple(p) for p in sc.starts], t=0.0))
    assert prob.obst.shape[2] == 3
    on = NMPCProblem(sc, [(0,), (1,)])
    on.update(_world(sc, [tuple(p) for p in sc.starts], t=0.0))
    assert on.obst.shape[2] == 3 + sc.n_robots


# --- skipped far terms ---------------------------------------------------------------------------
def test_far_obstacles_and_pairs_skipped_exactly():
    """The kernel's travel bound skips only terms that are zero: its obstacle and pair sums
    equal a direct sum over every obstacle, pair and step of the candidates' positions."""
    sc = get_scenario("suite:v1/test/16")
    n = sc.n_robots
    w = MPCWeights(tracking=0, terminal=0, heading=0, effort=0, rate=0, right_hand=0)
    prob = NMPCProblem(sc, [tuple(range(n))], weights=w, coordination="symmetric")
    rng = np.random.default_rng(3)
    # robots on a line at spacings around the bound (2 * vmax * N * dt + range)
    xs = np.cumsum(rng.uniform(0.3, 4.0, n))
    prob.update(_world(sc, [(x, 0.1 * k, rng.uniform(-3, 3)) for k, x in enumerate(xs)]))
    obst = np.ascontiguousarray(np.zeros((8, prob.obst.shape[1], 3)))
    obst[:, :, 0] = rng.uniform(xs[0] - 2.0, xs[-1] + 2.0, 8)[:, None]
    obst[:, :, 1] = rng.uniform(-1.5, 1.5, 8)[:, None]
    obst[:, :, 2] = 0.2
    prob.obst = obst
    X = rng.uniform(prob.lower, prob.upper, (1, 200, prob.n_dims))
    prob.repair(X)
    X[0, 100:] *= 2.5  # unrepaired candidates travel farther: the bound still holds
    F, G = prob.evaluate(X)
    plans = prob.expand(X[0])  # (P, n, N, 2)
    P, N = plans.shape[0], plans.shape[2]
    pos = K.rollout(np.tile(prob.x0, (P, 1)), plans.reshape(P * n, N, 2),
                    sc.robot.wheel_base, sc.dt).reshape(P, n, N, 3)[..., :2]
    prm = prob.prm
    d = np.linalg.norm(pos[:, :, None] - obst[None, None, :, :, :2], axis=-1)  # (P, n, M, N)
    rs = obst[None, None, :, :, 2] + prm[K.P_R_OBS]
    rh = obst[None, None, :, :, 2] + prm[K.P_H_OBS]
    obs = np.where(d < rs, (rs - d) ** 2, 0.0).sum(axis=(2, 3))
    hard = np.where((d < rs) & (d < rh), rh - d, 0.0).sum(axis=(2, 3))
    dp = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)  # (P, n, n, N)
    rng_ = prob.pair[None, :, :, 1, None]
    inside = (dp < rng_) & (dp < prm[K.P_D_PROX]) & ~np.eye(n, dtype=bool)[None, :, :, None]
    prox = np.where(inside, (prm[K.P_D_PROX] - dp) ** 2, 0.0)
    prox = (prob.pair[None, :, :, 0] * prox.sum(axis=3)).sum(axis=2)
    hard += np.where(inside & (dp < prm[K.P_D_HARD]), prm[K.P_D_HARD] - dp, 0.0).sum(axis=(2, 3))
    assert obs.max() > 0 and prox.max() > 0 and (obs == 0).any() and (prox == 0).any()
    np.testing.assert_allclose(F[0], prm[K.P_W_OBS] * obs + prm[K.P_W_PROX] * prox,
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(G[0], hard, rtol=1e-9, atol=1e-12)


def _circle_world(obstacle_x: float, horizon: int = 10, **weights):
    """A leader on the unit circle (ccw, 0.1 m/s, at angle 0 at t = 7.5 s) and one obstacle
    of radius 0.1 at (obstacle_x, 0) on or just inside its path."""
    sc = Scenario(leaders=(Lissajous(w0=0.1, ax=1.0, ay=1.0, ratio=1.0, phase=-0.75),),
                  starts=((0.0, -1.0, 0.0),), obstacles=(Obstacle(obstacle_x, 0.0, 0.1),),
                  max_steps=200)
    prob = NMPCProblem(sc, [(0,)], horizon=horizon,
                       weights=MPCWeights(detour=1.0, **weights))
    R = 0.1 + sc.robot.radius + sc.obstacle_margin + prob.weights.obstacle_buffer
    return sc, prob, R, np.array([-0.75])


def test_detour_arc_goes_round_the_zone_at_the_leaders_pace():
    """The leader passes 0.1 m outside the obstacle's centre: over its whole passage the moved
    reference runs on the zone's edge, on the outer arc (through the deepest point's side),
    its angle round the centre moving with the leader's progress, from where the leader
    enters to where it leaves (``arc_follow = 0``: the even pace)."""
    sc, prob, R, ph = _circle_world(0.9, arc_follow=0.0)
    c = np.array([0.9, 0.0])
    # the leader enters at cos(th) = (1.81 - R^2) / 1.8 and leaves symmetrically
    th = math.acos((1.81 - R * R) / 1.8)
    t_in, t_out = 7.5 - th / 0.1, 7.5 + th / 0.1
    ang_in = math.degrees(math.atan2(-math.sin(th), math.cos(th) - 0.9))
    seen = []
    for t in np.arange(round(t_in) - 1.0, round(t_out) + 1.0, 0.5):
        ref = prob._reference(t, ph)
        out = prob.detour(ref, np.array([[0.0, -1.0, 0.0]]), prob.obst, time=t, phases=ph)
        times = t + sc.dt * np.arange(1, prob.horizon + 1)
        inside = np.hypot(ref[0, :, 0] - c[0], ref[0, :, 1] - c[1]) < R
        np.testing.assert_array_equal(out[0, ~inside, :2], ref[0, ~inside, :2])
        if not inside.any():
            continue
        rel = out[0, inside, :2] - c
        np.testing.assert_allclose(np.hypot(rel[:, 0], rel[:, 1]), R, atol=1e-12)
        ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
        s = (times[inside] - t_in) / (t_out - t_in)  # constant speed: progress = time
        np.testing.assert_allclose(ang, ang_in + s * (-2 * ang_in), atol=4.0)
        assert np.all(rel[:, 0] > 0)  # the outer arc
        assert np.all(np.diff(ang) > 0)  # round it, forwards
        seen.append(ang)
    assert len(seen) >= 8


@pytest.mark.parametrize("robot_x,outer", [(1.15, True), (0.8, False)])
def test_detour_arc_through_the_centre_takes_the_robots_side_and_keeps_it(robot_x, outer):
    """The leader's path runs through the obstacle's centre: the arc is on the side of the
    chord the robot is on when the passage first comes into the horizon, and stays there
    when the robot then crosses to the other side."""
    sc, prob, R, ph = _circle_world(1.0)
    c = np.array([1.0, 0.0])
    t = 5.5
    sides = []
    for x in (robot_x, 2.0 - robot_x):  # then the mirror position across the path
        ref = prob._reference(t, ph)
        out = prob.detour(ref, np.array([[x, -0.3, 1.57]]), prob.obst, time=t, phases=ph)
        inside = np.hypot(ref[0, :, 0] - c[0], ref[0, :, 1] - c[1]) < R
        assert inside.any()
        rel = out[0, inside, :2] - c
        np.testing.assert_allclose(np.hypot(rel[:, 0], rel[:, 1]), R, atol=1e-12)
        sides.append(bool(np.all(rel[:, 0] > -0.05)))  # the outer arc passes x > 1
        t += 0.1
    assert sides == [outer, outer]
    # a new episode (time going back) forgets the choice
    prob.detour(prob._reference(0.0, ph), np.array([[0.0, -1.0, 0.0]]), prob.obst, time=0.0,
                phases=ph)
    assert prob._arc_sides == {}


def _arc_angles(prob, sc, ph, c, times, x0=None):
    """Angle round ``c`` of the first moved reference point of robot 0 at each time (NaN where
    its reference is not moved), and the leader's angle."""
    arc, lead = [], []
    for t in times:
        ref = prob._reference(t, ph)
        pose = np.column_stack([ref[:, 0, :2], np.zeros(len(ref))]) if x0 is None else x0
        out = prob.detour(ref, pose, prob.obst, time=t, phases=ph)
        moved = not np.array_equal(out[0, 0, :2], ref[0, 0, :2])
        rel, rl = out[0, 0, :2] - c, ref[0, 0, :2] - c
        arc.append(math.atan2(rel[1], rel[0]) if moved else math.nan)
        lead.append(math.atan2(rl[1], rl[0]))
    return np.array(arc), np.array(lead)


def test_detour_arc_follows_the_leaders_angle_on_a_lobe():
    """A leader that runs into the zone, turns and comes back out next to where it entered
    (the tip of a thin ellipse): with ``arc_follow`` the arc stays nearer the leader over the
    passage than at the even pace, on the zone's edge, and still starts and ends where the
    leader crosses the edge."""
    sc = Scenario(leaders=(Lissajous(w0=0.05, ax=1.0, ay=0.02, ratio=1.0, phase=-1.5),),
                  starts=((0.6, 0.0, 0.0),), obstacles=(Obstacle(0.85, 0.12, 0.1),),
                  max_steps=700)
    c = np.array([0.85, 0.12])
    ph = np.array([-1.5])
    times = np.arange(5.0, 55.0, 0.1)
    lead_pos = reference(sc.leaders, times[:, None] + sc.dt)[0][:, 0]
    gap = {}
    for follow in (0.0, 0.5):
        prob = NMPCProblem(sc, [(0,)], horizon=10,
                           weights=MPCWeights(detour=1.0, arc_follow=follow,
                                              arc_follow_lobe=0.0, arc_follow_min_s=0.0))
        R = 0.1 + sc.robot.radius + sc.obstacle_margin + prob.weights.obstacle_buffer
        arc, lead = _arc_angles(prob, sc, ph, c, times)
        on = ~np.isnan(arc)
        assert on.sum() > 200
        first, last = np.flatnonzero(on)[[0, -1]]
        # the ends stay where the leader crosses the edge (within a step's progress)
        assert abs(np.angle(np.exp(1j * (arc[first] - lead[first - 1])))) < 0.05
        assert abs(np.angle(np.exp(1j * (arc[last] - lead[last + 1])))) < 0.05
        pts = c + R * np.column_stack([np.cos(arc[on]), np.sin(arc[on])])
        gap[follow] = float(np.mean(np.sum((pts - lead_pos[on]) ** 2, axis=1)))
        ref = prob._reference(30.0, ph)
        out = prob.detour(ref, np.array([[0.6, 0.0, 0.0]]), prob.obst, time=30.0, phases=ph)
        np.testing.assert_allclose(np.hypot(*(out[0, :, :2] - c).T), R, atol=1e-12)
    assert gap[0.5] < 0.7 * gap[0.0]


def _lobe_world(**weights):
    """A thin ellipse whose tip turns inside an obstacle's soft zone: the leader enters the
    zone, goes round inside it and leaves near where it came in (a slow lobe, 25 s), so the
    arc between the two crossings is the short one and the even pace hardly moves."""
    sc = Scenario(leaders=(Lissajous(w0=0.05, ax=1.0, ay=0.1, ratio=1.0, phase=-1.5),),
                  starts=((0.0, 0.0, 0.0),), obstacles=(Obstacle(1.05, 0.1, 0.1),),
                  max_steps=700)
    return sc, NMPCProblem(sc, [(0,)], horizon=10, weights=MPCWeights(detour=1.0, **weights))


def _detours(sc: Scenario, prob: NMPCProblem, times: np.ndarray) -> np.ndarray:
    """``(T, N, 4)``: robot 0's detoured reference at ``times`` (robot on its leader)."""
    ph = np.array([lead.phase for lead in sc.leaders])
    out = []
    for t in times:
        ref = prob._reference(t, ph)
        pose = np.column_stack([ref[:, 0, :2], np.zeros(len(ref))])
        out.append(prob.detour(ref, pose, prob.obst, time=t, phases=ph)[0])
    return np.array(out)


def test_arc_follow_gates_keep_the_even_pace_outside_slow_lobes():
    """``arc_follow_lobe`` and ``arc_follow_min_s`` gate the follow per passage: a slow lobe
    whose even arc is short against the leader's path in the zone follows the leader's angle
    (the same arc as without a gate), a passage shorter than ``arc_follow_min_s`` or one whose
    arc is not short against the path (a leader passing round the edge) keeps the even pace
    bit for bit; with ``arc_follow = 0`` the gates change nothing."""
    times = np.arange(10.0, 56.0, 0.2)
    sc, even = _lobe_world(arc_follow=0.0)
    base = _detours(sc, even, times)
    path = reference(sc.leaders, times[:, None] + sc.dt)[0][:, 0]
    c = np.array([sc.obstacles[0].x, sc.obstacles[0].y])
    on = np.hypot(*(path - c).T) < 0.1 + sc.robot.radius + sc.obstacle_margin + 0.03
    assert 100 < on.sum() < 150  # a passage of 20-30 s
    ungated = {"arc_follow_lobe": 0.0, "arc_follow_min_s": 0.0}
    follow = _detours(*_lobe_world(arc_follow=0.5, **ungated), times)
    gated = _detours(*_lobe_world(arc_follow=0.5, arc_follow_lobe=0.5,
                                          arc_follow_min_s=5.0), times)
    np.testing.assert_array_equal(gated, follow)  # the lobe passes both gates
    assert np.max(np.abs(follow[:, 0, :2] - base[:, 0, :2])) > 0.02
    # the follow moves the arc nearer the leader
    gap = [np.mean(np.sum((d[on, 0, :2] - path[on]) ** 2, axis=1)) for d in (base, follow)]
    assert gap[1] < 0.7 * gap[0]
    # the defaults (0.5, 5 s) let it through too
    np.testing.assert_array_equal(_detours(*_lobe_world(arc_follow=0.5), times), follow)
    for w in ({"arc_follow_min_s": 30.0}, {"arc_follow_lobe": 0.02}):
        np.testing.assert_array_equal(
            _detours(*_lobe_world(arc_follow=0.5, **{**ungated, **w}), times), base)
    for w in ({"arc_follow_min_s": 5.0}, {"arc_follow_lobe": 0.5}, ungated):
        np.testing.assert_array_equal(
            _detours(*_lobe_world(arc_follow=0.0, **w), times), base)
    # the leader on the unit circle passing 0.1 m outside the obstacle's centre: the even arc
    # is as long as its path in the zone, so the lobe gate keeps the even pace
    t2 = np.arange(3.0, 12.0, 0.1)
    sc2, p_even, _, _ = _circle_world(0.9, arc_follow=0.0)
    _, p_follow, _, _ = _circle_world(0.9, arc_follow=0.5, **ungated)
    _, p_gated, _, _ = _circle_world(0.9, arc_follow=0.5, arc_follow_lobe=0.5,
                                     arc_follow_min_s=0.0)
    even2, follow2 = _detours(sc2, p_even, t2), _detours(sc2, p_follow, t2)
    assert np.max(np.abs(follow2 - even2)) > 1e-3
    np.testing.assert_array_equal(_detours(sc2, p_gated, t2), even2)


@pytest.mark.parametrize("field", ["arc_follow_lobe", "arc_follow_min_s"])
def test_arc_follow_gates_are_validated(field):
    with pytest.raises(ValueError, match=rf"MPCWeights.{field} must be >= 0, got -0.5"):
        MPCWeights(**{field: -0.5})
    with pytest.raises(ValueError, match=rf"MPCWeights.{field} must be a finite number"):
        MPCWeights(**{field: math.inf})


def test_detour_static_lookup_equals_the_window_scan():
    """The passages through static zones are looked up from a table made once per episode;
    the result is bit for bit that of scanning the leaders' window every step (the route of
    moving obstacles)."""
    sc = Scenario(leaders=(Lissajous(w0=0.1, ax=1.0, ay=1.0, ratio=1.0),
                           Lissajous(w0=0.08, ax=1.2, ay=0.8, ratio=1.0, phase=1.0),
                           Lissajous(w0=0.05, ax=1.0, ay=1.0, ratio=2.0, phase=2.0)),
                  starts=((1.0, -0.4, 1.57), (0.65, 0.67, 2.3), (-0.4, -0.75, 0.0)),
                  obstacles=(Obstacle(0.9, 0.05, 0.1), Obstacle(0.0, 0.8, 0.1),
                             Obstacle(-0.95, 0.0, 0.08)), max_steps=300)
    rng = np.random.default_rng(3)
    ph = np.array([lead.phase for lead in sc.leaders]) + rng.normal(0.0, 0.2, sc.n_robots)
    probs = [NMPCProblem(sc, [(i,) for i in range(sc.n_robots)], horizon=10) for _ in "ab"]
    probs[1]._motion.static = False  # scan the window, with the obstacles' centres from states
    arcs = 0
    for step in range(sc.max_steps):
        t = step * sc.dt
        ref = probs[0]._reference(t, ph)
        x0 = np.column_stack([ref[:, 0, :2] + rng.normal(0.0, 0.1, (sc.n_robots, 2)),
                              np.zeros(sc.n_robots)])
        a, b = (p.detour(ref, x0, p.hug(ref, p.obst), time=t, phases=ph) for p in probs)
        np.testing.assert_array_equal(a, b)
        arcs = max(arcs, len(probs[0]._arc_sides))
    assert arcs >= 2


def test_follow_angle_keeps_the_even_pace_for_radial_motion():
    """A leader running straight in to the centre and out the other side keeps its angle (and
    jumps at the centre): the arc keeps its even pace there (offsets 0), while a leader that
    goes round inside the zone pulls the arc towards its angle, with the ends fixed."""
    from agents.mpc.problem import _follow_angle

    R, L = 0.25, 81
    s = np.linspace(-R, R, L)
    radial = np.column_stack([s, np.zeros(L)])  # in from the left, out to the right
    th = np.pi - np.pi * np.linspace(0.0, 1.0, L)  # even pace over the top
    np.testing.assert_allclose(_follow_angle(th, radial, R, 5.0), 0.0, atol=1e-9)
    ang = np.linspace(np.pi, np.pi / 2, L)  # going round at 0.6 R, a quarter turn
    inside = 0.6 * R * np.column_stack([np.cos(ang), np.sin(ang)])
    inside[0], inside[-1] = R * np.array([-1.0, 0.0]), R * np.array([0.0, 1.0])
    held = np.full(L, np.pi)  # an arc held at the entry angle
    d = _follow_angle(held, inside, R, 5.0)
    assert d[0] == 0.0 and d[-1] == 0.0
    mid = L // 2
    assert -0.25 * np.pi < d[mid] < -0.1  # towards the leader's angle (clockwise)


def _room_problem(third, side_room=0.35):
    """Robot 0 gives way to robot 1 coming head-on along x; robot 2 at ``third``."""
    sc = get_scenario("ring-3").replace(obstacles=())
    prob = NMPCProblem(sc, [(0,), (1,), (2,)], coordination="priority", priority=(0, 2, 1),
                       weights=MPCWeights(side_room=side_room))
    prob.update(_world(sc, [(-0.25, 0.0, 0.0), (0.25, 0.0, math.pi), (*third, 0.0)]))
    prob.lead_dir = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    prob.ref_speed[:] = 0.2
    return prob


@pytest.mark.parametrize("third, side", [((-0.25, -0.35), -1.0), ((-0.25, 0.35), 1.0),
                                         ((-3.0, 0.0), 1.0)])
def test_room_sides_turn_a_blocked_yielding_robot_to_the_free_side(third, side):
    """Robot 0 keeps right of oncoming robot 1 (+1) unless a robot beside it on its right
    takes the room; then it passes on the left (-1) and keeps that choice while in range."""
    prob = _room_problem(third)
    pos = prob.x0[:, :2]
    prob.set_sides(pos)
    assert prob.pair[0, 1, 2] == side
    assert prob.pair[1, 0, 2] == 1.0  # robot 1 (right of way) is not turned
    # the choice holds although the third robot has gone
    prob.x0[2, :2] = (-3.0, 0.0)
    prob.set_sides(prob.x0[:, :2])
    assert prob.pair[0, 1, 2] == side
    prob.forget()
    prob.set_sides(prob.x0[:, :2])
    assert prob.pair[0, 1, 2] == 1.0


@pytest.mark.parametrize(
    ("name", "expected"),
    [("pso", 0.35), ("ipopt", 0.35), ("mopso", 0.0), ("ws", 0.0), ("ipopt-central", 0.0),
     ("pso:paper", 0.0), ("mopso:paper", 0.0), ("ws:paper", 0.0)],
)
def test_side_room_none_takes_each_controllers_default(name, expected):
    """``side_room=None`` (the default) resolves per controller, also in weights a user passes,
    so weights chosen for one controller do not turn the rule on for another; a number is kept."""
    import agents

    for weights in (None, MPCWeights(tracking=2.0)):
        ctrl = agents.make(name, scenario="paper", weights=weights)
        assert ctrl.problem.weights.side_room == expected
    assert agents.make(name, scenario="paper",
                       weights=MPCWeights(side_room=0.2)).problem.weights.side_room == 0.2
    assert NMPCProblem(get_scenario("paper"), [(0,), (1,)]).weights.side_room == 0.0


@pytest.mark.parametrize(
    ("name", "expected"),
    [("pso", 0.5), ("ipopt", 0.5), ("mopso", 0.0), ("ws", 0.5), ("ipopt-central", 0.5),
     ("pso:paper", 0.0), ("mopso:paper", 0.0), ("ws:paper", 0.0)],
)
def test_arc_follow_none_takes_each_controllers_default(name, expected):
    """``arc_follow=None`` (the default) resolves per controller (PSO-NMPC, WS-MOMPC and their
    IPOPT twins follow slow lobes, MOPSO-NMPC and the paper variants do not), also in weights
    a user passes; a number is kept, and a bare problem keeps the even pace."""
    import agents

    for weights in (None, MPCWeights(tracking=2.0)):
        ctrl = agents.make(name, scenario="paper", weights=weights)
        assert ctrl.problem.weights.arc_follow == expected
    assert agents.make(name, scenario="paper",
                       weights=MPCWeights(arc_follow=0.2)).problem.weights.arc_follow == 0.2
    assert NMPCProblem(get_scenario("paper"), [(0,), (1,)]).weights.arc_follow == 0.0


@pytest.mark.parametrize("bad", [-0.1, math.inf, "0.3", True])
def test_side_room_bad_values_name_the_field(bad):
    with pytest.raises(ValueError, match=r"MPCWeights\.side_room"):
        MPCWeights(side_room=bad)


def test_room_sides_off_and_with_an_obstacle():
    """side_room = 0 keeps :meth:`sides`; an obstacle's soft zone on the right blocks too."""
    off = _room_problem((-0.25, -0.35), side_room=0.0)
    off.set_sides(off.x0[:, :2])
    assert off.pair[0, 1, 2] == 1.0
    sc = get_scenario("ring-3").replace(obstacles=(Obstacle(x=-0.25, y=-0.4, radius=0.05),))
    prob = NMPCProblem(sc, [(0,), (1,), (2,)], coordination="priority", priority=(0, 2, 1),
                       weights=MPCWeights(side_room=0.35, obstacle_hug=0.0))
    prob.update(_world(sc, [(-0.25, 0.0, 0.0), (0.25, 0.0, math.pi), (-3.0, 0.0, 0.0)]))
    prob.lead_dir = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    prob.ref_speed[:] = 0.2
    prob.set_sides(prob.x0[:, :2])
    assert prob.pair[0, 1, 2] == -1.0


# --- pair_shrink and head_on_lanes ------------------------------------------------------------
@pytest.mark.parametrize("name", ["pair_shrink", "head_on_lanes"])
@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), "0.5", True])
def test_pair_options_bad_values_name_the_field(name, bad):
    with pytest.raises(ValueError, match=f"MPCWeights.{name}"):
        MPCWeights(**{name: bad})
    if name == "pair_shrink":
        with pytest.raises(ValueError, match="MPCWeights.pair_shrink must be a finite number,"):
            MPCWeights(pair_shrink=None)


@pytest.mark.parametrize(
    ("name", "expected"),
    [("mopso", 1.0), ("pso", 0.0), ("ipopt", 0.0), ("ws", 0.0), ("ipopt-central", 0.0),
     ("pso:paper", 0.0), ("mopso:paper", 0.0), ("ws:paper", 0.0)],
)
def test_head_on_lanes_none_takes_each_controllers_default(name, expected):
    """``head_on_lanes=None`` resolves per controller (MOPSO-NMPC: HEAD_ON_LANES), also in
    weights a user passes; a number is kept; a bare problem leaves it off."""
    import agents
    from agents.mpc.problem import HEAD_ON_LANES

    assert HEAD_ON_LANES == 1.0
    for weights in (None, MPCWeights(tracking=2.0)):
        ctrl = agents.make(name, scenario="paper", weights=weights)
        assert ctrl.problem.weights.head_on_lanes == expected
        assert ctrl.problem.weights.side_room is not None
    assert agents.make(name, scenario="paper",
                       weights=MPCWeights(head_on_lanes=0.5)).problem.weights.head_on_lanes == 0.5
    assert NMPCProblem(get_scenario("paper"), [(0,), (1,)]).weights.head_on_lanes == 0.0


def _pair_cost(shrink, gap, dist):
    """Robot 0's proximity cost against robot 1 standing ``dist`` away, references ``gap`` apart."""
    sc = get_scenario("paper").replace(obstacles=())
    w = MPCWeights(tracking=0, terminal=0, heading=0, effort=0, rate=0, right_hand=0,
                   pair_shrink=shrink)
    prob = NMPCProblem(sc, [(0,)], weights=w, coordination="symmetric")
    prob.update(_world(sc, [(0.0, 0.0, 0.0), (dist, 0.0, math.pi)]))
    prob.ref[0, :, :] = [0.0, 0.0, 1.0, 0.0]
    prob.ref[1, :, :] = [gap, 0.0, 1.0, 0.0]
    prob.fixed = np.tile([dist, 0.0], (2, 10, 1))
    F, G = prob.evaluate(np.zeros((1, 1, prob.n_dims)))  # robot 0 stands still
    return float(F[0, 0, 0]), float(G[0, 0, 0])


def test_pair_shrink_keeps_only_the_margin_the_references_leave():
    sc = get_scenario("paper")
    d_soft = sc.safety_distance + MPCWeights().proximity_buffer
    w_prox, N = MPCWeights().proximity, 10
    dist = sc.safety_distance + 0.01  # inside the soft zone, outside the hard one
    full = w_prox * N * (d_soft - dist) ** 2
    # references far apart: the soft distance holds whatever the option
    for shrink in (0.0, 0.5, 1.0):
        assert _pair_cost(shrink, 1.0, dist)[0] == pytest.approx(full, rel=1e-9)
    # references closer than the safety distance: the whole buffer goes, half of it at 0.5
    assert _pair_cost(0.0, 0.2, dist)[0] == pytest.approx(full, rel=1e-9)
    assert _pair_cost(1.0, 0.2, dist)[0] == 0.0
    half = d_soft - 0.5 * (d_soft - sc.safety_distance)
    assert _pair_cost(0.5, 0.2, dist)[0] == pytest.approx(w_prox * N * (half - dist) ** 2)
    # references between the two distances: the soft distance shrinks to their separation
    gap = sc.safety_distance + 0.03
    assert _pair_cost(1.0, gap, dist)[0] == pytest.approx(w_prox * N * (gap - dist) ** 2)
    # the soft distance never goes below the hard one, which never shrinks
    inside = sc.safety_distance - 0.05
    F, G = _pair_cost(1.0, 0.2, inside)
    assert G == pytest.approx(N * 0.05)
    assert F == pytest.approx(w_prox * N * 0.05**2)


def _head_on_refs(prob, lat, third=None):
    """Two leaders 1 m/s towards each other on parallel lines ``lat`` apart, meeting at step 30
    near the origin; ``third``: a third leader standing there, else none."""
    x = 0.1 * np.arange(60)
    n = prob.scenario.n_robots
    ref = np.zeros((n, 60, 4))
    ref[:, :, 0], ref[:, :, 1], ref[:, :, 2] = 50.0, 50.0, 1.0  # far away
    ref[0, :, 0], ref[0, :, 1] = -3.0 + x, 0.0
    ref[1, :, 0], ref[1, :, 1], ref[1, :, 2] = 3.0 - x, lat, -1.0
    if third is not None:
        ref[2, :, :2] = third
    vel = np.zeros((n, 60, 2))
    vel[0, :, 0], vel[1, :, 0] = 1.0, -1.0
    return prob._lane_offsets(ref, vel, times=0.1 * np.arange(60))


def _lanes_scenario(n=2, obstacle_y=None):
    sc = get_scenario("paper")
    leaders = tuple(sc.leaders) + tuple(
        dataclasses.replace(sc.leaders[0], cx=50.0 + k) for k in range(n - 2))
    starts = tuple(sc.starts) + tuple((50.0 + k, 50.0, 0.0) for k in range(n - 2))
    obst = () if obstacle_y is None else (Obstacle(x=0.0, y=obstacle_y, radius=0.1),)
    return sc.replace(leaders=leaders, starts=starts, obstacles=obst)


@pytest.mark.parametrize("frac", [0.5, 1.0])
def test_head_on_lanes_shift_only_where_a_third_body_leaves_no_room(frac):
    """Under "priority", leaders that meet within the safety distance next to an obstacle's
    zone or a third leader shift apart by ``frac`` of the lanes' shift (both of them, as under
    "lanes"); in the open, or where the leaders pass wider, they do not."""
    sc = _lanes_scenario(obstacle_y=-0.45)  # the soft zone's edge 0.19 m from the meeting
    lanes = _head_on_refs(NMPCProblem(sc, [(0,), (1,)], coordination="lanes"), 0.1)
    prob = NMPCProblem(sc, [(0,), (1,)], coordination="priority",
                       weights=MPCWeights(head_on_lanes=frac))
    np.testing.assert_allclose(_head_on_refs(prob, 0.1), frac * lanes, rtol=1e-12)
    assert abs(lanes[0, 30, 1]) > 0.1 and np.sign(lanes[0, 30, 1]) == -1  # to the right
    wide = sc.safety_distance + 0.02
    assert np.all(_head_on_refs(prob, wide) == 0.0)
    # the obstacle farther away: room to give way, no shift
    far = NMPCProblem(_lanes_scenario(obstacle_y=-0.9), [(0,), (1,)], coordination="priority",
                      weights=MPCWeights(head_on_lanes=frac))
    assert np.all(_head_on_refs(far, 0.1) == 0.0)
    # a third leader 0.5 m beside the meeting point (within twice the soft distance) crowds it
    sc3 = _lanes_scenario(n=3)
    prob3 = NMPCProblem(sc3, [(0,), (1,), (2,)], coordination="priority",
                        weights=MPCWeights(head_on_lanes=frac))
    assert np.all(_head_on_refs(prob3, 0.1) == 0.0)  # the third leader far away
    near = _head_on_refs(prob3, 0.1, third=(0.0, -0.5))
    assert abs(near[0, 30, 1]) == pytest.approx(frac * abs(lanes[0, 30, 1]))
    assert np.all(_head_on_refs(prob3, 0.1, third=(0.0, -0.9)) == 0.0)
    # off by default, and then the priority references are the leaders' (no lane shift, as
    # under "symmetric", which never shifts)
    t = sc.dt * np.arange(1, 200)
    ph = np.array([lead.phase for lead in sc.leaders])
    plain = NMPCProblem(sc, [(0,), (1,)], coordination="priority")._reference_at(t, ph)
    leaders = NMPCProblem(sc, [(0,), (1,)], coordination="symmetric")._reference_at(t, ph)
    np.testing.assert_array_equal(plain, leaders)
