"""The lean PPO update and rollout give SB3's bit for bit: buffers, parameters, Adam state, logs."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from _ppo_runs import Rows, training_venv  # noqa: E402  (tests/rl)
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.logger import Logger  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from agents.rl.lean_normalize import LeanVecNormalize  # noqa: E402
from agents.rl.lean_ppo import (  # noqa: E402
    LeanPPO,
    lean_rollouts_supported,
    lean_update_supported,
)
from agents.rl.train import (  # noqa: E402
    TrainConfig,
    _make_model,
    _use_fused_adam,
    distribution_checks,
)
from agents.rl.vec_env import make_vec_env  # noqa: E402

UPDATES = 3


class _Steps(BaseCallback):
    """Records what a callback sees at every step and at the rollouts' ends."""

    def __init__(self, stop_at=None):
        super().__init__()
        self.stop_at = stop_at
        self.seen = []

    def _on_rollout_start(self):
        self.seen.append(("start", self.num_timesteps))

    def _on_step(self):
        loc = self.locals
        self.seen.append((
            "step", self.n_calls, self.num_timesteps, loc["n_steps"],
            loc["clipped_actions"].tolist(), loc["rewards"].tolist(), loc["dones"].tolist(),
            [sorted(i) for i in loc["infos"]], loc["new_obs"].tolist(),
        ))
        return self.stop_at is None or self.n_calls < self.stop_at

    def _on_rollout_end(self):
        self.seen.append(("end", self.num_timesteps, self.locals["dones"].tolist()))


def _state(model, steps):
    """Everything a rollout leaves behind, as comparable Python values."""
    buf = model.rollout_buffer
    vn = model.get_vec_normalize_env()
    return {
        "buffer": {
            name: getattr(buf, name).tolist()
            for name in ("observations", "actions", "rewards", "returns", "episode_starts",
                         "values", "log_probs", "advantages")
        },
        "pos": buf.pos,
        "last_obs": model._last_obs.tolist(),
        "last_episode_starts": model._last_episode_starts.tolist(),
        "last_original_obs": model._last_original_obs.tolist(),
        # VecMonitor's "t" is wall time: the return and length are the data
        "episodes": [(e["r"], e["l"]) for e in model.ep_info_buffer],
        "num_timesteps": model.num_timesteps,
        "torch_rng": torch.get_rng_state().tolist(),
        "numpy_rng": str(np.random.get_state()),
        "obs_rms": (vn.obs_rms.mean.tolist(), vn.obs_rms.var.tolist(), vn.obs_rms.count),
        "ret_rms": (vn.ret_rms.mean, vn.ret_rms.var, vn.ret_rms.count, vn.returns.tolist()),
        "callback": steps.seen,
    }


def _run(cls, hyperparams, fused, lean_rollouts=True, stop_at=None, checks=False):
    """``UPDATES`` rollouts and updates of ``cls`` on the vector route from seed 0.

    Returns the model, the logged ``train/`` rows and :func:`_state` after learning; with
    ``stop_at`` a callback stops the training at that step. ``torch.distributions``' checks
    are off unless ``checks`` (as ``train`` runs; with them on the lean rollout is not used).
    LeanPPO with ``lean_rollouts`` normalizes with ``LeanVecNormalize``, as ``train`` does.
    """
    venv = training_venv(LeanVecNormalize if cls is LeanPPO and lean_rollouts else VecNormalize)
    extra = {"lean_rollouts": lean_rollouts} if cls is LeanPPO else {}
    model = cls("MlpPolicy", venv, seed=0, device="cpu", **hyperparams, **extra)
    if fused:
        _use_fused_adam(model.policy)
    rows = Rows()
    model.set_logger(Logger(folder=None, output_formats=[rows]))
    steps = _Steps(stop_at)
    with distribution_checks(checks):
        model.learn(UPDATES * model.n_steps * venv.num_envs, callback=steps)
    venv.close()
    # learn dumps the logger after each rollout, so the last update's values are still pending
    last = {k: v for k, v in model.logger.name_to_value.items() if k.startswith("train/")}
    return model, [*rows.rows, last], _state(model, steps)


