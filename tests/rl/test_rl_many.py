"""One policy on several scenarios: ConcatVecEnv, the observation override, the adapter."""

import json

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from agents.rl.features import ObservationAdapter  # noqa: E402
from agents.rl.rewards import ShapedReward  # noqa: E402
from agents.rl.train import TrainConfig, train, training_scenarios  # noqa: E402
from agents.rl.vec_env import make_vec_env  # noqa: E402
from agents.rl.vector import ConcatVecEnv, VectorVecEnv  # noqa: E402
from robotenv import ObservationLayout, get_scenario, parallel_env  # noqa: E402

NOISE = {"start_noise": 0.05, "heading_noise": 0.3, "phase_noise": 0.2}
# 2, 3 and 6 robots; different episode lengths
NAMES = ["suite:v1/train/3", "suite:v1/train/2", "suite:v1/train/13"]


def _short(names, slots=3, steps=(30, 45, 25)):
    return [get_scenario(n).replace(n_robot_obs=slots, max_steps=s)
            for n, s in zip(names, steps, strict=True)]


def test_concat_is_its_parts_side_by_side():
    """Slots, seeds, rewards, dones and episode ends of each part, at its own episode length."""
    scs = _short(NAMES)
    kw = dict(reset_options=NOISE, shaping=ShapedReward(), observation="body")
    cat = make_vec_env(scs, 2, seed=5, route="vector", monitor=False, **kw)
    assert isinstance(cat, ConcatVecEnv) and cat.num_envs == 2 * (2 + 3 + 6)
    alone = []
    worlds = 0
    for sc in scs:  # part j's worlds get the seeds after those of the parts before it
        alone.append(make_vec_env(sc, 2, seed=5 + worlds, route="vector", monitor=False, **kw))
        worlds += 2
    np.testing.assert_array_equal(cat.reset(), np.concatenate([p.reset() for p in alone]))
    rng = np.random.default_rng(0)
    ends = set()
    for _ in range(70):
        act = rng.uniform(-0.7, 0.7, (cat.num_envs, 2)).astype(np.float32)
        o, r, d, infos = cat.step(act)
        lo = 0
        for j, p in enumerate(alone):
            po, pr, pd, pinfos = p.step(act[lo : lo + p.num_envs])
            sl = slice(lo, lo + p.num_envs)
            np.testing.assert_array_equal(o[sl], po)
            np.testing.assert_array_equal(r[sl], pr)
            np.testing.assert_array_equal(d[sl], pd)
            for s in np.flatnonzero(pd):
                ends.add(j)
                assert infos[lo + s]["TimeLimit.truncated"] == pinfos[s]["TimeLimit.truncated"]
                np.testing.assert_array_equal(
                    infos[lo + s]["terminal_observation"], pinfos[s]["terminal_observation"])
            lo += p.num_envs
    assert ends == {0, 1, 2}
    assert cat.get_attr("n_robots") == [2] * 4 + [3] * 6 + [6] * 12
    assert cat.get_attr("n_robots", indices=[4, 10]) == [3, 6]


def test_concat_refuses_mixed_sizes():
    with pytest.raises(ValueError, match=r"part 1 observes .*n_robot_obs"):
        ConcatVecEnv([VectorVecEnv("paper-fast", 1), VectorVecEnv("ring-3", 1)])
    with pytest.raises(ValueError, match="'vector' route only"):
        make_vec_env(["paper-fast", "paper-fast"], 1, route="robotenv")


