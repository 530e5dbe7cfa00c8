"""Finite but huge (or tiny) scenario numbers: a named error at load, never inf or NaN later.

Before the bounds, ``w0 = 1e300``, ``dt = 1e300``, a start or an obstacle at 1e300 m, a ratio of
1e300, ``safety_distance = 1e200``, ``obs_noise = 1e300``, ``wheel_base_factor = 1e-300`` or a
reset ``start_noise = 1e200`` loaded and then stepped to non-finite observations or rewards,
and ``max_wheel_speed = 1e300`` failed inside gymnasium's ``Box``.
"""

import warnings

import numpy as np
import pytest

import robotenv
from robotenv.scenario import (
    MAX_MAGNITUDE,
    MIN_MAGNITUDE,
    Disturbances,
    Lissajous,
    Obstacle,
    RewardWeights,
    RobotSpec,
    Scenario,
    get_scenario,
    load_scenario,
)

H, T = 1e300, 1e-300
BASE = get_scenario("paper-fast")
POS = r"\[1e-06, 1e\+06\]"
SPAN = r"\[-1e\+06, 1e\+06\]"
NONNEG = r"\[0, 1e\+06\]"


def _leaders(**kw):
    return tuple(Lissajous(w0=kw.pop("w0", 0.2), phase=lead.phase, **kw) for lead in BASE.leaders)


BAD = [
    (lambda: BASE.replace(leaders=_leaders(w0=H)), rf"Lissajous.w0 must be in {POS}"),
    (lambda: BASE.replace(leaders=_leaders(w0=T)), rf"Lissajous.w0 must be in {POS}"),
    (lambda: BASE.replace(leaders=_leaders(ratio=H)), rf"Lissajous.ratio must be in {POS}"),
    (lambda: BASE.replace(leaders=_leaders(ax=H)), rf"Lissajous.ax must be in {POS}"),
    (lambda: BASE.replace(leaders=_leaders(cx=-H)), rf"Lissajous.cx must be in {SPAN}"),
    (lambda: BASE.replace(dt=H), rf"Scenario.dt must be in {POS}"),
    (lambda: BASE.replace(lookahead_dt=H), rf"Scenario.lookahead_dt must be in {POS}"),
    (lambda: BASE.replace(safety_distance=1e200), rf"Scenario.safety_distance must be in {SPAN}"),
    (lambda: BASE.replace(obstacle_margin=1e200), rf"Scenario.obstacle_margin must be in {NONNEG}"),
    (lambda: BASE.replace(starts=((H, 0.0, 0.0), (-0.75, 0.0, 0.0))),
     rf"Scenario.starts\[0\] must be an array of 3 finite numbers .*x and y in {SPAN}"),
    (lambda: BASE.replace(obstacles=(Obstacle(H, 0.0, 0.1),)), rf"Obstacle.x must be in {SPAN}"),
    (lambda: Obstacle(3.0, 3.0, 0.1, motion="line", vx=1e200), rf"Obstacle.vx must be in {SPAN}"),
    (lambda: Obstacle(3.0, 3.0, H), rf"Obstacle.radius must be in {SPAN}"),
    (lambda: RobotSpec(max_wheel_speed=H), rf"RobotSpec.max_wheel_speed must be in {POS}"),
    (lambda: RobotSpec(wheel_base=T), rf"RobotSpec.wheel_base must be in {POS}"),
    (lambda: RewardWeights(tracking=H), rf"RewardWeights.tracking must be in {NONNEG}"),
    (lambda: Disturbances(obs_noise=H), rf"Disturbances.obs_noise must be in {NONNEG}"),
    (lambda: Disturbances(others_noise=H), rf"Disturbances.others_noise must be in {NONNEG}"),
    (lambda: Disturbances(actuation_noise=H), rf"Disturbances.actuation_noise must be in {NONNEG}"),
    (lambda: Disturbances(wheel_base_factor=T), rf"wheel_base_factor must be in {POS}"),
    (lambda: Disturbances(wheel_accel_limit=H), rf"wheel_accel_limit must be in {NONNEG}"),
]


