"""The batched env: each world is the single env bit for bit; SAME_STEP autoreset; bad input."""

import numpy as np
import pytest

import robotenv
from robotenv import Lissajous, Obstacle, Scenario
from robotenv.vector import VectorRobotEnv, vector_env

NOISE = {"start_noise": 0.1, "heading_noise": 0.5, "phase_noise": 0.5}
DISTURBED = {
    **NOISE,
    "obs_noise": 0.01,
    "obs_heading_noise": 0.02,
    "others_noise": 0.02,
    "others_heading_noise": 0.03,
    "actuation_noise": 0.03,
    "wheel_base_factor": 1.05,
    "wheel_accel_limit": 3.0,
    "delay_steps": 2,
    "drop_prob": 0.2,
}
SAME_PHASES = {"start_noise": 0.1, "heading_noise": 0.5}  # worlds share the leader terms
ACTUATION_ONLY = {**NOISE, "actuation_noise": 0.03, "wheel_accel_limit": 3.0}
SENSING_ONLY = {**NOISE, "others_noise": 0.02, "drop_prob": 0.3, "delay_steps": 1}
MOVING = "suite:v1/train/2"  # a line and a Lissajous obstacle, 3 robots
CROWD = "suite:v1/train/13"  # 6 robots, 6 obstacles (one moving)


def case_scenario(name):
    """A test case's scenario; ``"<name>@R<k>"``: with ``n_robot_obs = k``."""
    base, _, slots = name.partition("@R")
    sc = tight_scenario() if base == "tight" else robotenv.get_scenario(base)
    return sc.replace(n_robot_obs=int(slots)) if slots else sc


def tight_scenario():
    """Two robots close together between obstacles: random actions collide often."""
    return Scenario(
        name="tight",
        leaders=(Lissajous(w0=0.2), Lissajous(w0=0.2, phase=np.pi)),
        starts=((0.5, 0.0, np.pi / 2), (-0.5, 0.0, -np.pi / 2)),
        obstacles=(Obstacle(0.0, 0.0, 0.2), Obstacle(0.8, 0.4, 0.1), Obstacle(-0.8, -0.4, 0.1)),
        max_steps=60,
    )


def _flat(infos, prefix=""):
    out = {}
    for key, value in infos.items():
        if isinstance(value, dict):
            out.update(_flat(value, prefix + key + "."))
        else:
            out[prefix + key] = value
    return out


def _assert_world_equals(vinfo, k, single_infos, agents):
    """World k of vector infos equals the single env's per-agent infos, bit for bit."""
    flat_v = _flat({key: v for key, v in vinfo.items() if not key.startswith(("final", "_"))})
    for i, a in enumerate(agents):
        flat_s = _flat(single_infos[a])
        assert set(flat_s) == set(flat_v)
        for key, sv in flat_s.items():
            vv = flat_v[key][k] if key == "time" else flat_v[key][k, i]
            np.testing.assert_array_equal(np.asarray(vv), np.asarray(sv), err_msg=key)
            assert np.asarray(vv).dtype.kind == np.asarray(sv).dtype.kind or key == "time", key


