"""Moving obstacles: analytic geometry, the env's use of it, and static scenarios unchanged."""

from __future__ import annotations

import dataclasses
import io
import math
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import robotenv
from robotenv.obstacles import obstacle_states
from robotenv.scenario import Lissajous, Obstacle, Scenario, get_scenario, load_scenario

DATA = Path(__file__).parent / "data"


# --- static scenarios are bit-identical to the code before moving obstacles ---------------
def _fixture_scenarios():
    yield "paper-fast", get_scenario("paper-fast")
    yield "ring-3", get_scenario("ring-3")
    yield (
        "custom",
        Scenario(
            name="custom",
            leaders=(
                Lissajous(w0=0.25, ax=0.8, ay=0.6, ratio=1.5, cx=0.1),
                Lissajous(w0=0.3, phase=1.0),
            ),
            starts=((0.9, 0.0, 1.6), (0.5, 0.8, -2.0)),
            obstacles=(
                Obstacle(0.3, 0.2, 0.1),
                Obstacle(-0.5, -0.3, 0.15),
                Obstacle(0.0, 0.9, 0.08),
            ),
            n_obstacle_obs=4,
            max_steps=80,
        ),
    )


@pytest.mark.parametrize("key,sc", list(_fixture_scenarios()), ids=lambda v: str(v)[:12])
def test_static_scenarios_bit_identical_to_recorded(key, sc):
    """``data/static_reference.npz`` was recorded with the code before moving obstacles (same
    scenarios, reset options, seed and random wheel speeds). The observation then had 4 fields
    per obstacle (dx, dy, radius, present); the new one has vx, vy (0 here) in between. The
    comparison is exact: a platform whose libm rounds cos/sin differently would fail it without
    a behaviour change (recorded with numpy/numba on Linux x86-64)."""
    ref = np.load(DATA / "static_reference.npz")
    env = robotenv.parallel_env(scenario=sc, collision_mode="continue", max_cycles=80)
    layout = env.layout
    rng = np.random.default_rng(123)
    obs, infos = env.reset(
        seed=5, options={"start_noise": 0.03, "heading_noise": 0.2, "phase_noise": 0.1}
    )
    names = env.possible_agents
    poses, old_obs, rewards, scalars = [], [], [], []

    def record(obs, infos, rew):
        poses.append(np.stack([infos[a]["pose"] for a in names]))
        o = np.stack([obs[a] for a in names])
        f = layout.decode(o)
        np.testing.assert_array_equal(f["obstacles"][..., 2:4], 0.0)
        old = [f[k].reshape(len(names), -1) for k in layout.names() if k != "obstacles"]
        old.append(f["obstacles"][..., [0, 1, 4, 5]].reshape(len(names), -1))
        old_obs.append(np.concatenate(old, axis=1))
        scalars.append(
            [
                [
                    infos[a]["obstacle_clearance"],
                    infos[a]["robot_distance"],
                    infos[a]["tracking_error"],
                ]
                for a in names
            ]
        )
        rewards.append([rew[a] for a in names])

    record(obs, infos, dict.fromkeys(names, 0.0))
    for _ in range(80):
        act = {a: rng.uniform(-0.8, 0.8, 2).astype(np.float32) for a in names}
        obs, rew, _, _, infos = env.step(act)
        record(obs, infos, rew)
    np.testing.assert_array_equal(np.asarray(poses), ref[f"{key}/poses"])
    np.testing.assert_array_equal(np.asarray(old_obs), ref[f"{key}/obs"])
    np.testing.assert_array_equal(np.asarray(rewards), ref[f"{key}/rewards"])
    np.testing.assert_array_equal(np.asarray(scalars), ref[f"{key}/scalars"])


# --- the motion, against analytic cases -----------------------------------------------------
def test_static_obstacle_never_moves():
    pos, vel = obstacle_states([Obstacle(0.3, -0.2, 0.1)], np.linspace(0, 50, 7))
    assert pos.shape == vel.shape == (7, 1, 2)
    np.testing.assert_array_equal(pos, np.broadcast_to([0.3, -0.2], (7, 1, 2)))
    np.testing.assert_array_equal(vel, 0.0)


