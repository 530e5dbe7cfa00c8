"""IPOPT NMPC reference agents: convergence, constraints, comparison with PSO-NMPC, bad options."""

import numpy as np
import pytest

import agents
import robotenv

pytest.importorskip("casadi")


def _run(name, scenario, steps, seed=0, **options):
    env = robotenv.parallel_env(scenario=scenario, collision_mode="continue")
    ctrl = agents.make(name, scenario, **options)
    obs, infos = env.reset(seed=seed)
    ctrl.reset(seed=seed)
    cost, err, acts, statuses = 0.0, [], [], []
    for _ in range(steps):
        a = ctrl.act(obs, infos)
        acts.append(np.stack([a[x] for x in env.possible_agents]))
        statuses.append(ctrl.last_result.status)
        obs, rew, _, _, infos = env.step(a)
        cost -= sum(rew.values())
        err.append([infos[x]["tracking_error"] for x in env.possible_agents])
        for x in env.possible_agents:
            assert not infos[x]["robot_collision"] and not infos[x]["obstacle_collision"]
    return cost, np.array(err), np.array(acts, dtype=np.float64), statuses


def _assert_feasible(acts, sc):
    rb = sc.robot
    assert np.all(np.isfinite(acts))
    assert np.all(np.abs(acts) <= rb.max_wheel_speed)
    assert np.all(np.abs(acts[..., 0] - acts[..., 1]) / rb.wheel_base <= rb.max_angular_rate)


@pytest.mark.parametrize("name", ["ipopt", "ipopt-central"])
def test_ipopt_converges_to_reference_without_obstacles(name):
    # one robot, no obstacles: starts 0.75 m behind its leader, must be on it after 15 s
    _, err, acts, statuses = _run(name, "single", 200)
    _assert_feasible(acts, robotenv.get_scenario("single"))
    assert err[0, 0] > 0.5
    assert err[150:].max() < 0.02  # measured: 0.0047 m
    assert statuses.count("ok") >= 190


def test_ipopt_and_pso_closed_loop_costs_agree():
    # 120 steps of paper-fast: the start transient, the first obstacle; measured ratio 1.15
    c_ip, _, acts, _ = _run("ipopt", "paper-fast", 120)
    c_pso, _, _, _ = _run("pso", "paper-fast", 120)
    _assert_feasible(acts, robotenv.get_scenario("paper-fast"))
    assert c_pso / c_ip == pytest.approx(1.0, abs=0.35)


def test_ipopt_record():
    env = robotenv.parallel_env(scenario="paper-fast")
    ctrl = agents.make("ipopt", "paper-fast", horizon=6)
    obs, infos = env.reset(seed=0)
    ctrl.reset(seed=0)
    ctrl.act(obs, infos)
    r = ctrl.last_result
    assert r.plan.shape == (2, 6, 2) and r.predicted.shape == (2, 6, 3)
    assert r.iterations > 0 and r.solve_time > 0 and r.status == "ok"
    np.testing.assert_array_equal(r.plan[:, 0], r.actions)


@pytest.mark.parametrize(
    "options,match",
    [
        ({"horizon": 0}, r"horizon must be in \[1, 100\]"),
        ({"max_iter": 0}, r"max_iter must be in"),
        ({"max_cpu_time": -1.0}, r"max_cpu_time must be in \(0.0"),
        ({"tol": 2.0}, r"tol must be in"),
        ({"weights": {"tracking": 1}}, r"weights must be an agents.mpc.MPCWeights"),
        ({"horizn": 5}, r"unknown option\(s\) \['horizn'\] for agent 'ipopt'; allowed: horizon"),
    ],
)
def test_bad_options(options, match):
    with pytest.raises(ValueError, match=match):
        agents.make("ipopt", "paper-fast", **options)


def _hold_fixed(prob):
    """Fix the other robots' predictions at those of holding still; returns them."""
    fixed = prob.predict(prob.hold())[..., :2]
    prob.fixed = fixed
    return fixed


def _assert_costs_agree(ctrl, prob, fixed, plans):
    """Every sub-problem's NLP cost of ``plans`` equals NMPCProblem.evaluate's ``F + hard * G``.

    Returns, per sub-problem, ``(cost, hard violation summed)``.
    """
    poses = prob.predict(plans)
    out = []
    for b, nlp in enumerate(ctrl._nlps):
        grp = list(nlp.group)
        got = nlp.cost(prob.x0, prob.ref, prob.u_prev, fixed, plans[grp], poses[grp])
        Xb = np.zeros((prob.n_batch, 1, prob.n_dims))
        Xb[b, 0] = prob.to_blocks(plans[grp][None])  # one sub-problem's decision vector
        F, G = prob.evaluate(Xb)
        want = float(np.sum(F[b, 0] + prob.weights.hard * G[b, 0]))
        assert got == pytest.approx(want, rel=1e-7, abs=1e-9)
        out.append((got, float(G[b, 0].sum())))
    return out


