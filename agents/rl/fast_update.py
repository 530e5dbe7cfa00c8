"""PPO's update for SB3's default MLP policy with the gradients written out: no autograd.

:func:`fast_train` runs what ``PPO.train`` (and :meth:`LeanPPO.train
<agents.rl.lean_ppo.LeanPPO.train>`) runs, the same epochs, minibatches (the same NumPy
permutation), clipped surrogate, value loss (with or without value clipping), entropy term,
``target_kl`` early stop, global-norm gradient clipping and Adam step, for one policy shape:
``MlpPolicy`` on flat float32 ``Box`` observations and ``Box`` actions, ``FlattenExtractor``,
separate actor and critic MLPs of the same widths with ``Tanh``, a state-independent
``log_std`` (diagonal Gaussian, no gSDE, no squashing), Adam over one parameter group without
weight decay, AMSGrad or ``maximize``. The forward and backward passes are written out under
``torch.no_grad()`` on preallocated buffers: the two first layers as one ``(obs_dim, 2 h)``
product, the deeper layers of actor and critic as one batched product each, and the
element-wise loss, its gradients with respect to the mean action, the value and ``log_std``,
and the logged statistics in one compiled Numba loop over the minibatch
(:func:`_loss_terms`). The parameters and Adam's moments are packed into flat vectors for
the update and written back into the policy's own tensors and its optimizer's state at the
end, so the model saves, loads and keeps training as an ordinary SB3 PPO model.

It is the same algorithm, not the same bits: the products are blocked differently, the loss
terms are computed in float64 and rounded once, the gradient norm is one norm over all
parameters instead of a norm of per-tensor norms, and the clipping and Adam's step run as
one compiled pass over the flat vectors (:func:`_clipped_adam`, torch's formula; the same
for a fused or a per-tensor Adam). ``tests/rl/test_fast_update.py``
compares gradients with autograd and whole updates with ``LeanPPO``'s. Any other
configuration (:func:`fast_update_supported` False) runs ``LeanPPO``'s update.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from agents.rl._deps import require

__all__ = [
    "NumpyRolloutPolicy",
    "fast_train",
    "fast_update_supported",
    "minibatch_gradients",
]

_th = require("torch")
_spaces = require("gymnasium.spaces")
_distributions = require("stable_baselines3.common.distributions")
_torch_layers = require("stable_baselines3.common.torch_layers")
_utils = require("stable_baselines3.common.utils")
_nn = _th.nn

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
"""``torch.distributions.Normal.log_prob``'s constant."""
_ENTROPY_CONST = 0.5 + 0.5 * math.log(2 * math.pi)
"""``Normal.entropy``'s constant."""
_N_STATS = 6
"""Per-minibatch statistics of :func:`_loss_terms`: policy loss, clip fraction, value loss,
entropy loss, approximate KL, total loss."""


def _mlp_linears(net: Any) -> list[Any] | None:
    """The ``Linear`` layers of a ``Sequential`` of ``Linear`` / ``Tanh`` pairs, else None."""
    if type(net) is not _nn.Sequential:
        return None
    children = list(net._modules.values())
    if len(children) % 2 or not children:
        return None
    linears = children[0::2]
    if not all(type(m) is _nn.Linear and m.bias is not None for m in linears):
        return None
    if not all(type(m) is _nn.Tanh for m in children[1::2]):
        return None
    return linears


