"""scripts/stress.py on a tiny case: the records hold the facts the driver promises."""

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import stress  # noqa: E402


def test_every_case_builds_or_is_refused_as_documented():
    refused = {}
    for case in stress.cases():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                a = case.build(np.random.default_rng([0, stress._index(case.name)]))
                b = case.build(np.random.default_rng([0, stress._index(case.name)]))
            except ValueError as exc:
                refused[case.name] = str(exc)
                continue
        assert a == b  # seeded: the same scenario every time
    assert sorted(refused) == ["drop-1", "in-obstacle", "on-top"]
    assert "overlap" in refused["on-top"] and "inside obstacle" in refused["in-obstacle"]
    sizes = {c.name: c.build(np.random.default_rng([0, stress._index(c.name)])).n_robots
             for c in stress.cases() if c.name in ("robots-1", "robots-12")}
    assert sizes == {"robots-1": 1, "robots-12": 12}


def test_tiny_run_records(tmp_path, capsys):
    recs = stress.run(["cycles-5", "on-top", "vector-1"], ["tracker"], seed=0, steps=3)
    by = {r.case: r for r in recs}
    assert by["cycles-5"].status == "ok" and by["cycles-5"].steps == 5  # max_cycles wins
    assert by["cycles-5"].n_robots == 3 and by["cycles-5"].bad_actions == 0
    assert by["cycles-5"].nonfinite == [] and by["cycles-5"].act_ms_max >= 0
    assert by["on-top"].status == "refused" and "overlap" in by["on-top"].message
    assert by["vector-1"].status == "ok" and by["vector-1"].steps == 3
    out = tmp_path / "s.json"
    assert stress.main(["--cases", "cycles-1", "--agents", "tracker", "--steps", "2",
                        "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [(r["case"], r["agent"], r["status"], r["steps"]) for r in rows] == [
        ("cycles-1", "tracker", "ok", 1)]
    table = capsys.readouterr().out
    assert table.startswith("| case | agent | status |")
    assert "| cycles-1 | tracker | ok | 1 |" in table


def test_an_exception_is_a_record_not_a_crash(monkeypatch):
    import agents.reference.tracker as tr

    def boom(self, observations, infos=None):
        raise RuntimeError("injected")

    monkeypatch.setattr(tr.KanayamaTracker, "act", boom)
    (rec,) = stress.run(["cycles-5"], ["tracker"], seed=0, steps=3)
    assert rec.status == "error" and rec.message.startswith("RuntimeError: injected (at ")


@pytest.mark.parametrize("argv", [["--cases", "bogus"], ["--agents", "nope"], ["--steps", "0"]])
def test_bad_usage(argv):
    with pytest.raises(SystemExit) as exc:
        stress.main(argv)
    assert exc.value.code == 2


def test_cases_round_trip_through_toml(tmp_path, capsys):
    from robotenv.scenario import load_scenario

    assert stress.main(["--toml", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "on-top: refused" in printed
    for case in stress.cases():
        p = tmp_path / f"{case.name}.toml"
        if case.name in ("on-top", "in-obstacle", "drop-1"):
            assert not p.exists()
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = case.build(np.random.default_rng([0, stress._index(case.name)]))
            if case.max_cycles is not None:
                sc = sc.replace(max_steps=case.max_cycles)
            assert load_scenario(p) == sc.replace(name=case.name)
