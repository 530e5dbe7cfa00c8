"""SB3's PPO with a leaner update and rollout: SB3's numbers with less Python per step.

:class:`LeanPPO` overrides :meth:`~LeanPPO.train` and :meth:`~LeanPPO.collect_rollouts`.

**Update.** From the same parameters, optimizer
state, rollout buffer and NumPy random state it gives bit for bit the parameters, optimizer
state and logger values of SB3's ``PPO.train`` (``tests/rl/test_lean_ppo.py`` checks it); what
it leaves out is bookkeeping:

* the rollout buffer is turned into torch tensors once per update and each minibatch is taken
  by an index tensor (SB3 indexes NumPy arrays and copies six new tensors per minibatch);
* the Gaussian's log-probability and entropy are the expressions of ``torch.distributions``'
  ``Normal`` written out, in the same order, without building distribution objects, and SB3's
  own MLPs run as the functional calls of their modules (as in the rollout below);
* the logged losses stay tensors until the end of the update (one conversion instead of four
  per minibatch); only the ``target_kl`` early stop reads a value per minibatch;
* the gradient clipping and the optimizer step are torch's own (``clip_grad_norm_``,
  ``optimizer.step()``), as in SB3.

Any case it does not cover (non-Box actions, a policy other than SB3's ``ActorCriticPolicy``
with a diagonal Gaussian or one overriding ``evaluate_actions``, gSDE, dict observations, hooks
on the policy's modules) runs SB3's own ``PPO.train`` unchanged.

**Rollout.** From the same policy, env and random states, :meth:`LeanPPO.collect_rollouts`
fills the rollout buffer, ``_last_obs``, ``_last_episode_starts``, ``ep_info_buffer`` and
``num_timesteps`` as SB3's ``OnPolicyAlgorithm.collect_rollouts`` does, calls the callbacks at
the same points, and draws the same actions from torch's generator (``Normal.rsample``: one
``normal_`` into a fresh tensor of the mean's shape, then ``mean + eps * std``). It leaves out:

* the ``nn.Module`` call machinery: the policy's ``Sequential`` MLPs of ``Linear`` / ``Tanh`` /
  ``ReLU`` and its heads run as the functional calls their ``forward`` makes (same kernels,
  same operands), from a flat list built once per rollout; any other module is called as it
  is;
* the distribution objects (the Gaussian's sample and log-probability are written out as in
  the lean update; its ``std``, ``2 * var`` and ``log(std)`` are computed again only when
  ``log_std`` changes, by the same operations; on CPU the sample's arithmetic, ``mean + eps *
  std`` and the log-density, runs in NumPy on views of the tensors, whose additions,
  products, quotients and negations round as torch's do) and the buffer's extra ``np.array``
  / ``clone`` copies before its stores.

Note that SB3 samples with ``Normal.rsample`` (``mean + normal_() * std``), not ``sample``
(``torch.normal(mean, std)``); both draw from torch's generator, in different ways, and the
lean rollout does what SB3 does.

Anything else (gSDE, a squashed or non-Box action space, non-``Box`` or dict observations, a
buffer other than ``RolloutBuffer``, a policy overriding ``forward``, ``predict_values`` or the
features extraction, hooks) and any rollout with ``torch.distributions``' argument checks on
run SB3's ``collect_rollouts``; ``LeanPPO(...,
lean_rollouts=False)`` always does. Saved models are plain SB3 PPO models: ``PPO.load`` reads
them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.rl._deps import require

__all__ = ["LeanPPO", "lean_rollouts_supported", "lean_update_supported"]

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
"""The constant of ``torch.distributions.Normal.log_prob``, computed the same way."""
_ENTROPY_CONST = 0.5 + 0.5 * math.log(2 * math.pi)
"""The constant of ``Normal.entropy`` (``0.5 + 0.5 * log(2 pi)``, in its order)."""

_sb3 = require("stable_baselines3")
_th = require("torch")
_F = require("torch.nn.functional")
_spaces = require("gymnasium.spaces")
_buffers = require("stable_baselines3.common.buffers")
_distributions = require("stable_baselines3.common.distributions")
_policies = require("stable_baselines3.common.policies")
_torch_layers = require("stable_baselines3.common.torch_layers")
_preprocessing = require("stable_baselines3.common.preprocessing")
_utils = require("stable_baselines3.common.utils")
_nn = _th.nn


def lean_update_supported(model: Any) -> bool:
    """Whether :meth:`LeanPPO.train` can run ``model``'s update (else it runs SB3's)."""
    policy = model.policy
    return (
        isinstance(model.action_space, _spaces.Box)
        and type(model.rollout_buffer) is _buffers.RolloutBuffer
        and isinstance(policy, _policies.ActorCriticPolicy)
        # a subclass that changes how actions are evaluated gets SB3's update, which calls it
        and type(policy).evaluate_actions is _policies.ActorCriticPolicy.evaluate_actions
        and type(policy)._get_action_dist_from_latent
        is _policies.ActorCriticPolicy._get_action_dist_from_latent
        and type(policy.action_dist) is _distributions.DiagGaussianDistribution
        and not model.use_sde
        and not _has_hooks(policy)
    )


def _has_hooks(module: Any) -> bool:
    """Whether any submodule of ``module`` has hooks.

    The lean path would still run them, but a hook that reads the distribution objects SB3
    builds would see none: such a policy gets SB3's update.
    """
    return any(
        m._forward_hooks or m._forward_pre_hooks or m._backward_hooks
        for m in module.modules()
    )


def lean_rollouts_supported(model: Any) -> bool:
    """Whether :meth:`LeanPPO.collect_rollouts` can run ``model``'s rollout (else SB3's runs)."""
    if not lean_update_supported(model):
        return False
    policy = model.policy
    acp = _policies.ActorCriticPolicy
    obs_space = model.observation_space
    return (
        not policy.squash_output
        and isinstance(obs_space, _spaces.Box)
        and len(obs_space.shape) == 1
        and obs_space.dtype == np.float32
        and type(policy).forward is acp.forward
        and type(policy).predict_values is acp.predict_values
        and _plain_mlp_policy(policy)
    )


def _plain_mlp_policy(policy: Any) -> bool:
    """Whether ``policy`` extracts features and runs its MLPs as SB3's own classes do."""
    return (
        type(policy).extract_features is _policies.ActorCriticPolicy.extract_features
        and type(policy.mlp_extractor) is _torch_layers.MlpExtractor
    )


