"""The three NMPC controllers: interface, records, determinism, options, constraints, fallback."""

import numpy as np
import pytest

import agents
import robotenv
from agents.mpc.controller import safe_actions
from agents.mpc.mopso_nmpc import HEAD_ON_SWAP_ERROR, MOPSONMPC
from agents.mpc.problem import MPCWeights
from agents.mpc.pso_nmpc import PSONMPC
from agents.mpc.ws_mompc import WSMOMPC
from robotenv import dynamics

NAMES = ["pso", "ws", "mopso"]
SMALL = {"n_particles": 8, "iterations": 3}  # cheap settings for interface tests


def _steps(ctrl, scenario, n_steps, seed=0):
    env = robotenv.parallel_env(scenario=scenario, collision_mode="continue")
    obs, infos = env.reset(seed=seed)
    ctrl.reset(seed=seed)
    out = []
    for _ in range(n_steps):
        act = ctrl.act(obs, infos)
        out.append((act, ctrl.last_result))
        obs, _, _, _, infos = env.step(act)
    return out


def test_registry_builds_the_classes():
    for name, cls in zip(NAMES, (PSONMPC, WSMOMPC, MOPSONMPC), strict=True):
        assert name in agents.available()
        assert isinstance(agents.make(name, "paper-fast", **SMALL), cls)


@pytest.mark.parametrize("name", NAMES)
def test_act_and_record(name):
    ctrl = agents.make(name, "paper-fast", seed=0, **SMALL)
    (act, res), *_ = _steps(ctrl, "paper-fast", 3)
    assert set(act) == {"robot_0", "robot_1"}
    for a in act.values():
        assert a.dtype == np.float32 and a.shape == (2,)
    N = ctrl.horizon
    assert res.actions.shape == (2, 2)
    assert res.plan.shape == (2, N, 2) and res.predicted.shape == (2, N, 3)
    np.testing.assert_array_equal(res.plan[:, 0], res.actions)
    np.testing.assert_allclose(res.predicted, dynamics.rollout(
        np.array(ctrl.scenario.starts), res.plan, 0.15, 0.1), atol=1e-9)
    assert res.objectives.shape == (2,)
    assert res.iterations > 0 and res.evaluations > 0 and res.solve_time > 0
    if name == "mopso":
        assert res.front_F.ndim == 2 and res.front_F.shape[1] == 2
        assert res.front_X.shape == (len(res.front_F), ctrl.problem.n_dims)
        assert 0 <= res.chosen < len(res.front_F)
        np.testing.assert_allclose(res.front_F[res.chosen], res.objectives)


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_for_a_seed(name):
    a = _steps(agents.make(name, "paper-fast", seed=3, **SMALL), "paper-fast", 15, seed=3)
    b = _steps(agents.make(name, "paper-fast", seed=3, **SMALL), "paper-fast", 15, seed=3)
    for (x, _), (y, _) in zip(a, b, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    # reset(seed) restarts the same sequence on the same controller
    ctrl = agents.make(name, "paper-fast", seed=3, **SMALL)
    c = _steps(ctrl, "paper-fast", 15, seed=3)
    d = _steps(ctrl, "paper-fast", 15, seed=3)
    for (x, _), (y, _) in zip(c, d, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])


@pytest.mark.parametrize("name", ["pso", "ws"])
def test_generic_backend_gives_the_same_actions(name):
    a = _steps(agents.make(name, "paper-fast", seed=1, **SMALL), "paper-fast", 10, seed=1)
    b = _steps(agents.make(name, "paper-fast", seed=1, backend="generic", **SMALL),
               "paper-fast", 10, seed=1)
    for (x, _), (y, _) in zip(a, b, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])


def test_generic_backend_gives_the_same_actions_mopso():
    a = _steps(agents.make("mopso", "paper-fast", seed=1, **SMALL), "paper-fast", 10, seed=1)
    b = _steps(agents.make("mopso", "paper-fast", seed=1, backend="generic", **SMALL),
               "paper-fast", 10, seed=1)
    for (x, ra), (y, rb) in zip(a, b, strict=True):
        np.testing.assert_array_equal(ra.front_F, rb.front_F)
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])


