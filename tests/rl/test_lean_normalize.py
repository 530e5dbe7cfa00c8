"""LeanVecNormalize gives SB3's VecNormalize bit for bit; its reductions are NumPy's."""

import pickle

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.running_mean_std import RunningMeanStd  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from agents.rl.lean_normalize import LeanVecNormalize, _update  # noqa: E402
from agents.rl.rewards import ShapedReward  # noqa: E402
from agents.rl.vec_env import make_vec_env  # noqa: E402
from robotenv import get_scenario  # noqa: E402


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("rows", [1, 2, 3, 6, 7, 8, 9, 16, 17, 127, 128, 129, 300, 1000])
@pytest.mark.parametrize("cols", [None, 1, 5, 22])
def test_statistics_updates_are_sb3s(dtype, rows, cols):
    """``_update`` leaves the statistics ``RunningMeanStd.update`` leaves (np.mean / np.var)."""
    rng = np.random.default_rng(rows * 31 + (cols or 0))
    shape = (rows,) if cols is None else (rows, cols)
    rms_shape = () if cols is None else (cols,)
    ref, lean = RunningMeanStd(shape=rms_shape), RunningMeanStd(shape=rms_shape)
    for _ in range(3):
        arr = (rng.standard_normal(shape) * 10.0 ** rng.uniform(-3, 3, shape) + 3.0).astype(dtype)
        ref.update(arr)
        _update(lean, arr)
        for name in ("mean", "var", "count"):
            a, b = getattr(ref, name), getattr(lean, name)
            assert type(a) is type(b) and np.asarray(a).dtype == np.asarray(b).dtype, name
            assert np.array_equal(a, b), (name, a, b)


def _pair(n_worlds, seed=0):
    kw = {"norm_obs": True, "norm_reward": True, "gamma": 0.99, "clip_obs": 10.0}
    out = []
    for cls in (VecNormalize, LeanVecNormalize):
        venv = make_vec_env(
            get_scenario("paper-fast").replace(max_steps=30), n_worlds, seed=seed,
            route="vector", shaping=ShapedReward(), observation="body",
            reset_options={"start_noise": 0.1, "heading_noise": 0.3},
        )
        out.append(cls(venv, **kw))
    return out


@pytest.mark.parametrize("n_worlds", [3, 4, 64])
def test_steps_are_sb3s(n_worlds):
    ref, lean = _pair(n_worlds)
    o_ref, o_lean = ref.reset(), lean.reset()
    assert np.array_equal(o_ref, o_lean)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(70):  # two time-limit ends
        act = rng.uniform(-0.3, 0.3, (ref.num_envs, 2)).astype(np.float32)
        a, b = ref.step(act), lean.step(act)
        for x, y in zip(a[:3], b[:3], strict=True):
            assert x.dtype == y.dtype and np.array_equal(x, y)
        for i, j in zip(a[3], b[3], strict=True):
            assert i.keys() == j.keys()
            if "terminal_observation" in i:
                ended += 1
                assert np.array_equal(i["terminal_observation"], j["terminal_observation"])
    assert ended == 2 * ref.num_envs
    for name in ("mean", "var"):
        assert np.array_equal(getattr(ref.obs_rms, name), getattr(lean.obs_rms, name))
        assert np.array_equal(getattr(ref.ret_rms, name), getattr(lean.ret_rms, name))
    assert ref.obs_rms.count == lean.obs_rms.count and np.array_equal(ref.returns, lean.returns)
    assert np.array_equal(ref.get_original_obs(), lean.get_original_obs())
    ref.close()
    lean.close()


def test_saved_as_plain_vec_normalize(tmp_path):
    ref, lean = _pair(2)
    lean.reset()
    lean.step(np.zeros((lean.num_envs, 2), np.float32))
    path = tmp_path / "vn.pkl"
    lean.save(str(path))
    loaded = pickle.loads(path.read_bytes())
    assert type(loaded) is VecNormalize
    assert np.array_equal(loaded.obs_rms.mean, lean.obs_rms.mean)
    back = VecNormalize.load(str(path), ref)
    assert type(back) is VecNormalize and back.obs_rms.count == lean.obs_rms.count
    ref.close()
    lean.close()


def test_fast_vec_normalize_agrees_with_sb3s():
    """The compiled step: SB3's statistics and outputs to float64 rounding, over 300 steps."""
    from agents.rl.lean_normalize import FastVecNormalize

    def run(cls):
        venv = make_vec_env(get_scenario("paper-fast").replace(max_steps=40), 4, seed=0,
                            route="vector", shaping=ShapedReward(), observation="body")
        vn = cls(venv, norm_obs=True, norm_reward=True, gamma=0.99, clip_obs=10.0)
        rng = np.random.default_rng(0)
        vn.reset()
        outs = []
        for _ in range(300):
            vn.step_async(rng.uniform(-1, 1, (vn.num_envs, 2)).astype(np.float32))
            obs, rew, dones, infos = vn.step_wait()
            terminal = [i["terminal_observation"] for i in infos if "terminal_observation" in i]
            outs.append((obs, rew, dones, terminal))
        venv.close()
        return vn, outs

    ref, ref_out = run(VecNormalize)
    fast, fast_out = run(FastVecNormalize)
    assert sum(d.sum() for _, _, d, _ in ref_out) > 0  # episodes end: terminal obs normalized
    # SB3 takes the batch mean of float32 observations in float32 (NumPy's pairwise sum),
    # this step in float64: a column of almost no variance (sqrt(var + 1e-8) about 1e-4)
    # turns that rounding into about 1e-5 of its normalized value; the observations are of
    # order 1 and clipped at 10
    for (o1, r1, d1, t1), (o2, r2, d2, t2) in zip(ref_out, fast_out, strict=True):
        assert o2.dtype == np.float32 and r2.dtype == np.float32
        np.testing.assert_array_equal(d1, d2)
        np.testing.assert_allclose(o2, o1, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(r2, r1, rtol=1e-5, atol=1e-6)
        for a, b in zip(t1, t2, strict=True):
            np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(fast.obs_rms.mean, ref.obs_rms.mean, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(fast.obs_rms.var, ref.obs_rms.var, rtol=1e-6, atol=1e-9)
    assert fast.obs_rms.count == pytest.approx(ref.obs_rms.count, rel=1e-12)
    assert fast.ret_rms.mean == pytest.approx(ref.ret_rms.mean, rel=1e-6)
    assert fast.ret_rms.var == pytest.approx(ref.ret_rms.var, rel=1e-6)
    np.testing.assert_allclose(fast.returns, ref.returns, rtol=1e-6)
    assert type(pickle.loads(pickle.dumps(fast))) is VecNormalize