def _run_layers(module: Any, x: Any) -> Any:
    """``module(x)`` for the policy's MLPs and heads, as the functional calls they make.

    A ``Sequential`` runs its children in order; ``Linear``, ``Tanh``, ``ReLU`` and
    ``Identity`` run what their ``forward`` runs (``F.linear``, ``torch.tanh``, ``F.relu``);
    any other module is called normally, so its own forward (and training mode) applies.
    """
    kind = type(module)
    if kind is _nn.Linear:
        return _F.linear(x, module.weight, module.bias)
    if kind is _nn.Sequential:
        for child in module._modules.values():
            x = _run_layers(child, x)
        return x
    if kind is _nn.Tanh:
        return _th.tanh(x)
    if kind is _nn.ReLU:
        return _F.relu(x, inplace=module.inplace)
    if kind is _nn.Identity:
        return x
    return module(x)


def _features(policy: Any, obs: Any, extractor: Any) -> Any:
    """``BaseModel.extract_features(obs, extractor)``, without the module call for a flat Box.

    ``preprocess_obs`` of a float32 ``Box`` is ``obs.float()`` (the tensor itself) and
    ``FlattenExtractor`` flattens from dimension 1 (a view of an ``(n, d)`` tensor).
    """
    space = policy.observation_space
    if (
        type(extractor) is _torch_layers.FlattenExtractor
        and type(space) is _spaces.Box
        and len(space.shape) == 1
        and space.dtype == np.float32
    ):
        return obs.float().flatten(1)
    pre = _preprocessing.preprocess_obs(
        obs, policy.observation_space, normalize_images=policy.normalize_images
    )
    return extractor(pre)


def _latents(policy: Any, obs: Any) -> tuple[Any, Any]:
    """The actor's and the critic's latent features, ``ActorCriticPolicy``'s modules as calls."""
    if policy.share_features_extractor:
        pi_features = vf_features = _features(policy, obs, policy.features_extractor)
    else:
        pi_features = _features(policy, obs, policy.pi_features_extractor)
        vf_features = _features(policy, obs, policy.vf_features_extractor)
    mlp = policy.mlp_extractor
    return _run_layers(mlp.policy_net, pi_features), _run_layers(mlp.value_net, vf_features)


