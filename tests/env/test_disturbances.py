"""Disturbances (issue #10, item 1): off is bit-identical; on, deterministic and as documented."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from record_trajectories import CASES, rollout  # tests/env is on sys.path (pytest prepend)

import robotenv
from robotenv.scenario import Disturbances, get_scenario, load_scenario

FIXTURE = Path(__file__).with_name("data") / "trajectories_v0.npz"
ALL_ON = dict(
    obs_noise=0.01, obs_heading_noise=0.02, others_noise=0.02, others_heading_noise=0.05,
    actuation_noise=0.02, wheel_base_factor=1.1, wheel_accel_limit=3.0, delay_steps=2,
    drop_prob=0.2,
)
GO = np.array([0.4, 0.3], np.float32)


@pytest.mark.parametrize("k", range(len(CASES)))
def test_off_is_bit_identical_to_recorded(k):
    """The recorded rollouts of the code before disturbances existed, replayed exactly."""
    ref = np.load(FIXTURE)
    scenario, seed, opts = CASES[k]
    # all fields present as reset options, at their (off) defaults
    off = {f.name: getattr(Disturbances(), f.name) for f in dataclasses.fields(Disturbances)}
    for options in (opts, {**opts, **off}):
        got = rollout(scenario, seed, options)
        for name, arr in got.items():
            if name == "obs":  # the fixture predates obstacle velocities in the observation
                arr = _v0_observation(scenario, arr)
            np.testing.assert_array_equal(arr, ref[f"{k}_{name}"], err_msg=f"{k}_{name}")


def _v0_observation(scenario, obs):
    """The v0 layout: per obstacle slot dx, dy, radius, present (no vx, vy)."""
    layout = robotenv.ObservationLayout(robotenv.get_scenario(scenario))
    sl = layout.slices["obstacles"]
    m, width = layout.shapes["obstacles"]
    ob = obs[..., sl].reshape(*obs.shape[:-1], m, width)
    assert np.all(ob[..., 2:4] == 0), "static obstacles have zero velocity"
    old = ob[..., [0, 1, width - 2, width - 1]].reshape(*obs.shape[:-1], 4 * m)
    return np.concatenate([obs[..., : sl.start], old, obs[..., sl.stop :]], axis=-1)


def _run(options, seed=0, steps=40, scenario="paper-fast", act=GO):
    env = robotenv.parallel_env(scenario=scenario, collision_mode="continue")
    obs, infos = env.reset(seed=seed, options=options)
    out = [(obs, infos)]
    for _ in range(steps):
        obs, _, _, _, infos = env.step({a: act for a in env.agents})
        out.append((obs, infos))
    return env, out


def _flat(out):
    vals = []
    for obs, infos in out:
        for a in sorted(obs):
            vals.append(obs[a].astype(np.float64))
            vals.append(infos[a]["pose"])
            vals.append(infos[a]["observed"]["others_pose"].ravel())
            vals.append(infos[a]["wheels"])
    return np.concatenate(vals)


def test_deterministic_per_seed():
    a = _flat(_run(ALL_ON, seed=4)[1])
    b = _flat(_run(ALL_ON, seed=4)[1])
    c = _flat(_run(ALL_ON, seed=5)[1])
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_scenario_table_equals_reset_options():
    sc = get_scenario("paper-fast").replace(disturbances=Disturbances(**ALL_ON))
    a = _flat(_run({}, seed=2, scenario=sc)[1])
    b = _flat(_run(ALL_ON, seed=2)[1])
    np.testing.assert_array_equal(a, b)
    # a reset option overrides the scenario's value
    env, out = _run({"delay_steps": 0, "drop_prob": 0.0}, seed=2, scenario=sc)
    assert all(out[-1][1][a]["observed"]["others_age"].max() == 0 for a in env.agents)


def test_own_observation_noise():
    env, out = _run({"obs_noise": 0.02, "obs_heading_noise": 0.05}, steps=300)
    errs, herrs = [], []
    for obs, infos in out:
        for a in env.agents:
            true, seen = infos[a]["pose"], infos[a]["observed"]["pose"]
            np.testing.assert_allclose(seen - true, infos[a]["disturbances"]["obs_noise"],
                                       atol=1e-15)
            f = env.decode_observation(obs[a])
            np.testing.assert_allclose(f["pose"][:2], seen[:2], atol=1e-6)
            # relative fields are computed from the observed position
            np.testing.assert_allclose(f["leader_rel"], infos[a]["reference"] - seen[:2],
                                       atol=1e-5)
            errs.append(seen[:2] - true[:2])
            herrs.append(seen[2] - true[2])
    assert np.std(errs) == pytest.approx(0.02, rel=0.15)
    assert np.std(herrs) == pytest.approx(0.05, rel=0.15)


def test_others_noise_and_true_pose_kept():
    env, out = _run({"others_noise": 0.03, "others_heading_noise": 0.1}, steps=300)
    errs, herrs = [], []
    for obs, infos in out:
        p0, p1 = infos["robot_0"]["pose"], infos["robot_1"]["pose"]
        seen = infos["robot_0"]["observed"]["others_pose"]
        np.testing.assert_array_equal(seen[0], infos["robot_0"]["observed"]["pose"])
        np.testing.assert_array_equal(seen[0], p0)  # no own noise: the own row is the truth
        errs.append(seen[1, :2] - p1[:2])
        herrs.append(seen[1, 2] - p1[2])
        f = env.decode_observation(obs["robot_0"])
        np.testing.assert_allclose(f["others"][0, :2], seen[1, :2] - p0[:2], atol=1e-5)
    assert np.std(errs) == pytest.approx(0.03, rel=0.15)
    assert np.std(herrs) == pytest.approx(0.1, rel=0.15)


def test_actuation_noise():
    env, out = _run({"actuation_noise": 0.01}, steps=300, act=np.array([0.3, 0.2], np.float32))
    diffs = []
    for _, infos in out[1:]:
        for a in env.agents:
            d = infos[a]["wheels"] - np.array([0.3, 0.2], np.float32).astype(float)
            np.testing.assert_allclose(d, infos[a]["disturbances"]["actuation_noise"], atol=1e-12)
            diffs.append(d)
    assert np.std(diffs) == pytest.approx(0.01, rel=0.15)


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_wheel_base_factor_changes_the_turn_rate(factor):
    spin = np.array([0.3, -0.3], np.float32)  # nominal omega = 0.6 / 0.15 = 4 rad/s
    _, nominal = _run({}, steps=1, act=spin, scenario="single")
    _, real = _run({"wheel_base_factor": factor}, steps=1, act=spin, scenario="single")
    d_nom = nominal[1][1]["robot_0"]["pose"][2] - nominal[0][1]["robot_0"]["pose"][2]
    d_real = real[1][1]["robot_0"]["pose"][2] - real[0][1]["robot_0"]["pose"][2]
    assert d_nom == pytest.approx(0.4)
    assert d_real == pytest.approx(0.4 / factor)
    assert real[1][1]["robot_0"]["disturbances"]["wheel_base"] == pytest.approx(0.15 * factor)


def test_wheel_accel_limit():
    env, out = _run({"wheel_accel_limit": 1.0}, steps=10, act=np.array([0.7, 0.7], np.float32),
                    scenario="single")
    wheels = np.array([infos["robot_0"]["wheels"] for _, infos in out[1:]])
    np.testing.assert_allclose(wheels[:7, 0], 0.1 * np.arange(1, 8))  # 1 m/s^2 * 0.1 s
    np.testing.assert_allclose(wheels[7:], 0.7)
    cuts = [infos["robot_0"]["saturation"]["accel_excess"] for _, infos in out[1:]]
    assert cuts[0] == pytest.approx(0.6) and cuts[-1] == 0.0


@pytest.mark.parametrize("k", [1, 3])
def test_delay_steps(k):
    env, out = _run({"delay_steps": k}, steps=12)
    true1 = [infos["robot_1"]["pose"] for _, infos in out]
    for t, (_, infos) in enumerate(out):
        o = infos["robot_0"]["observed"]
        assert o["others_age"].tolist() == [0, min(t, k)]
        np.testing.assert_array_equal(o["others_pose"][1], true1[max(t - k, 0)])
        np.testing.assert_array_equal(o["pose"], infos["robot_0"]["pose"])


def test_drop_prob_holds_the_last_update():
    env, out = _run({"drop_prob": 0.5}, steps=300)
    true1 = [infos["robot_1"]["pose"] for _, infos in out]
    dropped, ages = [], []
    for t, (_, infos) in enumerate(out):
        o, rep = infos["robot_0"]["observed"], infos["robot_0"]["disturbances"]
        age = int(o["others_age"][1])
        np.testing.assert_array_equal(o["others_pose"][1], true1[t - age])
        if t > 0:
            dropped.append(bool(rep["dropped"][1]))
            assert (age > 0) == dropped[-1]
        ages.append(age)
    assert np.mean(dropped) == pytest.approx(0.5, abs=0.08)
    assert max(ages) >= 3


def test_toml_table_round_trip_and_errors(tmp_path):
    sc = get_scenario("paper-fast").replace(disturbances=Disturbances(**ALL_ON))
    p = tmp_path / "d.toml"
    sc.save(p)
    assert "[disturbances]" in p.read_text()
    assert load_scenario(p) == sc
    plain = get_scenario("paper-fast").to_toml()
    assert "disturbances" not in plain  # files of undisturbed scenarios are unchanged
    bad = p.read_text().replace("drop_prob = 0.2", "drop_prob = 1.0")
    p.write_text(bad)
    with pytest.raises(ValueError, match=r"d.toml: disturbances.drop_prob: expected a number in "
                                         r"\[0, 1\), got 1.0"):
        load_scenario(p)
    p.write_text(plain + "\n[disturbances]\ndelay_steps = 1.5\n")
    with pytest.raises(ValueError, match=r"disturbances.delay_steps: expected an integer"):
        load_scenario(p)


@pytest.mark.parametrize(
    "option,value,match",
    [
        ("obs_noise", -0.1, r"reset option obs_noise must be a number >= 0"),
        ("others_noise", "0.1", r"reset option others_noise must be a number >= 0"),
        ("actuation_noise", float("nan"), r"reset option actuation_noise must be a finite"),
        ("wheel_base_factor", 0.0, r"reset option wheel_base_factor must be a number > 0"),
        ("wheel_accel_limit", True, r"reset option wheel_accel_limit must be a number >= 0"),
        ("delay_steps", 1.5, r"reset option delay_steps must be an integer in \[0, 1000\]"),
        ("delay_steps", 5000, r"reset option delay_steps must be an integer in \[0, 1000\]"),
        ("drop_prob", 1.0, r"reset option drop_prob must be a number in \[0, 1\)"),
    ],
)
def test_bad_reset_options(option, value, match):
    env = robotenv.parallel_env(scenario="paper-fast")
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={option: value})


def test_numpy_reset_options():
    a = _flat(_run({k: np.float32(v) if isinstance(v, float) else np.int64(v)
                    for k, v in ALL_ON.items()}, seed=1)[1])
    on32 = {k: float(np.float32(v)) if isinstance(v, float) else v for k, v in ALL_ON.items()}
    b = _flat(_run(on32, seed=1)[1])
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("scenario", ["paper-fast", "ring-3", "single"])
def test_parallel_api_with_disturbances(scenario):
    sc = get_scenario(scenario).replace(disturbances=Disturbances(**ALL_ON))
    parallel_api_test(robotenv.parallel_env(scenario=sc), num_cycles=200)


def test_parallel_seed_with_disturbances():
    sc = get_scenario("paper-fast").replace(disturbances=Disturbances(**ALL_ON))
    parallel_seed_test(lambda: robotenv.parallel_env(scenario=sc), num_cycles=50)
