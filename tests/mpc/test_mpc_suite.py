"""Closed loop on scenarios of the suite's ``train`` split (slow): no contact, no long standstill.

The disturbance level is the one the defaults were chosen at (reset noise: start 0.05 m,
heading 0.3 rad, phase 0.2 rad; own-position noise 0.01 m, wheel noise 0.02 m/s, the others'
information one step old). The scenarios: a moving obstacle crossing the paths (train/2), a
leader passing through an obstacle's zone where the robot used to wait 10 s and then reverse at
-0.7 m/s (train/26), four moving obstacles (train/25) and two slow leaders that stay 0.11-0.2 m
apart (closer than the safety distance) for the whole episode (train/7).
"""

import pytest

from harness.runner import run_episode
from robotenv import metrics

RESET = {"start_noise": 0.05, "heading_noise": 0.3, "phase_noise": 0.2, "obs_noise": 0.01,
         "actuation_noise": 0.02, "delay_steps": 1}
MAX_STANDSTILL = 3.0  # [s], the suite's success bar


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pso", "mopso", "ws"])
@pytest.mark.parametrize("k", [2, 7, 25, 26])
def test_train_scenarios_without_contact_or_long_standstill(name, k):
    ep = run_episode(name, f"suite:v1/train/{k}", 0, reset_options=RESET)
    assert metrics.collisions(ep)["total"] == 0
    assert metrics.longest_standstill(ep).max() <= MAX_STANDSTILL
    rmse = metrics.tracking_rmse(ep, after=metrics.resolve_settling_time(ep))
    print(f"{name} train/{k}: settled RMSE per robot {rmse.round(3)}")


# with the arc detour train/26 measured 0.212 m and train/15 0.413 m (a robot giving way to
# an oncoming one, pinned against an obstacle's zone); since a pinned head-on pair may swap
# ranks (MOPSONMPC head_on_swap_error) they hold again


@pytest.mark.slow
@pytest.mark.parametrize("k", [0, 21, 24, 26])
def test_mopso_2_s_horizon_does_not_wait_at_obstacles(k):
    """Where the 1 s horizon of ``mopso`` failed on ``train`` (seed 0): a robot waiting at an
    obstacle's edge while its leader went on (standstills as ``metrics.standstills`` counts
    them: train/0 3.1 s, train/21 3.4 s, train/24 5.5 s) or falling behind (train/26: worst
    settled RMSE 0.205 m). The default 2 s horizon measured 2.8 / 2.5 / 2.6 / 2.3 s and at
    most 0.11 m."""
    _mopso_holds(k)


@pytest.mark.slow
@pytest.mark.parametrize("k", [14, 15])
def test_mopso_inertia_tracks_with_many_robots(k):
    """Where ``mopso`` at Coello's inertia 0.4 tracked too loosely (seed 0, worst settled RMSE
    train/14 (5 robots) 0.224 m, train/15 (6 robots) 0.441 m): with the inertia that grows with
    the robots it measured 0.142 and 0.181 m."""
    _mopso_holds(k)


def _mopso_holds(k: int) -> None:
    """mopso on train/k: no contact, no standstill over the bar, every robot within 0.2 m."""
    ep = run_episode("mopso", f"suite:v1/train/{k}", 0, reset_options=RESET)
    assert metrics.collisions(ep)["total"] == 0
    assert metrics.longest_standstill(ep).max() <= MAX_STANDSTILL
    rmse = metrics.tracking_rmse(ep, after=metrics.resolve_settling_time(ep))
    print(f"mopso train/{k}: settled RMSE per robot {rmse.round(3)}")
    assert rmse.max() <= 0.2
