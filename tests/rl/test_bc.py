"""The PPO warm start: demonstrations of an MPC agent and behaviour cloning (agents.rl.bc)."""

import json

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import agents  # noqa: E402
import robotenv  # noqa: E402
from agents.rl.bc import (  # noqa: E402
    collect_demos,
    concat_demos,
    demo_seed,
    policy_actor,
    pretrain,
    world_infos,
)
from agents.rl.rewards import ShapedReward  # noqa: E402
from agents.rl.train import TrainConfig, train  # noqa: E402
from agents.rl.vector import VectorVecEnv  # noqa: E402
from robotenv.scenario import get_scenario  # noqa: E402

OPTS = {"start_noise": 0.05, "heading_noise": 0.3, "phase_noise": 0.2}


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Torch on one thread, as training sets it (two contend for the 2-core machine)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _short(name="paper-fast", steps=25):
    return get_scenario(name).replace(max_steps=steps)


def _model(sc, seed=0):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(
        VectorVecEnv(sc, 2, reset_options=OPTS, shaping=ShapedReward(), observation="body"),
        norm_obs=True, norm_reward=True, gamma=0.99, clip_obs=10.0,
    )
    return PPO("MlpPolicy", env, seed=seed, n_steps=64, batch_size=64,
               policy_kwargs={"net_arch": [32, 32]})


@pytest.mark.parametrize("agent", ["pso", "tracker"])
def test_demos_are_what_the_training_env_hands_the_policy(agent):
    sc = _short()
    demos = collect_demos([sc], agent=agent, episodes=2, seed=3, reset_options=OPTS,
                          shaping=ShapedReward(), observation="body")
    n = sc.n_robots
    assert demos.n_segments == 2 * n and demos.clipped == 0
    starts = np.flatnonzero(np.r_[True, demos.segment[1:] != demos.segment[:-1]])
    lengths = np.bincount(demos.segment)
    if agent == "pso":  # no contact: both episodes run to the time limit
        assert demos.truncated.all() and (lengths == sc.max_steps).all()
    for j in range(2):
        s = demo_seed(3, j)
        assert demos.seeds[j] == s
        segs = j * n + np.arange(n)
        # the training route replayed with the demo actions: the same inputs and rewards
        env = VectorVecEnv(sc, 1, reset_options=OPTS, shaping=ShapedReward(), observation="body")
        env.seed(s)
        obs = env.reset()
        # the agent in the parallel env (as evaluations run it) applies the demo actions
        penv = robotenv.parallel_env(scenario=sc)
        pobs, pinfos = penv.reset(seed=s, options=OPTS)
        ctrl = agents.make(agent, sc)
        ctrl.reset(s)
        for t in range(lengths[segs[0]]):
            idx = starts[segs] + t
            np.testing.assert_array_equal(obs, demos.obs[idx])
            act = ctrl.act(pobs, pinfos)
            np.testing.assert_array_equal(
                np.stack([act[a] for a in ctrl.agents]), demos.actions[idx]
            )
            obs, rew, done, infos = env.step(demos.actions[idx])
            np.testing.assert_array_equal(rew, demos.rewards[idx])
            pobs, _, _, _, pinfos = penv.step(act)
        assert done.all()
        np.testing.assert_array_equal(
            np.stack([i["terminal_observation"] for i in infos]), demos.final_obs[segs]
        )
        assert [i["TimeLimit.truncated"] for i in infos] == demos.truncated[segs].tolist()


def test_world_infos_give_the_parallel_env_infos():
    sc = get_scenario("paper-fast")
    venv = robotenv.vector_env(3, scenario=sc)
    vobs, vinfos = venv.reset(seed=10, options=OPTS)
    penv = robotenv.parallel_env(scenario=sc)
    _, pinfos = penv.reset(seed=11, options=OPTS)
    mine = world_infos(vinfos, 1, penv.possible_agents)
    for a in penv.possible_agents:
        np.testing.assert_array_equal(mine[a]["pose"], pinfos[a]["pose"])
        assert mine[a]["time"] == pinfos[a]["time"]
        assert mine[a]["leader_phase"] == pinfos[a]["leader_phase"]