@pytest.mark.parametrize(
    "scenario, mode, steps, options",
    [
        ("paper-fast", "continue", 400, NOISE),
        ("tight", "terminate", 300, NOISE),
        ("tight", "continue", 300, NOISE),
        (MOVING, "continue", 250, NOISE),
        ("paper-fast", "continue", 250, DISTURBED),
        ("tight", "terminate", 250, DISTURBED),
        (MOVING, "continue", 250, DISTURBED),
        ("tight", "terminate", 150, ACTUATION_ONLY),
        ("tight", "terminate", 150, SENSING_ONLY),
        # no phase noise: the kernel shares the leader terms (and the moving obstacles' states)
        # between worlds at the same time, until the resets of "terminate" desynchronise them
        ("tight", "terminate", 300, SAME_PHASES),
        (MOVING, "continue", 250, SAME_PHASES),
        ("paper-fast", "continue", 130, None),
        # the nearest robots in fixed slots: all sorted, a selection, padding, sensing
        (MOVING + "@R2", "continue", 250, NOISE),
        (CROWD + "@R3", "terminate", 200, NOISE),
        ("tight@R3", "terminate", 200, DISTURBED),
        (CROWD + "@R3", "continue", 150, SENSING_ONLY),
    ],
)
def test_every_world_is_the_single_env_bit_for_bit(scenario, mode, steps, options):
    sc = case_scenario(scenario)
    sc = sc.replace(max_steps=min(sc.max_steps, 120))
    if scenario == MOVING:
        assert any(not o.is_static for o in sc.obstacles)
    NOISE = options  # noqa: N806  (the reset options of this case)
    E, seed = 4, 11
    venv = vector_env(E, scenario=sc, collision_mode=mode)
    singles = [robotenv.parallel_env(scenario=sc, collision_mode=mode) for _ in range(E)]
    agents = singles[0].possible_agents
    vobs, vinfo = venv.reset(seed=seed, options=NOISE)
    for k, env in enumerate(singles):
        obs, infos = env.reset(seed=seed + k, options=NOISE)
        np.testing.assert_array_equal(vobs[k], np.stack([obs[a] for a in agents]))
        _assert_world_equals(vinfo, k, infos, agents)
    rng = np.random.default_rng(0)
    n_end = {"terminated": 0, "truncated": 0}
    for _ in range(steps):
        act = rng.uniform(-0.9, 0.9, (E, sc.n_robots, 2))
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(act)
        assert vobs.dtype == np.float32 and vrew.shape == (E, sc.n_robots)
        for k, env in enumerate(singles):
            obs, rew, term, trunc, infos = env.step({a: act[k, i] for i, a in enumerate(agents)})
            assert bool(vterm[k]) == term[agents[0]] and bool(vtrunc[k]) == trunc[agents[0]]
            np.testing.assert_array_equal(vrew[k], [rew[a] for a in agents])
            stacked = np.stack([obs[a] for a in agents])
            if vterm[k] or vtrunc[k]:
                n_end["terminated" if vterm[k] else "truncated"] += 1
                assert vinfo["_final_obs"][k] and vinfo["_final_info"][k]
                np.testing.assert_array_equal(vinfo["final_obs"][k], stacked)
                _assert_world_equals(vinfo["final_info"], k, infos, agents)
                obs, infos = env.reset(options=NOISE)  # the env's generator goes on
                stacked = np.stack([obs[a] for a in agents])
            elif "final_obs" in vinfo:
                assert vinfo["final_obs"][k] is None and not vinfo["_final_obs"][k]
            np.testing.assert_array_equal(vobs[k], stacked)
            _assert_world_equals(vinfo, k, infos, agents)
    assert n_end["truncated"] > 0
    if scenario == MOVING:  # the obstacles' velocities are observed
        assert np.any(venv.decode_observation(vobs)["obstacles"][..., 2:4] != 0)
    if mode == "terminate":
        assert n_end["terminated"] > 0


def test_shapes_spaces_and_metadata():
    venv = vector_env(3, scenario="paper-fast")
    from gymnasium.vector import AutoresetMode

    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, infos = venv.reset(seed=0)
    d = venv.layout.size
    assert obs.shape == (3, 2, d) and obs.dtype == np.float32
    assert venv.single_observation_space.shape == (2, d)
    assert venv.action_space.shape == (3, 2, 2) and venv.observation_space.contains(obs)
    assert infos["pose"].shape == (3, 2, 3) and infos["time"].shape == (3,)
    assert infos["robot_collision"].dtype == bool
    assert set(infos["reward_terms"]) == {"tracking", "effort", "proximity", "collision"}
    obs, rew, term, trunc, infos = venv.step(np.zeros((3, 2, 2)))
    assert rew.shape == (3, 2) and term.shape == (3,) and trunc.shape == (3,)
    assert term.dtype == bool and trunc.dtype == bool and "final_obs" not in infos
    np.testing.assert_allclose(infos["time"], 0.1)