def fast_update_supported(model: Any) -> bool:
    """Whether :func:`fast_train` can run ``model``'s update (else ``LeanPPO``'s runs).

    Checked on top of ``LeanPPO``'s own conditions (``lean_rollouts_supported``, which
    covers the action space, buffer, policy methods, gSDE, hooks and flat float32
    observations): a ``FlattenExtractor``, actor and critic MLPs of equal widths (at least
    one layer) of ``Linear`` + ``Tanh``, ``Linear`` heads, a ``log_std`` of the action size,
    CPU, float32, and Adam over one parameter group without weight decay, AMSGrad,
    ``maximize`` or ``differentiable``.
    """
    from agents.rl.lean_ppo import lean_rollouts_supported

    if not lean_rollouts_supported(model):
        return False
    policy = model.policy
    if model.device.type != "cpu":
        return False
    extractors = {type(policy.pi_features_extractor), type(policy.vf_features_extractor)}
    if extractors != {_torch_layers.FlattenExtractor}:
        return False
    mlp = policy.mlp_extractor
    pi, vf = _mlp_linears(mlp.policy_net), _mlp_linears(mlp.value_net)
    if pi is None or vf is None:
        return False
    if [(m.in_features, m.out_features) for m in pi] != [
        (m.in_features, m.out_features) for m in vf
    ]:
        return False
    heads = (policy.action_net, policy.value_net)
    if not all(type(m) is _nn.Linear and m.bias is not None for m in heads):
        return False
    action_dim = policy.action_net.out_features
    if policy.value_net.out_features != 1 or policy.log_std.shape != (action_dim,):
        return False
    if type(policy.action_dist) is not _distributions.DiagGaussianDistribution:
        return False
    if any(p.dtype != _th.float32 for p in policy.parameters()):
        return False
    opt = policy.optimizer
    if type(opt) is not _th.optim.Adam or len(opt.param_groups) != 1:
        return False
    group = opt.param_groups[0]
    if (
        group["weight_decay"] != 0
        or group["amsgrad"]
        or group["maximize"]
        or group.get("differentiable", False)
        or group.get("capturable", False)
    ):
        return False
    return {id(p) for p in group["params"]} == {id(p) for p in policy.parameters()}


@numba.njit(cache=True, nogil=True)
def _loss_terms(
    mean: np.ndarray,
    actions: np.ndarray,
    log_std: np.ndarray,
    old_log_prob: np.ndarray,
    advantages: np.ndarray,
    values: np.ndarray,
    returns: np.ndarray,
    old_values: np.ndarray,
    normalize: bool,
    clip_range: float,
    clip_range_vf: float,
    ent_coef: float,
    vf_coef: float,
    grad_mean: np.ndarray,
    grad_values: np.ndarray,
    grad_log_std: np.ndarray,
    stats: np.ndarray,
) -> None:
    """PPO's minibatch loss and its gradients with respect to the mean, values and log_std.

    ``values`` is the critic's output (b,), ``mean`` the actor's (b, a); ``clip_range_vf``
    < 0 means no value clipping. Writes ``grad_mean`` (b, a), ``grad_values`` (b,),
    ``grad_log_std`` (a,) and ``stats`` (see ``_N_STATS``), all computed in float64. The
    gradient of ``torch.minimum`` at a tie is split in halves, as autograd splits it.
    """
    b, a = mean.shape
    adv_mean = 0.0
    adv_scale = 1.0
    if normalize and b > 1:
        for i in range(b):
            adv_mean += advantages[i]
        adv_mean /= b
        ss = 0.0
        for i in range(b):
            d = advantages[i] - adv_mean
            ss += d * d
        adv_scale = 1.0 / (math.sqrt(ss / (b - 1)) + 1e-8)
    inv_var = np.empty(a)
    log_scale = np.empty(a)
    log_const = 0.0
    for j in range(a):
        scale = math.exp(np.float64(log_std[j]))
        inv_var[j] = 1.0 / (scale * scale)
        log_scale[j] = math.log(scale)
        log_const += log_scale[j] + _LOG_SQRT_2PI
        grad_log_std[j] = 0.0
    lo, hi = 1.0 - clip_range, 1.0 + clip_range
    pg_sum = 0.0
    clipped = 0.0
    kl_sum = 0.0
    vf_sum = 0.0
    for i in range(b):
        log_prob = -log_const
        for j in range(a):
            d = np.float64(actions[i, j]) - mean[i, j]
            log_prob -= 0.5 * d * d * inv_var[j]
        log_ratio = log_prob - old_log_prob[i]
        ratio = math.exp(log_ratio)
        adv = (advantages[i] - adv_mean) * adv_scale
        clamped = min(max(ratio, lo), hi)
        p1 = adv * ratio
        p2 = adv * clamped
        inside = lo <= ratio <= hi
        if p1 < p2:
            pg_sum += p1
            weight = 1.0
        elif p1 > p2:
            pg_sum += p2
            weight = 1.0 if inside else 0.0
        else:  # autograd's minimum gives each side half; clamp passes it inside the range
            pg_sum += p1
            weight = 0.5 + (0.5 if inside else 0.0)
        if abs(ratio - 1.0) > clip_range:
            clipped += 1.0
        kl_sum += (ratio - 1.0) - log_ratio
        grad_log_prob = -adv * weight * ratio / b
        for j in range(a):
            d = np.float64(actions[i, j]) - mean[i, j]
            grad_mean[i, j] = grad_log_prob * d * inv_var[j]
            grad_log_std[j] += grad_log_prob * (d * d * inv_var[j] - 1.0)
        value = np.float64(values[i])
        if clip_range_vf < 0:
            pred = value
            passes = 1.0
        else:
            delta = value - old_values[i]
            clamped_delta = min(max(delta, -clip_range_vf), clip_range_vf)
            pred = old_values[i] + clamped_delta
            passes = 1.0 if -clip_range_vf <= delta <= clip_range_vf else 0.0
        err = pred - returns[i]
        vf_sum += err * err
        grad_values[i] = vf_coef * 2.0 * err / b * passes
    entropy = 0.0
    for j in range(a):
        entropy += _ENTROPY_CONST + log_scale[j]
        grad_log_std[j] -= ent_coef
    policy_loss = -pg_sum / b
    value_loss = vf_sum / b
    entropy_loss = -entropy
    stats[0] = policy_loss
    stats[1] = clipped / b
    stats[2] = value_loss
    stats[3] = entropy_loss
    stats[4] = kl_sum / b
    stats[5] = policy_loss + ent_coef * entropy_loss + vf_coef * value_loss