CASES = {
    # the defaults of TrainConfig: separate pi / vf MLPs on one features extractor, target_kl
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
    # two features extractors, uneven nets, ReLU; a batch that leaves a short last minibatch,
    # value clipping, a clip-range schedule, entropy bonus, no advantage normalization, the
    # per-tensor Adam loop
    "separate extractors, vf clip, schedules": (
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
            "policy_kwargs": {
                "net_arch": {"pi": [24], "vf": [16, 8]},
                "activation_fn": torch.nn.ReLU,
                "share_features_extractor": False,
            },
        },
        False,
    ),
    # a target_kl so small that every update stops early (inside the first or second epoch)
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
@pytest.mark.parametrize("case", list(CASES))
def test_lean_update_is_sb3s_bit_for_bit(case):
    hyperparams, fused = CASES[case]
    ref, ref_rows, ref_state = _run(PPO, hyperparams, fused)
    lean, lean_rows, lean_state = _run(LeanPPO, hyperparams, fused)
    assert lean_update_supported(lean) and lean_rollouts_supported(lean)
    # the episodes end inside the rollouts, by time limit: the bootstrapping is exercised
    assert ref_state["episodes"] and any(
        "TimeLimit.truncated" in keys for step in ref_state["callback"] if step[0] == "step"
        for keys in step[7]
    )
    for key in ref_state:
        assert ref_state[key] == lean_state[key], key
    assert lean._n_updates == ref._n_updates
    if case == "early stop":
        assert ref._n_updates < UPDATES * hyperparams["n_epochs"]
    else:
        assert ref._n_updates == UPDATES * hyperparams["n_epochs"]
    # the rollouts of updates 2 and 3 start from the updated policies: equal data all along
    a, b = ref.policy.state_dict(), lean.policy.state_dict()
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    sa, sb = ref.policy.optimizer.state_dict(), lean.policy.optimizer.state_dict()
    for idx, state in sa["state"].items():
        for name, value in state.items():
            assert torch.equal(value, sb["state"][idx][name]), (idx, name)
    assert len(ref_rows) == len(lean_rows) == UPDATES
    for r, q in zip(ref_rows, lean_rows, strict=True):
        assert r.keys() == q.keys() and "train/approx_kl" in r
        assert r == q
    # the buffer is left as SB3's get() leaves it (flattened), for whatever reads it next
    assert lean.rollout_buffer.generator_ready
    assert lean.rollout_buffer.observations.shape == ref.rollout_buffer.observations.shape


@pytest.mark.parametrize("stop_at", [1, 45])
def test_lean_rollout_stopped_by_a_callback_is_sb3s(stop_at):
    """A callback stopping inside the first or second rollout leaves the same state."""
    hyperparams, fused = CASES["defaults"]
    ref, _, ref_state = _run(PPO, hyperparams, fused, stop_at=stop_at)
    lean, _, lean_state = _run(LeanPPO, hyperparams, fused, stop_at=stop_at)
    assert ref.num_timesteps == stop_at * 6
    for key in ref_state:
        assert ref_state[key] == lean_state[key], key


