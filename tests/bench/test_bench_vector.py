"""Smoke run of ``scripts/benchmark.py vector``: it runs and prints its table (no timing checks)."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import _bench_vector  # noqa: E402


def test_vector_benchmark_smoke(capsys):
    argv = ["--num-envs", "1,3", "--seconds", "0.01", "--repeats", "1", "--no-ppo"]
    try:
        import vmas  # noqa: F401
    except ImportError:
        argv.append("--no-vmas")
    assert _bench_vector.main(argv) == 0
    out = capsys.readouterr().out
    assert "robotenv vector" in out and "single parallel env" in out
    rows = [line.split() for line in out.splitlines() if line.strip().startswith(("1 ", "3 "))]
    assert [r[0] for r in rows] == ["1", "3"]


@pytest.mark.parametrize("bad", [["--num-envs", "0"], ["--num-envs", "a,b"], ["--seconds", "0"]])
def test_vector_benchmark_rejects_bad_arguments(bad):
    with pytest.raises(SystemExit) as exc:
        _bench_vector.main(bad)
    assert exc.value.code == 2


@pytest.mark.slow
def test_vector_benchmark_ppo_section(capsys):
    pytest.importorskip("stable_baselines3")
    argv = ["--num-envs", "1", "--seconds", "0.01", "--repeats", "1", "--no-vmas",
            "--ppo-timesteps", "4096", "--ppo-repeats", "1", "--ppo-wide", "1"]
    assert _bench_vector.main(argv) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.strip().startswith("route ")]
    assert len(rows) == 4 and "checks on" in rows[0] and "route vector" in rows[3]
    assert all("rollouts" in r and "updates" in r for r in rows)


def test_vector_benchmark_rejects_a_baseline_without_agents(tmp_path):
    with pytest.raises(SystemExit) as exc:
        _bench_vector.main(["--no-vmas", "--ppo-baseline", str(tmp_path)])
    assert exc.value.code == 2