@numba.njit(cache=True, nogil=True)
def _clipped_adam(
    param: np.ndarray,
    grad: np.ndarray,
    exp_avg: np.ndarray,
    exp_avg_sq: np.ndarray,
    clip_coef: float,
    lr: float,
    beta1: float,
    beta2: float,
    eps: float,
    step: float,
) -> None:
    """``grad *= clip_coef`` then one Adam step, in one pass over the flat float32 vectors.

    torch's Adam (no weight decay, AMSGrad or ``maximize``) in its single-tensor order:
    ``exp_avg.lerp_(g, 1 - beta1)``, ``exp_avg_sq.mul_(beta2).addcmul_(g, g, 1 - beta2)``,
    ``denom = sqrt(exp_avg_sq) / sqrt(1 - beta2**step) + eps``, ``param -= lr / (1 -
    beta1**step) * exp_avg / denom``; the scalars in float64, then float32 as torch's
    kernels take them. ``step`` is the step being taken (1 for the first). ``grad`` is
    left unscaled.
    """
    f32 = np.float32
    c = f32(clip_coef)
    w1 = f32(1.0 - beta1)
    b2 = f32(beta2)
    w2 = f32(1.0 - beta2)
    step_size = f32(lr / (1.0 - beta1**step))
    bc2_sqrt = f32(math.sqrt(1.0 - beta2**step))
    e = f32(eps)
    for i in range(param.size):
        g = grad[i] * c
        m = exp_avg[i] + w1 * (g - exp_avg[i])
        v = exp_avg_sq[i] * b2 + w2 * g * g
        exp_avg[i] = m
        exp_avg_sq[i] = v
        param[i] = param[i] - step_size * (m / (np.sqrt(v) / bc2_sqrt + e))


