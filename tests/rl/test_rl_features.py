"""Body-frame features: the rotation, the wrapper's spaces, PettingZoo's API test."""

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from agents.rl.features import BodyFrameWrapper, add_body_frame, feature_size
from robotenv import ObservationLayout, get_scenario, parallel_env


def test_leader_ahead_is_positive_x_in_the_body_frame():
    sc = get_scenario("paper-fast")
    layout = ObservationLayout(sc)
    fields = {name: np.zeros(shape) for name, shape in layout.shapes.items()}
    theta = math.pi / 2  # facing +y
    fields["pose"] = np.array([0.0, 0.0, math.cos(theta), math.sin(theta)])
    fields["leader_rel"] = np.array([0.0, 1.0])  # straight ahead
    fields["leader_vel"] = np.array([-1.0, 0.0])  # moving to the robot's left
    obs = layout.encode(fields)
    feats = add_body_frame(obs, layout)
    assert feats.shape == (feature_size(layout, "body"),) and feats.dtype == np.float32
    np.testing.assert_array_equal(feats[: layout.size], obs)
    np.testing.assert_allclose(feats[layout.size : layout.size + 2], [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(feats[layout.size + 2 : layout.size + 4], [0.0, 1.0], atol=1e-6)


def test_batched_equals_one_by_one():
    env = parallel_env(scenario="paper-fast")
    obs, _ = env.reset(seed=0, options={"start_noise": 0.1, "heading_noise": 1.0})
    layout = ObservationLayout(env.scenario)
    stacked = np.stack(list(obs.values()))
    batched = add_body_frame(stacked, layout)
    for i, o in enumerate(obs.values()):
        np.testing.assert_array_equal(batched[i], add_body_frame(o, layout))


@pytest.mark.parametrize("scenario", ["paper-fast", "single"])
def test_wrapper_passes_parallel_api_test(scenario):
    parallel_api_test(BodyFrameWrapper(parallel_env(scenario=scenario)), num_cycles=50)


def test_feature_size_rejects_unknown_kind():
    with pytest.raises(ValueError, match="observation must be one of"):
        feature_size(ObservationLayout(get_scenario("single")), "image")


def _reference_body_frame(obs, layout):
    """The rotation as first written (decode, concatenate, stack): the cached columns' check."""
    obs = np.asarray(obs, dtype=np.float32)
    f = layout.decode(obs)
    c, s = f["pose"][..., 2, None], f["pose"][..., 3, None]
    others = f["others"]
    vecs = np.concatenate(
        [
            f["leader_rel"][..., None, :], f["leader_vel"][..., None, :], f["lookahead"],
            others[..., 0:2], others[..., 4:6],
            f["obstacles"][..., 0:2], f["obstacles"][..., 2:4],
        ],
        axis=-2,
    )
    x, y = vecs[..., 0], vecs[..., 1]
    body = np.stack([c * x + s * y, -s * x + c * y], axis=-1).reshape(*obs.shape[:-1], -1)
    return np.concatenate([obs, body.astype(np.float32)], axis=-1)


@pytest.mark.parametrize(
    "scenario, n_robot_obs",
    [("paper-fast", None), ("single", None), ("suite:v1/train/2", None),
     ("suite:v1/train/2", 4), ("suite:v1/train/5", 2)],
)
@pytest.mark.parametrize("lead", [(), (1,), (7,), (3, 5)])
def test_body_frame_is_the_reference_rotation_bit_for_bit(scenario, n_robot_obs, lead):
    sc = get_scenario(scenario)
    if n_robot_obs is not None:
        sc = sc.replace(n_robot_obs=n_robot_obs)
    layout = ObservationLayout(sc)
    rng = np.random.default_rng(len(lead) + layout.size)
    obs = rng.normal(size=(*lead, layout.size)).astype(np.float32)
    angle = rng.uniform(-np.pi, np.pi, size=lead)
    pose = layout.slices["pose"]
    obs[..., pose.start + 2] = np.cos(angle)
    obs[..., pose.start + 3] = np.sin(angle)
    got = add_body_frame(obs, layout)
    want = _reference_body_frame(obs, layout)
    assert got.shape == want.shape == (*lead, feature_size(layout, "body"))
    assert got.dtype == np.float32
    assert got.tobytes() == want.tobytes()
    # float64 input is converted first, as before
    assert add_body_frame(obs.astype(np.float64), layout).tobytes() == want.tobytes()
    with pytest.raises(ValueError, match="this layout expects"):
        add_body_frame(obs[..., :-1], layout)
