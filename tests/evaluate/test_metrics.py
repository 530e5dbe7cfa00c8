"""Metrics on hand-made trajectories with known answers."""

import io
import math

import numpy as np
import pytest

from robotenv import metrics
from robotenv.metrics import Episode
from robotenv.scenario import Lissajous, Obstacle, Scenario, get_scenario

DT = 0.1


def one_robot(**kw) -> Scenario:
    return Scenario(name="one", leaders=(Lissajous(w0=0.2),), starts=((0.0, 0.0, 0.0),),
                    dt=DT, max_steps=10, **kw)


def two_robots(**kw) -> Scenario:
    return Scenario(
        name="two", leaders=(Lissajous(w0=0.2), Lissajous(w0=0.2, phase=math.pi)),
        starts=((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)), dt=DT, max_steps=10, **kw,
    )


def episode(sc, poses, wheels=None, **kw) -> Episode:
    poses = np.asarray(poses, float)
    if wheels is None:
        wheels = np.zeros((poses.shape[0] - 1, poses.shape[1], 2))
    return Episode.from_trajectory(sc, poses, wheels, **kw)


def still_poses(t_steps, xy):
    """Robots standing at fixed points: (T + 1, n, 3)."""
    xy = np.asarray(xy, float)
    p = np.zeros((t_steps + 1, len(xy), 3))
    p[..., :2] = xy
    return p


# --- tracking ------------------------------------------------------------------------------
def test_constant_offset_gives_that_rmse_and_max():
    sc = one_robot()
    ep = episode(sc, still_poses(10, [(3.0, 4.0)]), references=np.zeros((11, 1, 2)))
    np.testing.assert_allclose(metrics.tracking_rmse(ep), [5.0])
    np.testing.assert_allclose(metrics.max_tracking_error(ep, after=0.5), [5.0])


def test_settled_rmse_ignores_the_transient():
    sc = one_robot()
    poses = still_poses(10, [(0.0, 0.0)])
    refs = np.zeros((11, 1, 2))
    refs[:5, 0, 0] = 1.0  # error 1 m at t = 0.0 .. 0.4, then 0
    ep = episode(sc, poses, references=refs)
    # whole episode: samples k = 1..10, four of which have error 1
    np.testing.assert_allclose(metrics.tracking_rmse(ep), [math.sqrt(4 / 10)])
    np.testing.assert_allclose(metrics.tracking_rmse(ep, after=0.5), [0.0])
    np.testing.assert_allclose(metrics.max_tracking_error(ep, after=0.4), [1.0])
    # default settling: 10 % of 1 s = 0.1 s
    assert metrics.resolve_settling_time(ep) == pytest.approx(0.1)
    assert metrics.resolve_settling_time(ep, 2.0) == 2.0
    with pytest.raises(ValueError, match="settling_time"):
        metrics.resolve_settling_time(ep, -1.0)
    # nothing after the end: NaN, not an error
    assert np.isnan(metrics.tracking_rmse(ep, after=5.0)).all()


def test_perfect_tracking_has_zero_error():
    sc = get_scenario("paper-fast").replace(max_steps=50)
    from robotenv.leaders import reference

    refs, _, heading = reference(sc.leaders, (DT * np.arange(51))[:, None])
    poses = np.concatenate([refs, heading[..., None]], axis=-1)
    ep = episode(sc, poses)
    np.testing.assert_allclose(metrics.tracking_errors(ep), 0.0, atol=1e-12)
    np.testing.assert_allclose(metrics.path_deviation(ep), 0.0, atol=1e-3)


# --- safety --------------------------------------------------------------------------------
def test_robot_collisions_and_near_misses_are_counted_as_events():
    sc = two_robots()  # radius 0.08 (contact below 0.16 m), safety distance 0.30 m
    gaps = [1.0, 0.2, 0.1, 0.1, 0.2, 1.0, 0.25, 1.0, 0.1, 1.0, 1.0]
    poses = np.zeros((11, 2, 3))
    poses[:, 1, 0] = gaps
    ep = episode(sc, poses)
    # contact runs: k = 2..3 and k = 8; the run 1..4 below 0.3 touched, so it is no near miss
    assert metrics.collisions(ep) == {"robot": 2, "obstacle": 0, "total": 2}
    assert metrics.near_misses(ep) == {"robot": 1, "obstacle": 0, "total": 1}
    np.testing.assert_allclose(metrics.min_robot_distance(ep), [0.1, 0.1])
    assert np.isinf(metrics.min_obstacle_clearance(ep)).all()