class _Layout:
    """Where each of the policy's parameters lives in one flat float32 vector.

    The actor's and critic's layers are stacked: the first layers' weights as one ``(2 h1,
    obs_dim)`` block (actor rows first), deeper layers as ``(2, h_out, h_in)`` blocks, the
    biases likewise; then the heads and ``log_std``. :meth:`views` cuts a flat vector into
    those blocks; :attr:`pairs` maps each policy tensor to its slice of the blocks.
    """

    def __init__(self, policy: Any):
        mlp = policy.mlp_extractor
        pi, vf = _mlp_linears(mlp.policy_net), _mlp_linears(mlp.value_net)
        assert pi is not None and vf is not None
        self.widths = [m.out_features for m in pi]
        self.obs_dim = pi[0].in_features
        self.action_dim = policy.action_net.out_features
        shapes: list[tuple[str, tuple[int, ...]]] = []
        h0 = self.widths[0]
        shapes += [("w0", (2 * h0, self.obs_dim)), ("b0", (2 * h0,))]
        for k in range(1, len(self.widths)):
            shapes += [
                (f"w{k}", (2, self.widths[k], self.widths[k - 1])),
                (f"b{k}", (2, 1, self.widths[k])),
            ]
        h = self.widths[-1]
        shapes += [
            ("wa", (self.action_dim, h)), ("ba", (self.action_dim,)),
            ("wv", (1, h)), ("bv", (1,)), ("log_std", (self.action_dim,)),
        ]
        self.shapes = shapes
        self.size = sum(math.prod(s) for _, s in shapes)
        # (policy tensor, block name, index into the block's leading axes)
        pairs: list[tuple[Any, str, Any]] = [
            (pi[0].weight, "w0", slice(0, h0)), (vf[0].weight, "w0", slice(h0, 2 * h0)),
            (pi[0].bias, "b0", slice(0, h0)), (vf[0].bias, "b0", slice(h0, 2 * h0)),
        ]
        for k in range(1, len(self.widths)):
            for side, net in enumerate((pi, vf)):
                pairs += [(net[k].weight, f"w{k}", side), (net[k].bias, f"b{k}", (side, 0))]
        pairs += [
            (policy.action_net.weight, "wa", slice(None)),
            (policy.action_net.bias, "ba", slice(None)),
            (policy.value_net.weight, "wv", slice(None)),
            (policy.value_net.bias, "bv", slice(None)),
            (policy.log_std, "log_std", slice(None)),
        ]
        self.pairs = pairs

    def views(self, flat: Any) -> dict[str, Any]:
        """The blocks of ``flat`` (views, not copies)."""
        out, start = {}, 0
        for name, shape in self.shapes:
            size = math.prod(shape)
            out[name] = flat[start : start + size].view(shape)
            start += size
        return out

    def pack(self, tensors: dict[int, Any], flat: Any) -> None:
        """Copy the tensors (keyed by the ``id`` of their parameter) into ``flat``."""
        blocks = self.views(flat)
        for param, name, index in self.pairs:
            blocks[name][index].copy_(tensors[id(param)])

    def unpack(self, flat: Any, tensors: dict[int, Any]) -> None:
        """Copy ``flat``'s blocks back into the tensors (keyed by parameter ``id``)."""
        blocks = self.views(flat)
        for param, name, index in self.pairs:
            tensors[id(param)].copy_(blocks[name][index])


