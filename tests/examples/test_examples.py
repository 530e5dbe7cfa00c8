"""The scripts in examples/ run on a small budget (as a user would start them)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(script: str, *args: str, tmp_path: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), "--out", str(tmp_path / "out"), *args],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_own_controller(tmp_path):
    text = _run("own_controller.py", "--steps", "30", "--seeds", "1", tmp_path=tmp_path)
    rows = [ln for ln in text.splitlines() if ln.startswith("| pursuit") or ln.startswith("| pso")]
    assert len(rows) == 2, text


def test_robustness_sweep(tmp_path):
    text = _run("robustness_sweep.py", "--steps", "30", "--seeds", "1", "--levels", "0", "0.05",
                "--agents", "pso", tmp_path=tmp_path)
    rows = [ln for ln in text.splitlines() if ln.startswith("| 0")]
    assert [r.split(" | ")[0] for r in rows] == ["| 0", "| 0.05"], text


def test_example_scenario_file_is_commented_and_moving():
    from robotenv import load_scenario

    path = ROOT / "examples" / "scenario.toml"
    sc = load_scenario(path)
    assert any(not o.is_static for o in sc.obstacles) and sc.disturbances.active
    assert path.read_text() == sc.to_toml(comments=True)  # the file is what save() writes


@pytest.mark.slow
def test_train_ppo(tmp_path):
    pytest.importorskip("stable_baselines3")
    text = _run("train_ppo.py", "--timesteps", "1024", "--steps", "30", "--seeds", "1",
                tmp_path=tmp_path)
    agents = [ln.split(" | ")[0] for ln in text.splitlines()
              if ln.startswith("| ") and not ln.startswith("| agent")]
    assert agents == ["| ppo", "| pso", "| mopso", "| ws"], text
