"""``Scenario.n_robot_obs``: the nearest other robots in fixed, padded slots."""

import numpy as np
import pytest

import robotenv
from robotenv.observations import ObservationLayout
from robotenv.scenario import _ring

NOISE = {"start_noise": 0.05, "heading_noise": 0.3, "phase_noise": 0.3}


def _expected_slots(full_others, pose, i, slots):
    """The default layout's block of robot ``i`` re-laid out: nearest first, padded."""
    n = pose.shape[0]
    others = [j for j in range(n) if j != i]
    d = pose[others, :2] - pose[i, :2]
    order = np.argsort(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]), kind="stable")
    out = np.zeros((slots, 7), dtype=np.float32)
    for s, q in enumerate(order[:slots]):
        out[s, :6] = full_others[q]
        out[s, 6] = 1.0
    return out


@pytest.mark.parametrize(
    "scenario, slots",
    [("suite:v1/train/13", 3), ("suite:v1/train/13", 5), ("paper-fast", 4), ("ring-17", 4),
     ("ring-4", 0)],
)
def test_slots_are_the_full_block_sorted_by_distance_and_padded(scenario, slots):
    base = _ring(17) if scenario == "ring-17" else robotenv.get_scenario(scenario)
    base = base.replace(max_steps=60)
    sc = base.replace(n_robot_obs=slots)
    full = robotenv.parallel_env(scenario=base, collision_mode="continue")
    env = robotenv.parallel_env(scenario=sc, collision_mode="continue")
    lay_full, lay = ObservationLayout(base), ObservationLayout(sc)
    assert lay.shapes["others"] == (slots, 7)
    assert lay.size == lay_full.size - 6 * (base.n_robots - 1) + 7 * slots
    agents = env.possible_agents
    obs_f, inf = full.reset(seed=4, options=NOISE)
    obs, _ = env.reset(seed=4, options=NOISE)
    rng = np.random.default_rng(2)
    for _ in range(40):
        pose = np.stack([inf[a]["pose"] for a in agents])
        for i, a in enumerate(agents):
            ff, f = lay_full.decode(obs_f[a]), lay.decode(obs[a])
            for name in lay.names():  # everything else is the default layout's
                if name != "others":
                    np.testing.assert_array_equal(f[name], ff[name], err_msg=name)
            np.testing.assert_array_equal(
                f["others"], _expected_slots(ff["others"], pose, i, slots), err_msg=a
            )
        act = {a: rng.uniform(-0.7, 0.7, 2) for a in agents}
        obs_f, rew_f, _, _, inf = full.step(act)
        obs, rew, _, _, inf2 = env.step(act)
        assert rew == rew_f  # only the observation changes
        np.testing.assert_array_equal(inf2[agents[0]]["pose"], inf[agents[0]]["pose"])


def test_sensing_disturbances_fill_the_slots_with_observed_values():
    base = robotenv.get_scenario("suite:v1/train/13").replace(max_steps=40)
    sc = base.replace(n_robot_obs=3)
    opts = {**NOISE, "others_noise": 0.02, "obs_noise": 0.01, "delay_steps": 1, "drop_prob": 0.2}
    full = robotenv.parallel_env(scenario=base, collision_mode="continue")
    env = robotenv.parallel_env(scenario=sc, collision_mode="continue")
    lay_full, lay = ObservationLayout(base), ObservationLayout(sc)
    agents = env.possible_agents
    obs_f, inf = full.reset(seed=1, options=opts)
    obs, inf2 = env.reset(seed=1, options=opts)
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose = np.stack([inf[a]["pose"] for a in agents])  # chosen by the true distance
        for i, a in enumerate(agents):
            ff, f = lay_full.decode(obs_f[a]), lay.decode(obs[a])
            np.testing.assert_array_equal(f["pose"], ff["pose"])
            np.testing.assert_array_equal(
                f["others"], _expected_slots(ff["others"], pose, i, 3), err_msg=a
            )
            np.testing.assert_array_equal(
                inf2[a]["observed"]["others_pose"], inf[a]["observed"]["others_pose"]
            )
        act = {a: rng.uniform(-0.7, 0.7, 2) for a in agents}
        obs_f, _, _, _, inf = full.step(act)
        obs, _, _, _, inf2 = env.step(act)


def test_one_size_for_any_number_of_robots():
    sizes = {
        robotenv.parallel_env(scenario=robotenv.get_scenario(f"suite:v1/train/{k}").replace(
            n_robot_obs=3)).observation_space("robot_0").shape
        for k in (3, 0, 1, 11, 5)  # 2, 3, 4, 5, 6 robots
    }
    assert len(sizes) == 1