class _Minibatch:
    """Preallocated buffers and the forward / backward pass for minibatches of one size."""

    def __init__(self, layout: _Layout, size: int):
        th = _th
        b = size
        self.size = b
        self.layout = layout
        widths = layout.widths
        f32 = th.float32
        # activations: the first layer as (b, 2 h0), deeper ones as (2, b, h)
        self.h = [th.empty((b, 2 * widths[0]), dtype=f32)]
        self.h += [th.empty((2, b, w), dtype=f32) for w in widths[1:]]
        self.grad_h = [th.empty_like(x) for x in self.h]
        self.mean = th.empty((b, layout.action_dim), dtype=f32)
        self.value = th.empty((b, 1), dtype=f32)
        self.grad_mean = np.empty((b, layout.action_dim), dtype=np.float32)
        self.grad_value = np.empty((b, 1), dtype=np.float32)
        self.grad_mean_t = th.from_numpy(self.grad_mean)
        self.grad_value_t = th.from_numpy(self.grad_value)
        self.mean_np = self.mean.numpy()
        self.value_np = self.value.numpy().reshape(-1)
        self.grad_value_np = self.grad_value.reshape(-1)

    def _stacked(self, k: int) -> Any:
        """Activation ``k`` as (2, b, h): the first layer's is a strided view."""
        x = self.h[k]
        return x if k else x.view(self.size, 2, -1).transpose(0, 1)

    def _grad_stacked(self, k: int) -> Any:
        x = self.grad_h[k]
        return x if k else x.view(self.size, 2, -1).transpose(0, 1)

    def forward(self, p: dict[str, Any], obs: Any) -> None:
        """Mean actions and values of ``obs`` (b, obs_dim) with the parameters' blocks ``p``."""
        th = _th
        th.addmm(p["b0"], obs, p["w0"].t(), out=self.h[0])
        self.h[0].tanh_()
        for k in range(1, len(self.h)):
            th.baddbmm(p[f"b{k}"], self._stacked(k - 1), p[f"w{k}"].transpose(1, 2),
                       out=self.h[k])
            self.h[k].tanh_()
        last = self._stacked(len(self.h) - 1)
        th.addmm(p["ba"], last[0], p["wa"].t(), out=self.mean)
        th.addmm(p["bv"], last[1], p["wv"].t(), out=self.value)

    def backward(self, p: dict[str, Any], g: dict[str, Any], obs: Any) -> None:
        """Gradients of all blocks into ``g``, from ``grad_mean`` / ``grad_value`` at ``obs``.

        ``g["log_std"]`` is written by :func:`_loss_terms` and left alone here.
        """
        th = _th
        top = len(self.h) - 1
        last = self._stacked(top)
        grad_last = self._grad_stacked(top)
        gm, gv = self.grad_mean_t, self.grad_value_t
        th.mm(gm.t(), last[0], out=g["wa"])
        th.sum(gm, 0, out=g["ba"])
        th.mm(gv.t(), last[1], out=g["wv"])
        th.sum(gv, 0, out=g["bv"])
        th.mm(gm, p["wa"], out=grad_last[0])
        th.mm(gv, p["wv"], out=grad_last[1])
        tanh_backward = th.ops.aten.tanh_backward
        for k in range(top, 0, -1):
            grad = self.grad_h[k]
            tanh_backward(grad, self.h[k], grad_input=grad)
            th.bmm(grad.transpose(1, 2), self._stacked(k - 1), out=g[f"w{k}"])
            th.sum(grad, 1, keepdim=True, out=g[f"b{k}"])
            th.bmm(grad, p[f"w{k}"], out=self._grad_stacked(k - 1))
        grad = self.grad_h[0]
        tanh_backward(grad, self.h[0], grad_input=grad)
        th.mm(grad.t(), obs, out=g["w0"])
        th.sum(grad, 0, out=g["b0"])


