"""Suite evaluation and robustness sweeps: success criteria, Wilson interval, CLI, outputs."""

import csv
import json
import math
import re

import numpy as np
import pytest

from harness.cli import main
from harness.criteria import CAUSES, SuccessCriteria, wilson_interval
from harness.suite_eval import parse_disturbances, parse_reset_noise, parse_suite, parse_sweep
from harness.suite_report import agent_rows, episode_record, scenario_rows, scenario_table
from robotenv.metrics import Episode
from robotenv.scenario import Lissajous, Obstacle, Scenario

DT = 0.1
T = 100  # 10 s; the default settling time is 1 s


def two_robots(**kw) -> Scenario:
    return Scenario(
        name="two", leaders=(Lissajous(w0=0.2), Lissajous(w0=0.2, cx=3.0)),
        starts=((0.0, 0.0, 0.0), (3.0, 0.0, 0.0)), dt=DT, max_steps=T, **kw,
    )


def make_episode(sc=None, *, offset=(0.0, 0.0), still=(0, 0), gap=None, visit=None,
                 agent="manual"):
    """Robots 3 m apart, each ``offset[i]`` m from its reference, driving at 0.1 m/s except for
    ``still[i]`` steps at the start (while its leader crawls on at 0.01 m/s, so that it is a
    standstill; the robot then catches up at 0.2 m/s); ``gap``: robot 1 put at that centre
    distance from robot 0 for steps 50-52; ``visit``: robot 0 put at that (x, y) for steps
    50-52."""
    sc = sc or two_robots()
    wheels = np.full((T, 2, 2), 0.1)
    for i, k in enumerate(still):
        wheels[:k, i] = 0.0
        wheels[k:k + k // 10, i] = 0.2
    poses = np.zeros((T + 1, 2, 3))  # driving along +x at the wheels' speed
    poses[1:, :, 0] = np.cumsum(wheels[..., 0] * DT, axis=0)
    poses[:, 1, 0] += 3.0
    if gap is not None:
        poses[50:53, 1, 0] = poses[50:53, 0, 0] + gap
    if visit is not None:
        poses[50:53, 0, :2] = visit
    refs = poses[..., :2].copy()  # the leaders go where the robots are (+ the offset) ...
    for i, k in enumerate(still):  # ... except while a robot stands still: they crawl on
        if k:
            lead = np.full(T, 0.1)
            lead[:k] = 0.01
            refs[1:, i, 0] = np.cumsum(lead * DT) + 3.0 * i
    for i, d in enumerate(offset):
        refs[:, i, 1] += d
    return Episode.from_trajectory(sc, poses, wheels, references=refs, agent=agent)


# --- the success criteria ------------------------------------------------------------------
def test_a_clean_episode_succeeds():
    v = SuccessCriteria().judge(make_episode(offset=(0.05, 0.15)))
    assert v.success and v.causes == ()
    assert v.contacts == 0 and v.longest_standstill_s == 0.0
    assert v.worst_settled_rmse_m == pytest.approx(0.15)
    assert v.settling_time_s == pytest.approx(1.0)


def test_each_cause_of_failure_is_named():
    c = SuccessCriteria()
    v = c.judge(make_episode(offset=(0.0, 0.25)))
    assert v.causes == ("rmse",) and v.worst_settled_rmse_m == pytest.approx(0.25)
    # a standstill of exactly 3.0 s is not "over 3 s"; 3.1 s is
    assert c.judge(make_episode(still=(30, 0))).success
    v = c.judge(make_episode(still=(0, 31)))
    assert v.causes == ("standstill",) and v.longest_standstill_s == pytest.approx(3.1)
    v = c.judge(make_episode(gap=0.1))  # bodies of radius 0.08 overlap
    assert v.causes == ("contact",) and v.robot_contacts == 1 and v.obstacle_contacts == 0
    v = c.judge(make_episode(gap=0.1, still=(40, 0), offset=(0.3, 0.0)))
    assert v.causes == CAUSES and not v.success


def test_obstacle_contact_and_looser_criteria():
    sc = two_robots(obstacles=(Obstacle(1.0, 0.5, 0.1),))  # beside robot 0's way
    v = SuccessCriteria().judge(make_episode(sc, visit=(1.0, 0.65)))  # overlaps for 3 steps
    assert v.obstacle_contacts == 1 and v.causes == ("contact",)
    loose = SuccessCriteria(max_contacts=1, max_standstill_s=5.0, max_settled_rmse_m=0.3)
    assert loose.judge(make_episode(sc, visit=(1.0, 0.65), still=(40, 0),
                                    offset=(0.25, 0.0))).success


def test_settled_rmse_skips_the_transient_and_nan_fails():
    c = SuccessCriteria(settling_fraction=0.5)
    assert c.judge(make_episode(offset=(0.1, 0.0))).settling_time_s == pytest.approx(5.0)
    v = c.verdict(robot_contacts=0, obstacle_contacts=0, longest_standstill_s=0.0,
                  worst_settled_rmse_m=math.nan)
    assert v.causes == ("rmse",)


@pytest.mark.parametrize("kwargs, match", [
    ({"max_contacts": -1}, "max_contacts must be an int >= 0"),
    ({"max_contacts": 0.5}, "max_contacts must be an int >= 0"),
    ({"max_standstill_s": -1.0}, "max_standstill_s must be a finite number >= 0"),
    ({"max_settled_rmse_m": math.inf}, "max_settled_rmse_m must be a finite number"),
    ({"settling_fraction": 1.0}, r"settling_fraction must be in \[0, 1\)"),
])
def test_criteria_refuse_bad_thresholds(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SuccessCriteria(**kwargs)


# --- the Wilson score interval ---------------------------------------------------------------
@pytest.mark.parametrize("k, n, lo, hi", [
    (5, 10, 0.2366, 0.7634),   # textbook values (e.g. Newcombe 1998, Agresti & Coull 1998)
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (1, 20, 0.0089, 0.2361),
    (81, 263, 0.2553, 0.3662),
])
def test_wilson_interval_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


def test_wilson_interval_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    for k, n in [(0, 1), (1, 3), (7, 32), (31, 32), (96, 96), (50, 160)]:
        for conf in (0.9, 0.95, 0.99):
            ci = stats.binomtest(k, n).proportion_ci(confidence_level=conf, method="wilson")
            assert wilson_interval(k, n, conf) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_wilson_interval_edges_and_errors():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    for args in [(3, 2), (-1, 2), (1, -1), (1.5, 2)]:
        with pytest.raises(ValueError):
            wilson_interval(*args)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 2, 1.0)


# --- tables from records ---------------------------------------------------------------------
def test_agent_and_scenario_rows_count_successes_and_causes():
    eps = [make_episode(agent="a"), make_episode(agent="a", offset=(0.3, 0.0)),
           make_episode(agent="b", gap=0.1, still=(40, 0))]
    recs = [episode_record(ep) for ep in eps]
    recs.append({"scenario": "two", "robots": 2, "obstacles": 0, "agent": "b", "seed": 1,
                 "level": None, "status": "failed", "error": "boom"})
    rows = {r["agent"]: r for r in agent_rows(recs)}
    a, b = rows["a"], rows["b"]
    assert (a["successes"], a["episodes"], a["errors"]) == (1, 2, 0)
    assert a["success_rate"] == 0.5 and (a["ci_low"], a["ci_high"]) == wilson_interval(1, 2)
    assert a["failed_rmse"] == 1 and a["worst_settled_rmse_m"] == pytest.approx(0.3)
    assert (b["successes"], b["episodes"], b["errors"]) == (0, 1, 1)
    assert b["failed_contact"] == b["failed_standstill"] == 1 and b["contacts"] == 1
    assert b["longest_standstill_s"] == pytest.approx(4.0)
    per = scenario_rows(recs, agent_order=["b", "a"])
    assert [r["agent"] for r in per] == ["b", "a"]
    assert per[0]["causes"] == "contact;standstill" and per[1]["successes"] == 1
    # the leaders-only RMSE bound: 0 with the leaders apart; b's leaders come 0.1 m close
    assert recs[0]["settled_rmse_bound_m"] == recs[1]["settled_rmse_bound_m"] == 0.0
    assert 0.0 < recs[2]["settled_rmse_bound_m"] == per[0]["settled_rmse_bound_m"] < 0.1
    assert "RMSE bound [m]" in scenario_table(per)


# --- parsing ---------------------------------------------------------------------------------
def test_parsers():
    assert parse_reset_noise("start=0.05,heading=0.3,phase=0.2") == {
        "start_noise": 0.05, "heading_noise": 0.3, "phase_noise": 0.2}
    assert parse_reset_noise("phase_noise=0.1") == {"phase_noise": 0.1}
    assert parse_disturbances(["obs_noise=0.01,delay_steps=2", "drop_prob=0.1"]) == {
        "obs_noise": 0.01, "delay_steps": 2, "drop_prob": 0.1}
    assert parse_sweep("obs_noise=0,0.01,0.02") == ("obs_noise", [0.0, 0.01, 0.02])
    assert parse_sweep("start=0,0.1") == ("start_noise", [0.0, 0.1])
    assert parse_sweep("delay_steps=0,1,3") == ("delay_steps", [0, 1, 3])
    title, scs = parse_suite("v1:train:3,6")
    assert title == "v1:train:3,6" and [s.name for s in scs] == ["suite:v1/train/3",
                                                                "suite:v1/train/6"]
    assert len(parse_suite("v1:train")[1]) >= 30


@pytest.mark.parametrize("argv, message", [
    (["--sweep", "bogus=1,2"], "--sweep: unknown field 'bogus'"),
    (["--sweep", "obs_noise=-1,0"], "obs_noise='-1': must be"),
    (["--sweep", "obs_noise"], "expected FIELD=V1,V2"),
    (["--sweep", "obs_noise=0,0"], "a level is given twice"),
    (["--sweep", "delay_steps=0.5"], "delay_steps='0.5': expected an integer"),
    (["--disturbance", "drop_prob=1"], r"drop_prob='1': must be a number in \[0, 1\)"),
    (["--disturbance", "wheel_base=1.1"], "--disturbance: unknown field 'wheel_base'"),
    (["--reset-noise", "start=0.05,foo=1"], "--reset-noise: unknown 'foo'"),
    (["--reset-noise", "start=0.05", "--start-noise", "0.1"], "given once|give it once"),
    (["--sweep", "obs_noise=0,0.1", "--disturbance", "obs_noise=0.1"], "give it once"),
    (["--suite", "v1:nope"], "split"),
    (["--suite", "v1"], "expected VERSION:SPLIT"),
    (["--suite", "v1:train:99"], r"item\(s\) \[99\] out of range"),
    (["--suite", "v1:train:0", "--scenario", "paper"], "--suite or --scenario, not both"),
    (["--suite", "v1:train", "--gif"], "not with --suite or --sweep"),
    (["--suite", "v1:train", "--seeds", "0-9", "--max-episodes", "100"], "more than"),
    (["--suite", "v1:train:0", "--standstill-pace", "1.5"],
     r"--standstill-pace: SuccessCriteria.standstill_pace must be in \(0, 1\]"),
    (["--standstill-pace", "1"], "of a --suite or --sweep run"),
])
def test_bad_suite_arguments_are_one_line_exit_2(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["--agent", "tracker", "--out", str(out), "--quiet", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]

    assert re.search(message, err[0]), err[0]
    assert not out.exists()  # checked before the output folder is made


# --- a tiny suite sweep through the command line ---------------------------------------------
def _csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_sweep_over_two_levels_on_two_suite_scenarios(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["--agent", "tracker", "--suite", "v1:train:3,6", "--seeds", "0", "--steps", "20",
            "--sweep", "obs_noise=0,0.05", "--reset-noise", "start=0.05,heading=0.3,phase=0.2",
            "--out", str(out)]
    assert main(argv) == 0
    table = capsys.readouterr().out
    assert "success rate [95% CI]" in table and "obs_noise" in table
    rob = _csv(out / "robustness.csv")
    assert [(r["agent"], float(r["level"])) for r in rob] == [("tracker", 0.0),
                                                              ("tracker", 0.05)]
    for r in rob:
        assert r["field"] == "obs_noise" and int(r["episodes"]) == 2
        assert float(r["ci_low"]) <= float(r["success_rate"]) <= float(r["ci_high"])
    per = _csv(out / "suite.csv")
    assert len(per) == 4 and {r["scenario"] for r in per} == {"suite:v1/train/3",
                                                              "suite:v1/train/6"}
    eps = _csv(out / "suite_episodes.csv")
    assert len(eps) == 4 and all(r["status"] == "ok" for r in eps)
    assert (out / "figures" / "robustness_obs_noise.png").stat().st_size > 10_000
    data = json.loads((out / "suite.json").read_text())
    assert data["criteria"]["max_settled_rmse_m"] == 0.2 and data["sweep_field"] == "obs_noise"
    assert data["criteria"]["standstill_pace"] == 0.5
    keys = [json.loads(p.read_text())["key"] for p in sorted((out / "episodes").glob("*.json"))]
    assert len(keys) == 4
    assert {k["reset_options"]["obs_noise"] for k in keys} == {0.0, 0.05}
    assert all(k["reset_options"]["start_noise"] == 0.05 for k in keys)
    md = (out / "robustness.md").read_text()
    assert "Wilson score interval" in md and "0.2 m" in md
    # the same run with --resume runs nothing and writes the same tables
    assert main([*argv, "--resume"]) == 0
    assert "resuming: 4 of 4" in capsys.readouterr().err
    assert _csv(out / "robustness.csv") == rob
    # a single-scenario summary in the same folder and the suite report keep each other
    assert main(["--agent", "tracker", "--scenario", "paper-fast", "--steps", "10",
                 "--out", str(out), "--quiet", "--no-figures"]) == 0
    assert (out / "suite.md").is_file() and (out / "robustness.md").is_file()
    assert (out / "figures" / "robustness_obs_noise.png").is_file()
    assert main([*argv, "--quiet", "--no-figures"]) == 0
    assert (out / "summary.md").is_file()


def test_disturbance_option_reaches_a_single_scenario_run(tmp_path):
    out = tmp_path / "one"
    assert main(["--agent", "tracker", "--scenario", "paper-fast", "--steps", "10", "--quiet",
                 "--no-figures", "--disturbance", "actuation_noise=0.02", "--reset-noise",
                 "phase=0.1", "--out", str(out)]) == 0
    (rec,) = [json.loads(p.read_text()) for p in (out / "episodes").glob("*.json")]
    assert rec["key"]["reset_options"] == {"actuation_noise": 0.02, "phase_noise": 0.1}


@pytest.mark.slow
def test_suite_with_two_workers_matches_serial(tmp_path):
    base = ["--agent", "tracker", "--suite", "v1:train:3,6", "--seeds", "0-1", "--steps", "15",
            "--quiet", "--no-figures"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    assert main([*base, "--workers", "2", "--out", str(tmp_path / "b")]) == 0
    assert _csv(tmp_path / "a" / "suite_episodes.csv") == _csv(tmp_path / "b" /
                                                               "suite_episodes.csv")


def test_an_interrupted_suite_reports_what_finished(tmp_path, monkeypatch):
    import signal

    import harness.evaluation as ev
    from harness.runner import run_task
    from harness.suite_eval import evaluate_suite
    from harness.sweep import Interrupted

    def one_then_stop(tasks, *, on_result=None, **kw):
        on_result(0, run_task(tasks[0]))
        raise Interrupted(signal.SIGINT)

    monkeypatch.setattr(ev, "run_sweep", one_then_stop)
    _, scs = parse_suite("v1:train:6")
    res = evaluate_suite(["tracker"], scs, [0, 1], out=tmp_path / "i", steps=10)
    assert res.exit_code == 130 and res.planned == 2 and len(res.episodes) == 1
    md = (tmp_path / "i" / "suite.md").read_text()
    assert "interrupted by SIGINT: 1 of 2 episodes" in md
    assert res.agents[0]["episodes"] == 1


def test_agent_rows_resample_scenarios():
    """The scenario-resampled interval pools whole scenarios: wider than Wilson's when a
    scenario fails for every seed."""
    recs = []
    for s in range(10):
        for _seed in range(3):
            recs.append({"agent": "pso", "level": None, "status": "ok", "scenario": f"s{s}",
                         "success": s != 0, "contacts": 0, "robot_contacts": 0,
                         "obstacle_contacts": 0, "longest_standstill_s": 0.0,
                         "worst_settled_rmse_m": 0.1, "causes": "" if s else "rmse"})
    (row,) = agent_rows(recs)
    assert row["scenarios"] == 10 and row["success_rate"] == pytest.approx(0.9)
    assert row["scenario_ci_low"] <= 0.9 <= row["scenario_ci_high"]
    assert (row["scenario_ci_high"] - row["scenario_ci_low"]) > (row["ci_high"] - row["ci_low"])
    from harness.suite_report import agent_table

    table = agent_table([row])
    assert "[95% CI, scenarios resampled]" in table
    lo, hi = row["scenario_ci_low"] * 100, row["scenario_ci_high"] * 100
    assert f"[{lo:.1f}, {hi:.1f}]" in table
