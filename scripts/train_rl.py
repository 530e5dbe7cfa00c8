"""Train a Stable-Baselines3 policy (one policy shared by all robots) in robotenv.

Example:
    python scripts/train_rl.py --algo ppo --scenario paper-fast --timesteps 500000 --out models/

writes models/ppo_paper-fast_s0.zip (+ .vecnormalize.pkl, .json) and models/ppo_paper-fast_s0/
(logs, TensorBoard, checkpoints, best model, learning_curve.png), prints the training throughput
and, with --eval-episodes N, evaluates the saved model through ``agents.make``.

Bad arguments (a negative seed, an unknown or out-of-range --hp, a non-finite shaping weight, an
unknown device, an --out that cannot be written) give one line on stderr and exit code 2 before
any training. Training stops at --timesteps (PPO learns from whole rollouts of
n_envs * n_robots * n_steps timesteps: a last partial rollout is collected but not learned
from). On SIGINT or SIGTERM the current model and its normalization statistics are saved and the
script exits with 128 + the signal number. The progress bar shows on a terminal only unless
--progress-bar / --no-progress-bar say otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.rl.policy import model_paths  # noqa: E402
from agents.rl.rewards import ShapedReward  # noqa: E402
from agents.rl.train import ALGOS, TrainConfig, check_output_dir  # noqa: E402


def _hp(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--hp takes KEY=VALUE (VALUE as JSON), got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    d = TrainConfig()
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", choices=ALGOS, default=d.algo)
    p.add_argument(
        "--scenario",
        default=d.scenario,
        help="preset, suite name or .toml path; several at once for one policy: a suite split "
        "(suite:v1/train) or a comma-separated list (needs --n-robot-obs when their numbers "
        "of robots differ)",
    )
    p.add_argument(
        "--n-robot-obs",
        type=int,
        default=d.n_robot_obs,
        help="observe the K nearest other robots in padded slots (Scenario.n_robot_obs) in "
        "every training scenario (default: each scenario's own layout)",
    )
    p.add_argument(
        "--n-obstacle-obs",
        type=int,
        default=d.n_obstacle_obs,
        help="obstacle slots of every training scenario (default: each scenario's own)",
    )
    p.add_argument("--timesteps", type=int, default=d.timesteps, help="robot steps in total")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", default=d.out, help="output folder")
    p.add_argument("--n-envs", type=int, default=d.n_envs, help="copies of the parallel env")
    p.add_argument("--normalize", action=argparse.BooleanOptionalAction, default=d.normalize)
    p.add_argument(
        "--randomize",
        action=argparse.BooleanOptionalAction,
        default=d.randomize,
        help="randomize start poses and leader phases at every training reset",
    )
    p.add_argument("--start-noise", type=float, default=d.start_noise, help="[m]")
    p.add_argument("--heading-noise", type=float, default=d.heading_noise, help="[rad]")
    p.add_argument("--phase-noise", type=float, default=d.phase_noise, help="[rad]")
    p.add_argument("--reward", choices=("shaped", "env"), default=d.reward)
    for f in fields(ShapedReward):
        p.add_argument(
            f"--shaping-{f.name.replace('_', '-')}",
            type=float,
            default=f.default,
            dest=f"shaping_{f.name}",
        )
    p.add_argument(
        "--observation",
        choices=("env", "body"),
        default=d.observation,
        help="policy input: the env's vector, or with body-frame features added",
    )
    p.add_argument("--collision-mode", choices=("terminate", "continue"), default=d.collision_mode)
    p.add_argument(
        "--route",
        choices=("vector", "robotenv", "supersuit"),
        default=d.route,
        help="vector env: all copies in one compiled call (vector), one parallel env per copy "
        "(robotenv) or SuperSuit's",
    )
    p.add_argument(
        "--stagger",
        action=argparse.BooleanOptionalAction,
        default=d.stagger,
        help="vector route: cut each world's first episode after a random number of steps, so "
        "the worlds run out of phase",
    )
    p.add_argument(
        "--hp",
        type=_hp,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="SB3 hyperparameter override, VALUE as JSON (repeatable)",
    )
    p.add_argument("--lr-schedule", choices=("linear", "constant"), default=d.lr_schedule)
    p.add_argument("--eval-freq", type=int, default=d.eval_freq, help="timesteps; 0: never")
    p.add_argument("--n-eval-episodes", type=int, default=d.n_eval_episodes)
    p.add_argument("--checkpoint-freq", type=int, default=d.checkpoint_freq)
    p.add_argument("--max-minutes", type=float, default=d.max_minutes, help="wall-time limit")
    p.add_argument("--device", default=d.device)
    p.add_argument("--threads", type=int, default=d.n_threads, help="torch CPU threads")
    p.add_argument(
        "--check-distributions",
        action=argparse.BooleanOptionalAction,
        default=d.check_distributions,
        help="keep torch.distributions' argument checks on (slower, same numbers)",
    )
    p.add_argument(
        "--fused-optimizer",
        action=argparse.BooleanOptionalAction,
        default=d.fused_optimizer,
        help="PPO: torch's fused Adam (the same update; last-bit rounding may differ)",
    )
    p.add_argument(
        "--lean-update",
        action=argparse.BooleanOptionalAction,
        default=d.lean_update,
        help="PPO: the lean update (SB3's PPO.train bit for bit, less overhead)",
    )
    p.add_argument(
        "--lean-rollouts",
        action=argparse.BooleanOptionalAction,
        default=d.lean_rollouts,
        help="PPO with the lean update: the lean rollout (SB3's collect_rollouts bit for bit, "
        "less overhead)",
    )
    p.add_argument(
        "--fast-update",
        action=argparse.BooleanOptionalAction,
        default=d.fast_update,
        help="PPO with the lean update: the written-out update without autograd (the same "
        "algorithm, not the same bits; --no-fast-update gives the lean update)",
    )
    p.add_argument(
        "--numpy-rollouts",
        action=argparse.BooleanOptionalAction,
        default=d.numpy_rollouts,
        help="PPO with the lean rollout: the policy call in NumPy (the same Gaussian from a "
        "seeded NumPy generator: not SB3's numbers)",
    )
    p.add_argument(
        "--bc-agent",
        default=d.bc_agent,
        help="PPO warm start: clone this agent's demonstrations (e.g. pso) before PPO; its "
        "time counts in --max-minutes",
    )
    p.add_argument("--bc-episodes", type=int, default=d.bc_episodes,
                   help="demonstration episodes")
    p.add_argument("--bc-epochs", type=int, default=d.bc_epochs, help="cloning passes")
    p.add_argument("--bc-dagger-rounds", type=int, default=d.bc_dagger_rounds,
                   help="DAgger rounds: the clone drives, the agent labels, refit")
    p.add_argument("--bc-dagger-episodes", type=int, default=d.bc_dagger_episodes,
                   help="episodes per DAgger round")
    p.add_argument("--bc-batch-size", type=int, default=d.bc_batch_size)
    p.add_argument("--bc-learning-rate", type=float, default=d.bc_learning_rate)
    p.add_argument(
        "--bc-log-std",
        type=lambda x: None if x == "residual" else float(x),
        default=d.bc_log_std,
        help=f"log_std PPO starts from after cloning (default {d.bc_log_std}); 'residual': "
        "the log of the clone's held-out residual RMS",
    )
    p.add_argument("--bc-critic", action=argparse.BooleanOptionalAction, default=d.bc_critic,
                   help="fit the critic to the demonstrations' returns too")
    p.add_argument("--bc-val-fraction", type=float, default=d.bc_val_fraction,
                   help="share of demo robot-episodes held out to measure the fit")
    p.add_argument(
        "--progress-bar",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="tqdm progress bar (default: only when stderr is a terminal)",
    )
    p.add_argument("--verbose", type=int, default=d.verbose)
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=0,
        help="after training, run the saved model for this many seeded episodes",
    )
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    progress_bar = sys.stderr.isatty() if a.progress_bar is None else a.progress_bar
    try:
        shaping = ShapedReward(
            **{f.name: getattr(a, f"shaping_{f.name}") for f in fields(ShapedReward)}
        )
        config = TrainConfig(
            algo=a.algo,
            scenario=a.scenario,
            timesteps=a.timesteps,
            seed=a.seed,
            out=a.out,
            n_envs=a.n_envs,
            normalize=a.normalize,
            randomize=a.randomize,
            start_noise=a.start_noise,
            heading_noise=a.heading_noise,
            phase_noise=a.phase_noise,
            reward=a.reward,
            shaping=shaping,
            observation=a.observation,
            n_robot_obs=a.n_robot_obs,
            n_obstacle_obs=a.n_obstacle_obs,
            collision_mode=a.collision_mode,
            route=a.route,
            stagger=a.stagger,
            hyperparams=dict(a.hp),
            lr_schedule=a.lr_schedule,
            eval_freq=a.eval_freq,
            n_eval_episodes=a.n_eval_episodes,
            checkpoint_freq=a.checkpoint_freq,
            max_minutes=a.max_minutes,
            device=a.device,
            n_threads=a.threads,
            check_distributions=a.check_distributions,
            fused_optimizer=a.fused_optimizer,
            lean_update=a.lean_update,
            lean_rollouts=a.lean_rollouts,
            fast_update=a.fast_update,
            numpy_rollouts=a.numpy_rollouts,
            bc_agent=a.bc_agent,
            bc_episodes=a.bc_episodes,
            bc_epochs=a.bc_epochs,
            bc_dagger_rounds=a.bc_dagger_rounds,
            bc_dagger_episodes=a.bc_dagger_episodes,
            bc_batch_size=a.bc_batch_size,
            bc_learning_rate=a.bc_learning_rate,
            bc_log_std=a.bc_log_std,
            bc_critic=a.bc_critic,
            bc_val_fraction=a.bc_val_fraction,
            progress_bar=progress_bar,
            verbose=a.verbose,
        )
        if a.eval_episodes < 0:
            raise ValueError(f"--eval-episodes must be >= 0, got {a.eval_episodes}")
        if a.eval_episodes and len(config.scenarios) > 1:
            raise ValueError(
                "--eval-episodes evaluates one scenario; for several use scripts/evaluate.py "
                "--suite VERSION:SPLIT --model PATH"
            )
        check_output_dir(config.out)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    from agents.rl.train import train

    scenarios = config.scenarios
    print(
        f"training {config.name}: {config.timesteps} timesteps, {config.n_envs} env copies"
        + (f" of each of {len(scenarios)} scenarios" if len(scenarios) > 1 else "")
        + f", reward={config.reward}, randomize={config.randomize}, route={config.route}"
    )
    if config.algo == "ppo":
        n_rob = sum(sc.n_robots for sc in scenarios)
        rollout = config.n_envs * n_rob * int(config.algo_kwargs["n_steps"])
        if config.timesteps % rollout:
            print(
                f"note: PPO learns from whole rollouts of {rollout} timesteps; the last "
                f"{config.timesteps % rollout} of {config.timesteps} are collected but not "
                "learned from"
            )
    result = train(config)
    if config.bc_agent is not None:
        bc = json.loads(model_paths(result.model_path)[2].read_text())["bc"]
        fit = bc["fit"]
        print(
            f"warm start from {bc['agent']}: {bc['episodes']} episodes, {bc['samples']} samples "
            f"in {bc['demo_seconds']:.1f} s; held-out action MSE {fit['action_mse_before']:.4g} "
            f"-> {fit['action_mse_after']:.4g} (m/s)^2, value MSE {fit['value_mse_before']:.4g} "
            f"-> {fit['value_mse_after']:.4g}; log_std {fit['log_std']}; "
            f"{bc['seconds']:.1f} s in all"
            + (f"; evaluation: settled RMSE {bc['eval']['steady_rmse']:.4f} m, collision rate "
               f"{bc['eval']['collision_rate']:.0%}" if "eval" in bc else "")
        )
    if result.interrupted:
        print(
            f"interrupted by {result.interrupted} after {result.timesteps} timesteps: saved "
            f"{result.model_path}",
            file=sys.stderr,
        )
        import signal

        return 128 + int(getattr(signal, result.interrupted))
    print(
        f"saved {result.model_path}"
        + (f" (+ {result.vecnormalize_path.name})" if result.vecnormalize_path else "")
    )
    print(f"run folder {result.run_dir} (learning_curve.png, progress.csv, TensorBoard)")
    print(
        f"training throughput: {result.steps_per_second:.0f} env steps/s "
        f"(SB3 timesteps, one per robot) = {result.env_steps_per_second:.0f} parallel-env "
        f"steps/s; {result.timesteps} timesteps in {result.wall_time:.1f} s"
    )

    if a.eval_episodes > 0:
        import agents
        from agents.rl.evaluation import rollout, summarize

        ctrl = agents.make(config.algo, scenarios[0], model=str(result.model_path))
        seeds = range(a.eval_episodes)
        for label, opts in (("nominal start", {}), ("randomized start", config.reset_options)):
            if label == "randomized start" and not opts:
                continue
            s = summarize(rollout(ctrl, scenarios[0], seeds, reset_options=opts))
            print(
                f"evaluation ({label}, {s['episodes']} episodes): "
                f"steady-state RMSE {s['steady_rmse']:.4f} m, "
                f"collision rate {s['collision_rate']:.0%}, "
                f"min robot distance {s['min_robot_distance']:.3f} m, "
                f"min obstacle clearance {s['min_obstacle_clearance']:.3f} m"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