def test_obstacle_contacts_and_clearance():
    sc = one_robot(obstacles=(Obstacle(5.0, 0.0, 0.5),), obstacle_margin=0.05)
    # air gap = x_obstacle - x - 0.5 - 0.08
    gap = np.array([1.0, 0.03, -0.02, 0.03, 1.0, 0.04, 1.0, -0.1, -0.1, 1.0, 1.0])
    poses = still_poses(10, [(0.0, 0.0)])
    poses[:, 0, 0] = 5.0 - 0.58 - gap
    ep = episode(sc, poses)
    np.testing.assert_allclose(metrics.min_obstacle_clearance(ep), [-0.1])
    # contacts: k = 2 and k = 7..8; near misses (gap < 0.05 without contact): k = 5 only
    assert metrics.collisions(ep) == {"robot": 0, "obstacle": 2, "total": 2}
    assert metrics.near_misses(ep) == {"robot": 0, "obstacle": 1, "total": 1}


def test_collisions_agree_with_env_flags():
    from harness.runner import run_episode

    ep = run_episode("tracker", "paper-fast", seed=0, steps=100)
    cols = metrics.collisions(ep)
    assert cols["robot"] == 1  # the tracker meets the other robot at the first crossing
    d_min = metrics.min_robot_distance(ep)
    assert d_min.min() < 2 * ep.robot_radius


# --- constraints ---------------------------------------------------------------------------
def test_constraint_violations_count_requested_actions():
    sc = one_robot()  # b = 0.15, vmax = 0.7, wmax = 5
    req = np.zeros((10, 1, 2))
    req[2, 0] = (0.8, 0.8)  # wheel excess 0.1
    req[5, 0] = (0.5, -0.5)  # omega = 6.667, excess 1.667
    req[7, 0] = (0.7 + 1e-8, 0.7)  # float noise below the tolerance
    applied = np.clip(req, -0.7, 0.7)
    ep = episode(sc, still_poses(10, [(0, 0)]), applied, requested=req)
    rep = metrics.constraint_violations(ep)
    assert rep.count == 2 and rep.wheel_count == 1 and rep.omega_count == 1
    assert rep.worst_wheel_excess == pytest.approx(0.1)
    assert rep.worst_omega_excess == pytest.approx(1.0 / 0.15 - 5.0)
    assert rep.applied_count == 1  # the clipped (0.5, -0.5) still turns too fast
    assert metrics.constraint_violations(ep, tol=0.0).count == 3


# --- smoothness ----------------------------------------------------------------------------
def test_smoothness_and_omega_total_variation():
    sc = one_robot()
    w = np.zeros((10, 1, 2))
    w[::2, 0] = (0.3, 0.0)  # omega = +2
    w[1::2, 0] = (0.0, 0.3)  # omega = -2
    ep = episode(sc, still_poses(10, [(0, 0)]), w)
    np.testing.assert_allclose(metrics.mean_control_change(ep), [math.hypot(0.3, 0.3)])
    assert metrics.smoothness(ep) == pytest.approx(math.hypot(0.3, 0.3))
    np.testing.assert_allclose(metrics.omega_total_variation(ep), [9 * 4.0])
    const = episode(sc, still_poses(10, [(0, 0)]), np.full((10, 1, 2), 0.2))
    assert metrics.smoothness(const) == 0.0
    assert metrics.omega_total_variation(const)[0] == 0.0


# --- timing and cost -----------------------------------------------------------------------
def test_step_time_statistics():
    sc = one_robot()
    times = 1e-3 * np.arange(1, 11)  # 1 .. 10 ms
    ep = episode(sc, still_poses(10, [(0, 0)]), solve_times=times)
    st = metrics.step_times(ep)
    assert st.mean == pytest.approx(5.5)
    assert st.median == pytest.approx(5.5)
    assert st.p95 == pytest.approx(np.percentile(np.arange(1, 11), 95))
    assert st.max == pytest.approx(10.0)
    assert st.margin == pytest.approx(0.9)
    assert st.deadline_misses == 0
    slow = episode(sc, still_poses(10, [(0, 0)]), solve_times=np.full(10, 0.2))
    assert metrics.step_times(slow).deadline_misses == 10
    assert metrics.step_times(slow).margin == pytest.approx(-1.0)
    # pooled over episodes
    assert metrics.step_times([ep, slow]).max == pytest.approx(200.0)


