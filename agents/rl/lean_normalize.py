"""SB3's ``VecNormalize`` with a leaner step: the same NumPy operations without their wrappers.

:class:`LeanVecNormalize` gives bit for bit the observations, rewards, infos and running
statistics of ``stable_baselines3.common.vec_env.VecNormalize`` (``tests/rl/test_lean_ppo.py``
checks it in training, ``tests/rl/test_lean_normalize.py`` the pieces). Per step SB3 calls
``np.mean`` and ``np.var`` twice (observations and returns), whose Python layers
(``fromnumeric`` / ``_methods``: argument handling, counting, dtype checks) cost several times
the reductions on a few rows, deep-copies the observations it then replaces, and clips through
``np.clip``'s dispatch. Here the reductions are the ufunc calls ``_methods._mean`` and
``_methods._var`` make, in their order and with their operand types (the count as an
``np.intp``, the same ``out`` and ``casting``; the mean is reduced once for both), the copy is
skipped, and the clips of observations and rewards are ``minimum(maximum(x, lo), hi)``
(``np.clip``'s loop, NaN included).

Anything else (dict observations, statistics that are not plain ``RunningMeanStd``, integer
or half-precision arrays) runs SB3's code. :class:`FastVecNormalize` (for
``TrainConfig.numpy_rollouts``) goes further: the training step as one compiled call, the
same float64 statistics up to rounding, not bit for bit. Saved statistics pickle as a plain
``VecNormalize``: ``VecNormalize.load`` reads them without this module.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from agents.rl._deps import require

__all__ = ["FastVecNormalize", "LeanVecNormalize"]

_vec_env = require("stable_baselines3.common.vec_env")
_rms = require("stable_baselines3.common.running_mean_std")

VecNormalize = _vec_env.VecNormalize
RunningMeanStd = _rms.RunningMeanStd

_add_reduce = np.add.reduce


def _plain_float(arr: Any) -> bool:
    """Whether ``arr`` is an ndarray the lean reductions cover: float32/64, at least one row."""
    return (
        type(arr) is np.ndarray
        and arr.ndim >= 1
        and arr.shape[0] > 0
        and (arr.dtype == np.float32 or arr.dtype == np.float64)
    )


def _update(rms: Any, arr: np.ndarray) -> None:
    """``RunningMeanStd.update(arr)`` with the lean reductions (``update_from_moments`` as is).

    The mean is reduced once and serves as both ``np.mean``'s result and ``_var``'s ``arrmean``
    (the same reduction with ``keepdims``); ``_var``'s ``max(count - ddof, 0)`` is the count
    itself, since ``_plain_float`` guarantees a row.
    """
    rcount = np.intp(arr.shape[0])
    arrmean = _add_reduce(arr, 0, keepdims=True)
    arrmean = np.true_divide(arrmean, rcount, out=arrmean, casting="unsafe")
    x = np.subtract(arr, arrmean)
    x = np.square(x, out=x)
    ret = _add_reduce(x, 0)
    if isinstance(ret, np.ndarray):
        var = np.true_divide(ret, rcount, out=ret, casting="unsafe")
    else:
        var = ret.dtype.type(ret / rcount)
    # np.mean's result: an array for 2-D input, a NumPy scalar of the dtype for 1-D
    rms.update_from_moments(arrmean[0], var, arr.shape[0])


class LeanVecNormalize(VecNormalize):
    """``VecNormalize`` whose step does SB3's arithmetic with less Python (see the module).

    Same constructor and attributes as SB3's; it pickles (``save``) as a plain ``VecNormalize``.
    """

    def __reduce_ex__(self, protocol: Any) -> Any:
        # rebuilt as SB3's class from SB3's state: files read without agents.rl
        return (object.__new__, (VecNormalize,), self.__getstate__())

    def _lean_obs(self, obs: Any) -> bool:
        return type(self.obs_rms) is RunningMeanStd and _plain_float(obs)

    def step_wait(self) -> Any:
        """``VecNormalize.step_wait``: the same statistics updates and normalized outputs."""
        obs, rewards, dones, infos = self.venv.step_wait()
        return self._lean_step(obs, rewards, dones, infos)

    def _lean_step(self, obs: Any, rewards: Any, dones: Any, infos: Any) -> Any:
        """What ``step_wait`` does with the wrapped env's step."""
        if not (
            self._lean_obs(obs)
            and type(self.ret_rms) is RunningMeanStd
            and _plain_float(np.asarray(rewards))
            and type(self).normalize_obs is LeanVecNormalize.normalize_obs
            and type(self).normalize_reward is LeanVecNormalize.normalize_reward
            and type(self)._update_reward is VecNormalize._update_reward
        ):
            return self._sb3_step_wait(obs, rewards, dones, infos)
        self.old_obs = obs
        self.old_reward = rewards
        if self.training and self.norm_obs:
            _update(self.obs_rms, obs)
        obs = self.normalize_obs(obs)
        if self.training:
            self.returns = self.returns * self.gamma + rewards
            returns = self.returns
            if _plain_float(returns):
                _update(self.ret_rms, returns)
            else:
                self.ret_rms.update(returns)
        rewards = self.normalize_reward(rewards)
        for idx in np.flatnonzero(dones).tolist():
            if "terminal_observation" in infos[idx]:
                infos[idx]["terminal_observation"] = self.normalize_obs(
                    infos[idx]["terminal_observation"]
                )
        self.returns[dones] = 0
        return obs, rewards, dones, infos

    def _sb3_step_wait(self, obs: Any, rewards: Any, dones: Any, infos: Any) -> Any:
        """SB3's ``step_wait`` after ``venv.step_wait`` (the same lines, for what is not lean)."""
        self.old_obs = obs
        self.old_reward = rewards
        if self.training and self.norm_obs:
            if isinstance(obs, dict) and isinstance(self.obs_rms, dict):
                for key in self.obs_rms.keys():
                    self.obs_rms[key].update(obs[key])
            else:
                self.obs_rms.update(obs)
        obs = self.normalize_obs(obs)
        if self.training:
            self._update_reward(rewards)
        rewards = self.normalize_reward(rewards)
        for idx, done in enumerate(dones):
            if not done:
                continue
            if "terminal_observation" in infos[idx]:
                infos[idx]["terminal_observation"] = self.normalize_obs(
                    infos[idx]["terminal_observation"]
                )
        self.returns[dones] = 0
        return obs, rewards, dones, infos

    def normalize_obs(self, obs: Any) -> Any:
        """``VecNormalize.normalize_obs`` (a new array; the input is left alone)."""
        if not (self.norm_obs and self._lean_obs(obs)):
            return super().normalize_obs(obs)
        rms = self.obs_rms
        x = np.subtract(obs, rms.mean)
        x = np.true_divide(x, np.sqrt(rms.var + self.epsilon), out=x)
        x = np.maximum(x, -self.clip_obs, out=x)
        x = np.minimum(x, self.clip_obs, out=x)
        return x.astype(np.float32)

    def normalize_reward(self, reward: Any) -> Any:
        """``VecNormalize.normalize_reward``, the clip as ``minimum(maximum())``; float32 out."""
        if not (self.norm_reward and _plain_float(reward) and type(self.ret_rms) is RunningMeanStd):
            return super().normalize_reward(reward)
        x = reward / np.sqrt(self.ret_rms.var + self.epsilon)
        x = np.maximum(x, -self.clip_reward, out=x)
        return np.minimum(x, self.clip_reward, out=x).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def _moments_step(
    obs: np.ndarray,
    rewards: np.ndarray,
    dones: np.ndarray,
    obs_mean: np.ndarray,
    obs_var: np.ndarray,
    ret: np.ndarray,
    returns: np.ndarray,
    gamma: float,
    epsilon: float,
    clip_obs: float,
    clip_reward: float,
    out_obs: np.ndarray,
    out_rewards: np.ndarray,
) -> None:
    """One training step of ``VecNormalize`` on (n, d) observations and (n,) rewards.

    ``obs_mean`` / ``obs_var`` (d,) and ``ret`` = (ret mean, ret var, ret count, obs count)
    are updated in place as ``RunningMeanStd.update`` updates them (the batch moments, then
    ``update_from_moments``), all in float64; ``returns`` too (discounted, zeroed where
    ``dones``). Writes the normalized, clipped observations and rewards (float32).
    """
    n, d = obs.shape
    count = ret[3]
    tot = count + n
    for j in range(d):
        s = 0.0
        for i in range(n):
            s += obs[i, j]
        bmean = s / n
        ss = 0.0
        for i in range(n):
            x = obs[i, j] - bmean
            ss += x * x
        bvar = ss / n
        delta = bmean - obs_mean[j]
        obs_mean[j] = obs_mean[j] + delta * n / tot
        m2 = obs_var[j] * count + bvar * n + delta * delta * count * n / tot
        obs_var[j] = m2 / tot
    ret[3] = tot
    for j in range(d):
        scale = math.sqrt(obs_var[j] + epsilon)
        for i in range(n):
            x = (obs[i, j] - obs_mean[j]) / scale
            out_obs[i, j] = min(max(x, -clip_obs), clip_obs)
    s = 0.0
    for i in range(n):
        returns[i] = returns[i] * gamma + rewards[i]
        s += returns[i]
    bmean = s / n
    ss = 0.0
    for i in range(n):
        x = returns[i] - bmean
        ss += x * x
    bvar = ss / n
    rcount = ret[2]
    rtot = rcount + n
    delta = bmean - ret[0]
    ret[0] = ret[0] + delta * n / rtot
    ret[1] = (ret[1] * rcount + bvar * n + delta * delta * rcount * n / rtot) / rtot
    ret[2] = rtot
    scale = math.sqrt(ret[1] + epsilon)
    for i in range(n):
        x = rewards[i] / scale
        out_rewards[i] = min(max(x, -clip_reward), clip_reward)
        if dones[i]:
            returns[i] = 0.0


