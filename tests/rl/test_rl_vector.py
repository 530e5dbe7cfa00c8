"""The "vector" route: SB3's VecEnv conventions, and the same numbers as the "robotenv" route."""

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize  # noqa: E402

from agents.rl.rewards import ShapedReward  # noqa: E402
from agents.rl.vec_env import EPISODE_METRICS, make_vec_env  # noqa: E402
from agents.rl.vector import VectorVecEnv  # noqa: E402
from robotenv import Lissajous, ObservationLayout, Obstacle, Scenario, get_scenario  # noqa: E402

NOISE = {"start_noise": 0.1, "heading_noise": 0.5, "phase_noise": 0.5}


def tight():
    return Scenario(
        name="tight",
        leaders=(Lissajous(w0=0.2), Lissajous(w0=0.2, phase=np.pi)),
        starts=((0.5, 0.0, np.pi / 2), (-0.5, 0.0, -np.pi / 2)),
        obstacles=(Obstacle(0.0, 0.0, 0.2), Obstacle(0.8, 0.4, 0.1)),
        max_steps=40,
    )


@pytest.mark.parametrize("observation", ["env", "body"])
@pytest.mark.parametrize("mode", ["terminate", "continue"])
def test_same_numbers_as_the_parallel_route(observation, mode):
    """Same seeds and actions: same observations, rewards, dones and episode-end infos."""
    kw = dict(
        seed=3,
        reset_options=NOISE,
        shaping=ShapedReward(),
        observation=observation,
        collision_mode=mode,
        monitor=False,
    )
    new = make_vec_env(tight(), 3, route="vector", **kw)
    old = make_vec_env(tight(), 3, route="robotenv", **kw)
    assert new.observation_space == old.observation_space
    np.testing.assert_array_equal(new.reset(), old.reset())
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(150):
        act = rng.uniform(-0.9, 0.9, (new.num_envs, 2)).astype(np.float32)
        o1, r1, d1, i1 = new.step(act)
        o2, r2, d2, i2 = old.step(act)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        assert r1.dtype == np.float32 and d1.dtype == bool
        for s in np.flatnonzero(d1):
            ends += 1
            assert i1[s]["TimeLimit.truncated"] == i2[s]["TimeLimit.truncated"]
            np.testing.assert_array_equal(
                i1[s]["terminal_observation"], i2[s]["terminal_observation"]
            )
            for key in EPISODE_METRICS:
                np.testing.assert_allclose(i1[s][key], i2[s][key], rtol=1e-12, err_msg=key)
        assert all(i1[s] == {} for s in np.flatnonzero(~d1))
    assert ends > 0


def test_vecenv_api_and_spaces():
    venv = make_vec_env("paper-fast", 3, seed=0, route="vector", monitor=False, observation="body")
    assert isinstance(venv, VecEnv) and isinstance(venv, VectorVecEnv)
    assert venv.num_envs == 6
    obs = venv.reset()
    assert obs.shape == (6, venv.observation_space.shape[0]) and obs.dtype == np.float32
    assert all(venv.observation_space.contains(o) for o in obs)
    actions = np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])
    obs, rew, done, infos = venv.step(actions)
    assert rew.shape == (6,) and done.shape == (6,) and len(infos) == 6
    assert venv.last_infos["pose"].shape == (3, 2, 3)
    assert venv.get_attr("scenario")[0].name == "paper-fast"
    assert venv.env_is_wrapped(VecMonitor) == [False] * 6
    assert venv.render_mode is None


def test_truncation_terminal_observation_and_monitor():
    sc = get_scenario("paper-fast").replace(max_steps=4)
    venv = VecNormalize(make_vec_env(sc, 2, seed=0, route="vector"))
    venv.reset()
    for _ in range(4):
        _, _, done, infos = venv.step(np.zeros((4, 2), np.float32))
    assert done.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == 4 and info["ep_length"] == 4
        assert info["terminal_observation"].shape == (ObservationLayout(sc).size,)


def test_set_options_for_one_reset_then_the_defaults():
    venv = VectorVecEnv("paper-fast", 1, reset_options={"phase_noise": 0.0})
    venv.seed(0)
    venv.set_options({"start_noise": 0.2})
    moved = venv.reset()
    again = venv.reset()
    nominal = VectorVecEnv("paper-fast", 1).reset()
    assert not np.allclose(moved[:, :2], nominal[:, :2])
    np.testing.assert_allclose(again[:, :2], nominal[:, :2])
    with pytest.raises(ValueError, match="unknown reset option"):
        VectorVecEnv("paper-fast", 1, reset_options={"start_nois": 0.1})
    with pytest.raises(ValueError, match="n_envs"):
        VectorVecEnv("paper-fast", 0)