def test_closed_loop_cost_is_negated_reward_sum():
    sc = two_robots()
    rewards = -np.ones((10, 2))
    rewards[:, 1] *= 2
    ep = episode(sc, still_poses(10, [(0, 0), (1, 0)]), rewards=rewards)
    np.testing.assert_allclose(metrics.closed_loop_cost(ep), [10.0, 20.0])


# --- standstill and crossings --------------------------------------------------------------
def test_longest_standstill():
    sc = one_robot()
    v = np.array([0.1, 0.0, 0.0, 0.0, 0.1, 0.005, 0.0, 0.1, 0.0, 0.1])
    w = np.repeat(v[:, None, None], 2, axis=2)
    ep = episode(sc, still_poses(10, [(0, 0)]), w)
    np.testing.assert_allclose(metrics.longest_standstill(ep), [0.3])
    np.testing.assert_allclose(metrics.longest_standstill(ep, threshold=0.001), [0.3])
    np.testing.assert_allclose(metrics.longest_standstill(ep, window=(0.45, 0.9)), [0.1])
    np.testing.assert_allclose(
        metrics.longest_standstill(ep, threshold=0.01, window=(0.45, 0.9)), [0.2]
    )
    np.testing.assert_allclose(metrics.longest_standstill(ep, threshold=0.2), [1.0])


def _line(x: np.ndarray) -> np.ndarray:
    """Poses of one robot at positions ``x`` along the x axis, heading 0: (T + 1, 1, 3)."""
    p = np.zeros((len(x), 1, 3))
    p[:, 0, 0] = x
    return p


def _wheels(v: np.ndarray) -> np.ndarray:
    """Equal wheel speeds ``v`` (forward speed v, no turning): (T, 1, 2)."""
    return np.repeat(np.asarray(v, float)[:, None, None], 2, axis=2)


def test_standstill_under_jitter_is_a_standstill():
    # 10 s in place: the wheels alternate +-0.05 m/s (far above the 0.005 m/s threshold) and
    # the true position jitters by +-2.5 mm about the point: the robot goes nowhere
    sc = one_robot()
    v = 0.05 * (-1.0) ** np.arange(100)
    x = np.concatenate([[0.0], np.cumsum(v * DT)])
    ep = episode(sc, _line(x), _wheels(v))
    assert np.abs(metrics.speeds(ep)).min() > metrics.DEFAULT_STANDSTILL_SPEED
    np.testing.assert_allclose(metrics.longest_standstill(ep), [10.0])
    # the same with random jitter from a seed: still 10 s
    rng = np.random.default_rng(0)
    xr = rng.uniform(-0.004, 0.004, 101)
    ep_r = episode(sc, _line(xr), _wheels(np.diff(xr) / DT))
    np.testing.assert_allclose(metrics.longest_standstill(ep_r), [10.0])


def test_slow_steady_robot_is_not_standing_still():
    sc = one_robot()
    for v0 in (0.01, 0.006):  # 2x and 1.2x the 0.005 m/s threshold
        v = np.full(100, v0)
        ep = episode(sc, _line(np.concatenate([[0.0], np.cumsum(v * DT)])), _wheels(v))
        np.testing.assert_allclose(metrics.longest_standstill(ep), [0.0])
        assert metrics.standstills(ep) == [[]]
    # slower than the threshold it is (a crawl at 4 mm/s is a standstill by definition)
    v = np.full(100, 0.004)
    ep = episode(sc, _line(np.concatenate([[0.0], np.cumsum(v * DT)])), _wheels(v))
    np.testing.assert_allclose(metrics.longest_standstill(ep), [10.0])


def test_robot_keeping_up_with_a_crawling_leader_is_not_standing_still():
    # the leader crawls at 5.5 mm/s (just over the 5 mm/s bar); the robot follows at 4.5 mm/s,
    # its true position jittering by 0.5 mm (noise), and is 1 cm behind after 10 s: under the
    # speed bar all the while, but it keeps up with its leader, so only pace=1 (the measure
    # without that part) lists it
    sc = one_robot()
    t = np.arange(101) * DT
    lead = np.zeros((101, 1, 2))
    lead[:, 0, 0] = 0.0055 * t
    rng = np.random.default_rng(3)
    x = 0.0045 * t + rng.uniform(-0.0005, 0.0005, 101)
    ep = episode(sc, _line(x), _wheels(np.diff(x) / DT), references=lead)
    np.testing.assert_allclose(metrics.longest_standstill(ep, pace=1.0), [10.0])
    # (single steps whose jittered speed is below half the leader's remain: 0.2 s at most)
    assert metrics.longest_standstill(ep)[0] <= 0.2 + 1e-9
    # a robot that stops (or crawls at a third of the pace) while the same leader goes on
    for v0 in (0.0, 0.0018):
        xs = v0 * t
        ep_stop = episode(sc, _line(xs), _wheels(np.diff(xs) / DT), references=lead)
        np.testing.assert_allclose(metrics.longest_standstill(ep_stop), [10.0])
    for bad in (0.0, 1.5, math.nan):
        with pytest.raises(ValueError, match="pace"):
            metrics.standstills(ep, pace=bad)