class _Scale:
    """The Gaussian's ``scale``, ``2 * scale**2`` and ``log(scale)`` for a batch shape.

    ``DiagGaussianDistribution`` builds them from ``log_std`` at every policy call; they
    change only when ``log_std`` does (an optimizer step, or anything else writing it, bumps
    its version counter), so they are computed again only then, by the same operations.
    """

    def __init__(self) -> None:
        self.key: tuple[Any, ...] | None = None
        self.terms: tuple[Any, Any, Any] = (None, None, None)

    def get(self, log_std: Any, mean_actions: Any) -> tuple[Any, Any, Any]:
        key = (log_std.data_ptr(), log_std._version, mean_actions.shape, mean_actions.dtype)
        if key != self.key:
            scale = _th.ones_like(mean_actions) * log_std.exp()
            var = scale**2
            self.terms = (scale, 2 * var, scale.log())
            self.key = key
        return self.terms


def _policy_step(policy: Any, obs: Any, cache: _Scale) -> tuple[Any, Any, Any]:
    """``ActorCriticPolicy.forward(obs)`` for a diagonal Gaussian: actions, values, log-probs.

    The same operations in SB3's order: the value head first, then the Gaussian of
    ``DiagGaussianDistribution`` sampled by ``Normal.rsample`` (one ``normal_`` of torch's
    generator into a fresh tensor shaped like the mean) and its summed log-probability, with
    the terms that depend on ``log_std`` alone from ``cache``. (The rollout on CPU runs
    :class:`_RolloutPolicy`, the same numbers with less Python; this serves other devices.)
    """
    latent_pi, latent_vf = _latents(policy, obs)
    values = _run_layers(policy.value_net, latent_vf)
    mean_actions = _run_layers(policy.action_net, latent_pi)
    scale, two_var, log_scale = cache.get(policy.log_std, mean_actions)
    eps = _th.empty(mean_actions.shape, dtype=mean_actions.dtype, device=mean_actions.device)
    eps.normal_()
    actions = mean_actions + eps * scale
    log_prob = (-((actions - mean_actions) ** 2) / two_var - log_scale - _LOG_SQRT_2PI).sum(dim=1)
    return actions.reshape((-1, *policy.action_space.shape)), values, log_prob


def _predict_values(policy: Any, obs: Any) -> Any:
    """``ActorCriticPolicy.predict_values(obs)`` through the functional calls of the MLP."""
    features = _features(policy, obs, policy.vf_features_extractor)
    latent_vf = _run_layers(policy.mlp_extractor.value_net, features)
    return _run_layers(policy.value_net, latent_vf)


_LINEAR, _TANH, _RELU, _CALL = range(4)


def _flat_calls(module: Any, out: list[tuple[int, Any, Any]]) -> list[tuple[int, Any, Any]]:
    """Append to ``out`` the calls :func:`_run_layers` makes for ``module``, in order.

    ``(_LINEAR, weight, bias)``, ``(_TANH, None, None)``, ``(_RELU, inplace, None)`` or
    ``(_CALL, module, None)`` for any other module (called as it is); ``Identity`` adds nothing.
    The parameters are referenced, not copied: optimizer steps update them in place.
    """
    kind = type(module)
    if kind is _nn.Linear:
        out.append((_LINEAR, module.weight, module.bias))
    elif kind is _nn.Sequential:
        for child in module._modules.values():
            _flat_calls(child, out)
    elif kind is _nn.Tanh:
        out.append((_TANH, None, None))
    elif kind is _nn.ReLU:
        out.append((_RELU, module.inplace, None))
    elif kind is not _nn.Identity:
        out.append((_CALL, module, None))
    return out


def _run_calls(calls: list[tuple[int, Any, Any]], x: Any) -> Any:
    """Run :func:`_flat_calls`' list on ``x``: what :func:`_run_layers` computes."""
    linear, tanh, relu = _F.linear, _th.tanh, _F.relu
    for kind, a, b in calls:
        if kind == _LINEAR:
            x = linear(x, a, b)
        elif kind == _TANH:
            x = tanh(x)
        elif kind == _RELU:
            x = relu(x, inplace=a)
        else:
            x = a(x)
    return x


