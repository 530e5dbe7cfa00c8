"""Closed-loop behaviour of the three NMPC controllers in robotenv (issue 4's requirements).

Fast tests: one full lap of ``paper-fast`` per controller. Slow tests (``-m slow``): 10 seeds of
``paper-fast`` (with start noise) and 3 seeds of ``paper`` per controller.

Tolerances, from the runs of the committed defaults on this machine (see the numbers printed by
``pytest -m slow -s tests/mpc``): tracking RMSE per robot after the start transient (first 10 %
of the lap) -- most of it is the unavoidable detour around the two obstacles that sit on the
leaders' path, and the passing manoeuvre at the crossing. With the symmetric right-hand rule
(WS-MOMPC) both robots measured 0.10-0.11 m; with the prioritized avoidance of PSO-NMPC and
MOPSO-NMPC the robot of right of way measured 0.08-0.09 m and the yielding robot, which makes
the whole detour at the crossing, 0.105-0.129 m (paper-fast: 0.122-0.129 m). The tests require
<= 0.14 m; over the whole lap (with the 0.75 m start offset of robot 0) <= 0.18 m (measured up
to 0.172 m); mean error over the last 5 % of the lap <= 0.05 m (back with the leader).
"""

import numpy as np
import pytest

from harness.runner import run_episode
from robotenv import metrics
from robotenv.metrics import Episode
from robotenv.scenario import get_scenario

NAMES = ["pso", "ws", "mopso"]
RMSE_SETTLED = 0.14
RMSE_FULL = 0.18
FINAL_ERROR = 0.05
MAX_STANDSTILL = 3.0  # [s] at the crossing
MAX_RECOVERY = 10.0  # [s] from a leader leaving an obstacle's zone to its robot being back


def crossing_standstill(ep: Episode) -> float:
    """Longest standstill of any robot in any crossing window [s] (robotenv.metrics)."""
    return max((float(c.longest_standstill.max()) for c in metrics.crossing_behaviour(ep)),
               default=0.0)


def check(ep: Episode, scenario_name: str) -> None:
    sc = get_scenario(scenario_name)
    m = metrics.episode_metrics(ep)
    robots = m["robots"].values()
    assert m["robot_collisions"] == 0
    assert m["obstacle_collisions"] == 0
    assert m["constraint_violations"] == 0 and m["applied_violations"] == 0
    assert m["min_robot_distance_m"] >= sc.safety_distance
    assert m["min_obstacle_clearance_m"] >= sc.obstacle_margin
    assert crossing_standstill(ep) <= MAX_STANDSTILL
    assert metrics.obstacle_recovery_time(ep) <= MAX_RECOVERY
    assert all(r["rmse_settled_m"] <= RMSE_SETTLED for r in robots), m["robots"]
    assert all(r["rmse_m"] <= RMSE_FULL for r in robots), m["robots"]
    final = metrics.final_tracking_error(ep)
    assert np.all(final <= FINAL_ERROR), final
    assert "fallback" not in ep.status


def summary(name, scenario, seed, ep: Episode) -> str:
    m = metrics.episode_metrics(ep)
    rm = [round(r["rmse_m"], 4) for r in m["robots"].values()]
    rs = [round(r["rmse_settled_m"], 4) for r in m["robots"].values()]
    return (
        f"{name} {scenario} seed={seed} rmse={rm} settled={rs} "
        f"final={np.round(metrics.final_tracking_error(ep), 4)} "
        f"d_min={m['min_robot_distance_m']:.3f} "
        f"clearance_min={m['min_obstacle_clearance_m']:.3f} collisions={m['collisions']} "
        f"violations={m['constraint_violations']} smooth={m['smoothness']:.4f} "
        f"crossing_standstill={crossing_standstill(ep):.1f}s "
        f"recovery={metrics.obstacle_recovery_time(ep):.1f}s"
    )


@pytest.mark.parametrize("name", NAMES)
def test_one_lap_paper_fast(name):
    sc = get_scenario("paper-fast")
    ep = run_episode(name, sc, 0, options={"seed": 0})
    print(summary(name, "paper-fast", 0, ep))
    assert ep.n_steps == sc.max_steps
    check(ep, "paper-fast")