def test_stop_between_motion_is_measured_exactly():
    # 3 s at 0.2 m/s, 4 s in place with wheel jitter, 3 s at 0.2 m/s: the stop is 4.0 s (a
    # window reaching one step into the motion moves 0.02 m > 0.005 m/s x 2 s)
    sc = one_robot()
    v = np.concatenate([np.full(30, 0.2), 0.03 * (-1.0) ** np.arange(40), np.full(30, 0.2)])
    ep = episode(sc, _line(np.concatenate([[0.0], np.cumsum(v * DT)])), _wheels(v))
    np.testing.assert_allclose(metrics.longest_standstill(ep), [4.0])
    assert metrics.standstills(ep) == [[(30, 70)]]
    # only steps starting in a window count: 2 s of the stop lie in [5, 6.95]
    np.testing.assert_allclose(metrics.longest_standstill(ep, window=(5.0, 6.95)), [2.0])
    # a clean stop (wheels at 0) is found both ways; it counts once as a long standstill
    v0 = np.concatenate([np.full(30, 0.2), np.zeros(40), np.full(30, 0.2)])
    ep0 = episode(sc, _line(np.concatenate([[0.0], np.cumsum(v0 * DT)])), _wheels(v0))
    assert metrics.standstills(ep0) == [[(30, 70), (30, 70)]]
    from harness.report import long_standstills

    assert long_standstills(ep0) == 1 and long_standstills(ep0, min_duration=4.1) == 0
    # shorter than the averaging window: only a clean stop is seen
    v1 = np.concatenate([np.full(30, 0.2), np.zeros(10), np.full(30, 0.2)])
    ep1 = episode(sc, _line(np.concatenate([[0.0], np.cumsum(v1 * DT)])), _wheels(v1))
    np.testing.assert_allclose(metrics.longest_standstill(ep1), [1.0])
    with pytest.raises(ValueError, match="averaging"):
        metrics.standstills(ep, averaging=0.0)


def test_crossing_windows_on_paper_fast():
    sc = get_scenario("paper-fast")
    from robotenv.leaders import reference

    t = DT * np.arange(sc.max_steps + 1)
    refs, _, heading = reference(sc.leaders, t[:, None])
    ep = episode(sc, np.concatenate([refs, heading[..., None]], -1))
    wins = metrics.crossing_windows(ep)
    # the leaders meet at the origin at t = pi / (2 w0) and 3 pi / (2 w0)
    assert [round(w[1], 1) for w in wins] == [round(math.pi / 0.4, 1), round(3 * math.pi / 0.4, 1)]
    for w in wins:
        assert w[0] < w[1] < w[2]
    beh = metrics.crossing_behaviour(ep)
    assert len(beh) == 2
    for b in beh:
        assert b.min_robot_distance < 0.05  # perfect trackers collide at the crossing
        np.testing.assert_allclose(b.max_path_deviation, 0.0, atol=1e-3)
    assert metrics.crossing_windows(episode(one_robot(), still_poses(10, [(0, 0)]))) == []


def test_path_deviation_is_distance_to_curve():
    sc = one_robot()
    # the figure-8 reaches x = 1 at (1, 0), vertically, with curvature radius 4 m
    ep = episode(sc, still_poses(10, [(1.1, 0.0)]))
    np.testing.assert_allclose(metrics.path_deviation(ep), 0.1, atol=1e-3)


