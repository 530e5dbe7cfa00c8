"""Where numba caches the compiled kernels: somewhere writable, whatever the install.

numba caches ``@njit(cache=True)`` functions beside their source (``__pycache__``) or in the
user's cache directory, and refuses to even decorate them (``RuntimeError: cannot cache function
...: no locator available``) when neither is writable: a read-only install run by a user without
a writable home. Every module with cached kernels calls :func:`ensure_cache_dir` before its first
decorator; in that case it points ``numba.config.CACHE_DIR`` at a private directory of this user
under the system's temporary directory (one warning per process). A ``NUMBA_CACHE_DIR`` set by
the user is numba's first choice and is left alone. The setting is process-wide: numba functions
decorated afterwards, ours or not, cache there too if they have no writable place of their own.

numba checks a cached kernel only against its own source file, so a kernel that calls compiled
functions of another file (``agents/mpc/_kernels.py`` calls ``agents/optim/_kernels.py``) would
keep running stale code after an edit there. ``ensure_cache_dir(__file__, depends=[...])``
records a digest of those files beside the cache and drops the module's cached kernels when it
changes, so they are compiled again.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path

from numba.core import config

__all__ = ["ensure_cache_dir"]

_FALLBACK: str | None = None  # the directory chosen by this module, once chosen


def _probe() -> None:  # a function for numba's locators to look at (they read its line number)
    pass


def _writable_dir(path: str) -> bool:
    """Whether ``path`` exists (or can be made) and a file can be created in it."""
    try:
        os.makedirs(path, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def _locator_classes() -> list[type] | None:
    """The cache locator classes of numba, in its order of preference (``None`` if not found)."""
    from numba.core import caching

    for name in ("CacheImpl", "_CacheImpl"):  # renamed in numba 0.60
        impl = getattr(caching, name, None)
        if impl is not None and hasattr(impl, "_locator_classes"):
            return list(impl._locator_classes)
    return None


def _cache_path(source_file: str) -> str | None:
    """The directory numba caches the functions of ``source_file`` in (``None``: none found)."""
    for cls in _locator_classes() or ():
        loc = cls.from_function(_probe, source_file)
        if loc is not None:
            return loc.get_cache_path()
    return None


def _drop_stale(source_file: str, depends: Sequence[str]) -> None:
    """Drop ``source_file``'s cached kernels if a file in ``depends`` changed since they were made.

    A digest of the ``depends`` files is kept beside the cache.
    """
    path = _cache_path(source_file)
    if path is None:
        return
    h = hashlib.sha256()
    for dep in depends:
        h.update(Path(dep).read_bytes())
    digest = h.hexdigest()
    stem = Path(source_file).stem
    mark = Path(path) / f"{stem}.depends.sha256"
    try:
        if mark.read_text() == digest:
            return
    except OSError:
        pass
    try:
        for f in Path(path).glob(f"{stem}.*"):
            if f.suffix in (".nbi", ".nbc"):
                with contextlib.suppress(FileNotFoundError):  # a parallel process got there
                    f.unlink()
        os.makedirs(path, exist_ok=True)
        tmp = mark.with_name(f"{mark.name}.{os.getpid()}.tmp")
        tmp.write_text(digest)
        os.replace(tmp, mark)
    except OSError:  # a cache numba can read but we cannot clean: say so
        warnings.warn(f"cannot check numba's cache in {path!r} against {list(depends)!r}; "
                      "set NUMBA_CACHE_DIR to a writable directory", RuntimeWarning, stacklevel=3)


def _numba_can_cache(source_file: str) -> bool:
    """Whether one of numba's cache locators accepts functions defined in ``source_file``."""
    locators = _locator_classes()
    if locators is None:  # numba reorganized: check the two usual places
        from numba.misc.appdirs import AppDirs

        user_dir = AppDirs(appname="numba", appauthor=False).user_cache_dir
        in_tree = os.path.join(os.path.dirname(os.path.abspath(source_file)), "__pycache__")
        return bool(config.CACHE_DIR) or _writable_dir(in_tree) or _writable_dir(user_dir)
    return any(cls.from_function(_probe, source_file) is not None for cls in locators)


def _private_tmp_dir() -> str:
    """``<tmp>/robotenv-numba-<uid>``, made by and for this user only; else a fresh one.

    A directory that someone else could write to is refused: numba loads pickled code from
    its cache, so a shared one would let another user run code in this process.
    """
    uid = os.getuid() if hasattr(os, "getuid") else None
    path = Path(tempfile.gettempdir()) / f"robotenv-numba-{uid if uid is not None else 'user'}"
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = os.lstat(path)
        private = (
            stat.S_ISDIR(st.st_mode)
            and (uid is None or st.st_uid == uid)
            and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
        )
        if private and _writable_dir(str(path)):
            return str(path)
    except OSError:
        pass
    return tempfile.mkdtemp(prefix="robotenv-numba-")


def ensure_cache_dir(source_file: str, depends: Sequence[str] = ()) -> str | None:
    """Make sure numba can cache the functions of ``source_file``; return the fallback if used.

    Returns ``None`` when numba's own locators (``NUMBA_CACHE_DIR``, the package's
    ``__pycache__``, the user cache) work, else the temporary directory now in
    ``numba.config.CACHE_DIR``. ``depends``: the other source files whose compiled functions
    ``source_file``'s kernels call; its cached kernels are dropped when one of them changed.
    """
    chosen = _ensure_location(source_file)
    if depends:
        _drop_stale(source_file, depends)
    return chosen


def _ensure_location(source_file: str) -> str | None:
    global _FALLBACK
    if _FALLBACK is not None and config.CACHE_DIR == _FALLBACK:
        return _FALLBACK
    if _numba_can_cache(source_file):
        return None
    try:
        chosen = _private_tmp_dir()
    except OSError as exc:
        raise RuntimeError(
            f"numba cannot cache the kernels of {source_file!r}: the package folder, the user "
            f"cache and the temporary directory are not writable ({exc}); set NUMBA_CACHE_DIR "
            "to a writable directory"
        ) from exc
    config.CACHE_DIR = chosen
    _FALLBACK = chosen
    warnings.warn(
        f"numba cannot cache beside {os.path.dirname(source_file)!r} nor in the user cache "
        f"(not writable): caching compiled kernels in {chosen!r} instead (set NUMBA_CACHE_DIR "
        "to choose)",
        RuntimeWarning,
        stacklevel=2,
    )
    return chosen