def test_infos_and_obs_are_owned_by_the_caller():
    venv = vector_env(2, scenario="paper-fast")
    obs, infos = venv.reset(seed=0)
    infos["pose"] += 10.0
    obs += 5.0
    obs2, _, _, _, infos2 = venv.step(np.zeros((2, 2, 2)))
    assert np.all(np.abs(infos2["pose"][..., :2]) < 3.0)
    assert np.all(np.abs(obs2[..., :2]) < 3.0)


def test_a_step_never_writes_into_what_an_earlier_call_returned():
    """Every call returns fresh arrays (no copies needed, none aliased), resets included."""
    sc = tight_scenario().replace(max_steps=6)
    venv = vector_env(3, scenario=sc, collision_mode="terminate")
    kept = [venv.reset(seed=0, options=SAME_PHASES)]
    snapshots = [(kept[0][0].copy(), {k: v.copy() for k, v in _flat(kept[0][1]).items()})]
    rng = np.random.default_rng(1)
    for _ in range(12):
        out = venv.step(rng.uniform(-0.9, 0.9, (3, sc.n_robots, 2)))
        obs, rew, term, trunc, infos = out
        flat = {k: np.array(v, copy=True) for k, v in _flat(infos).items() if k[0] != "_"}
        kept.append((obs, flat, infos))
        snapshots.append((obs.copy(), {k: v.copy() for k, v in flat.items()}))
    np.testing.assert_array_equal(kept[0][0], snapshots[0][0])
    for key, value in _flat(kept[0][1]).items():
        np.testing.assert_array_equal(value, snapshots[0][1][key], err_msg=key)
    for got, snap in zip(kept[1:], snapshots[1:], strict=True):
        np.testing.assert_array_equal(got[0], snap[0])
        for key, value in _flat(got[2]).items():
            if key[0] != "_" and key != "final_obs":
                np.testing.assert_array_equal(value, snap[1][key], err_msg=key)


def test_seeds_are_reproducible_and_worlds_differ():
    a = vector_env(3, scenario="paper-fast")
    b = vector_env(3, scenario="paper-fast")
    oa, _ = a.reset(seed=5, options=NOISE)
    ob, _ = b.reset(seed=5, options=NOISE)
    np.testing.assert_array_equal(oa, ob)
    assert not np.array_equal(oa[0], oa[1])
    oc, _ = b.reset(seed=6, options=NOISE)
    np.testing.assert_array_equal(oa[1], oc[0])  # world k of seed s is world k-1 of seed s+1
    # without noise every world starts at the scenario's start poses
    on, infos = a.reset(seed=1)
    np.testing.assert_array_equal(on[0], on[2])
    np.testing.assert_array_equal(infos["pose"][0], np.array(a.scenario.starts))


def test_autoreset_applies_the_reset_options():
    venv = vector_env(3, scenario="paper-fast", max_cycles=2)
    venv.reset(seed=0, options={"phase_noise": 1.0})
    venv.step(np.zeros((3, 2, 2)))
    _, _, _, trunc, infos = venv.step(np.zeros((3, 2, 2)))
    assert trunc.all() and infos["_final_obs"].all()
    base = np.array([lead.phase for lead in venv.scenario.leaders])
    phases = infos["leader_phase"]
    assert np.all(np.abs(phases - base) <= 1.0) and not np.allclose(phases, base)
    np.testing.assert_array_equal(infos["time"], 0.0)
    np.testing.assert_array_equal(infos["final_info"]["time"], 0.2)


def test_terminate_resets_only_the_world_in_contact():
    sc = Scenario(
        name="crash",
        leaders=(Lissajous(w0=0.2),),
        starts=((0.0, 0.0, 0.0),),
        obstacles=(Obstacle(0.3, 0.0, 0.1),),
        max_steps=50,
    )
    venv = vector_env(2, scenario=sc)
    venv.reset(seed=0)
    act = np.zeros((2, 1, 2))
    act[0] = 0.7  # world 0 drives into the obstacle, world 1 stands still
    for _ in range(10):
        obs, _, term, trunc, infos = venv.step(act)
        if term.any():
            break
    assert term.tolist() == [True, False] and not trunc.any()
    assert infos["final_info"]["obstacle_collision"][0, 0]
    np.testing.assert_array_equal(infos["pose"][0], np.array(sc.starts))
    assert infos["time"][0] == 0.0 and infos["time"][1] > 0.0