# --- records -------------------------------------------------------------------------------
def test_episode_metrics_and_aggregate():
    sc = two_robots()
    e1 = episode(sc, still_poses(10, [(0, 0), (1, 0)]), references=np.zeros((11, 2, 2)),
                 seed=0, solve_times=np.full(10, 0.001))
    p2 = still_poses(10, [(0, 0), (1, 0)])
    p2[4, 1, 0] = 0.1
    e2 = episode(sc, p2, references=np.zeros((11, 2, 2)), seed=1,
                 solve_times=np.full(10, 0.003))
    r1, r2 = metrics.episode_metrics(e1), metrics.episode_metrics(e2)
    assert r1["collisions"] == 0 and r2["collisions"] == 1
    assert r1["min_robot_distance_m"] == pytest.approx(1.0)
    assert r2["min_robot_distance_m"] == pytest.approx(0.1)
    # robot 0 has error 0, robot 1 error 1 m: the overall RMSE is sqrt(1/2)
    assert r1["rmse_m"] == pytest.approx(math.sqrt(0.5))
    assert r1["robots"]["robot_1"]["rmse_m"] == pytest.approx(1.0)
    agg = metrics.aggregate([r1, r2])
    assert agg["episodes"] == 2
    assert agg["stats"]["collisions"]["worst"] == 1
    assert agg["stats"]["min_robot_distance_m"]["worst"] == pytest.approx(0.1)
    assert agg["stats"]["min_robot_distance_m"]["mean"] == pytest.approx(0.55)
    assert agg["stats"]["step_ms_median"]["worst"] == pytest.approx(3.0)
    assert agg["robots"]["robot_1"]["min_robot_distance_m_worst"] == pytest.approx(0.1)


def test_npz_round_trip():
    sc = two_robots()
    ep = episode(sc, still_poses(10, [(0, 0), (1, 0)]), agent="x", seed=7)
    ep = Episode(**{**ep.__dict__, "fronts": (np.ones((3, 2)), np.zeros((4, 2))),
                    "front_steps": np.array([2, 5]), "front_chosen": np.array([1, -1]),
                    "status": ("ok",) * 10})
    back = Episode.from_npz(io.BytesIO(ep.to_npz_bytes()))
    assert back.agent == "x" and back.seed == 7 and back.scenario == "two"
    assert back.dt == DT and back.status == ep.status
    for name in ("poses", "references", "wheels", "requested", "obstacles", "leaders"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ep, name))
    assert len(back.fronts) == 2 and back.fronts[1].shape == (4, 2)
    assert back.rebuild_scenario() == sc


def test_from_trajectory_checks_shapes():
    with pytest.raises(ValueError, match="poses must have shape"):
        Episode.from_trajectory(one_robot(), np.zeros((5, 1, 3)), np.zeros((5, 1, 2)))


def test_crossing_behaviour_sees_who_slows():
    sc = get_scenario("paper-fast")
    from robotenv.leaders import reference

    t = DT * np.arange(sc.max_steps + 1)
    refs, vel, heading = reference(sc.leaders, t[:, None])
    v = np.hypot(vel[:-1, :, 0], vel[:-1, :, 1])  # each robot at its leader's speed
    t_c = math.pi / 0.4
    # robot 0 stops for 1.4 s around the first crossing (the window lasts about +-1.3 s here:
    # the leaders close in at 0.9 m/s and the window starts at 4 safety distances = 1.2 m)
    stop = np.abs(t[:-1] - t_c) < 0.7
    v[stop, 0] = 0.0
    wheels = np.repeat(v[..., None], 2, axis=-1)
    ep = episode(sc, np.concatenate([refs, heading[..., None]], -1), wheels)
    first = metrics.crossing_behaviour(ep)[0]
    assert first.min_speed_ratio[0] == pytest.approx(0.0, abs=1e-9)
    assert first.min_speed_ratio[1] == pytest.approx(1.0, abs=1e-6)
    assert first.longest_standstill[0] == pytest.approx(1.4, abs=0.1 + 1e-9)
    assert first.longest_standstill[1] == 0.0
    # one-step jitter is smoothed away: a single zero step is not a slowdown
    v2 = np.hypot(vel[:-1, :, 0], vel[:-1, :, 1])
    v2[round(t_c / DT), 1] = 0.0
    ep2 = episode(sc, np.concatenate([refs, heading[..., None]], -1),
                  np.repeat(v2[..., None], 2, axis=-1))
    assert metrics.crossing_behaviour(ep2)[0].min_speed_ratio[1] > 0.85