class _RolloutPolicy:
    """``forward`` and ``predict_values`` of a plain MLP policy on CPU, for one rollout.

    The same kernels on the same operands as :func:`_policy_step` and :func:`_predict_values`,
    with the module tree flattened once per rollout (:func:`_flat_calls`) instead of walked at
    every step, and the Gaussian's arithmetic on the samples (``mean + eps * std``, the
    log-density and its sum over two or fewer action dimensions) in NumPy on views of the
    tensors: additions, products, quotients and negations are correctly rounded in both
    libraries, so the results are the same bits, and a NumPy call on 8 x 2 numbers costs a
    fraction of a torch call. The draw is torch's ``normal_``, the ``log_std`` terms are
    torch's (:class:`_Scale`), and the log-probability goes back to the caller as NumPy.
    """

    def __init__(self, policy: Any):
        self.policy = policy
        mlp = policy.mlp_extractor
        self.pi_calls = _flat_calls(policy.action_net, _flat_calls(mlp.policy_net, []))
        self.vf_calls = _flat_calls(policy.value_net, _flat_calls(mlp.value_net, []))
        space = policy.observation_space
        flat_box = type(space) is _spaces.Box and len(space.shape) == 1 and (
            space.dtype == np.float32
        )
        self.pi_identity = flat_box and (
            type(policy.pi_features_extractor) is _torch_layers.FlattenExtractor
        )
        self.vf_identity = flat_box and (
            type(policy.vf_features_extractor) is _torch_layers.FlattenExtractor
        )
        self.action_shape = (-1, *policy.action_space.shape)
        self.scale = _Scale()
        self._torch_terms: tuple[Any, Any, Any] | None = None
        self.terms: tuple[Any, Any, Any] = (None, None, None)

    def _inputs(self, obs: Any, identity: bool, extractor: Any) -> Any:
        # a flat float32 Box through FlattenExtractor: obs.float().flatten(1) is obs itself
        if identity and obs.dtype == _th.float32 and obs.dim() == 2:
            return obs
        return _features(self.policy, obs, extractor)

    def values(self, obs: Any) -> Any:
        """``predict_values(obs)`` as a tensor."""
        x = self._inputs(obs, self.vf_identity, self.policy.vf_features_extractor)
        return _run_calls(self.vf_calls, x)

    def step(self, obs: Any) -> tuple[np.ndarray, Any, np.ndarray]:
        """Actions (NumPy, the action space's shape), values (tensor), log-probs (NumPy)."""
        policy = self.policy
        values = self.values(obs)
        x = self._inputs(obs, self.pi_identity, policy.pi_features_extractor)
        mean_t = _run_calls(self.pi_calls, x)
        scale_t = self.scale.get(policy.log_std, mean_t)
        if scale_t is not self._torch_terms:  # recomputed: new NumPy views of them
            self._torch_terms = scale_t
            self.terms = tuple(t.numpy() for t in scale_t)
        scale, two_var, log_scale = self.terms
        eps = _th.empty(mean_t.shape, dtype=mean_t.dtype, device=mean_t.device)
        eps.normal_()
        mean = mean_t.numpy()
        actions = mean + eps.numpy() * scale
        # torch subtracts the Python float in the tensor's dtype
        terms = -((actions - mean) ** 2) / two_var - log_scale - mean.dtype.type(_LOG_SQRT_2PI)
        if terms.shape[1] <= 2:  # one addition (or none): any order gives torch's sum
            log_prob = terms.sum(axis=1)
        else:
            log_prob = _th.from_numpy(terms).sum(dim=1).numpy()
        return actions.reshape(self.action_shape), values, log_prob