@pytest.mark.parametrize("make,match", BAD)
def test_out_of_range_magnitudes_are_named(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("line,match", [
    ("dt = 1e300\n", rf"t.toml: dt: expected a number in {POS}, got 1e\+300 \(a float\)"),
    ("[robot]\nmax_wheel_speed = 1e300\n", rf"robot.max_wheel_speed: expected a number in {POS}"),
    ("[disturbances]\nwheel_base_factor = 1e-300\n",
     rf"disturbances.wheel_base_factor: expected a number in {POS}"),
])
def test_out_of_range_in_a_file(tmp_path, line, match):
    p = tmp_path / "t.toml"
    p.write_text(line + "[[robots]]\nstart = [0, 0, 0]\nleader = { w0 = 0.2 }\n")
    with pytest.raises(ValueError, match=match):
        load_scenario(p)
    p.write_text("[[robots]]\nstart = [0, 0, 0]\nleader = { w0 = 0.2, cx = 1e300 }\n")
    with pytest.raises(ValueError, match=rf"robots\[0\].leader.cx: expected a number in {SPAN}"):
        load_scenario(p)


@pytest.mark.parametrize("key", ["start_noise", "heading_noise", "phase_noise"])
def test_huge_reset_noise_is_named(key):
    env = robotenv.parallel_env(scenario="paper-fast")
    with pytest.raises(ValueError, match=rf"reset option {key} must be a finite number >= 0 "
                       r"\(at most 1e\+06\)"):
        env.reset(seed=0, options={key: 1e200})
    venv = robotenv.vector_env(2, scenario="paper-fast")
    with pytest.raises(ValueError, match=rf"reset option {key} must be"):
        venv.reset(seed=0, options={key: 1e200})


def _edge(variant: int) -> Scenario:
    """Every number at one end of its range (phases and headings at 1e300)."""
    M, m = MAX_MAGNITUDE, MIN_MAGNITUDE
    big = Lissajous(w0=M, ax=M, ay=M, ratio=M, cx=M, cy=-M, phase=H)
    small = Lissajous(w0=m, ax=m, ay=m, ratio=m, cx=-M, cy=M)
    obstacles = (
        Obstacle(0.0, 0.0, M / 2, motion="line", vx=M, vy=-M),
        Obstacle(M, -M, m),
        Obstacle.on_path(Lissajous(w0=M, ax=M, ay=M, ratio=M, cx=-M, cy=-M), M / 4),
    )
    return Scenario(
        name="edge", leaders=(big, small), starts=((M, M, H), (-M, -M, 0.0)),
        obstacles=obstacles,
        robot=RobotSpec(wheel_base=(m, M)[variant], radius=m, max_wheel_speed=M,
                        max_angular_rate=M),
        dt=(M, m)[variant], max_steps=6, safety_distance=M, obstacle_margin=M, lookahead_dt=M,
        weights=RewardWeights(tracking=M, effort=M, proximity=M, collision=M),
        disturbances=Disturbances(
            obs_noise=M, obs_heading_noise=M, others_noise=M, others_heading_noise=M,
            actuation_noise=M, wheel_base_factor=(m, M)[variant],
            wheel_accel_limit=(0.0, m)[variant], delay_steps=2, drop_prob=0.5,
        ),
    )


@pytest.mark.parametrize("variant", [0, 1])
def test_numbers_at_their_limits_stay_finite(variant):
    sc = _edge(variant)
    M = MAX_MAGNITUDE
    opts = {"start_noise": M, "heading_noise": M, "phase_noise": M}
    env = robotenv.parallel_env(scenario=sc, collision_mode="continue")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning either
        obs, infos = env.reset(seed=0, options=opts)
        for _ in range(5):
            assert all(np.all(np.isfinite(o)) for o in obs.values())
            for a in env.agents:
                for key in ("tracking_error", "obstacle_clearance", "robot_distance"):
                    assert np.isfinite(infos[a][key]), key
            obs, rew, _, _, infos = env.step({a: np.array([M, -M]) for a in env.agents})
            assert all(np.isfinite(r) for r in rew.values())
        assert np.all(np.isfinite(env.state()))
        venv = robotenv.vector_env(3, scenario=sc, collision_mode="continue")
        o, _ = venv.reset(seed=0, options=opts)
        for _ in range(5):
            o, r, _, _, _ = venv.step(np.full((3, 2, 2), M))
            assert np.all(np.isfinite(o)) and np.all(np.isfinite(r))


def test_too_many_worlds_is_a_named_error():
    """10**9 worlds used to fail inside gymnasium's Box with numpy's MemoryError."""
    from robotenv.vector import MAX_WORLD_BYTES, world_bytes

    top = MAX_WORLD_BYTES // world_bytes(2, robotenv.parallel_env("paper-fast").layout.size)
    with pytest.raises(ValueError, match=rf"num_envs must be an int in \[1, {top}\] for this "
                       r"scenario: 1000000000 worlds would take about .* GiB \(limit 16 GiB\)"):
        robotenv.vector_env(10**9, scenario="paper-fast")


def test_many_overlapping_obstacles_give_one_warning():
    """2000 random obstacles (20 overlapping pairs) used to warn 20 times per validation (every
    ``replace`` again) after a pure-Python pair loop; touching ones warned by rounding."""
    rng = np.random.default_rng(1)
    obs = tuple(Obstacle(float(x), float(y), 0.05) for x, y in rng.uniform(-30, 30, (2000, 2)))
    sc = get_scenario("single")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc.replace(obstacles=obs)
    assert [str(w.message) for w in caught] == [
        "Scenario 'single': obstacles[28] and obstacles[423] overlap at t = 0 (centre distance "
        "0.056 m < sum of radii 0.100 m); and 19 more pair(s)"]
    wall = tuple(Obstacle(0.0, 0.5 + 0.2 * k, 0.1) for k in range(6))  # touching, 0.2 apart
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sc.replace(obstacles=wall)
