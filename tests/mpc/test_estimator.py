"""The own-pose estimator (agents/mpc/estimator.py): accuracy, exactness when off, validation."""

import numpy as np
import pytest

import agents
import robotenv
from agents.mpc import _kernels as K
from agents.mpc.estimator import POSE_GAIN, PoseEstimator, check_pose_gain

B, DT = 0.2, 0.1


def _run(wheels: np.ndarray, noise: float, gain: float, seed: int, vel_error: float = 0.0):
    """Truth, observations and estimates ``(T, n, 3)`` along ``wheels`` ``(n, T, 2)``."""
    rng = np.random.default_rng(seed)
    n, T = wheels.shape[:2]
    x0 = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-3, 3, n)])
    true = K.rollout(x0, np.ascontiguousarray(wheels), B, DT).transpose(1, 0, 2)
    v = 0.5 * (wheels[..., 0] + wheels[..., 1])
    om = (wheels[..., 0] - wheels[..., 1]) / B
    vel = np.stack([v, om], axis=-1).transpose(1, 0, 2) * (1.0 + vel_error)
    seen = true + rng.normal(0.0, 1.0, true.shape) * np.array([noise, noise, 0.0])
    est = PoseEstimator(gain=gain, wheel_base=B, dt=DT)
    out = np.array([est.update(seen[k], vel[k], (k + 1) * DT) for k in range(T)])
    return true, seen, out


def _rms(a, b, skip=20):
    return float(np.sqrt(np.mean(np.sum((a[skip:, :, :2] - b[skip:, :, :2]) ** 2, axis=-1))))


def _paths(T=300):
    line = np.tile([0.1, 0.1], (T, 1))  # 0.1 m/s straight
    circle = np.tile([0.12, 0.08], (T, 1))  # 0.1 m/s on a 0.4 m radius
    slow = np.tile([0.006, 0.004], (T, 1))  # 5 mm/s: the slow references of the standstills
    return np.stack([line, circle, slow])


@pytest.mark.parametrize("gain", [0.1, 0.2])
def test_estimate_error_is_well_below_the_observation_noise(gain):
    true, seen, est = _run(_paths(), noise=0.01, gain=gain, seed=3)
    raw, filt = _rms(seen, true), _rms(est, true)
    # steady state: sqrt(gain / (2 - gain)) of the noise (0.23 at 0.1, 0.33 at 0.2)
    assert filt < 0.45 * raw
    assert abs(filt / raw - np.sqrt(gain / (2 - gain))) < 0.08


def test_odometry_with_a_one_percent_speed_error_still_beats_the_raw_pose():
    true, seen, est = _run(_paths(), noise=0.01, gain=0.2, seed=4, vel_error=0.01)
    assert _rms(est, true) < 0.5 * _rms(seen, true)


def test_estimates_are_deterministic():
    a = _run(_paths(50), noise=0.01, gain=0.2, seed=5)[2]
    b = _run(_paths(50), noise=0.01, gain=0.2, seed=5)[2]
    np.testing.assert_array_equal(a, b)


def test_exact_observations_are_returned_as_they_are():
    true, seen, est = _run(_paths(60), noise=0.0, gain=0.2, seed=6)
    np.testing.assert_array_equal(est, seen)


def test_first_call_and_time_going_back_return_the_observation():
    est = PoseEstimator(gain=0.2, wheel_base=B, dt=DT)
    p0 = np.array([[0.0, 0.0, 0.0]])
    vel = np.array([[0.1, 0.0]])
    np.testing.assert_array_equal(est.update(p0, vel, 0.0), p0)
    p1 = np.array([[0.05, 0.0, 0.0]])  # odometry says 0.01 m: a 0.04 m innovation
    np.testing.assert_allclose(est.update(p1, vel, 0.1), [[0.01 + 0.2 * 0.04, 0.0, 0.0]])
    p2 = np.array([[1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(est.update(p2, vel, 0.0), p2)  # a new episode
    est.reset()
    np.testing.assert_array_equal(est.update(p1, vel, 0.5), p1)


@pytest.mark.parametrize("bad", [0.0, -0.1, 1.5, float("nan"), "auto", True])
def test_bad_pose_gain_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match="pose_gain"):
        check_pose_gain(bad)
    with pytest.raises(ValueError, match="pose_gain"):
        agents.make("pso", "paper-fast", pose_gain=bad)


def test_defaults_and_paper_variants():
    for name in ("pso", "mopso", "ws"):
        assert agents.make(name, "paper-fast").pose_gain == POSE_GAIN
        assert agents.make(f"{name}:paper", "paper-fast").pose_gain is None


def _poses(name, options, steps, **ctrl_options):
    """Per step: the pose the controller used, the observed one and the true one."""
    env = robotenv.parallel_env(scenario="paper-fast")
    ctrl = agents.make(name, "paper-fast", seed=0, **ctrl_options)
    obs, infos = env.reset(seed=0, options=options)
    ctrl.reset(seed=0)
    used, seen, true, acts = [], [], [], []
    for _ in range(steps):
        act = ctrl.act(obs, infos)
        acts.append(np.stack([act[a] for a in env.possible_agents]))
        used.append(ctrl.world.pose.copy())
        seen.append(np.stack([infos[a]["observed"]["pose"] for a in env.possible_agents]))
        true.append(np.stack([infos[a]["pose"] for a in env.possible_agents]))
        obs, _, _, _, infos = env.step(act)
    return np.array(used), np.array(seen), np.array(true), np.array(acts)


def test_closed_loop_estimate_is_closer_to_the_truth_than_the_observation():
    used, seen, true, _ = _poses("pso", {"obs_noise": 0.02}, 40, pose_gain=0.2)
    assert _rms(used, true, skip=10) < 0.5 * _rms(seen, true, skip=10)
    np.testing.assert_array_equal(used[0], seen[0])  # the first step: nothing to filter with


@pytest.mark.parametrize("name,options,ctrl_options", [
    ("pso", {"delay_steps": 2, "actuation_noise": 0.02}, {"pose_gain": 0.2}),  # no obs noise
    ("pso:paper", {"obs_noise": 0.02}, {}),  # paper: off
    ("ws", {"obs_noise": 0.02}, {"pose_gain": None}),  # off
])
def test_raw_pose_when_off_or_without_observation_noise(name, options, ctrl_options):
    used, seen, _, _ = _poses(name, options, 15, **ctrl_options)
    np.testing.assert_array_equal(used, seen)


def test_no_observation_noise_gives_the_same_actions_as_the_raw_pose():
    opts = {"delay_steps": 1, "actuation_noise": 0.02}
    a = _poses("pso", opts, 15, pose_gain=0.2)[3]
    b = _poses("pso", opts, 15, pose_gain=None)[3]
    np.testing.assert_array_equal(a, b)


def test_without_disturbances_the_estimator_never_acts():
    """No observed values in infos (the paper runs, reset noise only): the raw truth is used."""
    env = robotenv.parallel_env(scenario="paper-fast")
    runs = []
    for gain in (0.2, None):
        ctrl = agents.make("pso", "paper-fast", seed=0, pose_gain=gain)
        obs, infos = env.reset(seed=0, options={"start_noise": 0.05})
        ctrl.reset(seed=0)
        acts = []
        for _ in range(15):
            act = ctrl.act(obs, infos)
            acts.append(np.stack([act[a] for a in env.possible_agents]))
            obs, _, _, _, infos = env.step(act)
        runs.append(np.array(acts))
    np.testing.assert_array_equal(runs[0], runs[1])
