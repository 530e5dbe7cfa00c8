"""numba caching on a read-only install: a private temporary cache, one warning, no error."""

import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from robotenv import _numba

ROOT = Path(__file__).resolve().parents[2]

CHILD = """
import warnings
warnings.simplefilter("always")
import robotenv._kernels as k, agents.optim._kernels, agents.mpc._kernels
import numba
print("cache_dir", numba.config.CACHE_DIR)
print("saturate", k.saturate_one(2.0, 0.0, 0.5, 0.7, 2.0))
"""


def _as_non_root() -> list[str] | None:
    """A command prefix that runs a child without root's power over file permissions."""
    if os.geteuid() != 0:
        return []
    unshare = shutil.which("unshare")
    if unshare is None:
        return None
    # a new user namespace with no mapping: the child is 'nobody' there, and root's
    # capabilities (CAP_DAC_OVERRIDE) do not apply to files of the parent namespace
    probe = subprocess.run([unshare, "-U", "true"], capture_output=True)
    return [unshare, "-U"] if probe.returncode == 0 else None


def _read_only_copy(tmp_path: Path) -> tuple[Path, Path]:
    site = tmp_path / "site"
    for pkg in ("robotenv", "agents"):
        shutil.copytree(ROOT / pkg, site / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    home = tmp_path / "home"
    home.mkdir()
    for p in [site, home, *site.rglob("*")]:
        p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    return site, home


def _make_writable(path: Path) -> None:
    for p in [path, *path.rglob("*")]:
        if not p.is_symlink():
            p.chmod(p.stat().st_mode | stat.S_IWUSR)


def test_read_only_install_caches_in_a_private_temporary_directory(tmp_path):
    prefix = _as_non_root()
    if prefix is None:
        pytest.skip("running as root without `unshare -U`: file permissions cannot be tested")
    site, home = _read_only_copy(tmp_path)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(
        HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"), TMPDIR=str(tmp),
        PYTHONPATH=str(site),
    )
    try:
        # the copy really is read-only for the child
        denied = subprocess.run(
            [*prefix, sys.executable, "-c", f"open({str(site / 'robotenv' / 'x')!r}, 'w')"],
            capture_output=True, text=True, env=env,
        )
        assert denied.returncode != 0 and "Permission denied" in denied.stderr
        runs = [
            subprocess.run(
                [*prefix, sys.executable, "-c", CHILD],
                capture_output=True, text=True, env=env, cwd=tmp, timeout=120,
            )
            for _ in range(2)
        ]
    finally:
        _make_writable(tmp_path)
    for run in runs:
        assert run.returncode == 0, run.stderr
        assert "no locator available" not in run.stderr
        assert run.stderr.count("RuntimeWarning: numba cannot cache") == 1, run.stderr
        assert "saturate (0.7, 0.0," in run.stdout
    cache_dir = Path(runs[0].stdout.split("cache_dir ")[1].split()[0])
    assert cache_dir.parent == tmp and cache_dir.name.startswith("robotenv-numba-")
    assert stat.S_IMODE(cache_dir.stat().st_mode) == 0o700
    assert list(cache_dir.rglob("*.nbi")), "nothing was cached"


def test_writable_install_keeps_numbas_own_cache():
    import robotenv._kernels as k

    assert _numba.ensure_cache_dir(k.__file__) is None


def test_a_shared_fallback_directory_is_refused(tmp_path, monkeypatch):
    uid = os.getuid()
    shared = tmp_path / f"robotenv-numba-{uid}"
    shared.mkdir()
    shared.chmod(0o777)  # writable by anyone: its cached code could be anyone's
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    chosen = Path(_numba._private_tmp_dir())
    assert chosen != shared and chosen.parent == tmp_path
    assert stat.S_IMODE(chosen.stat().st_mode) == 0o700
    shared.chmod(0o700)
    assert Path(_numba._private_tmp_dir()) == shared


DEP = """
from numba import njit

@njit(cache=True)
def value():
    return {v}
"""

MAIN = """
from numba import njit
from robotenv._numba import ensure_cache_dir
import dep
ensure_cache_dir(__file__{depends})

@njit(cache=True)
def calls_dep():
    return dep.value()
"""


@pytest.mark.parametrize("track", [True, False])
def test_a_kernel_is_recompiled_when_a_file_it_calls_changes(tmp_path, track):
    """numba checks a cached kernel only against its own file; ``depends`` closes that gap.

    Without it (the control case) the kernel keeps the old compiled callee, which shows the
    test can see the problem.
    """
    (tmp_path / "main.py").write_text(MAIN.format(
        depends=", depends=[dep.__file__]" if track else ""))
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    env.pop("NUMBA_CACHE_DIR", None)

    def run(v: int) -> str:
        (tmp_path / "dep.py").write_text(DEP.format(v=v))
        out = subprocess.run([sys.executable, "-c", "import main; print(main.calls_dep())"],
                             cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
        return out.stdout.strip()

    assert run(1) == "1"
    assert run(1) == "1"  # from the cache
    assert any((tmp_path / "__pycache__").glob("main.calls_dep-*.nbi"))
    assert run(22) == ("22" if track else "1")
