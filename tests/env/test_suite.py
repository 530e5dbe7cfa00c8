"""The procedural scenario suite: deterministic, valid, feasible, disjoint, and usable by name."""

from __future__ import annotations

import collections
import hashlib
import math
import re

import numpy as np
import pytest
import tomllib

import robotenv
from robotenv.leaders import reference
from robotenv.scenario import Lissajous, Obstacle, Scenario, get_scenario
from robotenv.suite import (
    MASTER_SEEDS,
    SuiteParams,
    feasibility_problems,
    generate_scenario,
    parse_suite_name,
    suite_names,
)

# sha256 of the concatenated TOML of every scenario of the split; changes only if the generator
# (or the TOML writer) changes, which must never happen for a published version. The curves'
# w0 and phases come from numpy's sin/cos/hypot: recorded on Linux x86-64.
SUITE_HASHES = {
    "train": "d9f22246a1cc599007aa142e34ce87915b1f8054497b74c0168d232cd7a535ee",
    "test": "3cd2df2618efdde67673041893bc5b347b160bfa47ac2841b1cdf71181179d4f",
    "val": "4c27170f4e0861c000d972195e0d66e8fc14c4feba47cd975274e88467b2bd50",
    "dev": "072ebeac965f9d8fc707b2b21d6850aed7d1686420799a53177750d1e93bb957",
}
P = SuiteParams()


@pytest.fixture(scope="module", params=["train", "val", "dev", "test"])
def split(request):
    return request.param, robotenv.suite("v1", split=request.param)


def test_suite_is_fixed(split):
    name, scenarios = split
    assert len(scenarios) >= 30
    text = "".join(sc.to_toml() for sc in scenarios)
    assert hashlib.sha256(text.encode()).hexdigest() == SUITE_HASHES[name]


def test_suite_is_deterministic_without_the_cache(split):
    name, scenarios = split
    assert robotenv.suite("v1", split=name) == scenarios
    for k in (0, 5, len(scenarios) - 1):
        fresh = generate_scenario(
            np.random.default_rng([MASTER_SEEDS[("v1", name)], k]), P, name=scenarios[k].name
        )
        assert fresh == scenarios[k]


@pytest.mark.parametrize(
    ("a", "b"),
    [("train", "test"), ("val", "test"), ("train", "val"), ("dev", "test"), ("dev", "train"),
     ("dev", "val")],
)
def test_splits_are_disjoint(a, b):
    first = robotenv.suite("v1", a)
    second = robotenv.suite("v1", b)
    assert MASTER_SEEDS[("v1", a)] != MASTER_SEEDS[("v1", b)]
    unnamed = {sc.replace(name="x") for sc in first}
    assert not any(sc.replace(name="x") in unnamed for sc in second)
    # not even one leader curve is shared between the splits
    first_leaders = {lead for sc in first for lead in sc.leaders}
    assert not any(lead in first_leaders for sc in second for lead in sc.leaders)


def test_dev_split_is_the_large_pool():
    assert len(robotenv.suite("v1", "dev")) == 256 == len(suite_names("v1", "dev"))
    assert parse_suite_name("suite:v1/dev/255") == ("v1", "dev", 255)
    with pytest.raises(ValueError, match=r"has scenarios 0\.\.255, got 256"):
        parse_suite_name("suite:v1/dev/256")


def test_val_split_is_larger():
    assert len(robotenv.suite("v1", "val")) == 64 == len(suite_names("v1", "val"))
    assert parse_suite_name("suite:v1/val/63") == ("v1", "val", 63)
    with pytest.raises(ValueError, match=r"has scenarios 0\.\.63, got 64"):
        parse_suite_name("suite:v1/val/64")