@pytest.fixture(scope="module")
def demos():
    sc = _short(steps=80)
    return sc, collect_demos([sc], agent="pso", episodes=8, seed=1, reset_options=OPTS,
                             shaping=ShapedReward(), observation="body")


def test_cloning_reduces_the_held_out_errors_and_sets_normalization(demos):
    sc, d = demos
    model = _model(sc)
    res = pretrain(model, d, epochs=30, batch_size=128, learning_rate=3e-3, val_fraction=0.25)
    assert res.held_out == 4 * sc.max_steps and res.samples == 12 * sc.max_steps
    assert res.action_mse_after < 0.2 * res.action_mse_before
    assert res.value_mse_after < 0.5 * res.value_mse_before
    vn = model.get_vec_normalize_env()
    np.testing.assert_allclose(vn.obs_rms.mean, d.obs.astype(np.float64).mean(axis=0))
    assert vn.obs_rms.count == d.obs.shape[0] and vn.ret_rms.var > 0
    # log_std: the log of the held-out residual RMS per action dimension
    obs = vn.normalize_obs(d.obs).astype(np.float32)
    assert np.all(np.asarray(res.log_std) < -1.0)
    mean, _ = model.predict(obs, deterministic=True)
    assert np.isfinite(mean).all()


def test_cloning_is_deterministic_per_seed(demos):
    sc, d = demos
    params = []
    for _ in range(2):
        model = _model(sc, seed=4)
        pretrain(model, d, epochs=3, seed=5)
        params.append([p.detach().clone() for p in model.policy.parameters()])
    for a, b in zip(*params, strict=True):
        assert (a == b).all()
    again = collect_demos([sc], agent="pso", episodes=8, seed=1, reset_options=OPTS,
                          shaping=ShapedReward(), observation="body")
    for k in ("obs", "actions", "rewards", "segment", "final_obs", "truncated", "seeds"):
        np.testing.assert_array_equal(getattr(again, k), getattr(d, k))


def test_critic_off_leaves_the_value_net_and_log_std_given(demos):
    sc, d = demos
    model = _model(sc)
    before = [p.detach().clone() for p in model.policy.value_net.parameters()]
    res = pretrain(model, d, epochs=2, critic=False, log_std=-2.5)
    for a, b in zip(before, model.policy.value_net.parameters(), strict=True):
        assert (a == b).all()
    assert np.isnan(res.value_mse_after) and res.log_std == (-2.5, -2.5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"epochs": 0}, "epochs must be an int >= 1"),
        ({"batch_size": 0}, "batch_size must be an int >= 1"),
        ({"learning_rate": -1.0}, "learning_rate must be a number > 0"),
        ({"val_fraction": 1.0}, r"val_fraction must be a number in \[0, 1\)"),
        ({"log_std": float("nan")}, "log_std must be a finite number or None"),
    ],
)
def test_pretrain_bad_arguments(demos, kwargs, match):
    sc, d = demos
    with pytest.raises(ValueError, match=match):
        pretrain(_model(sc), d, **kwargs)


def test_pretrain_refuses_demos_of_another_size(demos):
    sc, d = demos
    with pytest.raises(ValueError, match="the policy takes"):
        pretrain(_model(sc), d._replace(obs=d.obs[:, :-1]))


def test_collect_demos_bad_arguments():
    sc = _short()
    with pytest.raises(ValueError, match="unknown demo agent 'nope'"):
        collect_demos([sc], agent="nope")
    with pytest.raises(ValueError, match="episodes must be an int >= 1"):
        collect_demos([sc], agent="tracker", episodes=0)
    with pytest.raises(ValueError, match="at least one scenario"):
        collect_demos([], agent="tracker")


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"bc_agent": "nope"}, "bc_agent must be None or an agent name"),
        ({"bc_agent": "ppo"}, "bc_agent must be None or an agent name"),
        ({"bc_agent": "pso", "algo": "sac"}, "the warm start is for PPO"),
        ({"bc_episodes": 0}, "bc_episodes must be an int >= 1"),
        ({"bc_epochs": 0}, "bc_epochs must be an int >= 1"),
        ({"bc_batch_size": 0}, "bc_batch_size must be an int >= 1"),
        ({"bc_learning_rate": 0.0}, "bc_learning_rate must be a number > 0"),
        ({"bc_log_std": 5.0}, r"bc_log_std must be None or a number in \[-20, 2\]"),
        ({"bc_val_fraction": 0.9}, r"bc_val_fraction must be a number in \[0, 0.5\]"),
        ({"bc_critic": 1}, "bc_critic must be True or False"),
        ({"bc_dagger_rounds": -1}, r"bc_dagger_rounds must be an int in \[0, 100\]"),
        ({"bc_dagger_episodes": 0}, "bc_dagger_episodes must be an int >= 1"),
        ({"timesteps": 0}, r"timesteps must be an int >= 1 \(>= 0 with bc_agent\)"),
    ],
)
def test_bad_bc_config(changes, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**changes)


