"""The output folder: a manifest of what the tool wrote, one atomic record per episode, staging.

Rules this module enforces (and nothing else in the harness writes into ``--out``):

* **Never delete what it did not write.** ``.robotenv-manifest.json`` in the folder lists every
  file the tool wrote there; only those may be replaced or removed. A file at a path the tool
  wants to write that is not in the manifest is *foreign*: the write is refused with an
  :class:`OutputError` (one line, saying what to do), and the file is left alone.
* **Each finished episode is on disk at once**: ``trajectories/<stem>.npz`` (the recorded
  :class:`~robotenv.metrics.Episode`) then ``episodes/<stem>.json`` (its key and status; written
  last, so a record exists only for a complete trajectory), each written atomically. A failed
  episode gets a record with ``status = "failed"`` and its error.
* **Episode keys**: agent (the string as given, ``:variant`` suffix included), agent options
  (with the SHA-256 of any option that names an existing file, e.g. an RL model), scenario name
  and the SHA-256 of its TOML, seed, steps, reset options, and the code fingerprint
  (:func:`code_fingerprint`: the simulation and controller sources). ``--resume`` reuses the
  finished episodes whose key matches, so a changed controller default never reuses the old
  episodes; those stay on disk, outside the new summary.
* **Summary outputs through a staging folder** ``.robotenv-staging-<pid>-<ns>`` inside the folder
  (recorded in the manifest before it is made): every file is written completely there, then
  each is renamed over its old version (never delete-then-move), then outputs of the previous
  summary that the new one does not have are removed. Staging folders of killed runs are
  removed at the next run.
* One run at a time: ``.robotenv-lock`` is held (``flock``) while a run writes; a second run
  into the same folder is refused with a one-line message. The kernel releases it when the
  process ends, however it ends.
* File names built from agent or scenario names go through :func:`safe_name`, and every path
  is checked to stay inside the folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import json
import os
import re
import shutil
import tempfile
import time
import weakref
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robotenv.io import atomic_write_bytes, atomic_write_text
from robotenv.metrics import Episode

__all__ = [
    "LOCK",
    "MANIFEST",
    "OutputError",
    "OutputFolder",
    "StoredEpisode",
    "check_output_dir",
    "code_fingerprint",
    "episode_key",
    "key_id",
    "safe_name",
]

MANIFEST = ".robotenv-manifest.json"
"""The manifest's file name inside an output folder."""
LEGACY_MANIFEST = "manifest.json"
"""The manifest of earlier versions of the tool (its ``files`` are adopted as the tool's)."""
STAGING_PREFIX = ".robotenv-staging-"
_STAGING_RE = re.compile(r"^(?:\.robotenv-staging-|\.staging-)(\d+)-(\d+)$")
FORMAT = 1
"""Version of the manifest and episode-record layout."""
_rename = os.replace  # the one rename of a commit (a seam for fault-injection tests)


LOCK = ".robotenv-lock"
"""A lock file: one run at a time writes into a folder (released when the run ends or dies)."""


class OutputError(Exception):
    """The output folder cannot be used as asked (a one-line message for the user)."""


