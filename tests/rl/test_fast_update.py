"""The written-out PPO update: autograd's gradients, LeanPPO's updates, its fallbacks."""

import copy
import pickle

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from _ppo_runs import Rows, training_venv  # noqa: E402  (tests/rl)
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.logger import Logger  # noqa: E402
from torch.nn import functional as F  # noqa: E402

import agents.rl.fast_update as fast_update_module  # noqa: E402
from agents.rl.fast_update import fast_update_supported, minibatch_gradients  # noqa: E402
from agents.rl.lean_normalize import LeanVecNormalize  # noqa: E402
from agents.rl.lean_ppo import LeanPPO, _evaluate_actions  # noqa: E402
from agents.rl.rewards import ShapedReward  # noqa: E402
from agents.rl.train import (  # noqa: E402
    TrainConfig,
    _make_model,
    _use_fused_adam,
    distribution_checks,
)
from agents.rl.vec_env import make_vec_env  # noqa: E402
from robotenv import get_scenario  # noqa: E402

UPDATES = 3


def _policy(net_arch, obs_dim=7, action_dim=2, seed=0, log_std_init=-0.5):
    """A LeanPPO's MlpPolicy on a Box env of the given sizes (parameters from ``seed``)."""
    gym = pytest.importorskip("gymnasium")

    class Box(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(obs_dim, np.float32), {}

        def step(self, action):
            return np.zeros(obs_dim, np.float32), 0.0, False, False, {}

    model = LeanPPO("MlpPolicy", Box(), n_steps=8, batch_size=8, seed=seed, device="cpu",
                    fast_update=True,
                    policy_kwargs={"net_arch": net_arch, "log_std_init": log_std_init})
    return model


def _autograd(policy, batch, clip_range, clip_range_vf, ent_coef, vf_coef, normalize):
    """PPO.train's minibatch loss (LeanPPO's expressions) and its gradients by autograd."""
    policy.zero_grad()
    values, log_prob, entropy = _evaluate_actions(policy, batch["obs"], batch["actions"])
    values = values.flatten()
    adv = batch["advantages"]
    if normalize and len(adv) > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    ratio = torch.exp(log_prob - batch["old_log_prob"])
    pg = -torch.min(adv * ratio, adv * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)).mean()
    old = batch["old_values"]
    pred = values if clip_range_vf is None else old + torch.clamp(
        values - old, -clip_range_vf, clip_range_vf
    )
    vloss = F.mse_loss(batch["returns"], pred)
    ent = -torch.mean(entropy)
    loss = pg + ent_coef * ent + vf_coef * vloss
    loss.backward()
    with torch.no_grad():
        kl = torch.mean((ratio - 1) - torch.log(ratio))
        clipped = torch.mean((torch.abs(ratio - 1) > clip_range).float())
    grads = {name: q.grad.clone() for name, q in policy.named_parameters()}
    stats = [pg.item(), clipped.item(), vloss.item(), ent.item(), kl.item(), loss.item()]
    return grads, np.array(stats)


def _batch(policy, b, rng):
    """A random minibatch whose old log-probabilities put ratios on both sides of the clip."""
    obs = torch.as_tensor(rng.normal(size=(b, policy.observation_space.shape[0])),
                          dtype=torch.float32)
    a = policy.action_space.shape[0]
    with torch.no_grad():
        mean = policy.action_net(policy.mlp_extractor.forward_actor(obs))
        values = policy.value_net(policy.mlp_extractor.forward_critic(obs)).flatten()
        actions = mean + torch.exp(policy.log_std) * torch.as_tensor(
            rng.normal(size=(b, a)), dtype=torch.float32
        )
        _, log_prob, _ = _evaluate_actions(policy, obs, actions)
    f32 = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
    return {
        "obs": obs,
        "actions": actions,
        "old_log_prob": log_prob + f32(rng.normal(0, 0.3, b)),
        "advantages": f32(rng.normal(0.2, 1.0, b)),
        "returns": values + f32(rng.normal(0, 0.5, b)),
        "old_values": values + f32(rng.normal(0, 0.3, b)),
    }