BAD = [
    ({"horizon": 0}, "horizon"),
    ({"horizon": 2.5}, "horizon"),
    ({"n_particles": 1}, "n_particles"),
    ({"iterations": -1}, "iterations"),
    ({"move_blocking": (3, 3)}, "move_blocking"),
    ({"weights": {"tracking": 1}}, "weights"),
    ({"seed": -1}, "seed"),
    ({"c1": -0.1}, "c1"),
    ({"warm_fraction": 1.5}, "warm_fraction"),
    ({"backend": "gpu"}, "backend"),
    ({"no_such_option": 1}, "no_such_option"),
]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("options, match", BAD)
def test_bad_options_fail_naming_the_option(name, options, match):
    with pytest.raises(ValueError, match=match):
        agents.make(name, "paper-fast", **options)


@pytest.mark.parametrize(
    "name, options, match",
    [
        ("pso", {"velocity_clamp": 0.0}, "velocity_clamp"),
        ("pso", {"inertia": (0.5,)}, "inertia"),
        ("ws", {"objective_weights": (1.0,)}, "objective_weights"),
        ("ws", {"objective_weights": (0.0, 0.0)}, "objective_weights"),
        ("mopso", {"decision": "best"}, "decision"),
        ("mopso", {"repository_size": 0}, "repository_size"),
        ("mopso", {"mutation_rate": 2.0}, "mutation_rate"),
        ("mopso", {"decision_tolerance": -1.0}, "decision_tolerance"),
        ("mopso", {"head_on_swap_error": -0.1}, "head_on_swap_error"),
        ("mopso", {"head_on_swap_error": float("nan")}, "head_on_swap_error"),
        ("pso", {"coordination": "left-hand"}, "coordination"),
        ("ws", {"priority": (1.0,)}, "priority"),
        ("mopso", {"coordination": "priority", "priority": (0, 1, 2)}, "priority"),
    ],
)
def test_bad_controller_specific_options(name, options, match):
    with pytest.raises(ValueError, match=match):
        agents.make(name, "paper-fast", **options)


def test_mopso_needs_two_robots():
    with pytest.raises(ValueError, match="2 robots"):
        agents.make("mopso", "single")


@pytest.mark.parametrize("name, scenario", [("pso", "single"), ("ws", "single"),
                                            ("pso", "ring-3"), ("ws", "ring-3"),
                                            ("mopso", "ring-3")])
def test_any_number_of_robots(name, scenario):
    ctrl = agents.make(name, scenario, seed=0, **SMALL)
    steps = _steps(ctrl, scenario, 3)
    n = ctrl.scenario.n_robots
    assert len(steps[-1][0]) == n and steps[-1][1].predicted.shape == (n, ctrl.horizon, 3)
    if name == "mopso":
        assert steps[-1][1].front_F.shape[1] == n


def test_safe_actions_hold_the_limits_after_the_float32_cast():
    rng = np.random.default_rng(0)
    b, vmax, omax = 0.15, 0.7, 5.0
    w = rng.uniform(-1, 1, (20000, 2))
    # pairs right at the angular-rate limit, the float32 worst case
    v = rng.uniform(-0.3, 0.3, 5000)
    w[:5000] = np.column_stack([v + 0.5 * b * omax, v - 0.5 * b * omax])
    w[-1] = [np.nan, 0.3]
    a = safe_actions(w, b, vmax, omax).astype(np.float64)
    sat = dynamics.saturate(a, b, vmax, omax)
    assert np.all(sat.wheel_excess == 0) and np.all(sat.omega_excess == 0)
    assert np.all(a[-1] == 0)


