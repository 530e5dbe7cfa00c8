import math

import numpy as np
import pytest

import agents
from agents.reference.tracker import KanayamaTracker, leader_angular_rate
from harness.runner import run_episode
from robotenv import metrics
from robotenv.env import RobotTrackingEnv
from robotenv.leaders import LeaderParams, reference
from robotenv.scenario import Lissajous, get_scenario

# With dt = 0.1 s the leader moves up to 4.5 cm per step on `single` while the action is held
# constant: the law settles to a residual of a few millimetres, not to zero.
SETTLED_TOL = 0.005  # [m] max tracking error after 10 s on `single`


def test_tracker_converges_on_single():
    ep = run_episode("tracker", "single", seed=0)
    err = metrics.tracking_errors(ep)
    assert err[0, 0] > 0.7  # starts 0.75 m from its leader
    assert metrics.max_tracking_error(ep, after=10.0)[0] < SETTLED_TOL
    assert metrics.tracking_rmse(ep, after=10.0)[0] < SETTLED_TOL / 2


def test_tracker_respects_limits_and_reports_time():
    ep = run_episode("tracker", "paper-fast", seed=0, steps=120)
    rep = metrics.constraint_violations(ep, tol=0.0)
    assert rep.count == 0 and rep.applied_count == 0
    assert np.all(ep.solve_times > 0)
    # both robots converge: the tracker is good at tracking, bad at safety
    assert np.all(metrics.max_tracking_error(ep, after=6.0) < SETTLED_TOL)


def test_tracker_has_no_avoidance_on_paper_fast():
    ep = run_episode("tracker", "paper-fast", seed=0, steps=100)
    assert metrics.collisions(ep)["total"] >= 1


def test_tracker_reads_randomized_leader_phase():
    sc = get_scenario("single")
    env = RobotTrackingEnv(sc, collision_mode="continue")
    ctrl = agents.make("tracker", sc)
    obs, infos = env.reset(seed=3, options={"phase_noise": 1.0})
    ctrl.reset(3)
    for _ in range(200):
        obs, _, _, _, infos = env.step(ctrl.act(obs, infos))
    assert infos["robot_0"]["tracking_error"] < SETTLED_TOL
    assert ctrl.last_result is not None and ctrl.last_result.actions.shape == (1, 2)


def test_leader_angular_rate_matches_heading_derivative():
    leads = [Lissajous(w0=0.2), Lissajous(w0=0.3, phase=1.0, ax=0.5, ratio=3.0)]
    lp = LeaderParams(leads)
    t = np.linspace(0.0, 30.0, 301)
    h = 1e-5
    _, _, h1 = reference(lp, (t + h)[:, None])
    _, _, h0 = reference(lp, (t - h)[:, None])
    fd = np.angle(np.exp(1j * (h1 - h0))) / (2 * h)
    np.testing.assert_allclose(leader_angular_rate(lp, t[:, None]), fd, atol=1e-5)


@pytest.mark.parametrize(
    "opts, match",
    [
        ({"kx": 0.0}, "kx must be finite and > 0"),
        ({"ky": -1.0}, "ky must be finite and > 0"),
        ({"ktheta": math.nan}, "ktheta must be finite"),
        ({"kx": "fast"}, "kx must be a number"),
        ({"seed": 1.5}, "seed must be an int"),
    ],
)
def test_bad_options(opts, match):
    with pytest.raises(ValueError, match=match):
        KanayamaTracker("single", **opts)


def test_misspelt_option_fails():
    with pytest.raises((TypeError, ValueError), match="kz"):
        agents.make("tracker", "single", kz=1.0)