def test_lean_rollouts_can_be_turned_off(monkeypatch):
    """``lean_rollouts=False`` (or torch's distribution checks on) collects with SB3's code."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    calls = []
    original = OnPolicyAlgorithm.collect_rollouts

    def counted(self, *args, **kwargs):
        calls.append(type(self).__name__)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(OnPolicyAlgorithm, "collect_rollouts", counted)
    hyperparams, fused = CASES["defaults"]
    _, _, on = _run(LeanPPO, hyperparams, fused)
    assert calls == []
    _, _, off = _run(LeanPPO, hyperparams, fused, lean_rollouts=False)
    assert calls == ["LeanPPO"] * UPDATES
    assert on == off
    calls.clear()
    _, _, checked = _run(LeanPPO, hyperparams, fused, checks=True)
    assert calls == ["LeanPPO"] * UPDATES
    assert checked == on
    with pytest.raises(ValueError, match="lean_rollouts"):
        LeanPPO("MlpPolicy", "Pendulum-v1", lean_rollouts=1)


def test_unsupported_setups_run_sb3s_update():
    """A discrete action space, or a policy with its own evaluate_actions: SB3's train runs."""
    gym = pytest.importorskip("gymnasium")
    from stable_baselines3.common.env_util import make_vec_env as sb3_vec_env

    def fit(cls):
        env = sb3_vec_env("CartPole-v1", n_envs=2, seed=0)
        model = cls("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=2, seed=0,
                    device="cpu", policy_kwargs={"net_arch": [8]})
        model.set_logger(Logger(folder=None, output_formats=[]))
        model.learn(64)
        return model

    assert isinstance(gym.make("CartPole-v1").action_space, gym.spaces.Discrete)
    ref, lean = fit(PPO), fit(LeanPPO)
    assert not lean_update_supported(lean) and not lean_rollouts_supported(lean)
    for key, value in ref.policy.state_dict().items():
        assert torch.equal(value, lean.policy.state_dict()[key]), key

    from stable_baselines3.common.policies import ActorCriticPolicy

    class OwnEvaluation(ActorCriticPolicy):
        def evaluate_actions(self, obs, actions):
            return super().evaluate_actions(obs, actions)

    kw = {"n_steps": 16, "batch_size": 16, "device": "cpu"}
    assert lean_update_supported(LeanPPO("MlpPolicy", "Pendulum-v1", **kw))
    assert lean_rollouts_supported(LeanPPO("MlpPolicy", "Pendulum-v1", **kw))
    assert not lean_update_supported(LeanPPO(OwnEvaluation, "Pendulum-v1", **kw))
    assert not lean_rollouts_supported(LeanPPO(OwnEvaluation, "Pendulum-v1", **kw))
    assert not lean_rollouts_supported(LeanPPO("MlpPolicy", "Pendulum-v1", use_sde=True, **kw))

    class OwnForward(ActorCriticPolicy):
        def forward(self, obs, deterministic=False):
            return super().forward(obs, deterministic)

    own = LeanPPO(OwnForward, "Pendulum-v1", **kw)
    assert lean_update_supported(own) and not lean_rollouts_supported(own)


def test_train_config_picks_the_update(tmp_path):
    venv = make_vec_env("paper-fast", 1, seed=0, route="vector", monitor=False)
    for lean in (True, False):
        config = TrainConfig(out=str(tmp_path), lean_update=lean, eval_freq=0)
        model = _make_model(config, venv)
        assert type(model) is (LeanPPO if lean else PPO)
    sac = _make_model(TrainConfig(algo="sac", out=str(tmp_path), eval_freq=0), venv)
    assert not isinstance(sac, PPO)
    for flag in (True, False):
        config = TrainConfig(out=str(tmp_path), lean_rollouts=flag, eval_freq=0)
        assert _make_model(config, venv).lean_rollouts is flag
    venv.close()
    with pytest.raises(ValueError, match="lean_update"):
        TrainConfig(lean_update=1)
    with pytest.raises(ValueError, match="lean_rollouts"):
        TrainConfig(lean_rollouts=1)


def test_saved_lean_model_is_a_plain_ppo_model(tmp_path):
    model = LeanPPO("MlpPolicy", "Pendulum-v1", n_steps=16, batch_size=16, device="cpu",
                    lean_rollouts=False)
    model.save(tmp_path / "m.zip")
    plain = PPO.load(tmp_path / "m.zip", device="cpu")
    assert type(plain) is PPO and not hasattr(plain, "lean_rollouts")
    assert LeanPPO.load(tmp_path / "m.zip", device="cpu").lean_rollouts is True
