"""Pareto utilities: dominance, non-dominated filtering, decision rules, hypervolume."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.optim import (
    compromise,
    dominates,
    hypervolume,
    knee,
    lexicographic,
    nondominated_mask,
    normalize,
    stable_compromise,
    weighted,
)

# A convex 2-objective front f2 = (1 - sqrt(f1))^2-like, hand-made and sorted by f1.
FRONT = np.array([[0.0, 1.0], [0.1, 0.5], [0.3, 0.25], [0.6, 0.1], [1.0, 0.0]])


def test_dominates_basic_and_broadcast():
    assert dominates([0, 0], [1, 1])
    assert dominates([0, 1], [1, 1])
    assert not dominates([1, 1], [1, 1])  # equal: no
    assert not dominates([0, 2], [1, 1])  # incomparable
    out = dominates(np.array([[0, 0], [2, 2]]), np.array([1, 1]))
    np.testing.assert_array_equal(out, [True, False])


def test_constrained_dominance():
    assert dominates([5, 5], [0, 0], ga=0.0, gb=0.1)  # feasible beats infeasible
    assert not dominates([0, 0], [5, 5], ga=0.1, gb=0.0)
    assert dominates([5, 5], [0, 0], ga=0.1, gb=0.2)  # less violation wins
    assert dominates([0, 0], [1, 1], ga=0.3, gb=0.3)  # equal violation: Pareto
    assert not dominates([0, 2], [1, 1], ga=0.3, gb=0.3)
    assert dominates([0, 0], [1, 1], ga=-1.0, gb=0.0)  # negative violation counts as 0


def test_nondominated_mask_hand_made():
    F = np.array([[1, 1], [2, 0], [0, 2], [2, 2], [1, 1], [3, 0]], dtype=float)
    np.testing.assert_array_equal(nondominated_mask(F), [1, 1, 1, 0, 1, 0])
    G = np.array([0, 0.5, 0, 0, 0, 0])
    np.testing.assert_array_equal(nondominated_mask(F, G), [1, 0, 1, 0, 1, 1])


@settings(max_examples=60, deadline=None)
@given(
    F=arrays(np.float64, st.tuples(st.integers(1, 30), st.integers(1, 4)),
             elements=st.integers(0, 5).map(float)),
    use_g=st.booleans(),
    g_seed=st.integers(0, 1000),
)
def test_nondominated_mask_matches_pairwise_definition(F, use_g, g_seed):
    G = None
    if use_g:
        G = np.random.default_rng(g_seed).choice([0.0, 0.0, 0.5, 1.0], size=F.shape[0])
    mask = nondominated_mask(F, G)
    ga = None if G is None else G[:, None]
    gb = None if G is None else G[None, :]
    dom = dominates(F[:, None, :], F[None, :, :], ga, gb)  # dom[i, j]: i dominates j
    np.testing.assert_array_equal(mask, ~dom.any(axis=0))
    assert mask.any()


def test_normalize():
    Z = normalize(np.array([[1.0, 10.0], [3.0, 10.0], [2.0, 10.0]]))
    np.testing.assert_allclose(Z, [[0.0, 0.0], [1.0, 0.0], [0.5, 0.0]])  # constant -> 0
    Z = normalize(np.array([[1.0, 1.0]]), ideal=[0.0, 0.0], nadir=[2.0, 4.0])
    np.testing.assert_allclose(Z, [[0.5, 0.25]])


def test_compromise_picks_closest_to_utopia():
    assert compromise(FRONT) == 2  # normalised (0.3, 0.25)
    assert compromise(FRONT, p=np.inf) == 2
    # Scaling an objective does not change the pick (per-objective normalisation).
    assert compromise(FRONT * [1.0, 1000.0]) == 2


def test_knee():
    assert knee(FRONT) == 2
    # 3 objectives: a point well below the plane through the extremes is the knee.
    F = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.2, 0.2, 0.2], [0.4, 0.4, 0.3]])
    assert knee(F) == 3


def test_weighted_achievement():
    assert weighted(FRONT, [1.0, 1.0]) == 2
    assert weighted(FRONT, [1.0, 0.0]) == 0  # only f1 matters (rho breaks the tie)
    assert weighted(FRONT, [0.0, 1.0]) == 4
    assert weighted(FRONT, [10.0, 1.0]) in (0, 1)  # f1 much more important


def test_lexicographic():
    assert lexicographic(FRONT, 0) == 0
    assert lexicographic(FRONT, 1) == 4
    F = np.array([[0.0, 3.0, 1.0], [0.0, 2.0, 5.0], [1.0, 0.0, 0.0], [0.0, 2.0, 4.0]])
    assert lexicographic(F, 0) == 3  # ties on f0 broken by f1, then f2
    assert lexicographic(F, [0, 2]) == 0  # ties on f0 broken by f2
    # tolerance: within 0.5 (normalised) of the best f0, the best by f1
    assert lexicographic(np.array([[0.0, 5.0], [0.4, 1.0], [1.0, 0.0]]), 0, tolerance=0.5) == 1


def test_stable_pick_prefers_previous_within_tolerance():
    X = np.arange(5.0)[:, None] * np.ones((1, 3))
    assert compromise(FRONT, X=X, previous=X[1], tolerance=0.0) == 2  # tolerance 0: the best
    # normalised distances: 1.0, 0.51, 0.39, 0.62, 1.0 -> within 0.15 of 0.39: members 1, 2
    assert compromise(FRONT, X=X, previous=X[1], tolerance=0.15) == 1
    assert compromise(FRONT, X=X, previous=X[4], tolerance=0.15) == 2  # 3 is out of the band
    assert stable_compromise(FRONT, X, previous=X[3] + 0.1, tolerance=0.3) == 3
    assert stable_compromise(FRONT, X) == 2
    assert knee(FRONT, X=X, previous=X[0], tolerance=10.0) == 0
    assert weighted(FRONT, [1, 1], X=X, previous=X[4], tolerance=10.0) == 4
    assert lexicographic(FRONT, 0, X=X, previous=X[1], tolerance=0.15) == 1


def test_hypervolume_against_hand_values():
    assert hypervolume(np.array([[0.5, 0.5]]), [1.0, 1.0]) == pytest.approx(0.25)
    F = np.array([[0.0, 0.5], [0.5, 0.0]])
    assert hypervolume(F, [1.0, 1.0]) == pytest.approx(0.75)
    assert hypervolume(np.array([[2.0, 0.0]]), [1.0, 1.0]) == 0.0  # beyond the reference
    assert hypervolume(np.array([[0.5, 0.5, 0.5]]), [1, 1, 1]) == pytest.approx(0.125)
    pytest.importorskip("pymoo")
    from pymoo.indicators.hv import HV

    F = np.random.default_rng(0).random((50, 3))
    assert hypervolume(F, [1.1] * 3) == pytest.approx(HV(ref_point=np.full(3, 1.1))(F))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: nondominated_mask(np.zeros(3)), r"F must have shape \(n, n_obj\)"),
        (lambda: nondominated_mask(np.zeros((3, 2)), np.zeros(2)), r"G must have shape \(3,\)"),
        (lambda: compromise(np.zeros((0, 2))), r"F must have shape \(n >= 1, n_obj\)"),
        (lambda: compromise(FRONT, p=0.5), r"p must be >= 1"),
        (lambda: compromise(FRONT, previous=np.zeros(2)), r"previous needs X"),
        (lambda: compromise(FRONT, X=np.zeros((4, 2)), previous=np.zeros(2)),
         r"X must have shape \(5, 2\)"),
        (lambda: compromise(FRONT, tolerance=-1.0), r"tolerance must be >= 0"),
        (lambda: weighted(FRONT, [1.0]), r"weights must be 2 non-negative numbers"),
        (lambda: weighted(FRONT, [0.0, 0.0]), r"not all zero"),
        (lambda: weighted(FRONT, [1.0, 1.0], rho=-1.0), r"rho must be >= 0"),
        (lambda: lexicographic(FRONT, 2), r"order must be distinct objective indices in \[0, 2\)"),
        (lambda: lexicographic(FRONT, [0, 0]), r"order must be distinct"),
        (lambda: hypervolume(FRONT, [1.0, 1.0, 1.0]), r"F must have shape \(n, 3\)"),
    ],
)
def test_bad_calls(call, match):
    with pytest.raises(ValueError, match=match):
        call()
