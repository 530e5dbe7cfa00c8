"""MOPSO: ZDT fronts, repository invariants, grid, roulette, truncation, mutation, pbest rule."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.optim import (
    MOPSO,
    FunctionalProblem,
    MOPSOOptions,
    hypervolume,
    minimize_mopso,
    nondominated_mask,
)
from agents.optim import _kernels as K
from agents.optim.mopso import (
    grid_indices,
    mutation_probability,
    select_leaders,
    truncate_crowded,
)

pymoo_problems = pytest.importorskip("pymoo.problems")

REF2 = np.array([1.1, 1.1])


def pymoo_problem(name, **kw):
    z = pymoo_problems.get_problem(name, **kw)
    return z, FunctionalProblem(lambda X: z.evaluate(X), z.xl, z.xu, z.n_obj)


def check_repository(res, prob, cap):
    assert 1 <= res.X.shape[0] <= cap
    assert res.X.shape[1] == prob.n_dims and res.F.shape == (res.X.shape[0], prob.n_objectives)
    assert np.all(nondominated_mask(res.F, res.G)), "repository is not mutually non-dominated"
    assert np.all(res.X >= prob.lower) and np.all(res.X <= prob.upper)
    out = prob.evaluate(res.X)
    F = out[0] if isinstance(out, tuple) else out
    np.testing.assert_array_equal(F, res.F)  # objective values belong to the positions


# ---------------------------------------------------------------------------------------------
# ZDT1/2/3 (30 variables), pymoo's true fronts. Budget: 100 particles x (100 + 1) evaluations.
# Thresholds: minimum over 20 seeds was 0.970 / 0.958 / 0.925, NSGA-II at the same budget
# reaches about 0.97 / 0.91-0.93 / 0.97 (see scripts/_bench_optim.py).
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "threshold"), [("zdt1", 0.95), ("zdt2", 0.93), ("zdt3", 0.90)])
@pytest.mark.parametrize("seed", range(3))
def test_zdt_front(name, threshold, seed):
    z, prob = pymoo_problem(name)
    assert prob.n_dims == 30
    res = MOPSO().minimize(prob, rng=seed)
    check_repository(res, prob, 100)
    assert res.G is None and res.n_iter == 100 and res.n_evals == 100 * 101
    frac = hypervolume(res.F, REF2) / hypervolume(z.pareto_front(), REF2)
    assert frac >= threshold


def zdt1_interior(X):
    """ZDT1 with the optimal tail at x_i = 0.37 instead of on the bound."""
    f1 = X[:, 0]
    g = 1.0 + 9.0 * np.mean(np.abs(X[:, 1:] - 0.37) / 0.63, axis=1)
    return np.column_stack([f1, g * (1.0 - np.sqrt(f1 / g))])


@pytest.mark.parametrize(
    "options", [MOPSOOptions.paper(), MOPSOOptions()], ids=["paper", "default"]
)
def test_paper_settings_on_interior_optimum(options):
    # min over 20 seeds: 0.924 (paper), 0.957 (default)
    prob = FunctionalProblem(zdt1_interior, np.zeros(30), np.ones(30), 2)
    x = np.linspace(0.0, 1.0, 1000)
    true = hypervolume(np.column_stack([x, 1.0 - np.sqrt(x)]), REF2)
    fr = [hypervolume(MOPSO(options).minimize(prob, rng=s).F, REF2) / true for s in range(2)]
    assert min(fr) >= 0.88


def test_three_objectives_dtlz2():
    z, prob = pymoo_problem("dtlz2", n_var=12, n_obj=3)
    res = MOPSO().minimize(prob, rng=0)
    check_repository(res, prob, 100)
    true = 1.1**3 - np.pi / 6.0  # the front is the unit sphere's positive octant
    assert hypervolume(res.F, np.full(3, 1.1)) / true >= 0.7  # measured 0.76-0.80


# ---------------------------------------------------------------------------------------------
# Repository semantics, constraints, bounds, repair, warm start, determinism
# ---------------------------------------------------------------------------------------------


class Recorder:
    def __init__(self, f):
        self.f = f
        self.X = []
        self.F = []

    def __call__(self, X):
        self.X.append(np.array(X, copy=True))
        out = self.f(X)
        self.F.append(np.array(out[0] if isinstance(out, tuple) else out, copy=True))
        return out


def test_unbounded_repository_is_the_nondominated_set_of_all_evaluations():
    rec = Recorder(lambda X: pymoo_problems.get_problem("zdt1", n_var=5).evaluate(X))
    opts = MOPSOOptions(n_particles=10, max_iter=20, repository_size=10_000)
    res = minimize_mopso(rec, np.zeros(5), np.ones(5), n_objectives=2, options=opts, rng=0)
    F = np.concatenate(rec.F)
    uniq = np.unique(F, axis=0)
    expected = uniq[nondominated_mask(uniq)]
    got = np.unique(res.F, axis=0)
    assert got.shape[0] == res.F.shape[0]  # no duplicates kept
    np.testing.assert_array_equal(got, expected)


def test_truncation_keeps_the_repository_size():
    rec = Recorder(lambda X: pymoo_problems.get_problem("zdt1", n_var=5).evaluate(X))
    opts = MOPSOOptions(n_particles=20, max_iter=30, repository_size=15)
    res = minimize_mopso(rec, np.zeros(5), np.ones(5), n_objectives=2, options=opts, rng=0)
    assert res.F.shape[0] == 15
    assert np.all(nondominated_mask(res.F))


def test_constraints_feasibility_first():
    # min (x0, x1) s.t. x0 + x1 >= 1: the front is the segment x0 + x1 = 1.
    def f(X):
        return X[:, :2].copy(), np.maximum(1.0 - X[:, 0] - X[:, 1], 0.0)

    prob = FunctionalProblem(f, np.zeros(3), np.ones(3), 2)
    res = MOPSO(MOPSOOptions(n_particles=40, max_iter=60, repository_size=50)).minimize(
        prob, rng=0
    )
    assert res.G is not None and np.all(res.G == 0.0)
    check_repository(res, prob, 50)
    excess = res.F.sum(axis=1) - 1.0  # 20 seeds: median <= 0.017, max <= 0.062
    assert np.median(excess) < 0.05 and np.max(excess) < 0.15
    assert np.ptp(res.F[:, 0]) > 0.8  # spread along the front


def test_infeasible_only_keeps_least_violation():
    def f(X):  # never feasible; the violation is minimal (0.5) for x2 = 0
        return X[:, :2].copy(), 0.5 + X[:, 2]

    res = minimize_mopso(f, np.zeros(3), np.ones(3), n_objectives=2,
                         options=MOPSOOptions(n_particles=20, max_iter=30), rng=0)
    assert np.all(res.G == res.G[0])  # non-dominated infeasible members share one violation
    assert res.G[0] < 0.5 + 1e-3


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), bound_velocity=st.sampled_from(["reflect", "clip"]))
def test_bounds_and_repair_respected(seed, bound_velocity):
    rng = np.random.default_rng(seed)
    lower = rng.uniform(-2.0, 0.0, 4)
    upper = lower + rng.uniform(0.5, 2.0, 4)

    def repair(X):
        X[:, 3] = np.round(X[:, 3] * 4.0) / 4.0  # a grid on the last variable
        np.clip(X, lower, upper, out=X)

    rec = Recorder(lambda X: np.column_stack([X.sum(axis=1), -X[:, 0] + X[:, 1] ** 2]))
    opts = MOPSOOptions(n_particles=12, max_iter=15, repository_size=10,
                        bound_velocity=bound_velocity, v_max=0.5)
    res = minimize_mopso(rec, lower, upper, n_objectives=2, options=opts, rng=seed,
                         repair=repair)
    for X in rec.X:
        assert np.all(X >= lower) and np.all(X <= upper)
        np.testing.assert_array_equal(X[:, 3], np.clip(np.round(X[:, 3] * 4) / 4, lower[3],
                                                       upper[3]))
    assert np.all(res.X >= lower) and np.all(res.X <= upper)


def test_warm_start_seed_enters_the_repository():
    z, prob = pymoo_problem("zdt1")
    seed = np.zeros(30)
    seed[0] = 0.3  # on the true front
    res = MOPSO(MOPSOOptions(max_iter=0)).minimize(prob, rng=0, init=seed)
    assert np.any(np.all(res.X == seed, axis=1))
    assert res.n_evals == 100


def test_same_seed_same_result():
    _, prob = pymoo_problem("zdt2")
    m = MOPSO(MOPSOOptions(n_particles=30, max_iter=30))
    a, b = m.minimize(prob, rng=4), m.minimize(prob, rng=4)
    c = MOPSO(MOPSOOptions(n_particles=30, max_iter=30)).minimize(prob, rng=5)
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.F, b.F)
    assert a.F.shape != c.F.shape or not np.array_equal(a.F, c.F)


# ---------------------------------------------------------------------------------------------
# Grid
# ---------------------------------------------------------------------------------------------


def test_grid_indices_hand_made():
    F = np.array([[0.0, 0.0], [1.0, 1.0], [0.55, 0.25], [0.99, 0.01], [-1.0, 2.0]])
    ids = grid_indices(F, [0.0, 0.0], [1.0, 1.0], 10)
    # cell = floor((f - lo) / width * n_div), clipped to [0, n_div - 1]; id = c0 + 10 * c1
    np.testing.assert_array_equal(ids, [0, 99, 5 + 10 * 2, 9, 0 + 10 * 9])
    ids3 = grid_indices(np.array([[0.5, 0.5, 0.5]]), np.zeros(3), np.ones(3), 4)
    assert ids3[0] == 2 + 2 * 4 + 2 * 16
    # a zero-width objective puts everything in cell 0
    assert np.all(grid_indices(np.array([[0.3, 2.0], [0.6, 2.0]]), [0, 2], [1, 2], 10) < 10)


def test_grid_rebuilt_only_when_a_member_falls_outside():
    RFt = np.array([[0.0, 1.0, 0.5], [1.0, 0.0, 0.5]])
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    assert K.grid_update(RFt, 3, lo, hi, 0.0)  # empty grid: built
    np.testing.assert_array_equal(lo, [0.0, 0.0])
    np.testing.assert_array_equal(hi, [1.0, 1.0])
    RFt[:, 2] = [0.2, 0.3]  # inside: kept
    assert not K.grid_update(RFt, 3, lo, hi, 0.0)
    RFt[:, 2] = [-0.5, 0.3]  # outside: rebuilt around the members, inflated by 10 %
    assert K.grid_update(RFt, 3, lo, hi, 0.1)
    np.testing.assert_allclose(lo, [-0.5 - 0.15, 0.0 - 0.1])
    np.testing.assert_allclose(hi, [1.0 + 0.15, 1.0 + 0.1])


# ---------------------------------------------------------------------------------------------
# Roulette
# ---------------------------------------------------------------------------------------------


def test_roulette_fitness_ten_over_members():
    ids = np.array([5, 5, 5, 5, 7, 9, 9])  # cube sizes 4, 1, 2
    picks = select_leaders(ids, 200_000, np.random.default_rng(0))
    freq = np.bincount(picks, minlength=7) / picks.size
    cube_fit = np.array([10 / 4, 10 / 1, 10 / 2])
    p_cube = cube_fit / cube_fit.sum()
    expected = np.array([p_cube[0] / 4] * 4 + [p_cube[1]] + [p_cube[2] / 2] * 2)
    np.testing.assert_allclose(freq, expected, atol=0.004)  # ~4 sigma at n = 2e5


def test_roulette_edges_and_fresh_sum():
    order, starts, counts = np.arange(3), np.array([0, 1, 2]), np.array([1, 1, 1])
    out = np.empty(3, np.int64)
    u = np.array([0.0, 0.5, np.nextafter(1.0, 0.0)])
    K.roulette(order, starts, counts, 3, u, np.zeros(3), out)
    np.testing.assert_array_equal(out, [0, 1, 2])
    # calling again gives the same answer: the running sum starts at zero every call
    K.roulette(order, starts, counts, 3, u, np.zeros(3), out)
    np.testing.assert_array_equal(out, [0, 1, 2])


# ---------------------------------------------------------------------------------------------
# Truncation
# ---------------------------------------------------------------------------------------------


def test_truncation_removes_from_the_most_crowded_cube():
    ids = np.array([5, 5, 5, 5, 7, 9, 9])
    for seed in range(20):
        kept = truncate_crowded(ids, 5, seed)  # 4,1,2 -> 3,1,2 -> 2,1,2
        assert kept.size == 5
        np.testing.assert_array_equal(np.bincount(ids[kept], minlength=10)[[5, 7, 9]], [2, 1, 2])
        kept = truncate_crowded(ids, 3, seed)  # -> 1,1,1
        np.testing.assert_array_equal(np.bincount(ids[kept], minlength=10)[[5, 7, 9]], [1, 1, 1])
    np.testing.assert_array_equal(truncate_crowded(ids, 10, 0), np.arange(7))


def test_truncation_breaks_ties_uniformly():
    ids = np.array([1, 1, 2, 2, 3])
    removed = np.zeros(5)
    for seed in range(4000):
        kept = truncate_crowded(ids, 4, seed)
        removed[np.setdiff1d(np.arange(5), kept)] += 1
    assert removed[4] == 0  # the lone member of cube 3 is never removed
    np.testing.assert_allclose(removed[:4] / 4000, 0.25, atol=0.03)


# ---------------------------------------------------------------------------------------------
# Mutation
# ---------------------------------------------------------------------------------------------


def test_mutation_schedule():
    assert mutation_probability(0, 100, 0.5) == 1.0
    assert mutation_probability(25, 100, 0.5) == pytest.approx(0.5**1.5)
    assert mutation_probability(49, 100, 0.5) == pytest.approx((1 / 50) ** 1.5)
    assert mutation_probability(50, 100, 0.5) == 0.0
    assert mutation_probability(80, 100, 0.5) == 0.0
    assert mutation_probability(0, 100, 0.0) == 0.0
    p = [mutation_probability(g, 200, 0.3) for g in range(200)]
    assert np.all(np.diff(p) <= 0.0)


def test_mutation_range_both_sides_and_rate():
    rng = np.random.default_rng(0)
    n, d = 20_000, 3
    lower, upper = np.zeros(d), np.full(d, 10.0)
    X0 = np.full((n, d), 5.0)
    X = X0.copy()
    prob = 0.3
    K.mutate(X, prob, lower, upper, rng.random(n), rng.random(n), rng.random(n))
    changed = X != X0
    assert np.all(changed.sum(axis=1) <= 1)  # at most one dimension per particle
    assert abs(changed.any(axis=1).mean() - prob) < 0.015
    vals = X[changed]
    # range x -/+ prob * width = [2, 8]: both limits reached (a port's upper-limit bug is not)
    assert vals.min() >= 2.0 and vals.max() <= 8.0
    assert vals.min() < 2.05 and vals.max() > 7.95
    assert abs(np.mean(vals) - 5.0) < 0.05
    # clipped at the bounds: a particle at the lower bound only mutates upwards
    X = np.zeros((n, d))
    K.mutate(X, 1.0, lower, upper, np.zeros(n), rng.random(n), rng.random(n))
    assert X.min() >= 0.0 and X.max() <= 10.0 and X.max() > 9.9


# ---------------------------------------------------------------------------------------------
# Personal best rule and archive insertion
# ---------------------------------------------------------------------------------------------


def test_pbest_rule():
    PF = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    F = np.array([[0.5, 0.5], [2.0, 2.0], [0.5, 2.0], [0.5, 2.0]])  # dominates, dominated, neither
    PX, X = np.zeros((4, 1)), np.arange(1.0, 5.0)[:, None]
    PG, G = np.zeros(4), np.zeros(4)
    K.update_pbest(PX, PF, PG, X, F, G, np.array([0.9, 0.0, 0.9, 0.1]))
    np.testing.assert_array_equal(PX[:, 0], [1.0, 0.0, 0.0, 4.0])
    np.testing.assert_array_equal(PF[3], [0.5, 2.0])
    # feasibility first: an infeasible new point never replaces a feasible pbest
    PF, PX, PG = np.ones((1, 2)), np.zeros((1, 1)), np.zeros(1)
    K.update_pbest(PX, PF, PG, np.ones((1, 1)), np.zeros((1, 2)), np.ones(1), np.zeros(1))
    assert PX[0, 0] == 0.0


@settings(max_examples=40, deadline=None)
@given(
    F=st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6), st.integers(0, 3)),
               min_size=1, max_size=40),
    split=st.integers(1, 5),
)
def test_archive_insert_matches_brute_force(F, split):
    F = np.array(F, dtype=np.float64)
    n_all = F.shape[0]
    RX, RFt, RG = np.empty((n_all, 1)), np.empty((3, n_all)), np.empty(n_all)
    code = np.empty(n_all, np.int8)
    n = 0
    for chunk in np.array_split(np.arange(n_all), split):  # several insertion calls
        if chunk.size:
            n = K.archive_insert(RX, RFt, RG, n, chunk[:, None].astype(float), F[chunk],
                                 np.zeros(chunk.size), code)
    got = RFt[:, :n].T
    uniq = np.unique(F, axis=0)
    np.testing.assert_array_equal(np.unique(got, axis=0), uniq[nondominated_mask(uniq)])
    assert np.unique(got, axis=0).shape[0] == n  # no duplicates
    np.testing.assert_array_equal(F[RX[:n, 0].astype(int)], got)  # positions travel along


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_particles": 1}, r"n_particles must be an int >= 2, got 1"),
        ({"max_iter": -2}, r"max_iter must be an int >= 0, got -2"),
        ({"repository_size": 0}, r"repository_size must be an int >= 1, got 0"),
        ({"n_div": 0}, r"n_div must be an int >= 1, got 0"),
        ({"w": 3.0}, r"w must be in \[0.0, 2.0\], got 3.0"),
        ({"c1": -0.5}, r"c1 must be in \[0.0, 10.0\]"),
        ({"p_mut": 1.5}, r"p_mut must be in \[0.0, 1.0\], got 1.5"),
        ({"v_max": 0.0}, r"v_max must be in \(0.0, 1.0\]"),
        ({"grid_inflation": -0.1}, r"grid_inflation must be in \[0.0, inf\]"),
        ({"bound_velocity": "bounce"}, r"bound_velocity must be one of"),
        ({"warm_fraction": -0.1}, r"warm_fraction must be in \[0.0, 1.0\]"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MOPSOOptions(**kwargs)


def _two(X):
    return np.column_stack([X[:, 0], 1.0 - X[:, 0]])


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: minimize_mopso(_two, np.zeros(2), np.ones(2)), r"needs n_objectives"),
        (lambda: minimize_mopso(_two, np.zeros(2), np.ones(2), n_objectives=1),
         r"MOPSO needs problem.n_objectives >= 2, got 1"),
        (lambda: minimize_mopso(_two, np.zeros(2), np.ones(2), n_objectives=3),
         r"evaluate returned F of shape \(100, 2\), expected \(100, 3\)"),
        (lambda: minimize_mopso(lambda X: (_two(X), np.zeros(3)), np.zeros(2), np.ones(2),
                                n_objectives=2), r"evaluate returned G of shape \(3,\)"),
        (lambda: minimize_mopso(_two, np.zeros(2), np.ones(2), n_objectives=2,
                                init=np.zeros(5)), r"init must have shape"),
        (lambda: MOPSO(MOPSOOptions(n_div=1000)).minimize(
            FunctionalProblem(lambda X: X, np.zeros(7), np.ones(7), 7)),
         r"n_div \*\* n_objectives must be < 2\*\*62"),
        (lambda: select_leaders(np.array([], np.int64), 3, 0), r"cube_ids is empty"),
    ],
)
def test_bad_calls(call, match):
    with pytest.raises(ValueError, match=match):
        call()
