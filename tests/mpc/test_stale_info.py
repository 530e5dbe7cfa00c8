"""Controllers under env disturbances: what a real robot would see, and nothing else changed."""

from pathlib import Path

import numpy as np
import pytest
from record_actions import AGENTS, actions  # tests/mpc is on sys.path (pytest prepend)

import agents
import robotenv
from agents.base import read_world
from robotenv.dynamics import rollout
from robotenv.scenario import Disturbances, get_scenario

FIXTURE = Path(__file__).with_name("data") / "actions_v0.npz"


@pytest.mark.parametrize("name", AGENTS)
def test_off_gives_the_recorded_actions(name):
    """Actions recorded with the code before disturbances existed, to the last bit."""
    np.testing.assert_array_equal(actions(name), np.load(FIXTURE)[name])


def test_read_world_uses_observed_values():
    env = robotenv.parallel_env(scenario="ring-3")
    obs, infos = env.reset(seed=0, options={"obs_noise": 0.05, "delay_steps": 2})
    for _ in range(4):
        obs, _, _, _, infos = env.step({a: np.array([0.3, 0.2]) for a in env.agents})
    w = read_world(obs, infos, env.scenario)
    for i, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(w.pose[i], infos[a]["observed"]["pose"])
        assert not np.array_equal(w.pose[i], infos[a]["pose"])
        np.testing.assert_array_equal(w.others[i], infos[a]["observed"]["others_pose"])
    assert w.others_age.tolist() == [[0, 2, 2], [2, 0, 2], [2, 2, 0]]
    # without disturbances: the truth, and no per-robot views
    obs, infos = env.reset(seed=0)
    w = read_world(obs, infos, env.scenario)
    assert w.others is None and w.others_age is None
    np.testing.assert_array_equal(w.pose[0], infos["robot_0"]["pose"])


def _episode(options, steps, scenario="paper-fast", record=False):
    env = robotenv.parallel_env(scenario=scenario)
    # hold_yielding off: the predictions as broadcast, also in the rows of robots of right of way
    ctrl = agents.make("pso", scenario, seed=0, hold_yielding=False)
    obs, infos = env.reset(seed=0, options=options)
    ctrl.reset(seed=0)
    plans, fixed, worlds = [], [], []
    for _ in range(steps):
        act = ctrl.act(obs, infos)
        plans.append(ctrl.last_result.plan.copy())
        fixed.append(ctrl.problem.fixed.copy())
        worlds.append(ctrl.world)
        obs, _, terms, _, infos = env.step(act)
        assert not any(terms.values())
    return plans, fixed, worlds


def test_fresh_information_predicts_as_before():
    # drops on but so rare that none happens: the per-robot path, every age 0
    plans, fixed, worlds = _episode({"drop_prob": 1e-12}, 6)
    prob_n = 2
    b, dt = 0.15, 0.1
    for t in range(1, 6):
        assert worlds[t].others_age.max() == 0
        shifted = np.concatenate([plans[t - 1][:, 1:], plans[t - 1][:, -1:]], axis=1)
        expect = rollout(worlds[t].pose, shifted, b, dt)[..., :2]
        for i in range(prob_n):
            np.testing.assert_allclose(fixed[t][i, 1 - i], expect[1 - i], atol=1e-12)


@pytest.mark.parametrize("k", [1, 3])
def test_delayed_information_uses_the_plan_of_then(k):
    plans, fixed, worlds = _episode({"delay_steps": k}, 10)
    N = fixed[0].shape[2]
    for t in range(k + 2, 10):
        w = worlds[t]
        for i, j in ((0, 1), (1, 0)):
            a = int(w.others_age[i, j])
            assert a == k
            old = plans[t - 1 - a][j]  # the plan j broadcast a steps before the usual one
            ext = np.concatenate([old[1:], np.repeat(old[-1:], a + 1, axis=0)])
            poses = rollout(w.others[i, j], ext, 0.15, 0.1)
            np.testing.assert_allclose(fixed[t][i, j], poses[a:a + N, :2], atol=1e-12)
            # the received pose is the true pose of a steps ago
            np.testing.assert_array_equal(w.others[i, j], worlds[t - a].pose[j])


def test_before_the_first_broadcast_the_received_velocity_is_held():
    plans, fixed, worlds = _episode({"delay_steps": 4}, 3)
    w = worlds[2]  # the plans j sent are younger than the information i has
    v, om = w.others_velocity[0, 1]
    np.testing.assert_allclose(
        fixed[2][0, 1],
        rollout(w.others[0, 1], np.tile([v + 0.075 * om, v - 0.075 * om], (fixed[2].shape[2]
                                                                          + 2, 1)),
                0.15, 0.1)[2:, :2],
        atol=1e-12,
    )


@pytest.mark.parametrize("name", ["pso", "ws", "mopso"])
def test_controllers_run_with_every_disturbance(name):
    sc = get_scenario("paper-fast").replace(disturbances=Disturbances(
        obs_noise=0.005, obs_heading_noise=0.01, others_noise=0.01, actuation_noise=0.01,
        wheel_base_factor=1.05, wheel_accel_limit=5.0, delay_steps=2, drop_prob=0.1,
    ))
    env = robotenv.parallel_env(scenario=sc)
    ctrl = agents.make(name, sc, seed=0)
    obs, infos = env.reset(seed=0)
    ctrl.reset(seed=0)
    errs = []
    for _ in range(60):
        obs, _, terms, _, infos = env.step(ctrl.act(obs, infos))
        assert not any(terms.values())
        errs.append(max(infos[a]["tracking_error"] for a in env.possible_agents))
    assert np.all(np.isfinite(errs)) and errs[-1] < 0.5