def test_scenarios_are_valid_and_feasible(split):
    name, scenarios = split
    for k, sc in enumerate(scenarios):
        assert sc.name == f"suite:v1/{name}/{k}"
        assert 2 <= sc.n_robots <= 6 and 0 <= len(sc.obstacles) <= 6
        assert 300 <= sc.max_steps <= 600 and sc.dt == 0.1
        assert feasibility_problems(sc, P) == []
        for lead in sc.leaders:
            assert lead.ratio in (1.0, 1.5, 2.0, 3.0)
            assert 0.5 <= lead.ax <= 1.5 and 0.5 <= lead.ay <= 1.5
        pos0, _, head0 = reference(sc.leaders, 0.0)
        for i, (x, y, th) in enumerate(sc.starts):
            off = math.hypot(x - pos0[i, 0], y - pos0[i, 1])
            assert 0.03 - 1e-12 <= off <= 0.10 + 1e-12  # off the path
            assert th == pytest.approx(float(head0[i]))  # heading along it
        for o in sc.obstacles:
            assert 0.06 <= o.radius <= 0.15
        # the scenario survives its own TOML
        back = Scenario.from_dict(tomllib.loads(sc.to_toml()))
        assert back == sc


def test_suite_covers_its_families(split):
    _, scenarios = split
    leaders = [lead for sc in scenarios for lead in sc.leaders]
    assert {lead.ratio for lead in leaders} == {1.0, 1.5, 2.0, 3.0}
    assert {sc.n_robots for sc in scenarios} == {2, 3, 4, 5, 6}
    motions = collections.Counter(o.motion for sc in scenarios for o in sc.obstacles)
    assert motions["line"] >= 5 and motions["lissajous"] >= 5 and motions["static"] >= 20
    assert any(not sc.obstacles for sc in scenarios)
    # mean leader speeds spread over 0.02-0.3 m/s
    speeds = []
    for lead in leaders:
        t = np.linspace(0.0, 2 * math.pi * (2 if lead.ratio == 1.5 else 1) / lead.w0, 2001)
        _, vel, _ = reference([lead], t[:, None])
        speeds.append(np.hypot(vel[:, 0, 0], vel[:, 0, 1]).mean())
    assert 0.015 < min(speeds) < 0.04 and 0.25 < max(speeds) < 0.32
    # encounters: pairs of leaders that come within 0.5 m, by relative heading at the closest
    # approach: head-on (> 137 deg), crossing, following (< 46 deg)
    kinds = collections.Counter()
    for sc in scenarios:
        t = sc.dt * np.arange(sc.max_steps + 1)
        ref, _, head = reference(sc.leaders, t[:, None])
        for i in range(sc.n_robots):
            for j in range(i):
                d = np.hypot(*(ref[:, i] - ref[:, j]).T)
                k = int(np.argmin(d))
                if d[k] < 0.5:
                    rel = abs(np.angle(np.exp(1j * (head[k, i] - head[k, j]))))
                    kinds["head-on" if rel > 2.4 else "crossing" if rel > 0.8 else "following"] += 1
    assert min(kinds["head-on"], kinds["crossing"], kinds["following"]) >= 10, kinds


def test_every_scenario_resets_and_steps(split):
    _, scenarios = split
    for sc in scenarios:
        env = robotenv.parallel_env(scenario=sc, collision_mode="continue")
        obs, infos = env.reset(seed=0)
        assert set(obs) == set(env.possible_agents)
        for _ in range(3):
            obs, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        assert not any(i["obstacle_collision"] or i["robot_collision"] for i in infos.values())


def test_names_resolve_everywhere():
    names = suite_names("v1", "test")
    assert robotenv.suite_names("v1", "test") == names
    assert names[7] == "suite:v1/test/7"
    sc = get_scenario("suite:v1/test/7")
    assert sc == robotenv.suite("v1", "test")[7] and sc.name == "suite:v1/test/7"
    env = robotenv.parallel_env(scenario="suite:v1/train/3")
    assert env.scenario == robotenv.suite("v1", "train")[3]
    assert parse_suite_name("suite:v1/train/12") == ("v1", "train", 12)


@pytest.mark.parametrize(
    "name,match",
    [
        ("suite:v9/test/1", "unknown suite version 'v9'"),
        ("suite:v1/holdout/1", "split must be one of"),
        ("suite:v1/test", "must look like"),
        ("suite:v1/test/x", "must look like"),
        ("suite:v1/test/99", r"has scenarios 0\.\.31, got 99"),
    ],
)
def test_bad_suite_names(name, match):
    with pytest.raises(ValueError, match=match):
        get_scenario(name)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"n_scenarios": 0}, "n_scenarios must be an int >= 1"),
        ({"robots": (3, 2)}, "robots must be ints"),
        ({"obstacles": (-1, 2)}, "obstacles must be ints"),
        ({"speed": (0.3, 0.02)}, r"speed must be a range"),
        ({"moving_fraction": 1.5}, r"moving_fraction must be in \[0, 1\]"),
        ({"wheel_fraction": 0.0}, r"wheel_fraction must be in \(0, 1\]"),
        ({"leader_conflict": -1.0}, "leader_conflict must be > 0"),
        ({"ratios": ()}, "ratios must be positive"),
    ],
)
def test_suite_params_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SuiteParams(**kwargs)