@pytest.mark.parametrize(
    "name,scenario", [("ipopt", "paper-fast"), ("ipopt-central", "paper-fast"), ("ipopt", "ring-3")]
)
def test_nlp_cost_equals_the_pso_problem(name, scenario):
    # the same plans cost the same in the IPOPT NLP and in NMPCProblem.evaluate (F + hard * G)
    from agents.base import read_world

    ctrl = agents.make(name, scenario)
    env = robotenv.parallel_env(scenario=scenario)
    sc = env.scenario
    obs, infos = env.reset(seed=0)
    rng = np.random.default_rng(0)
    # drive the robots close together so the pair and obstacle terms are active
    for _ in range(3):
        obs, _, _, _, infos = env.step({a: rng.uniform(-0.7, 0.7, 2) for a in env.agents})
    prob = ctrl.problem
    prob.update(read_world(obs, infos, sc, ctrl.layout))
    # robot 0 inside the first paper obstacle's hard zone, robot 1 0.21 m from robot 0
    prob.x0[0, :2] = [0.55, 0.95]
    prob.x0[1, :2] = [0.75, 1.0]
    n, N = sc.n_robots, prob.horizon
    fixed = _hold_fixed(prob)
    active = []
    for trial in range(6):
        if trial == 3:  # the mirrored right-hand rule too (robots passing right to right)
            prob.pair[..., 2] = -prob.pair[..., 2]
        plans = prob.repair(rng.uniform(-0.7, 0.7, (n, N, 2)))
        active += [g > 0 for _, g in _assert_costs_agree(ctrl, prob, fixed, plans)]
    assert any(active)  # the hard terms were exercised


def test_nlp_cost_equals_the_pso_problem_with_moving_obstacles():
    # a suite scenario whose obstacles move: both problems see the same predicted centres
    from agents.base import read_world

    scenario = "suite:v1/train/2"
    ctrl = agents.make("ipopt", scenario)
    env = robotenv.parallel_env(scenario=scenario)
    sc = env.scenario
    assert not all(o.is_static for o in sc.obstacles)
    obs, infos = env.reset(seed=0)
    for _ in range(20):
        obs, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    prob = ctrl.problem
    prob.update(read_world(obs, infos, sc, ctrl.layout))
    moving = next(m for m, o in enumerate(sc.obstacles) if not o.is_static)
    assert not np.allclose(prob.obst[moving, 0, :2], prob.obst[moving, -1, :2])
    prob.x0[0, :2] = prob.obst[moving, 4, :2]  # robot 0 where the obstacle will be
    rng = np.random.default_rng(1)
    n, N = sc.n_robots, prob.horizon
    fixed = _hold_fixed(prob)
    active = []
    for _ in range(3):
        plans = prob.repair(rng.uniform(-0.1, 0.1, (n, N, 2)))
        active += [g > 0 for _, g in _assert_costs_agree(ctrl, prob, fixed, plans)]
    assert any(active)


def test_nlp_cost_equals_the_pso_problem_with_narrowed_soft_zones():
    # NMPCProblem.hug narrows a robot's soft zone while its leader leaves an obstacle: the NLP
    # reads the same per-robot zones (robot 0 stands between the narrow and the full radius)
    from agents.base import read_world

    scenario = "paper-fast"
    ctrl = agents.make("ipopt", scenario)
    env = robotenv.parallel_env(scenario=scenario)
    sc = env.scenario
    obs, infos = env.reset(seed=0)
    prob = ctrl.problem
    prob.update(read_world(obs, infos, sc, ctrl.layout))
    w = prob.weights
    M, N, n = len(sc.obstacles), prob.horizon, sc.n_robots
    base = np.ascontiguousarray(prob.obst[..., :3])
    hard = base[0, 0, 2] + sc.obstacle_margin
    prob.x0[0, :2] = base[0, 0, :2] + [0.0, hard + 0.01]
    fixed = _hold_fixed(prob)
    plans = np.zeros((n, N, 2))  # standing still: robot 0 stays in the full zone
    costs = []
    for narrow in (False, True):
        z = np.full((M, N, n), sc.obstacle_margin + w.obstacle_buffer)
        if narrow:
            z[0, :, 0] = sc.obstacle_margin + w.hug_buffer
        prob.obst = np.ascontiguousarray(np.concatenate([base, z], axis=2))
        costs.append(_assert_costs_agree(ctrl, prob, fixed, plans)[0][0])
    assert costs[0] > costs[1]  # the narrowed zone removed robot 0's obstacle term


@pytest.mark.parametrize("shrink", [0.5, 1.0])
def test_nlp_cost_equals_the_pso_problem_with_pair_shrink(shrink):
    # MPCWeights.pair_shrink: the soft robot distance from the references' separation
    from agents.base import read_world
    from agents.mpc.problem import MPCWeights

    sc_name = "paper-fast"
    ctrl = agents.make("ipopt-central", sc_name, weights=MPCWeights(pair_shrink=shrink))
    env = robotenv.parallel_env(scenario=sc_name)
    sc = env.scenario
    obs, infos = env.reset(seed=0)
    prob = ctrl.problem
    prob.update(read_world(obs, infos, sc, ctrl.layout))
    prob.x0[0, :2] = [0.0, 0.0]
    prob.x0[1, :2] = [0.33, 0.0]
    # robot 1's reference 0.18-0.36 m from robot 0's: shrunk, partly shrunk and full zones
    prob.ref[1, :, :2] = prob.ref[0, :, :2] + np.c_[np.linspace(0.18, 0.36, prob.horizon),
                                                    np.zeros(prob.horizon)]
    rng = np.random.default_rng(1)
    n, N = sc.n_robots, prob.horizon
    fixed = _hold_fixed(prob)
    from agents.mpc import _kernels as K

    shrunk = []
    for _ in range(4):
        plans = prob.repair(rng.uniform(-0.2, 0.2, (n, N, 2)))
        got = _assert_costs_agree(ctrl, prob, fixed, plans)[0][0]
        prob.prm[K.P_PAIR_SHRINK] = 0.0  # the same plans without the option
        X = prob.to_blocks(plans[None])[None]
        F, G = prob.evaluate(X)
        prob.prm[K.P_PAIR_SHRINK] = shrink
        shrunk.append(got < float(np.sum(F[0, 0] + prob.weights.hard * G[0, 0])) - 1e-6)
    assert all(shrunk)  # the option acted on every plan