def minibatch_gradients(
    policy: Any,
    batch: dict[str, Any],
    *,
    clip_range: float,
    clip_range_vf: float | None = None,
    ent_coef: float = 0.0,
    vf_coef: float = 0.5,
    normalize_advantage: bool = True,
) -> tuple[dict[str, Any], np.ndarray]:
    """The loss gradient of one minibatch by :func:`fast_train`'s passes, without a step.

    ``batch`` holds float32 tensors ``obs`` (b, obs_dim), ``actions`` (b, a) and
    ``old_log_prob``, ``advantages``, ``returns``, ``old_values`` (b,). Returns the gradients
    keyed as ``policy.named_parameters()`` (new tensors) and the statistics (policy loss, clip
    fraction, value loss, entropy loss, approximate KL, loss). For tests and diagnostics.
    """
    th = _th
    layout = _Layout(policy)
    b = batch["obs"].shape[0]
    with th.no_grad():
        theta = th.empty(layout.size, dtype=th.float32)
        layout.pack({id(q): q for q in policy.parameters()}, theta)
        grad = th.zeros_like(theta)
        p, g = layout.views(theta), layout.views(grad)
        mb = _Minibatch(layout, b)
        obs = batch["obs"].contiguous()
        vec = [batch[key].numpy() for key in
               ("old_log_prob", "advantages", "returns", "old_values")]
        mb.forward(p, obs)
        stats = np.zeros(_N_STATS)
        _loss_terms(
            mb.mean_np, batch["actions"].numpy(), p["log_std"].numpy(), vec[0], vec[1],
            mb.value_np, vec[2], vec[3], bool(normalize_advantage), float(clip_range),
            -1.0 if clip_range_vf is None else float(clip_range_vf), float(ent_coef),
            float(vf_coef), mb.grad_mean, mb.grad_value_np, g["log_std"].numpy(), stats,
        )
        mb.backward(p, g, obs)
        out = {name: th.empty_like(q) for name, q in policy.named_parameters()}
        ids = {id(q): out[name] for name, q in policy.named_parameters()}
        layout.unpack(grad, ids)
    return out, stats