GRADIENT_CASES = [
    # net_arch, obs_dim, action_dim, batch, clip_vf, ent_coef, normalize
    ([128, 128], 59, 2, 512, None, 0.0, True),
    ([32, 32], 7, 2, 64, 0.2, 0.01, True),
    ([16], 5, 3, 33, None, 0.05, False),
    ([24, 16, 8], 4, 1, 17, 0.1, 0.0, True),
    ([8, 8], 3, 2, 1, 0.3, 0.0, True),  # one sample: no advantage normalization
]


@pytest.mark.parametrize("case", range(len(GRADIENT_CASES)))
def test_gradients_are_autograds(case):
    net_arch, obs_dim, action_dim, b, clip_vf, ent_coef, normalize = GRADIENT_CASES[case]
    model = _policy(net_arch, obs_dim, action_dim, seed=case)
    policy = model.policy
    assert fast_update_supported(model)
    rng = np.random.default_rng(case)
    for _ in range(3):
        batch = _batch(policy, b, rng)
        kw = {"clip_range": 0.2, "clip_range_vf": clip_vf, "ent_coef": ent_coef, "vf_coef": 0.5}
        ref, ref_stats = _autograd(policy, batch, normalize=normalize, **kw)
        grads, stats = minibatch_gradients(policy, batch, normalize_advantage=normalize, **kw)
        if b > 8:  # the batch exercises both sides of the clip and of the minimum
            assert 0 < ref_stats[1] < 1
        assert ref.keys() == grads.keys()
        for name in ref:
            # float32 products and sums in another order: relative 1e-5 of the tensor's scale
            scale = ref[name].abs().max().item()
            torch.testing.assert_close(grads[name], ref[name], rtol=1e-5, atol=1e-5 * scale,
                                       msg=name)
        np.testing.assert_allclose(stats, ref_stats, rtol=1e-5, atol=1e-7)


def _run(hyperparams, fused, fast):
    """``UPDATES`` rollouts and updates of LeanPPO on the vector route from seed 0."""
    venv = training_venv(LeanVecNormalize)
    model = LeanPPO("MlpPolicy", venv, seed=0, device="cpu", fast_update=fast,
                    **copy.deepcopy(hyperparams))
    if fused:
        _use_fused_adam(model.policy)
    rows = Rows()
    model.set_logger(Logger(folder=None, output_formats=[rows]))
    with distribution_checks(False):  # as train runs: the lean rollout
        model.learn(UPDATES * model.n_steps * venv.num_envs)
    venv.close()
    last = {k: v for k, v in model.logger.name_to_value.items() if k.startswith("train/")}
    return model, [*rows.rows, last]


UPDATE_CASES = {
    # TrainConfig's shape of policy and target_kl, fused Adam
    "defaults": (
        {
            "n_steps": 32,
            "batch_size": 64,
            "n_epochs": 4,
            "target_kl": 0.03,
            "max_grad_norm": 0.5,
            "policy_kwargs": {"net_arch": [32, 32], "log_std_init": -1.6},
        },
        True,
    ),
    # a short last minibatch, value clipping, a clip-range schedule, entropy bonus, no
    # advantage normalization, separate (flatten) extractors, Adam's per-tensor loop
    "vf clip, schedules": (
        {
            "n_steps": 20,
            "batch_size": 25,
            "n_epochs": 3,
            "clip_range": lambda p: 0.1 + 0.2 * p,
            "clip_range_vf": 0.3,
            "ent_coef": 0.01,
            "vf_coef": 0.7,
            "normalize_advantage": False,
            "target_kl": None,
            "max_grad_norm": 0.3,
            "policy_kwargs": {"net_arch": [24, 24], "share_features_extractor": False},
        },
        False,
    ),
    # a target_kl so small that every update stops early
    "early stop": (
        {
            "n_steps": 32,
            "batch_size": 32,
            "n_epochs": 5,
            "learning_rate": 3e-3,
            "target_kl": 1e-4,
            "policy_kwargs": {"net_arch": [16]},
        },
        True,
    ),
}