def test_forced_and_unforced_tracking_error():
    # leader standing at an obstacle's centre: a robot that keeps the margin is at least
    # R + r + margin away from it; a robot exactly there has zero unforced error
    sc = one_robot(obstacles=(Obstacle(2.0, 0.0, 0.1),))
    R = 0.1 + sc.robot.radius + sc.obstacle_margin
    refs = np.tile([[2.0, 0.0]], (6, 1, 1))
    ep = episode(sc, still_poses(5, [[2.0 + R, 0.0]]), references=refs)
    np.testing.assert_allclose(metrics.forced_tracking_errors(ep), R)
    np.testing.assert_allclose(metrics.unforced_tracking_rmse(ep), 0.0, atol=1e-12)
    # 0.1 m further out: 0.1 m unforced; a leader 1 m away from the obstacle forces nothing
    ep = episode(sc, still_poses(5, [[2.0 + R + 0.1, 0.0]]), references=refs)
    np.testing.assert_allclose(metrics.unforced_tracking_rmse(ep), 0.1)
    far = episode(sc, still_poses(5, [[0.3, 0.0]]), references=np.zeros((6, 1, 2)))
    np.testing.assert_allclose(metrics.forced_tracking_errors(far), 0.0)
    np.testing.assert_allclose(metrics.unforced_tracking_rmse(far), 0.3)


def test_forced_error_from_the_other_robot():
    sc = two_robots()
    # robot 1 stands on robot 0's leader point: robot 0 must stay d_safe away from it
    refs = np.zeros((6, 2, 2))
    refs[:, 1] = [5.0, 5.0]
    poses = still_poses(5, [[0.5, 0.0], [0.0, 0.0]])
    ep = episode(sc, poses, references=refs)
    f = metrics.forced_tracking_errors(ep)
    np.testing.assert_allclose(f[:, 0], sc.safety_distance)
    np.testing.assert_allclose(f[:, 1], 0.0)
    np.testing.assert_allclose(metrics.unforced_tracking_rmse(ep)[0], 0.5 - sc.safety_distance)


def test_tracking_rmse_bound():
    # a leader parked on an obstacle's centre for half the samples: sqrt(1/2) R
    sc = one_robot(obstacles=(Obstacle(2.0, 0.0, 0.1),))
    R = 0.1 + sc.robot.radius + sc.obstacle_margin
    refs = np.tile([[2.0, 0.0]], (5, 1, 1))
    refs = np.concatenate([refs, np.tile([[9.0, 9.0]], (4, 1, 1))])  # k = 1..4 on it, 5..8 off
    ep = episode(sc, still_poses(8, [[0.0, 0.0]]), references=refs)
    assert metrics.tracking_rmse_bound(ep) == pytest.approx(R / math.sqrt(2))
    # whatever the robot did: the bound depends on the leaders only
    ep2 = episode(sc, still_poses(8, [[2.0 + R, 0.0]]), references=refs)
    assert metrics.tracking_rmse_bound(ep2) == metrics.tracking_rmse_bound(ep)
    # after the leader has left: nothing is forced; no sample at all: NaN
    assert metrics.tracking_rmse_bound(ep, after=5 * DT) == 0.0
    assert math.isnan(metrics.tracking_rmse_bound(ep, after=100.0))
    # two leaders 0.1 m apart: together the robots give up d_safe - 0.1, the worse at least half
    sc2 = two_robots()
    refs2 = np.zeros((6, 2, 2))
    refs2[:, 1] = [0.1, 0.0]
    ep3 = episode(sc2, still_poses(5, [[0.0, 0.0], [1.0, 0.0]]), references=refs2)
    assert metrics.tracking_rmse_bound(ep3) == pytest.approx(0.5 * (sc2.safety_distance - 0.1))


def test_final_error_and_obstacle_recovery():
    # leader parked at an obstacle for steps 0-4, then 1 m away; the robot arrives 2 steps later
    sc = one_robot(obstacles=(Obstacle(0.5, 1.0, 0.1),))
    refs = np.tile([[[0.5, 1.0]]], (11, 1, 1))
    refs[5:] = [[1.0, 0.0]]
    poses = still_poses(10, [[0.5, 0.0]])
    poses[7:, 0, :2] = [1.0, 0.0]
    ep = episode(sc, poses, references=refs)
    assert metrics.obstacle_recovery_time(ep) == pytest.approx(2 * DT)
    np.testing.assert_allclose(metrics.final_tracking_error(ep, 0.1), 0.0)
    e = np.hypot(0.5 - 0.5, 0.0 - 1.0)  # robot at (0.5, 0) while the leader is at the obstacle
    # samples 1-10 (sample 0 is the start): 4 at the obstacle, 2 at 0.5 m, 4 on the leader
    np.testing.assert_allclose(metrics.final_tracking_error(ep, 1.0), (4 * e + 2 * 0.5) / 10)
    never = episode(sc, still_poses(10, [[0.5, 0.0]]), references=refs)
    assert metrics.obstacle_recovery_time(never) == 0.0  # the episode ends < 10 s after the exit
    no_obstacles = episode(one_robot(), poses, references=refs)
    assert metrics.obstacle_recovery_time(no_obstacles) == 0.0