def test_training_scenarios_split_list_and_override():
    scs = training_scenarios("suite:v1/train", n_robot_obs=3)
    assert len(scs) == 32 and {sc.n_robot_obs for sc in scs} == {3}
    assert len({ObservationLayout(sc).size for sc in scs}) == 1
    two = training_scenarios("paper-fast, suite:v1/train/3", n_obstacle_obs=4)
    assert [sc.n_obstacle_obs for sc in two] == [4, 4] and two[1].name == "suite:v1/train/3"
    with pytest.raises(ValueError, match=r"different sizes .* set n_robot_obs"):
        training_scenarios("suite:v1/train")
    with pytest.raises(ValueError, match="n_robot_obs must be None"):
        training_scenarios("paper-fast", n_robot_obs=-3)
    with pytest.raises(ValueError, match="empty name"):
        training_scenarios("paper-fast,,ring-3")
    with pytest.raises(ValueError, match="route must be 'vector'"):
        TrainConfig(scenario="suite:v1/train", n_robot_obs=3, route="robotenv")
    cfg = TrainConfig(scenario="suite:v1/train", n_robot_obs=3)
    assert cfg.name == "ppo_suite_v1_train_s0"


@pytest.mark.parametrize("name", ["suite:v1/train/13", "suite:v1/train/3", "paper-fast"])
def test_adapter_gives_what_the_kernel_gives(name):
    """The env's default layout re-laid out = the env built with the slot counts."""
    base = get_scenario(name).replace(max_steps=40)
    target = base.replace(n_robot_obs=3, n_obstacle_obs=1)
    adapt = ObservationAdapter(ObservationLayout(base), ObservationLayout(target), base)
    a, b = parallel_env(scenario=base), parallel_env(scenario=target)
    oa, _ = a.reset(seed=2, options=NOISE)
    ob, _ = b.reset(seed=2, options=NOISE)
    rng = np.random.default_rng(3)
    for _ in range(30):
        agents = a.agents
        if not agents:
            break
        np.testing.assert_array_equal(adapt(np.stack([oa[x] for x in agents])),
                                      np.stack([ob[x] for x in agents]))
        act = {x: rng.uniform(-0.5, 0.5, 2) for x in agents}
        oa, *_ = a.step(act)
        ob, *_ = b.step(act)


def test_adapter_refuses_what_the_source_lacks():
    sc = get_scenario("suite:v1/train/13")  # 6 robots, 6 obstacles
    lay = ObservationLayout
    with pytest.raises(ValueError, match="n_robot_obs >= 4"):
        ObservationAdapter(lay(sc.replace(n_robot_obs=2)), lay(sc.replace(n_robot_obs=4)), sc)
    with pytest.raises(ValueError, match="n_obstacle_obs >= 3"):
        ObservationAdapter(lay(sc), lay(sc.replace(n_obstacle_obs=3)), sc)
    with pytest.raises(ValueError, match="every other robot in agent order"):
        ObservationAdapter(lay(sc.replace(n_robot_obs=5)), lay(sc), sc)
    with pytest.raises(ValueError, match="'lookahead'"):
        ObservationAdapter(lay(sc), lay(sc.replace(n_lookahead=2)), sc)


@pytest.mark.slow
def test_one_policy_trains_on_several_scenarios_and_acts_in_others(tmp_path):
    """A short run on two train scenarios; the model then acts in a val scenario's env."""
    import agents
    from agents.rl.evaluation import rollout

    config = TrainConfig(
        scenario="suite:v1/train/3,suite:v1/train/13",
        n_robot_obs=3,
        timesteps=2 * 64 * 8,
        n_envs=1,
        eval_freq=512,
        checkpoint_freq=0,
        out=str(tmp_path),
        progress_bar=False,
        hyperparams={"n_steps": 64, "batch_size": 128, "n_epochs": 1},
    )
    res = train(config)
    meta = json.loads(res.model_path.with_suffix(".json").read_text())
    assert meta["scenarios"] == ["suite:v1/train/3", "suite:v1/train/13"]
    assert meta["config"]["n_robot_obs"] == 3 and meta["n_robots"] == [2, 6]
    val = get_scenario("suite:v1/val/1").replace(max_steps=20)  # its own default layout
    ctrl = agents.make("ppo", val, model=str(res.model_path))
    assert ctrl.policy_layout.shapes["others"] == (3, 7)
    episodes = rollout(ctrl, val, [0], reset_options=NOISE)
    assert len(episodes) == 1