class FastVecNormalize(LeanVecNormalize):
    """``VecNormalize`` whose training step is one compiled call (:func:`_moments_step`).

    The same statistics and outputs as SB3's wrapper computed in float64 in one pass: the
    batch moments are summed in another order than NumPy's (pairwise, in the input's
    float32), so the statistics agree to about 1e-7 relative, not bit for bit
    (``tests/rl/test_lean_normalize.py``). It covers training with both normalizations on,
    (n, d) float32 observations, float rewards and plain ``RunningMeanStd`` statistics;
    anything else is :class:`LeanVecNormalize`'s step. Used by ``TrainConfig.numpy_rollouts``;
    it pickles as a plain ``VecNormalize``.
    """

    def step_wait(self) -> Any:
        """``VecNormalize.step_wait`` with the training arithmetic compiled."""
        if not (
            self.training
            and self.norm_obs
            and self.norm_reward
            and type(self.obs_rms) is RunningMeanStd
            and type(self.ret_rms) is RunningMeanStd
            and type(self).normalize_obs is LeanVecNormalize.normalize_obs
            and type(self).normalize_reward is LeanVecNormalize.normalize_reward
            and type(self)._update_reward is VecNormalize._update_reward
        ):
            return super().step_wait()
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards_arr = np.asarray(rewards)
        if not (
            type(obs) is np.ndarray
            and obs.ndim == 2
            and obs.dtype == np.float32
            and obs.shape[0] > 0
            and rewards_arr.shape == (obs.shape[0],)
            and rewards_arr.dtype.kind == "f"
            and type(self.returns) is np.ndarray
            and self.returns.dtype == np.float64
            and self.returns.shape == rewards_arr.shape
        ):
            return self._lean_step(obs, rewards, dones, infos)
        self.old_obs = obs
        self.old_reward = rewards
        obs_rms, ret_rms = self.obs_rms, self.ret_rms
        mean = np.array(obs_rms.mean, dtype=np.float64)
        var = np.array(obs_rms.var, dtype=np.float64)
        state = np.array([ret_rms.mean, ret_rms.var, ret_rms.count, obs_rms.count], np.float64)
        out_obs = np.empty(obs.shape, np.float32)
        out_rewards = np.empty(rewards_arr.shape, np.float32)
        _moments_step(
            obs, rewards_arr, np.asarray(dones, dtype=np.bool_), mean, var, state, self.returns,
            float(self.gamma), float(self.epsilon), float(self.clip_obs),
            float(self.clip_reward), out_obs, out_rewards,
        )
        obs_rms.mean, obs_rms.var, obs_rms.count = mean, var, float(state[3])
        ret_rms.mean, ret_rms.var = np.float64(state[0]), np.float64(state[1])
        ret_rms.count = float(state[2])
        for idx in np.flatnonzero(dones).tolist():
            if "terminal_observation" in infos[idx]:
                infos[idx]["terminal_observation"] = self.normalize_obs(
                    infos[idx]["terminal_observation"]
                )
        return out_obs, out_rewards, dones, infos
