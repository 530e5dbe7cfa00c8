"""The paper reproduction: claims per variant with intervals, paper.json, the README section."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness import paper, readme
from harness.cli import main as evaluate_main
from harness.stats import VERDICTS
from robotenv.leaders import LeaderParams, reference
from robotenv.metrics import Episode
from robotenv.scenario import get_scenario

ROOT = Path(__file__).resolve().parents[2]
CHECK_KEYS = {"claim", "variant", "verdict", "measured", "n", "value", "ci95", "statistic", "op",
              "threshold", "unit", "agents", "rests_on", "details"}


def assert_schema(data):
    assert data["format"] == 2 and data["variants"] == ["default", "paper"]
    assert set(data["situations"]) >= {"start_noise", "heading_noise", "phase_noise",
                                       "nominal_seed", "seeds"}
    assert set(data["thresholds"]) == {f for f in paper.Thresholds.__dataclass_fields__}
    assert all(t["why"] for t in data["thresholds"].values())
    for c in data["checks"]:
        assert set(c) == CHECK_KEYS, c["claim"]
        assert c["variant"] in ("default", "paper") and c["verdict"] in VERDICTS
        assert isinstance(c["n"], int) and c["n"] >= 0
        if c["n"]:
            lo, hi = c["ci95"]
            assert lo <= c["value"] <= hi or c["statistic"] == "rate" and lo <= c["value"] <= hi
            assert c["verdict"] == paper.verdict((lo, hi), c["op"], c["threshold"])
        else:
            assert c["verdict"] == "inconclusive" and c["value"] is None
    for m in data["measures"]:
        assert {"measure", "agent", "variant", "value", "ci95", "n", "unit"} <= set(m)


def test_thresholds_have_their_reasons_and_are_checked():
    why = paper.Thresholds.rationale()
    assert set(why) == set(paper.Thresholds.__dataclass_fields__)
    assert "obstacle margin" in why["track_rmse_m"] and "1 cm" in why["reverse_tol_m"]
    with pytest.raises(ValueError, match="Thresholds.slow_ratio"):
        paper.Thresholds(slow_ratio=1.5)
    with pytest.raises(ValueError, match="Thresholds.track_rmse_m"):
        paper.Thresholds(track_rmse_m=-0.1)
    with pytest.raises(ValueError, match="Situations.phase_noise"):
        paper.Situations(phase_noise=float("nan"))
    assert paper.Situations().reset_options == {"start_noise": 0.05, "heading_noise": 0.3,
                                                "phase_noise": 0.2}


def test_agent_names():
    assert paper.agent_name("mopso", "paper") == "mopso:paper"
    assert paper.agent_name("mopso", "default") == "mopso"
    assert paper.DEFAULT_AGENTS == ("pso", "mopso", "ws", "pso:paper", "mopso:paper",
                                    "ws:paper", "tracker")
    with pytest.raises(ValueError, match="variant must be one of"):
        paper.agent_name("pso", "fast")


def lagging_episode(rate_in_window, seed=0, agent="pso", t0=5.0, t1=8.0, steps=120):
    """paper-fast: robot 1 on its leader, robot 0 0.45 m beside its track and, over [t0, t1),
    moving along it at ``rate_in_window`` times its leader's pace (negative: backwards)."""
    sc = get_scenario("paper-fast").replace(max_steps=steps)
    t = sc.dt * np.arange(steps + 1)
    rate = np.where((t >= t0) & (t < t1), rate_in_window, 1.0)
    tau = np.concatenate([[0.0], np.cumsum(rate[:-1] * sc.dt)])
    pos, vel, _ = reference(LeaderParams(sc.leaders), np.stack([tau, t], axis=1))
    speed = np.hypot(vel[..., 0], vel[..., 1]) * np.stack([rate, np.ones_like(rate)], 1)
    poses = np.concatenate([pos, np.zeros(pos.shape[:2] + (1,))], axis=-1)
    poses[:, 0, :2] += 0.45 * np.array([2.0, -1.0]) / np.sqrt(5.0)  # off the head-on track
    v = speed[:-1]
    return Episode.from_trajectory(sc, poses, np.stack([v, v], axis=-1), agent=agent,
                                   seed=seed)


def crossing_check(checks, base="PSO-NMPC", variant="default"):
    return [c for c in checks if c.claim.startswith(f"{base}: at the crossing")
            and c.variant == variant][0]


