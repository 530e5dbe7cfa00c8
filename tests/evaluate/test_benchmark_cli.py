"""scripts/benchmark.py: a smoke run of every target with the installed versions, and its errors.

The smoke runs are what makes dependency drift (a renamed MPE2 env, a changed pymoo API...)
fail in CI instead of in a user's hands; they check that each target runs and prints its table,
never its figures.
"""

import importlib.util
import os
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "scripts"
sys.path.insert(0, str(SCRIPTS))

import _bench_env  # noqa: E402
import benchmark  # noqa: E402
from _bench_cli import UserError  # noqa: E402

# a line of each target's table (a target added to TARGETS without one here is still run)
TABLE = {
    "env": "steps/s",
    "vector": "robotenv vector",
    "optim": "us/iter",
    "mpc": "Controller time per env step",
}
NEEDS = {"env": ["mpe2"], "optim": ["pymoo", "pyswarms"]}


def _bench(*args, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, str(SCRIPTS / "benchmark.py"), *args],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=timeout,
    )


@pytest.mark.parametrize("target", list(benchmark.TARGETS))
def test_smoke_run_of_every_target(target):
    missing = [m for m in NEEDS.get(target, []) if importlib.util.find_spec(m) is None]
    if missing:
        pytest.skip(f"{missing} not installed (the bench extra)")
    res = _bench(target, "--smoke")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    assert TABLE.get(target, "") in res.stdout
    assert len(res.stdout.splitlines()) >= 3


def test_env_target_names_the_mpe2_env_it_used():
    if importlib.util.find_spec("mpe2") is None:
        pytest.skip("mpe2 not installed")
    name, module = _bench_env.simple_spread()
    assert name in ("simple_spread_v4", "simple_spread_v3")
    assert hasattr(module, "parallel_env")


def test_missing_or_renamed_mpe2_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "mpe2", None)  # import mpe2 -> ImportError
    with pytest.raises(UserError, match=r'mpe2 is not installed: pip install "robotenv\[bench\]"'):
        _bench_env.simple_spread()
    fake = types.ModuleType("mpe2")
    fake.__path__ = []  # a package without either env
    fake.__version__ = "9.0"
    monkeypatch.setitem(sys.modules, "mpe2", fake)
    for name in ("mpe2.simple_spread_v4", "mpe2.simple_spread_v3"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    with pytest.raises(UserError, match="mpe2 9.0 has neither simple_spread_v4 nor simple_spread"):
        _bench_env.simple_spread()


@pytest.mark.parametrize(
    "args, message",
    [
        ([], r"benchmark.py: error: give a target first \(env, vector, optim, mpc or all\)"),
        (["nope"], r"benchmark.py: error: unknown benchmark 'nope'; choose from env, vector, "
                   r"optim, mpc"),
        (["env", "--steps", "0"], r"benchmark.py env: error: argument --steps: expected an "
                                  r"integer >= 1, got 0"),
        (["env", "--agents", "7"], r"benchmark.py env: error: argument --agents: invalid choice"),
        (["env", "--bogus"], r"benchmark.py env: error: unrecognized arguments: --bogus"),
        (["optim", "--budgets", "150"], r"benchmark.py optim: error: --budgets must be "
                                        r"multiples of 100 and >= 200, got \[150\]"),
        (["optim", "--quick", "--smoke"], r"argument --smoke: not allowed with argument --quick"),
        (["mpc", "--seed", "-1"], r"benchmark.py mpc: error: argument --seed: expected an "
                                  r"integer >= 0, got -1"),
        (["mpc", "--scenario", "nope"], r"benchmark.py mpc: error: --scenario 'nope': unknown "
                                        r"scenario 'nope'"),
        (["mpc", "--controllers", "pso,foo"], r"--controllers: unknown \['foo'\]"),
    ],
)
def test_user_errors_are_one_line_exit_2(args, message):
    res = _bench(*args, timeout=120)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    assert re.search(message, lines[0]), lines[0]


@pytest.mark.parametrize("target", ["--help", *benchmark.TARGETS])
def test_help_of_every_target(target):
    args = [target] if target == "--help" else [target, "--help"]
    res = _bench(*args, timeout=120)
    assert res.returncode == 0 and res.stderr == ""
    assert "--smoke" in res.stdout


def test_env_reference_comparison_skips_a_commit_not_in_the_clone(capsys):
    assert _bench_env.compare_to_reference("0" * 40, "paper", 10, 1, 1) == 0
    out = capsys.readouterr().out
    assert "skipped:" in out and "not in this clone" in out or "not a git checkout" in out \
        or "git is not installed" in out


def test_mpc_suite_scaling_smoke():
    res = _bench("mpc", "--suite", "v1:train:6,5", "--controllers", "mopso", "--smoke")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Controller time per robot per env step" in res.stdout
    assert "6 robots / 2 robots" in res.stdout and "MOPSO-NMPC's longest step" in res.stdout


def test_mpc_suite_bad_spec_is_one_line():
    res = _bench("mpc", "--suite", "v1:nope", "--smoke", timeout=120)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_env_instruction_count_is_skipped_with_a_note_without_valgrind(monkeypatch, capsys):
    monkeypatch.setattr(_bench_env.shutil, "which", lambda name: None)
    assert _bench_env.compare_instructions("303c608", "paper", 10, 5) == 0
    out = capsys.readouterr().out
    assert "skipped: valgrind (with callgrind_control) is not installed" in out


@pytest.mark.slow
def test_mpc_suite_smoke_prints_wall_and_cpu_step_times():
    res = _bench("mpc", "--suite", "v1:train", "--smoke", "--controllers", "mopso")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "wall time against the CPU time of the thread" in res.stdout
    m = re.search(r"MOPSO-NMPC's longest step: ([\d.]+) ms wall .* CPU ([\d.]+) ms", res.stdout)
    assert m is not None, res.stdout[-2000:]
    assert float(m.group(2)) > 0.0