class LeanPPO(_sb3.PPO):
    """Stable-Baselines3 PPO whose :meth:`train` and :meth:`collect_rollouts` skip bookkeeping.

    Same constructor, same hyperparameters, same saved files as ``stable_baselines3.PPO``, plus
    ``lean_rollouts`` (keyword only, default True; False collects with SB3's own rollout) and
    ``fast_update`` (keyword only, default False; True updates with
    :func:`agents.rl.fast_update.fast_train`, the gradients written out: the same algorithm,
    not the same bits, for SB3's default MLP policy; other policies keep the lean update) and
    ``numpy_rollouts`` (keyword only, default False; True runs the lean rollout's policy call
    in NumPy, :class:`agents.rl.fast_update.NumpyRolloutPolicy`, for the same policies: the
    same Gaussian sampled from a NumPy generator seeded from torch's, so not SB3's numbers).
    """

    def __init__(
        self,
        *args: Any,
        lean_rollouts: bool = True,
        fast_update: bool = False,
        numpy_rollouts: bool = False,
        **kwargs: Any,
    ):
        for name, value in (("lean_rollouts", lean_rollouts), ("fast_update", fast_update),
                            ("numpy_rollouts", numpy_rollouts)):
            if not isinstance(value, bool):
                raise ValueError(f"LeanPPO {name} must be True or False, got {value!r}")
        self.lean_rollouts = lean_rollouts
        self.fast_update = fast_update
        self.numpy_rollouts = numpy_rollouts
        self._rollout_rng: np.random.Generator | None = None
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        # a plain PPO reads the saved model: it gets no attribute it does not know
        return [*super()._excluded_save_params(), "lean_rollouts", "fast_update",
                "numpy_rollouts", "_rollout_rng"]

    def _numpy_policy(self) -> Any:
        """The NumPy policy of ``numpy_rollouts`` for this rollout, or None (not supported).

        Its generator is seeded once, from torch's (which SB3 seeds with the model's seed).
        """
        from agents.rl.fast_update import NumpyRolloutPolicy, fast_update_supported

        if not fast_update_supported(self):
            return None
        if getattr(self, "_rollout_rng", None) is None:
            seed = int(_th.randint(0, 2**62, (1,)).item())
            self._rollout_rng = np.random.default_rng(seed)
        return NumpyRolloutPolicy(self.policy, self._rollout_rng)

    def collect_rollouts(
        self, env: Any, callback: Any, rollout_buffer: Any, n_rollout_steps: int
    ) -> bool:
        """Fill ``rollout_buffer`` with ``n_rollout_steps`` steps per env, as SB3 does.

        Returns False if a callback stopped the rollout (as SB3's), True otherwise.
        """
        if not (
            getattr(self, "lean_rollouts", True)
            # with torch.distributions' checks on, SB3's rollout runs them on every sample
            and not _th.distributions.Distribution._validate_args
            and rollout_buffer is self.rollout_buffer
            and lean_rollouts_supported(self)
        ):
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        assert self._last_obs is not None, "No previous observation was provided"
        th = _th
        policy = self.policy
        policy.set_training_mode(False)
        device = self.device
        low, high = self.action_space.low, self.action_space.high
        gamma = self.gamma
        n_envs = env.num_envs
        buf = rollout_buffer
        n_steps = 0
        buf.reset()
        callback.on_rollout_start()
        new_obs = dones = None
        # CPU: the flattened policy and NumPy Gaussian (_RolloutPolicy); else the torch calls
        fast = _RolloutPolicy(policy) if device.type == "cpu" else None
        if fast is not None and getattr(self, "numpy_rollouts", False):
            fast = self._numpy_policy() or fast
        cache = _Scale()
        while n_steps < n_rollout_steps:
            with th.no_grad():
                obs_tensor = th.as_tensor(self._last_obs, device=device)
                if fast is not None:
                    actions, values, log_probs_np = fast.step(obs_tensor)
                    log_probs = th.from_numpy(log_probs_np)
                else:
                    actions, values, log_probs = _policy_step(policy, obs_tensor, cache)
                    actions = actions.cpu().numpy()
                    log_probs_np = log_probs.cpu().numpy()
            # np.clip's loop without its dispatch (float32 bounds, NaN kept as np.clip keeps it)
            clipped_actions = np.minimum(np.maximum(actions, low), high)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += n_envs
            # the names SB3's callbacks find in ``self.locals`` after env.step
            callback.update_locals(
                {
                    "self": self, "env": env, "callback": callback,
                    "rollout_buffer": rollout_buffer, "n_rollout_steps": n_rollout_steps,
                    "n_steps": n_steps, "obs_tensor": obs_tensor, "actions": actions,
                    "values": values, "log_probs": log_probs,
                    "clipped_actions": clipped_actions, "new_obs": new_obs,
                    "rewards": rewards, "dones": dones, "infos": infos,
                }
            )
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            # timeouts: bootstrap with the value of the terminal observation, one env at a time
            # as SB3 does (the same (1, d) forwards and the same in-place sum)
            if dones.any():
                for idx in np.flatnonzero(dones).tolist():
                    info = infos[idx]
                    if (
                        info.get("terminal_observation") is not None
                        and info.get("TimeLimit.truncated", False)
                    ):
                        terminal_obs = policy.obs_to_tensor(info["terminal_observation"])[0]
                        with th.no_grad():
                            terminal_value = (
                                fast.values(terminal_obs) if fast is not None
                                else _predict_values(policy, terminal_obs)
                            )[0]
                        rewards[idx] += gamma * terminal_value
            # RolloutBuffer.add without its intermediate copies (the stores cast alike)
            pos = buf.pos
            buf.observations[pos] = self._last_obs
            buf.actions[pos] = actions.reshape((buf.n_envs, buf.action_dim))
            buf.rewards[pos] = rewards
            buf.episode_starts[pos] = self._last_episode_starts
            buf.values[pos] = values.cpu().numpy().reshape(-1)
            buf.log_probs[pos] = log_probs_np
            buf.pos = pos + 1
            if buf.pos == buf.buffer_size:
                buf.full = True
            self._last_obs = new_obs
            self._last_episode_starts = dones

        with th.no_grad():
            last_obs = th.as_tensor(new_obs, device=device)
            if fast is not None:
                values = fast.values(last_obs)
            else:
                values = _predict_values(policy, last_obs)
        buf.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(
            {"self": self, "env": env, "callback": callback, "rollout_buffer": rollout_buffer,
             "n_rollout_steps": n_rollout_steps, "n_steps": n_steps, "new_obs": new_obs,
             "rewards": rewards, "dones": dones, "infos": infos, "values": values}
        )
        callback.on_rollout_end()
        return True

    def train(self) -> None:
        """Update the policy on the rollout buffer exactly as ``PPO.train`` does.

        With ``fast_update`` and a policy :func:`~agents.rl.fast_update.fast_update_supported`
        accepts, :func:`~agents.rl.fast_update.fast_train` runs instead (not bit for bit).
        """
        if getattr(self, "fast_update", False):
            from agents.rl.fast_update import fast_train, fast_update_supported

            if fast_update_supported(self):
                return fast_train(self)
        if not lean_update_supported(self):
            return super().train()
        th = _th
        policy = self.policy
        policy.set_training_mode(True)
        self._update_learning_rate(policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        clip_range_vf = None
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]

        buf = self.rollout_buffer
        n = buf.buffer_size * buf.n_envs
        batch_size = self.batch_size if self.batch_size is not None else n
        obs_t, act_t, old_values_t, old_log_prob_t, adv_t, returns_t = _buffer_tensors(buf)

        entropy_losses: list[Any] = []
        pg_losses: list[Any] = []
        value_losses: list[Any] = []
        clip_fractions: list[Any] = []
        approx_kl_divs: list[Any] = []
        loss = None
        continue_training = True
        params = list(policy.parameters())
        for _epoch in range(self.n_epochs):
            approx_kl_divs = []
            # the same draw from the same generator as RolloutBuffer.get, once per epoch
            indices = th.from_numpy(np.random.permutation(n)).to(buf.device)
            for start in range(0, n, batch_size):
                idx = indices[start : start + batch_size]
                old_log_prob = old_log_prob_t.index_select(0, idx)
                values, log_prob, entropy = _evaluate_actions(
                    policy, obs_t.index_select(0, idx), act_t.index_select(0, idx)
                )
                values = values.flatten()
                advantages = adv_t.index_select(0, idx)
                if self.normalize_advantage and len(advantages) > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

                ratio = th.exp(log_prob - old_log_prob)
                policy_loss_1 = advantages * ratio
                policy_loss_2 = advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -th.min(policy_loss_1, policy_loss_2).mean()

                pg_losses.append(policy_loss.detach())
                clip_fractions.append(th.mean((th.abs(ratio - 1) > clip_range).float()).detach())

                if clip_range_vf is None:
                    values_pred = values
                else:
                    old_values = old_values_t.index_select(0, idx)
                    values_pred = old_values + th.clamp(
                        values - old_values, -clip_range_vf, clip_range_vf
                    )
                value_loss = _F.mse_loss(returns_t.index_select(0, idx), values_pred)
                value_losses.append(value_loss.detach())

                entropy_loss = -th.mean(entropy)
                entropy_losses.append(entropy_loss.detach())

                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss

                with th.no_grad():
                    log_ratio = log_prob - old_log_prob
                    approx_kl_div = th.mean((th.exp(log_ratio) - 1) - log_ratio)
                approx_kl_divs.append(approx_kl_div)
                if self.target_kl is not None:
                    kl = approx_kl_div.cpu().numpy()  # as SB3 compares it: a float32 array
                    if kl > 1.5 * self.target_kl:
                        continue_training = False
                        if self.verbose >= 1:
                            print(
                                f"Early stopping at step {_epoch} due to reaching max kl: "
                                f"{kl:.2f}"
                            )
                        break

                policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(params, self.max_grad_norm)
                policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        explained_var = _utils.explained_variance(buf.values.flatten(), buf.returns.flatten())

        def floats(items: list[Any]) -> list[float]:
            return th.stack(items).tolist()

        self.logger.record("train/entropy_loss", np.mean(floats(entropy_losses)))
        self.logger.record("train/policy_gradient_loss", np.mean(floats(pg_losses)))
        self.logger.record("train/value_loss", np.mean(floats(value_losses)))
        # SB3 averages float32 NumPy scalars here (the others are Python floats)
        self.logger.record("train/approx_kl", np.mean(th.stack(approx_kl_divs).cpu().numpy()))
        self.logger.record("train/clip_fraction", np.mean(floats(clip_fractions)))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        if hasattr(policy, "log_std"):
            self.logger.record("train/std", th.exp(policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)
        return None


def _buffer_tensors(buf: Any) -> tuple[Any, ...]:
    """The buffer flattened as ``RolloutBuffer.get`` leaves it, as six tensors on its device.

    The arrays are flattened in place (``swap_and_flatten``, as ``get`` does on its first call),
    so what the rest of SB3 reads from the buffer afterwards is what it reads after ``get``.
    """
    if not buf.generator_ready:
        for name in ("observations", "actions", "values", "log_probs", "advantages", "returns"):
            buf.__dict__[name] = buf.swap_and_flatten(buf.__dict__[name])
        buf.generator_ready = True
    th = _th
    return (
        th.as_tensor(buf.observations, device=buf.device),
        th.as_tensor(buf.actions.astype(np.float32, copy=False), device=buf.device),
        th.as_tensor(buf.values.flatten(), device=buf.device),
        th.as_tensor(buf.log_probs.flatten(), device=buf.device),
        th.as_tensor(buf.advantages.flatten(), device=buf.device),
        th.as_tensor(buf.returns.flatten(), device=buf.device),
    )


def _evaluate_actions(policy: Any, obs: Any, actions: Any) -> tuple[Any, Any, Any]:
    """``ActorCriticPolicy.evaluate_actions`` for a diagonal Gaussian, without its objects.

    The same operations in the same order as SB3 and ``torch.distributions.Normal``, so the
    same values and the same gradients.
    """
    if _plain_mlp_policy(policy):
        # the modules' forward calls as functional calls: the same graph, less Python
        latent_pi, latent_vf = _latents(policy, obs)
        mean_actions = _run_layers(policy.action_net, latent_pi)
    else:
        features = policy.extract_features(obs)
        if policy.share_features_extractor:
            latent_pi, latent_vf = policy.mlp_extractor(features)
        else:
            pi_features, vf_features = features
            latent_pi = policy.mlp_extractor.forward_actor(pi_features)
            latent_vf = policy.mlp_extractor.forward_critic(vf_features)
        mean_actions = policy.action_net(latent_pi)
    # DiagGaussianDistribution.proba_distribution
    scale = _th.ones_like(mean_actions) * policy.log_std.exp()
    # Normal.log_prob, then sum_independent_dims
    var = scale**2
    log_scale = scale.log()
    log_prob = (-((actions - mean_actions) ** 2) / (2 * var) - log_scale - _LOG_SQRT_2PI).sum(
        dim=1
    )
    values = _run_layers(policy.value_net, latent_vf)
    # Normal.entropy, then sum_independent_dims
    entropy = (_ENTROPY_CONST + _th.log(scale)).sum(dim=1)
    return values, log_prob, entropy
