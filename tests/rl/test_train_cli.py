"""train_rl: user errors in one line (exit 2) before training, safe output paths, signals, steps."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import robotenv  # noqa: E402
from agents.rl.train import TrainConfig, TrainResult, safe_stem, train  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "train_rl.py"
sys.path.insert(0, str(SCRIPT.parent))

import train_rl  # noqa: E402

TINY = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}


@pytest.mark.parametrize(
    "args, match",
    [
        (["--seed", "-1"], "TrainConfig.seed must be an int >= 0"),
        (["--hp", "foo=1"], "unknown ppo hyperparameter 'foo'"),
        (["--hp", "learning_rate=-1"], r"hyperparams\['learning_rate'\] must be a number > 0"),
        (["--hp", "n_steps=0.5"], r"hyperparams\['n_steps'\] must be an int >= 1"),
        (["--hp", "seed=3"], "set by train itself"),
        (["--shaping-tracking", "nan"], "ShapedReward.tracking"),
        (["--device", "bogus"], "TrainConfig.device"),
        (["--eval-episodes", "-1"], "--eval-episodes"),
        (["--bc-agent", "nope"], "TrainConfig.bc_agent must be None or an agent name"),
        (["--bc-agent", "pso", "--algo", "td3"], "the warm start is for PPO"),
        (["--bc-agent", "pso", "--bc-dagger-rounds", "-1"], "TrainConfig.bc_dagger_rounds"),
        (["--bc-log-std", "9"], "TrainConfig.bc_log_std"),
        (["--timesteps", "0"], r"timesteps must be an int >= 1 \(>= 0 with bc_agent\)"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(args, match, tmp_path, capsys):
    out = tmp_path / "out"
    assert train_rl.main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ")
    assert re.search(match, err), err
    assert not out.exists()  # nothing written before the arguments are checked


def test_unwritable_out_is_one_line_and_exit_2(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert train_rl.main(["--out", str(blocker / "models")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "cannot write to" in err
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        assert train_rl.main(["--out", str(ro)]) == 2
        assert "cannot write to" in capsys.readouterr().err


def test_progress_bar_only_on_a_terminal_and_rollout_note(tmp_path, monkeypatch, capsys):
    seen = {}

    def fake_train(config):
        seen["config"] = config
        p = tmp_path / "m.zip"
        return TrainResult(p, None, tmp_path, None, 1.0, config.timesteps, 1.0, 0.5)

    monkeypatch.setattr("agents.rl.train.train", fake_train)
    argv = ["--out", str(tmp_path), "--timesteps", "5000", "--n-envs", "2"]
    assert train_rl.main(argv) == 0
    assert seen["config"].progress_bar is False  # pytest's stderr is not a terminal
    assert "note: PPO learns from whole rollouts of 2048 timesteps" in capsys.readouterr().out
    assert train_rl.main([*argv, "--progress-bar"]) == 0
    assert seen["config"].progress_bar is True


def test_scenario_name_cannot_leave_out(tmp_path):
    assert safe_stem("/../../x") == "_.._.._x" and safe_stem("..") == "scenario"
    sc = robotenv.get_scenario("paper-fast").replace(name="/../../x", max_steps=20)
    toml = tmp_path / "evil.toml"
    toml.write_text(sc.to_toml())
    out = tmp_path / "a" / "b" / "out"
    before = set(tmp_path.rglob("*"))
    config = TrainConfig(
        scenario=str(toml),
        timesteps=128,
        n_envs=1,
        out=str(out),
        eval_freq=0,
        checkpoint_freq=0,
        progress_bar=False,
        hyperparams=TINY,
    )
    res = train(config)
    new = set(tmp_path.rglob("*")) - before
    outside = [p for p in new if out not in p.parents and p != out and p not in out.parents]
    assert not outside, outside
    assert res.model_path.parent == out and res.model_path.name == "ppo__.._.._x_s0.zip"


@pytest.mark.parametrize("timesteps, updates", [(200, 1), (256, 2)])
def test_training_stops_at_the_requested_timesteps(tmp_path, timesteps, updates):
    """n_envs=1 of 2 robots, n_steps=64: rollouts of 128 timesteps, 2 per vector step."""
    config = TrainConfig(
        timesteps=timesteps,
        n_envs=1,
        out=str(tmp_path),
        eval_freq=0,
        checkpoint_freq=0,
        progress_bar=False,
        hyperparams={**TINY, "target_kl": None},
    )
    res = train(config)
    assert res.timesteps == timesteps  # not 256 of 200
    from stable_baselines3 import PPO

    assert PPO.load(res.model_path)._n_updates == updates  # whole rollouts only


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float) -> None:
    t0 = time.monotonic()
    while not path.exists():
        if proc.poll() is not None:
            pytest.fail(f"train_rl exited early: {proc.communicate()[1][-2000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail(f"{path} did not appear in {timeout} s")
        time.sleep(0.1)


@pytest.mark.parametrize(
    "sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)]
)
def test_signal_saves_model_and_statistics(tmp_path, sig):
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, str(SCRIPT), "--timesteps", "100000000", "--n-envs", "1"]
    cmd += ["--out", str(tmp_path), "--eval-freq", "0", "--checkpoint-freq", "0"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    # the run folder's monitor file is written after the signal handlers are in place
    _wait_for(tmp_path / "ppo_paper-fast_s0" / "monitor.csv", proc, timeout=180)
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 128 + int(sig), err[-2000:]
    assert f"interrupted by {sig.name}" in err
    assert (tmp_path / "ppo_paper-fast_s0.zip").is_file()
    assert (tmp_path / "ppo_paper-fast_s0.vecnormalize.pkl").is_file()
    meta = json.loads((tmp_path / "ppo_paper-fast_s0.json").read_text())
    assert meta["interrupted"] == sig.name and meta["timesteps"] < 100000000


def test_bc_flags_reach_the_config_and_the_summary(tmp_path, capsys):
    out = tmp_path / "out"
    rc = train_rl.main([
        "--timesteps", "0", "--bc-agent", "pso", "--bc-episodes", "1", "--bc-epochs", "1",
        "--bc-batch-size", "128", "--bc-learning-rate", "0.002", "--bc-log-std", "-2",
        "--no-bc-critic", "--bc-val-fraction", "0.5", "--eval-freq", "0", "--out", str(out),
        "--no-progress-bar",
    ])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "warm start from pso: 1 episodes, 628 samples" in printed
    meta = json.loads((out / "ppo_paper-fast_s0.json").read_text())
    c = meta["config"]
    assert (c["bc_agent"], c["bc_episodes"], c["bc_epochs"], c["bc_batch_size"]) == (
        "pso", 1, 1, 128)
    assert (c["bc_learning_rate"], c["bc_log_std"], c["bc_critic"], c["bc_val_fraction"]) == (
        0.002, -2.0, False, 0.5)
    assert meta["bc"]["fit"]["log_std"] == [-2.0, -2.0] and "eval" not in meta["bc"]
    assert train_rl.parse_args(["--bc-log-std", "residual"]).bc_log_std is None
    assert train_rl.parse_args([]).bc_log_std == -1.6