@pytest.mark.parametrize(
    "actions, match",
    [
        (np.zeros((2, 2)), r"shape \(2, 2, 2\)"),
        (np.zeros((2, 2, 3)), r"shape \(2, 2, 2\)"),
        (np.full((2, 2, 2), np.nan), "robot_0 in world 0 is not finite"),
        (np.array([[[0, 0], [0, np.inf]], [[0, 0], [0, 0]]]), "robot_1 in world 0"),
        (np.full((2, 2, 2), "a"), "real numeric"),
        (np.ones((2, 2, 2), dtype=bool), "real numeric"),
        (np.ones((2, 2, 2), dtype=complex), "real numeric"),
        ([[[0, 0], [0]], [[0, 0], [0, 0]]], "numeric array"),
        (None, "real numeric"),
    ],
)
def test_bad_actions(actions, match):
    venv = vector_env(2, scenario="paper-fast")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        venv.step(actions)


def test_step_before_reset_and_bad_arguments():
    venv = vector_env(2, scenario="paper-fast")
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((2, 2, 2)))
    for bad in (0, -1, 2.0, True, "4"):
        with pytest.raises(ValueError, match="num_envs"):
            VectorRobotEnv(bad, scenario="paper-fast")
    with pytest.raises(ValueError, match="collision_mode"):
        vector_env(2, scenario="paper-fast", collision_mode="bounce")
    with pytest.raises(ValueError, match="max_cycles"):
        vector_env(2, scenario="paper-fast", max_cycles=0)
    assert vector_env(np.int64(2), scenario="paper-fast", max_cycles=np.int64(5)).num_envs == 2
    for seed in (-1, True, 1.5, [1, 2]):
        with pytest.raises(ValueError, match="seed"):
            venv.reset(seed=seed)
    with pytest.raises(ValueError, match="start_noise"):
        venv.reset(seed=0, options={"start_noise": -1.0})


def test_obstacle_order_is_numbas_argsort_ties_and_nan_included():
    """The allocation-free sort in world_step orders as np.argsort did (<= 15 obstacles)."""
    from numba import njit

    from robotenv._kernels import _insertion_argsort

    @njit
    def reference(values):
        return np.argsort(values)

    @njit
    def ours(values):
        order = np.empty(values.shape[0], dtype=np.int64)
        _insertion_argsort(values, order)
        return order

    rng = np.random.default_rng(0)
    for m in range(16):
        for _ in range(30):
            v = rng.integers(0, 4, m).astype(float)  # many ties
            v[rng.random(m) < 0.2] = np.nan
            np.testing.assert_array_equal(ours(v), reference(v))


def test_scenario_disturbances_and_their_fixed_model_across_autoresets():
    sc = robotenv.get_scenario("paper-fast").replace(
        max_steps=5, disturbances=robotenv.Disturbances(actuation_noise=0.05, obs_noise=0.01)
    )
    venv = vector_env(2, scenario=sc)
    env = robotenv.parallel_env(scenario=sc)
    vobs, vinfo = venv.reset(seed=3)
    obs, infos = env.reset(seed=3)
    np.testing.assert_array_equal(vobs[0], np.stack([obs[a] for a in env.possible_agents]))
    assert vinfo["disturbances"]["obs_noise"].shape == (2, 2, 3)
    np.testing.assert_array_equal(
        vinfo["observed"]["pose"][0, 1], infos["robot_1"]["observed"]["pose"]
    )
    venv.set_autoreset_options({"start_noise": 0.1})  # same disturbances: allowed
    with pytest.raises(ValueError, match="cannot change the disturbances"):
        venv.set_autoreset_options({"actuation_noise": 0.2})
    venv.reset(options={"actuation_noise": 0.2})  # a reset may change them
    _, _, _, _, vinfo = venv.step(np.zeros((2, 2, 2)))
    assert np.all(vinfo["disturbances"]["actuation_noise"] != 0)