# --- recovery after a detour -----------------------------------------------------------------
def _errors_episode(errors):
    """One robot whose tracking error follows ``errors`` (the leader at the origin)."""
    e = np.asarray(errors, float)
    sc = one_robot().replace(max_steps=len(e) - 1)
    poses = np.zeros((len(e), 1, 3))
    poses[:, 0, 0] = e
    return episode(sc, poses, references=np.zeros((len(e), 1, 2)))


def test_recovery_time_from_the_last_sample_above_high():
    # 0.3 m off, down to 0.05 (still off), up to 0.2 again, then 0.05, 0.02 and 0.005:
    # one recovery, from the last sample above 0.1 (k = 4) to the first below 0.01 (k = 7)
    ep = _errors_episode([0.3, 0.3, 0.05, 0.2, 0.2, 0.05, 0.02, 0.005, 0.005, 0.005])
    (rt,) = metrics.recovery_times(ep)
    assert rt == [(pytest.approx(0.4), pytest.approx(0.3))]
    np.testing.assert_allclose(metrics.recovery_time(ep), [0.3])
    # two detours: the longest counts
    ep = _errors_episode([0.2, 0.0, 0.0, 0.15, 0.05, 0.05, 0.05, 0.0, 0.0])
    (rt,) = metrics.recovery_times(ep)
    assert [r for _, r in rt] == [pytest.approx(0.1), pytest.approx(0.4)]
    np.testing.assert_allclose(metrics.recovery_time(ep), [0.4])
    # never off by more than 0.1 m: nothing to recover from
    assert np.isnan(metrics.recovery_time(_errors_episode([0.05] * 5))).all()
    # thresholds are arguments
    ep = _errors_episode([0.5, 0.3, 0.2, 0.1, 0.0])
    np.testing.assert_allclose(metrics.recovery_time(ep, high=0.25, low=0.15), [0.2])
    with pytest.raises(ValueError, match="low"):
        metrics.recovery_time(ep, high=0.1, low=0.2)


def test_recovery_time_that_never_ends():
    short = _errors_episode([0.2] + [0.05] * 20)  # 2 s left after the detour: not judged
    assert metrics.recovery_times(short) == [[]]
    long = _errors_episode([0.2] + [0.05] * 120)  # 12 s left and never back: inf
    np.testing.assert_array_equal(metrics.recovery_time(long), [math.inf])
    rec = metrics.episode_metrics(long)
    assert rec["recovery_time_s"] == math.inf
    assert rec["robots"]["robot_0"]["recovery_time_s"] == math.inf


def test_recovery_time_in_the_episode_record():
    ep = _errors_episode([0.3, 0.3, 0.05, 0.2, 0.2, 0.05, 0.02, 0.005, 0.005, 0.005])
    rec = metrics.episode_metrics(ep)
    assert rec["recovery_time_s"] == pytest.approx(0.3)
    assert rec["robots"]["robot_0"]["recovery_time_s"] == pytest.approx(0.3)
    agg = metrics.aggregate([rec, metrics.episode_metrics(_errors_episode([0.2, 0.0, 0.0]))])
    assert agg["stats"]["recovery_time_s"]["worst"] == pytest.approx(0.3)
    assert agg["stats"]["recovery_time_s"]["mean"] == pytest.approx(0.2)


