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


@pytest.mark.parametrize(
    "bad",
    [["--num-envs", "0"], ["--num-envs", "a,b"], ["--seconds", "0"], ["--ppo-threads", "0"],
     ["--ppo-threads", "1,x"], ["--ppo-threads", "1,1"], ["--ppo-threads", ""],
     ["--ppo-rows", "some"]],
)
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
    assert len(rows) == 8 and "checks on" in rows[0] and "route vector" in rows[6]
    assert "fast update" in rows[6] and "(default)" in rows[6] and "NumPy" in rows[7]
    assert all("rollouts" in r and "updates" in r for r in rows)


def test_vector_benchmark_rejects_a_baseline_without_agents(tmp_path):
    with pytest.raises(SystemExit) as exc:
        _bench_vector.main(["--no-vmas", "--ppo-baseline", str(tmp_path)])
    assert exc.value.code == 2


@pytest.mark.slow
def test_vector_benchmark_ppo_threads_and_default_rows(capsys):
    pytest.importorskip("stable_baselines3")
    argv = ["--num-envs", "1", "--seconds", "0.01", "--repeats", "1", "--no-vmas",
            "--ppo-timesteps", "4096", "--ppo-repeats", "1", "--ppo-wide", "16",
            "--ppo-rows", "default", "--ppo-threads", "1,2"]
    assert _bench_vector.main(argv) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.strip().startswith("route ")]
    # the lean update, the default and the wide default, on 1 and on 2 threads, then 2
    # against 1
    assert len(rows) == 12
    for first in (0, 4):
        assert "n_envs=4, n_steps=512" in rows[first] and "lean update" in rows[first]
        assert "n_envs=4, n_steps=512" in rows[first + 1] and "(default)" in rows[first + 1]
        assert "n_envs=4, n_steps=512" in rows[first + 2] and "NumPy" in rows[first + 2]
        assert "n_envs=64, n_steps=32" in rows[first + 3] and "fast update" in rows[first + 3]
    assert all("CPU" in r for r in rows)
    assert all("2 vs 1 threads" in r for r in rows[8:])
    assert "torch on 1 thread(s):" in out and "torch on 2 thread(s):" in out
