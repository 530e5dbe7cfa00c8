"""The evaluation pipeline: episodes, sweeps, outputs, command line."""

import csv
import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import agents
import agents.reference.tracker
from harness.cli import main, parse_seeds
from harness.runner import EpisodeError, EpisodeTask, front_steps, run_episode
from harness.storage import MANIFEST
from harness.sweep import run_sweep
from robotenv import metrics
from robotenv.metrics import Episode
from robotenv.scenario import get_scenario

ROOT = Path(__file__).resolve().parents[2]
ISSUE_KEYS = {
    "episodes", "rmse_m", "rmse_settled_m", "collisions", "min_robot_distance_m",
    "min_obstacle_clearance_m", "constraint_violations", "smoothness", "step_ms",
}
TIMING = {"solve_times", "act_times", "act_cpu_times"}


def importable(name):
    module = agents._REGISTRY[name].split(":")[0]
    try:
        importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001
        return f"{name}: {module} not importable yet ({type(exc).__name__}: {exc})"
    return None


def same_episode(a: Episode, b: Episode) -> None:
    for k, v in a.__dict__.items():
        if k in TIMING:
            continue
        w = b.__dict__[k]
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(v, w, err_msg=k)
        elif k == "fronts":
            assert len(v) == len(w)
            for x, y in zip(v, w, strict=True):
                np.testing.assert_array_equal(x, y)
        else:
            assert v == w, k


# --- one episode ---------------------------------------------------------------------------
def test_run_episode_records_everything():
    ep = run_episode("tracker", "paper-fast", seed=0, steps=30)
    assert ep.agent == "tracker" and ep.scenario == "paper-fast" and ep.n_steps == 30
    assert ep.poses.shape == (31, 2, 3) and ep.references.shape == (31, 2, 2)
    assert ep.wheels.shape == ep.requested.shape == (30, 2, 2)
    assert ep.rewards.shape == (30, 2) and ep.solve_times.shape == (30,)
    assert np.all(ep.act_times >= ep.solve_times * 0.5)
    # CPU time of the thread: recorded per step, non-negative, never (beyond the clocks'
    # resolution) more than the wall time of the same call
    assert ep.act_cpu_times.shape == (30,) and np.all(ep.act_cpu_times >= 0)
    assert np.all(ep.act_cpu_times <= ep.act_times + 2e-3)
    np.testing.assert_allclose(ep.poses[0], np.array(get_scenario("paper-fast").starts))
    # the recorded references are the leaders' (what metrics re-derive agrees)
    np.testing.assert_allclose(metrics.reference_speeds(ep)[0], [0.4, 0.4])
    assert len(ep.status) == 30


def test_run_episode_keeps_the_cyclic_gc_out_of_the_acts(monkeypatch):
    """No automatic collection lands inside a recorded act; the caller's GC state comes back."""
    import gc

    seen = []
    act = agents.reference.tracker.KanayamaTracker.act

    def spy(self, observations, infos=None):
        seen.append(gc.isenabled())
        return act(self, observations, infos)

    monkeypatch.setattr(agents.reference.tracker.KanayamaTracker, "act", spy)
    assert gc.isenabled()
    run_episode("tracker", "paper-fast", seed=0, steps=5)
    assert seen[-5:] == [False] * 5 and gc.isenabled()  # (a warm-up act may come first)
    gc.disable()
    try:
        run_episode("tracker", "paper-fast", seed=0, steps=2)
        assert not gc.isenabled()  # a caller that turned it off keeps it off
    finally:
        gc.enable()


def test_run_episode_is_deterministic_and_seeded():
    opts = {"start_noise": 0.02, "heading_noise": 0.1}
    a = run_episode("tracker", "paper-fast", seed=1, steps=20, reset_options=opts)
    b = run_episode("tracker", "paper-fast", seed=1, steps=20, reset_options=opts)
    c = run_episode("tracker", "paper-fast", seed=2, steps=20, reset_options=opts)
    same_episode(a, b)
    assert not np.array_equal(a.poses, c.poses)


