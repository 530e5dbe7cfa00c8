"""Fault injection: nothing finished or foreign is ever lost.

Each test ends by checking the folder: every finished episode is on disk and readable, files the
tool did not write are byte-for-byte unchanged, no staging folder is left.
"""

import csv
import errno
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
import uuid
import zipfile
from pathlib import Path

import numpy as np
import pytest

import agents
import agents.reference.tracker
import harness.report
import harness.storage
from harness.cli import main
from harness.storage import MANIFEST, OutputFolder
from robotenv.metrics import Episode

ROOT = Path(__file__).resolve().parents[2]
BASE = ["--agent", "tracker", "--scenario", "paper-fast", "--steps", "12", "--quiet",
        "--no-figures"]
TIMING = ("step_ms", "realtime_margin", "deadline_misses", "solve", "act_time")


class Boom(agents.reference.tracker.KanayamaTracker):
    """The tracker, failing on seed 1 (a controller that raises mid-episode)."""

    def reset(self, seed=None):
        super().reset(seed)
        self._boom = seed == 1

    def act(self, observations, infos=None):
        if self._boom:
            raise RuntimeError("injected controller failure")
        return super().act(observations, infos)


@pytest.fixture
def boom_agent(monkeypatch):
    monkeypatch.setitem(agents._REGISTRY, "boom", f"{__name__}:Boom")


def finished(out: Path) -> dict[str, dict]:
    """Every episode record, checked: an ok record has a readable trajectory of its key."""
    recs = {}
    listed = set(json.loads((out / MANIFEST).read_text())["files"])
    for p in sorted((out / "episodes").glob("*.json")):
        if f"episodes/{p.name}" not in listed:
            continue  # a foreign file
        rec = json.loads(p.read_text())
        if rec["status"] == "ok":
            ep = Episode.from_npz(out / rec["trajectory"])
            assert ep.agent == rec["key"]["agent"] and ep.seed == rec["key"]["seed"]
            assert ep.n_steps == rec["key"]["steps"]
        recs[p.name] = rec
    return recs


def assert_clean(out: Path) -> None:
    assert not [p for p in out.iterdir() if "staging" in p.name]
    assert not list(out.rglob("*.tmp"))  # no half-written file
    folder = OutputFolder(out)  # the next run forgets names claimed but never written
    assert all((out / f).is_file() for f in folder.files)


def untimed(x):
    """A summary or record without the measured times (they differ between any two runs)."""
    if isinstance(x, dict):
        return {k: untimed(v) for k, v in x.items() if not any(t in k for t in TIMING)}
    if isinstance(x, list):
        return [untimed(v) for v in x]
    return x


def csv_untimed(path: Path) -> list[dict]:
    return [untimed(dict(r)) for r in csv.DictReader(path.open())]


def foreign_files(out: Path) -> dict[str, bytes]:
    files = {"paper.md": b"# my paper\n", "main.py": b"print('mine')\n",
             "figures/thesis_fig1.png": b"\x89PNG mine", "episodes/notes.json": b"{}",
             "trajectories/mine.npz": b"not an episode"}
    for rel, data in files.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    return files


