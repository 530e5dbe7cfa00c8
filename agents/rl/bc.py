"""Warm start of PPO from an MPC agent: demonstrations, then behaviour cloning of actor and critic.

:func:`collect_demos` rolls an agent of :mod:`agents` (``"pso"`` by default) out in the training
envs themselves (:class:`~agents.rl.vector.VectorVecEnv`, one world, the training's reset
randomization, reward and collision mode) and records, per robot and step, the observation
exactly as PPO receives it before normalization, the wheel speeds the agent applied (clipped to
the action space, as SB3 clips its samples) and the training reward.

:func:`pretrain` then fits an SB3 ``ActorCriticPolicy`` to them:

* the ``VecNormalize`` statistics (observations, and the discounted returns that scale the
  rewards) are set from the demos, so the cloned policy sees the inputs PPO will give it;
* the actor's mean by mean squared error on the expert's action. The Gaussian's likelihood with
  SB3's state-independent ``log_std`` has the same optimum for the mean (the residual's
  variance is shared by all samples), but its gradient carries ``1 / sigma^2``, which grows as
  ``sigma`` shrinks; MSE keeps the step size independent of the exploration noise, and
  ``log_std`` is set afterwards: by default to the log of the held-out residual RMS per action
  dimension, which is the likelihood's optimum for a fixed mean, so PPO's first rollouts
  spread about as far around the cloned action as the clone is from the expert;
* the critic by regression on the demos' discounted returns under the (normalized) training
  reward with PPO's ``gamma``, bootstrapped with the critic's own value at a time-limit end
  (as PPO does), so that PPO's first advantages are not made with a random critic.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from agents.rl._deps import require
from agents.rl.rewards import ShapedReward
from robotenv.scenario import Scenario

__all__ = [
    "BCResult",
    "Demos",
    "collect_demos",
    "concat_demos",
    "demo_seed",
    "policy_actor",
    "pretrain",
    "world_infos",
]


class Demos(NamedTuple):
    """Demonstrations: one sample per robot and step, the samples of a robot-episode in order."""

    obs: np.ndarray
    """``(N, d)`` float32 policy inputs before normalization, as the training env gives them."""
    actions: np.ndarray
    """``(N, 2)`` float32 applied wheel speeds (v_r, v_l) [m/s], clipped to the action space."""
    rewards: np.ndarray
    """``(N,)`` float32 training reward of the step (before ``VecNormalize``)."""
    segment: np.ndarray
    """``(N,)`` int64 robot-episode of each sample (0, 1, ...; contiguous, in time order)."""
    final_obs: np.ndarray
    """``(S, d)`` float32 each robot-episode's terminal observation (for bootstrapping)."""
    truncated: np.ndarray
    """``(S,)`` bool: the robot-episode ended at the time limit (not by a contact)."""
    seeds: np.ndarray
    """``(E,)`` int64 env (and agent) seed of every episode, in order."""
    scenario_index: np.ndarray
    """``(E,)`` int64 index into the training scenarios of every episode."""
    clipped: int
    """Expert actions that clipping to the action space changed (0 for feasible MPC output)."""
    seconds: float
    """Wall time of the collection [s]."""

    @property
    def n_segments(self) -> int:
        """Robot-episodes."""
        return int(self.truncated.shape[0])


class BCResult(NamedTuple):
    """What :func:`pretrain` did (all errors on the samples it names)."""

    samples: int
    """Demo samples used for fitting."""
    held_out: int
    """Demo samples held out (whole robot-episodes) for the errors below."""
    action_mse_before: float
    """Held-out mean squared error of the policy's mean action before fitting [(m/s)^2]."""
    action_mse_after: float
    """The same after fitting."""
    value_mse_before: float
    """Held-out mean squared error of the critic on the normalized returns before fitting."""
    value_mse_after: float
    """The same after fitting (NaN when the critic was not fitted)."""
    log_std: tuple[float, ...]
    """The ``log_std`` the policy starts PPO with, per action dimension."""
    epochs: int
    """Passes over the fitting samples."""
    seconds: float
    """Wall time of the fit [s]."""