def test_serial_and_parallel_sweeps_are_identical():
    sc = get_scenario("paper-fast")
    opts = {"start_noise": 0.02}
    tasks = [EpisodeTask("tracker", sc, s, 25, {}, opts) for s in (0, 1, 2)]
    serial = run_sweep(tasks, workers=1)
    parallel = run_sweep(tasks, workers=2)
    assert [e.seed for e in parallel] == [0, 1, 2]
    for a, b in zip(serial, parallel, strict=True):
        same_episode(a, b)


def test_failed_episode_names_agent_and_seed():
    sc = get_scenario("paper-fast")
    tasks = [EpisodeTask("tracker", sc, 3, 5, {"kx": -1.0}), EpisodeTask("tracker", sc, 4, 5)]
    seen = []
    res = run_sweep(tasks, on_result=lambda i, r: seen.append(i))
    assert isinstance(res[0], EpisodeError) and "agent 'tracker', seed 3" in str(res[0])
    assert "Traceback" in res[0].details and "\n" not in res[0].summary
    assert isinstance(res[1], Episode) and seen == [0, 1]  # the others still run
    res = run_sweep(tasks, fail_fast=True)
    assert isinstance(res[0], EpisodeError) and res[1] is None


@pytest.mark.slow
def test_ray_backend_matches_serial():
    pytest.importorskip("ray")
    sc = get_scenario("paper-fast")
    tasks = [EpisodeTask("tracker", sc, s, 15, {}, {"start_noise": 0.02}) for s in (0, 1)]
    serial = run_sweep(tasks)
    ray_eps = run_sweep(tasks, backend="ray", workers=2)
    for a, b in zip(serial, ray_eps, strict=True):
        same_episode(a, b)


def test_front_steps_around_the_crossing():
    sc = get_scenario("paper-fast")
    steps = front_steps(sc, np.array([0.0, np.pi]), sc.max_steps)
    k_cross = round(np.pi / 0.4 / sc.dt)
    assert any(abs(k - k_cross) <= 1 for k in steps)
    assert len(front_steps(sc, np.array([0.0, np.pi]), 40)) == 5  # before the crossing


# --- outputs -------------------------------------------------------------------------------
def check_outputs(out: Path, agent_names, seeds, figures=True):
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= {"scenario", "seeds", "agents"}
    assert summary["seeds"] == list(seeds)
    assert set(summary["agents"]) == set(agent_names)
    for a in summary["agents"].values():
        assert set(a) >= ISSUE_KEYS
        assert set(a["step_ms"]) >= {"median", "p95", "max"}
        assert a["episodes"] == len(seeds)
        assert isinstance(a["collisions"], int) and isinstance(a["constraint_violations"], int)
    md = (out / "summary.md").read_text()
    assert all(f"| {name} |" in md for name in agent_names)
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert len(rows) == len(agent_names) * len(seeds)
    assert {(r["agent"], int(r["seed"])) for r in rows} == {
        (a, s) for a in agent_names for s in seeds
    }
    for a in agent_names:
        for s in seeds:
            ep = Episode.from_npz(trajectory(out, a, s))
            assert ep.agent == a and ep.seed == s
        if figures:
            assert (out / "figures" / f"{a}.png").read_bytes()[:4] == b"\x89PNG"
    if figures:
        assert (out / "figures" / "comparison.png").read_bytes()[:4] == b"\x89PNG"
    listed = set(json.loads((out / MANIFEST).read_text())["files"])
    actual = {
        str(p.relative_to(out)) for p in out.rglob("*")
        if p.is_file() and p.name != MANIFEST and p.name not in ("user_notes.txt", "mine.npz")
    }
    assert listed == actual
    assert not list(out.glob(".*staging*"))
    return summary


def trajectory(out: Path, agent: str, seed: int) -> Path:
    (path,) = (out / "trajectories").glob(f"{agent}_seed{seed}_*.npz")
    return path