def _all_arrays(out):
    """The arrays of one reset or step result, flattened to name -> array (final_obs stacked)."""
    *arrays, infos = out
    flat = {f"out{j}": np.asarray(a) for j, a in enumerate(arrays)}
    for key, value in _flat(infos).items():
        if key == "final_obs":
            flat["final_obs.ended"] = np.array([v is not None for v in value])
            ended = [v.ravel() for v in value if v is not None]
            value = np.concatenate([np.zeros(0, np.float32), *ended])
        elif key == "final_info":
            continue
        flat[key] = np.asarray(value)
    if "final_info" in infos:
        flat.update({f"final.{k}": np.asarray(v) for k, v in _flat(infos["final_info"]).items()})
    return flat


@pytest.mark.slow  # the threaded kernel compiles in about 10 s on a cold cache
@pytest.mark.skipif(
    __import__("numba").config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads"
)
@pytest.mark.parametrize(
    "scenario, mode, options",
    [("tight", "terminate", NOISE), (MOVING, "continue", SAME_PHASES),
     ("paper-fast", "continue", DISTURBED), (CROWD + "@R3", "continue", NOISE)],
)
def test_threads_give_the_bits_of_one_thread(scenario, mode, options):
    sc = case_scenario(scenario).replace(max_steps=40)
    E = 70  # over the threaded kernel's minimum, with automatic resets of a few worlds
    one = vector_env(E, scenario=sc, collision_mode=mode)
    two = vector_env(E, scenario=sc, collision_mode=mode, num_threads=2)
    a, b = _all_arrays(one.reset(seed=3, options=options)), _all_arrays(
        two.reset(seed=3, options=options))
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(90):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        act = rng.uniform(-0.9, 0.9, (E, sc.n_robots, 2))
        a, b = _all_arrays(one.step(act)), _all_arrays(two.step(act))
        ended += int(np.sum(a["out2"] | a["out3"]))
    assert ended > 0


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2", 10_000])
def test_bad_num_threads(bad):
    with pytest.raises(ValueError, match="num_threads"):
        vector_env(2, scenario="paper-fast", num_threads=bad)


def test_reset_worlds_is_an_early_automatic_reset_of_those_worlds_only():
    """Resetting world 1 by hand draws what its automatic reset would; world 0 is untouched."""
    a = vector_env(2, scenario="paper-fast", max_cycles=3)
    b = vector_env(2, scenario="paper-fast", max_cycles=3)
    for venv in (a, b):
        venv.reset(seed=4, options=NOISE)
    zero = np.zeros((2, 2, 2))
    kept = a.step(zero)
    snap = kept[0].copy()
    b.step(zero)
    obs_a, infos_a = a.reset_worlds(np.array([1]))
    np.testing.assert_array_equal(kept[0], snap)  # what step returned is not written
    np.testing.assert_array_equal(infos_a["time"], [0.1, 0.0])
    np.testing.assert_array_equal(obs_a[0], snap[0])
    # b: world 1 reaches its time limit (automatic reset) two steps later; its new episode
    # is the one a drew by hand (the same generator, the same options)
    b.step(zero)
    obs_b, _, _, trunc, _ = b.step(zero)
    assert trunc.all()
    np.testing.assert_array_equal(obs_a[1], obs_b[1])
    # a mask, an empty selection
    obs_m, _ = a.reset_worlds(np.array([True, False]))
    assert obs_m.shape == obs_a.shape
    obs_e, infos_e = a.reset_worlds(np.array([], dtype=int))
    np.testing.assert_array_equal(obs_e, obs_m)


@pytest.mark.parametrize(
    "worlds, match",
    [([2], "in \\[0, 1\\]"), ([-1], "in \\[0, 1\\]"), ([0, 0], "distinct"),
     ([True], "shape \\(2,\\)"), ([[0]], "1-D integer"), ([0.5], "1-D integer")],
)
def test_reset_worlds_bad_arguments(worlds, match):
    venv = vector_env(2, scenario="paper-fast")
    with pytest.raises(RuntimeError, match="before reset"):
        venv.reset_worlds([0])
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        venv.reset_worlds(np.array(worlds))