@pytest.mark.parametrize("name", NAMES)
def test_fallback_on_a_broken_solve(name, monkeypatch):
    ctrl = agents.make(name, "paper-fast", seed=0, **SMALL)

    def broken(prev):
        return np.full_like(prev, np.nan), {}

    monkeypatch.setattr(ctrl, "_solve", broken)
    (act, res), = _steps(ctrl, "paper-fast", 1)
    assert res.status == "fallback"
    assert all(np.all(np.isfinite(a)) for a in act.values())


def test_weights_are_used():
    ctrl = agents.make("pso", "paper-fast", weights=MPCWeights(rate=3.0), **SMALL)
    assert ctrl.problem.weights.rate == 3.0


@pytest.mark.parametrize("name", NAMES)
def test_infeasible_plan_falls_back_to_the_least_violating(name, monkeypatch):
    from robotenv.scenario import Lissajous, Obstacle, Scenario

    sc = Scenario(
        leaders=(Lissajous(w0=0.2), Lissajous(w0=0.2, phase=np.pi)),
        starts=((0.25, 0.0, np.pi / 2), (-0.75, 0.0, -np.pi / 2)),
        obstacles=(Obstacle(0.25, 0.35, 0.1),), max_steps=10,
    )
    ctrl = agents.make(name, sc, seed=0, **SMALL)

    def into_the_obstacle(prev):
        return np.full_like(prev, 0.7), {"status": "infeasible"}

    monkeypatch.setattr(ctrl, "_solve", into_the_obstacle)
    (act, res), = _steps(ctrl, sc, 1)
    assert res.status == "fallback"
    np.testing.assert_array_equal(act["robot_0"], [0.0, 0.0])  # standstill (the held wheels)


def test_stable_decision_prefers_the_member_near_the_previous_plan():
    stable = agents.make("mopso", "paper-fast", coordination="right-hand", **SMALL)
    plain = agents.make("mopso", "paper-fast", decision="compromise", **SMALL)
    F = np.array([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [0.52, 0.5]])
    X = np.array([[0.0], [1.0], [2.0], [3.0]])
    assert plain._pick(F, X, np.array([3.1])) == 2  # the compromise
    assert stable._pick(F, X, np.array([3.1])) == 3  # near-compromise and nearest the plan
    assert stable._pick(F, X, np.array([0.1])) == 2  # member 0 is not near the compromise


def test_prioritized_decision_gives_right_of_way():
    """Under priority the applied plan is on the front and best for the robot of highest rank."""
    ctrl = agents.make("mopso", "paper", seed=0, n_particles=12, iterations=5)
    assert ctrl.coordination == "priority"
    for _, res in _steps(ctrl, "paper", 8):
        G = res.extra["front_G"]
        feasible = G <= G.min()
        np.testing.assert_array_equal(res.front_F[res.chosen], res.objectives)
        assert G[res.chosen] == G.min()
        assert res.objectives[1] == res.front_F[feasible, 1].min()
        # the applied plan is not dominated by any member of the front
        from agents.optim import pareto
        assert not np.any(pareto.dominates(res.front_F, res.objectives, G, G[res.chosen]))


def _world_at(sc, poses, t):
    from agents.base import WorldView

    phases = np.array([lead.phase for lead in sc.leaders])
    return WorldView(np.array(poses, float), np.zeros((len(poses), 2)), t, phases)


