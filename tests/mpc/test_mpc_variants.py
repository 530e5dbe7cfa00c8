"""The ``paper`` variants of the NMPC controllers (docs/variants.md) beside the defaults."""

import numpy as np
import pytest

import agents
from agents.mpc.mopso_nmpc import MOPSONMPC, PaperMOPSONMPC
from agents.mpc.problem import PAPER_WEIGHTS, MPCWeights
from agents.mpc.pso_nmpc import PSONMPC, PaperPSONMPC
from agents.mpc.ws_mompc import WSMOMPC, PaperWSMOMPC
from harness.runner import run_episode
from robotenv import metrics
from robotenv.scenario import get_scenario

NAMES = ["pso", "mopso", "ws"]
PAPER = {"pso": PaperPSONMPC, "mopso": PaperMOPSONMPC, "ws": PaperWSMOMPC}
DEFAULT = {"pso": PSONMPC, "mopso": MOPSONMPC, "ws": WSMOMPC}


@pytest.mark.parametrize("name", NAMES)
def test_both_spellings_build_the_paper_variant(name):
    a = agents.make(f"{name}:paper", "paper-fast", seed=0)
    b = agents.make(name, "paper-fast", variant="paper", seed=0)
    for c in (a, b):
        assert type(c) is PAPER[name]
        assert c.name == f"{name}:paper" and c.variant == "paper"
    assert a.problem.prm.tolist() == b.problem.prm.tolist()
    assert a.solver.options == b.solver.options
    for spelling in ({"variant": "default"}, {}):
        d = agents.make(name, "paper-fast", **spelling)
        assert type(d) is DEFAULT[name] and d.name == name and d.variant == "default"
    assert type(agents.make(f"{name}:default", "paper-fast")) is DEFAULT[name]
    assert agents.variants(name) == ["default", "paper"]
    assert agents.resolve(name, "paper") == agents.resolve(f"{name}:paper") == f"{name}:paper"
    assert f"{name}:paper" in agents.available(with_variants=True)
    assert f"{name}:paper" not in agents.available()


@pytest.mark.parametrize(
    "name, variant, match",
    [
        ("mopso:fancy", None, r"unknown variant 'fancy' of agent 'mopso'; allowed: default, paper"),
        ("pso", "fancy", r"unknown variant 'fancy' of agent 'pso'; allowed: default, paper"),
        ("ipopt", "paper", r"unknown variant 'paper' of agent 'ipopt'; allowed: default"),
        ("ws:paper", "default", r"names variant 'paper' but variant='default'"),
        ("nope:paper", None, r"unknown agent 'nope'"),
    ],
)
def test_unknown_variant_is_refused(name, variant, match):
    with pytest.raises(ValueError, match=match):
        agents.make(name, "paper-fast", variant=variant)


def test_explicit_options_override_the_variant():
    c = agents.make("mopso:paper", "paper-fast", n_particles=12, mutation_rate=0.0,
                    coordination="priority", move_blocking=(5, 5))
    assert c.solver.options.n_particles == 12 and c.solver.options.p_mut == 0.0
    assert c.coordination == "priority" and c.problem.n_blocks == 2
    assert c.solver.options.c1 == 1.0  # the rest stays the paper's
    w = MPCWeights(heading=0.05, side_room=0.0, head_on_lanes=0.0, arc_follow=0.0)
    assert agents.make("pso", "paper-fast", variant="paper", weights=w).weights is w
    # side_room, head_on_lanes, arc_follow None: the variant's own (0 for the paper's)
    w = MPCWeights(heading=0.05)
    for name in ("pso", "mopso", "ws"):
        assert agents.make(name, "paper-fast", variant="paper", weights=w).weights == MPCWeights(
            heading=0.05, side_room=0.0, head_on_lanes=0.0, arc_follow=0.0)
    with pytest.raises(ValueError, match="unknown option"):
        agents.make("ws:paper", "paper-fast", mutation_rate=0.5)  # ws has no mutation


@pytest.mark.parametrize("name", NAMES)
def test_paper_variant_is_the_papers_formulation(name):
    c = agents.make(name, "paper-fast", variant="paper")
    p = c.problem
    # the full control sequence u(k) .. u(k + N - 1): one block per step
    assert p.n_blocks == p.horizon == 10
    np.testing.assert_array_equal(p.blk, np.arange(10))
    # position tracking and effort only
    assert c.weights == PAPER_WEIGHTS
    assert c.weights.heading == 0 and c.weights.rate == 0 and c.weights.right_hand == 0
    assert p.prm[agents.mpc._kernels.P_W_HEAD] == 0 and p.prm[agents.mpc._kernels.P_RD] == 0
    assert p.prm[agents.mpc._kernels.P_W_SIDE] == 0
    # the same symmetric avoidance for both robots: no priority, no lanes, no side rule
    assert c.coordination == "symmetric"
    np.testing.assert_array_equal(p.pair[..., 0], 1.0 - np.eye(2))
    lanes = p._reference_at(np.array([0.0, 78.5]), np.zeros(2))
    plain = agents.mpc.NMPCProblem(get_scenario("paper-fast"), ((0,), (1,)))._reference_at(
        np.array([0.0, 78.5]), np.zeros(2))
    np.testing.assert_array_equal(lanes, plain)
    o = c.solver.options
    assert o.c1 == o.c2 == 1.0 and o.bound_velocity == "reflect"
    if name == "mopso":
        assert o.p_mut == 0.5 and o.w == 0.4  # Coello et al. (2004), with mutation
        assert c.decision == "sum"
        np.testing.assert_allclose(c.objective_weights, [0.5, 0.5])
    else:
        assert o.w == 0.4 and o.v_max == 1.0  # eq. (8): constant inertia, no clamp
    if name == "ws":
        np.testing.assert_allclose(c.objective_weights, [0.5, 0.5])  # eq. (10), equal weights


def test_default_variants_keep_their_departures():
    for name in NAMES:
        c = agents.make(name, "paper-fast")
        # move blocks over the horizon: (2, 3, 5) steps; mopso looks 2 s ahead, (2, 3, 5, 10)
        assert c.problem.n_blocks == (4 if name == "mopso" else 3) and c.weights.heading > 0
        assert c.horizon == (20 if name == "mopso" else 10)
        assert c.coordination == ("lanes" if name == "ws" else "priority")
    assert agents.make("mopso", "paper-fast").solver.options.p_mut == 0.0
    assert agents.make("mopso", "suite:v1/train/8").solver.options.w == 0.6  # 6 robots


def test_sum_decision_picks_the_least_equal_weight_sum():
    c = agents.make("mopso:paper", "paper-fast")
    F = np.array([[1.0, 5.0], [2.5, 2.5], [4.0, 0.5]])
    assert c._pick(F, np.zeros((3, c.problem.n_dims)), np.zeros(c.problem.n_dims)) == 2


@pytest.mark.parametrize("name", NAMES)
def test_paper_variant_closed_loop_paper_fast(name):
    """A short closed loop (the first crossing of ``paper-fast``): safe, within the limits."""
    ep = run_episode(f"{name}:paper", "paper-fast", 0, steps=150, options={"seed": 0})
    assert ep.agent == f"{name}:paper" and ep.n_steps == 150
    m = metrics.episode_metrics(ep)
    assert m["constraint_violations"] == 0 and m["applied_violations"] == 0
    assert m["robot_collisions"] == 0 and m["obstacle_collisions"] == 0
    assert np.isfinite(ep.wheels).all()
