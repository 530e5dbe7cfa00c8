"""Shared pieces of the PPO update tests: the short training env and a logger that keeps rows."""

from stable_baselines3.common.logger import KVWriter

from agents.rl.rewards import ShapedReward
from agents.rl.vec_env import make_vec_env
from robotenv import get_scenario


class Rows(KVWriter):
    """Keeps the ``train/`` values of every logger dump."""

    def __init__(self):
        self.rows = []

    def write(self, key_values, key_excluded, step=0):
        row = {k: v for k, v in key_values.items() if k.startswith("train/")}
        if row:
            self.rows.append(row)


def training_venv(normalizer):
    """3 worlds of a 40-step ``paper-fast`` on the vector route, randomized starts, seed 0,
    wrapped in ``normalizer`` (a ``VecNormalize`` class) as ``train`` wraps it."""
    venv = make_vec_env(
        get_scenario("paper-fast").replace(max_steps=40),
        3,
        seed=0,
        route="vector",
        shaping=ShapedReward(),
        observation="body",
        reset_options={"start_noise": 0.1, "heading_noise": 0.3, "phase_noise": 0.3},
    )
    return normalizer(venv, norm_obs=True, norm_reward=True, gamma=0.99, clip_obs=10.0)
