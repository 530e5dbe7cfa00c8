"""Issue #13, items 1 and 2: every bad scenario file and env input gets a clear ValueError."""

import math
import os
import warnings

import numpy as np
import pytest

import robotenv
from robotenv.scenario import (
    MAX_STEPS,
    Lissajous,
    Obstacle,
    RobotSpec,
    Scenario,
    get_scenario,
    load_scenario,
    record_bytes,
)

ROBOT0 = "[[robots]]\nstart = [0, 0, 0]\nleader = { w0 = 0.2 }\n"
ROBOT1 = "[[robots]]\nstart = [1, 0, 0]\nleader = { w0 = 0.2 }\n"


def _load(tmp_path, text, name="my.toml"):
    p = tmp_path / name
    p.write_text(text)
    return load_scenario(p)


# --- scenario files: one row per case of the issue -----------------------------------------
BAD_FILES = [
    ("dt = true\n" + ROBOT0, r"my.toml: dt: expected a number > 0, got true \(a bool\)"),
    ('dt = "0.1"\n' + ROBOT0, r'my.toml: dt: expected a number > 0, got "0.1" \(a string\)'),
    (
        ROBOT0 + '[[robots]]\nstart = [1, 0, 0]\nleader = { w0 = "0.2" }\n',
        r'my.toml: robots\[1\].leader.w0: expected a number > 0, got "0.2" \(a string\)',
    ),
    (
        "[[robots]]\nstart = [0, 0, 0]\nleader = { w0 = 0.2, phase = true }\n",
        r"robots\[0\].leader.phase: expected a finite number, got true \(a bool\)",
    ),
    (
        '[[robots]]\nstart = ["0", 0, 0]\nleader = { w0 = 0.2 }\n',
        r'my.toml: robots\[0\].start\[0\]: expected a finite number, got "0" \(a string\)',
    ),
    (
        "[[robots]]\nstart = [0, 0, false]\nleader = { w0 = 0.2 }\n",
        r"robots\[0\].start\[2\]: expected a finite number, got false \(a bool\)",
    ),
    (
        "[[robots]]\nstart = 1\nleader = { w0 = 0.2 }\n",
        r"robots\[0\].start: expected an array of 3 finite numbers .*, got 1 \(an int\)",
    ),
    (
        "[[robots]]\nstart = [0, 0]\nleader = { w0 = 0.2 }\n",
        r"robots\[0\].start: expected an array of 3 finite numbers",
    ),
    (
        ROBOT0 + '[[obstacles]]\nx = 1\ny = 1\nradius = "x"\n',
        r'my.toml: obstacles\[0\].radius: expected a number, got "x" \(a string\)',
    ),
    (ROBOT0 + "[[obstacles]]\nx = 1\ny = 1\n", r"obstacles\[0\]: missing key\(s\) \['radius'\]"),
    ("", r"my.toml: robots: missing; a scenario needs at least one \[\[robots\]\]"),
    ("dt = 0.1\n", r"my.toml: robots: missing"),
    ("robots = []\n", r"my.toml: robots: expected a non-empty array of tables"),
    ("[[robots]]\nstart = [0, 0, 0]\n", r"my.toml: robots\[0\].leader is missing"),
    (
        "[[robots]]\nstart = [0, 0, 0]\nleader = {}\n",
        r"robots\[0\].leader: missing key\(s\) \['w0'\]",
    ),
    ("[[robots]]\nstart = [0, 0, 0]\nleader = 3\n", r"robots\[0\].leader: expected a table"),
    ("max_steps = 1e10\n" + ROBOT0, r"my.toml: max_steps: expected an integer in \[1, 10000000\] "
     r"\(the episode record would take about 1.19e\+03 GiB\)"),
    ("max_steps = 20000000\n" + ROBOT0, r"max_steps: .*episode record would take about"),
    ("max_steps = 10.5\n" + ROBOT0, r"max_steps: expected an integer >= 1, got 10.5 \(a float\)"),
    ("max_steps = true\n" + ROBOT0, r"max_steps: expected an integer >= 1, got true"),
    ("n_lookahead = 1000000000\n" + ROBOT0, r"n_lookahead: expected an integer in \[0, 1000\]"),
    ("name = 3\n" + ROBOT0, r"my.toml: name: expected a non-empty string, got 3 \(an int\)"),
    ("obstacles = 3\n" + ROBOT0, r"my.toml: obstacles: expected an array of tables"),
    ("robot = [1]\n" + ROBOT0, r"my.toml: robot: expected a table, got \[1\] \(an array\)"),
    ("[weights]\ntracking = \"1\"\n" + ROBOT0, r"weights.tracking: expected a number >= 0"),
    ("safety_distance = 1979-05-27\n" + ROBOT0, r"safety_distance: expected a finite number, got"),
    ("lookahead_dt = nan\n" + ROBOT0, r"lookahead_dt: expected a finite number > 0, got nan"),
]


