"""Train an SB3 policy (PPO, SAC, TD3) in robotenv with parameter sharing, and save it.

:func:`train` runs one training from a :class:`TrainConfig` and writes, for
``name = f"{algo}_{scenario}_s{seed}"`` under ``config.out``::

    name.zip                      the final model (what ``agents.make("ppo", model=...)`` loads)
    name.vecnormalize.pkl         its observation-normalization statistics (if normalizing)
    name.json                     the config, the scenario, package versions, timings
    name/progress.csv             SB3's logger (also name/ TensorBoard event files)
    name/monitor.csv              every robot-episode: return, length, episode metrics
    name/best/best_model.zip      best model in periodic evaluation (+ .vecnormalize.pkl)
    name/checkpoints/             periodic checkpoints (+ VecNormalize statistics)
    name/learning_curve.png       training and evaluation curves

The training reward is :class:`~agents.rl.rewards.ShapedReward` unless ``reward="env"``.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import re
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from agents.rl._deps import require, versions
from agents.rl.policy import model_paths
from agents.rl.rewards import ShapedReward
from robotenv.observations import ObservationLayout
from robotenv.scenario import Scenario, get_scenario

__all__ = [
    "ALGOS",
    "DEFAULT_HYPERPARAMS",
    "LinearSchedule",
    "TrainConfig",
    "TrainResult",
    "check_output_dir",
    "distribution_checks",
    "model_paths",
    "plot_learning_curve",
    "train",
    "training_scenarios",
]

ALGOS = ("ppo", "sac", "td3")

DEFAULT_HYPERPARAMS: dict[str, dict[str, Any]] = {
    "ppo": {
        "learning_rate": 1e-4,
        "n_steps": 512,
        "batch_size": 512,
        "n_epochs": 10,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "max_grad_norm": 0.5,
        "target_kl": 0.03,
        "policy_kwargs": {"net_arch": [128, 128], "log_std_init": -1.6},
    },
    "sac": {
        "learning_rate": 3e-4,
        "buffer_size": 300_000,
        "learning_starts": 5_000,
        "batch_size": 256,
        "gamma": 0.99,
        "tau": 0.005,
        "train_freq": 1,
        "gradient_steps": 1,
        "policy_kwargs": {"net_arch": [128, 128]},
    },
    "td3": {
        "learning_rate": 1e-3,
        "buffer_size": 300_000,
        "learning_starts": 5_000,
        "batch_size": 256,
        "gamma": 0.99,
        "train_freq": 1,
        "gradient_steps": 1,
        "policy_kwargs": {"net_arch": [128, 128]},
    },
}
"""SB3 keyword arguments per algorithm; :attr:`TrainConfig.hyperparams` overrides them."""


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


_HP_RULES: dict[str, tuple[str, Any]] = {
    "learning_rate": ("a number > 0", lambda v: callable(v) or (_is_number(v) and v > 0)),
    "n_steps": ("an int >= 1", lambda v: _is_int(v) and v >= 1),
    "batch_size": ("an int >= 2", lambda v: _is_int(v) and v >= 2),
    "n_epochs": ("an int >= 1", lambda v: _is_int(v) and v >= 1),
    "gamma": ("a number in (0, 1]", lambda v: _is_number(v) and 0 < v <= 1),
    "gae_lambda": ("a number in [0, 1]", lambda v: _is_number(v) and 0 <= v <= 1),
    "clip_range": ("a number > 0", lambda v: callable(v) or (_is_number(v) and v > 0)),
    "clip_range_vf": ("null or a number > 0", lambda v: v is None or (_is_number(v) and v > 0)),
    "ent_coef": ("a number >= 0", lambda v: isinstance(v, str) or (_is_number(v) and v >= 0)),
    "vf_coef": ("a number >= 0", lambda v: _is_number(v) and v >= 0),
    "max_grad_norm": ("a number > 0", lambda v: _is_number(v) and v > 0),
    "target_kl": ("null or a number > 0", lambda v: v is None or (_is_number(v) and v > 0)),
    "buffer_size": ("an int >= 1", lambda v: _is_int(v) and v >= 1),
    "learning_starts": ("an int >= 0", lambda v: _is_int(v) and v >= 0),
    "tau": ("a number in (0, 1]", lambda v: _is_number(v) and 0 < v <= 1),
    "train_freq": ("an int >= 1", lambda v: (_is_int(v) and v >= 1) or isinstance(v, list)),
    "gradient_steps": ("an int >= 1 or -1", lambda v: _is_int(v) and (v >= 1 or v == -1)),
    "policy_delay": ("an int >= 1", lambda v: _is_int(v) and v >= 1),
    "policy_kwargs": ("a table (JSON object)", lambda v: v is None or isinstance(v, dict)),
}
"""Value checks of the common SB3 hyperparameters (others are only checked by name)."""

_HP_SET_BY_TRAIN = ("policy", "env", "seed", "device", "verbose", "tensorboard_log")


def check_hyperparams(algo: str, hyperparams: dict[str, Any]) -> None:
    """Raise ``ValueError`` for an unknown SB3 keyword of ``algo`` or a value out of range."""
    cls = _algo_class(algo)
    known = set(inspect.signature(cls.__init__).parameters) - {"self", "_init_setup_model"}
    for key, value in hyperparams.items():
        if key in _HP_SET_BY_TRAIN:
            raise ValueError(
                f"TrainConfig.hyperparams[{key!r}]: set by train itself (use the config field)"
            )
        if key not in known:
            raise ValueError(
                f"TrainConfig.hyperparams: unknown {algo} hyperparameter {key!r}; known: "
                f"{', '.join(sorted(known - set(_HP_SET_BY_TRAIN)))}"
            )
        rule = _HP_RULES.get(key)
        if rule is not None and not rule[1](value):
            raise ValueError(
                f"TrainConfig.hyperparams[{key!r}] must be {rule[0]}, got {value!r}"
            )


def _check_device(device: Any) -> None:
    if not isinstance(device, str) or not device:
        raise ValueError(f"TrainConfig.device must be a torch device name, got {device!r}")
    if device == "auto":
        return
    torch = require("torch")
    try:
        torch.device(device)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(
            f"TrainConfig.device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {device!r} "
            f"({exc})"
        ) from None


def safe_stem(text: str) -> str:
    """``text`` as one file name: no separators, no leading dot (``"/../x"`` -> ``"_.._x"``)."""
    stem = re.sub(r"[^A-Za-z0-9._+-]", "_", text).lstrip(".")
    return stem or "scenario"


def check_output_dir(out: str | Path) -> Path:
    """Create ``out`` if needed and check a file can be written there (``ValueError`` if not)."""
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ValueError(
            f"TrainConfig.out: cannot write to {str(path)!r} ({exc.strerror or exc})"
        ) from None
    return path


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved beside the model)."""

    algo: str = "ppo"
    """``"ppo"``, ``"sac"`` or ``"td3"``."""
    scenario: str = "paper-fast"
    """Preset name, suite name or TOML path; or several scenarios trained at once by one
    policy: a suite split (``"suite:v1/train"``) or a comma-separated list of names (see
    :func:`training_scenarios`)."""
    timesteps: int = 7_000_000
    """SB3 timesteps: one per robot per env step (the default takes ~25 min on 2 cores); 0
    with ``bc_agent``: the cloned policy alone, no PPO."""
    seed: int = 0
    """Seed of the model, the training envs and the evaluation env."""
    out: str = "models"
    """Folder of the outputs (see the module docstring)."""
    n_envs: int = 4
    """Copies of the parallel env; the vector env has ``n_envs * n_robots`` slots."""
    normalize: bool = True
    """Normalize observations (and rewards, for PPO) with ``VecNormalize``."""
    randomize: bool = True
    """Randomize start poses and leader phases at every training reset."""
    start_noise: float = 0.05
    """Std of the start-position offset when randomizing [m]."""
    heading_noise: float = 0.3
    """Half-width of the start-heading offset when randomizing [rad]."""
    phase_noise: float = 0.3
    """Half-width of each leader's phase offset when randomizing [rad]."""
    reward: str = "shaped"
    """``"shaped"`` (:class:`ShapedReward`) or ``"env"`` (the env's own reward)."""
    shaping: ShapedReward = field(default_factory=ShapedReward)
    """Weights of the shaped reward."""
    observation: str = "body"
    """Policy input: ``"env"`` (the env's vector) or ``"body"`` (plus body-frame features)."""
    n_robot_obs: int | None = None
    """Set ``Scenario.n_robot_obs`` (the nearest other robots, in padded slots) of every training
    scenario (``None``: each scenario's own); several scenarios need one observation size."""
    n_obstacle_obs: int | None = None
    """Set ``Scenario.n_obstacle_obs`` of every training scenario (``None``: each one's own)."""
    collision_mode: str = "terminate"
    """Env collision mode during training."""
    route: str = "vector"
    """Vector env: ``"vector"`` (all copies in one compiled call), ``"robotenv"`` (one parallel
    env per copy) or ``"supersuit"`` (see :mod:`agents.rl.vec_env`)."""
    stagger: bool = False
    """``"vector"`` route: cut every training world's first episode after a random number of
    steps so that the worlds run out of phase (see :class:`~agents.rl.vector.VectorVecEnv`);
    matters for short rollouts of many worlds."""
    hyperparams: dict[str, Any] = field(default_factory=dict)
    """Overrides of :data:`DEFAULT_HYPERPARAMS` for ``algo``."""
    lr_schedule: str = "linear"
    """``"linear"`` (learning rate decays to 0 at the end of the run: at ``timesteps``, or at
    ``max_minutes`` of wall time if that comes first; see :class:`LinearSchedule`) or
    ``"constant"``."""
    eval_freq: int = 250_000
    """Evaluate every this many timesteps (0: never)."""
    n_eval_episodes: int = 10
    """Robot-episodes per evaluation (both robots of an episode count)."""
    checkpoint_freq: int = 1_000_000
    """Save a checkpoint every this many timesteps (0: never)."""
    max_minutes: float | None = None
    """Stop training after this much wall time (``None``: no limit); the model is saved."""
    device: str = "cpu"
    """Torch device."""
    n_threads: int = 1
    """Torch CPU threads (``torch.set_num_threads``); on the shared 2-core machine 2 threads
    made the PPO update several times slower than 1."""
    check_distributions: bool = False
    """Keep ``torch.distributions``' argument checks on during training. They only re-check
    every sample and parameter of the policy's Gaussian and cost about a fifth of PPO's time
    per timestep; with them off a NaN policy output still fails, at the env's action check."""
    fused_optimizer: bool = True
    """PPO: step Adam with torch's fused kernel (``fused=True``, torch >= 2.4) instead of its
    per-tensor loop: the same update with the same settings in one call per step, about a
    tenth less update time here. Rounding may differ in the last bits, so runs are not bit
    for bit those made with ``False`` (they stay deterministic for a seed)."""
    lean_update: bool = True
    """PPO: update with :class:`~agents.rl.lean_ppo.LeanPPO`, SB3's ``PPO.train`` bit for bit
    (the same parameters, optimizer state and logs) with less Python per minibatch: the buffer
    as tensors once per update, the Gaussian's log-probability written out. ``False`` runs SB3's
    own ``PPO.train``. Saved models are plain SB3 PPO models either way."""
    lean_rollouts: bool = True
    """Lean rollouts, SB3's numbers bit for bit: PPO with ``lean_update`` collects with
    :meth:`LeanPPO.collect_rollouts <agents.rl.lean_ppo.LeanPPO.collect_rollouts>` (the same
    buffer, actions, random streams and callback calls, without the per-step module calls,
    distribution objects and copies), and the training env is normalized by
    :class:`~agents.rl.lean_normalize.LeanVecNormalize` (SB3's ``VecNormalize`` with fewer
    NumPy wrappers; saved as a plain ``VecNormalize``). ``False`` runs SB3's own
    ``collect_rollouts`` and ``VecNormalize``."""
    fast_update: bool = True
    """PPO with ``lean_update``: update with :func:`~agents.rl.fast_update.fast_train`, the
    forward and backward passes written out without autograd (about 1.7x less CPU per update
    for the default policy). The same algorithm and hyperparameters, not the same bits
    (parameters within about 1e-7 of the lean update's after one update); it steps Adam
    itself (the same formula, one compiled pass), so ``fused_optimizer`` does not apply to it.
    Other policies keep the lean update. ``False``: the lean update, SB3's bit for bit."""
    numpy_rollouts: bool = False
    """PPO with ``lean_rollouts``: the rollout's policy call in NumPy
    (:class:`~agents.rl.fast_update.NumpyRolloutPolicy`, for the policies ``fast_update``
    takes): the same Gaussian, sampled from a NumPy generator seeded from torch's, so the
    same distribution but not SB3's numbers; and the training env normalized by
    :class:`~agents.rl.lean_normalize.FastVecNormalize` (its step compiled: the same float64
    statistics up to rounding). Off by default and experimental: both 15-minute trainings
    with it collided in 4-6 of 20 evaluation episodes, which the other setups did not
    (docs/rl.md, tenth session)."""
    bc_agent: str | None = None
    """PPO warm start: an agent of :mod:`agents` (e.g. ``"pso"``) whose demonstrations the
    policy, its critic and its ``VecNormalize`` statistics are fitted to before ``learn``
    (:mod:`agents.rl.bc`); ``None``: no warm start. Its time counts in ``max_minutes``."""
    bc_episodes: int = 64
    """Demonstration episodes (round robin over the training scenarios; fewer if
    ``max_minutes`` runs out)."""
    bc_dagger_rounds: int = 0
    """DAgger rounds after the first fit: the clone drives ``bc_dagger_episodes`` episodes,
    ``bc_agent`` labels the states it visits, and the clone is fitted again to all the samples
    so far (0: plain behaviour cloning)."""
    bc_dagger_episodes: int = 16
    """Episodes per DAgger round."""
    bc_epochs: int = 50
    """Passes of the behaviour-cloning fit over the demonstrations (in every fit)."""
    bc_batch_size: int = 256
    """Minibatch of the behaviour-cloning fit."""
    bc_learning_rate: float = 1e-3
    """Adam step size of the behaviour-cloning fit."""
    bc_log_std: float | None = -1.6
    """``log_std`` PPO starts from after cloning (default: plain PPO's ``log_std_init``);
    ``None``: the log of the clone's held-out residual RMS per action dimension (the Gaussian
    likelihood's choice, about -4 for PSO-NMPC on ``paper-fast``: too little exploration)."""
    bc_critic: bool = True
    """Fit the critic to the demonstrations' discounted training returns as well."""
    bc_val_fraction: float = 0.1
    """Share of the demonstration robot-episodes held out to measure the fit."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""
    verbose: int = 0
    """SB3 verbosity (1 prints the logger's tables)."""

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"TrainConfig.algo must be one of {ALGOS}, got {self.algo!r}")
        if self.lr_schedule not in ("linear", "constant"):
            raise ValueError(
                f"TrainConfig.lr_schedule must be 'linear' or 'constant', got {self.lr_schedule!r}"
            )
        if self.observation not in ("env", "body"):
            raise ValueError(
                f"TrainConfig.observation must be 'env' or 'body', got {self.observation!r}"
            )
        if self.reward not in ("shaped", "env"):
            raise ValueError(f"TrainConfig.reward must be 'shaped' or 'env', got {self.reward!r}")
        for name in ("n_envs", "n_eval_episodes", "n_threads", "bc_episodes", "bc_epochs",
                     "bc_batch_size", "bc_dagger_episodes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"TrainConfig.{name} must be an int >= 1, got {v!r}")
        t = self.timesteps
        if isinstance(t, bool) or not isinstance(t, int) or t < (0 if self.bc_agent else 1):
            raise ValueError(
                f"TrainConfig.timesteps must be an int >= 1 (>= 0 with bc_agent), got {t!r}"
            )
        self._check_bc()
        for name in ("eval_freq", "checkpoint_freq"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"TrainConfig.{name} must be an int >= 0, got {v!r}")
        for name in ("start_noise", "heading_noise", "phase_noise"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"TrainConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.max_minutes is not None and not (
            math.isfinite(self.max_minutes) and self.max_minutes > 0
        ):
            raise ValueError(
                f"TrainConfig.max_minutes must be a number > 0 or None, got {self.max_minutes!r}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"TrainConfig.seed must be an int >= 0, got {self.seed!r}")
        if self.route not in ("vector", "robotenv", "supersuit"):
            raise ValueError(
                "TrainConfig.route must be 'vector', 'robotenv' or 'supersuit', "
                f"got {self.route!r}"
            )
        if not isinstance(self.stagger, bool):
            raise ValueError(f"TrainConfig.stagger must be True or False, got {self.stagger!r}")
        if self.stagger and self.route != "vector":
            raise ValueError(
                f"TrainConfig.stagger needs route='vector', got route={self.route!r}"
            )
        if not isinstance(self.fused_optimizer, bool):
            raise ValueError(
                "TrainConfig.fused_optimizer must be True or False, "
                f"got {self.fused_optimizer!r}"
            )
        if not isinstance(self.lean_update, bool):
            raise ValueError(
                f"TrainConfig.lean_update must be True or False, got {self.lean_update!r}"
            )
        if not isinstance(self.fast_update, bool):
            raise ValueError(
                f"TrainConfig.fast_update must be True or False, got {self.fast_update!r}"
            )
        if not isinstance(self.numpy_rollouts, bool):
            raise ValueError(
                f"TrainConfig.numpy_rollouts must be True or False, got {self.numpy_rollouts!r}"
            )
        if not isinstance(self.lean_rollouts, bool):
            raise ValueError(
                f"TrainConfig.lean_rollouts must be True or False, got {self.lean_rollouts!r}"
            )
        if not isinstance(self.check_distributions, bool):
            raise ValueError(
                "TrainConfig.check_distributions must be True or False, "
                f"got {self.check_distributions!r}"
            )
        if not isinstance(self.hyperparams, dict):
            raise ValueError(f"TrainConfig.hyperparams must be a dict, got {self.hyperparams!r}")
        _check_device(self.device)
        check_hyperparams(self.algo, self.hyperparams)
        scenarios = self.scenarios  # fails on an unknown name, a bad override, mixed sizes
        if len(scenarios) > 1 and self.route != "vector":
            raise ValueError(
                f"TrainConfig.route must be 'vector' to train on several scenarios "
                f"({len(scenarios)} in {self.scenario!r}), got {self.route!r}"
            )

    def _check_bc(self) -> None:
        if self.bc_agent is not None:
            import agents

            if self.algo != "ppo":
                raise ValueError(
                    f"TrainConfig.bc_agent: the warm start is for PPO (an actor-critic with a "
                    f"Gaussian policy), got algo={self.algo!r}"
                )
            allowed = agents.available(with_variants=True)
            if not isinstance(self.bc_agent, str) or self.bc_agent not in allowed or (
                self.bc_agent.partition(":")[0] in ALGOS
            ):
                raise ValueError(
                    f"TrainConfig.bc_agent must be None or an agent name other than the RL "
                    f"ones, got {self.bc_agent!r}; allowed: "
                    f"{', '.join(a for a in allowed if a.partition(':')[0] not in ALGOS)}"
                )
        lr = self.bc_learning_rate
        if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not (
            math.isfinite(lr) and lr > 0
        ):
            raise ValueError(f"TrainConfig.bc_learning_rate must be a number > 0, got {lr!r}")
        ls = self.bc_log_std
        if ls is not None and (
            isinstance(ls, bool) or not isinstance(ls, (int, float)) or not -20 <= ls <= 2
        ):
            raise ValueError(
                f"TrainConfig.bc_log_std must be None or a number in [-20, 2], got {ls!r}"
            )
        vf = self.bc_val_fraction
        if isinstance(vf, bool) or not isinstance(vf, (int, float)) or not 0 <= vf <= 0.5:
            raise ValueError(
                f"TrainConfig.bc_val_fraction must be a number in [0, 0.5], got {vf!r}"
            )
        r = self.bc_dagger_rounds
        if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r <= 100:
            raise ValueError(f"TrainConfig.bc_dagger_rounds must be an int in [0, 100], got {r!r}")
        if not isinstance(self.bc_critic, bool):
            raise ValueError(f"TrainConfig.bc_critic must be True or False, got {self.bc_critic!r}")

    @property
    def scenarios(self) -> list[Scenario]:
        """The training scenarios, with the observation override applied."""
        return training_scenarios(
            self.scenario, n_robot_obs=self.n_robot_obs, n_obstacle_obs=self.n_obstacle_obs
        )

    @property
    def name(self) -> str:
        """File stem of the outputs (the scenario name made safe: it stays inside ``out``)."""
        scenarios = self.scenarios
        label = scenarios[0].name if len(scenarios) == 1 else self.scenario
        return f"{self.algo}_{safe_stem(label)}_s{self.seed}"

    @property
    def reset_options(self) -> dict[str, float]:
        """Reset options of the training envs."""
        if not self.randomize:
            return {}
        return {
            "start_noise": self.start_noise,
            "heading_noise": self.heading_noise,
            "phase_noise": self.phase_noise,
        }

    @property
    def algo_kwargs(self) -> dict[str, Any]:
        """SB3 keyword arguments: the defaults for ``algo`` with :attr:`hyperparams` on top."""
        kw = {**DEFAULT_HYPERPARAMS[self.algo], **self.hyperparams}
        kw["policy_kwargs"] = dict(kw.get("policy_kwargs") or {})
        return kw

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        d = asdict(self)
        d["algo_kwargs"] = self.algo_kwargs
        return d


_SPLIT = re.compile(r"suite:([^/,]+)/([^/,]+)")


def training_scenarios(
    spec: str, *, n_robot_obs: int | None = None, n_obstacle_obs: int | None = None
) -> list[Scenario]:
    """The scenarios of ``spec``, each with the given observation slot counts.

    ``spec`` is one name (preset, ``"suite:v1/train/3"``, TOML path), a whole suite split
    (``"suite:v1/train"``) or a comma-separated list of those. With more than one scenario
    their observations (and action limits) must have one size, which ``n_robot_obs`` gives
    scenarios with different numbers of robots; ``ValueError`` otherwise, naming the sizes.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"TrainConfig.scenario must be a non-empty string, got {spec!r}")
    from robotenv.suite import suite

    out: list[Scenario] = []
    for item in (x.strip() for x in spec.split(",")):
        if not item:
            raise ValueError(f"TrainConfig.scenario: an empty name in {spec!r}")
        m = _SPLIT.fullmatch(item)
        out.extend(suite(m.group(1), split=m.group(2)) if m else [get_scenario(item)])
    change: dict[str, Any] = {}
    if n_robot_obs is not None:
        change["n_robot_obs"] = n_robot_obs
    if n_obstacle_obs is not None:
        change["n_obstacle_obs"] = n_obstacle_obs
    if change:
        try:
            out = [sc.replace(**change) for sc in out]
        except ValueError as exc:
            raise ValueError(f"TrainConfig.n_robot_obs / n_obstacle_obs: {exc}") from None
    sizes = {sc.name: ObservationLayout(sc).size for sc in out}
    if len(set(sizes.values())) > 1:
        by_size: dict[int, list[str]] = {}
        for name, size in sizes.items():
            by_size.setdefault(size, []).append(name)
        shown = "; ".join(f"{size}: {', '.join(names[:3])}{' ...' if len(names) > 3 else ''}"
                          for size, names in sorted(by_size.items()))
        raise ValueError(
            f"TrainConfig.scenario {spec!r}: the scenarios give observations of different sizes "
            f"({shown}); set n_robot_obs (e.g. 3: the nearest robots in padded slots) and "
            "n_obstacle_obs so that they match"
        )
    vmax = {sc.robot.max_wheel_speed for sc in out}
    if len(vmax) > 1:
        raise ValueError(
            f"TrainConfig.scenario {spec!r}: the robots' max_wheel_speed differs between the "
            f"scenarios ({sorted(vmax)}): one policy needs one action space"
        )
    return out


class TrainResult(NamedTuple):
    """Paths and timings of a finished run."""

    model_path: Path
    """The final model (``name.zip``)."""
    vecnormalize_path: Path | None
    """Its ``VecNormalize`` statistics, if normalizing."""
    run_dir: Path
    """Logs, checkpoints, best model, learning curve."""
    best_model_path: Path | None
    """Best model in periodic evaluation, if any evaluation ran."""
    wall_time: float
    """Seconds spent in ``learn`` (rollouts, updates, evaluations)."""
    timesteps: int
    """SB3 timesteps done (one per robot per env step)."""
    steps_per_second: float
    """``timesteps / wall_time``."""
    env_steps_per_second: float
    """Parallel-env steps per second (``steps_per_second / n_robots``; with several scenarios
    ``n_robots`` is their mean)."""
    interrupted: str | None = None
    """``"SIGINT"`` or ``"SIGTERM"`` if a signal stopped the run (the model was saved)."""


def _algo_class(algo: str, lean_update: bool = False) -> Any:
    sb3 = require("stable_baselines3")
    if algo == "ppo" and lean_update:
        from agents.rl.lean_ppo import LeanPPO

        return LeanPPO
    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]


class LinearSchedule:
    """Learning rate ``start * min(progress_remaining, 1 - elapsed / seconds)``.

    SB3 passes ``progress_remaining`` (1 -> 0 over the timestep budget); with a wall-time limit
    the rate follows whichever end comes first, so a run stopped by ``max_minutes`` still ends
    annealed instead of at a large rate. The clock starts at :meth:`start_clock` (``train``
    calls it just before ``learn``); before that only the timestep progress counts.
    """

    def __init__(self, start: float, seconds: float | None = None):
        self.start = float(start)
        self.seconds = seconds
        self._t0: float | None = None

    def start_clock(self) -> None:
        """Count wall time from now."""
        self._t0 = time.perf_counter()

    def __call__(self, progress_remaining: float) -> float:
        """Rate at ``progress_remaining`` (and at the current wall time)."""
        frac = progress_remaining
        if self.seconds is not None and self._t0 is not None:
            frac = min(frac, max(0.0, 1.0 - (time.perf_counter() - self._t0) / self.seconds))
        return self.start * frac


def _make_model(config: TrainConfig, env: Any) -> Any:
    kw = config.algo_kwargs
    if config.lr_schedule == "linear":
        seconds = None if config.max_minutes is None else 60.0 * config.max_minutes
        kw["learning_rate"] = LinearSchedule(float(kw["learning_rate"]), seconds)
    if config.algo == "td3" and "action_noise" not in kw:
        import numpy as np

        noise = require("stable_baselines3.common.noise").NormalActionNoise
        vmax = float(env.action_space.high[0])
        kw["action_noise"] = noise(np.zeros(2), 0.1 * vmax * np.ones(2))
    cls = _algo_class(config.algo, lean_update=config.lean_update)
    if config.algo == "ppo" and config.lean_update:
        kw["lean_rollouts"] = config.lean_rollouts
        kw["fast_update"] = config.fast_update
        kw["numpy_rollouts"] = config.numpy_rollouts
    model = cls(
        "MlpPolicy", env, seed=config.seed, device=config.device, verbose=config.verbose, **kw
    )
    if config.fused_optimizer and config.algo == "ppo":
        _use_fused_adam(model.policy)
    return model


def _use_fused_adam(policy: Any) -> bool:
    """Replace ``policy.optimizer`` (SB3's Adam, still unused) by the same Adam, fused.

    The settings SB3 gave it (learning rate, betas, its ``eps=1e-5``...) are kept as they are;
    only the implementation changes. Returns False, leaving the optimizer alone, if it is not
    an Adam over one parameter group or torch cannot fuse it on this device (torch < 2.4 on
    CPU): the per-tensor loop is the same algorithm.
    """
    torch = require("torch")
    opt = policy.optimizer
    if type(opt) is not torch.optim.Adam or len(opt.param_groups) != 1 or opt.state:
        return False
    settings = {**opt.defaults, "fused": True, "foreach": None}
    try:
        policy.optimizer = torch.optim.Adam(opt.param_groups[0]["params"], **settings)
    except (RuntimeError, ValueError, TypeError):
        return False
    return True


@contextmanager
def distribution_checks(enabled: bool) -> Iterator[None]:
    """Turn ``torch.distributions``' argument validation on or off for the block, then restore it.

    The checks change no number: they only raise on an out-of-support sample or parameter.
    """
    dist = require("torch.distributions").Distribution
    previous = dist._validate_args
    dist.set_default_validate_args(enabled)
    try:
        yield
    finally:
        dist.set_default_validate_args(previous)


def train(config: TrainConfig) -> TrainResult:
    """Run one training and write its outputs (see the module docstring).

    Training stops at ``config.timesteps`` (to within one vector step; see
    :class:`~agents.rl.callbacks.StopAtTimestepsCallback`), at ``max_minutes``, or at the first
    SIGINT or SIGTERM: in every case the model reached so far and its ``VecNormalize``
    statistics are saved, and a signal is reported in :attr:`TrainResult.interrupted` (a second
    signal acts as it would without this handler). Signals are caught only when called from the
    main thread.
    """
    flag: dict[str, Any] = {"signal": None}
    previous: dict[int, Any] = {}

    def on_signal(signum: int, frame: Any) -> None:
        flag["signal"] = signum
        signal.signal(signum, previous.get(signum, signal.SIG_DFL))

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        return _train(config, flag)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _train(config: TrainConfig, flag: dict[str, Any]) -> TrainResult:
    torch = require("torch")
    require("stable_baselines3")
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.rl.callbacks import (
        EpisodeMetricsCallback,
        MetricsEvalCallback,
        ProgressBarCallback,
        SaveVecNormalizeCallback,
        StopAtTimestepsCallback,
        StopFlagCallback,
        WallTimeLimitCallback,
    )
    from agents.rl.vec_env import make_vec_env

    torch.set_num_threads(config.n_threads)
    scenarios = config.scenarios
    sc = scenarios[0]
    many = len(scenarios) > 1
    out = Path(config.out)
    run_dir = out / config.name
    if run_dir.resolve().parent != out.resolve():
        raise ValueError(f"output {str(run_dir)!r} would not be inside {str(out)!r}")
    run_dir.mkdir(parents=True, exist_ok=True)
    model_path, vn_path, json_path = model_paths(out / config.name)
    shaping = config.shaping if config.reward == "shaped" else None
    env = make_vec_env(
        scenarios,
        config.n_envs,
        seed=config.seed,
        reset_options=config.reset_options,
        shaping=shaping,
        observation=config.observation,
        collision_mode=config.collision_mode,
        route=config.route,
        monitor_file=str(run_dir / "monitor.csv"),
        stagger=config.stagger,
    )
    gamma = config.algo_kwargs.get("gamma", 0.99)
    if config.normalize:
        if config.lean_rollouts and config.numpy_rollouts and config.algo == "ppo":
            from agents.rl.lean_normalize import FastVecNormalize as normalizer
        elif config.lean_rollouts:
            from agents.rl.lean_normalize import LeanVecNormalize as normalizer
        else:
            normalizer = VecNormalize
        env = normalizer(
            env, norm_obs=True, norm_reward=config.algo == "ppo", gamma=gamma, clip_obs=10.0
        )
    model = _make_model(config, env)
    model.set_logger(
        configure(str(run_dir), ["csv", "tensorboard"] + (["stdout"] if config.verbose else []))
    )

    callbacks: list[Any] = [
        StopFlagCallback(flag),
        StopAtTimestepsCallback(config.timesteps),
        EpisodeMetricsCallback(),
    ]
    best_dir = run_dir / "best"
    if config.eval_freq:
        eval_env = make_vec_env(
            scenarios,
            1,
            seed=config.seed + 10_000,
            reset_options=config.reset_options,
            shaping=shaping,
            observation=config.observation,
            collision_mode=config.collision_mode,
            **({"route": "vector"} if many else {}),
        )
        if config.normalize:
            eval_env = VecNormalize(
                eval_env, norm_obs=True, norm_reward=False, training=False, clip_obs=10.0
            )
        callbacks.append(
            MetricsEvalCallback(
                eval_env,
                # several scenarios: every robot of every scenario once (SB3 spreads the
                # episodes over the slots, and a smaller count would leave some out)
                n_eval_episodes=max(config.n_eval_episodes, eval_env.num_envs)
                if many
                else config.n_eval_episodes,
                eval_freq=max(config.eval_freq // env.num_envs, 1),
                best_model_save_path=str(best_dir),
                log_path=str(run_dir),
                deterministic=True,
                callback_on_new_best=(
                    SaveVecNormalizeCallback(best_dir / "best_model.vecnormalize.pkl")
                    if config.normalize
                    else None
                ),
            )
        )
    if config.checkpoint_freq:
        callbacks.append(
            CheckpointCallback(
                max(config.checkpoint_freq // env.num_envs, 1),
                str(run_dir / "checkpoints"),
                name_prefix=config.name,
                save_vecnormalize=config.normalize,
            )
        )
    t_budget = time.perf_counter()
    bc_meta = None
    if config.bc_agent is not None:
        bc_meta = _warm_start(
            config, model, scenarios, shaping,
            eval_env if config.eval_freq else None, run_dir,
            deadline=None if config.max_minutes is None else t_budget + 60.0 * config.max_minutes,
        )
    # the warm start's time counts in the wall-time budget: PPO gets what is left
    left = None
    if config.max_minutes is not None:
        left = max(0.0, 60.0 * config.max_minutes - (time.perf_counter() - t_budget))
        callbacks.append(WallTimeLimitCallback(left))
        if isinstance(model.learning_rate, LinearSchedule):
            model.learning_rate.seconds = left
    if config.progress_bar:
        callbacks.append(ProgressBarCallback(config.timesteps))

    if isinstance(model.learning_rate, LinearSchedule):
        model.learning_rate.start_clock()
    t0 = time.perf_counter()
    if config.timesteps > 0 and (left is None or left > 0):
        with distribution_checks(config.check_distributions):
            model.learn(config.timesteps, callback=CallbackList(callbacks))
    wall = time.perf_counter() - t0
    done = int(model.num_timesteps)
    signum = flag["signal"]
    interrupted = signal.Signals(signum).name if signum is not None else None

    model.save(str(model_path))
    if config.normalize:
        env.save(str(vn_path))
    elif vn_path.exists():
        vn_path.unlink()  # stale statistics of an earlier run would be loaded with this model
    best = best_dir / "best_model.zip"
    sps = done / wall if wall > 0 else float("nan")
    result = TrainResult(
        model_path=model_path,
        vecnormalize_path=vn_path if config.normalize else None,
        run_dir=run_dir,
        best_model_path=best if best.exists() else None,
        wall_time=wall,
        timesteps=done,
        steps_per_second=sps,
        env_steps_per_second=sps * len(scenarios) / sum(s.n_robots for s in scenarios),
        interrupted=interrupted,
    )
    meta = {
        "config": config.to_dict(),
        **(
            {"scenarios": [s.name for s in scenarios],
             "n_robots": [s.n_robots for s in scenarios]}
            if many
            else {"scenario": sc.to_dict(), "n_robots": sc.n_robots}
        ),
        "num_envs": env.num_envs,
        "versions": versions(),
        "wall_time_s": wall,
        "timesteps": done,
        "steps_per_second": sps,
        "env_steps_per_second": result.env_steps_per_second,
        "best_model": str(result.best_model_path) if result.best_model_path else None,
        "interrupted": interrupted,
        "bc": bc_meta,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    json_path.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    if result.best_model_path is not None:
        shutil.copyfile(json_path, best_dir / "best_model.json")
    env.close()
    try:
        plot_learning_curve(
            run_dir / "progress.csv", run_dir / "learning_curve.png", title=config.name
        )
    except (FileNotFoundError, ValueError):
        pass  # too short a run to have logged anything
    return result


def _warm_start(
    config: TrainConfig,
    model: Any,
    scenarios: list[Scenario],
    shaping: ShapedReward | None,
    eval_env: Any,
    run_dir: Path,
    *,
    deadline: float | None,
) -> dict[str, Any]:
    """Collect ``config.bc_agent``'s demonstrations, clone them into ``model`` and evaluate.

    Returns the record saved in the run's JSON under ``"bc"``: the demos' size and time, the
    fit's errors (:class:`~agents.rl.bc.BCResult`), ``seconds`` (the whole warm start, which
    :mod:`scripts.plot_rl_curve` adds to PPO's wall time) and, with an evaluation env, the
    cloned policy's evaluation as the periodic ones log it. The demos go to ``demos.npz``.
    """
    import numpy as np

    from agents.rl.bc import collect_demos, concat_demos, policy_actor, pretrain
    from robotenv.io import atomic_write

    t0 = time.perf_counter()
    common = {
        "agent": config.bc_agent,
        "seed": config.seed,
        "reset_options": config.reset_options,
        "shaping": shaping,
        "observation": config.observation,
        "collision_mode": config.collision_mode,
        "deadline": deadline,
    }
    fit_kw = {
        "epochs": config.bc_epochs,
        "batch_size": config.bc_batch_size,
        "learning_rate": config.bc_learning_rate,
        "val_fraction": config.bc_val_fraction,
        "log_std": config.bc_log_std,
        "critic": config.bc_critic,
        "seed": config.seed,
    }
    parts = [collect_demos(scenarios, episodes=config.bc_episodes, **common)]
    expert_samples = int(parts[0].obs.shape[0])
    demos = parts[0]
    fit = expert_fit = pretrain(model, demos, **fit_kw)
    rounds: list[dict[str, Any]] = []
    for r in range(config.bc_dagger_rounds):
        if deadline is not None and time.perf_counter() >= deadline:
            break
        first = int(sum(p.seeds.size for p in parts))
        part = collect_demos(
            scenarios, episodes=config.bc_dagger_episodes, actor=policy_actor(model),
            first_episode=first, **common,
        )
        parts.append(part)
        rounds.append({
            "round": r + 1,
            "episodes": int(part.seeds.size),
            "samples": int(part.obs.shape[0]),
            # how far the clone drove before a contact ended an episode
            "contact_share": float(1.0 - part.truncated.mean()),
            "mean_length": float(part.obs.shape[0] / max(part.n_segments, 1)),
        })
        demos = concat_demos(parts)
        fit = pretrain(model, demos, **fit_kw)
        rounds[-1]["fit"] = fit._asdict()
    atomic_write(
        run_dir / "demos.npz",
        lambda f: np.savez_compressed(f, **{k: getattr(demos, k) for k in (
            "obs", "actions", "rewards", "segment", "final_obs", "truncated", "seeds",
            "scenario_index")}),
        mode="wb",
    )
    record: dict[str, Any] = {
        "agent": config.bc_agent,
        "episodes": int(demos.seeds.size),
        "samples": int(demos.obs.shape[0]),
        "expert_samples": expert_samples,
        "clipped_actions": demos.clipped,
        "demo_seconds": demos.seconds,
        "expert_fit": expert_fit._asdict(),
        "dagger": rounds,
        "fit": fit._asdict(),
    }
    if eval_env is not None:
        record["eval"] = _evaluate_now(model, eval_env, config.n_eval_episodes)
        # the periodic evaluations then run the episodes they would run without a warm start
        eval_env.seed(config.seed + 10_000)
    record["seconds"] = time.perf_counter() - t0
    return record


def _evaluate_now(model: Any, eval_env: Any, n_episodes: int) -> dict[str, float]:
    """The periodic evaluation's metrics of ``model`` now (the same env, episodes, means)."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import sync_envs_normalization

    from agents.rl.callbacks import _episode_metrics, summarize_episodes

    if model.get_vec_normalize_env() is not None:
        sync_envs_normalization(model.get_env(), eval_env)
    episodes: list[dict[str, float]] = []

    def grab(locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        if locals_.get("done"):
            m = _episode_metrics(locals_.get("info", {}))
            if m is not None:
                episodes.append(m)

    n_episodes = max(n_episodes, eval_env.num_envs)
    rewards, _ = evaluate_policy(
        model, eval_env, n_eval_episodes=n_episodes, deterministic=True, callback=grab,
        return_episode_rewards=True,
    )
    out = summarize_episodes(episodes)
    out["mean_reward"] = float(sum(rewards) / max(len(rewards), 1))
    return out


def plot_learning_curve(progress_csv: str | Path, png: str | Path, title: str = "") -> Path:
    """Plot training return, tracking RMSE and collision rate against timesteps from SB3's CSV.

    Raises:
        FileNotFoundError: if the CSV does not exist.
        ValueError: if it holds no logged row.
    """
    import csv

    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    with open(progress_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{progress_csv} holds no logged row")

    def series(key: str) -> tuple[list[float], list[float]]:
        xs, ys = [], []
        for r in rows:
            x, y = r.get("time/total_timesteps", ""), r.get(key, "")
            if x not in ("", None) and y not in ("", None):
                xs.append(float(x))
                ys.append(float(y))
        return xs, ys

    panels = [
        (
            "return per robot-episode",
            [
                ("rollout/ep_rew_mean", "train (training reward)"),
                ("eval/mean_reward", "eval (training reward)"),
            ],
        ),
        (
            "tracking RMSE [m]",
            [
                ("rollout/tracking_rmse", "train"),
                ("rollout/steady_rmse", "train, steady state"),
                ("eval/steady_rmse", "eval, steady state"),
            ],
        ),
        ("collision rate", [("rollout/collision_rate", "train"), ("eval/collision_rate", "eval")]),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8), constrained_layout=True)
    for ax, (ylabel, keys) in zip(axes, panels, strict=True):
        for key, label in keys:
            xs, ys = series(key)
            if xs:
                ax.plot(xs, ys, label=label, marker="." if key.startswith("eval") else None)
        ax.set_xlabel("timesteps (robot steps)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