class _FolderLock:
    """An exclusive ``flock`` on ``<folder>/.robotenv-lock``, shared within one process."""

    _held: dict[Path, _FolderLock] = {}

    def __init__(self, root: Path, fd: int):
        self.root, self.fd, self.count = root, fd, 0

    @classmethod
    def acquire(cls, root: Path) -> _FolderLock:
        lock = cls._held.get(root)
        if lock is None:
            fd = os.open(root / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                try:
                    other = os.read(fd, 32).decode(errors="replace").strip() or "?"
                finally:
                    os.close(fd)
                raise OutputError(
                    f"another run (pid {other}) is writing into {str(root)!r}; wait for it to "
                    "finish or choose another --out"
                ) from None
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            lock = cls._held[root] = cls(root, fd)
        lock.count += 1
        return lock

    def release(self) -> None:
        self.count -= 1
        if self.count <= 0 and self._held.get(self.root) is self:
            del self._held[self.root]
            with contextlib.suppress(OSError):
                fcntl.flock(self.fd, fcntl.LOCK_UN)
                os.close(self.fd)


def safe_name(text: str, max_len: int = 80) -> str:
    """``text`` as a file-name stem: ``[A-Za-z0-9._-]`` only, no leading dot, never empty."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", str(text)).strip(".-")[:max_len].strip(".-")
    return s or "x"


def _canonical(x: Any) -> Any:
    """JSON-ready, deterministic form of an option value."""
    if isinstance(x, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_canonical(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "item") and callable(x.item):  # numpy scalars
        return x.item()
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return repr(x)


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _option_files(options: Mapping[str, Any]) -> dict[str, str]:
    """SHA-256 of every string option that names an existing file (``x`` or ``x.zip``)."""
    out: dict[str, str] = {}
    for k, v in sorted(options.items()):
        if not isinstance(v, (str, Path)) or not str(v):
            continue
        p = Path(v)
        for cand in (p, p.with_name(p.name + ".zip")):
            try:
                if cand.is_file():
                    out[k] = _file_digest(cand)
                    break
            except OSError:
                continue
    return out


def scenario_digest(scenario_toml: str) -> str:
    """SHA-256 of a scenario's TOML text."""
    return hashlib.sha256(scenario_toml.encode()).hexdigest()


_NOT_IN_EPISODES = frozenset({"robotenv/metrics.py", "robotenv/rendering.py"})
"""Sources that judge or draw a recorded episode but do not make it (left out of the key)."""


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the Python sources of ``robotenv`` and ``agents``.

    Part of every episode key: an episode depends on the simulation and the controller code,
    not only on the options given, so an edit there (a changed default, a fixed bug) must not
    let ``--resume`` reuse episodes recorded before it. The harness's own code (reports,
    figures) and the metrics and rendering modules are left out: they do not change what an
    episode is.
    """
    import agents
    import robotenv

    h = hashlib.sha256()
    for pkg in (robotenv, agents):
        root = Path(pkg.__file__).resolve().parent
        for f in sorted(root.rglob("*.py")):
            if f.relative_to(root.parent).as_posix() in _NOT_IN_EPISODES:
                continue
            h.update(f.relative_to(root.parent).as_posix().encode() + b"\0")
            h.update(f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def episode_key(task: Any) -> dict[str, Any]:
    """The key of an :class:`~harness.runner.EpisodeTask` (see the module docstring)."""
    opts = dict(task.options)
    return {
        "agent": task.agent,
        "options": _canonical(opts),
        "option_files": _option_files(opts),
        "scenario": task.scenario.name,
        "scenario_sha256": scenario_digest(task.scenario.to_toml()),
        "seed": int(task.seed),
        "steps": int(task.n_steps),
        "reset_options": _canonical(dict(task.reset_options)),
        "code": code_fingerprint(),
    }


def key_id(key: Mapping[str, Any]) -> str:
    """A short stable hash of a key (part of the episode's file names)."""
    text = json.dumps(_canonical(key), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def check_output_dir(out: str | Path) -> Path:
    """Create ``out`` if needed and prove it is a writable folder; :class:`OutputError` if not."""
    if not str(out).strip():  # Path("") is the current folder: an empty variable, surely
        raise OutputError(f"--out {str(out)!r} is empty; give a folder path")
    p = Path(out)
    try:
        is_file = p.exists() and not p.is_dir()
    except OSError as exc:  # e.g. a name longer than the file system allows
        raise OutputError(f"--out {str(p)!r} cannot be used: {exc.strerror or exc}") from None
    if is_file:
        raise OutputError(f"--out {str(p)!r} is a file, not a folder; give a folder path")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {str(p)!r} cannot be created: {exc.strerror or exc}") from None
    try:
        fd, tmp = tempfile.mkstemp(prefix=".robotenv-write-test-", dir=p)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputError(f"--out {str(p)!r} is not writable: {exc.strerror or exc}") from None
    return p


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@dataclass(frozen=True)
class StoredEpisode:
    """One episode record read back from the folder."""

    key: dict[str, Any]
    """Its key (:func:`episode_key`)."""
    key_id: str
    """:func:`key_id` of the key."""
    status: str
    """``"ok"`` or ``"failed"``."""
    error: str
    """One-line error of a failed episode (empty if ok)."""
    trajectory: str
    """Path of the ``.npz`` relative to the folder (empty if failed)."""

    @property
    def ok(self) -> bool:
        """Whether the episode finished."""
        return self.status == "ok"


def read_record(root: Path, rel: str) -> StoredEpisode | None:
    """The episode record ``root / rel``, or None if it is missing, damaged or half written.

    A finished record (``ok``) whose trajectory file is missing counts as not run. Read only:
    no lock is taken, so finished records of a folder that a run still writes can be read.
    """
    try:
        data = json.loads((root / rel).read_text())
        s = StoredEpisode(dict(data["key"]), str(data["key_id"]), str(data["status"]),
                          str(data.get("error", "")), str(data.get("trajectory", "")))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    if s.ok and not (s.trajectory and (root / s.trajectory).is_file()):
        return None
    return s


class OutputFolder:
    """An output folder under the rules of the module docstring.

    Opening one checks that it is a writable folder (:func:`check_output_dir`), reads the
    manifest and removes staging folders left by killed runs.
    """

    def __init__(self, out: str | Path):
        self.path = check_output_dir(out)
        self.root = self.path.resolve()
        self._lock = _FolderLock.acquire(self.root)
        self._closer = weakref.finalize(self, self._lock.release)
        self._files: set[str] = set()
        self._outputs: list[str] = []
        self._staging: set[str] = set()
        self._read_manifest()
        if LOCK not in self._files:
            self._files.add(LOCK)
            self._write_manifest()
        self.removed_stale = self._clean_stale_staging()

    def close(self) -> None:
        """Let other runs write into the folder (also done when the object is collected)."""
        self._closer()

    # --- the manifest --------------------------------------------------------------------
    def _read_manifest(self) -> None:
        m = self.path / MANIFEST
        if m.is_file():
            try:
                data = json.loads(m.read_text())
            except (OSError, ValueError) as exc:
                raise OutputError(
                    f"{str(m)!r} is unreadable ({exc}); move it away or use another --out"
                ) from None
            self._files = {str(f) for f in data.get("files", [])}
            self._outputs = [str(f) for f in data.get("outputs", [])]
            self._staging = {str(f) for f in data.get("staging", [])}
            # names claimed by a run killed before it wrote them: nothing there, forget them
            gone = {f for f in self._files if not (self.path / f).exists()}
            if gone:
                self._files -= gone
                self._outputs = [f for f in self._outputs if f not in gone]
                self._write_manifest()
            return
        legacy = self.path / LEGACY_MANIFEST
        if legacy.is_file():  # written by an earlier version of the tool
            try:
                data = json.loads(legacy.read_text())
            except (OSError, ValueError):
                return
            if isinstance(data, dict) and "written" in data and isinstance(data.get("files"),
                                                                           list):
                self._files = {str(f) for f in data["files"]}
                self._outputs = sorted(f for f in self._files if not f.startswith("trajectories/"))

    def _write_manifest(self) -> None:
        data = {
            "tool": "robotenv harness",
            "format": FORMAT,
            "files": sorted(self._files),
            "outputs": list(self._outputs),
            "staging": sorted(self._staging),
        }
        atomic_write_text(self.path / MANIFEST, json.dumps(data, indent=1) + "\n")

    @property
    def files(self) -> list[str]:
        """Paths (relative to the folder) the tool wrote and may replace."""
        return sorted(self._files)

    def owns(self, rel: str) -> bool:
        """Whether ``rel`` was written by the tool."""
        return rel in self._files

    def _target(self, rel: str) -> Path:
        p = (self.path / rel)
        if not p.resolve().is_relative_to(self.root) or ".." in Path(rel).parts or \
                Path(rel).is_absolute():
            raise OutputError(f"refusing to write {rel!r}: outside {str(self.path)!r}")
        return p

    def claim(self, rels: Iterable[str]) -> None:
        """Record ``rels`` as the tool's before writing them; refuse foreign files there."""
        new = []
        for rel in rels:
            p = self._target(rel)
            if rel in self._files:
                continue
            if p.exists() or p.is_symlink():
                raise OutputError(
                    f"{str(p)!r} exists and was not written by this tool (not in "
                    f"{MANIFEST}); move it away or choose another --out"
                )
            new.append(rel)
        if new:
            self._files.update(new)
            self._write_manifest()

    def write_bytes(self, rel: str, data: bytes) -> Path:
        """Claim and write one file atomically."""
        self.claim([rel])
        return atomic_write_bytes(self._target(rel), data)

    def write_text(self, rel: str, text: str) -> Path:
        """Claim and write one text file atomically."""
        self.claim([rel])
        return atomic_write_text(self._target(rel), text)

    def remove(self, rel: str) -> None:
        """Remove ``rel`` if (and only if) the tool wrote it."""
        if rel not in self._files:
            return
        p = self._target(rel)
        if p.is_file() or p.is_symlink():
            p.unlink()
        self._files.discard(rel)
        self._write_manifest()
        parent = p.parent
        while parent != self.path and parent.is_dir() and not any(parent.iterdir()):
            parent.rmdir()
            parent = parent.parent

    # --- episodes ------------------------------------------------------------------------
    @staticmethod
    def episode_stem(key: Mapping[str, Any]) -> str:
        """``<agent>_seed<k>_<key id>`` (safe for any agent name)."""
        return f"{safe_name(key['agent'])}_seed{int(key['seed'])}_{key_id(key)}"

    def save_episode(self, key: Mapping[str, Any], episode: Episode) -> StoredEpisode:
        """Write a finished episode: its trajectory, then its record (both atomic)."""
        stem = self.episode_stem(key)
        traj, rec = f"trajectories/{stem}.npz", f"episodes/{stem}.json"
        self.claim([traj, rec])
        atomic_write_bytes(self._target(traj), episode.to_npz_bytes())
        stored = StoredEpisode(dict(key), key_id(key), "ok", "", traj)
        atomic_write_text(self._target(rec), self._record_text(stored))
        return stored

    def save_failure(self, key: Mapping[str, Any], error: str, details: str = "") -> StoredEpisode:
        """Record a failed episode (replacing an earlier record of the same key)."""
        stem = self.episode_stem(key)
        rec = f"episodes/{stem}.json"
        self.claim([rec])
        stored = StoredEpisode(dict(key), key_id(key), "failed", error, "")
        atomic_write_text(self._target(rec), self._record_text(stored, details))
        self.remove(f"trajectories/{stem}.npz")  # an earlier success of this key is stale now
        return stored

    @staticmethod
    def _record_text(s: StoredEpisode, details: str = "") -> str:
        data = {"format": FORMAT, "key": s.key, "key_id": s.key_id, "status": s.status,
                "error": s.error, "trajectory": s.trajectory}
        if details:
            data["traceback"] = details
        return json.dumps(data, indent=1, sort_keys=True) + "\n"

    def stored_episodes(self) -> dict[str, StoredEpisode]:
        """Every readable episode record the tool wrote here, by key id."""
        out: dict[str, StoredEpisode] = {}
        for rel in sorted(self._files):
            if not (rel.startswith("episodes/") and rel.endswith(".json")):
                continue
            s = read_record(self.path, rel)
            if s is not None:
                out[s.key_id] = s
        return out

    def load_episode(self, stored: StoredEpisode) -> Episode:
        """The recorded episode of a finished record."""
        return Episode.from_npz(self._target(stored.trajectory))

    def check_episode(self, stored: StoredEpisode) -> str | None:
        """Why a finished record's trajectory cannot be reused, or None if it can.

        It must load completely (every member read, so a damaged byte inside a still valid
        zip archive is found, not only a truncated file) and be the episode of its key.
        """
        try:
            ep = self.load_episode(stored)
        except Exception as exc:  # noqa: BLE001 - any damage: the episode is run again
            return f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        k = stored.key
        if (ep.agent, ep.seed, ep.n_steps) != (k.get("agent"), k.get("seed"), k.get("steps")):
            return (f"it holds agent {ep.agent!r}, seed {ep.seed}, {ep.n_steps} steps, not "
                    f"those of its record")
        return None

    # --- staging and summary outputs -----------------------------------------------------
    def _clean_stale_staging(self) -> list[str]:
        removed = []
        for entry in sorted(self.path.iterdir()):
            m = _STAGING_RE.match(entry.name)
            if not m or not entry.is_dir() or entry.is_symlink():
                continue
            ours = entry.name in self._staging or entry.name.startswith(".staging-")
            if ours and not _pid_alive(int(m.group(1))):
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry.name)
        if removed or any(s not in {e.name for e in self.path.iterdir()} for s in self._staging):
            self._staging = {s for s in self._staging if (self.path / s).is_dir()}
            self._write_manifest()
        return removed

    def new_staging(self) -> Path:
        """A fresh staging folder inside the output folder (recorded before it is made)."""
        name = f"{STAGING_PREFIX}{os.getpid()}-{time.time_ns()}"
        self._staging.add(name)
        self._write_manifest()
        d = self.path / name
        d.mkdir()
        return d

    def drop_staging(self, stage: Path) -> None:
        """Remove a staging folder of this run."""
        shutil.rmtree(stage, ignore_errors=True)
        if stage.name in self._staging:
            self._staging.discard(stage.name)
            self._write_manifest()

    def commit(self, stage: Path, keep: Sequence[str] = ()) -> list[str]:
        """Move every file of ``stage`` into place, then drop the previous summary's leftovers.

        All files are complete before the first rename; each rename replaces one old file
        atomically. Foreign files at any of the targets stop the commit before anything moves.
        Previous outputs under the prefixes ``keep`` (e.g. ``"figures/"`` when this summary
        drew none) stay and remain outputs.
        """
        files = sorted(str(p.relative_to(stage)) for p in stage.rglob("*") if p.is_file())
        self.claim(files)
        for rel in files:
            target = self._target(rel)
            target.parent.mkdir(parents=True, exist_ok=True)
            _rename(stage / rel, target)
        kept = [f for f in self._outputs if f not in set(files) and f.startswith(tuple(keep))
                and (self.path / f).is_file()]
        stale = [f for f in self._outputs if f not in set(files) and f not in set(kept)]
        self._outputs = sorted(files + kept)
        self._write_manifest()
        for rel in stale:
            self.remove(rel)
        self.drop_staging(stage)
        return files


def check_free(folder: OutputFolder, rels: Iterable[str]) -> None:
    """Refuse (:class:`OutputError`) if a foreign file sits where the tool will write."""
    for rel in rels:
        p = folder._target(rel)
        if not folder.owns(rel) and (p.exists() or p.is_symlink()):
            raise OutputError(
                f"{str(p)!r} exists and was not written by this tool (not in {MANIFEST}); "
                "move it away or choose another --out"
            )