@pytest.mark.parametrize("text,match", BAD_FILES)
def test_bad_scenario_files(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        _load(tmp_path, text)


def test_max_steps_estimate_grows_with_robots():
    # the same length fits for 2 robots and not for 60
    assert record_bytes(2, MAX_STEPS) < 4 * 2**30 < record_bytes(60, MAX_STEPS)
    sc = get_scenario("paper")
    assert sc.replace(max_steps=MAX_STEPS).max_steps == MAX_STEPS
    with pytest.raises(ValueError, match=r"Scenario.max_steps must be small enough .* GiB"):
        sc.replace(max_steps=MAX_STEPS + 1)


def test_directory_file(tmp_path):
    d = tmp_path / "dir.toml"
    d.mkdir()
    with pytest.raises(ValueError, match=r"scenario file '.*dir.toml' is a directory"):
        load_scenario(d)
    with pytest.raises(ValueError, match=r"is a directory"):
        get_scenario(str(d))


def test_non_utf8_file(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "café"\n'.encode("latin-1"))
    with pytest.raises(ValueError, match=r"'.*latin1.toml' is not UTF-8 text"):
        load_scenario(p)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="needs a non-root POSIX user")
def test_unreadable_file(tmp_path):
    p = tmp_path / "secret.toml"
    p.write_text(ROBOT0)
    p.chmod(0)
    try:
        with pytest.raises(ValueError, match=r"'.*secret.toml' cannot be read"):
            load_scenario(p)
    finally:
        p.chmod(0o600)


def test_unreadable_file_message(tmp_path, monkeypatch):
    """The same branch without relying on file permissions (root reads everything)."""
    p = tmp_path / "locked.toml"
    p.write_text(ROBOT0)

    def deny(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(type(p), "read_bytes", deny)
    with pytest.raises(ValueError, match=r"'.*locked.toml' cannot be read \(permission denied\)"):
        load_scenario(p)


def test_overlapping_obstacles_warn(tmp_path):
    text = ROBOT0 + "[[obstacles]]\nx = 1\ny = 1\nradius = 0.2\n"
    text += "[[obstacles]]\nx = 1.1\ny = 1\nradius = 0.2\n"
    with pytest.warns(UserWarning, match=r"obstacles\[0\] and obstacles\[1\] overlap"):
        sc = _load(tmp_path, text)
    assert len(sc.obstacles) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        get_scenario("paper")  # the presets do not overlap


BAD_DIRECT = [
    (lambda: Lissajous(w0="0.2"), r"Lissajous.w0 must be a real number .*\"0.2\" \(a string\)"),
    (lambda: Lissajous(w0=True), r"Lissajous.w0 must be a real number"),
    (lambda: RobotSpec(radius="x"), r"RobotSpec.radius must be a real number"),
    (lambda: get_scenario("paper").replace(dt=True), r"Scenario.dt must be a real number"),
    (lambda: get_scenario("single").replace(starts=1), r"Scenario.starts must be a sequence"),
    (lambda: get_scenario("single").replace(starts=(1,)), r"Scenario.starts\[0\] must be an arr"),
    (
        lambda: get_scenario("single").replace(starts=(("a", 0, 0),)),
        r"Scenario.starts\[0\] must be an array of 3 finite numbers",
    ),
    (lambda: get_scenario("single").replace(max_steps=2.0), r"max_steps must be an int >= 1"),
    (lambda: get_scenario("single").replace(name=""), r"Scenario.name must be a non-empty"),
    (
        lambda: get_scenario("single").replace(obstacles=(Obstacle(x="1.0", y=0, radius=0.1),)),
        r"Obstacle.x must be a real number, got '1.0'",
    ),
]


@pytest.mark.parametrize("make,match", BAD_DIRECT)
def test_bad_dataclass_values(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_field_error_pickles():
    import pickle

    with pytest.raises(ValueError) as info:
        Lissajous(w0="0.2")
    back = pickle.loads(pickle.dumps(info.value))
    assert str(back) == str(info.value) and back.field == "w0"


def test_documented_defaults_apply(tmp_path):
    sc = _load(tmp_path, ROBOT0, name="minimal.toml")
    assert sc.name == "minimal"
    assert sc.leaders[0] == Lissajous(w0=0.2)
    assert sc.dt == 0.1 and sc.obstacles == () and sc.robot == RobotSpec()


def test_numpy_values_round_trip(tmp_path):
    sc = Scenario(
        name='odd "name"\n\twith\\escapes',
        leaders=(Lissajous(w0=np.float32(0.1), phase=np.float64(-0.0), ax=np.int64(2)),),
        starts=(np.array([0.25, 0.0, math.pi / 2]),),
        obstacles=(Obstacle(x=1.0, y=-1.5, radius=0.1),),
        max_steps=np.int64(50),
        dt=1e-3,
    )
    p = tmp_path / "rt.toml"
    sc.save(p)
    back = load_scenario(p)
    assert back == sc
    assert back.to_toml() == sc.to_toml()


# --- env inputs ----------------------------------------------------------------------------
def _env(**kw):
    env = robotenv.parallel_env(scenario="paper-fast", **kw)
    env.reset(seed=0)
    return env


def test_infos_are_owned_by_the_caller():
    env = _env()
    go = {a: np.array([0.3, 0.3], np.float32) for a in env.agents}
    _, _, _, _, infos = env.step(go)
    before = env.state().copy()
    infos["robot_0"]["pose"] += 10.0
    infos["robot_0"]["wheels"][:] = 5.0
    infos["robot_1"]["reference"] += 1.0
    np.testing.assert_array_equal(env.state(), before)
    _, _, _, _, infos2 = env.step(go)
    assert np.linalg.norm(infos2["robot_0"]["pose"][:2] - (infos["robot_0"]["pose"][:2] - 10)) < 0.1


def test_numpy_scalars_accepted():
    env = robotenv.parallel_env(scenario="paper-fast", max_cycles=np.int64(5))
    assert env.scenario.max_steps == 5
    opts = {"start_noise": np.float32(0.01), "heading_noise": np.float64(0.1),
            "phase_noise": np.int32(0)}
    a, _ = env.reset(seed=np.int64(3), options=opts)
    b, _ = env.reset(seed=3, options={k: float(v) for k, v in opts.items()})
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    env.step({ag: np.array([np.float32(0.1), np.int64(0)]) for ag in env.agents})
    env.step({ag: [np.float32(0.1), np.int64(0)] for ag in env.agents})


OK = np.zeros(2, np.float32)
BAD_ACTIONS = [
    ({"robot_0": ["0.1", "0.2"], "robot_1": OK}, r"action of robot_0 must be .*real numbers"),
    ({"robot_0": OK, "robot_1": "fast"}, r"action of robot_1 must be .*real numbers"),
    ({"robot_0": [True, False], "robot_1": OK}, r"action of robot_0 must be .*not strings, bools"),
    ({"robot_0": np.array([True, False]), "robot_1": OK}, r"robot_0 .*array of dtype bool"),
    ({"robot_0": np.array([1 + 2j, 0]), "robot_1": OK}, r"robot_0 .*dtype complex128"),
    ({"robot_0": [0.1 + 0j, 0.0], "robot_1": OK}, r"action of robot_0 must be .*complex"),
    ({"robot_0": np.array(["0.1", "0.2"]), "robot_1": OK}, r"robot_0 .*array of dtype <U3"),
    ({"robot_0": None, "robot_1": OK}, r"action of robot_0 must be"),
    ({"robot_0": 0.5, "robot_1": OK}, r"action of robot_0 must be"),
    ({"robot_0": np.array([[0.1, 0.2]]), "robot_1": OK}, r"robot_0 must have shape \(2,\)"),
]


@pytest.mark.parametrize("actions,match", BAD_ACTIONS)
def test_non_numeric_actions_rejected(actions, match):
    env = _env()
    with pytest.raises(ValueError, match=match):
        env.step(actions)


@pytest.mark.parametrize("seed", [-1, True, False, [1, 2], 1.5, "3", np.float64(2.0)])
def test_bad_seeds(seed):
    env = robotenv.parallel_env(scenario="paper-fast")
    with pytest.raises(ValueError, match=r"seed must be None or an int >= 0, got"):
        env.reset(seed=seed)


@pytest.mark.parametrize("value", [True, "0.1", -0.1, float("nan"), [0.1], 1 + 0j])
def test_bad_reset_option_values(value):
    env = robotenv.parallel_env(scenario="paper-fast")
    with pytest.raises(ValueError, match=r"reset option start_noise must be a finite number"):
        env.reset(seed=0, options={"start_noise": value})


@pytest.mark.parametrize("value", [np.float64(3.0), True, 2.0, "5"])
def test_bad_max_cycles(value):
    with pytest.raises(ValueError, match=r"max_cycles must be an int >= 1"):
        robotenv.parallel_env(scenario="paper-fast", max_cycles=value)


def test_state_is_float64_with_wrapped_heading():
    env = robotenv.parallel_env(scenario="single", max_cycles=2000)
    env.reset(seed=0)
    spin = {"robot_0": np.array([0.35, -0.35], np.float32)}  # omega = 4.67 rad/s
    for _ in range(1000):
        _, _, _, _, infos = env.step(spin)
    s = env.state()
    assert s.dtype == np.float64 and env.state_space.dtype == np.float64
    assert env.state_space.contains(s)
    theta = infos["robot_0"]["pose"][2]  # the integrated heading: not wrapped
    assert theta > 400
    assert -math.pi <= s[2] < math.pi
    assert math.isclose(math.cos(s[2]), math.cos(theta), abs_tol=1e-9)
    assert math.isclose(math.sin(s[2]), math.sin(theta), abs_tol=1e-9)


def test_wrap_angle_range():
    from robotenv.env import wrap_angle

    x = np.array([-math.pi, math.pi, 3 * math.pi, -1e-20, 1e-20, 2 * math.pi - 1e-16, 1e6])
    w = wrap_angle(x)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-9)
    np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-9)
