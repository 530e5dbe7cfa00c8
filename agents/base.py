"""The controller interface shared by MPC, reference and RL agents.

A controller is built from the same :class:`~robotenv.scenario.Scenario` as the environment,
acts from what the environment returns (observations and infos), and leaves a
:class:`StepResult` for every step in :attr:`Controller.last_result`.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robotenv.observations import ObservationLayout
from robotenv.scenario import Scenario, get_scenario

__all__ = ["Controller", "StepResult", "WorldView", "check_inputs", "read_world"]


@dataclass(frozen=True)
class StepResult:
    """What a controller did in one step (all robots together)."""

    actions: np.ndarray
    """Applied wheel speeds ``(n_robots, 2)`` [m/s]."""
    solve_time: float
    """Wall time of :meth:`Controller.act` [s], everything included."""
    plan: np.ndarray | None = None
    """Planned wheel speeds ``(n_robots, N, 2)`` over the horizon, if any."""
    predicted: np.ndarray | None = None
    """Predicted poses ``(n_robots, N, 3)`` under the plan, if any."""
    objectives: np.ndarray | None = None
    """Objective value(s) of the applied plan: ``(n_robots,)`` per-robot costs or a scalar."""
    iterations: int = 0
    """Optimizer iterations (summed over robots for decentralized controllers)."""
    evaluations: int = 0
    """Objective evaluations (candidate plans evaluated)."""
    front_F: np.ndarray | None = None
    """Objective values of the Pareto repository ``(n_rep, n_obj)`` (MOPSO only)."""
    front_X: np.ndarray | None = None
    """Decision vectors of the Pareto repository ``(n_rep, n_dims)`` (MOPSO only)."""
    chosen: int | None = None
    """Index into the repository of the applied member (MOPSO only)."""
    status: str = "ok"
    """Solver status (``"ok"``, ``"fallback"``, solver-specific messages)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Anything else worth recording."""


@dataclass(frozen=True)
class WorldView:
    """The state of the world as a controller sees it, decoded from observations and infos."""

    pose: np.ndarray
    """``(n, 3)`` poses (x, y, theta)."""
    velocity: np.ndarray
    """``(n, 2)`` forward speed and angular rate applied in the last step."""
    time: float
    """Time since reset [s]."""
    phases: np.ndarray
    """``(n,)`` leader phases in use (the scenario's, unless randomized at reset)."""
    others: np.ndarray | None = None
    """``(n, n, 3)`` robot ``i``'s view of robot ``j``'s pose (row ``i``, own entry = ``pose[i]``)
    when the env reports observed values (disturbances on), else None (everyone sees the
    truth)."""
    others_velocity: np.ndarray | None = None
    """``(n, n, 2)`` the (v, omega) robot ``i`` last received from robot ``j``, or None."""
    others_age: np.ndarray | None = None
    """``(n, n)`` int: how many steps old robot ``i``'s information on robot ``j`` is, or None."""


# info fields that are +inf by definition when there is nothing to measure (one robot alone,
# no obstacle): every other number in infos must be finite
_INF_ALLOWED = frozenset({"robot_distance", "obstacle_clearance"})


def _non_finite(value: Any) -> str | None:
    """``"NaN"``, ``"inf"`` or ``"-inf"`` if ``value`` (a number or a numeric array) holds one."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None:
        return None
    if isinstance(value, (int, float, np.number)):
        v = float(value)
        if math.isfinite(v):
            return None
        return "NaN" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    arr = np.asarray(value)
    if arr.dtype.kind not in "fc" or arr.size == 0:
        return None
    bad = arr[~np.isfinite(arr)]
    if bad.size == 0:
        return None
    b = complex(bad.flat[0]) if arr.dtype.kind == "c" else float(bad.flat[0])
    return "NaN" if np.isnan(b) else ("inf" if np.real(b) > 0 else "-inf")


def _check_info(agent: str, info: Any, path: str) -> None:
    """Raise if a number in ``info`` (recursing into sub-dicts) is non-finite."""
    if not isinstance(info, dict):
        return
    for key, value in info.items():
        where = f'{path}["{key}"]'
        if isinstance(value, dict):
            _check_info(agent, value, where)
            continue
        bad = _non_finite(value)
        if bad is None or (bad == "inf" and key in _INF_ALLOWED):
            continue
        raise ValueError(f"{agent}: {where} contains {bad}: {value!r}")


def check_inputs(
    observations: dict[str, np.ndarray],
    infos: dict[str, dict[str, Any]] | None,
    agents: list[str],
    layout: ObservationLayout,
) -> None:
    """Refuse what no controller can act on, naming the robot and the field.

    The observations must hold exactly ``agents`` (a missing or an extra agent is an error,
    since acting for a world other than the scenario's is silently wrong), each of the layout's
    length and finite; every number in ``infos[agent]`` (sub-dicts included, whatever fields
    are present) must be finite, except the distance fields that are ``+inf`` when there is
    nothing to measure (``robot_distance`` with one robot, ``obstacle_clearance`` without
    obstacles).
    """
    if not isinstance(observations, dict):
        raise ValueError(
            f"observations must be a dict {{agent: array}}, got {type(observations).__name__}"
        )
    missing = [a for a in agents if a not in observations]
    if missing:
        raise ValueError(f"observations lack agent(s) {missing}; expected {agents}")
    extra = [a for a in observations if a not in agents]
    if extra:
        raise ValueError(
            f"observations have agent(s) {extra} that the scenario does not have; expected "
            f"exactly {agents}"
        )
    for a in agents:
        try:
            obs = np.asarray(observations[a], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{a}: observations[{a!r}] is not numeric: {exc}") from None
        if obs.shape != (layout.size,):
            raise ValueError(
                f"{a}: observations[{a!r}] has shape {obs.shape}, expected ({layout.size},)"
            )
        if not np.all(np.isfinite(obs)):
            for name, sl in layout.slices.items():
                bad = _non_finite(obs[sl])
                if bad is not None:
                    raise ValueError(f'{a}: observations["{name}"] contains {bad}: {obs[sl]!r}')
    if infos is None:
        return
    if not isinstance(infos, dict):
        raise ValueError(
            f"infos must be a dict {{agent: dict}} or None, got {type(infos).__name__}"
        )
    extra = [a for a in infos if a not in agents]
    if extra:
        raise ValueError(
            f"infos have agent(s) {extra} that the scenario does not have; expected {agents}"
        )
    for a in agents:
        if a in infos:
            _check_info(a, infos[a], "infos")


def read_world(
    observations: dict[str, np.ndarray],
    infos: dict[str, dict[str, Any]] | None,
    scenario: Scenario,
    layout: ObservationLayout | None = None,
) -> WorldView:
    """Decode the robots' poses, velocities, time and leader phases from one env step.

    The inputs are checked first with :func:`check_inputs` (``ValueError`` naming the robot
    and the field for a non-finite number, a missing or an extra agent).
    With disturbances on, the env's ``infos[a]["observed"]`` is used: ``pose`` is then every
    robot's noisy view of itself and ``others*`` what each robot last received from the
    others (delayed, dropped, noisy), so that controllers see what a real robot would.
    """
    layout = layout or ObservationLayout(scenario)
    agents = [f"robot_{i}" for i in range(scenario.n_robots)]
    check_inputs(observations, infos, agents, layout)
    obs = np.stack([np.asarray(observations[a], dtype=np.float64) for a in agents])
    f = layout.decode(obs)
    pose = np.column_stack(
        [f["pose"][:, 0], f["pose"][:, 1], np.arctan2(f["pose"][:, 3], f["pose"][:, 2])]
    )
    t = float(f["time"][0, 0])
    others = others_vel = others_age = None
    if infos and all("observed" in infos.get(a, {}) for a in agents):
        # disturbances on: each robot sees its noisy own pose and stale, noisy others
        seen = [infos[a]["observed"] for a in agents]
        pose = np.stack([np.asarray(o["pose"], dtype=np.float64) for o in seen])
        others = np.stack([np.asarray(o["others_pose"], dtype=np.float64) for o in seen])
        others_vel = np.stack([np.asarray(o["others_velocity"], dtype=np.float64) for o in seen])
        others_age = np.stack([np.asarray(o["others_age"], dtype=np.int64) for o in seen])
        t = float(infos[agents[0]]["time"])
    elif infos and all("pose" in infos.get(a, {}) for a in agents):
        # infos carry the float64 truth; observations are float32
        pose = np.stack([np.asarray(infos[a]["pose"], dtype=np.float64) for a in agents])
        t = float(infos[agents[0]]["time"])
    if infos and all("leader_phase" in infos.get(a, {}) for a in agents):
        phases = np.array([infos[a]["leader_phase"] for a in agents], dtype=np.float64)
    else:
        w0 = np.array([lead.w0 for lead in scenario.leaders])
        arg = np.arctan2(f["leader_phase"][:, 1], f["leader_phase"][:, 0])
        phases = np.mod(arg - w0 * t, 2 * math.pi)
    return WorldView(pose=pose, velocity=f["velocity"].copy(), time=t, phases=phases,
                     others=others, others_velocity=others_vel, others_age=others_age)


class Controller(abc.ABC):
    """Base class: ``reset(seed)``, then ``act(observations, infos)`` once per env step."""

    name: str = "controller"

    def __init__(self, scenario: str | Scenario | None = None):
        self.scenario: Scenario = get_scenario(scenario)
        self.layout = ObservationLayout(self.scenario)
        self.agents = [f"robot_{i}" for i in range(self.scenario.n_robots)]
        self.last_result: StepResult | None = None

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous episode (plans, warm starts) and reseed the controller."""
        self.last_result = None

    @abc.abstractmethod
    def act(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]] | None = None
    ) -> dict[str, np.ndarray]:
        """Return ``{agent: (v_r, v_l)}`` for every robot; set :attr:`last_result`."""

    def check_inputs(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]] | None
    ) -> None:
        """Run :func:`check_inputs` for this controller's agents (``act`` without read_world)."""
        check_inputs(observations, infos, self.agents, self.layout)

    def _actions_dict(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        a = np.asarray(actions, dtype=np.float32)
        return {agent: a[i] for i, agent in enumerate(self.agents)}
