"""PSO: known optima, bounds/repair invariants, warm start, batching, determinism, bad options."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.optim import PSO, FunctionalProblem, PSOOptions, initial_swarm, minimize_pso

SHIFT = np.array([1.234, -2.1, 0.77, 1.5, -0.3])


def sphere(X, c):
    return np.sum((X - c) ** 2, axis=-1)


def rastrigin(X, c):
    Z = X - c
    return 10.0 * Z.shape[-1] + np.sum(Z**2 - 10.0 * np.cos(2.0 * np.pi * Z), axis=-1)


def rosenbrock(X, c):
    Z = X - c + 1.0  # minimum 0 at X = c
    return np.sum(100.0 * (Z[..., 1:] - Z[..., :-1] ** 2) ** 2 + (1.0 - Z[..., :-1]) ** 2, axis=-1)


def box(d, half):
    return -half * np.ones(d), half * np.ones(d)


# ---------------------------------------------------------------------------------------------
# Known optima (tolerances measured over 20 seeds with a margin of 10-100x)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_sphere_20d(seed):
    c = np.linspace(-2.0, 2.0, 20)
    res = minimize_pso(lambda X: sphere(X, c), *box(20, 5.0),
                       options=PSOOptions(n_particles=40, max_iter=300), rng=seed)
    assert res.f < 1e-5
    assert np.max(np.abs(res.x - c)) < 1e-2
    assert res.n_iter == 300 and res.n_evals == 40 * 301


@pytest.mark.parametrize("seed", range(10))
def test_shifted_rastrigin_3d(seed):
    c = SHIFT[:3]
    res = minimize_pso(lambda X: rastrigin(X, c), *box(3, 5.12),
                       options=PSOOptions(n_particles=60, max_iter=150), rng=seed)
    assert res.f < 1e-6
    assert np.max(np.abs(res.x - c)) < 1e-3


@pytest.mark.parametrize("seed", range(10))
def test_shifted_rosenbrock_2d(seed):
    c = SHIFT[:2]
    res = minimize_pso(lambda X: rosenbrock(X, c), *box(2, 5.0),
                       options=PSOOptions(n_particles=40, max_iter=300), rng=seed)
    assert res.f < 1e-5
    assert np.max(np.abs(res.x - c)) < 2e-2


def test_problem_object_and_callable_agree():
    c = SHIFT[:3]
    prob = FunctionalProblem(lambda X: sphere(X, c), *box(3, 5.0))
    opts = PSOOptions(max_iter=20)
    a = PSO(opts).minimize(prob, rng=3)
    b = minimize_pso(lambda X: sphere(X, c), *box(3, 5.0), options=opts, rng=3)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.f == b.f


# ---------------------------------------------------------------------------------------------
# Invariants: bounds, repair, velocity clamp, monotone history
# ---------------------------------------------------------------------------------------------


class Recorder:
    """Objective wrapper that keeps a copy of every evaluated batch."""

    def __init__(self, f):
        self.f = f
        self.calls = []

    def __call__(self, X):
        self.calls.append(np.array(X, copy=True))
        return self.f(X)


@settings(max_examples=25, deadline=None)
@given(
    d=st.integers(1, 6),
    seed=st.integers(0, 2**31 - 1),
    bound_velocity=st.sampled_from(["reflect", "absorb", "clip"]),
    v_max=st.floats(0.05, 1.0),
)
def test_positions_stay_in_box(d, seed, bound_velocity, v_max):
    rng = np.random.default_rng(seed)
    lower = rng.uniform(-3.0, 1.0, d)
    upper = lower + rng.uniform(0.1, 4.0, d)
    # A linear objective drives the swarm into a corner: bounds are hit all the time.
    a = rng.normal(size=d)
    rec = Recorder(lambda X: X @ a)
    opts = PSOOptions(n_particles=8, max_iter=25, v_max=v_max, bound_velocity=bound_velocity)
    res = minimize_pso(rec, lower, upper, options=opts, rng=seed)
    for X in rec.calls:
        assert np.all(X >= lower) and np.all(X <= upper)
    assert np.all(res.x >= lower) and np.all(res.x <= upper)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), in_place=st.booleans(), batched=st.booleans())
def test_repair_applied_to_every_candidate(seed, in_place, batched):
    budget = 1.0

    def repair(X):
        # Project onto sum(x) <= budget by shifting (stays in the box for this box and budget).
        excess = np.maximum(X.sum(axis=-1, keepdims=True) - budget, 0.0) / X.shape[-1]
        if in_place:
            X -= excess
            return None
        return X - excess

    rec = Recorder(lambda X: -np.sum(X * np.arange(1, 5), axis=-1))  # wants large x
    lower, upper = np.zeros(4) - 2.0, np.ones(4)
    res = minimize_pso(rec, lower, upper, options=PSOOptions(n_particles=10, max_iter=15),
                       rng=seed, repair=repair, n_batch=2 if batched else None)
    for X in rec.calls:
        assert np.all(X.sum(axis=-1) <= budget + 1e-9)
    assert np.all(np.asarray(res.x).sum(axis=-1) <= budget + 1e-9)


def test_velocity_clamp_bounds_every_step():
    lower, upper = box(5, 2.0)
    rec = Recorder(lambda X: sphere(X, SHIFT))
    opts = PSOOptions(n_particles=12, max_iter=30, v_max=0.05)
    minimize_pso(rec, lower, upper, options=opts, rng=0)
    steps = np.abs(np.diff(np.stack(rec.calls), axis=0))
    assert np.all(steps <= 0.05 * (upper - lower) + 1e-12)


def test_history_monotone_and_ends_at_f():
    opts = PSOOptions(n_particles=20, max_iter=50, record_history=True)
    res = minimize_pso(lambda X: rastrigin(X, SHIFT[:4]), *box(4, 5.12), options=opts, rng=1)
    h = res.history
    assert h.shape == (51,)
    assert np.all(np.diff(h) <= 0.0)
    assert h[-1] == res.f
    assert minimize_pso(lambda X: X[..., 0], *box(2, 1.0), rng=0).history is None


# ---------------------------------------------------------------------------------------------
# Warm start
# ---------------------------------------------------------------------------------------------


def test_initial_swarm_layout():
    rng = np.random.default_rng(0)
    lower, upper = np.zeros((1, 3)), np.full((1, 3), 10.0)
    seed = np.array([1.0, 5.0, 9.5])
    X, n_warm = initial_swarm(rng, lower, upper, 40, init=seed, warm_fraction=0.5,
                              warm_spread=0.01, batched=False)
    assert X.shape == (1, 40, 3) and n_warm == 20
    np.testing.assert_array_equal(X[0, 0], seed)  # the seed itself, exactly
    cloud = X[0, 1:20]
    assert np.all(np.abs(cloud - seed) < 0.01 * 10.0 * 6)  # within 6 sigma
    rest = X[0, 20:]
    assert np.all((rest >= 0.0) & (rest <= 10.0))
    assert np.mean(np.linalg.norm(rest - seed, axis=1)) > 2.0  # spread over the box


def test_initial_swarm_cold_is_uniform_in_the_box():
    X, n_warm = initial_swarm(np.random.default_rng(2), np.zeros((2, 30)), np.full((2, 30), 2.0),
                              50, batched=True)
    assert n_warm == 0 and X.shape == (2, 50, 30)
    assert np.all((X >= 0.0) & (X <= 2.0))
    # every particle is a uniform draw: its coordinate mean is 1 +- 0.105 (1 sigma)
    assert np.all(np.abs(X.mean(axis=2) - 1.0) < 0.6)
    assert abs(X.mean() - 1.0) < 0.02 and abs(X.std() - 2.0 / np.sqrt(12.0)) < 0.02


def test_initial_swarm_several_seeds_and_clipping():
    rng = np.random.default_rng(1)
    lower, upper = np.zeros((2, 2)), np.ones((2, 2))
    seeds = np.array([[[0.2, 0.2], [2.0, -1.0]], [[0.5, 0.5], [0.9, 0.1]]])  # (B, S, D)
    X, n_warm = initial_swarm(rng, lower, upper, 10, init=seeds, warm_fraction=0.0,
                              batched=True)
    assert n_warm == 2  # at least the seeds
    np.testing.assert_array_equal(X[0, :2], [[0.2, 0.2], [1.0, 0.0]])  # clipped to the box
    np.testing.assert_array_equal(X[1, :2], seeds[1])
    assert np.all((X >= 0.0) & (X <= 1.0))


def test_warm_start_seed_is_evaluated_and_never_lost():
    c = SHIFT[:3]
    res = minimize_pso(lambda X: sphere(X, c), *box(3, 5.0), init=c,
                       options=PSOOptions(max_iter=0), rng=0)
    np.testing.assert_array_equal(res.x, c)
    assert res.f == 0.0 and res.n_iter == 0 and res.n_evals == 40
    near = c + 0.01
    res = minimize_pso(lambda X: rastrigin(X, c), *box(3, 5.12), init=near,
                       options=PSOOptions(n_particles=10, max_iter=5), rng=0)
    assert res.f <= rastrigin(near, c)


def test_warm_start_helps_a_short_budget():
    c = np.linspace(-1.0, 1.0, 30)
    opts = PSOOptions(n_particles=30, max_iter=10)
    f = [minimize_pso(lambda X: sphere(X, c), *box(30, 5.0), options=opts, rng=s,
                      init=c + 0.05).f for s in range(3)]
    g = [minimize_pso(lambda X: sphere(X, c), *box(30, 5.0), options=opts, rng=s).f
         for s in range(3)]
    assert max(f) < 30 * 0.05**2 + 1e-12  # never worse than the seed
    assert max(f) < min(g)


# ---------------------------------------------------------------------------------------------
# Batch
# ---------------------------------------------------------------------------------------------


def test_batch_members_solve_their_own_problems():
    shifts = np.array([SHIFT[:3], -SHIFT[:3], np.zeros(3)])

    def f(X):  # X (B, P, D): one evaluation for all members
        return rastrigin(X, shifts[:, None, :])

    res = minimize_pso(f, *box(3, 5.12), options=PSOOptions(n_particles=60, max_iter=150),
                       rng=0, n_batch=3)
    assert res.x.shape == (3, 3) and res.f.shape == (3,)
    assert np.all(res.f < 1e-6)
    np.testing.assert_allclose(res.x, shifts, atol=1e-3)


def test_batch_member_independent_of_other_members():
    c = SHIFT[:4]

    def make(other):
        return lambda X: np.stack([sphere(X[0], c), other(X[1])])

    opts = PSOOptions(n_particles=16, max_iter=40)
    a = minimize_pso(make(lambda X: rastrigin(X, -c)), *box(4, 5.0), options=opts, rng=7,
                     n_batch=2)
    b = minimize_pso(make(lambda X: X[:, 0]), *box(4, 5.0), options=opts, rng=7, n_batch=2)
    np.testing.assert_array_equal(a.x[0], b.x[0])
    assert a.f[0] == b.f[0]


def test_batch_of_one_equals_unbatched_bit_for_bit():
    c = SHIFT[:3]
    opts = PSOOptions(n_particles=20, max_iter=30, record_history=True)
    a = minimize_pso(lambda X: sphere(X, c), *box(3, 5.0), options=opts, rng=5, init=c + 0.3)
    b = minimize_pso(lambda X: sphere(X, c), *box(3, 5.0), options=opts, rng=5,
                     init=c[None] + 0.3, n_batch=1)
    np.testing.assert_array_equal(a.x, b.x[0])
    assert a.f == b.f[0]
    np.testing.assert_array_equal(a.history, b.history[:, 0])


def test_batch_with_per_member_bounds_inferred_from_2d_bounds():
    lower = np.array([[0.0, 0.0], [-5.0, -5.0]])
    upper = np.array([[1.0, 1.0], [-4.0, -4.0]])
    res = minimize_pso(lambda X: sphere(X, 0.0), lower, upper,
                       options=PSOOptions(n_particles=10, max_iter=40), rng=0)
    np.testing.assert_allclose(res.x, [[0.0, 0.0], [-4.0, -4.0]], atol=1e-6)


# ---------------------------------------------------------------------------------------------
# Determinism, stall stop, constraints
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bitgen", [np.random.PCG64, np.random.MT19937, np.random.Philox])
def test_same_seed_same_result_bit_for_bit(bitgen):
    c = SHIFT[:4]
    opts = PSOOptions(n_particles=15, max_iter=40, record_history=True)

    def run(seed):
        rng = np.random.Generator(bitgen(seed))
        return minimize_pso(lambda X: rastrigin(X, c), *box(4, 5.12), options=opts, rng=rng,
                            init=c + 0.5)

    a, b, other = run(11), run(11), run(12)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.history, b.history)
    assert not np.array_equal(a.history, other.history)


def test_reused_optimizer_is_stateless_between_calls():
    c = SHIFT[:3]
    pso = PSO(PSOOptions(n_particles=12, max_iter=20))
    prob = FunctionalProblem(lambda X: sphere(X, c), *box(3, 5.0))
    first = pso.minimize(prob, rng=1)
    pso.minimize(FunctionalProblem(lambda X: X[..., 0], *box(3, 1.0)), rng=2)
    again = pso.minimize(prob, rng=1)
    np.testing.assert_array_equal(first.x, again.x)
    again.x[:] = 99.0  # results are copies, not views of the work arrays
    assert pso.minimize(prob, rng=1).f == first.f


def test_stall_stop():
    opts = PSOOptions(n_particles=10, max_iter=100, stall_iters=5, record_history=True)
    res = minimize_pso(lambda X: np.zeros(X.shape[:-1]), *box(2, 1.0), options=opts, rng=0)
    assert res.n_iter == 5  # the first iteration sets the best, then 5 without improvement
    assert res.n_evals == 10 * 6
    assert res.history.shape == (6,)
    res = minimize_pso(lambda X: sphere(X, SHIFT[:2]), *box(2, 5.0), options=opts, rng=0)
    assert 5 < res.n_iter < 100


def test_constraints_feasibility_first():
    # minimise x0 subject to x0 >= 0.5 (violation 0.5 - x0) and x1 == free.
    def f(X):
        return X[..., 0] + 0.0 * X[..., 1], np.maximum(0.5 - X[..., 0], 0.0)

    res = minimize_pso(f, *box(2, 1.0), options=PSOOptions(n_particles=20, max_iter=100),
                       rng=0)
    assert res.g == 0.0
    assert 0.5 <= res.x[0] < 0.5 + 1e-6
    # Unconstrained problems report g=None.
    assert minimize_pso(lambda X: X[..., 0], *box(2, 1.0), rng=0).g is None


def test_nan_objective_never_chosen():
    def f(X):
        F = sphere(X, 0.5)
        F[X[:, 0] < 0.0] = np.nan
        return F

    res = minimize_pso(f, *box(2, 1.0), options=PSOOptions(n_particles=10, max_iter=50),
                       rng=0)
    assert np.isfinite(res.f) and res.x[0] >= 0.0


def test_inertia_schedule():
    np.testing.assert_allclose(PSOOptions(w=(0.9, 0.4), max_iter=6).inertia_schedule(),
                               [0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    np.testing.assert_allclose(PSOOptions(w=0.7, max_iter=3).inertia_schedule(), [0.7] * 3)


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_particles": 1}, r"n_particles must be an int >= 2, got 1"),
        ({"n_particles": 4.5}, r"n_particles must be an int >= 2"),
        ({"max_iter": -1}, r"max_iter must be an int >= 0, got -1"),
        ({"w": -0.1}, r"w must be in \[0.0, 2.0\], got -0.1"),
        ({"w": (0.9, 0.4, 0.1)}, r"w must be a float or a \(w_start, w_end\) pair"),
        ({"w": (0.9, 3.0)}, r"w\[1\] \(w_end\) must be in \[0.0, 2.0\]"),
        ({"c1": -1.0}, r"c1 must be in \[0.0, 10.0\], got -1.0"),
        ({"c2": float("nan")}, r"c2 must be in"),
        ({"v_max": 0.0}, r"v_max must be in \(0.0, 1.0\], got 0.0"),
        ({"v_max": 1.5}, r"v_max must be in \(0.0, 1.0\]"),
        ({"warm_fraction": 1.1}, r"warm_fraction must be in \[0.0, 1.0\]"),
        ({"warm_spread": 0.0}, r"warm_spread must be in \(0.0, inf\]"),
        ({"stall_iters": 0}, r"stall_iters must be None or an int >= 1, got 0"),
        ({"stall_tol": -1e-3}, r"stall_tol must be in \[0.0, inf\]"),
        ({"bound_velocity": "wrap"}, r"bound_velocity must be one of \['absorb', 'clip', "),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PSOOptions(**kwargs)


def _sph(X):
    return sphere(X, 0.0)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: minimize_pso(_sph, np.zeros(2), np.ones(3)), r"same shape"),
        (lambda: minimize_pso(_sph, np.ones(2), np.zeros(2)), r"lower must be <= upper"),
        (lambda: minimize_pso(_sph, np.array([0.0, -np.inf]), np.ones(2)), r"must be finite"),
        (lambda: minimize_pso(_sph), r"needs lower and upper"),
        (lambda: minimize_pso(3.0, np.zeros(2), np.ones(2)), r"must have evaluate"),
        (lambda: minimize_pso(_sph, np.zeros(2), np.ones(2), init=np.zeros(3)),
         r"init must have shape \(n_dims,\) or \(n_seeds, n_dims\) with n_dims=2"),
        (lambda: minimize_pso(_sph, np.zeros(2), np.ones(2), init=np.zeros((2, 3)), n_batch=2),
         r"init must have shape .*n_batch=2"),
        (lambda: minimize_pso(_sph, np.zeros(2), np.ones(2), init=np.zeros((50, 2))),
         r"init has 50 seed solutions but n_particles is 40"),
        (lambda: minimize_pso(_sph, np.zeros(2), np.ones(2), init=[np.nan, 0.0]),
         r"init must be finite"),
        (lambda: minimize_pso(lambda X: X, np.zeros(2), np.ones(2)),
         r"evaluate returned F of shape \(40, 2\), expected \(1, 40\)"),
        (lambda: minimize_pso(_sph, np.zeros(2), np.ones(2), n_batch=0),
         r"n_batch must be None or an int >= 1, got 0"),
        (lambda: minimize_pso(_sph, np.zeros(2), np.ones(2), rng="seed"),
         r"rng must be a numpy.random.Generator, an int seed or None"),
        (lambda: PSO().minimize(FunctionalProblem(_sph, np.zeros(2), np.ones(2), 2)),
         r"PSO needs n_objectives == 1, got 2"),
        (lambda: PSO(options={"n_particles": 3}), r"options must be a PSOOptions"),
    ],
)
def test_bad_calls(call, match):
    with pytest.raises(ValueError, match=match):
        call()