def test_situation_priority_gives_way_to_the_robot_that_tracked_worse():
    """``priority="error"``: ranks follow the running mean of the squared tracking error, change
    only beyond the hysteresis, and never while the robots whose order changes are close."""
    from agents.mpc.controller import RANK_TAU
    from robotenv.leaders import reference

    sc = robotenv.get_scenario("ring-3")
    ctrl = PSONMPC(sc, seed=0)
    assert ctrl.priority == (0.0, 1.0, 2.0)  # index order until the errors say otherwise
    lead, _, _ = reference(sc.leaders, 0.0)
    far = np.array(lead)
    poses = [(*p, 0.0) for p in far]
    poses[2] = (far[2, 0] + 0.3, far[2, 1], 0.0)  # robot 2 is 0.3 m off its leader
    ctrl._situation_ranks(_world_at(sc, poses, 0.0))
    np.testing.assert_allclose(ctrl._ema, [0.0, 0.0, sc.dt / RANK_TAU * 0.09])
    assert ctrl.priority == (0.0, 1.0, 2.0)  # robot 2 already has right of way
    poses = [(*p, 0.0) for p in far]
    poses[0] = (far[0, 0] + 0.5, far[0, 1], 0.0)  # now robot 0 is far off
    for _ in range(20):
        ctrl._situation_ranks(_world_at(sc, poses, 0.0))
    gaps = np.linalg.norm(np.array(poses)[:, None, :2] - np.array(poses)[None, :, :2], axis=-1)
    assert gaps[0, 1:].min() > ctrl.weights.right_hand_range  # apart: the order may change
    assert ctrl._ema[0] > 1.25 * ctrl._ema[2]
    assert ctrl.priority == (2.0, 0.0, 1.0)  # robot 0 worst, robot 1 best
    assert ctrl.problem.pair[0, 1, 0] == 0.0 and ctrl.problem.pair[1, 0, 0] == 1.0


def _paper_crossing(sc, gap):
    """World at ``paper``'s crossing: robot 1 on its leader, robot 0 ``gap`` m beside it."""
    import math

    from robotenv.leaders import reference

    t = math.pi / (2 * sc.leaders[0].w0)  # the leaders meet, coming towards each other
    lead, vel, _ = reference(sc.leaders, t)
    assert vel[0] @ vel[1] < 0
    p1 = (*lead[1], 0.0)
    p0 = (lead[1][0] + gap, lead[1][1], 0.0)
    return _world_at(sc, [p0, p1], t), np.hypot(p0[0] - lead[0][0], p0[1] - lead[0][1])


def test_situation_priority_does_not_swap_during_an_encounter():
    """At ``paper``'s crossing (leaders head-on) the roles hold while the robots are close
    (``stuck_error=None``: however far the robot giving way falls behind)."""
    sc = robotenv.get_scenario("paper")
    ctrl = PSONMPC(sc, seed=0, stuck_error=None)
    # robot 0 is 0.5 m off its leader, robot 1 on its own; 0.4 m apart: no swap; apart: swap
    for gap, swapped in ((0.4, False), (1.5, True)):
        ctrl.reset(0)
        world, off = _paper_crossing(sc, gap)
        assert off > 0.2
        ctrl.problem.update(world)
        for _ in range(30):
            ctrl._situation_ranks(world)
        assert (ctrl.priority == (1.0, 0.0)) is swapped
        assert ctrl.problem.priority == ctrl.priority


def test_situation_priority_swaps_a_stuck_robot_during_an_encounter():
    """By default a robot giving way in a head-on encounter takes right of way once its
    running mean squared error passes ``STUCK_ERROR``, not before."""
    from agents.mpc.pso_nmpc import STUCK_ERROR

    sc = robotenv.get_scenario("paper")
    ctrl = PSONMPC(sc, seed=0)
    assert ctrl.stuck_error == STUCK_ERROR
    world, off = _paper_crossing(sc, 0.4)
    assert off**2 > STUCK_ERROR
    ctrl.problem.update(world)
    seen = []  # (running mean after the step, swapped)
    for _ in range(40):
        ctrl._situation_ranks(world)
        seen.append((ctrl._ema[0], ctrl.priority == (1.0, 0.0)))
        if seen[-1][1]:
            break
    assert seen[-1][1] and ctrl.problem.priority == (1.0, 0.0)
    assert seen[-1][0] > STUCK_ERROR and all(e <= STUCK_ERROR for e, _ in seen[:-1])
    assert len(seen) >= 10  # it gave way for about a second first


