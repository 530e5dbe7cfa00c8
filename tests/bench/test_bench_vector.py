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
