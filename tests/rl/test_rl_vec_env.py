"""The parameter-sharing vector env: SB3's conventions, truncation, seeding, reset options."""

import math

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize  # noqa: E402

from agents.rl._deps import require  # noqa: E402
from agents.rl.rewards import ShapedReward  # noqa: E402
from agents.rl.single import SingleAgentEnv  # noqa: E402
from agents.rl.vec_env import EPISODE_METRICS, ParallelVecEnv, make_vec_env  # noqa: E402
from robotenv import Lissajous, ObservationLayout, Obstacle, Scenario, get_scenario  # noqa: E402

ROUTES = ["robotenv", "supersuit"]
# observation length of paper-fast (2 robots, 3 look-ahead points, 2 obstacle slots)
OBS = ObservationLayout(get_scenario("paper-fast")).size
NOISE = {"start_noise": 0.1, "heading_noise": 0.5, "phase_noise": 0.5}


def short(steps=5):
    return get_scenario("paper-fast").replace(max_steps=steps)


def crash_scenario():
    """One robot 0.3 m in front of an obstacle, facing it: full speed hits it in 2 steps."""
    return Scenario(
        name="crash",
        leaders=(Lissajous(w0=0.2),),
        starts=((0.0, 0.0, 0.0),),
        obstacles=(Obstacle(0.3, 0.0, 0.1),),
        max_steps=50,
    )


def step_n(venv, n, action=0.0):
    out = None
    for _ in range(n):
        out = venv.step(np.full((venv.num_envs, 2), action, np.float32))
    return out


@pytest.mark.parametrize("route", ROUTES)
def test_shapes_and_dtypes(route):
    venv = make_vec_env("paper-fast", 3, seed=0, route=route, monitor=False)
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == 6  # 3 copies x 2 robots
    assert venv.observation_space.shape == (OBS,) and venv.action_space.shape == (2,)
    obs = venv.reset()
    assert obs.shape == (6, OBS) and obs.dtype == np.float32
    assert all(venv.observation_space.contains(o) for o in obs)
    actions = np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])
    obs, rew, done, infos = venv.step(actions)
    assert obs.shape == (6, OBS) and obs.dtype == np.float32
    assert rew.shape == (6,) and np.issubdtype(rew.dtype, np.floating)
    assert done.shape == (6,) and done.dtype == bool and not done.any()
    assert isinstance(infos, (list, tuple)) and len(infos) == 6
    assert all(isinstance(i, dict) and "tracking_error" in i for i in infos)
    venv.close()


@pytest.mark.parametrize("route", ROUTES)
def test_truncation_reaches_sb3_as_timelimit(route):
    venv = make_vec_env(short(5), 2, seed=0, route=route, monitor=False)
    venv.reset()
    obs, _, done, infos = step_n(venv, 4)
    assert not done.any()
    obs, _, done, infos = step_n(venv, 1)
    assert done.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        term = info["terminal_observation"]
        assert term.shape == (OBS,) and venv.observation_space.contains(term)
        assert term[6] == pytest.approx(0.5)  # time field of the last state: 5 steps of 0.1 s
        assert info["ep_length"] == 5 and info["ep_collision"] == 0.0
        assert set(EPISODE_METRICS) <= set(info)
    # the returned observations are the next episode's first (auto-reset)
    assert np.all(obs[:, 6] == 0.0)
    venv.close()


@pytest.mark.parametrize("route", ROUTES)
def test_collision_is_a_termination(route):
    venv = make_vec_env(crash_scenario(), 1, seed=0, route=route, monitor=False)
    venv.reset()
    for _ in range(10):
        _, _, done, infos = step_n(venv, 1, action=0.7)
        if done.any():
            break
    assert done.all()
    assert infos[0]["TimeLimit.truncated"] is False
    assert infos[0]["ep_collision"] == 1.0
    assert infos[0]["ep_min_obstacle_clearance"] < 0
    venv.close()


