"""The intervals over episodes and the three-way verdict (harness.stats)."""

import math

import numpy as np
import pytest

from harness.stats import STATISTICS, VERDICTS, bootstrap_ci, statistic, verdict, wilson_interval


@pytest.mark.parametrize("ci, op, thr, expected", [
    ((0.01, 0.04), "<=", 0.05, "holds"),
    ((0.01, 0.05), "<=", 0.05, "holds"),        # the end on the threshold is on the right side
    ((0.01, 0.05), "<", 0.05, "inconclusive"),  # ... but not for a strict claim
    ((0.04, 0.06), "<=", 0.05, "inconclusive"),
    ((0.051, 0.2), "<=", 0.05, "does not hold"),
    ((0.05, 0.2), "<", 0.05, "does not hold"),
    ((0.74, 1.0), ">", 0.5, "holds"),
    ((0.0, 0.26), ">", 0.5, "does not hold"),
    ((0.0, 0.5), ">", 0.5, "does not hold"),    # 0.5 itself is not above 0.5
    ((0.4, 0.9), ">", 0.5, "inconclusive"),
    ((0.5, 0.9), ">=", 0.5, "holds"),
    ((0.1, 0.49), ">=", 0.5, "does not hold"),
    ((0.0, 0.0), "<=", 0, "holds"),
    ((0.0, 3.0), "<=", 0, "inconclusive"),
    ((2.0, 3.0), "<=", 0, "does not hold"),
    (None, "<=", 0.05, "inconclusive"),
])
def test_verdict_from_the_interval(ci, op, thr, expected):
    assert verdict(ci, op, thr) == expected
    assert expected in VERDICTS


@pytest.mark.parametrize("ci, op, match", [
    ((0.0, 1.0), "=", "op must be one of"),
    ((1.0, 0.0), "<", "low <= high"),
])
def test_verdict_bad_input(ci, op, match):
    with pytest.raises(ValueError, match=match):
        verdict(ci, op, 0.5)


def test_bootstrap_is_seeded():
    x = np.random.default_rng(3).normal(size=25)
    assert bootstrap_ci(x, seed=7) == bootstrap_ci(x, seed=7)
    assert bootstrap_ci(x, seed=7) != bootstrap_ci(x, seed=8)


def test_bootstrap_known_cases():
    assert bootstrap_ci([0.3] * 11) == pytest.approx((0.3, 0.3))
    assert bootstrap_ci([2.5]) == (2.5, 2.5)
    # the worst case: with 11 episodes a resample misses the smallest one with probability
    # (10/11)^11 = 0.35 > 0.025, so the interval of the minimum starts at the observed minimum
    x = [0.07, 0.08, 0.09, 0.1, 0.11, 0.12, 0.13, 0.14, 0.15, 0.16, 0.17]
    lo, hi = bootstrap_ci(x, "min")
    assert lo == 0.07 and 0.07 < hi <= 0.1
    lo, hi = bootstrap_ci(x, "max")
    assert hi == 0.17 and 0.14 <= lo < 0.17
    # the mean of 400 standard normal draws: about +-1.96 / sqrt(400) = +-0.098 around the mean
    y = np.random.default_rng(0).normal(size=400)
    lo, hi = bootstrap_ci(y, resamples=4000)
    assert lo < y.mean() < hi
    assert hi - lo == pytest.approx(2 * 1.96 * y.std() / 20, rel=0.1)
    # infinite values (a robot that never came back) stay usable
    lo, hi = bootstrap_ci([1.0, 2.0, math.inf], "max")
    assert hi == math.inf


@pytest.mark.parametrize("values, kwargs, match", [
    ([], {}, "non-empty"),
    ([[1.0, 2.0]], {}, "1-D"),
    ([1.0, float("nan")], {}, "NaN"),
    ([1.0], {"statistic": "mode"}, "statistic must be one of"),
    ([1.0], {"resamples": 0}, "resamples must be"),
    ([1.0], {"level": 1.0}, "level must be"),
])
def test_bootstrap_bad_input(values, kwargs, match):
    with pytest.raises(ValueError, match=match):
        bootstrap_ci(values, **kwargs)


def test_statistic():
    assert [statistic([1.0, 2.0, 6.0], s) for s in STATISTICS] == [3.0, 2.0, 1.0, 6.0]
    with pytest.raises(ValueError, match="statistic must be one of"):
        statistic([1.0], "sum")


def test_wilson_known_values():
    lo, hi = wilson_interval(11, 11)
    assert lo == pytest.approx(11 / (11 + 1.959964**2), abs=1e-6) and hi == 1.0
    assert wilson_interval(0, 10)[0] == pytest.approx(0.0, abs=1e-12)
    assert wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)


@pytest.mark.parametrize("k, n, match", [(1, 0, "successes must be"), (3, 2, "successes must"),
                                         (-1, 2, "successes must"), (1, -1, "n must be")])
def test_wilson_bad_input(k, n, match):
    with pytest.raises(ValueError, match=match):
        wilson_interval(k, n)


# --- cluster_rate_ci: the success rate's interval with scenarios resampled -----------------
def test_cluster_rate_ci_resamples_whole_clusters():
    from harness.stats import cluster_rate_ci

    # 30 scenarios x 3 seeds, 27 pass every seed, 3 fail every seed: 90 %
    k, n = [3] * 27 + [0] * 3, [3] * 30
    lo, hi = cluster_rate_ci(k, n)
    assert lo <= 0.9 <= hi
    # the same 81 of 90 as independent episodes: the Wilson interval is narrower
    wlo, whi = wilson_interval(81, 90)
    assert hi - lo > whi - wlo
    assert cluster_rate_ci(k, n) == (lo, hi)  # seeded
    # one trial per cluster: the ordinary bootstrap of the rate
    one = [1] * 9 + [0]
    assert cluster_rate_ci(one, [1] * 10) == bootstrap_ci(one)
    # clusters without a trial are dropped; nothing at all is NaN
    assert cluster_rate_ci(k + [0], n + [0]) == (lo, hi)
    assert all(math.isnan(x) for x in cluster_rate_ci([0], [0]))
    assert cluster_rate_ci([2, 2], [2, 2]) == (1.0, 1.0)


@pytest.mark.parametrize("args,kw,match", [
    (([1], [1, 2]), {}, "1-D of one length"),
    (([3], [2]), {}, "0 <= successes <= trials"),
    (([-1], [2]), {}, "0 <= successes <= trials"),
    (([1], [2]), {"resamples": 0}, "resamples must be an int >= 1"),
    (([1], [2]), {"level": 1.0}, r"level must be in \(0, 1\)"),
])
def test_cluster_rate_ci_bad_input(args, kw, match):
    from harness.stats import cluster_rate_ci

    with pytest.raises(ValueError, match=match):
        cluster_rate_ci(*args, **kw)
