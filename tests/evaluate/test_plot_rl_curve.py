"""scripts/plot_rl_curve.py: evaluations placed at the training's wall time; the PNG is written."""

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import plot_rl_curve  # noqa: E402


def _progress(path: Path) -> Path:
    keys = ["time/total_timesteps", "time/time_elapsed", "eval/steady_rmse", "eval/collision_rate"]
    rows = [
        {"time/total_timesteps": 100, "time/time_elapsed": 60},
        {"time/total_timesteps": 200, "eval/steady_rmse": 0.5, "eval/collision_rate": 0.2},
        {"time/total_timesteps": 300, "time/time_elapsed": 180},
    ]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return path


def test_eval_rows_get_the_interpolated_wall_time(tmp_path):
    c = plot_rl_curve.eval_curve(_progress(tmp_path / "progress.csv"))
    np.testing.assert_allclose(c["minutes"], [2.0])  # 120 s between 60 s and 180 s
    np.testing.assert_allclose(c["steady_rmse"], [0.5])
    np.testing.assert_allclose(c["collision_rate"], [0.2])


def test_figure_with_mpc_levels(tmp_path):
    pytest.importorskip("matplotlib")
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps(
        {"agents": {"pso": {"rmse_settled_m": 0.1, "collisions": 0, "episodes": 20}}}
    ))
    out = tmp_path / "curve.png"
    rc = plot_rl_curve.main(
        ["--run", f"ppo={_progress(tmp_path / 'p.csv')}", "--mpc", str(summary), "--out", str(out)]
    )
    assert rc == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_figure_against_timesteps(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "curve.png"
    rc = plot_rl_curve.main(
        ["--run", f"ppo={_progress(tmp_path / 'p.csv')}", "--x", "timesteps", "--out", str(out)]
    )
    assert rc == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    c = plot_rl_curve.eval_curve(tmp_path / "p.csv")
    np.testing.assert_allclose(c["timesteps"], [200])


def test_bad_run_argument_exits_2(tmp_path):
    with pytest.raises(SystemExit) as exc:
        plot_rl_curve.main(["--run", "no-equals-sign", "--out", str(tmp_path / "x.png")])
    assert exc.value.code == 2


def test_a_warm_started_run_is_shifted_by_its_warm_start(tmp_path):
    run = tmp_path / "ppo_x_s0"
    run.mkdir()
    _progress(run / "progress.csv")
    bc = {"seconds": 30.0, "eval": {"steady_rmse": 0.3, "collision_rate": 1.0}}
    (tmp_path / "ppo_x_s0.json").write_text(json.dumps({"bc": bc}))
    c = plot_rl_curve.eval_curve(run / "progress.csv")
    np.testing.assert_allclose(c["minutes"], [0.5, 2.5])  # the clone, then PPO's 2 min + 0.5
    np.testing.assert_allclose(c["timesteps"], [0, 200])
    np.testing.assert_allclose(c["steady_rmse"], [0.3, 0.5])
    np.testing.assert_allclose(c["collision_rate"], [1.0, 0.2])
    (tmp_path / "ppo_x_s0.json").write_text(json.dumps({"bc": None}))
    np.testing.assert_allclose(plot_rl_curve.eval_curve(run / "progress.csv")["minutes"], [2.0])
