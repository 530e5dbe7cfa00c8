"""A short training run that saves, reloads and evaluates through ``agents.make``."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import agents  # noqa: E402
import robotenv  # noqa: E402
from agents.rl.evaluation import rollout, summarize  # noqa: E402
from agents.rl.train import TrainConfig, plot_learning_curve, train  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "scripts"


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("models")
    config = TrainConfig(
        algo="ppo",
        scenario="paper-fast",
        timesteps=4096,
        n_envs=2,
        eval_freq=2048,
        n_eval_episodes=2,
        checkpoint_freq=2048,
        out=str(out),
        progress_bar=False,
        hyperparams={"n_steps": 256, "batch_size": 256, "n_epochs": 2},
    )
    return config, train(config)


def test_outputs_beside_the_model(ppo_run):
    config, res = ppo_run
    assert res.model_path.name == "ppo_paper-fast_s0.zip" and res.model_path.is_file()
    assert res.vecnormalize_path.name == "ppo_paper-fast_s0.vecnormalize.pkl"
    assert res.vecnormalize_path.is_file()
    meta = json.loads(res.model_path.with_suffix(".json").read_text())
    assert meta["config"]["algo"] == "ppo" and meta["config"]["seed"] == 0
    assert meta["config"]["algo_kwargs"]["n_steps"] == 256
    assert meta["versions"]["stable-baselines3"] and meta["versions"]["torch"]
    assert meta["scenario"]["name"] == "paper-fast"
    assert res.timesteps >= config.timesteps and res.steps_per_second > 0
    run = res.run_dir
    assert (run / "progress.csv").is_file() and (run / "monitor.csv").is_file()
    assert list(run.glob("events.out.tfevents.*")), "no TensorBoard file"
    assert (run / "learning_curve.png").stat().st_size > 0
    assert res.best_model_path and res.best_model_path.is_file()
    assert (run / "best" / "best_model.vecnormalize.pkl").is_file()
    assert len(list((run / "checkpoints").glob("*.zip"))) == 2
    header = (run / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("rollout/ep_rew_mean", "eval/mean_reward", "eval/steady_rmse"):
        assert key in header
    assert any(k.startswith("rollout/tracking_rmse") for k in header)


def test_saved_model_is_a_controller(ppo_run):
    _, res = ppo_run
    ctrl = agents.make("ppo", "paper-fast", model=str(res.model_path), seed=0)
    assert ctrl.vecnormalize_path == res.vecnormalize_path
    env = robotenv.parallel_env(scenario="paper-fast", max_cycles=30)
    obs, infos = env.reset(seed=0)
    ctrl.reset(seed=0)
    while env.agents:
        actions = ctrl.act(obs, infos)
        assert set(actions) == set(env.possible_agents)
        for a in actions.values():
            assert a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 0.7)
        again = ctrl.act(obs, infos)  # deterministic
        for k in actions:
            np.testing.assert_array_equal(actions[k], again[k])
        assert ctrl.last_result.solve_time > 0
        assert ctrl.last_result.actions.shape == (2, 2)
        assert ctrl.last_result.extra["raw_actions"].shape == (2, 2)
        obs, _, _, _, infos = env.step(actions)


def test_model_path_without_suffix_and_best_model(ppo_run):
    _, res = ppo_run
    ctrl = agents.make("ppo", "paper-fast", model=str(res.model_path.with_suffix("")))
    assert ctrl.model_path == res.model_path
    best = agents.make("ppo", "paper-fast", model=str(res.best_model_path))
    assert best.vecnormalize_path is not None
    ckpt = sorted((res.run_dir / "checkpoints").glob("*_steps.zip"))[0]
    ctrl = agents.make("ppo", "paper-fast", model=str(ckpt))
    assert ctrl.vecnormalize_path is not None and "vecnormalize" in ctrl.vecnormalize_path.name


def test_quick_rollout_metrics(ppo_run):
    _, res = ppo_run
    ctrl = agents.make("ppo", "paper-fast", model=str(res.model_path))
    eps = rollout(ctrl, "paper-fast", [0, 1], reset_options={"start_noise": 0.05})
    s = summarize(eps)
    assert s["episodes"] == 2 and 0 <= s["collision_rate"] <= 1
    assert all(1 <= e.steps <= 314 for e in eps)


def test_missing_or_mismatched_model_fails_clearly(ppo_run, tmp_path):
    _, res = ppo_run
    with pytest.raises(ValueError, match="needs model="):
        agents.make("ppo", "paper-fast")
    with pytest.raises(FileNotFoundError, match="train_rl.py"):
        agents.make("ppo", "paper-fast", model=str(tmp_path / "nothing.zip"))
    with pytest.raises(ValueError, match="observations of shape"):
        agents.make("ppo", "single", model=str(res.model_path))
    with pytest.raises((TypeError, ValueError), match="determinstic"):
        agents.make("ppo", "paper-fast", model=str(res.model_path), determinstic=False)


def test_learning_curve_needs_logged_rows(tmp_path):
    csv = tmp_path / "progress.csv"
    csv.write_text("time/total_timesteps,rollout/ep_rew_mean\n")
    with pytest.raises(ValueError, match="no logged row"):
        plot_learning_curve(csv, tmp_path / "x.png")
    csv.write_text("time/total_timesteps,rollout/ep_rew_mean\n100,1.0\n200,2.0\n")
    assert plot_learning_curve(csv, tmp_path / "x.png").stat().st_size > 0


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"algo": "dqn"}, "algo"),
        ({"timesteps": 0}, "timesteps"),
        ({"scenario": "nowhere"}, "unknown scenario"),
        ({"phase_noise": -1.0}, "phase_noise"),
        ({"reward": "sparse"}, "reward"),
    ],
)
def test_bad_config(changes, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**changes)


def test_sac_trains_and_loads(tmp_path):
    config = TrainConfig(
        algo="sac",
        scenario="paper-fast",
        timesteps=400,
        n_envs=1,
        eval_freq=0,
        checkpoint_freq=0,
        out=str(tmp_path),
        progress_bar=False,
        hyperparams={"learning_starts": 200, "batch_size": 64, "buffer_size": 1000},
    )
    res = train(config)
    ctrl = agents.make("sac", "paper-fast", model=str(res.model_path))
    env = robotenv.parallel_env(scenario="paper-fast")
    obs, infos = env.reset(seed=0)
    actions = ctrl.act(obs, infos)
    assert all(np.all(np.abs(a) <= 0.7) for a in actions.values())


def _run(args, **kw):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=ROOT, env=env, **kw
    )


def test_train_script_prints_throughput(tmp_path):
    r = _run(
        [
            str(SCRIPTS / "train_rl.py"),
            "--timesteps",
            "1024",
            "--n-envs",
            "1",
            "--out",
            str(tmp_path),
            "--eval-freq",
            "0",
            "--checkpoint-freq",
            "0",
            "--no-progress-bar",
            "--hp",
            "n_steps=512",
            "--hp",
            "n_epochs=1",
            "--eval-episodes",
            "1",
        ],
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "training throughput:" in r.stdout and "env steps/s" in r.stdout
    assert "steady-state RMSE" in r.stdout
    assert (tmp_path / "ppo_paper-fast_s0.zip").is_file()


def test_evaluate_script_runs_the_saved_model(ppo_run, tmp_path):
    script = SCRIPTS / "evaluate.py"
    if not script.is_file():
        pytest.skip("scripts/evaluate.py does not exist yet")
    help_text = _run([str(script), "--help"], timeout=120).stdout
    if "--agent" not in help_text or "--model" not in help_text:
        pytest.skip("scripts/evaluate.py has no --agent/--model options yet")
    _, res = ppo_run
    args = [str(script), "--agent", "ppo", "--model", str(res.model_path), "--seeds", "0"]
    for flag, extra in (
        ("--scenario", ["paper-fast"]),
        ("--out", [str(tmp_path / "eval")]),
        ("--no-figures", []),
        ("--json", []),
    ):
        if flag in help_text:
            args += [flag, *extra]
    r = _run(args, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    if "--json" in help_text:
        summary = json.loads(r.stdout)
        ppo = summary["agents"]["ppo"]
        assert ppo["episodes"] == 1 and ppo["rmse_settled_m"] > 0
        # the controller requests only feasible actions (projected like the env does)
        assert ppo["constraint_violations"] == 0


@pytest.mark.slow
def test_ppo_learns_to_track(tmp_path):
    """A few minutes of PPO: the tracking error falls well below the start.

    At the former learning rate 3e-4: the default 1e-4 was chosen for 15-minute runs (about
    10M timesteps, docs/rl.md) and, annealed to 0 over only 300k timesteps, stays at 0.72 m.
    """
    config = TrainConfig(
        timesteps=300_000, out=str(tmp_path), eval_freq=0, checkpoint_freq=0, progress_bar=False,
        hyperparams={"learning_rate": 3e-4},
    )
    res = train(config)
    ctrl = agents.make("ppo", "paper-fast", model=str(res.model_path))
    s = summarize(rollout(ctrl, "paper-fast", range(4), reset_options=config.reset_options))
    assert s["steady_rmse"] < 0.5  # an untrained policy is at about 1.1 m


def test_wall_time_limit_stops_and_saves(tmp_path):
    config = TrainConfig(
        timesteps=10_000_000,
        max_minutes=0.02,
        n_envs=1,
        out=str(tmp_path),
        eval_freq=0,
        checkpoint_freq=0,
        progress_bar=False,
    )
    res = train(config)
    assert res.timesteps < config.timesteps and res.model_path.is_file()
    assert res.wall_time < 30


def test_distribution_checks_change_no_number(tmp_path):
    """Training with torch.distributions' checks off (the default) gives the same model."""
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    from agents.rl.train import distribution_checks

    before = torch.distributions.Distribution._validate_args
    params = []
    for checks in (True, False):
        config = TrainConfig(
            timesteps=256,
            n_envs=1,
            out=str(tmp_path / str(checks)),
            eval_freq=0,
            checkpoint_freq=0,
            progress_bar=False,
            check_distributions=checks,
            hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 2},
        )
        res = train(config)
        assert torch.distributions.Distribution._validate_args == before  # restored
        params.append(PPO.load(str(res.model_path)).policy.state_dict())
    assert params[0].keys() == params[1].keys()
    for key in params[0]:
        assert torch.equal(params[0][key], params[1][key]), key
    with distribution_checks(False):
        assert torch.distributions.Distribution._validate_args is False
    assert torch.distributions.Distribution._validate_args == before
    with pytest.raises(ValueError, match="check_distributions"):
        TrainConfig(check_distributions=1)


