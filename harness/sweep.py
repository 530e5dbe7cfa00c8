"""Run many episodes: serially, in local worker processes, or as Ray tasks; stop them cleanly.

:func:`run_sweep` hands every result (an episode or its :class:`~harness.runner.EpisodeError`)
to a callback the moment it arrives, so the caller can store it at once. :func:`interrupts`
turns SIGINT and SIGTERM into an :class:`Interrupted` exception in the main thread (held back
while a result is being stored, :func:`deferred_signals`); whatever
the exception, :func:`run_sweep` stops its workers before it propagates (worker processes are
terminated, Ray tasks cancelled and a Ray runtime it started shut down), so nothing is left
running. Workers ignore SIGINT: a Ctrl-C in the terminal reaches every process of the group,
and only the parent decides what happens.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

from harness.runner import EpisodeError, EpisodeTask, run_task
from robotenv.metrics import Episode

__all__ = ["BACKENDS", "Interrupted", "Result", "deferred_signals", "import_ray", "interrupts",
           "run_sweep"]

BACKENDS = ("process", "ray")
"""Where episodes run: local processes (or this one, with one worker) or Ray tasks."""

Result = Episode | EpisodeError
"""What one task gives: its episode, or the error it failed with."""


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived; :attr:`signum` says which (exit code ``128 + signum``)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        """The conventional exit code: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


_deferral = {"depth": 0, "pending": None}


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold back :class:`Interrupted` inside the block (storing one result is not cut short).

    A signal that arrives inside is raised when the outermost such block ends.
    """
    _deferral["depth"] += 1
    try:
        yield
    finally:
        _deferral["depth"] -= 1
        pending = _deferral["pending"]
        if not _deferral["depth"] and pending is not None:
            _deferral["pending"] = None
            raise Interrupted(pending)


@contextlib.contextmanager
def interrupts() -> Iterator[None]:
    """Raise :class:`Interrupted` on SIGINT/SIGTERM inside the block (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        if _deferral["depth"]:
            _deferral["pending"] = signum
            return
        raise Interrupted(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def import_ray():
    """Import Ray or fail with the install hint."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            "the ray backend needs Ray: pip install ray (or pip install 'robotenv[scale]')"
        ) from exc
    return ray


def _registry() -> dict[str, str]:
    import agents

    return {n: agents.target(n) for n in agents.available(with_variants=True)}


def _remote_task(registry: Mapping[str, str], task: EpisodeTask) -> Episode:
    """Run a task in a worker, with the agents registered in the parent at submission."""
    import agents

    known = set(agents.available(with_variants=True))
    for name, target in registry.items():
        if name not in known:
            agents.register(name, target)
    return run_task(task)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's processes now (queued and running tasks are dropped)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(5.0)
            if p.is_alive():
                p.kill()
                p.join(5.0)


def run_sweep(
    tasks: Sequence[EpisodeTask],
    *,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    on_result: Callable[[int, Result], None] | None = None,
    fail_fast: bool = False,
    step_progress: Callable[[int], None] | None = None,
) -> list[Result | None]:
    """Run every task; return the results in task order (``None``: not run).

    ``workers == 1`` with the process backend runs in this process; more workers use a
    ``ProcessPoolExecutor`` with the ``spawn`` start method (safe with threads and compiled
    code). ``backend="ray"`` submits the tasks to the cluster at ``ray_address`` (or a local
    one with ``workers`` CPUs). ``on_result(index, result)`` is called in this process as each
    task finishes. A failed episode is a result like any other; with ``fail_fast`` the sweep
    stops at the first one (the tasks not yet finished stay ``None``). ``step_progress`` is
    called after every step, in serial runs only. Results do not depend on the backend
    (except the measured controller times).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    results: list[Result | None] = [None] * len(tasks)

    def deliver(i: int, res: Result) -> bool:
        results[i] = res
        if on_result is not None:
            with deferred_signals():
                on_result(i, res)
        return fail_fast and isinstance(res, EpisodeError)

    if not tasks:
        return results
    if backend == "ray":
        _run_ray(tasks, workers, ray_address, deliver)
        return results
    if workers == 1 or len(tasks) == 1:
        for i, task in enumerate(tasks):
            try:
                res: Result = run_task(task, step_progress)
            except EpisodeError as exc:
                res = exc
            if deliver(i, res):
                break
        return results
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx,
                               initializer=_ignore_sigint)
    registry = _registry()
    try:
        futures = {pool.submit(_remote_task, registry, t): i for i, t in enumerate(tasks)}
        pending = set(futures)
        stop = False
        while pending and not stop:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=futures.__getitem__):
                try:
                    res = fut.result()
                except EpisodeError as exc:
                    res = exc
                except Exception as exc:  # a worker died (BrokenProcessPool) or similar
                    t = tasks[futures[fut]]
                    res = EpisodeError(f"episode of {t.describe()} failed: "
                                       f"{type(exc).__name__}: {exc}")
                stop = deliver(futures[fut], res) or stop
        if stop:
            _stop_pool(pool)
        else:
            pool.shutdown(wait=True)
    except BaseException:
        _stop_pool(pool)
        raise
    return results


def _run_ray(tasks: Sequence[EpisodeTask], workers: int, ray_address: str | None,
             deliver: Callable[[int, Result], bool]) -> None:
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "logging_level": logging.WARNING}
        if ray_address:
            kwargs["address"] = ray_address
        else:
            kwargs["num_cpus"] = workers
        # ray.init installs its own SIGTERM handler in the driver (it logs and aborts, exit 134,
        # so no summary is written); put back the handlers that were in force before
        handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        ray.init(**kwargs)
        for s, h in handlers.items():
            if h is not None:
                signal.signal(s, h)
        started = True
    pending: list[Any] = []
    try:
        remote = ray.remote(max_retries=0)(_remote_task)
        registry = _registry()
        refs = [remote.remote(registry, t) for t in tasks]
        index = {r: i for i, r in enumerate(refs)}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                i = index[r]
                try:
                    res: Result = ray.get(r)
                except Exception as exc:  # RayTaskError wraps the EpisodeError (its .cause)
                    cause = getattr(exc, "cause", exc)
                    res = cause if isinstance(cause, EpisodeError) else EpisodeError(
                        f"episode of {tasks[i].describe()} failed: {type(cause).__name__}: "
                        f"{cause}")
                if deliver(i, res):
                    raise _Stop
    except _Stop:
        pass
    finally:
        for r in pending:
            with contextlib.suppress(Exception):
                ray.cancel(r, force=True)
        if started:
            ray.shutdown()


class _Stop(Exception):
    """Internal: fail-fast stop of a Ray sweep."""
