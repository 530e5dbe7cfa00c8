"""Paired comparison of two evaluation runs (harness/compare.py, scripts/compare_runs.py)."""

import dataclasses
import json

import pytest

from harness.compare import compare_runs, format_markdown, main, run_episodes, sign_test
from harness.storage import OutputFolder
from tests.harness.test_suite_eval import make_episode


def _key(agent, seed, code="c0", scenario="two", reset=None):
    return {"agent": agent, "options": {}, "option_files": {}, "scenario": scenario,
            "scenario_sha256": "abc", "seed": seed, "steps": 100,
            "reset_options": reset or {}, "code": code}


def _run(path, code, episodes):
    """An output folder as scripts/evaluate.py writes it: {(agent, seed): Episode}."""
    folder = OutputFolder(path)
    for (agent, seed), ep in episodes.items():
        ep = dataclasses.replace(ep, agent=agent, seed=seed)
        folder.save_episode(_key(agent, seed, code), ep)
    folder.close()
    return path


@pytest.fixture
def runs(tmp_path):
    ok = make_episode(offset=(0.05, 0.10))  # worst settled RMSE 0.10
    rmse = make_episode(offset=(0.0, 0.25))  # fails on the RMSE
    still = make_episode(still=(0, 31))  # fails on a 3.1 s standstill
    base = _run(tmp_path / "base", "c0", {("pso", 0): ok, ("pso", 1): rmse, ("pso", 2): ok,
                                          ("ws", 0): ok, ("ws", 9): ok})
    cand = _run(tmp_path / "cand", "c1", {("pso", 0): ok, ("pso", 1): ok, ("pso", 2): still,
                                          ("ws", 0): make_episode(offset=(0.05, 0.12)),
                                          ("ws", 5): ok})
    return base, cand


def test_pairs_are_judged_alike_and_counted(runs):
    cmp = compare_runs([runs])
    pso, ws = cmp.agents
    assert (pso.agent, pso.n, pso.base_successes, pso.cand_successes) == ("pso", 3, 2, 2)
    assert (pso.mended, pso.broken) == (1, 1) and pso.p_value == 1.0
    # seed 1: 0.25 -> 0.10; seed 2: 0.10 -> the standstill episode's RMSE; seed 0 the same
    assert pso.changed == 2
    d = {p.seed: p.cand_rmse_m - p.base_rmse_m for p in cmp.pairs if p.agent == "pso"}
    assert d[0] == 0.0 and d[1] == pytest.approx(-0.15) and d[2] != 0.0
    assert pso.d_rmse_mean_m == pytest.approx(sum(d.values()) / 3)
    lo, hi = pso.d_rmse_ci95_m
    assert lo <= pso.d_rmse_mean_m <= hi
    assert (ws.n, ws.mended, ws.broken, ws.changed) == (1, 0, 0, 1)
    assert ws.d_rmse_mean_m == pytest.approx(0.02)
    assert cmp.unpaired == (1, 1)  # ws seed 9 only in base, ws seed 5 only in cand
    changes = {(p.agent, p.seed): p.change for p in cmp.pairs}
    assert changes == {("pso", 0): "same", ("pso", 1): "mended", ("pso", 2): "broken",
                       ("ws", 0): "same"}
    broken = next(p for p in cmp.pairs if p.change == "broken")
    assert broken.cand_causes == ("standstill",) and broken.cand_standstill_s == pytest.approx(3.1)


def test_agent_filter_and_markdown(runs):
    cmp = compare_runs([runs], agents=["ws"])
    assert [a.agent for a in cmp.agents] == ["ws"] and cmp.unpaired == (1, 1)
    text = format_markdown(compare_runs([runs]))
    assert "| pso | 3 | 2 | 2 | 1 | 1 | 1 |" in text
    assert "| mended | pso | two | 1 | rmse (RMSE 0.250 m" in text
    with pytest.raises(ValueError, match=r"no paired episode of agents \['mopso'\]"):
        compare_runs([runs], agents=["mopso"])


def test_only_same_tasks_pair(tmp_path):
    """Another seed, scenario hash or reset option is another task: never paired."""
    ep = make_episode()
    folder = OutputFolder(tmp_path / "a")
    folder.save_episode(_key("pso", 0, reset={"obs_noise": 0.01}), ep)
    folder.close()
    other = OutputFolder(tmp_path / "b")
    other.save_episode(_key("pso", 0, code="c9", reset={"obs_noise": 0.02}), ep)
    other.close()
    cmp = compare_runs([(tmp_path / "a", tmp_path / "b")])
    assert cmp.pairs == () and cmp.unpaired == (1, 1)


def test_unfinished_and_damaged_records_are_skipped(runs):
    base, _ = runs
    n = len(run_episodes(base))
    rec = sorted((base / "episodes").glob("*.json"))[0]
    rec.write_text("{not json")
    assert len(run_episodes(base)) == n - 1
    traj = json.loads(sorted((base / "episodes").glob("*.json"))[1].read_text())["trajectory"]
    (base / traj).unlink()
    assert len(run_episodes(base)) == n - 2


def test_sign_test():
    assert sign_test(0, 0) == 1.0
    assert sign_test(5, 5) == 1.0
    assert sign_test(8, 2) == pytest.approx(2 * (1 + 10 + 45) / 1024)
    assert sign_test(2, 8) == sign_test(8, 2)
    assert sign_test(10, 0) == pytest.approx(2 / 1024)
    with pytest.raises(ValueError, match="mended must be an int >= 0"):
        sign_test(-1, 2)


def test_cli(runs, tmp_path, capsys):
    base, cand = runs
    out = tmp_path / "report" / "cmp.md"
    out.parent.mkdir()
    assert main([str(base), str(cand), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed == out.read_text() and "| ws | 1 |" in printed
    data = json.loads(out.with_suffix(".json").read_text())
    assert [a["agent"] for a in data["agents"]] == ["pso", "ws"]
    assert {c["change"] for c in data["changed_verdicts"]} == {"mended", "broken"}
    assert main([str(base), str(cand), "--json", "--agent", "pso"]) == 0
    assert json.loads(capsys.readouterr().out)["agents"][0]["n"] == 3


@pytest.mark.parametrize("argv,match", [
    (["only-one"], "must come in \\(BASE, CAND\\) pairs"),
    (["missing-a", "missing-b"], "is not a folder"),
])
def test_cli_bad_input(argv, match, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_folder_without_records(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "b").mkdir()
    with pytest.raises(SystemExit):
        main([str(tmp_path / "empty"), str(tmp_path / "b")])
    assert "has no episode records" in capsys.readouterr().err