def test_train_with_a_warm_start_only(tmp_path):
    config = TrainConfig(
        scenario="paper-fast", timesteps=0, bc_agent="pso", bc_episodes=2, bc_epochs=2,
        bc_dagger_rounds=1, bc_dagger_episodes=1,
        eval_freq=1000, n_eval_episodes=2, out=str(tmp_path), progress_bar=False,
    )
    res = train(config)
    assert res.timesteps == 0 and res.model_path.is_file() and res.vecnormalize_path.is_file()
    meta = json.loads(res.model_path.with_suffix(".json").read_text())
    bc = meta["bc"]
    assert bc["agent"] == "pso" and bc["episodes"] == 3 and bc["expert_samples"] == 2 * 2 * 314
    assert bc["dagger"][0]["episodes"] == 1
    assert bc["samples"] == bc["expert_samples"] + bc["dagger"][0]["samples"]
    assert bc["expert_fit"]["action_mse_after"] < bc["expert_fit"]["action_mse_before"]
    assert bc["dagger"][0]["fit"] == bc["fit"]
    assert meta["config"]["bc_agent"] == "pso" and bc["seconds"] > 0
    assert 0 <= bc["eval"]["collision_rate"] <= 1 and bc["eval"]["steady_rmse"] > 0
    with np.load(res.run_dir / "demos.npz") as z:
        assert z["obs"].shape[0] == bc["samples"]
    ctrl = agents.make("ppo", "paper-fast", model=str(res.model_path))
    assert ctrl.vecnormalize_path == res.vecnormalize_path


def test_dagger_the_actor_drives_and_the_agent_labels(demos):
    sc, d = demos
    model = _model(sc)
    pretrain(model, d, epochs=2)
    actor = policy_actor(model)
    part = collect_demos([sc], agent="pso", episodes=2, seed=1, reset_options=OPTS,
                         shaping=ShapedReward(), observation="body", actor=actor,
                         first_episode=8)
    assert part.seeds.tolist() == [demo_seed(1, 8), demo_seed(1, 9)]
    n = sc.n_robots
    lengths = np.bincount(part.segment)
    # replay: the env follows the actor's actions; the labels are the agent's at those states
    env = VectorVecEnv(sc, 1, reset_options=OPTS, shaping=ShapedReward(), observation="body")
    env.seed(demo_seed(1, 8))
    obs = env.reset()
    ctrl = agents.make("pso", sc)
    ctrl.reset(demo_seed(1, 8))
    for t in range(lengths[0]):
        idx = np.arange(n) * lengths[0] + t
        np.testing.assert_array_equal(obs, part.obs[idx])
        raw = obs[:, : env._layout.size]
        label = ctrl.act({a: raw[i] for i, a in enumerate(ctrl.agents)},
                         world_infos(env.last_infos, 0, ctrl.agents))
        np.testing.assert_array_equal(np.stack([label[a] for a in ctrl.agents]), part.actions[idx])
        obs, rew, _, _ = env.step(np.clip(actor(obs), -0.7, 0.7))
        np.testing.assert_array_equal(rew, part.rewards[idx])
    both = concat_demos([d, part])
    assert both.n_segments == d.n_segments + part.n_segments
    np.testing.assert_array_equal(both.segment[d.obs.shape[0]:], part.segment + d.n_segments)
    np.testing.assert_array_equal(both.obs, np.concatenate([d.obs, part.obs]))
    with pytest.raises(ValueError, match="at least one demo set"):
        concat_demos([])