def test_head_on_without_a_side_rule():
    """WS-MOMPC head-on under symmetric costs without a side rule (seed 0, first 12 s of
    paper-fast).

    With the fixed heading term (the weight on the leader's direction everywhere) the robots
    stand still for 1.6-1.7 s at 0.31 m and fall 0.55-0.58 m behind their leaders (RMSE
    0.58 / 0.55 m): every sideways move costs heading. With the default heading term (line of
    sight, weight fading with the tracking error) they pass without stopping, as with the
    default lanes (RMSE 0.22 / 0.11 m against 0.22 / 0.12 m).
    """
    from agents.mpc.problem import MPCWeights

    def run(weights):
        opts = {"seed": 0, "coordination": "right-hand", "weights": weights}
        return run_episode("ws", "paper-fast", 0, steps=120, options=opts)

    fixed = run(MPCWeights(right_hand=0.0, heading_gate=0.0, heading_lookahead=0.0))
    faded = run(MPCWeights(right_hand=0.0))
    lanes = run_episode("ws", "paper-fast", 0, steps=120, options={"seed": 0})
    assert crossing_standstill(lanes) == crossing_standstill(faded) == 0.0
    assert crossing_standstill(fixed) > 1.0
    worst = metrics.tracking_rmse(fixed).max()
    assert metrics.tracking_rmse(lanes).max() < 0.5 * worst
    assert metrics.tracking_rmse(faded).max() < 0.5 * worst


def test_ws_lanes_pass_the_slow_crossing_without_waiting():
    """On ``paper`` (seed 0) the right-hand penalty made both WS robots wait ~1 m apart for 10 s
    (the barrier at the edge of its range); the default lanes pass with both deviating.

    Measured with robotenv.metrics: lanes 1.0-1.3 s longest standstill, both 0.17-0.19 m off
    their paths; right-hand 10.4-10.5 s.
    """
    lanes = metrics.crossing_behaviour(run_episode("ws", "paper", 0, steps=950))[0]
    assert lanes.longest_standstill.max() <= 3.0
    assert lanes.max_path_deviation.min() > 0.1 and lanes.min_robot_distance >= 0.3
    penalty = metrics.crossing_behaviour(
        run_episode("ws", "paper", 0, steps=950, options={"coordination": "right-hand"}))[0]
    assert penalty.longest_standstill.max() > 3.0


@pytest.mark.parametrize("name", ["pso", "mopso"])
def test_priority_at_the_crossing_on_paper(name):
    """The default prioritized avoidance of PSO-NMPC and MOPSO-NMPC: the paper's crossing.

    One robot has right of way and keeps tracking near its leader's speed; the other slows down
    (backs off) to keep the safe distance, then passes. Which one is the situation's
    (``priority="error"``: the robot that has tracked worse so far); with index ranks robot 1
    had right of way (measured, seed 0: its smoothed speed ratio 1.00 (pso) / 0.97 (mopso), path
    deviation 1 mm; robot 0's ratio -1.4 / -1.5, deviation 0.30 m). First crossing of ``paper``
    (t = 78.5 s).
    """
    ep = run_episode(name, "paper", 0, steps=950)
    (b,) = metrics.crossing_behaviour(ep)
    way = int(np.argmax(b.min_speed_ratio))
    other = 1 - way
    assert b.min_speed_ratio[way] >= 0.8 > 0.5 > b.min_speed_ratio[other]
    assert b.max_path_deviation[way] < 0.02 < 0.1 < b.max_path_deviation[other]
    assert b.min_robot_distance >= get_scenario("paper").safety_distance
    assert np.all(b.longest_standstill <= MAX_STANDSTILL)


NOISE = {"start_noise": 0.02, "heading_noise": 0.1}


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", range(10))
def test_requirement_paper_fast(name, seed):
    ep = run_episode(name, "paper-fast", seed, options={"seed": seed},
                     reset_options=NOISE if seed else None)
    print(summary(name, "paper-fast", seed, ep))
    check(ep, "paper-fast")


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", range(3))
def test_requirement_paper(name, seed):
    ep = run_episode(name, "paper", seed, options={"seed": seed},
                     reset_options=NOISE if seed else None)
    print(summary(name, "paper", seed, ep))
    check(ep, "paper")


# recovery after a detour (robotenv.metrics.recovery_time) on paper, issue 11 item 5: target
# 5 s. Nominal geometry (no reset noise; the seeds vary the optimizer only): about 4 s since the
# detour release and the narrowing soft zone (4.8 s before, 18-19 s / 45-46 s before the faded
# line-of-sight heading); the noisy geometries reach 5.1-5.3 s (docs/variants.md). TV(omega)
# bounds: issue 11's 1.1 x 54 / 52 / 47 rad/s.
MAX_RECOVERY_PAPER = 5.0
MAX_OMEGA_TV = {"pso": 59.4, "mopso": 57.2, "ws": 51.7}
MAX_RMSE_SETTLED = {"pso": 0.100, "mopso": 0.110, "ws": 0.104}


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", range(3))
def test_recovery_after_detours_paper(name, seed):
    ep = run_episode(name, "paper", seed)
    m = metrics.episode_metrics(ep)
    print(name, seed, metrics.recovery_times(ep), m["omega_tv"], m["rmse_settled_m"])
    assert m["recovery_time_s"] <= MAX_RECOVERY_PAPER
    assert m["omega_tv"] <= MAX_OMEGA_TV[name]
    assert m["rmse_settled_m"] <= MAX_RMSE_SETTLED[name]