def test_tiny_ppo_run_on_the_vector_route():
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    venv = make_vec_env(
        get_scenario("paper-fast").replace(max_steps=16),
        8,
        seed=0,
        route="vector",
        shaping=ShapedReward(),
        observation="body",
    )
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.set_logger(Logger(folder=None, output_formats=[]))  # no /tmp/SB3-* folder
    model.learn(2 * 16 * venv.num_envs)
    assert model.num_timesteps == 2 * 16 * venv.num_envs
    assert len(model.ep_info_buffer) == 2 * venv.num_envs  # every robot-episode was monitored


def test_stagger_cuts_each_first_episode_once_as_a_time_limit():
    """A staggered world's first episode ends after its drawn length as a truncation; the
    next episode is the one its automatic reset would draw, and runs to the full limit."""
    sc = get_scenario("paper-fast").replace(max_steps=8)
    e, n = 5, sc.n_robots
    plain = VectorVecEnv(sc, e, reset_options=NOISE, shaping=ShapedReward())
    cut = VectorVecEnv(sc, e, reset_options=NOISE, shaping=ShapedReward(), stagger=True)
    again = VectorVecEnv(sc, e, reset_options=NOISE, shaping=ShapedReward(), stagger=True)
    for venv in (plain, cut, again):
        venv.seed(3)
    obs_p, obs_c = plain.reset(), cut.reset()
    again.reset()
    np.testing.assert_array_equal(obs_p, obs_c)
    lengths = cut._cut.copy()
    np.testing.assert_array_equal(lengths, again._cut)  # drawn from the seed
    assert lengths.min() >= 1 and lengths.max() <= sc.max_steps
    rng = np.random.default_rng(0)
    plain_obs = [obs_p]
    plain_dones = []
    for _ in range(2 * sc.max_steps):
        o, _, d, _ = plain.step(rng.uniform(-0.2, 0.2, (e * n, 2)).astype(np.float32))
        plain_obs.append(o)
        plain_dones.append(d)
    rng = np.random.default_rng(0)
    ends: dict[int, list[int]] = {k: [] for k in range(e)}
    for t in range(1, 2 * sc.max_steps + 1):
        acts = rng.uniform(-0.2, 0.2, (e * n, 2)).astype(np.float32)
        o, r, d, infos = cut.step(acts)
        for k in range(e):
            s = slice(k * n, (k + 1) * n)
            if d[k * n]:
                ends[k].append(t)
                assert all(infos[j]["TimeLimit.truncated"] for j in range(k * n, (k + 1) * n))
                first = len(ends[k]) == 1
                if first and t < sc.max_steps:
                    # the cut episode ends where the unstaggered world was at step t
                    term = np.stack(
                        [infos[j]["terminal_observation"] for j in range(k * n, (k + 1) * n)]
                    )
                    np.testing.assert_array_equal(term, plain_obs[t][s])
                    # and its next episode starts as the unstaggered world's second one
                    np.testing.assert_array_equal(o[s], plain_obs[sc.max_steps][s])
            elif t < lengths[k]:
                np.testing.assert_array_equal(o[s], plain_obs[t][s])
    for k in range(e):
        first = int(lengths[k])
        later = [first + sc.max_steps * j for j in (1, 2)]
        expect = [first] + [t for t in later if t <= 2 * sc.max_steps]
        assert ends[k] == expect, (k, first, ends[k])


def test_stagger_needs_the_vector_route():
    with pytest.raises(ValueError, match="stagger needs the 'vector' route"):
        make_vec_env("paper-fast", 2, route="robotenv", stagger=True)
    with pytest.raises(ValueError, match="stagger must be True or False"):
        VectorVecEnv("paper-fast", 2, stagger=1)

    from agents.rl.train import TrainConfig

    with pytest.raises(ValueError, match="TrainConfig.stagger needs route='vector'"):
        TrainConfig(route="robotenv", stagger=True)
    with pytest.raises(ValueError, match="TrainConfig.stagger must be True or False"):
        TrainConfig(stagger="yes")