@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size")  # the short one
@pytest.mark.parametrize("case", list(UPDATE_CASES))
def test_updates_agree_with_the_lean_update(case, monkeypatch):
    """Three rollouts and updates from one state: parameters, Adam state and logs agree.

    The two differ by float32 rounding (the products are blocked differently, the loss terms
    are float64): gradients agree to about 1e-6 relative (the test above), and each later
    rollout acts with the updated policy, so its data moves by as much. Measured for these
    cases after three updates (up to 48 Adam steps, each moving a parameter by up to about
    the learning rate): parameters within 1.2e-7 (they are of order 0.1-1), Adam's moments
    within 7e-7 of each tensor's largest value, logged values within 7e-5 relative (the
    small ones, such as ``approx_kl`` of order 1e-4, within 3e-8). The bounds leave a factor
    of about 100 for other BLAS builds; a wrong term (a missing factor, a sign, a dropped
    clip) moves a parameter by the order of the learning rate, 1e-4 or more.
    """
    hyperparams, fused = UPDATE_CASES[case]
    calls = []
    original = fast_update_module.fast_train

    def counted(model):
        calls.append(model._n_updates)
        return original(model)

    monkeypatch.setattr(fast_update_module, "fast_train", counted)
    ref, ref_rows = _run(hyperparams, fused, fast=False)
    assert calls == []
    new, new_rows = _run(hyperparams, fused, fast=True)
    assert len(calls) == UPDATES and fast_update_supported(new)
    assert new._n_updates == ref._n_updates
    if case == "early stop":
        assert ref._n_updates < UPDATES * hyperparams["n_epochs"]
    else:
        assert ref._n_updates == UPDATES * hyperparams["n_epochs"]
    a, b = ref.policy.state_dict(), new.policy.state_dict()
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(b[key], a[key], rtol=0, atol=1e-5, msg=key)
    sa, sb = ref.policy.optimizer.state_dict(), new.policy.optimizer.state_dict()
    assert sa["state"].keys() == sb["state"].keys()
    for idx, state in sa["state"].items():
        assert torch.equal(state["step"], sb["state"][idx]["step"])
        for name in ("exp_avg", "exp_avg_sq"):
            ref_value, value = state[name], sb["state"][idx][name]
            scale = ref_value.abs().max().item()
            torch.testing.assert_close(value, ref_value, rtol=0, atol=1e-4 * scale + 1e-12,
                                       msg=(idx, name))
    assert len(ref_rows) == len(new_rows) == UPDATES
    for r, q in zip(ref_rows, new_rows, strict=True):
        assert r.keys() == q.keys() and "train/approx_kl" in r
        for key in r:
            assert q[key] == pytest.approx(r[key], rel=1e-4, abs=1e-6), key
    # the buffer is left as SB3's get() leaves it (flattened), for whatever reads it next
    assert new.rollout_buffer.generator_ready


def test_fast_update_is_deterministic():
    hyperparams, fused = UPDATE_CASES["defaults"]
    one, rows1 = _run(hyperparams, fused, fast=True)
    two, rows2 = _run(hyperparams, fused, fast=True)
    for key, value in one.policy.state_dict().items():
        assert torch.equal(value, two.policy.state_dict()[key]), key
    assert rows1 == rows2