# --- the feasibility checker rejects constructed infeasible scenarios ---------------------
def _two_robots(**changes):
    base = Scenario(
        name="feasible",
        leaders=(
            Lissajous(w0=0.2, ax=1.0, ay=1.0, ratio=1.0),
            Lissajous(w0=0.2, ax=0.5, ay=0.5, ratio=1.0, cx=3.0),
        ),
        starts=((1.05, 0.0, math.pi / 2), (3.55, 0.0, math.pi / 2)),
        max_steps=300,
    )
    return base.replace(**changes)


PARAMS = SuiteParams(arena=4.0)


def test_feasible_reference_case():
    assert feasibility_problems(_two_robots(), PARAMS) == []


@pytest.mark.parametrize(
    "changes,match",
    [
        # two static obstacles on the circle 0.1 m apart: no room for a 0.16 m robot between
        (
            {"obstacles": (Obstacle(0.0, 1.0, 0.1), Obstacle(0.0, 1.3, 0.1))},
            "leave less than 0.310 m between them",
        ),
        # an obstacle that rides on leader 0's reference point for the whole episode
        (
            {"obstacles": (Obstacle.on_path(Lissajous(w0=0.2, ratio=1.0, phase=0.2), 0.1),)},
            r"obstacle 0 \(lissajous\) blocks leader 0's reference for 30.1 s",
        ),
        # a line obstacle on the tangent at (0, 1), there with the leader (t = 7.85 s) at the
        # leader's speed: within 0.23 m of it for about 2 * 3.4 s
        (
            {"obstacles": (Obstacle(1.57, 1.0, 0.1, motion="line", vx=-0.2, vy=0.0),)},
            r"obstacle 0 \(line\) blocks leader 0's reference for [67]\.\d s",
        ),
        # a large static obstacle on a slow leader's path: blocked for longer than allowed
        (
            {
                "leaders": (
                    Lissajous(w0=0.02, ratio=1.0),
                    Lissajous(w0=0.2, ax=0.5, ay=0.5, ratio=1.0, cx=3.0),
                ),
                "obstacles": (Obstacle(math.cos(0.32), math.sin(0.32), 0.15),),
            },
            r"obstacle 0 \(static\) blocks leader 0's reference for 2\d\.\d s",
        ),
        # leaders on the same circle 0.1 rad apart: closer than the safety distance all along
        (
            {
                "leaders": (Lissajous(w0=0.2, ratio=1.0), Lissajous(w0=0.2, ratio=1.0, phase=0.1)),
                "starts": ((1.05, 0.0, math.pi / 2), (1.0, 0.4, math.pi / 2)),
            },
            "leaders 0 and 1 are closer than the safety distance for 30.1 s",
        ),
        # a leader faster than the wheels allow
        (
            {
                "leaders": (
                    Lissajous(w0=0.7, ratio=1.0),
                    Lissajous(w0=0.2, ax=0.5, ay=0.5, ratio=1.0, cx=3.0),
                )
            },
            "leader 0 needs wheel speed",
        ),
        # an obstacle on leader 0's start point
        ({"obstacles": (Obstacle(1.0, 0.2, 0.1),)}, "leader 0 starts inside obstacle 0"),
        # starts closer than the safety distance
        (
            {"starts": ((1.05, 0.0, math.pi / 2), (1.05, 0.25, math.pi / 2))},
            "starts 0 and 1 are 0.250 m apart",
        ),
    ],
)
def test_feasibility_rejects(changes, match):
    problems = feasibility_problems(_two_robots(**changes), PARAMS)
    assert any(re.search(match, p) for p in problems), problems


def test_leader_outside_the_arena_is_rejected():
    problems = feasibility_problems(_two_robots(), SuiteParams(arena=3.0))
    assert problems == ["leader 1 leaves the arena (|x|, |y| <= 3.0 m)"]
