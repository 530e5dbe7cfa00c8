"""The Ray backend's control flow against a stand-in ``ray`` module (Ray is not installed here).

The stand-in runs each task when its result is awaited; the tests check what the harness asks
of Ray: one ``ray.wait`` per result, every pending task cancelled on fail-fast or interrupt,
and the runtime it started shut down. Real Ray runs are in ``test_evaluate`` (marked slow).
"""

import sys
import types

import pytest

from harness.runner import EpisodeError, EpisodeTask
from harness.sweep import Interrupted, run_sweep
from robotenv.metrics import Episode
from robotenv.scenario import get_scenario


class FakeRay(types.ModuleType):
    def __init__(self):
        super().__init__("ray")
        self.started = self.shut = False
        self.cancelled = []

    def is_initialized(self):
        return self.started

    def init(self, **kwargs):
        self.started = True
        self.init_kwargs = kwargs

    def shutdown(self):
        self.shut = True
        self.started = False

    def remote(self, **options):
        assert options == {"max_retries": 0}

        def wrap(fn):
            return types.SimpleNamespace(remote=lambda *a: Ref(fn, a))
        return wrap

    def wait(self, pending, num_returns=1):
        return pending[:num_returns], pending[num_returns:]

    def get(self, ref):
        return ref.fn(*ref.args)

    def cancel(self, ref, force=False):
        self.cancelled.append(ref.args[1].seed)


class Ref:
    """An object reference: hashable, like Ray's."""

    def __init__(self, fn, args):
        self.fn, self.args = fn, args


@pytest.fixture
def fake_ray(monkeypatch):
    ray = FakeRay()
    monkeypatch.setitem(sys.modules, "ray", ray)
    return ray


def tasks(seeds, bad=()):
    sc = get_scenario("paper-fast")
    return [EpisodeTask("tracker", sc, s, 5, {"kx": -1.0} if s in bad else {}) for s in seeds]


def test_ray_results_arrive_in_order_and_the_runtime_is_shut_down(fake_ray):
    got = []
    res = run_sweep(tasks([0, 1, 2], bad=[1]), backend="ray", workers=2,
                    on_result=lambda i, r: got.append(i))
    assert got == [0, 1, 2] and fake_ray.init_kwargs["num_cpus"] == 2
    assert isinstance(res[0], Episode) and isinstance(res[1], EpisodeError)
    assert fake_ray.shut and not fake_ray.cancelled


def test_ray_fail_fast_cancels_the_rest(fake_ray):
    res = run_sweep(tasks([0, 1, 2, 3], bad=[1]), backend="ray", fail_fast=True)
    assert isinstance(res[1], EpisodeError) and res[2] is None and res[3] is None
    assert fake_ray.cancelled == [2, 3] and fake_ray.shut


def test_ray_interrupt_cancels_and_shuts_down(fake_ray):
    def stop(i, r):
        if i == 0:
            raise Interrupted(15)

    with pytest.raises(Interrupted):
        run_sweep(tasks([0, 1, 2]), backend="ray", on_result=stop)
    assert fake_ray.cancelled == [1, 2] and fake_ray.shut


def test_a_running_ray_cluster_is_left_running(fake_ray):
    fake_ray.started = True
    run_sweep(tasks([0]), backend="ray")
    assert not fake_ray.shut
