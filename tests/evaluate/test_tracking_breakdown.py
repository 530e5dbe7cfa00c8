"""scripts/tracking_breakdown.py: lag and lateral offset told apart, near samples flagged."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import tracking_breakdown as tb  # noqa: E402


def _straight(lag: float, offset: float, obstacle_y: float = 50.0):
    """One robot `lag` behind and `offset` to the left of a leader moving along +x at 1 m/s."""
    times = np.arange(101) * 0.1
    ref = np.stack([times, np.zeros_like(times)], axis=-1)[:, None, :]
    poses = np.concatenate([ref - [lag, -offset], np.zeros((101, 1, 1))], axis=-1)
    wheels = np.full((100, 1, 2), 1.0)
    wheels[::2, 0, 0] = 1.2  # omega alternates 0.4 / 0 rad/s with b = 0.5
    centres = np.broadcast_to([[5.0 - lag, obstacle_y]], (101, 1, 2))
    return tb.breakdown(
        times, poses, ref, wheels, centres, np.array([0.1]), robot_radius=0.1, wheel_base=0.5
    )


def test_lag_and_offset_are_separated():
    s = tb.summarize([_straight(lag=0.2, offset=0.1)])
    assert s["along_mean"] == pytest.approx(0.2) and s["along_rms"] == pytest.approx(0.2)
    assert s["cross_rms"] == pytest.approx(0.1)
    assert s["rmse"] == pytest.approx(np.hypot(0.2, 0.1))
    assert s["near_share"] == 0.0 and np.isnan(s["rmse_near"])
    assert s["jitter"] == pytest.approx(0.4)


def test_samples_near_an_obstacle_are_flagged():
    # the obstacle 0.3 m beside the path at x = 5 - lag: gap 0.3 - 0.1 - 0.1 = 0.1 m < 0.25 m
    part = _straight(lag=0.0, offset=0.0, obstacle_y=0.3)
    assert 0 < part["near"].mean() < 1
    x = np.arange(101)[np.arange(101) * 0.1 >= 1.0 - 1e-9] * 0.1
    expected = np.hypot(x - 5.0, 0.3) - 0.2 < 0.25
    assert np.array_equal(part["near"], expected)