def test_right_of_way_holds_the_robots_giving_way_for_its_hard_distance():
    """``hold_yielding``: sub-problem ``i`` sees every robot that gives way to it at its first
    predicted position over the whole horizon; the other rows keep the plans."""
    sc = robotenv.get_scenario("ring-3")
    ctrl = PSONMPC(sc, seed=0, priority=(0.0, 2.0, 1.0))
    rng = np.random.default_rng(0)
    fixed = rng.normal(size=(3, 3, ctrl.horizon, 2))
    out = ctrl._hold_yielding(fixed)
    for i in range(3):
        for j in range(3):
            if ctrl.priority[j] < ctrl.priority[i]:  # j gives way to i
                np.testing.assert_array_equal(out[i, j], np.repeat(fixed[i, j, :1], 10, 0))
            else:
                np.testing.assert_array_equal(out[i, j], fixed[i, j])


@pytest.mark.parametrize(("option", "value", "match"), [
    ("stuck_error", -0.1, r"stuck_error must be in \[0.0, inf\], got -0.1"),
    ("stuck_error", "big", "stuck_error must be a number"),
    ("hold_yielding", 1, "hold_yielding must be a bool, got 1"),
])
def test_pso_refuses_bad_coordination_options(option, value, match):
    with pytest.raises(ValueError, match=match):
        PSONMPC("paper-fast", **{option: value})


def test_mopso_head_on_pair_swaps_when_the_yielding_robot_is_pinned():
    """mopso (centralized) lets a head-on pair swap, but only while the yielding robot is next
    to an obstacle (no room to step aside) and its running error exceeds
    ``head_on_swap_error``; in the open, and for PSO-NMPC (without its own stuck rule,
    ``stuck_error=None``), the order holds."""
    import math

    from robotenv.leaders import reference
    from robotenv.scenario import Obstacle

    paper = robotenv.get_scenario("paper")
    t = math.pi / (2 * paper.leaders[0].w0)  # the leaders meet, coming towards each other
    lead, _, _ = reference(paper.leaders, t)
    p1 = (*lead[1], 0.0)
    p0 = (lead[1][0] + 0.4, lead[1][1], 0.0)  # 0.4 m from robot 1: head-on and close
    off = math.hypot(p0[0] - lead[0][0], p0[1] - lead[0][1])  # robot 0's error
    assert HEAD_ON_SWAP_ERROR < off
    rock = Obstacle(x=p0[0] + 0.35, y=p0[1], radius=0.1)  # 0.09 m from its soft zone
    pinned = paper.replace(obstacles=(rock,))
    small = {"seed": 0, "n_particles": 4, "iterations": 1}
    late = {"head_on_swap_error": off + 0.01}  # robot 0 not far enough behind
    for sc, ctrl, swapped in (
        (pinned, MOPSONMPC(pinned, **small), True),
        (pinned, MOPSONMPC(pinned, **small, **late), False),
        (pinned, MOPSONMPC(pinned, **small, head_on_swap_error=None), False),  # the rule off
        (paper, MOPSONMPC(paper, **small), False),  # room to step aside
        (pinned, PSONMPC(pinned, seed=0, stuck_error=None), False),
    ):
        world = _world_at(sc, [p0, p1], t)
        ctrl.reset(0)
        ctrl.problem.update(world)
        for _ in range(60):
            ctrl._situation_ranks(world)
        assert math.sqrt(ctrl._ema[0]) > HEAD_ON_SWAP_ERROR
        assert (ctrl.priority == (1.0, 0.0)) is swapped


def test_mopso_head_on_pair_swaps_when_a_third_robot_takes_the_room():
    """A third robot within twice the soft distance of the yielding robot pins it too (ring-3
    at t = 0: leader 0 comes towards leaders 1 and 2)."""
    sc = robotenv.get_scenario("ring-3")
    robot0 = (-0.1, 0.87, 0.0)  # 0.4 m from robot 1 (on its leader), 1.4 m off its own
    for robot2, priority in (((-0.1, 0.37, 0.0), (1.0, 0.0, 2.0)),  # 0.5 m from robot 0
                             ((-0.5, -0.866, 0.0), (0.0, 1.0, 2.0))):  # on its leader, far
        world = _world_at(sc, [robot0, (-0.5, 0.866, 0.0), robot2], 0.0)
        for ctrl, expected in ((MOPSONMPC(sc, seed=0, n_particles=4, iterations=1), priority),
                               (PSONMPC(sc, seed=0, stuck_error=None), (0.0, 1.0, 2.0))):
            ctrl.problem.update(world)
            for _ in range(60):
                ctrl._situation_ranks(world)
            assert ctrl.priority == expected