def fast_train(model: Any) -> None:
    """One PPO update of ``model`` (a ``LeanPPO``; :func:`fast_update_supported` must hold).

    Logs the same ``train/`` keys as SB3's ``PPO.train`` and counts ``_n_updates`` alike.
    """
    th = _th
    policy = model.policy
    policy.set_training_mode(True)
    model._update_learning_rate(policy.optimizer)
    clip_range = float(model.clip_range(model._current_progress_remaining))
    clip_range_vf = None
    if model.clip_range_vf is not None:
        clip_range_vf = float(model.clip_range_vf(model._current_progress_remaining))

    from agents.rl.lean_ppo import _buffer_tensors

    buf = model.rollout_buffer
    n = buf.buffer_size * buf.n_envs
    batch_size = model.batch_size if model.batch_size is not None else n
    obs_t, act_t, old_values_t, old_log_prob_t, adv_t, returns_t = _buffer_tensors(buf)
    vectors_t = th.stack([old_log_prob_t, adv_t, returns_t, old_values_t])
    # each epoch's permutation of the buffer, copied once: the minibatches are slices of it
    obs_perm, act_perm, vec_perm = (th.empty_like(x) for x in (obs_t, act_t, vectors_t))
    act_np, vec_np = act_perm.numpy(), vec_perm.numpy()

    layout = _Layout(policy)
    opt = policy.optimizer
    group = opt.param_groups[0]
    params = list(policy.parameters())
    with th.no_grad():
        theta = th.empty(layout.size, dtype=th.float32)
        layout.pack({id(q): q for q in params}, theta)
        grad = th.zeros_like(theta)
        first = not opt.state or any(q not in opt.state for q in params)
        exp_avg = th.zeros_like(theta)
        exp_avg_sq = th.zeros_like(theta)
        step = 0.0
        if not first:
            layout.pack({id(q): opt.state[q]["exp_avg"] for q in params}, exp_avg)
            layout.pack({id(q): opt.state[q]["exp_avg_sq"] for q in params}, exp_avg_sq)
            step = float(opt.state[params[0]]["step"])
    lr, eps = float(group["lr"]), float(group["eps"])
    beta1, beta2 = (float(x) for x in group["betas"])
    theta_np, grad_np = theta.numpy(), grad.numpy()
    exp_avg_np, exp_avg_sq_np = exp_avg.numpy(), exp_avg_sq.numpy()

    p = layout.views(theta)
    g = layout.views(grad)
    log_std_np = p["log_std"].numpy()
    grad_log_std_np = g["log_std"].numpy()
    batches: dict[int, _Minibatch] = {}
    n_batches = model.n_epochs * math.ceil(n / batch_size)
    stats = np.zeros((n_batches, _N_STATS))
    max_norm = float(model.max_grad_norm)
    vf_clip = -1.0 if clip_range_vf is None else clip_range_vf
    target_kl = model.target_kl
    normalize = bool(model.normalize_advantage)
    ent_coef, vf_coef = float(model.ent_coef), float(model.vf_coef)
    count = 0
    continue_training = True
    with th.no_grad():
        for epoch in range(model.n_epochs):
            first_of_epoch = count
            # the same draw from the same generator as RolloutBuffer.get, once per epoch
            indices = th.from_numpy(np.random.permutation(n))
            th.index_select(obs_t, 0, indices, out=obs_perm)
            th.index_select(act_t, 0, indices, out=act_perm)
            th.index_select(vectors_t, 1, indices, out=vec_perm)
            for start in range(0, n, batch_size):
                end = min(start + batch_size, n)
                b = end - start
                mb = batches.get(b)
                if mb is None:
                    mb = batches[b] = _Minibatch(layout, b)
                obs = obs_perm[start:end]
                mb.forward(p, obs)
                _loss_terms(
                    mb.mean_np, act_np[start:end], log_std_np, vec_np[0, start:end],
                    vec_np[1, start:end], mb.value_np, vec_np[2, start:end],
                    vec_np[3, start:end], normalize, clip_range, vf_clip, ent_coef, vf_coef,
                    mb.grad_mean, mb.grad_value_np, grad_log_std_np, stats[count],
                )
                count += 1
                if target_kl is not None:
                    kl = np.float32(stats[count - 1, 4])  # SB3 compares a float32 array
                    if kl > 1.5 * target_kl:
                        continue_training = False
                        if model.verbose >= 1:
                            print(
                                f"Early stopping at step {epoch} due to reaching max kl: "
                                f"{kl:.2f}"
                            )
                        break
                mb.backward(p, g, obs)
                # clip_grad_norm_: scale by max_norm / (norm + 1e-6), at most 1
                norm = th.linalg.vector_norm(grad).item()
                coef = min(float(np.float32(max_norm) / np.float32(norm + 1e-6)), 1.0)
                step += 1.0
                _clipped_adam(theta_np, grad_np, exp_avg_np, exp_avg_sq_np, coef, lr, beta1,
                              beta2, eps, step)
            model._n_updates += 1
            if not continue_training:
                break

        # back into the policy's tensors and its optimizer's state
        layout.unpack(theta, {id(q): q.data for q in params})
        if first:
            for q in params:
                opt.state[q] = {
                    "step": th.zeros((), dtype=th.float32),
                    "exp_avg": th.zeros_like(q, memory_format=th.preserve_format),
                    "exp_avg_sq": th.zeros_like(q, memory_format=th.preserve_format),
                }
        layout.unpack(exp_avg, {id(q): opt.state[q]["exp_avg"] for q in params})
        layout.unpack(exp_avg_sq, {id(q): opt.state[q]["exp_avg_sq"] for q in params})
        for q in params:
            opt.state[q]["step"].fill_(step)

    explained_var = _utils.explained_variance(buf.values.flatten(), buf.returns.flatten())
    done = stats[:count].astype(np.float32)
    last_epoch = done[first_of_epoch:count]  # SB3's approx_kl list restarts every epoch
    logger = model.logger
    logger.record("train/entropy_loss", float(np.mean(done[:, 3].astype(np.float64))))
    logger.record("train/policy_gradient_loss", float(np.mean(done[:, 0].astype(np.float64))))
    logger.record("train/value_loss", float(np.mean(done[:, 2].astype(np.float64))))
    logger.record("train/approx_kl", np.mean(last_epoch[:, 4]))
    logger.record("train/clip_fraction", float(np.mean(done[:, 1].astype(np.float64))))
    logger.record("train/loss", float(done[-1, 5]))
    logger.record("train/explained_variance", explained_var)
    logger.record("train/std", th.exp(policy.log_std).mean().item())
    logger.record("train/n_updates", model._n_updates, exclude="tensorboard")
    logger.record("train/clip_range", clip_range)
    if clip_range_vf is not None:
        logger.record("train/clip_range_vf", clip_range_vf)


