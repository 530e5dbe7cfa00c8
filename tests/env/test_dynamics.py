"""Dynamics against analytic cases, saturation properties, leaders."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from robotenv import dynamics as D
from robotenv.leaders import reference
from robotenv.scenario import Lissajous, get_scenario

B = 0.15


def test_straight_line():
    s = D.step(np.array([1.0, 2.0, math.pi / 6]), np.array([0.5, 0.5]), B, 2.0)
    np.testing.assert_allclose(
        s, [1 + math.cos(math.pi / 6), 2 + math.sin(math.pi / 6), math.pi / 6], atol=1e-15
    )


def test_pure_rotation():
    s = D.step(np.array([0.3, -0.2, 0.1]), np.array([0.3, -0.3]), B, 0.5)
    np.testing.assert_allclose(s, [0.3, -0.2, 0.1 + 0.6 / B * 0.5], atol=1e-15)


@pytest.mark.parametrize("v,omega", [(0.4, 2.0), (0.2, -1.0), (-0.3, 3.0)])
def test_circle_of_known_radius(v, omega):
    # the robot stays on the circle of radius v / omega around its initial centre of turn
    x0 = np.array([0.0, 0.0, 0.0])
    centre = np.array([0.0, v / omega])
    wheels = D.body_to_wheels(np.array(v), np.array(omega), B)
    s = x0
    for _ in range(37):
        s = D.step(s, wheels, B, 0.1)
        assert np.linalg.norm(s[:2] - centre) == pytest.approx(abs(v / omega), abs=1e-12)
    assert s[2] == pytest.approx(omega * 3.7, abs=1e-12)
    # after a full turn it is back at the start
    t_full = 2 * math.pi / abs(omega)
    back = D.step(x0, wheels, B, t_full)
    np.testing.assert_allclose(back[:2], x0[:2], atol=1e-12)


def test_straight_limit_is_continuous():
    s0 = D.step(np.zeros(3), np.array([0.5, 0.5]), B, 0.1)
    s1 = D.step(np.zeros(3), np.array([0.5 + 1e-12, 0.5 - 1e-12]), B, 0.1)
    assert np.all(np.isfinite(s1))
    np.testing.assert_allclose(s0, s1, atol=1e-11)


def test_batched_over_leading_axes_and_rollout():
    rng = np.random.default_rng(0)
    states = rng.normal(size=(4, 5, 3))
    wheels = rng.uniform(-0.7, 0.7, size=(4, 5, 8, 2))
    traj = D.rollout(states, wheels, B, 0.1)
    assert traj.shape == (4, 5, 8, 3)
    s = states
    for k in range(8):
        s = D.step(s, wheels[..., k, :], B, 0.1)
        np.testing.assert_allclose(traj[..., k, :], s, atol=1e-12)


wheels_strategy = arrays(np.float64, (7, 2), elements=st.floats(-5, 5, allow_nan=False))


@settings(max_examples=200, deadline=None)
@given(wheels_strategy, st.floats(0.05, 0.5), st.floats(0.1, 1.0), st.floats(0.5, 10.0))
def test_saturation_properties(w, b, vmax, omax):
    out = D.saturate(w, b, vmax, omax)
    v, om = D.wheels_to_body(out.wheels, b)
    assert np.all(np.abs(out.wheels) <= vmax + 1e-12)
    assert np.all(np.abs(om) <= omax + 1e-9)
    feasible = (np.abs(w) <= vmax).all(axis=1) & (np.abs((w[:, 0] - w[:, 1]) / b) <= omax)
    np.testing.assert_array_equal(out.wheels[feasible], w[feasible])
    assert np.all(out.wheel_excess[feasible] == 0) and np.all(out.omega_excess[feasible] == 0)
    # idempotent
    again = D.saturate(out.wheels, b, vmax, omax)
    np.testing.assert_allclose(again.wheels, out.wheels, atol=1e-12)
    # forward speed after wheel clipping is kept
    vc, _ = D.wheels_to_body(np.clip(w, -vmax, vmax), b)
    np.testing.assert_allclose(v, vc, atol=1e-12)


def test_paper_leaders_meet_at_origin():
    sc = get_scenario("paper")
    w0 = sc.leaders[0].w0
    pos, vel, _ = reference(sc.leaders, math.pi / (2 * w0))
    np.testing.assert_allclose(pos, np.zeros((2, 2)), atol=1e-12)
    # head-on: opposite velocities
    np.testing.assert_allclose(vel[0], -vel[1], atol=1e-15)
    # the second leader is the point reflection of the first at every time
    t = np.linspace(0, 400, 50)
    p, _, _ = reference(sc.leaders, t[:, None])
    np.testing.assert_allclose(p[:, 1], -p[:, 0], atol=1e-12)


def test_leader_velocity_is_derivative():
    lead = [Lissajous(w0=0.2, phase=0.3, ax=1.2, ay=0.7, cx=0.1)]
    t = np.linspace(0, 30, 101)
    h = 1e-6
    p1, _, _ = reference(lead, t[:, None] + h)
    p0, _, _ = reference(lead, t[:, None] - h)
    _, v, heading = reference(lead, t[:, None])
    np.testing.assert_allclose((p1 - p0) / (2 * h), v, atol=1e-7)
    np.testing.assert_allclose(np.arctan2(v[..., 1], v[..., 0]), heading)
