"""Scenario presets, TOML round trip and the bad-input table."""

import math

import numpy as np
import pytest

import robotenv
from robotenv.scenario import (
    Lissajous,
    Obstacle,
    RewardWeights,
    RobotSpec,
    Scenario,
    get_scenario,
    load_scenario,
    preset_names,
)


@pytest.mark.parametrize("name", preset_names())
def test_presets_valid_and_roundtrip(name, tmp_path):
    sc = get_scenario(name)
    path = tmp_path / f"{name}.toml"
    sc.save(path)
    assert load_scenario(path) == sc
    env = robotenv.parallel_env(scenario=str(path))
    assert env.scenario == sc


def test_paper_preset_choices():
    sc = get_scenario("paper")
    assert sc.n_robots == 2
    assert [lead.w0 for lead in sc.leaders] == [0.02, 0.02]
    assert [lead.phase for lead in sc.leaders] == [0.0, math.pi]
    assert [s[:2] for s in sc.starts] == [(0.25, 0.0), (-0.75, 0.0)]
    # |omega| <= 5 matters: the wheels alone could turn faster
    assert 2 * sc.robot.max_wheel_speed / sc.robot.wheel_base > sc.robot.max_angular_rate
    # one full lap
    assert sc.duration == pytest.approx(2 * math.pi / 0.02, abs=sc.dt)
    # obstacles lie on the figure-8 and not at the origin
    for o in sc.obstacles:
        s = math.acos(o.x)
        assert min(abs(o.y - math.sin(2 * s)), abs(o.y - math.sin(-2 * s))) < 1e-9
        assert math.hypot(o.x, o.y) > 0.5
    fast = get_scenario("paper-fast")
    assert fast.leaders[0].w0 == 0.2 and 200 <= fast.max_steps <= 400
    assert fast.obstacles == sc.obstacles and fast.starts == sc.starts


@pytest.mark.parametrize("slots", [None, 0, 3])
def test_n_robot_obs_toml_round_trip(slots, tmp_path):
    sc = get_scenario("ring-4").replace(n_robot_obs=slots)
    path = tmp_path / "sc.toml"
    sc.save(path)
    assert load_scenario(path) == sc and sc.n_robot_obs == slots
    # the default writes no key: files and scenario hashes of earlier scenarios stay the same
    assert ("n_robot_obs" in sc.to_toml()) == (slots is not None)
    assert sc.replace(n_robot_obs=None).to_toml() == get_scenario("ring-4").to_toml()


def test_number_of_robots_is_a_parameter():
    env = robotenv.parallel_env(scenario="ring-4")
    obs, _ = env.reset(seed=0)
    assert len(obs) == 4
    assert env.decode_observation(obs["robot_2"])["others"].shape == (3, 6)


BAD = [
    (lambda: RobotSpec(wheel_base=0.0), r"RobotSpec.wheel_base must be > 0"),
    (lambda: RobotSpec(radius=-1), r"RobotSpec.radius must be > 0"),
    (lambda: Lissajous(w0=0), r"Lissajous.w0 must be > 0"),
    (lambda: Lissajous(w0=float("nan")), r"Lissajous.w0 must be finite"),
    (lambda: Obstacle(0, 0, 0), r"Obstacle.radius must be > 0"),
    (lambda: RewardWeights(tracking=-1), r"RewardWeights.tracking must be >= 0"),
    (lambda: get_scenario("paper").replace(dt=0), r"Scenario.dt must be > 0"),
    (lambda: get_scenario("paper").replace(max_steps=0), r"Scenario.max_steps must be >= 1"),
    (
        lambda: get_scenario("paper").replace(starts=((0.707, 1.0, 0), (0, -1, 0))),
        r"starts\[0\].*inside obstacle 0",
    ),
    (
        lambda: get_scenario("paper").replace(starts=((0, 0, 0), (0.1, 0, 0))),
        r"starts\[1\] and \[0\] overlap",
    ),
    (lambda: get_scenario("paper").replace(starts=((0, 0, 0),)), r"one pose per leader"),
    (lambda: get_scenario("paper").replace(safety_distance=0.1), r"safety_distance must be >="),
    (lambda: get_scenario("no-such-preset"), r"unknown scenario 'no-such-preset'.*paper-fast"),
    (lambda: Scenario(leaders=()), r"at least one leader"),
    (lambda: get_scenario("paper").replace(n_robot_obs=-1),
     r"Scenario.n_robot_obs must be None \(every other robot\) or an int in \[0, 1000\], got -1"),
    (lambda: get_scenario("paper").replace(n_robot_obs=2.0), r"Scenario.n_robot_obs must be None"),
    (lambda: get_scenario("paper").replace(n_robot_obs=True), r"Scenario.n_robot_obs must be None"),
    (lambda: get_scenario("paper").replace(n_robot_obs=1001), r"Scenario.n_robot_obs must be None"),
]