@pytest.mark.parametrize(
    "policy_kwargs",
    [
        {"net_arch": [16, 16], "activation_fn": torch.nn.ReLU},
        {"net_arch": {"pi": [16], "vf": [16, 16]}},
        {"net_arch": {"pi": [16, 8], "vf": [16, 16]}},
        {"net_arch": []},
    ],
)
def test_other_policies_take_the_lean_update(policy_kwargs, monkeypatch):
    """Not the default shape: fast_train is not called and the update is the lean one."""
    hyperparams = {**UPDATE_CASES["defaults"][0], "policy_kwargs": policy_kwargs}
    calls = []
    monkeypatch.setattr(fast_update_module, "fast_train", lambda m: calls.append(m))
    ref, ref_rows = _run(hyperparams, True, fast=False)
    new, new_rows = _run(hyperparams, True, fast=True)
    assert calls == [] and not fast_update_supported(new)
    for key, value in ref.policy.state_dict().items():
        assert torch.equal(value, new.policy.state_dict()[key]), key
    assert ref_rows == new_rows


def test_unsupported_optimizers_and_spaces():
    model = _policy([8, 8])
    assert fast_update_supported(model)
    policy = model.policy
    policy.optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3, weight_decay=1e-4)
    assert not fast_update_supported(model)
    policy.optimizer = torch.optim.SGD(policy.parameters(), lr=1e-3)
    assert not fast_update_supported(model)
    cart = LeanPPO("MlpPolicy", "CartPole-v1", n_steps=16, batch_size=16, device="cpu",
                   fast_update=True)
    assert not fast_update_supported(cart)
    sde = LeanPPO("MlpPolicy", "Pendulum-v1", n_steps=16, batch_size=16, device="cpu",
                  use_sde=True, fast_update=True)
    assert not fast_update_supported(sde)
    with pytest.raises(ValueError, match="fast_update"):
        LeanPPO("MlpPolicy", "Pendulum-v1", fast_update=1)


def test_saved_fast_model_is_a_plain_ppo_model(tmp_path):
    model = LeanPPO("MlpPolicy", "Pendulum-v1", n_steps=16, batch_size=16, n_epochs=2,
                    device="cpu", fast_update=True, seed=0)
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(32)
    assert fast_update_supported(model)
    model.save(tmp_path / "m.zip")
    plain = PPO.load(tmp_path / "m.zip", device="cpu")
    assert type(plain) is PPO and not hasattr(plain, "fast_update")
    for key, value in model.policy.state_dict().items():
        assert torch.equal(value, plain.policy.state_dict()[key]), key
    saved = plain.policy.optimizer.state_dict()["state"]
    for idx, state in model.policy.optimizer.state_dict()["state"].items():
        for name, value in state.items():
            assert torch.equal(value, saved[idx][name]), (idx, name)
    # a loaded model keeps training with the fast update, from the saved Adam state
    again = LeanPPO.load(tmp_path / "m.zip", device="cpu", fast_update=True)
    again.set_env(model.get_env())
    again.set_logger(Logger(folder=None, output_formats=[]))
    again.learn(32, reset_num_timesteps=False)
    step = again.policy.optimizer.state_dict()["state"][0]["step"].item()
    assert step == 2 * 2 * 32 / 16


def test_train_config_passes_fast_update(tmp_path):
    venv = make_vec_env("paper-fast", 1, seed=0, route="vector", monitor=False)
    assert TrainConfig().fast_update is True
    for flag in (True, False):
        model = _make_model(TrainConfig(out=str(tmp_path), fast_update=flag, eval_freq=0), venv)
        assert type(model) is LeanPPO and model.fast_update is flag
        assert fast_update_supported(model)
    venv.close()
    with pytest.raises(ValueError, match="fast_update"):
        TrainConfig(fast_update=1)


