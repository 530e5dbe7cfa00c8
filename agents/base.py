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

__all__ = ["Controller", "StepResult", "WorldView", "read_world"]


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


def read_world(
    observations: dict[str, np.ndarray],
    infos: dict[str, dict[str, Any]] | None,
    scenario: Scenario,
    layout: ObservationLayout | None = None,
) -> WorldView:
    """Decode the robots' poses, velocities, time and leader phases from one env step.

    With disturbances on, the env's ``infos[a]["observed"]`` is used: ``pose`` is then every
    robot's noisy view of itself and ``others*`` what each robot last received from the
    others (delayed, dropped, noisy), so that controllers see what a real robot would.
    """
    layout = layout or ObservationLayout(scenario)
    agents = [f"robot_{i}" for i in range(scenario.n_robots)]
    missing = [a for a in agents if a not in observations]
    if missing:
        raise ValueError(f"observations lack agent(s) {missing}; expected {agents}")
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

    def _actions_dict(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        a = np.asarray(actions, dtype=np.float32)
        return {agent: a[i] for i, agent in enumerate(self.agents)}