def test_cli_end_to_end_tracker(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["--agent", "tracker", "--scenario", "paper-fast", "--steps", "40",
               "--seeds", "0-1", "--out", str(out), "--json", "--gif", "--quiet"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    summary = check_outputs(out, ["tracker"], [0, 1])
    assert printed == summary
    assert summary["scenario"] == "paper-fast" and summary["steps"] == 40
    assert (out / "animations" / "tracker.gif").read_bytes()[:3] == b"GIF"


@pytest.mark.parametrize("name", ["pso", "mopso", "ws"])
def test_cli_end_to_end_mpc_agents(name, tmp_path, capsys):
    why = importable(name)
    if why:
        pytest.skip(why)
    out = tmp_path / name
    rc = main(["--agent", name, "tracker", "--scenario", "paper-fast", "--steps", "12",
               "--out", str(out), "--quiet"])
    assert rc == 0
    summary = check_outputs(out, [name, "tracker"], [0])
    assert summary["agents"][name]["constraint_violations"] >= 0
    ep = Episode.from_npz(trajectory(out, name, 0))
    if ep.fronts:
        assert (out / "figures" / f"{name}_pareto.png").exists()


def test_rerun_adds_to_the_folder_and_replaces_only_its_own_outputs(tmp_path):
    out = tmp_path / "run"
    base = ["--scenario", "paper-fast", "--out", str(out), "--quiet", "--no-figures"]
    assert main(["--agent", "tracker", "--seeds", "0-2", "--steps", "10", "--gif"] + base) == 0
    (out / "user_notes.txt").write_text("keep me")
    (out / "trajectories" / "mine.npz").write_bytes(b"user data")
    before = {s: trajectory(out, "tracker", s).read_bytes() for s in (0, 1, 2)}
    assert main(["--agent", "tracker", "--seeds", "5", "--steps", "10"] + base) == 0
    # the summary covers every episode of this setting in the folder; earlier ones are kept
    check_outputs(out, ["tracker"], [0, 1, 2, 5], figures=False)
    assert {s: trajectory(out, "tracker", s).read_bytes() for s in (0, 1, 2)} == before
    assert not (out / "animations").exists()  # an output of the earlier summary, replaced
    assert (out / "user_notes.txt").read_text() == "keep me"
    assert (out / "trajectories" / "mine.npz").read_bytes() == b"user data"
    # another episode length is another setting: kept on disk, counted, not mixed in
    assert main(["--agent", "tracker", "--seeds", "0", "--steps", "7"] + base) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [0] and summary["steps"] == 7 and summary["other_episodes"] == 4
    assert len(list((out / "episodes").glob("tracker_seed0_*.json"))) == 2


def test_paper_variant_by_name(tmp_path, capsys):
    out = tmp_path / "variant"
    rc = main(["--agent", "mopso:paper", "--scenario", "paper-fast", "--steps", "3", "--out",
               str(out), "--no-figures", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert list(summary["agents"]) == ["mopso:paper"]
    with open(out / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows[0]["agent"] == "mopso:paper" and "recovery_time_s" in rows[0]


def test_agent_all_skips_rl_without_model(tmp_path, capsys):
    out = tmp_path / "all"
    rc = main(["--agent", "all", "--scenario", "paper-fast", "--steps", "3", "--out", str(out),
               "--no-figures", "--json"])
    assert rc == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert "tracker" in summary["agents"]
    for rl in ("ppo", "sac"):
        assert rl not in summary["agents"]
        assert rl in summary["skipped"]
        assert f"skipping {rl}" in captured.err
    assert set(summary["agents"]) | set(summary["skipped"]) == set(agents.available())


# --- bad arguments -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, fragments",
    [
        (["--agent", "nope"], ["unknown agent", "'nope'", "tracker", "all"]),
        (["--agent", "tracker", "--scenario", "moon"], ["unknown scenario", "paper-fast"]),
        (["--agent", "tracker", "--seeds", "5-2"], ["runs backwards", "0-19"]),
        (["--agent", "tracker", "--seeds", "a"], ["not an integer", "0,3,5"]),
        (["--agent", "tracker", "--seeds", "1,,2"], ["bad --seeds"]),
        (["--agent", "tracker", "--seeds", "-3"], ["bad --seeds"]),
        (["--agent", "tracker", "--steps", "0"], ["--steps must be >= 1"]),
        (["--agent", "tracker", "--workers", "0"], ["--workers must be >= 1"]),
        (["--agent", "tracker", "--backend", "dask"], ["invalid choice", "ray"]),
        (["--agent", "ppo"], ["'ppo'", "--model"]),
        (["--agent", "all", "--model", "x.zip"], ["--model ppo=PATH"]),
        (["--agent", "ppo", "--model", "missing.zip"], ["not found"]),
        (["--agent", "tracker", "--seeds", "0-100000"], ["100001 seeds", "--max-episodes"]),
        (["--agent", "tracker", "--seeds", "0-2", "--max-episodes", "2"], ["more than"]),
        (["--agent", "tracker", "--phase-noise", "-1"], ["--phase-noise must be"]),
        (["--scenario", "paper"], ["--agent"]),
    ],
)
def test_bad_arguments_fail_at_once(argv, fragments, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(argv + ["--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    for f in fragments:
        assert f in err, (f, err)
    assert not (tmp_path / "never").exists()


def test_broken_agent_module_is_named(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(agents._REGISTRY, "broken", "agents.no_such_module:Nothing")
    with pytest.raises(SystemExit):
        main(["--agent", "broken", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert "'broken'" in err and "agents.no_such_module" in err


def test_parse_seeds():
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    assert parse_seeds("5") == [5]
    assert parse_seeds("3,1,3") == [1, 3]


def test_script_and_module_entry_points(tmp_path):
    out = tmp_path / "script"
    res = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "evaluate.py"), "--agent", "tracker",
         "--scenario", "single", "--steps", "5", "--out", str(out), "--json", "--no-figures"],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["agents"]["tracker"]["episodes"] == 1
    # a single robot has no other robot: the distance is null, not Infinity
    assert json.loads(res.stdout)["agents"]["tracker"]["min_robot_distance_m"] is None
    for module in ("harness", "harness.cli"):
        res = subprocess.run([sys.executable, "-m", module, "--help"],
                             capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert res.returncode == 0 and "--agent" in res.stdout and "--resume" in res.stdout


class FrontTracker(agents.reference.tracker.KanayamaTracker):
    """The tracker, pretending to be a multi-objective controller with a Pareto front."""

    def act(self, observations, infos=None):
        import dataclasses

        actions = super().act(observations, infos)
        t = np.linspace(0.0, 1.0, 7)
        front = np.column_stack([t, (1 - t) ** 2])
        self.last_result = dataclasses.replace(self.last_result, front_F=front, chosen=3)
        return actions


def test_pareto_fronts_are_recorded_and_drawn(monkeypatch, tmp_path):
    monkeypatch.setitem(agents._REGISTRY, "fronts", f"{__name__}:FrontTracker")
    out = tmp_path / "fronts"
    assert main(["--agent", "fronts", "--scenario", "paper-fast", "--steps", "100",
                 "--out", str(out), "--quiet"]) == 0
    ep = Episode.from_npz(trajectory(out, "fronts", 0))
    # 5 evenly spaced steps over the first crossing window (t = 7.85 s) and the crossing step
    assert 5 <= len(ep.fronts) <= 6
    assert all(abs(k * ep.dt - np.pi / 0.4) < 1.5 for k in ep.front_steps)
    assert list(ep.front_chosen) == [3] * len(ep.fronts)
    assert (out / "figures" / "fronts_pareto.png").read_bytes()[:4] == b"\x89PNG"


def test_scenario_from_toml(tmp_path, capsys):
    path = tmp_path / "my.toml"
    get_scenario("paper-fast").replace(name="mine").save(path)
    assert main(["--agent", "tracker", "--scenario", str(path), "--steps", "5", "--json",
                 "--out", str(tmp_path / "o"), "--no-figures", "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["scenario"] == "mine"
    with pytest.raises(SystemExit):
        main(["--agent", "tracker", "--scenario", str(tmp_path / "missing.toml")])
    assert "does not exist" in capsys.readouterr().err
