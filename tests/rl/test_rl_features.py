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
