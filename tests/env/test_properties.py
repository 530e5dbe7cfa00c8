"""Property tests (issue #13, item 7): any input gives a valid env or a ValueError naming a field.

Scenario dicts, TOML text and actions are generated with hypothesis; the only outcomes allowed
are a scenario the env runs with, or a ``ValueError`` whose message starts with the source and
names a key of the layout. Any other exception (TypeError, numba errors, MemoryError...) fails.
"""

import math
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import robotenv
from robotenv.scenario import Disturbances, Scenario, get_scenario, load_scenario

SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

TOP_KEYS = [
    "disturbances", "obs_noise", "actuation_noise", "wheel_base_factor", "wheel_accel_limit",
    "delay_steps", "drop_prob", "others_noise", "name", "dt", "max_steps", "safety_distance",
    "obstacle_margin", "n_obstacle_obs",
    "n_lookahead", "lookahead_dt", "robot", "weights", "robots", "obstacles",
]
NESTED_KEYS = [
    "start", "leader", "w0", "phase", "ax", "ay", "ratio", "cx", "cy", "x", "y", "radius",
    "wheel_base", "max_wheel_speed", "max_angular_rate", "tracking", "effort", "proximity",
    "collision",
]
FIELD = re.compile(r"\b(" + "|".join(TOP_KEYS + NESTED_KEYS + ["starts", "obstacles"]) + r")\b")

# values a hostile file could hold: sensible numbers, edge numbers, and wrong types
numbers = st.one_of(
    st.floats(-3, 3, allow_nan=False),
    st.floats(0.01, 2),
    st.integers(-5, 2000),
    st.sampled_from([0, 0.0, -0.0, 1e10, 10**10, -1e-300, float("inf"), float("nan"), 1e300]),
)
wrong = st.one_of(
    st.booleans(), st.text(max_size=5), st.none(), st.just([]), st.just({}),
    st.complex_numbers(max_magnitude=2),
)
scalars = st.one_of(numbers, numbers, numbers, wrong)
poses = st.one_of(
    st.lists(st.floats(-2, 2, allow_nan=False), min_size=3, max_size=3),
    st.lists(scalars, min_size=0, max_size=4),
    scalars,
)


def _table(keys):
    return st.dictionaries(st.sampled_from(keys), scalars, max_size=len(keys))


good_pose = st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-4, 4))
leaders = st.one_of(
    st.fixed_dictionaries({"w0": st.floats(0.01, 1)},
                          optional={"phase": st.floats(-4, 4), "ax": st.floats(0.1, 2)}),
    st.fixed_dictionaries({"w0": scalars}, optional={"phase": scalars, "ax": scalars}),
    _table(["w0", "phase", "ax", "ay", "ratio", "cx", "cy", "bogus"]),
    scalars,
)
good_robot = st.fixed_dictionaries({"start": good_pose.map(list), "leader": leaders})
robots_tables = st.one_of(
    good_robot,
    good_robot,
    st.fixed_dictionaries({"start": poses, "leader": leaders}),
    st.dictionaries(st.sampled_from(["start", "leader", "extra"]), scalars, max_size=3),
)
obstacles = st.one_of(
    st.fixed_dictionaries(
        {"x": st.floats(-2, 2), "y": st.floats(-2, 2), "radius": st.floats(0.01, 0.3)}
    ),
    _table(["x", "y", "radius", "z"]),
)


def _either(good):
    """Mostly a sensible value, sometimes a hostile one."""
    return _weighted((3, good), (1, scalars))


def _weighted(*pairs):
    """``st.one_of`` with integer weights (hypothesis draws the branches evenly otherwise)."""
    flat = [strat for w, strat in pairs for _ in range(w)]
    return st.integers(0, len(flat) - 1).flatmap(lambda i: flat[i])


scenario_dicts = st.fixed_dictionaries(
    {"robots": _weighted((1, scalars), (3, st.lists(robots_tables, min_size=1, max_size=3)),
                         (6, st.lists(good_robot, min_size=1, max_size=3)))},
    optional={
        "name": st.one_of(st.text(min_size=1, max_size=8), scalars),
        "dt": _either(st.floats(0.01, 0.5)),
        "max_steps": _either(st.integers(1, 1000)),
        "safety_distance": _either(st.floats(0.16, 1)),
        "obstacle_margin": _either(st.floats(0, 0.2)),
        "n_obstacle_obs": _either(st.integers(0, 5)),
        "n_lookahead": _either(st.integers(0, 5)),
        "lookahead_dt": _either(st.floats(0.01, 1)),
        "robot": st.one_of(_table(["wheel_base", "radius", "max_wheel_speed", "max_angular_rate"]),
                           scalars),
        "weights": st.one_of(_table(["tracking", "effort", "proximity", "collision"]), scalars),
        "obstacles": st.one_of(st.lists(obstacles, max_size=3), scalars),
        "disturbances": st.one_of(
            st.fixed_dictionaries({}, optional={
                "obs_noise": _either(st.floats(0, 0.1)),
                "actuation_noise": _either(st.floats(0, 0.1)),
                "wheel_base_factor": _either(st.floats(0.5, 2)),
                "wheel_accel_limit": _either(st.floats(0, 5)),
                "delay_steps": _either(st.integers(0, 5)),
                "drop_prob": _either(st.floats(0, 0.99)),
                "others_noise": scalars,
            }),
            scalars,
        ),
    },
).flatmap(lambda d: _weighted((9, st.just(d)), (1, st.just({**d, "junk": 1}))))