def test_unbounded_line_is_straight_motion():
    o = Obstacle(1.0, 2.0, 0.1, motion="line", vx=0.3, vy=-0.4)
    t = np.array([0.0, 1.0, 10.0, 100.0])
    pos, vel = obstacle_states([o], t)
    np.testing.assert_allclose(pos[:, 0], np.column_stack([1.0 + 0.3 * t, 2.0 - 0.4 * t]))
    np.testing.assert_allclose(vel[:, 0], np.broadcast_to([0.3, -0.4], (4, 2)))


def test_bounded_line_ping_pongs():
    # speed 0.5 m/s along +x over 1 m: out in 2 s, back in 2 s, period 4 s
    o = Obstacle(0.0, 0.0, 0.1, motion="line", vx=0.5, vy=0.0, travel=1.0)
    t = np.array([0.0, 1.0, 1.9, 2.0, 2.1, 3.0, 4.0, 5.0, 6.5, 8.0])
    pos, vel = obstacle_states([o], t)
    x_expected = [0.0, 0.5, 0.95, 1.0, 0.95, 0.5, 0.0, 0.5, 0.75, 0.0]
    np.testing.assert_allclose(pos[:, 0, 0], x_expected, atol=1e-12)
    np.testing.assert_array_equal(pos[:, 0, 1], 0.0)
    # out (+v) before the far end, back (-v) from it on, out again from the start
    np.testing.assert_array_equal(
        vel[:, 0, 0], [0.5, 0.5, 0.5, -0.5, -0.5, -0.5, 0.5, 0.5, -0.5, 0.5]
    )
    # a diagonal stroke stays on its segment
    d = Obstacle(1.0, 1.0, 0.1, motion="line", vx=-0.3, vy=0.4, travel=0.5)
    pos, vel = obstacle_states([d], np.linspace(0, 20, 401))
    s = (pos[:, 0] - [1.0, 1.0]) @ np.array([-0.6, 0.8])  # distance along the unit direction
    np.testing.assert_allclose((pos[:, 0] - [1.0, 1.0]) - s[:, None] * [-0.6, 0.8], 0, atol=1e-12)
    assert s.min() >= -1e-12 and s.max() <= 0.5 + 1e-12 and s.max() > 0.49
    np.testing.assert_allclose(np.hypot(vel[:, 0, 0], vel[:, 0, 1]), 0.5)