def assert_foreign_intact(out: Path, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        assert (out / rel).read_bytes() == data, rel


# --- foreign files -------------------------------------------------------------------------
def test_foreign_files_in_out_are_never_touched(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    mine = foreign_files(out)
    assert main(BASE + ["--seeds", "0-1", "--out", str(out)]) == 0
    assert main(BASE[:-1] + ["--seeds", "2", "--out", str(out)]) == 0  # with figures
    assert_foreign_intact(out, mine)
    assert (out / "figures" / "tracker.png").read_bytes()[:4] == b"\x89PNG"
    assert len([r for r in finished(out).values() if r["status"] == "ok"]) == 3
    # the paper reproduction would write paper.md: refused before any episode, one line
    from harness import paper

    n_before = len(list((out / "episodes").iterdir()))
    assert paper.main(["--out", str(out), "--agents", "tracker", "--steps", "5", "--seeds",
                       "7", "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "paper.md" in err and "not written by this tool" in err and "\n" not in err
    assert len(list((out / "episodes").iterdir())) == n_before
    assert_foreign_intact(out, mine)
    assert_clean(out)


def test_foreign_file_where_an_episode_goes_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(BASE + ["--seeds", "0", "--out", str(out)]) == 0
    # a user file squatting on the name of the next episode's trajectory
    folder = OutputFolder(out)
    from harness.runner import EpisodeTask
    from harness.storage import episode_key
    from robotenv.scenario import get_scenario

    key = episode_key(EpisodeTask("tracker", get_scenario("paper-fast"), 1, 12))
    squat = out / "trajectories" / f"{folder.episode_stem(key)}.npz"
    squat.write_bytes(b"mine")
    with pytest.raises(SystemExit) as exc:
        main(BASE + ["--seeds", "0-1", "--out", str(out)])
    assert exc.value.code == 2
    assert "not written by this tool" in capsys.readouterr().err
    assert squat.read_bytes() == b"mine"
    assert len(finished(out)) == 1
    assert_clean(out)


# --- unusable --out ------------------------------------------------------------------------
@pytest.mark.parametrize("where", ["/proc/robotenv-x", "/dev/null", "FILE/sub", "FILE"])
def test_unusable_out_fails_before_any_episode(where, tmp_path, capsys, monkeypatch):
    f = tmp_path / "a_file"
    f.write_text("mine")
    where = where.replace("FILE", str(f))
    ran = []
    monkeypatch.setattr("harness.runner.run_episode", lambda *a, **k: ran.append(1))
    with pytest.raises(SystemExit) as exc:
        main(BASE + ["--out", where])
    assert exc.value.code == 2 and not ran
    err = capsys.readouterr().err.strip()
    assert "--out" in err and "\n" not in err and "Traceback" not in err
    assert f.read_text() == "mine"


@pytest.mark.parametrize("content, fragment", [
    (b"not a zip", "not a zip archive"),
    (None, "not a saved model"),
])
def test_bad_model_file_is_one_line(content, fragment, tmp_path, capsys):
    path = tmp_path / ("m.zip" if content is not None else "x.toml")
    path.write_bytes(content if content is not None else b"name = 'x'\n")
    with pytest.raises(SystemExit) as exc:
        main(["--agent", "ppo", "--model", str(path), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and "\n" not in err and "x.toml.zip" not in err
    assert not (tmp_path / "o").exists()


def test_scenario_name_cannot_escape_out(tmp_path, monkeypatch):
    from robotenv.scenario import get_scenario

    path = tmp_path / "evil.toml"
    get_scenario("paper-fast").replace(name="/../../escaped").save(path)
    monkeypatch.setitem(agents._REGISTRY, "../../../agent", agents.target("tracker"))
    out = tmp_path / "deep" / "out"
    assert main(["--agent", "tracker", "../../../agent", "--scenario", str(path), "--steps",
                 "5", "--out", str(out), "--quiet"]) == 0
    inside = {p.resolve() for p in (tmp_path / "deep").rglob("*")}
    assert all(p.is_relative_to(out.resolve()) or p == out.resolve() for p in inside)
    assert not list(tmp_path.glob("escaped*")) and not list(tmp_path.glob("agent*"))
    assert (out / "figures" / "agent.png").is_file()
    assert json.loads((out / "summary.json").read_text())["scenario"] == "/../../escaped"


# --- failing episodes ----------------------------------------------------------------------
def test_failing_episode_is_recorded_and_the_others_complete(boom_agent, tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["--agent", "boom", "tracker", "--scenario", "paper-fast", "--steps", "10",
               "--seeds", "0-2", "--out", str(out), "--quiet", "--no-figures"])
    assert rc == 1
    assert "1 of 6 episode(s) failed" in capsys.readouterr().err
    recs = finished(out)
    assert sorted((r["key"]["agent"], r["key"]["seed"], r["status"]) for r in recs.values()) == [
        ("boom", 0, "ok"), ("boom", 1, "failed"), ("boom", 2, "ok"),
        ("tracker", 0, "ok"), ("tracker", 1, "ok"), ("tracker", 2, "ok")]
    bad = [r for r in recs.values() if r["status"] == "failed"][0]
    assert "injected controller failure" in bad["error"] and "Traceback" in bad["traceback"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_episodes"] == 1 and summary["agents"]["boom"]["episodes"] == 2
    assert summary["agents"]["boom"]["failed"] == 1
    assert "injected controller failure" in summary["failed"]["boom"][0]["error"]
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert [(r["agent"], r["seed"], r["status"]) for r in rows if r["status"] != "ok"] == [
        ("boom", "1", "failed")]
    assert "injected controller failure" in (out / "summary.md").read_text()
    assert_clean(out)


def test_fail_fast_stops_at_the_first_failure(boom_agent, tmp_path):
    out = tmp_path / "o"
    rc = main(["--agent", "boom", "--scenario", "paper-fast", "--steps", "10", "--seeds", "0-3",
               "--out", str(out), "--quiet", "--no-figures", "--fail-fast"])
    assert rc == 1
    recs = finished(out)
    assert sorted((r["key"]["seed"], r["status"]) for r in recs.values()) == [
        (0, "ok"), (1, "failed")]
    assert json.loads((out / "summary.json").read_text())["agents"]["boom"]["episodes"] == 1


# --- the final write -----------------------------------------------------------------------
def test_write_error_in_staging_keeps_the_previous_outputs(tmp_path, monkeypatch, capsys):
    out = tmp_path / "o"
    assert main(BASE + ["--seeds", "0", "--out", str(out)]) == 0
    before = {n: (out / n).read_bytes() for n in ("summary.json", "summary.md", "episodes.csv")}

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(harness.report, "summary_markdown", full)
    assert main(BASE + ["--seeds", "1", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "No space left" in err and "--resume" in err and "\n" not in err
    assert {n: (out / n).read_bytes() for n in before} == before
    assert len(finished(out)) == 2  # the new episode was on disk before the summary
    assert_clean(out)


def test_write_error_during_the_renames_leaves_complete_files(tmp_path, monkeypatch):
    out = tmp_path / "o"
    assert main(BASE + ["--seeds", "0", "--out", str(out)]) == 0
    old = {n: (out / n).read_bytes() for n in ("summary.json", "summary.md", "episodes.csv")}
    calls = []
    real = harness.storage._rename

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(errno.EIO, "Input/output error")
        real(src, dst)

    monkeypatch.setattr(harness.storage, "_rename", flaky)
    assert main(BASE + ["--seeds", "1", "--out", str(out)]) == 1
    for n in old:  # each summary file is the old one or the new one, never partial
        text = (out / n).read_bytes()
        if text != old[n]:
            assert Path(calls[0]).name == n
    json.loads((out / "summary.json").read_text())
    assert len(finished(out)) == 2
    assert_clean(out)
    monkeypatch.setattr(harness.storage, "_rename", real)
    assert main(BASE + ["--seeds", "1", "--out", str(out), "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text())["seeds"] == [0, 1]


def test_stale_staging_folders_are_removed_and_foreign_ones_kept(tmp_path):
    out = tmp_path / "o"
    assert main(BASE + ["--seeds", "0", "--out", str(out)]) == 0
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    folder = OutputFolder(out)
    stale = folder.new_staging()  # as a killed run leaves it: recorded, half written
    (stale / "summary.json").write_text('{"half')
    killed = stale.rename(out / f".robotenv-staging-{dead}-1")
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["staging"] = [killed.name]
    (out / MANIFEST).write_text(json.dumps(manifest))
    legacy = out / f".staging-{dead}-2"  # the previous version's staging folder
    legacy.mkdir()
    foreign = out / f".robotenv-staging-{dead}-3"  # not in the manifest: not ours
    foreign.mkdir()
    (foreign / "keep.txt").write_text("mine")
    assert main(BASE + ["--seeds", "1", "--out", str(out)]) == 0
    assert not killed.exists() and not legacy.exists()
    assert (foreign / "keep.txt").read_text() == "mine"
    assert json.loads((out / "summary.json").read_text())["seeds"] == [0, 1]
    assert len(finished(out)) == 2


# --- interrupts ----------------------------------------------------------------------------
def test_resume_after_an_interrupt_gives_the_same_summary(tmp_path, monkeypatch, capsys):
    args = ["--agent", "tracker", "--scenario", "paper-fast", "--steps", "15", "--seeds",
            "0-4", "--phase-noise", "0.3", "--quiet", "--no-figures"]
    full = tmp_path / "full"
    assert main(args + ["--out", str(full)]) == 0
    part = tmp_path / "part"
    real = OutputFolder.save_episode
    saved = []

    def save_then_sigint(self, key, episode):
        stored = real(self, key, episode)
        saved.append(key["seed"])
        if len(saved) == 2:
            os.kill(os.getpid(), signal.SIGINT)  # as a Ctrl-C after the second episode
        return stored

    monkeypatch.setattr(OutputFolder, "save_episode", save_then_sigint)
    assert main(args + ["--out", str(part)]) == 130
    err = capsys.readouterr().err.strip()
    assert err.startswith("interrupted by SIGINT: 2 of 5") and "\n" not in err, err
    assert json.loads((part / "summary.json").read_text())["seeds"] == [0, 1]
    monkeypatch.setattr(OutputFolder, "save_episode", real)
    ran = []
    real_run = harness.runner.run_episode
    monkeypatch.setattr(harness.runner, "run_episode",
                        lambda *a, **k: ran.append(a[2]) or real_run(*a, **k))
    assert main(args + ["--out", str(part), "--resume"]) == 0
    assert ran == [2, 3, 4]
    a = json.loads((full / "summary.json").read_text())
    b = json.loads((part / "summary.json").read_text())
    assert untimed(a) == untimed(b)
    assert csv_untimed(full / "episodes.csv") == csv_untimed(part / "episodes.csv")
    for s in range(5):
        (pa,) = (full / "trajectories").glob(f"tracker_seed{s}_*.npz")
        (pb,) = (part / "trajectories").glob(f"tracker_seed{s}_*.npz")
        assert pa.name == pb.name
        np.testing.assert_array_equal(Episode.from_npz(pa).poses, Episode.from_npz(pb).poses)
    assert_clean(part)


NEEDS_RAY = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason="the ray backend needs Ray (pip install 'robotenv[scale]')")


def _processes_with(tag: str) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            if tag.encode() in (p / "environ").read_bytes():
                out.append(int(p.name))
        except OSError:
            continue
    return out


def _wait_for(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig, workers, backend", [
    (signal.SIGINT, 1, "process"), (signal.SIGTERM, 1, "process"),
    pytest.param(signal.SIGINT, 2, "process", marks=pytest.mark.slow),
    (signal.SIGTERM, 2, "process"),
    pytest.param(signal.SIGINT, 2, "ray", marks=[pytest.mark.slow, NEEDS_RAY]),
    pytest.param(signal.SIGTERM, 2, "ray", marks=[pytest.mark.slow, NEEDS_RAY]),
])
def test_signal_mid_sweep_keeps_finished_episodes_and_stops_workers(sig, workers, backend,
                                                                     tmp_path):
    out = tmp_path / "o"
    tag = f"ROBOTENV_TEST_TAG={uuid.uuid4().hex}"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env[tag.split("=")[0]] = tag.split("=")[1]
    (out).mkdir()
    (out / "notes.txt").write_text("mine")
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness", "--agent", "tracker", "--scenario", "paper-fast",
         "--steps", "10", "--seeds", "0-999", "--workers", str(workers), "--out", str(out),
         "--no-figures", "--quiet", "--backend", backend],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )
    try:
        assert _wait_for(lambda: any((out / "episodes").glob("*.json"))
                         or proc.poll() is not None, 120), "no episode finished in 120 s"
        assert proc.poll() is None, proc.communicate()
        if sig == signal.SIGINT:  # Ctrl-C: the whole process group gets it
            os.killpg(proc.pid, sig)
        else:  # a service manager: the parent only
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    if backend == "ray":  # Ray's own C++ log lines (first start) may come before ours
        lines = lines[-1:]
    assert len(lines) == 1 and lines[0].startswith(f"interrupted by {sig.name}"), err
    recs = finished(out)
    summary = json.loads((out / "summary.json").read_text())
    assert 1 <= summary["episodes"] == len(recs) < 1000
    assert (out / "notes.txt").read_text() == "mine"
    assert_clean(out)
    leftovers = _processes_with(tag)
    assert _wait_for(lambda: not _processes_with(tag), 20), leftovers


@pytest.mark.slow
def test_failing_episode_in_a_worker_process(boom_agent, tmp_path):
    """Agents registered at run time reach spawned workers; a failure there is recorded."""
    out = tmp_path / "o"
    rc = main(["--agent", "boom", "--scenario", "paper-fast", "--steps", "10", "--seeds", "0-2",
               "--workers", "2", "--out", str(out), "--quiet", "--no-figures"])
    assert rc == 1
    recs = finished(out)
    assert sorted((r["key"]["seed"], r["status"]) for r in recs.values()) == [
        (0, "ok"), (1, "failed"), (2, "ok")]
    assert_clean(out)


def test_outputs_of_the_previous_version_are_adopted(tmp_path):
    """A folder written before the manifest existed: its listed files are replaced, no more."""
    out = tmp_path / "old"
    (out / "trajectories").mkdir(parents=True)
    (out / "figures").mkdir()
    for rel in ("summary.json", "summary.md", "episodes.csv", "figures/tracker.png",
                "trajectories/tracker_seed0.npz"):
        (out / rel).write_text("old")
    (out / "figures" / "thesis.png").write_text("mine")
    (out / "manifest.json").write_text(json.dumps({
        "files": ["summary.json", "summary.md", "episodes.csv", "figures/tracker.png",
                  "trajectories/tracker_seed0.npz", "manifest.json"], "written": "2026-12-01"}))
    assert main(BASE + ["--seeds", "0", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["seeds"] == [0]
    assert not (out / "figures" / "tracker.png").exists()  # old output, not drawn this time
    assert not (out / "manifest.json").exists()
    assert (out / "figures" / "thesis.png").read_text() == "mine"
    assert (out / "trajectories" / "tracker_seed0.npz").read_text() == "old"  # an old episode


def test_sigterm_while_drawing_still_writes_the_summary(tmp_path, monkeypatch, capsys):
    out = tmp_path / "o"
    assert main(BASE[:-1] + ["--seeds", "0", "--out", str(out)]) == 0  # with figures
    old_fig = (out / "figures" / "tracker.png").read_bytes()
    import harness.figures

    def draw_then_term(*_a, **_k):
        os.kill(os.getpid(), signal.SIGTERM)  # arrives in the middle of the figures
        raise AssertionError("the signal handler should have raised")

    monkeypatch.setattr(harness.figures, "write_figures", draw_then_term)
    assert main(BASE[:-1] + ["--seeds", "1", "--out", str(out)]) == 143
    err = capsys.readouterr().err.strip()
    assert err.startswith("interrupted by SIGTERM: 1 of 1") and "\n" not in err
    assert json.loads((out / "summary.json").read_text())["seeds"] == [0, 1]
    assert (out / "figures" / "tracker.png").read_bytes() == old_fig  # kept, not lost
    assert_clean(out)


def test_a_second_run_into_a_busy_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(BASE + ["--seeds", "0", "--out", str(out)]) == 0
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from harness.storage import OutputFolder; "
         f"f = OutputFolder({str(out)!r}); print('held', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")),
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(SystemExit) as exc:
            main(BASE + ["--seeds", "1", "--out", str(out)])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert f"another run (pid {holder.pid})" in err and "\n" not in err
    finally:
        holder.communicate("", timeout=60)
    assert main(BASE + ["--seeds", "1", "--out", str(out)]) == 0  # free again
    assert len(finished(out)) == 2


def test_resume_does_not_reuse_episodes_of_other_code(tmp_path, monkeypatch):
    """An edit to the simulation or controller code changes every key: the old episode stays on
    disk, outside the new summary, and the episode is run again."""
    out = tmp_path / "o"
    assert main(BASE + ["--seeds", "0", "--out", str(out)]) == 0
    old = finished(out)
    assert [r["key"]["code"] for r in old.values()] == [harness.storage.code_fingerprint()]
    monkeypatch.setattr(harness.storage, "code_fingerprint", lambda: "0" * 16)
    assert main(BASE + ["--seeds", "0", "--out", str(out), "--resume"]) == 0
    now = finished(out)
    assert set(old) < set(now) and len(now) == 2
    assert sorted(r["key"]["code"] for r in now.values()) == sorted(
        ["0" * 16, *(r["key"]["code"] for r in old.values())])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [0] and summary["episodes"] == 1
    assert summary["other_episodes"] == 1


def test_damaged_trajectories_are_run_again_on_resume(tmp_path, capsys):
    """A stored .npz that is truncated, damaged inside a still valid zip, or another episode's
    file is found on --resume and run again (the damaged zip used to be reused, then left out
    of the summary with a warning that --quiet hid)."""
    out = tmp_path / "out"
    assert main(BASE + ["--seeds", "0-3", "--out", str(out)]) == 0
    traj = {s: next((out / "trajectories").glob(f"tracker_seed{s}_*.npz")) for s in range(4)}
    good = {s: Episode.from_npz(p).poses for s, p in traj.items()}
    data = bytearray(traj[1].read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(b ^ 0xFF for b in data[mid : mid + 64])
    traj[1].write_bytes(bytes(data))  # a CRC error inside the archive
    assert zipfile.is_zipfile(traj[1])
    traj[2].write_bytes(traj[2].read_bytes()[: mid // 2])  # truncated
    traj[3].write_bytes(traj[0].read_bytes())  # a readable episode of another seed
    capsys.readouterr()
    assert main(BASE + ["--seeds", "0-3", "--out", str(out), "--resume"]) == 0
    err = capsys.readouterr().err
    for s in (1, 2, 3):
        assert f"warning: {traj[s].relative_to(out)} is damaged" in err
        assert "running its episode again" in err
    assert "seed 0, " in err  # the swapped file is named by what it holds
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 4
    for s, p in traj.items():
        np.testing.assert_array_equal(Episode.from_npz(p).poses, good[s])
    assert_clean(out)


def test_failing_episode_in_a_suite_sweep_keeps_the_others(boom_agent, tmp_path, capsys):
    """An agent raising in one episode of a suite sweep: the other episodes are reported, the
    failure is listed, exit 1; a resume runs only the failed episode again."""
    out = tmp_path / "out"
    argv = ["--agent", "boom", "--suite", "v1:train:0", "--sweep",
            "obs_noise=0,0.01", "--seeds", "0-1", "--steps", "5", "--quiet", "--no-figures",
            "--out", str(out)]
    assert main(argv) == 1
    recs = finished(out)
    assert sorted(r["status"] for r in recs.values()) == ["failed"] * 2 + ["ok"] * 2
    md = (out / "suite.md").read_text()
    assert "injected controller failure" in md
    rows = list(csv.DictReader((out / "suite_episodes.csv").open()))
    assert len(rows) == 4 and sum(r["status"] == "ok" for r in rows) == 2
    kept = {p.name: p.read_bytes() for p in (out / "trajectories").glob("*.npz")}
    assert len(kept) == 2
    assert main(argv + ["--resume"]) == 1  # the ok ones reused: their files (and times) kept
    assert {p.name: p.read_bytes() for p in (out / "trajectories").glob("*.npz")} == kept
    assert len(finished(out)) == 4
    assert_clean(out)


def test_unreadable_episode_of_an_earlier_run_is_listed_as_failed(tmp_path, capsys):
    """The summary of a later run in the same folder covers a damaged earlier episode: it is
    listed with the failed ones and warned about under --quiet (it used to vanish)."""
    out = tmp_path / "out"
    assert main(BASE + ["--seeds", "0-1", "--out", str(out)]) == 0
    (p,) = (out / "trajectories").glob("tracker_seed1_*.npz")
    data = bytearray(p.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(b ^ 0xFF for b in data[mid : mid + 64])
    p.write_bytes(bytes(data))
    capsys.readouterr()
    assert main(BASE + ["--seeds", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"warning: {p.relative_to(out)} is unreadable" in err and "--resume" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 2 and summary["seeds"] == [0, 1, 2]
    md = (out / "summary.md").read_text()
    assert f"`tracker` seed 1: stored trajectory {p.relative_to(out)} is unreadable" in md
    assert main(BASE + ["--seeds", "0-2", "--out", str(out), "--resume"]) == 0
    assert json.loads((out / "summary.json").read_text())["episodes"] == 3
    assert_clean(out)