def test_crossing_check_tells_slowing_from_reversing():
    slow = [lagging_episode(0.2, seed=k) for k in range(11)]
    back = [lagging_episode(-0.3, seed=k) for k in range(11)]
    design = {"pso": "coordination='priority'"}
    c = crossing_check(paper.claims(slow, design=design))
    assert (c.n, c.value, c.verdict) == (11, 1.0, "holds")
    assert c.ci95 == pytest.approx(paper.wilson_interval(11, 11))
    assert "coordination='priority'" in c.rests_on
    d = c.details
    assert d["yielding_reverse_distance_m"]["value"] == 0.0
    assert d["yielding_min_forward_speed_mps"]["value"] > 0
    c = crossing_check(paper.claims(back, design=design))
    assert (c.n, c.value, c.verdict) == (11, 0.0, "does not hold")
    d = c.details
    # 3 s at -0.3 of a leader speed of about 0.1-0.45 m/s: centimetres backwards, > 1 cm
    assert d["yielding_reverse_distance_m"]["value"] > paper.THRESHOLDS.reverse_tol_m
    assert d["yielding_max_reverse_speed_mps"]["value"] > 0
    assert d["yielding_min_forward_speed_mps"]["value"] < 0
    # mixed: 6 of 11 slow is not enough to tell (Wilson interval around 0.5)
    c = crossing_check(paper.claims(slow[:6] + back[6:]))
    assert (c.n, c.verdict) == (11, "inconclusive")
    # the paper variant was not run: inconclusive, with the reason
    c = crossing_check(paper.claims(slow, skipped={"pso:paper": "ImportError: x"}),
                       variant="paper")
    assert (c.n, c.verdict) == (0, "inconclusive") and "ImportError: x" in c.measured


def test_reproduce_end_to_end_short(tmp_path):
    """Two controllers, 30 steps of paper-fast (before the crossing), nominal + 2 noisy."""
    out = tmp_path / "p"
    rc = paper.main(["--out", str(out), "--scenario", "paper-fast", "--seeds", "1-2",
                     "--steps", "30", "--workers", "1", "--agents", "pso", "tracker",
                     "--quiet"])
    assert rc == 0
    data = json.loads((out / "paper.json").read_text())
    assert_schema(data)
    assert data["scenario"] == "paper-fast" and data["steps"] == 30
    assert data["episodes_per_agent"] == 3 and data["situations"]["seeds"] == [1, 2]
    by = {(c["claim"], c["variant"]): c for c in data["checks"]}
    track = by[("PSO-NMPC: both robots track their references", "default")]
    assert track["n"] == 3 and track["agents"] == ["pso"]
    # no crossing within 3 s: not measured, and the check says why
    cross = [c for c in data["checks"] if c["claim"].startswith("PSO-NMPC: at the crossing")]
    assert {c["variant"] for c in cross} == {"default", "paper"}
    assert cross[0]["verdict"] == "inconclusive" and "no crossing" in cross[0]["measured"]
    # the paper variants were not requested: inconclusive, saying so
    ptrack = by[("PSO-NMPC: both robots track their references", "paper")]
    assert ptrack["n"] == 0 and "not run" in ptrack["measured"]
    text = (out / "paper.md").read_text()
    assert "## Table 1" in text and "< 4 ms" in text and "start_noise = 0.05 m" in text
    assert "![pso](nominal/figures/pso.png)" in text
    assert (out / "nominal" / "summary.json").exists() and (out / "noisy" / "summary.json").exists()
    noisy = json.loads((out / "noisy" / "summary.json").read_text())
    assert noisy["seeds"] == [1, 2]
    # a rerun with --resume reuses every episode and writes the same checks
    rc = paper.main(["--out", str(out), "--scenario", "paper-fast", "--seeds", "1-2",
                     "--steps", "30", "--workers", "1", "--agents", "pso", "tracker",
                     "--quiet", "--resume"])
    assert rc == 0
    again = json.loads((out / "paper.json").read_text())
    assert again["checks"] == data["checks"]


@pytest.mark.slow  # 19 s: 21 episodes of 100 steps, two worker processes
def test_reproduce_both_variants_through_a_crossing(tmp_path):
    """Every controller in both variants, 100 steps of paper-fast (the leaders meet at 7.9 s)."""
    out = tmp_path / "p"
    rc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "reproduce_paper.py"), "--out", str(out),
         "--scenario", "paper-fast", "--seeds", "1-2", "--steps", "100", "--workers", "2",
         "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert rc.returncode == 0, rc.stderr
    data = json.loads((out / "paper.json").read_text())
    assert_schema(data)
    assert len(data["checks"]) == 2 * 15
    measured = [c for c in data["checks"] if c["n"]]
    assert len(measured) == len(data["checks"])  # every claim measured for both variants
    slow = [c for c in data["checks"] if "slows down" in c["claim"]]
    for c in slow:
        d = c["details"]
        for key in ("yielding_min_forward_speed_mps", "yielding_reverse_distance_m",
                    "yielding_max_reverse_speed_mps"):
            assert d[key]["n"] == 3 and len(d[key]["ci95"]) == 2
    assert {m["agent"] for m in data["measures"]} == set(paper.DEFAULT_AGENTS)


def test_evaluate_paper_flag_delegates(tmp_path):
    out = tmp_path / "via-evaluate"
    assert evaluate_main(["--paper", "--out", str(out), "--steps", "5", "--workers", "1",
                          "--agents", "tracker", "--seeds", "1", "--quiet"]) == 0
    assert (out / "paper.md").exists()


