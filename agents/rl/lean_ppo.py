"""SB3's PPO with a leaner update: the same math as ``PPO.train`` with less Python per minibatch.

:class:`LeanPPO` overrides only :meth:`~LeanPPO.train`. From the same parameters, optimizer
state, rollout buffer and NumPy random state it gives bit for bit the parameters, optimizer
state and logger values of SB3's ``PPO.train`` (``tests/rl/test_lean_ppo.py`` checks it); what
it leaves out is bookkeeping:

* the rollout buffer is turned into torch tensors once per update and each minibatch is taken
  by an index tensor (SB3 indexes NumPy arrays and copies six new tensors per minibatch);
* the Gaussian's log-probability and entropy are the expressions of ``torch.distributions``'
  ``Normal`` written out, in the same order, without building distribution objects;
* the logged losses stay tensors until the end of the update (one conversion instead of four
  per minibatch); only the ``target_kl`` early stop reads a value per minibatch;
* the gradient clipping and a fused Adam's step are the kernels torch's functions end in,
  called directly (see :class:`_ClipAndStep`).

Any case it does not cover (non-Box actions, a policy other than SB3's ``ActorCriticPolicy``
with a diagonal Gaussian or one overriding ``evaluate_actions``, gSDE, dict observations, hooks
on the policy's modules) runs SB3's own ``PPO.train`` unchanged. Saved models are plain SB3
PPO models: ``PPO.load`` reads them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.rl._deps import require

__all__ = ["LeanPPO", "lean_update_supported"]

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
_utils = require("stable_baselines3.common.utils")
_optim_mod = require("torch.optim.optimizer")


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


class LeanPPO(_sb3.PPO):
    """Stable-Baselines3 PPO whose :meth:`train` skips SB3's per-minibatch bookkeeping.

    Same constructor, same hyperparameters, same saved files as ``stable_baselines3.PPO``.
    """

    def train(self) -> None:
        """Update the policy on the rollout buffer exactly as ``PPO.train`` does."""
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
        step = _ClipAndStep(policy)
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
                step(self.max_grad_norm)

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


class _ClipAndStep:
    """``clip_grad_norm_(params, max_norm)`` then ``optimizer.step()``, as torch runs them here.

    The global norm and the scaling are the calls ``clip_grad_norm_`` makes for parameters of
    one device and dtype (a foreach norm per tensor, their norm, ``min(max_norm / (norm +
    1e-6), 1)``, one foreach multiply). A fused Adam (``TrainConfig.fused_optimizer``) whose
    state exists is stepped by the two kernels its ``step`` ends in (``_foreach_add_`` on the
    step counts, ``_fused_adam_``), without the per-step Python of ``Optimizer.step``
    (profiler range, hook loops, state lookups, grouping by device). Anything else (the
    per-tensor Adam, another optimizer, hooks, amsgrad, several devices) goes through torch's
    own functions. ``tests/rl/test_lean_ppo.py`` checks both paths against SB3 bit for bit.
    """

    def __init__(self, policy: Any):
        th = _th
        self.params = list(policy.parameters())
        self.optimizer = opt = policy.optimizer
        kinds = {(q.device, q.dtype) for q in self.params}
        self.one_kind = len(kinds) == 1 and all(type(q) in (th.Tensor, th.nn.Parameter)
                                                for q in self.params)
        group = opt.param_groups[0] if len(opt.param_groups) == 1 else {}
        self.adam_group = group if (
            self.one_kind
            and type(opt) is th.optim.Adam
            and hasattr(th, "_fused_adam_")
            and group.get("fused") is True
            and not group.get("amsgrad", True)
            and not group.get("maximize", True)
            and not group.get("capturable", True)
            and not group.get("differentiable", True)
            and not group.get("decoupled_weight_decay", False)
            and len(group["params"]) == len(self.params)
            and all(a is b for a, b in zip(group["params"], self.params, strict=True))
        ) else None
        self.state_ready = False

    def _direct_adam(self) -> bool:
        """Whether the fused step can be called directly now (its state made by a first step)."""
        if self.adam_group is None or isinstance(self.adam_group["lr"], _th.Tensor):
            return False
        opt = self.optimizer
        if (
            opt._optimizer_step_pre_hooks
            or opt._optimizer_step_post_hooks
            or getattr(_optim_mod, "_global_optimizer_pre_hooks", True)
            or getattr(_optim_mod, "_global_optimizer_post_hooks", True)
        ):
            return False
        if not self.state_ready:  # a state, once made, stays
            self.state_ready = all(len(opt.state.get(q, ())) >= 3 for q in self.params)
        return self.state_ready

    def __call__(self, max_norm: float) -> None:
        th = _th
        if not self.one_kind:
            th.nn.utils.clip_grad_norm_(self.params, max_norm)
            self.optimizer.step()
            return
        params = [q for q in self.params if q.grad is not None]
        grads = [q.grad for q in params]
        if grads:
            with th.no_grad():
                norms = th._foreach_norm(grads, 2.0)
                total_norm = th.linalg.vector_norm(th.stack(norms), 2.0)
                clip_coef = float(max_norm) / (total_norm + 1e-6)
                th._foreach_mul_(grads, th.clamp(clip_coef, max=1.0))
        if not (grads and self._direct_adam()):
            self.optimizer.step()
            return
        group, state = self.adam_group, self.optimizer.state
        states = [state[q] for q in params]
        steps = [st["step"] for st in states]
        beta1, beta2 = group["betas"]
        with th.no_grad():
            th._foreach_add_(steps, 1)
            th._fused_adam_(
                params,
                grads,
                [st["exp_avg"] for st in states],
                [st["exp_avg_sq"] for st in states],
                [],
                steps,
                amsgrad=False,
                lr=group["lr"],
                beta1=float(beta1),
                beta2=float(beta2),
                weight_decay=group["weight_decay"],
                eps=group["eps"],
                maximize=False,
                grad_scale=None,
                found_inf=None,
            )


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
    values = policy.value_net(latent_vf)
    # Normal.entropy, then sum_independent_dims
    entropy = (_ENTROPY_CONST + _th.log(scale)).sum(dim=1)
    return values, log_prob, entropy