class NumpyRolloutPolicy:
    """The rollout's policy call in NumPy, for the policies :func:`fast_update_supported` takes.

    The interface of ``lean_ppo._RolloutPolicy`` (``step`` and ``values`` on an observation
    tensor), for a rollout of ``LeanPPO(numpy_rollouts=True)``: the actor's and critic's first
    layers as one product, the deeper layers and heads as NumPy products on the parameters
    (transposed copies made once per rollout: the policy does not change inside one), and the
    Gaussian sampled from ``rng`` (a seeded ``numpy.random.Generator``) as ``mean + eps *
    std`` with the log-density of the sampled action. The same distribution as SB3's rollout,
    not the same numbers: the noise comes from another generator and the products round
    differently in the last bits.
    """

    def __init__(self, policy: Any, rng: np.random.Generator):
        layout = _Layout(policy)
        mlp = policy.mlp_extractor
        pi, vf = _mlp_linears(mlp.policy_net), _mlp_linears(mlp.value_net)
        assert pi is not None and vf is not None

        def arr(t: Any) -> np.ndarray:
            return np.ascontiguousarray(t.detach().cpu().numpy())

        h0 = layout.widths[0]
        self.h0 = h0
        self.w0 = np.ascontiguousarray(np.concatenate([arr(pi[0].weight), arr(vf[0].weight)]).T)
        self.b0 = np.concatenate([arr(pi[0].bias), arr(vf[0].bias)])
        self.pi = [(arr(m.weight).T.copy(), arr(m.bias)) for m in pi[1:]]
        self.vf = [(arr(m.weight).T.copy(), arr(m.bias)) for m in vf[1:]]
        self.wa, self.ba = arr(policy.action_net.weight).T.copy(), arr(policy.action_net.bias)
        self.wv, self.bv = arr(policy.value_net.weight).T.copy(), arr(policy.value_net.bias)
        log_std = arr(policy.log_std)
        # DiagGaussianDistribution: scale exp(log_std), Normal.log_prob's terms
        self.scale = np.exp(log_std)
        self.two_var = 2 * self.scale * self.scale
        self.log_terms = np.log(self.scale) + np.float32(_LOG_SQRT_2PI)
        self.rng = rng
        self.action_shape = (-1, *policy.action_space.shape)

    @staticmethod
    def _layers(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        for w, b in layers:
            x = x @ w
            x += b
            np.tanh(x, out=x)
        return x

    def _latents(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = obs @ self.w0
        h += self.b0
        np.tanh(h, out=h)
        return self._layers(h[:, : self.h0], self.pi), self._layers(h[:, self.h0 :], self.vf)

    def _values(self, latent_vf: np.ndarray) -> Any:
        v = latent_vf @ self.wv
        v += self.bv
        return _th.from_numpy(v)

    def values(self, obs: Any) -> Any:
        """``predict_values(obs)`` as a (n, 1) tensor."""
        x = np.asarray(obs.numpy(), dtype=np.float32)
        h = x @ self.w0[:, self.h0 :]
        h += self.b0[self.h0 :]
        np.tanh(h, out=h)
        return self._values(self._layers(h, self.vf))

    def step(self, obs: Any) -> tuple[np.ndarray, Any, np.ndarray]:
        """Actions (NumPy, the action space's shape), values (tensor), log-probs (NumPy)."""
        x = np.asarray(obs.numpy(), dtype=np.float32)
        latent_pi, latent_vf = self._latents(x)
        mean = latent_pi @ self.wa
        mean += self.ba
        eps = self.rng.standard_normal(mean.shape, dtype=np.float32)
        actions = mean + eps * self.scale
        d = actions - mean
        log_prob = (-(d * d) / self.two_var - self.log_terms).sum(axis=1)
        return actions.reshape(self.action_shape), self._values(latent_vf), log_prob