def test_lissajous_velocity_is_the_derivative():
    path = Lissajous(w0=0.4, phase=0.7, ax=0.3, ay=0.2, ratio=1.5, cx=0.5, cy=-0.5)
    o = Obstacle.on_path(path, 0.1)
    t = np.linspace(0.0, 30.0, 301)
    pos, vel = obstacle_states([o, Obstacle(0, 0, 0.1)], t)
    h = 1e-5
    p_plus, _ = obstacle_states([o], t + h)
    p_minus, _ = obstacle_states([o], t - h)
    np.testing.assert_allclose(vel[:, 0], (p_plus[:, 0] - p_minus[:, 0]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(pos[0, 0], [o.x, o.y], atol=1e-15)
    a1 = path.w0 * t + path.phase
    np.testing.assert_allclose(pos[:, 0, 0], path.cx + path.ax * np.cos(a1), atol=1e-12)
    np.testing.assert_array_equal(pos[:, 1], 0.0)  # the static one in the same call


def test_line_obstacle_hits_stationary_robot_at_the_computed_time():
    # robot (radius 0.08) parked at the origin; obstacle r = 0.1 from x = 1.0 at -0.2 m/s:
    # contact when the centre distance is 0.18, i.e. x = 0.18 at t = (1.0 - 0.18) / 0.2 = 4.1 s
    sc = Scenario(
        name="hit",
        leaders=(Lissajous(w0=0.01, ax=0.5, ay=0.5, cx=-0.5, ratio=1.0),),
        starts=((0.0, 0.0, math.pi / 2),),
        obstacles=(Obstacle(1.0, 0.0, 0.1, motion="line", vx=-0.2, vy=0.0),),
        max_steps=60,
    )
    env = robotenv.parallel_env(scenario=sc, collision_mode="continue")
    obs, infos = env.reset(seed=0)
    t_hit = (1.0 - 0.18) / 0.2
    first_contact = None
    for k in range(1, 60):
        obs, _, _, _, infos = env.step({"robot_0": np.zeros(2, np.float32)})
        info = infos["robot_0"]
        t = k * sc.dt
        x = 1.0 - 0.2 * t
        assert info["obstacle_clearance"] == pytest.approx(abs(x) - 0.18, abs=1e-12)
        f = env.decode_observation(obs["robot_0"])["obstacles"][0]
        np.testing.assert_allclose(f, [x, 0.0, -0.2, 0.0, 0.1, 1.0], atol=1e-6)
        if info["obstacle_collision"] and first_contact is None:
            first_contact = t
    # first sample at or after 4.1 s with overlap (41 * 0.1 lands on the boundary: >= 4.1 s)
    assert first_contact is not None
    assert t_hit - 1e-9 < first_contact <= t_hit + sc.dt + 1e-9
    # it passes through and leaves contact again on the other side at x = -0.18 (t = 5.9 s)
    assert not infos["robot_0"]["obstacle_collision"]


def test_terminate_mode_ends_at_the_contact_step():
    sc = Scenario(
        name="hit",
        leaders=(Lissajous(w0=0.01, ax=0.5, ay=0.5, cx=-0.5, ratio=1.0),),
        starts=((0.0, 0.0, math.pi / 2),),
        obstacles=(Obstacle(0.0, 1.0, 0.1, motion="line", vx=0.0, vy=-0.5, travel=2.0),),
        max_steps=60,
    )
    env = robotenv.parallel_env(scenario=sc)
    env.reset(seed=0)
    # contact at y = 0.18: t = (1 - 0.18) / 0.5 = 1.64 s, i.e. the step ending at 1.7 s (k = 17)
    ended = None
    for k in range(1, 30):
        _, _, terms, _, infos = env.step({"robot_0": np.zeros(2, np.float32)})
        if terms["robot_0"]:
            ended = k
            break
    assert ended == 17 and infos["robot_0"]["obstacle_collision"]


def moving_scenario(max_steps=40):
    sc = get_scenario("ring-3")
    path = Lissajous(w0=0.5, phase=0.3, ax=0.3, ay=0.3, ratio=1.0, cx=0.0, cy=0.0)
    return sc.replace(
        name="moving",
        obstacles=(
            Obstacle(1.3, -1.3, 0.1, motion="line", vx=-0.1, vy=0.1, travel=1.5),
            Obstacle.on_path(path, 0.08),
            Obstacle(-1.3, 1.3, 0.05),
        ),
        max_steps=max_steps,
    )


def test_parallel_api_with_moving_obstacles():
    parallel_api_test(robotenv.parallel_env(scenario=moving_scenario()), num_cycles=40)


def test_render_shows_moving_obstacles():
    env = robotenv.parallel_env(scenario=moving_scenario(), render_mode="rgb_array")
    env.reset(seed=0)
    a = env.render()
    for _ in range(10):
        env.step({ag: np.zeros(2, np.float32) for ag in env.agents})
    b = env.render()
    env.close()
    assert a.shape == b.shape and a.dtype == np.uint8 and not np.array_equal(a, b)


def test_metrics_use_obstacle_positions_at_each_sample():
    from robotenv.metrics import Episode, collisions, min_obstacle_clearance

    sc = Scenario(
        name="hit",
        leaders=(Lissajous(w0=0.01, ax=0.5, ay=0.5, cx=-0.5, ratio=1.0),),
        starts=((0.0, 0.0, math.pi / 2),),
        obstacles=(Obstacle(1.0, 0.0, 0.1, motion="line", vx=-0.2, vy=0.0),),
        max_steps=60,
    )
    poses = np.tile([0.0, 0.0, math.pi / 2], (61, 1, 1))
    ep = Episode.from_trajectory(sc, poses, np.zeros((60, 1, 2)))
    assert ep.obstacle_paths.shape == (61, 1, 2)
    # x(t) = 1 - 0.2 t passes the origin: the closest approach is full overlap (-0.18)
    assert min_obstacle_clearance(ep)[0] == pytest.approx(-0.18, abs=1e-9)
    assert collisions(ep)["obstacle"] == 1
    # an episode without the recorded paths measures the same from its scenario TOML
    bare = dataclasses.replace(ep, obstacle_paths=None)
    np.testing.assert_array_equal(bare.obstacle_centres, ep.obstacle_centres)
    back = Episode.from_npz(io.BytesIO(ep.to_npz_bytes()))
    np.testing.assert_array_equal(back.obstacle_paths, ep.obstacle_paths)


# --- validation and TOML ------------------------------------------------------------------
PATH = Lissajous(w0=0.3, phase=0.2, ax=0.4, ay=0.3, ratio=2.0, cx=0.1, cy=0.2)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"motion": "spin"}, "motion must be one of"),
        ({"motion": 1}, "motion must be one of"),
        ({"vx": True, "motion": "line"}, "vx must be a real number"),
        ({"vx": "0.1", "motion": "line"}, "vx must be a real number"),
        ({"vx": math.nan, "motion": "line"}, "vx must be finite"),
        ({"travel": -1.0, "motion": "line", "vx": 0.1}, "travel must be >= 0"),
        ({"motion": "line"}, "must not both be 0"),
        ({"vx": 0.1}, "must be 0 for motion 'static'"),
        ({"travel": 0.5}, "must be 0 for motion 'static'"),
        ({"path": PATH}, "path must be None for motion 'static'"),
        ({"motion": "line", "vx": 0.1, "path": PATH}, "path must be None for motion 'line'"),
        ({"motion": "lissajous"}, "path must be a Lissajous"),
        ({"motion": "lissajous", "path": PATH}, "must equal the path's point at t = 0"),
        ({"motion": "lissajous", "path": PATH, "vx": 0.1}, "must be 0 for motion 'lissajous'"),
        ({"radius": 0.0}, "radius must be > 0"),
        ({"radius": False}, "radius must be a real number"),
    ],
)
def test_obstacle_validation(kwargs, match):
    base = {"x": 0.0, "y": 0.0, "radius": 0.1}
    with pytest.raises(ValueError, match=match):
        Obstacle(**{**base, **kwargs})


