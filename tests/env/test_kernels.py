"""The compiled step kernel agrees with the numpy reference modules (one physics)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import robotenv
from robotenv import dynamics as D
from robotenv._kernels import integrate_one, saturate_one
from robotenv.geometry import obstacle_clearance, pairwise_distances
from robotenv.leaders import reference


@settings(max_examples=300, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-4, 4), st.floats(0.05, 0.5))
def test_scalar_kernels_equal_numpy_dynamics(vr, vl, th, b):
    ref = D.saturate(np.array([vr, vl]), b, 0.7, 5.0)
    cr, cl, wex, oex = saturate_one(vr, vl, b, 0.7, 5.0)
    np.testing.assert_allclose([cr, cl], ref.wheels, atol=1e-12)
    assert abs(wex - ref.wheel_excess) < 1e-12 and abs(oex - ref.omega_excess) < 1e-9
    v, om = D.wheels_to_body(ref.wheels, b)
    np.testing.assert_allclose(
        integrate_one(0.3, -0.1, th, float(v), float(om), 0.1),
        D.integrate(np.array([0.3, -0.1, th]), v, om, 0.1),
        atol=1e-12,
    )


def test_env_observations_match_numpy_reference():
    env = robotenv.parallel_env(scenario="ring-3", collision_mode="continue")
    sc = env.scenario
    obs, infos = env.reset(seed=0, options={"phase_noise": 0.4})
    rng = np.random.default_rng(1)
    pose = np.array([infos[a]["pose"] for a in env.agents])
    phases = np.array([infos[a]["leader_phase"] for a in env.agents])
    leaders = [
        lead.__class__(**{**lead.__dict__, "phase": p})
        for lead, p in zip(sc.leaders, phases, strict=True)
    ]
    for k in range(1, 40):
        req = rng.uniform(-1.0, 1.0, (3, 2))
        obs, rew, _, _, infos = env.step(dict(zip(env.agents, req, strict=True)))
        sat = D.saturate(req, sc.robot.wheel_base, 0.7, 5.0)
        pose = D.step(pose, sat.wheels, sc.robot.wheel_base, sc.dt)
        t = k * sc.dt
        pos, vel, _ = reference(leaders, t)
        v, om = D.wheels_to_body(sat.wheels, sc.robot.wheel_base)
        dist = pairwise_distances(pose[:, :2])
        for i, a in enumerate(env.agents):
            f = env.decode_observation(obs[a])
            np.testing.assert_allclose(infos[a]["pose"], pose[i], atol=1e-12)
            np.testing.assert_allclose(
                f["pose"], [*pose[i, :2], np.cos(pose[i, 2]), np.sin(pose[i, 2])], atol=1e-6
            )
            np.testing.assert_allclose(f["velocity"], [v[i], om[i]], atol=1e-6)
            np.testing.assert_allclose(f["time"], [t], atol=1e-6)
            np.testing.assert_allclose(f["leader_rel"], pos[i] - pose[i, :2], atol=1e-6)
            np.testing.assert_allclose(f["leader_vel"], vel[i], atol=1e-6)
            la, _, _ = reference(leaders, t + sc.lookahead_dt * np.arange(1, 4)[:, None])
            np.testing.assert_allclose(f["lookahead"], la[:, i] - pose[i, :2], atol=1e-6)
            others = [j for j in range(3) if j != i]
            exp = np.column_stack(
                [
                    pose[others, :2] - pose[i, :2],
                    np.cos(pose[others, 2]),
                    np.sin(pose[others, 2]),
                    v[others] * np.cos(pose[others, 2]),
                    v[others] * np.sin(pose[others, 2]),
                ]
            )
            np.testing.assert_allclose(f["others"], exp, atol=1e-6)
            assert infos[a]["robot_distance"] == np.min(dist[i])
            err2 = np.sum((pos[i] - pose[i, :2]) ** 2)
            assert np.isclose(infos[a]["tracking_error"], np.sqrt(err2), atol=1e-12)
            terms = infos[a]["reward_terms"]
            prox = max(sc.safety_distance - np.min(dist[i]), 0) ** 2
            np.testing.assert_allclose(
                [terms["tracking"], terms["effort"], terms["proximity"]],
                [err2, 0.01 * np.sum(sat.wheels[i] ** 2), prox],
                atol=1e-12,
            )


def test_obstacle_slots_nearest_first():
    env = robotenv.parallel_env(scenario="paper")
    sc = env.scenario
    obs, infos = env.reset(seed=0)
    centres = np.array([[o.x, o.y] for o in sc.obstacles])
    radii = np.array([o.radius for o in sc.obstacles])
    for a in env.agents:
        f = env.decode_observation(obs[a])["obstacles"]
        xy = infos[a]["pose"][:2]
        clr = obstacle_clearance(xy[None], centres, radii, sc.robot.radius)[0]
        order = np.argsort(clr)
        np.testing.assert_allclose(f[:, :2], centres[order] - xy, atol=1e-6)
        np.testing.assert_array_equal(f[:, 2:4], 0.0)  # static: zero velocity
        np.testing.assert_allclose(f[:, 4:], np.column_stack([radii[order], [1, 1]]))
        assert np.isclose(infos[a]["obstacle_clearance"], clr.min(), atol=1e-12)


def test_obstacle_padding():
    sc = robotenv.get_scenario("paper").replace(n_obstacle_obs=4)
    env = robotenv.parallel_env(scenario=sc)
    obs, _ = env.reset(seed=0)
    f = env.decode_observation(obs["robot_0"])["obstacles"]
    assert f.shape == (4, 6)
    np.testing.assert_array_equal(f[2:], 0.0)
    assert np.all(f[:2, 5] == 1.0)
