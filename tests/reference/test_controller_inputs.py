"""Every controller refuses non-finite inputs and extra agents, naming the robot and the field."""

import importlib.util

import numpy as np
import pytest

import agents
from agents.base import check_inputs
from robotenv.env import RobotTrackingEnv
from robotenv.observations import ObservationLayout
from robotenv.scenario import get_scenario

SCENARIO = "paper-fast"
HAS_CASADI = importlib.util.find_spec("casadi") is not None
HAS_TORCH = (
    importlib.util.find_spec("torch") is not None
    and importlib.util.find_spec("stable_baselines3") is not None
)

AGENTS = [
    pytest.param("pso", id="pso"),
    pytest.param("mopso", id="mopso"),
    pytest.param("ws", id="ws"),
    pytest.param(
        "ipopt", id="ipopt", marks=pytest.mark.skipif(not HAS_CASADI, reason="casadi missing")
    ),
    pytest.param(
        "ipopt-central",
        id="ipopt-central",
        marks=pytest.mark.skipif(not HAS_CASADI, reason="casadi missing"),
    ),
    pytest.param("tracker", id="tracker"),
    *(
        pytest.param(
            algo, id=algo, marks=pytest.mark.skipif(not HAS_TORCH, reason="torch/SB3 missing")
        )
        for algo in ("ppo", "sac", "td3")
    ),
]


@pytest.fixture(scope="module")
def rl_models(tmp_path_factory):
    """Tiny untrained SB3 models (one per algorithm) saved for the scenario."""
    import stable_baselines3 as sb3

    from agents.rl.single import SingleAgentEnv

    out = tmp_path_factory.mktemp("rl")
    paths = {}
    for algo in ("ppo", "sac", "td3"):
        env = SingleAgentEnv(SCENARIO)
        kw = {"n_steps": 8, "batch_size": 8} if algo == "ppo" else {"buffer_size": 16}
        model = getattr(sb3, algo.upper())(
            "MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0, device="cpu", **kw
        )
        paths[algo] = out / f"{algo}.zip"
        model.save(str(paths[algo]))
    return paths


def _controller(name, request):
    options = {}
    if name in ("ppo", "sac", "td3"):
        options["model"] = request.getfixturevalue("rl_models")[name]
    elif name in ("pso", "mopso", "ws"):
        options["seed"] = 0
    return agents.make(name, SCENARIO, **options)


def _nan_in_obs(obs, infos, layout):
    obs["robot_1"] = obs["robot_1"].copy()
    obs["robot_1"][layout.slices["others"].start + 1] = np.nan
    return r'robot_1: observations\["others"\] contains NaN'


def _inf_in_pose(obs, infos, layout):
    infos["robot_1"]["pose"] = np.array([0.0, np.inf, 0.0])
    return r'robot_1: infos\["pose"\] contains inf'


def _nan_time(obs, infos, layout):
    infos["robot_0"]["time"] = float("nan")
    return r'robot_0: infos\["time"\] contains NaN'


def _nan_time_in_obs(obs, infos, layout):
    obs["robot_0"] = obs["robot_0"].copy()
    obs["robot_0"][layout.slices["time"]] = np.nan
    return r'robot_0: observations\["time"\] contains NaN'


def _extra_agent(obs, infos, layout):
    obs["robot_7"] = obs["robot_0"].copy()
    return r"observations have agent\(s\) \['robot_7'\] that the scenario does not have"


CASES = [
    pytest.param(_nan_in_obs, id="nan-obs"),
    pytest.param(_inf_in_pose, id="inf-infos-pose"),
    pytest.param(_nan_time, id="nan-infos-time"),
    pytest.param(_nan_time_in_obs, id="nan-obs-time"),
    pytest.param(_extra_agent, id="extra-agent"),
]


@pytest.fixture(scope="module")
def first_step():
    env = RobotTrackingEnv(get_scenario(SCENARIO))
    return env.reset(seed=0)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", AGENTS)
def test_controller_refuses_bad_inputs(name, case, request, first_step):
    ctrl = _controller(name, request)
    ctrl.reset(seed=0)
    obs0, infos0 = first_step
    obs = dict(obs0)
    infos = {a: dict(i) for a, i in infos0.items()}
    match = case(obs, infos, ctrl.layout)
    with pytest.raises(ValueError, match=match):
        ctrl.act(obs, infos)
    # the good inputs still work afterwards
    actions = ctrl.act(dict(obs0), {a: dict(i) for a, i in infos0.items()})
    assert set(actions) == {"robot_0", "robot_1"}
    assert all(np.all(np.isfinite(v)) for v in actions.values())


def test_nested_info_fields_are_checked_whatever_their_name():
    sc = get_scenario(SCENARIO)
    layout = ObservationLayout(sc)
    obs, infos = RobotTrackingEnv(sc).reset(seed=0)
    infos = {a: dict(i) for a, i in infos.items()}
    infos["robot_1"]["observed"] = {"pose": np.array([0.0, 0.0, np.nan])}
    with pytest.raises(ValueError, match=r'robot_1: infos\["observed"\]\["pose"\] contains NaN'):
        check_inputs(obs, infos, ["robot_0", "robot_1"], layout)


def test_inf_distances_without_neighbours_are_accepted():
    # one robot and no obstacle: robot_distance and obstacle_clearance are +inf by definition
    sc = get_scenario("single")
    obs, infos = RobotTrackingEnv(sc).reset(seed=0)
    assert infos["robot_0"]["robot_distance"] == np.inf
    ctrl = agents.make("tracker", sc)
    ctrl.reset(seed=0)
    assert np.all(np.isfinite(ctrl.act(obs, infos)["robot_0"]))
    infos["robot_0"]["tracking_error"] = np.inf
    with pytest.raises(ValueError, match=r'robot_0: infos\["tracking_error"\] contains inf'):
        ctrl.act(obs, infos)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda o, i: o.pop("robot_1"), r"observations lack agent\(s\) \['robot_1'\]"),
        (
            lambda o, i: o.__setitem__("robot_0", np.zeros(3)),
            r"robot_0: observations\['robot_0'\] has shape \(3,\)",
        ),
        (
            lambda o, i: i.__setitem__("robot_9", {}),
            r"infos have agent\(s\) \['robot_9'\]",
        ),
    ],
    ids=["missing-agent", "wrong-length", "extra-agent-in-infos"],
)
def test_other_malformed_inputs(mutate, match):
    sc = get_scenario(SCENARIO)
    obs, infos = RobotTrackingEnv(sc).reset(seed=0)
    obs, infos = dict(obs), dict(infos)
    mutate(obs, infos)
    ctrl = agents.make("tracker", sc)
    with pytest.raises(ValueError, match=match):
        ctrl.act(obs, infos)