def test_lissajous_start_tolerance():
    x0, y0 = Obstacle.path_start(PATH)
    Obstacle(x0 + 5e-10, y0, 0.1, motion="lissajous", path=PATH)
    with pytest.raises(ValueError, match="within 1e-09"):
        Obstacle(x0 + 1e-8, y0, 0.1, motion="lissajous", path=PATH)


def test_moving_obstacles_toml_round_trip(tmp_path):
    sc = moving_scenario()
    text = sc.to_toml()
    assert 'motion = "line"' in text and "path = { w0 = 0.5" in text
    sc.save(tmp_path / "moving.toml")
    back = load_scenario(tmp_path / "moving.toml")
    assert back.obstacles == sc.obstacles
    assert back.replace(name=sc.name) == sc
    # static obstacles are written as before: x, y, radius only
    assert "motion" not in get_scenario("paper").to_toml()


def test_toml_obstacle_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "bad"\n[[robots]]\nstart = [0.25, 0.0, 1.57]\n[robots.leader]\nw0 = 0.2\n'
        '[[obstacles]]\nx = 0.9\ny = 0.9\nradius = 0.1\nmotion = "lissajous"\n'
        "path = { w0 = 0.2, wobble = 1.0 }\n"
    )
    with pytest.raises(ValueError, match=r"obstacles\[0\]\.path: unknown key\(s\) \['wobble'\]"):
        load_scenario(bad)
    bad.write_text(bad.read_text().replace(", wobble = 1.0", ""))
    with pytest.raises(ValueError, match=r"obstacles\[0\].*path's point at t = 0"):
        load_scenario(bad)


def test_compiled_state_at_equals_batched_states():
    """The env steps with the compiled scalar-time twin; it must agree with the one definition."""
    from robotenv.obstacles import ObstacleMotion

    extra = Obstacle(0.2, 0.1, 0.1, motion="line", vx=0.05, vy=0.0)
    motion = ObstacleMotion((*moving_scenario().obstacles, extra))
    times = np.concatenate([np.linspace(0.0, 100.0, 1001), [7.5, 15.0, 22.5]])  # + reversals
    pos, vel = motion.states(times)
    for k, t in enumerate(times):
        p1, v1 = motion.state_at(t)
        np.testing.assert_allclose(p1, pos[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(v1, vel[k], rtol=0, atol=1e-12)