@pytest.mark.parametrize("make,match", BAD)
def test_bad_scenarios(make, match):
    with pytest.raises(ValueError, match=match):
        make()


ROBOT = "[[robots]]\nstart = [0, 0, 0]\nleader = { w0 = 0.2 }\n"


@pytest.mark.parametrize(
    "text,match",
    [
        ("dt = 0.1\nfoo = 3\n" + ROBOT, r"unknown key\(s\) \['foo'\]"),
        ("[robot]\nwheelbase = 0.2\n" + ROBOT, r"robot: unknown key\(s\) \['wheelbase'\]"),
        (
            "[robot]\nwheel_base = -0.2\n" + ROBOT,
            r"bad.toml: robot.wheel_base: expected a number > 0, got -0.2 \(a float\)",
        ),
        (
            "[[robots]]\nstart = [0, 0, 0]\nleader = { w0 = -1 }\n",
            r"robots\[0\].leader.w0: expected a number > 0, got -1 \(an int\)",
        ),
        ("[[robots]]\nleader = { w0 = 1 }\n", r"robots\[0\].start is missing"),
        ("[[obstacles]]\nx = 0\ny = 0\n" + ROBOT, r"obstacles\[0\]: missing key\(s\) \['radius'\]"),
        ("dt = = 1\n", r"not valid TOML"),
        (
            "n_robot_obs = -2\n" + ROBOT,
            r"bad.toml: n_robot_obs: expected an integer in \[0, 1000\] \(leave the key out",
        ),
        ("n_robot_obs = 1.5\n" + ROBOT, r"bad.toml: n_robot_obs: expected an integer"),
    ],
)
def test_malformed_toml(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_scenario(p)


def test_missing_toml_file():
    with pytest.raises(ValueError, match="does not exist"):
        get_scenario("nope/missing.toml")


def _env():
    env = robotenv.parallel_env(scenario="paper-fast")
    env.reset(seed=0)
    return env


OK = np.zeros(2, np.float32)
BAD_STEPS = [
    ({"robot_0": [np.nan, 0], "robot_1": OK}, ValueError, r"action of robot_0 is not finite"),
    ({"robot_0": [np.inf, 0], "robot_1": OK}, ValueError, r"not finite"),
    ({"robot_0": [0, 0, 0], "robot_1": OK}, ValueError, r"robot_0 must have shape \(2,\)"),
    ({"robot_0": OK}, ValueError, r"missing action\(s\) for \['robot_1'\]"),
    (
        {"robot_0": OK, "robot_1": OK, "robot_9": OK},
        ValueError,
        r"unknown agent\(s\) \['robot_9'\]",
    ),
    ({"robot_0": "fast", "robot_1": OK}, ValueError, r"robot_0 must be a length-2 array"),
    ([OK, OK], ValueError, r"actions must be a dict"),
]


@pytest.mark.parametrize("actions,exc,match", BAD_STEPS)
def test_bad_actions(actions, exc, match):
    with pytest.raises(exc, match=match):
        _env().step(actions)


def test_step_before_reset_and_after_end():
    env = robotenv.parallel_env(scenario="paper-fast", max_cycles=1)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({"robot_0": OK, "robot_1": OK})
    env.reset(seed=0)
    env.step({"robot_0": OK, "robot_1": OK})
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step({"robot_0": OK, "robot_1": OK})


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"render_mode": "ansi"}, r"render_mode must be None or one of"),
        ({"collision_mode": "ignore"}, r"collision_mode must be one of"),
        ({"max_cycles": 0}, r"max_cycles must be an int >= 1"),
    ],
)
def test_bad_env_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        robotenv.parallel_env(**kwargs)


def test_bad_agent_and_reset_option():
    env = _env()
    with pytest.raises(ValueError, match=r"unknown agent 'robot_7'"):
        env.action_space("robot_7")
    with pytest.raises(ValueError, match=r"start_noise must be a finite number >= 0"):
        env.reset(options={"start_noise": -1})