def test_fused_optimizer_is_the_same_update_to_rounding(tmp_path):
    """PPO's fused Adam (the default) keeps SB3's settings and ends near the per-tensor loop."""
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    params, groups = [], []
    for fused in (True, False):
        config = TrainConfig(
            timesteps=256,
            n_envs=1,
            out=str(tmp_path / str(fused)),
            eval_freq=0,
            checkpoint_freq=0,
            progress_bar=False,
            fused_optimizer=fused,
            lr_schedule="constant",
            hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 2},
        )
        model = PPO.load(str(train(config).model_path))
        params.append(model.policy.state_dict())
        groups.append(model.policy.optimizer.param_groups[0])
    if tuple(int(v) for v in torch.__version__.split(".")[:2]) >= (2, 4):
        assert groups[0]["fused"] is True
    assert not groups[1]["fused"]
    same = {"lr", "betas", "eps", "weight_decay", "amsgrad", "maximize"}
    assert {k: groups[0][k] for k in same} == {k: groups[1][k] for k in same}
    assert groups[0]["eps"] == 1e-5  # SB3's PPO setting, kept
    assert params[0].keys() == params[1].keys()
    for key in params[0]:
        torch.testing.assert_close(params[0][key], params[1][key], rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="fused_optimizer"):
        TrainConfig(fused_optimizer="yes")


def test_linear_schedule_ends_at_the_first_limit(monkeypatch):
    """The linear rate follows the timestep progress, or the wall-time limit if that is nearer."""
    import agents.rl.train as tr

    now = [100.0]
    monkeypatch.setattr(tr.time, "perf_counter", lambda: now[0])
    s = tr.LinearSchedule(1e-3, seconds=10.0)
    assert s(0.5) == pytest.approx(5e-4)  # clock not started: timesteps only
    s.start_clock()
    now[0] = 102.0
    assert s(0.9) == pytest.approx(8e-4)  # 20 % of the wall time gone
    assert s(0.5) == pytest.approx(5e-4)  # timesteps further along
    now[0] = 120.0
    assert s(0.9) == 0.0
    assert tr.LinearSchedule(1e-3)(0.25) == pytest.approx(2.5e-4)