def test_numpy_rollout_policy_is_the_policys_gaussian():
    """Values and log-probabilities as the torch policy computes them; N(mean, std) samples."""
    from agents.rl.fast_update import NumpyRolloutPolicy

    for net_arch, obs_dim, action_dim in (([128, 128], 59, 2), ([16], 5, 3), ([8, 8, 8], 4, 1)):
        policy = _policy(net_arch, obs_dim, action_dim, log_std_init=-1.0).policy
        obs = torch.as_tensor(np.random.default_rng(1).normal(size=(4096, obs_dim)),
                              dtype=torch.float32)
        fast = NumpyRolloutPolicy(policy, np.random.default_rng(2))
        actions, values, log_prob = fast.step(obs)
        with torch.no_grad():
            ref_values, ref_log_prob, _ = _evaluate_actions(
                policy, obs, torch.as_tensor(actions)
            )
            mean = policy.action_net(policy.mlp_extractor.forward_actor(obs)).numpy()
        torch.testing.assert_close(values, ref_values, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(fast.values(obs), ref_values, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(log_prob, ref_log_prob.numpy(), rtol=1e-5, atol=1e-5)
        z = (actions - mean) / torch.exp(policy.log_std).detach().numpy()
        # 4096 standard normal draws per dimension: mean within 4 / 64, std within 5 %
        assert np.all(np.abs(z.mean(axis=0)) < 4 / 64)
        assert np.all(np.abs(z.std(axis=0) - 1) < 0.05)


def test_numpy_rollouts_are_deterministic_and_fall_back(monkeypatch):
    hyperparams, fused = UPDATE_CASES["defaults"]

    def run(numpy_rollouts, kwargs=hyperparams):
        venv = make_vec_env(get_scenario("paper-fast").replace(max_steps=40), 2, seed=0,
                            route="vector", shaping=ShapedReward(), observation="body")
        venv = LeanVecNormalize(venv, norm_obs=True, norm_reward=True)
        model = LeanPPO("MlpPolicy", venv, seed=0, device="cpu", fast_update=True,
                        numpy_rollouts=numpy_rollouts, **copy.deepcopy(kwargs))
        model.set_logger(Logger(folder=None, output_formats=[]))
        with distribution_checks(False):
            model.learn(2 * model.n_steps * venv.num_envs)
        venv.close()
        return model

    one, two, torch_rollout = run(True), run(True), run(False)
    buffers = [m.rollout_buffer.actions for m in (one, two, torch_rollout)]
    assert np.array_equal(buffers[0], buffers[1])
    assert not np.array_equal(buffers[0], buffers[2])  # another generator: other samples
    for key, value in one.policy.state_dict().items():
        assert torch.equal(value, two.policy.state_dict()[key]), key
    # a policy the fast update does not take keeps the torch rollout, SB3's numbers
    relu = {**hyperparams, "policy_kwargs": {"net_arch": [16], "activation_fn": torch.nn.ReLU}}
    a, b = run(True, relu), run(False, relu)
    assert np.array_equal(a.rollout_buffer.actions, b.rollout_buffer.actions)
    with pytest.raises(ValueError, match="numpy_rollouts"):
        LeanPPO("MlpPolicy", "Pendulum-v1", numpy_rollouts=1)
    with pytest.raises(ValueError, match="numpy_rollouts"):
        TrainConfig(numpy_rollouts=1)


def test_train_with_numpy_rollouts(tmp_path):
    """``train`` with ``numpy_rollouts``: FastVecNormalize steps it; the files are plain."""
    from stable_baselines3.common.vec_env import VecNormalize

    import agents.rl.lean_normalize as lean_normalize
    from agents.rl.train import train

    steps = []
    original = lean_normalize.FastVecNormalize.step_wait

    def counted(self):
        steps.append(1)
        return original(self)

    lean_normalize.FastVecNormalize.step_wait = counted
    try:
        config = TrainConfig(timesteps=512, n_envs=1, out=str(tmp_path), eval_freq=0,
                             checkpoint_freq=0, progress_bar=False, numpy_rollouts=True,
                             hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 2})
        res = train(config)
    finally:
        lean_normalize.FastVecNormalize.step_wait = original
    assert len(steps) == 512 // 2  # one vector step per 2 robots' timesteps
    with open(res.vecnormalize_path, "rb") as f:
        assert type(pickle.load(f)) is VecNormalize
    assert type(PPO.load(str(res.model_path))) is PPO