def demo_seed(seed: int, episode: int) -> int:
    """Env seed of demo episode ``episode`` of a training with ``seed``.

    Drawn from ``SeedSequence([seed, 0xBC, episode])``: a 31-bit number, so that the demo
    episodes are (with overwhelming probability) none of the small evaluation seeds.
    """
    state = np.random.SeedSequence([seed, 0xBC, episode]).generate_state(1)[0]
    return int(state >> 1)


def world_infos(infos: dict[str, Any], k: int, agents: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The parallel env's per-agent infos of world ``k`` from the vector env's batched infos.

    An array ``(E, n, ...)`` gives robot ``i`` its ``[k, i]``, an array ``(E,)`` every robot its
    ``[k]`` (as a Python float); sub-dicts are split alike. Enough for
    :func:`agents.base.read_world` (pose, time, leader phase, the observed values).
    """
    n = len(agents)

    def part(value: Any, i: int) -> Any:
        if isinstance(value, dict):
            return {key: part(v, i) for key, v in value.items() if not key.startswith("_")}
        arr = np.asarray(value)
        if arr.ndim >= 2 and arr.shape[1] == n:
            return arr[k, i]
        if arr.ndim == 1:
            return arr[k].item()
        return arr[k]

    skip = ("final_obs", "final_info")
    clean = {key: v for key, v in infos.items() if key not in skip and not key.startswith("_")}
    return {a: part(clean, i) for i, a in enumerate(agents)}


def collect_demos(
    scenarios: Sequence[Scenario],
    *,
    agent: str = "pso",
    episodes: int = 16,
    seed: int = 0,
    reset_options: dict[str, float] | None = None,
    shaping: ShapedReward | None = None,
    observation: str = "body",
    collision_mode: str = "terminate",
    deadline: float | None = None,
    agent_options: dict[str, Any] | None = None,
    actor: Callable[[np.ndarray], np.ndarray] | None = None,
    first_episode: int = 0,
) -> Demos:
    """Roll ``agent`` out for ``episodes`` episodes and record what the policy would see and do.

    Episode ``j`` (counted from ``first_episode``) runs scenario ``j % len(scenarios)`` with
    env and agent seed ``demo_seed(seed, j)`` in a one-world
    :class:`~agents.rl.vector.VectorVecEnv` built as the training builds its envs
    (``reset_options``, ``shaping``, ``observation``, ``collision_mode``). The agent acts from
    the env's own observations and infos, as in an evaluation. With ``actor`` (policy inputs
    ``(n, d)`` -> wheel speeds ``(n, 2)``) the env is stepped with the actor's actions instead
    and the agent only labels the states the actor visits (DAgger); rewards and episode ends
    are then the actor's. Collection stops early, after at least one episode, once
    ``time.perf_counter()`` passes ``deadline``.

    Raises:
        ValueError: for an unknown agent, no scenario, or ``episodes < 1``.
    """
    import agents as agents_pkg
    from agents.rl.vector import VectorVecEnv

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError("collect_demos needs at least one scenario")
    if agent not in agents_pkg.available(with_variants=True):
        raise ValueError(
            f"unknown demo agent {agent!r}; available: {', '.join(agents_pkg.available(True))}"
        )
    t0 = time.perf_counter()
    envs: dict[int, Any] = {}
    ctrls: dict[int, Any] = {}
    obs_l, act_l, rew_l, seg_l, fin_l, trunc_l = [], [], [], [], [], []
    seeds, which = [], []
    clipped = 0
    n_seg = 0
    for j in range(first_episode, first_episode + episodes):
        if j > first_episode and deadline is not None and time.perf_counter() >= deadline:
            break
        si = j % len(scenarios)
        if si not in envs:
            envs[si] = VectorVecEnv(
                scenarios[si],
                1,
                reset_options=reset_options,
                shaping=shaping,
                observation=observation,
                collision_mode=collision_mode,
            )
            ctrls[si] = agents_pkg.make(agent, scenarios[si], **dict(agent_options or {}))
        env, ctrl = envs[si], ctrls[si]
        n = env.num_envs
        size = env._layout.size
        low, high = env.action_space.low, env.action_space.high
        s = demo_seed(seed, j)
        env.seed(s)
        feats = env.reset()
        ctrl.reset(s)
        ep_obs, ep_act, ep_rew = [], [], []
        while True:
            raw = feats[:, :size]  # the body features start with the env's own observation
            acts = ctrl.act(
                {a: raw[i] for i, a in enumerate(ctrl.agents)},
                world_infos(env.last_infos, 0, ctrl.agents),
            )
            a = np.stack([np.asarray(acts[x], dtype=np.float32) for x in ctrl.agents])
            a_clip = np.clip(a, low, high)
            clipped += int(np.any(a_clip != a, axis=1).sum())
            ep_obs.append(feats)
            ep_act.append(a_clip)
            applied = a_clip if actor is None else np.clip(actor(feats), low, high)
            feats, rewards, dones, infos = env.step(applied)
            ep_rew.append(rewards)
            if dones.any():
                break
        for i in range(n):
            obs_l.append(np.stack([o[i] for o in ep_obs]))
            act_l.append(np.stack([x[i] for x in ep_act]))
            rew_l.append(np.array([r[i] for r in ep_rew], dtype=np.float32))
            seg_l.append(np.full(len(ep_obs), n_seg, dtype=np.int64))
            fin_l.append(np.asarray(infos[i]["terminal_observation"], dtype=np.float32))
            trunc_l.append(bool(infos[i]["TimeLimit.truncated"]))
            n_seg += 1
        seeds.append(s)
        which.append(si)
    for env in envs.values():
        env.close()
    return Demos(
        obs=np.concatenate(obs_l).astype(np.float32),
        actions=np.concatenate(act_l).astype(np.float32),
        rewards=np.concatenate(rew_l),
        segment=np.concatenate(seg_l),
        final_obs=np.stack(fin_l),
        truncated=np.array(trunc_l, dtype=bool),
        seeds=np.array(seeds, dtype=np.int64),
        scenario_index=np.array(which, dtype=np.int64),
        clipped=clipped,
        seconds=time.perf_counter() - t0,
    )


def concat_demos(parts: Sequence[Demos]) -> Demos:
    """Several demo sets as one (robot-episodes renumbered in order)."""
    parts = list(parts)
    if not parts:
        raise ValueError("concat_demos needs at least one demo set")
    offsets = np.cumsum([0] + [p.n_segments for p in parts[:-1]])
    return Demos(
        obs=np.concatenate([p.obs for p in parts]),
        actions=np.concatenate([p.actions for p in parts]),
        rewards=np.concatenate([p.rewards for p in parts]),
        segment=np.concatenate([p.segment + o for p, o in zip(parts, offsets, strict=True)]),
        final_obs=np.concatenate([p.final_obs for p in parts]),
        truncated=np.concatenate([p.truncated for p in parts]),
        seeds=np.concatenate([p.seeds for p in parts]),
        scenario_index=np.concatenate([p.scenario_index for p in parts]),
        clipped=sum(p.clipped for p in parts),
        seconds=sum(p.seconds for p in parts),
    )


def _discounted(rewards: np.ndarray, segment: np.ndarray, gamma: float) -> tuple[np.ndarray, ...]:
    """Per sample: return to the segment's end, ``gamma ** steps_left``, running return.

    The running return (from the segment's start) is what ``VecNormalize`` scales rewards by.
    """
    n = rewards.shape[0]
    to_go = np.empty(n)
    disc = np.empty(n)
    running = np.empty(n)
    acc, g = 0.0, 1.0
    for t in range(n - 1, -1, -1):
        if t == n - 1 or segment[t + 1] != segment[t]:
            acc, g = 0.0, 1.0
        acc = rewards[t] + gamma * acc
        g *= gamma
        to_go[t] = acc
        disc[t] = g
    acc = 0.0
    for t in range(n):
        if t == 0 or segment[t - 1] != segment[t]:
            acc = 0.0
        acc = acc * gamma + rewards[t]
        running[t] = acc
    return to_go, disc, running


def _set_rms(rms: Any, x: np.ndarray) -> None:
    x = np.asarray(x, dtype=np.float64)
    rms.mean = x.mean(axis=0)
    rms.var = x.var(axis=0)
    rms.count = float(x.shape[0])


def pretrain(
    model: Any,
    demos: Demos,
    *,
    epochs: int = 50,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    val_fraction: float = 0.1,
    log_std: float | None = None,
    critic: bool = True,
    seed: int = 0,
) -> BCResult:
    """Fit ``model``'s policy (an SB3 PPO) and its ``VecNormalize`` statistics to ``demos``.

    See the module docstring for what is fitted and why. Whole robot-episodes, a fraction
    ``val_fraction`` of them chosen by ``seed`` (at least one when there are two or more), are
    held out for the errors in the result; minibatches are shuffled by ``seed`` too, so a seed
    gives the same parameters. ``log_std=None`` sets the policy's ``log_std`` to the log of the
    held-out residual RMS (on the fitting samples with nothing held out); a number sets it.

    Raises:
        ValueError: for an argument out of range or demos that do not fit the policy.
    """
    torch = require("torch")
    for name, v, lo in (("epochs", epochs, 1), ("batch_size", batch_size, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
    if not (isinstance(learning_rate, (int, float)) and math.isfinite(learning_rate)
            and learning_rate > 0):
        raise ValueError(f"learning_rate must be a number > 0, got {learning_rate!r}")
    if not (isinstance(val_fraction, (int, float)) and 0 <= val_fraction < 1):
        raise ValueError(f"val_fraction must be a number in [0, 1), got {val_fraction!r}")
    if log_std is not None and not (isinstance(log_std, (int, float)) and math.isfinite(log_std)):
        raise ValueError(f"log_std must be a finite number or None, got {log_std!r}")
    policy = model.policy
    d = int(np.prod(policy.observation_space.shape))
    if demos.obs.ndim != 2 or demos.obs.shape[1] != d:
        raise ValueError(
            f"demos hold observations of shape {demos.obs.shape[1:]}, the policy takes ({d},)"
        )
    if demos.obs.shape[0] == 0:
        raise ValueError("demos hold no sample")
    t0 = time.perf_counter()
    gamma = float(model.gamma)
    to_go, disc, running = _discounted(
        demos.rewards.astype(np.float64), demos.segment, gamma
    )
    vn = model.get_vec_normalize_env()
    obs, final_obs = demos.obs, demos.final_obs
    scale = 1.0
    if vn is not None:
        if vn.norm_obs:
            _set_rms(vn.obs_rms, obs)
            obs = vn.normalize_obs(obs).astype(np.float32)
            final_obs = vn.normalize_obs(final_obs).astype(np.float32)
        if vn.norm_reward:
            _set_rms(vn.ret_rms, running)
            scale = 1.0 / math.sqrt(float(vn.ret_rms.var) + vn.epsilon)
    # the normalized rewards are r * scale, clipped as VecNormalize clips them
    if vn is not None and vn.norm_reward:
        r_n = np.clip(demos.rewards.astype(np.float64) * scale, -vn.clip_reward, vn.clip_reward)
        to_go, disc, _ = _discounted(r_n, demos.segment, gamma)
    boot = demos.truncated[demos.segment].astype(np.float64) * disc  # gamma^(T - t) at a time end

    rng = np.random.default_rng(seed)
    n_seg = demos.n_segments
    n_val = min(n_seg - 1, math.ceil(val_fraction * n_seg)) if n_seg >= 2 else 0
    val_seg = np.zeros(n_seg, dtype=bool)
    val_seg[rng.permutation(n_seg)[:n_val]] = True
    is_val = val_seg[demos.segment]
    fit_idx = np.flatnonzero(~is_val)
    val_idx = np.flatnonzero(is_val) if n_val else fit_idx

    obs_t = torch.as_tensor(obs, device=policy.device)
    fin_t = torch.as_tensor(final_obs, device=policy.device)
    act_t = torch.as_tensor(demos.actions, device=policy.device)
    seg_t = torch.as_tensor(demos.segment, device=policy.device)
    to_go_t = torch.as_tensor(to_go, dtype=torch.float32, device=policy.device)
    boot_t = torch.as_tensor(boot, dtype=torch.float32, device=policy.device)

    def mean_action(x: Any) -> Any:
        return policy.get_distribution(x).distribution.mean

    def targets() -> Any:
        with torch.no_grad():
            v_end = policy.predict_values(fin_t).flatten()
        return to_go_t + boot_t * v_end[seg_t]

    def errors(idx: np.ndarray) -> tuple[float, float, np.ndarray]:
        i = torch.as_tensor(idx, device=policy.device)
        with torch.no_grad():
            res = mean_action(obs_t[i]) - act_t[i]
            v = policy.predict_values(obs_t[i]).flatten()
            v_mse = float(((v - targets()[i]) ** 2).mean())
        return float((res**2).mean()), v_mse, res.pow(2).mean(dim=0).sqrt().cpu().numpy()

    policy.set_training_mode(True)
    a_before, v_before, _ = errors(val_idx)
    params = [p for name, p in policy.named_parameters() if name != "log_std"]
    if not critic:
        ids = {id(p) for p in list(policy.mlp_extractor.value_net.parameters())
               + list(policy.value_net.parameters())}
        params = [p for p in params if id(p) not in ids]
    opt = torch.optim.Adam(params, lr=learning_rate)
    gen = torch.Generator().manual_seed(int(seed))
    fit_t = torch.as_tensor(fit_idx)
    for _ in range(epochs):
        target = targets() if critic else None
        order = fit_t[torch.randperm(len(fit_t), generator=gen)]
        for start in range(0, len(order), batch_size):
            b = order[start : start + batch_size].to(policy.device)
            loss = ((mean_action(obs_t[b]) - act_t[b]) ** 2).sum(dim=1).mean()
            if critic:
                v = policy.predict_values(obs_t[b]).flatten()
                loss = loss + ((v - target[b]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    policy.set_training_mode(False)
    a_after, v_after, res_rms = errors(val_idx)
    if log_std is None:
        new = np.log(np.maximum(res_rms, 1e-6))
    else:
        new = np.full(policy.log_std.shape, float(log_std))
    with torch.no_grad():
        policy.log_std.copy_(torch.as_tensor(new, dtype=policy.log_std.dtype))
    return BCResult(
        samples=int(fit_idx.size),
        held_out=int(is_val.sum()),
        action_mse_before=a_before,
        action_mse_after=a_after,
        value_mse_before=v_before,
        value_mse_after=v_after if critic else float("nan"),
        log_std=tuple(float(x) for x in policy.log_std.detach().cpu().numpy()),
        epochs=epochs,
        seconds=time.perf_counter() - t0,
    )


def policy_actor(model: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``model``'s deterministic action for raw policy inputs, normalized as it normalizes them."""
    vn = model.get_vec_normalize_env()

    def act(obs: np.ndarray) -> np.ndarray:
        x = vn.normalize_obs(obs).astype(np.float32) if vn is not None else obs
        return model.predict(x, deterministic=True)[0]

    return act