def test_truncation_bootstraps_in_sb3():
    """SB3's on-policy buffer adds gamma * V(terminal_observation) on truncation only."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    venv = make_vec_env(short(8), 1, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=8, n_epochs=1, seed=0, device="cpu")
    seen = []

    from stable_baselines3.common.callbacks import BaseCallback

    class Spy(BaseCallback):
        def _on_step(self):
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    seen.append(info["TimeLimit.truncated"])
            return True

    model.set_logger(Logger(folder=None, output_formats=[]))  # no /tmp/SB3-* folder
    model.learn(16, callback=Spy())
    assert seen and all(seen)


def test_seeding_and_reset_options():
    def first_obs(seed, options=NOISE):
        venv = make_vec_env("paper-fast", 2, seed=seed, reset_options=options, monitor=False)
        obs = venv.reset()
        venv.close()
        return obs

    a, b, c = first_obs(0), first_obs(0), first_obs(1)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a[:2], a[2:])  # copies are seeded apart
    nominal = first_obs(0, options={})
    np.testing.assert_array_equal(nominal[:2], nominal[2:])
    assert not np.array_equal(nominal, a)


@pytest.mark.parametrize("route", ROUTES)
def test_reset_options_apply_to_automatic_resets(route):
    venv = make_vec_env(short(3), 1, seed=0, reset_options=NOISE, route=route, monitor=False)
    nominal = make_vec_env(short(3), 1, seed=0, monitor=False).reset()
    firsts = [venv.reset()]
    for _ in range(3):
        obs, *_ = step_n(venv, 3)
        firsts.append(obs)
    for obs in firsts:
        assert not np.allclose(obs[:, :2], nominal[:, :2])  # start positions are perturbed
    assert not np.allclose(firsts[1], firsts[2])  # and drawn anew every episode
    venv.close()


def test_set_options_merges_for_one_reset():
    venv = ParallelVecEnv("paper-fast", 1, reset_options={"phase_noise": 0.0})
    venv.seed(0)
    venv.set_options({"start_noise": 0.2})
    moved = venv.reset()
    again = venv.reset()
    nominal = ParallelVecEnv("paper-fast", 1).reset()
    assert not np.allclose(moved[:, :2], nominal[:, :2])
    np.testing.assert_allclose(again[:, :2], nominal[:, :2])


def test_bad_options_fail_at_construction():
    with pytest.raises(ValueError, match="unknown reset option"):
        ParallelVecEnv("paper-fast", 1, reset_options={"start_nois": 0.1})
    with pytest.raises(ValueError, match="n_envs"):
        ParallelVecEnv("paper-fast", 0)
    with pytest.raises(ValueError, match="route"):
        make_vec_env("paper-fast", 1, route="gym")
    with pytest.raises(ValueError, match="settle_time"):
        ParallelVecEnv("paper-fast", 1, settle_time=-1.0)


def test_monitor_and_normalize_wrap():
    venv = make_vec_env(short(4), 2, seed=0)
    assert isinstance(venv, VecMonitor)
    venv = VecNormalize(venv)
    venv.reset()
    _, _, done, infos = step_n(venv, 4)
    assert done.all()
    assert all("episode" in i and i["episode"]["l"] == 4 for i in infos)


def test_episode_metrics_values():
    venv = make_vec_env(short(20), 1, seed=0, monitor=False)
    venv.reset()
    _, _, done, infos = step_n(venv, 20)
    assert done.all()
    for info in infos:
        assert 0 < info["ep_steady_rmse"] < 3 and 0 < info["ep_tracking_rmse"] < 3
        assert info["ep_min_robot_distance"] > 0.16
        assert math.isfinite(info["ep_env_return"]) and info["ep_env_return"] < 0


def test_shaped_reward_keeps_env_reward_in_infos():
    venv = make_vec_env("paper-fast", 1, seed=0, shaping=ShapedReward(), monitor=False)
    venv.reset()
    _, rew, _, infos = step_n(venv, 1)
    assert all(r > 0 for r in rew)  # alive bonus above the step costs
    assert all(i["env_reward"] < 0 for i in infos)


@pytest.mark.parametrize(
    "field, value",
    [("alive_bonus", -1.0), ("tracking", float("nan")), ("collision", float("inf"))],
)
def test_shaped_reward_rejects_bad_weights(field, value):
    with pytest.raises(ValueError, match=f"ShapedReward.{field}"):
        ShapedReward(**{field: value})


@pytest.mark.parametrize("scenario", ["single", "paper-fast"])
def test_single_agent_adapter_passes_sb3_check_env(scenario):
    with pytest.warns(UserWarning, match="symmetric and normalized Box action space"):
        check_env(SingleAgentEnv(scenario, shaping=ShapedReward()), warn=True)


def test_missing_dependency_names_the_extra():
    with pytest.raises(ImportError, match=r'pip install "robotenv\[rl\]"'):
        require("surely_not_an_installed_module_for_robotenv")
