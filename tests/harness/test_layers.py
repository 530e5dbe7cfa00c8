"""The floors: robotenv imports nothing from agents or harness; the harness stands on both."""

import ast
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import agents
import agents.reference.tracker
from harness.cli import main
from robotenv.scenario import get_scenario

ROOT = Path(__file__).resolve().parents[2]


def test_importing_robotenv_loads_neither_agents_nor_harness():
    code = (
        "import sys, robotenv, robotenv.metrics, robotenv.io, robotenv.rendering, "
        "robotenv.env, robotenv.scenario\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('agents', 'harness'))\n"
        "print(bad)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, check=True)
    assert res.stdout.strip() == "[]"


def test_robotenv_source_never_imports_agents_or_harness():
    offenders = []
    for path in sorted((ROOT / "robotenv").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [f"{path.relative_to(ROOT)}:{node.lineno} imports {n}" for n in names
                          if n.split(".")[0] in ("agents", "harness")]
    assert not offenders
    assert not (ROOT / "robotenv" / "evaluate.py").exists()


class FakeRL(agents.reference.tracker.KanayamaTracker):
    """Stands in for an RL policy: takes ``model=`` like one, acts as the tracker."""

    def __init__(self, scenario=None, *, model=None, seed=None):
        super().__init__(scenario)
        self.model = model


@pytest.fixture
def fake_model(tmp_path, monkeypatch):
    monkeypatch.setitem(agents._REGISTRY, "ppo", f"{__name__}:FakeRL")
    path = tmp_path / "m.zip"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", "{}")
    sc = get_scenario("paper-fast").replace(name="trained-here", max_steps=9)
    (tmp_path / "m.json").write_text(json.dumps({"scenario": sc.to_dict()}))
    return path


def test_rl_model_runs_on_the_scenario_it_was_trained_on(fake_model, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["--agent", "ppo", "--model", str(fake_model), "--out", str(out), "--quiet",
                 "--no-figures", "--json"]) == 0
    cap = capsys.readouterr()
    summary = json.loads(cap.out)
    assert summary["scenario"] == "trained-here" and summary["steps"] == 9
    assert "warning" not in cap.err


def test_rl_model_on_another_scenario_warns_once(fake_model, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["--agent", "ppo", "--model", str(fake_model), "--scenario", "paper-fast",
                 "--steps", "5", "--out", str(out), "--quiet", "--no-figures", "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["scenario"] == "paper-fast"
    warnings = [ln for ln in cap.err.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and "'trained-here'" in warnings[0] and "'paper-fast'" in warnings[0]


def test_a_model_that_fails_to_load_is_one_line_before_any_episode(tmp_path, monkeypatch,
                                                                   capsys):
    path = tmp_path / "m.zip"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", "{}")  # a zip, but not a model SB3 can load
    ran = []
    monkeypatch.setattr("harness.runner.run_episode", lambda *a, **k: ran.append(1))
    pytest.importorskip("stable_baselines3")
    with pytest.raises(SystemExit) as exc:
        main(["--agent", "ppo", "--model", str(path), "--scenario", "paper-fast",
              "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and not ran
    err = capsys.readouterr().err.strip()
    assert "cannot be loaded" in err and "\n" not in err and "Traceback" not in err


def test_storage_report_and_figures_need_no_controllers():
    """Reading, summarizing and drawing recorded episodes never imports the agents."""
    code = (
        "import sys, harness.storage, harness.report, harness.figures, harness.evaluation, "
        "harness.criteria, harness.suite_report, harness.robustness, harness.suite_eval\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'agents'))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, check=True)
    assert res.stdout.strip() == "[]"


def test_console_script_points_at_the_harness():
    import importlib

    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    target = meta["project"]["scripts"]["robotenv-evaluate"]
    assert target == "harness.cli:main"
    module, attr = target.split(":")
    assert callable(getattr(importlib.import_module(module), attr))
    assert "harness*" in meta["tool"]["setuptools"]["packages"]["find"]["include"]