@pytest.mark.parametrize("argv, fragment", [
    (["--agents", "nope"], "unknown agent"),
    (["--agents", "pso:fast"], "unknown agent"),
    (["--seeds", "3-1"], "runs backwards"),
    (["--seeds", "0-3"], "nominal situation"),
    (["--steps", "0"], "--steps must be >= 1"),
    (["--phase-noise", "-1"], "Situations.phase_noise"),
    (["--scenario", "nowhere"], "nowhere"),
])
def test_bad_arguments(argv, fragment, capsys, tmp_path):
    with pytest.raises(SystemExit):
        paper.main(argv + ["--out", str(tmp_path / "x")])
    assert fragment in capsys.readouterr().err


# --- the README section --------------------------------------------------------------------
def fixture_data():
    checks = [
        paper.Check("PSO-NMPC: both robots track their references", "default", "holds",
                    "worst robot ...", 11, 0.031, (0.028, 0.035), "mean", "<=", 0.05, "m",
                    ("pso",), "pso: coordination='priority'"),
        paper.Check("PSO-NMPC: both robots track their references", "paper", "inconclusive",
                    "pso:paper not run (not requested)", 0, agents=("pso:paper",)),
    ]
    meas = [paper.Measure("recovery", "pso", "default", 4.9, (4.8, 5.1), 11, "s", 5.2, 5.0)]
    return paper.paper_json(
        checks, meas, scenario="paper", steps=3142, dt=0.1, seeds=range(1, 11),
        situations=paper.Situations(), episodes_per_agent=11, table1_md="| t1 |",
        command="scripts/reproduce_paper.py --out results/paper", workers=2)


def test_readme_section_from_a_fixture(tmp_path):
    data = json.loads(json.dumps(fixture_data()))  # as read back from paper.json
    assert_schema(data)
    sec = readme.readme_section(data, source="results/paper")
    assert "scripts/readme_claims.py results/paper" in sec
    assert "scripts/reproduce_paper.py --out results/paper" in sec
    assert "machine-dependent" in sec
    assert ("| PSO-NMPC: both robots track their references | default | **holds** | "
            "0.031 [0.028, 0.035] m | 11 |") in sec
    assert "| inconclusive" not in sec and "**inconclusive** | - " in sec
    text = f"# x\n\nbefore\n\n{readme.README_BEGIN}\nstale table\n{readme.README_END}\n\nafter\n"
    new = readme.replace_readme_section(text, sec)
    assert "stale table" not in new and new.startswith("# x\n\nbefore\n")
    assert new.endswith(f"{readme.README_END}\n\nafter\n")
    assert readme.replace_readme_section(new, sec) == new  # idempotent
    for bad in ("no markers", f"{readme.README_END}\n{readme.README_BEGIN}\n",
                f"{readme.README_BEGIN}\n{readme.README_BEGIN}\n{readme.README_END}\n"):
        with pytest.raises(ValueError, match="exactly one line"):
            readme.replace_readme_section(bad, sec)


def test_readme_script_rewrites_and_checks(tmp_path, capsys):
    res = tmp_path / "run"
    res.mkdir()
    (res / "paper.json").write_text(json.dumps(fixture_data()))
    path = tmp_path / "README.md"
    path.write_text(f"intro\n{readme.README_BEGIN}\nSTALE-TEXT\n{readme.README_END}\n")
    args = [str(res), "--readme", str(path)]
    assert readme.main(args + ["--check"]) == 1
    assert path.read_text().count("STALE-TEXT") == 1
    assert readme.main(args) == 0
    assert "STALE-TEXT" not in path.read_text() and "**holds**" in path.read_text()
    assert readme.main(args + ["--check"]) == 0
    assert readme.main([str(tmp_path / "none"), "--readme", str(path)]) == 2
    assert "reproduce_paper.py" in capsys.readouterr().err
    # the script is the same command line
    script = [sys.executable, str(ROOT / "scripts" / "readme_claims.py"), *args, "--check"]
    assert subprocess.run(script, capture_output=True).returncode == 0


def test_the_readme_has_the_markers():
    text = (ROOT / "README.md").read_text()
    assert "What `make evaluate` measured" not in text  # the stale, hand-written table is gone
    assert "x-generated" in readme.replace_readme_section(text, "x-generated\n")


def test_table1_shows_the_cpu_time_beside_the_wall_clock():
    """A wall-clock maximum set by pre-emption is told from the controller's own work."""
    import dataclasses

    ep = lagging_episode(1.0, steps=40)
    wall = np.full(40, 2e-3)
    wall[7] = 48e-3  # pre-empted: a long wall time, little CPU
    cpu = np.full(40, 2e-3)
    cpu[9] = 3.5e-3
    ep = dataclasses.replace(ep, solve_times=wall, act_times=wall, act_cpu_times=cpu)
    row = [r for r in paper.table1([ep], ["pso"]).splitlines() if "`pso`" in r][0]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[5:7] == ["48.00", "3.50"]
    old = dataclasses.replace(ep, act_cpu_times=None)  # recorded before the CPU times were
    row = [r for r in paper.table1([old], ["pso"]).splitlines() if "`pso`" in r][0]
    assert [c.strip() for c in row.strip("|").split("|")][6] == "-"
