"""PettingZoo's official checkers and our own API and determinism tests."""

import pickle
import warnings

import cloudpickle
import numpy as np
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import robotenv


@pytest.mark.parametrize("scenario", ["paper-fast", "single", "ring-3", "ring-4@R2"])
def test_parallel_api(scenario):
    name, _, slots = scenario.partition("@R")  # "@R2": the two nearest robots in fixed slots
    sc = robotenv.get_scenario(name)
    if slots:
        sc = sc.replace(n_robot_obs=int(slots))
    parallel_api_test(robotenv.parallel_env(scenario=sc), num_cycles=400)


def test_aec_api():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(robotenv.env(scenario="paper-fast"), num_cycles=50)


def test_parallel_seed():
    parallel_seed_test(lambda: robotenv.parallel_env(scenario="paper-fast"), num_cycles=50)


def test_aec_seed():
    seed_test(lambda: robotenv.env(scenario="paper-fast"), num_cycles=50)


def test_max_cycles():
    max_cycles_test(robotenv)


def test_render_rgb_and_human(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    render_test(
        lambda render_mode=None: robotenv.env(scenario="paper-fast", render_mode=render_mode)
    )


def test_render_rgb_image():
    env = robotenv.parallel_env(scenario="paper-fast", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.std() > 0  # something was drawn
    env.close()


def test_state():
    env = robotenv.parallel_env(scenario="paper-fast")
    env.reset(seed=0)
    s = env.state()
    assert env.state_space.contains(s)
    assert s.shape == (env.state_size,)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        state_test(
            robotenv.env(scenario="paper-fast"), robotenv.parallel_env(scenario="paper-fast")
        )


def test_creating_env_does_not_import_matplotlib():
    import subprocess
    import sys

    code = (
        "import sys, robotenv; e = robotenv.parallel_env(); e.reset(seed=0); "
        "e.step({a: e.action_space(a).sample() for a in e.agents}); "
        "print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _rollout(env, seed, steps, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(seed)
    traj = [np.stack(list(obs.values()))]
    rews = []
    for _ in range(steps):
        if not env.agents:
            break
        act = {a: rng.uniform(-0.7, 0.7, 2).astype(np.float32) for a in env.agents}
        obs, r, *_ = env.step(act)
        traj.append(np.stack(list(obs.values())))
        rews.append(list(r.values()))
    return np.array(traj), np.array(rews)


def test_multi_step_determinism_bit_for_bit():
    opts = {"start_noise": 0.05, "heading_noise": 0.5, "phase_noise": 0.3}
    a = _rollout(robotenv.parallel_env(scenario="paper-fast"), 3, 200, opts)
    b = _rollout(robotenv.parallel_env(scenario="paper-fast"), 3, 200, opts)
    assert a[0].shape[0] > 10
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = _rollout(robotenv.parallel_env(scenario="paper-fast"), 4, 200, opts)
    assert not np.array_equal(a[0][0], c[0][0])  # another seed gives another start


def test_reset_without_options_is_the_scenario_start():
    env = robotenv.parallel_env()
    _, infos = env.reset(seed=5)
    np.testing.assert_allclose(infos["robot_0"]["pose"], [0.25, 0.0, np.pi / 2])
    np.testing.assert_allclose(infos["robot_1"]["pose"], [-0.75, 0.0, -np.pi / 2])


def test_randomized_phases_reported_in_infos():
    env = robotenv.parallel_env(scenario="paper-fast")
    obs, infos = env.reset(seed=1, options={"phase_noise": 0.5})
    phases = [infos[a]["leader_phase"] for a in env.agents]
    assert phases[0] != 0.0 and abs(phases[0]) <= 0.5
    assert abs(phases[1] - np.pi) <= 0.5
    # the observation's phase field (t = 0) agrees with infos
    f = env.decode_observation(obs["robot_1"])
    np.testing.assert_allclose(f["leader_phase"], [np.cos(phases[1]), np.sin(phases[1])], atol=1e-6)


def test_pickle_and_cloudpickle():
    env = robotenv.parallel_env(scenario="paper-fast", render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    for dumps, loads in ((pickle.dumps, pickle.loads), (cloudpickle.dumps, cloudpickle.loads)):
        e2 = loads(dumps(env))
        act = {a: np.array([0.3, 0.2], np.float32) for a in env.agents}
        np.testing.assert_array_equal(e2.step(act)[0]["robot_0"], env.step(act)[0]["robot_0"])
        e2.render()


def test_registry():
    pz = pytest.importorskip("pettingzoo")
    if not hasattr(pz, "parallel_registry"):
        pytest.skip("this PettingZoo has no registry")
    env = pz.make("parallel", robotenv.ENV_ID, scenario="paper-fast")
    assert env.scenario.name == "paper-fast"
    aec = pz.make("aec", robotenv.ENV_ID)
    aec.reset(seed=0)
    assert aec.agents == ["robot_0", "robot_1"]


def test_truncation_at_episode_length():
    env = robotenv.parallel_env(scenario="paper-fast", max_cycles=7)
    env.reset(seed=0)
    stop = {a: np.zeros(2, np.float32) for a in env.agents}
    for k in range(7):
        _, _, terms, truncs, _ = env.step(stop)
        assert not any(terms.values())
        assert all(truncs.values()) == (k == 6)
    assert env.agents == []


def test_collision_ends_episode_for_all_by_default():
    sc = robotenv.get_scenario("paper-fast").replace(starts=((0.0, 0.0, 0.0), (0.2, 0.0, np.pi)))
    env = robotenv.parallel_env(scenario=sc)
    env.reset(seed=0)
    go = {a: np.array([0.7, 0.7], np.float32) for a in env.agents}
    for _ in range(5):
        _, rew, terms, truncs, infos = env.step(go)
        if any(terms.values()):
            break
    assert all(terms.values()) and not any(truncs.values())
    assert infos["robot_0"]["robot_collision"] and infos["robot_1"]["robot_collision"]
    assert infos["robot_0"]["reward_terms"]["collision"] == sc.weights.collision
    assert env.agents == []


def test_collision_mode_continue_records_and_goes_on():
    sc = robotenv.get_scenario("paper-fast").replace(starts=((0.0, 0.0, 0.0), (0.2, 0.0, np.pi)))
    env = robotenv.parallel_env(scenario=sc, collision_mode="continue")
    env.reset(seed=0)
    go = {a: np.array([0.7, 0.7], np.float32) for a in env.agents}
    hits = 0
    for _ in range(5):
        _, _, terms, _, infos = env.step(go)
        hits += infos["robot_0"]["robot_collision"]
        assert not any(terms.values())
    assert hits >= 1 and env.agents


def test_reward_is_minus_sum_of_terms():
    env = robotenv.parallel_env(scenario="paper-fast")
    env.reset(seed=0)
    _, rew, _, _, infos = env.step({a: np.array([0.5, 0.1], np.float32) for a in env.agents})
    for a in env.agents:
        assert rew[a] == pytest.approx(-sum(infos[a]["reward_terms"].values()))
        assert set(infos[a]["reward_terms"]) == {"tracking", "effort", "proximity", "collision"}


def test_saturation_reported():
    env = robotenv.parallel_env(scenario="paper-fast")
    env.reset(seed=0)
    _, _, _, _, infos = env.step({"robot_0": np.array([2.0, -0.7]), "robot_1": np.zeros(2)})
    sat = infos["robot_0"]["saturation"]
    assert sat["wheel_excess"] == pytest.approx(1.3)
    # after clipping to (0.7, -0.7) omega = 9.33 > 5 is cut to 5
    assert sat["omega_excess"] == pytest.approx(1.4 / 0.15 - 5.0)
    v_r, v_l = infos["robot_0"]["wheels"]
    assert abs(v_r - v_l) / 0.15 == pytest.approx(5.0)
    assert infos["robot_1"]["saturation"] == {"wheel_excess": 0.0, "omega_excess": 0.0}