def test_another_horizon_without_its_move_blocks_says_what_to_give():
    """mopso's default blocks (2, 3, 5, 10) are for its 2 s horizon: a shorter horizon alone
    is refused with the fix in the message, and works with blocks of its own."""
    import agents

    with pytest.raises(ValueError, match=r"sum to horizon=10, got \[2, 3, 5, 10\] \(sum 20\); "
                                         r"with another horizon give move_blocking too"):
        agents.make("mopso", "paper-fast", horizon=10)
    assert agents.make("mopso", "paper-fast", horizon=10, move_blocking=(2, 3, 5)).horizon == 10
    assert agents.make("mopso", "paper-fast", horizon=10, move_blocking=None).horizon == 10


@pytest.mark.parametrize(
    ("scenario", "n", "inertia"),
    [("paper-fast", 2, 0.4), ("ring-3", 3, 0.45), ("suite:v1/train/8", 6, 0.6)],
)
def test_mopso_default_inertia_grows_with_the_robots(scenario, n, inertia):
    """``inertia=None``: 0.4 + 0.05 (n - 2) up to 0.6; an explicit value and the paper variant
    keep theirs, and the budget stays 40 x 40."""
    import agents

    c = agents.make("mopso", scenario)
    assert c.scenario.n_robots == n
    assert c.solver.options.w == inertia
    assert c.solver.options.max_iter == 40 and c.solver.options.n_particles == 40
    assert agents.make("mopso", scenario, inertia=0.3).solver.options.w == 0.3
    p = agents.make("mopso:paper", scenario)
    assert p.solver.options.max_iter == 40 and p.solver.options.w == 0.4


def test_situation_ranks_with_a_long_sampling_time():
    """dt = 3 s > RANK_TAU: the running mean used to overshoot, turn negative and diverge
    (1e16 after 60 steps), and the swap loop could cycle for ever (a hang in act). Now it is a
    full step towards the new value at most: the mean stays within the errors seen."""
    from robotenv.leaders import reference

    sc = robotenv.get_scenario("ring-3").replace(dt=3.0)
    ctrl = PSONMPC(sc, seed=0)
    lead, _, _ = reference(sc.leaders, 0.0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        poses = [(*(p + rng.normal(0.0, 0.3, 2)), 0.0) for p in np.array(lead)]
        ctrl._situation_ranks(_world_at(sc, poses, 0.0))
        assert np.all(ctrl._ema >= 0) and np.all(ctrl._ema < 2.0)


def test_rank_swaps_end_even_on_a_cyclic_order():
    """A running mean that makes the swap rule cyclic (negative values: both ``a`` before
    ``b`` and ``b`` before ``a`` wanted) ends after at most n^2 passes instead of hanging."""
    sc = robotenv.get_scenario("ring-3")
    ctrl = PSONMPC(sc, seed=0)
    from robotenv.leaders import reference

    lead, _, _ = reference(sc.leaders, 0.0)
    far = np.array(lead) * 3.0  # robots far apart: every pair may swap
    ctrl._ema = np.array([-10.0, -10.5, -11.0])  # both directions of each pair pass the test
    ctrl.scenario = sc.replace(dt=1e-6)  # keep the mean (almost) as set
    ctrl._situation_ranks(_world_at(sc, [(*p, 0.0) for p in far], 0.0))
    assert sorted(ctrl.priority) == [0.0, 1.0, 2.0]