def _check_outcome(make, source):
    """``make()`` gives a Scenario the env runs, or a ValueError naming the source and a field."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = make()
    except ValueError as exc:
        msg = str(exc)
        assert source in msg, msg
        assert FIELD.search(msg) or "TOML" in msg or "UTF-8" in msg, msg
        return None
    assert isinstance(sc, Scenario)
    env = robotenv.parallel_env(scenario=sc.replace(max_steps=min(sc.max_steps, 3)))
    obs, _ = env.reset(seed=0)
    assert set(obs) == set(env.possible_agents)
    obs, rew, _, _, _ = env.step({a: np.full(2, 0.3, np.float32) for a in env.agents})
    # a scenario that loads must simulate in finite numbers (1e300 used to load and overflow)
    assert all(np.all(np.isfinite(o)) for o in obs.values())
    assert all(np.isfinite(r) for r in rew.values())
    return sc


@SETTINGS
@given(data=scenario_dicts)
def test_scenario_dicts_give_env_or_named_error(data):
    _check_outcome(lambda: Scenario.from_dict(data, source="gen.toml"), "gen.toml")


# TOML text: a valid file with one value replaced by a hostile literal, or garbage
BASE_LINES = (
    get_scenario("paper-fast")
    .replace(disturbances=Disturbances(obs_noise=0.01, delay_steps=1, drop_prob=0.1))
    .to_toml()
    .splitlines()
)
LITERALS = st.sampled_from([
    '"0.1"', "true", "false", "1e10", "10000000000", "-1", "0", "nan", "inf", "-inf", "[]",
    "[1, 2]", '["a", 0, 0]', "{}", "{ w0 = 0.2 }", "1979-05-27", '""', "1", "0.5", "-0.0",
    "[0.0, 0.0, 0.0]", "[true, 0, 0]", "3.0", "{ w0 = \"x\" }",
])


@st.composite
def toml_texts(draw):
    lines = list(BASE_LINES)
    for _ in range(draw(st.integers(1, 3))):
        idx = draw(st.sampled_from([i for i, ln in enumerate(lines) if " = " in ln]))
        key = lines[idx].split(" = ")[0]
        lines[idx] = f"{key} = {draw(LITERALS)}"
    if draw(st.booleans()):
        drop = draw(st.sampled_from(range(len(lines))))
        del lines[drop]
    return "\n".join(lines) + "\n"


@SETTINGS
@given(text=toml_texts())
def test_toml_texts_give_env_or_named_error(tmp_path, text):
    p = tmp_path / "hyp.toml"
    p.write_text(text)
    _check_outcome(lambda: load_scenario(p), "hyp.toml")


@SETTINGS
@given(blob=st.one_of(st.binary(max_size=60), st.text(max_size=60).map(str.encode)))
def test_arbitrary_bytes_give_env_or_error(tmp_path, blob):
    p = tmp_path / "blob.toml"
    p.write_bytes(blob)
    try:
        load_scenario(p)
    except ValueError as exc:
        assert "blob.toml" in str(exc)


@SETTINGS
@given(
    w0=st.floats(1e-3, 10), phase=st.floats(-10, 10), ax=st.floats(0.01, 5),
    dt=st.floats(1e-3, 1), steps=st.integers(1, 10**6),
    name=st.text(min_size=1, max_size=10).filter(lambda s: not any(0xD800 <= ord(c) <= 0xDFFF
                                                                    for c in s)),
)
def test_round_trip_is_exact(tmp_path, w0, phase, ax, dt, steps, name):
    sc = get_scenario("single").replace(
        name=name, leaders=(robotenv.Lissajous(w0=w0, phase=phase, ax=ax),), dt=dt,
        max_steps=steps,
    )
    p = tmp_path / "rt.toml"
    sc.save(p)
    back = load_scenario(p)
    assert back == sc and back.to_toml() == sc.to_toml()


# actions: anything a caller could pass
action_values = st.one_of(
    st.lists(st.one_of(st.floats(allow_nan=True), st.integers(-10**20, 10**20), st.booleans(),
                       st.text(max_size=3), st.complex_numbers(), st.none()), max_size=3),
    st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    st.floats(), st.text(max_size=4), st.booleans(), st.none(),
    st.sampled_from([np.array([0.1, 0.2]), np.array([True, False]), np.array([1 + 1j, 0]),
                     np.array(["a", "b"]), np.zeros((2, 1)), np.zeros(3, np.int8),
                     np.array([0.1, None], dtype=object), np.float32(0.3),
                     np.array([np.nan, 0.0]), np.array([1e300, -1e300])]),
)
ENV = robotenv.parallel_env(scenario="paper-fast", collision_mode="continue", max_cycles=10**6)


@SETTINGS
@given(a0=action_values, a1=action_values)
def test_actions_step_or_name_the_agent(a0, a1):
    ENV.reset(seed=0)
    try:
        _, _, _, _, infos = ENV.step({"robot_0": a0, "robot_1": a1})
    except ValueError as exc:
        assert re.search(r"action of robot_[01]", str(exc)), str(exc)
        return
    for a in ENV.possible_agents:
        assert np.all(np.isfinite(infos[a]["pose"]))
        assert np.all(np.abs(infos[a]["wheels"]) <= ENV.scenario.robot.max_wheel_speed)


@pytest.mark.parametrize("seed", [0, 1, 2**63, np.int64(5), np.uint32(7)])
def test_good_seeds_are_deterministic(seed):
    env = robotenv.parallel_env(scenario="paper-fast")
    a, _ = env.reset(seed=seed, options={"start_noise": 0.05})
    b, _ = env.reset(seed=int(seed), options={"start_noise": 0.05})
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert math.isfinite(float(a["robot_0"][0]))