# --- slowing against reversing at the crossing ---------------------------------------------------
def test_crossing_tells_slowing_from_reversing():
    sc = get_scenario("paper-fast")
    from robotenv.leaders import reference

    t = DT * np.arange(sc.max_steps + 1)
    refs, vel, heading = reference(sc.leaders, t[:, None])
    poses = np.concatenate([refs, heading[..., None]], -1)
    v = np.hypot(vel[:-1, :, 0], vel[:-1, :, 1])
    t_c = math.pi / 0.4
    # robot 0 drives backwards at 0.05 m/s for 2 s around the first crossing
    back = np.abs(t[:-1] - t_c) < 1.0 - 1e-9
    v_rev = v.copy()
    v_rev[back, 0] = -0.05
    first = metrics.crossing_behaviour(episode(sc, poses, np.repeat(v_rev[..., None], 2, -1)))[0]
    assert first.yielding == 0
    # the 1 s moving mean is at -0.05 m/s while its whole width is inside the 2 s of reversing
    assert first.min_speed[0] == pytest.approx(-0.05)
    assert first.max_reverse_speed[0] == pytest.approx(0.05)
    assert first.max_reverse_speed[1] == 0.0 and first.reverse_distance[1] == 0.0
    # 20 steps of 0.1 s at 0.05 m/s backwards
    assert first.reverse_distance[0] == pytest.approx(0.1)
    # slowing to a standstill instead: no reversing, smallest speed 0
    v_stop = v.copy()
    v_stop[back, 0] = 0.0
    stop = metrics.crossing_behaviour(episode(sc, poses, np.repeat(v_stop[..., None], 2, -1)))[0]
    assert stop.yielding == 0
    assert stop.min_speed[0] == pytest.approx(0.0, abs=1e-12)
    assert stop.reverse_distance[0] == 0.0 and stop.max_reverse_speed[0] == 0.0
    rec = metrics.episode_metrics(episode(sc, poses, np.repeat(v_rev[..., None], 2, -1)))
    assert rec["crossing_yield_max_reverse_mps"] == pytest.approx(0.05)
    assert rec["crossing_yield_min_speed_mps"] == pytest.approx(-0.05)
    assert rec["crossing_yield_reverse_m"] == pytest.approx(0.1)


def test_nearest_distance_equals_brute_force():
    """The pruned search of path_deviation gives exactly the brute-force distances."""
    from robotenv.metrics import _nearest_distance

    rng = np.random.default_rng(5)
    s = np.linspace(0.0, 2 * np.pi, 7001)
    curve = np.stack([np.cos(s), np.sin(2 * s)], axis=1)  # the figure-8, self-crossing at 0
    pts = np.concatenate([rng.uniform(-1.5, 1.5, (500, 2)), curve[::37],
                          curve[::41] + rng.normal(0, 1e-3, (len(curve[::41]), 2)),
                          np.zeros((1, 2))])
    brute = np.sqrt(np.min(np.sum((pts[:, None] - curve[None]) ** 2, axis=-1), axis=1))
    for seg in (1, 7, 32, 64):
        assert np.array_equal(_nearest_distance(pts, curve, seg=seg), brute)


def test_following_a_leader_that_slows_to_nothing_is_not_a_standstill():
    """A perfect tracker of every suite leader has no standstill (over one step): some
    Lissajous leaders of the suite crawl below 0.005 m/s for more than 3 s at their turning
    points (test/7, 15, 17)."""
    import robotenv
    from robotenv.leaders import LeaderParams, reference

    crawl = 0.0
    for split in ("train", "test"):
        for sc in robotenv.suite("v1", split):
            t = sc.dt * np.arange(sc.max_steps + 1)
            pos, vel, head = reference(LeaderParams(sc.leaders), t[:, None])
            v = np.hypot(vel[..., 0], vel[..., 1])[:-1]
            ep = Episode.from_trajectory(sc, np.concatenate([pos, head[..., None]], -1),
                                         np.stack([v, v], -1), references=pos)
            # (one step at most: the wheels carry the leader's speed at the step's start, the
            # leader's step is a chord)
            assert np.max(metrics.longest_standstill(ep)) <= sc.dt + 1e-9, sc.name
            # the leader's own crawl: the longest interval whose every 2 s window moves it
            # less than 0.01 m (the robot-only measure a perfect tracker would fail) [s]
            w = 20
            net = np.hypot(*np.moveaxis(pos[w:] - pos[:-w], -1, 0)) < 0.005 * w * sc.dt
            for i in range(sc.n_robots):
                crawl = max([crawl] + [(b - 1 + w - a) * sc.dt
                                       for a, b in metrics._runs(net[:, i])])
    assert crawl > 3.0  # so the case above is not empty
    # the same robot held in place while its leader drives on stands still
    sc = one_robot()
    ep = episode(sc, still_poses(60, [(0.0, 0.0)]))
    assert np.max(metrics.longest_standstill(ep)) == pytest.approx(6.0)
