"""Command-line values that used to slip through: each is now one line and exit 2, before any
episode or output folder.

Before: ``--max-episodes 0`` meant the default 1000; ``--agent mopso`` on a one-robot scenario
ran and failed every episode (exit 1); ``--start-noise 1e300`` (both CLIs) and ``--reset-noise
start=1e300`` passed the checks and failed every episode.
"""

import pytest

from harness import paper
from harness.cli import main

BASE = ["--steps", "3", "--quiet", "--no-figures"]


def _code(run, argv) -> int:
    """The exit code, whether ``run`` returns it or exits (``parser.error``)."""
    try:
        return run(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("argv,match", [
    (["--agent", "tracker", "--max-episodes", "0"], "--max-episodes must be >= 1, got 0"),
    (["--agent", "tracker", "--suite", "v1:train:0", "--max-episodes", "0"],
     "--max-episodes must be >= 1, got 0"),
    (["--agent", "mopso", "--scenario", "single"],
     "agent 'mopso' cannot run on scenario 'single': mopso needs a scenario with >= 2 robots"),
    (["--agent", "tracker", "mopso:paper", "--scenario", "single"],
     "agent 'mopso:paper' cannot run on scenario 'single'"),
    (["--agent", "tracker", "--start-noise", "1e300"],
     r"--start-noise must be a number >= 0 (at most 1e+06), got 1e+300"),
    (["--agent", "tracker", "--reset-noise", "start=1e300"],
     "start_noise='1e300': must be a finite number >= 0 (at most 1e+06)"),
    (["--agent", "tracker", "--sweep", "obs_noise=0,1e300"],
     "obs_noise='1e300': must be a number in [0, 1e+06]"),
])
def test_bad_values_stop_before_any_episode(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    assert _code(main, argv + BASE + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err, err
    assert not out.exists()


@pytest.mark.parametrize("argv,match", [
    (["--agents", "mopso:paper", "--scenario", "single"],
     "agent 'mopso:paper' cannot run on scenario 'single'"),
    (["--agents", "tracker", "--start-noise", "1e300"],
     "Situations.start_noise must be a finite number >= 0 (at most 1e+06), got 1e+300"),
])
def test_paper_cli_bad_values(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    assert _code(paper.main, argv + ["--seeds", "11", "--steps", "3", "--quiet", "--workers",
                                     "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err, err
    assert not out.exists()


@pytest.mark.parametrize("cli", ["evaluate", "paper"])
def test_empty_or_too_long_out(tmp_path, capsys, monkeypatch, cli):
    """``--out ""`` wrote to results/<timestamp> (evaluate.py) or into the current folder
    (reproduce_paper.py, Path("") is "."); a name longer than the file system allows raised
    OSError with a traceback."""
    monkeypatch.chdir(tmp_path)
    run = main if cli == "evaluate" else paper.main
    extra = (["--agent", "tracker", *BASE] if cli == "evaluate" else
             ["--agents", "tracker", "--seeds", "11", "--steps", "2", "--quiet"])
    for out, match in (("", "error: --out '' is empty; give a folder path"),
                       (str(tmp_path / ("x" * 300)), "cannot be used: File name too long")):
        assert _code(run, extra + ["--out", out]) == 2
        err = capsys.readouterr().err.strip()
        assert match in err and "\n" not in err, err
    assert list(tmp_path.iterdir()) == []
