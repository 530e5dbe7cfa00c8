"""The one description of the world: robots, leaders, obstacles, timing and reward weights.

Everything the environment simulates and every controller predicts is read from a frozen
:class:`Scenario`. Presets are available by name (:func:`get_scenario`, :data:`PRESETS`) and any
scenario can be written to / read from TOML (:meth:`Scenario.to_toml`, :func:`load_scenario`).

Choices the paper (Merabti, Belarbi & Bouchachi) leaves open, made here once:

================  ==========  ==================================================================
quantity          value       why
================  ==========  ==================================================================
wheel base b      0.15 m      small indoor robot; wheel speeds of +-0.7 m/s could turn it at
                              2 * 0.7 / 0.15 = 9.3 rad/s, so the paper's |omega| <= 5 rad/s
                              limit (16) is active (it only binds for b < 0.28 m)
body radius       0.08 m      a robot of ~16 cm diameter around the wheel axle
sampling time dt  0.1 s       the usual rate for PSO-NMPC of mobile robots; the leader moves
                              4 mm (paper) / 4 cm (paper-fast) per step
safety distance   0.30 m      robot centre to robot centre (0.14 m of air between bodies)
obstacle margin   0.05 m      extra clearance the controllers should keep from obstacles
obstacles         r = 0.10 m  at the figure-8 points s = pi/4 and s = 5 pi/4, i.e.
                              (0.707, 1.0) and (-0.707, 1.0): on both leaders' path, one
                              in each lobe, away from the crossing at the origin
start headings    +-pi/2      each robot faces the direction its leader moves at t = 0
episode           one lap     2 pi / w0 (paper: 314.2 s = 3142 steps; paper-fast: 314 steps)
================  ==========  ==================================================================

The second leader has phase pi, which with ``y = sin(2 w0 t + phi)`` makes it the point reflection
of the first: the same figure-8 run in the opposite direction, so the robots meet head-on at the
origin at ``t = pi / (2 w0)``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "OBSTACLE_MOTIONS",
    "PRESETS",
    "Lissajous",
    "Obstacle",
    "RewardWeights",
    "RobotSpec",
    "Scenario",
    "get_scenario",
    "load_scenario",
    "preset_names",
]


def _check_finite(owner: str, name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")


def _check_positive(owner: str, name: str, value: float) -> None:
    _check_finite(owner, name, value)
    if value <= 0:
        raise ValueError(f"{owner}.{name} must be > 0, got {value!r}")


def _check_nonneg(owner: str, name: str, value: float) -> None:
    _check_finite(owner, name, value)
    if value < 0:
        raise ValueError(f"{owner}.{name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class RobotSpec:
    """Geometry and actuator limits of a differential-drive robot (paper eqs. (11)-(16))."""

    wheel_base: float = 0.15
    """Distance b between the wheel centres [m]."""
    radius: float = 0.08
    """Radius of the robot's circular body [m]; contact when bodies overlap."""
    max_wheel_speed: float = 0.7
    """Limit on each wheel's linear speed, |v_r|, |v_l| <= this [m/s] (eq. 15)."""
    max_angular_rate: float = 5.0
    """Limit on the body's angular rate |omega| [rad/s] (eq. 16)."""

    def __post_init__(self) -> None:
        for name in ("wheel_base", "radius", "max_wheel_speed", "max_angular_rate"):
            _check_positive("RobotSpec", name, float(getattr(self, name)))

    @property
    def max_speed(self) -> float:
        """Largest forward speed [m/s] (both wheels at the limit)."""
        return self.max_wheel_speed


@dataclass(frozen=True)
class Lissajous:
    """Virtual leader on ``x = cx + ax cos(w0 t + phase)``, ``y = cy + ay sin(ratio w0 t + phase)``.

    With the defaults (ratio 2) the curve is the paper's figure-8.
    """

    w0: float = 0.02
    """Pulsation omega_0 [rad/s]; one lap of the figure-8 takes 2 pi / w0 seconds."""
    phase: float = 0.0
    """Phase phi [rad], added to both arguments as in the paper."""
    ax: float = 1.0
    """Amplitude of x [m]."""
    ay: float = 1.0
    """Amplitude of y [m]."""
    ratio: float = 2.0
    """Frequency ratio of y to x (2 for the figure-8)."""
    cx: float = 0.0
    """Centre x [m]."""
    cy: float = 0.0
    """Centre y [m]."""

    def __post_init__(self) -> None:
        _check_positive("Lissajous", "w0", float(self.w0))
        _check_positive("Lissajous", "ax", float(self.ax))
        _check_positive("Lissajous", "ay", float(self.ay))
        _check_positive("Lissajous", "ratio", float(self.ratio))
        for name in ("phase", "cx", "cy"):
            _check_finite("Lissajous", name, float(getattr(self, name)))

    @property
    def period(self) -> float:
        """Time of one lap of the x component [s]."""
        return 2.0 * math.pi / self.w0


OBSTACLE_MOTIONS = ("static", "line", "lissajous")
"""Kinds of obstacle motion (:attr:`Obstacle.motion`)."""

_LISSAJOUS_START_TOL = 1e-9


def _obstacle_real(name: str, value: Any) -> float:
    """``value`` as a float if it is a finite real number (not a bool or a string)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"Obstacle.{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"Obstacle.{name} must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle: static, moving on a straight line, or on its own Lissajous curve.

    ``x, y`` is the centre at t = 0; :func:`robotenv.obstacles.obstacle_states` gives the
    centre and velocity at any time (the one definition of the motion).
    """

    x: float
    """Centre x at t = 0 [m]."""
    y: float
    """Centre y at t = 0 [m]."""
    radius: float
    """Radius [m]."""
    motion: str = "static"
    """``"static"``, ``"line"`` (velocity ``vx, vy``, ping-pong over ``travel``) or
    ``"lissajous"`` (the centre follows :attr:`path`)."""
    vx: float = 0.0
    """Velocity x of a ``"line"`` obstacle [m/s] (0 otherwise)."""
    vy: float = 0.0
    """Velocity y of a ``"line"`` obstacle [m/s] (0 otherwise)."""
    travel: float = 0.0
    """Length of a ``"line"`` obstacle's back-and-forth stroke from (x, y) along (vx, vy) [m];
    0: unbounded straight motion."""
    path: Lissajous | None = None
    """Curve of a ``"lissajous"`` obstacle (None otherwise); (x, y) must be its point at t = 0."""

    def __post_init__(self) -> None:
        for name in ("x", "y", "radius", "vx", "vy", "travel"):
            object.__setattr__(self, name, _obstacle_real(name, getattr(self, name)))
        if self.radius <= 0:
            raise ValueError(f"Obstacle.radius must be > 0, got {self.radius!r}")
        if not isinstance(self.motion, str) or self.motion not in OBSTACLE_MOTIONS:
            raise ValueError(
                f"Obstacle.motion must be one of {OBSTACLE_MOTIONS}, got {self.motion!r}"
            )
        if self.travel < 0:
            raise ValueError(f"Obstacle.travel must be >= 0, got {self.travel!r}")
        if self.motion != "line" and (self.vx != 0 or self.vy != 0 or self.travel != 0):
            raise ValueError(
                f"Obstacle.vx, vy and travel must be 0 for motion {self.motion!r} (only 'line' "
                f"obstacles move on a line), got vx={self.vx!r}, vy={self.vy!r}, "
                f"travel={self.travel!r}"
            )
        if self.motion == "line" and self.vx == 0 and self.vy == 0:
            raise ValueError("Obstacle.vx, vy must not both be 0 for motion 'line' (use 'static')")
        if self.motion == "lissajous":
            if not isinstance(self.path, Lissajous):
                raise ValueError(
                    f"Obstacle.path must be a Lissajous for motion 'lissajous', got {self.path!r}"
                )
            x0, y0 = self.path_start(self.path)
            if abs(self.x - x0) > _LISSAJOUS_START_TOL or abs(self.y - y0) > _LISSAJOUS_START_TOL:
                raise ValueError(
                    f"Obstacle.x, y = ({self.x!r}, {self.y!r}) must equal the path's point at "
                    f"t = 0, ({x0!r}, {y0!r}), within {_LISSAJOUS_START_TOL} m "
                    "(Obstacle.on_path builds it)"
                )
        elif self.path is not None:
            raise ValueError(
                f"Obstacle.path must be None for motion {self.motion!r}, got {self.path!r}"
            )

    @staticmethod
    def path_start(path: Lissajous) -> tuple[float, float]:
        """The point of ``path`` at t = 0 [m]."""
        return (
            path.cx + path.ax * math.cos(path.phase),
            path.cy + path.ay * math.sin(path.phase),
        )

    @classmethod
    def on_path(cls, path: Lissajous, radius: float) -> Obstacle:
        """A ``"lissajous"`` obstacle of ``radius`` whose centre follows ``path`` from t = 0."""
        x0, y0 = cls.path_start(path)
        return cls(x0, y0, radius, motion="lissajous", path=path)

    @property
    def is_static(self) -> bool:
        """True if the obstacle never moves."""
        return self.motion == "static"

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (a TOML ``[[obstacles]]`` table): static ones keep only x, y, radius."""
        d: dict[str, Any] = {"x": self.x, "y": self.y, "radius": self.radius}
        if self.motion == "line":
            d.update(motion="line", vx=self.vx, vy=self.vy, travel=self.travel)
        elif self.motion == "lissajous":
            d.update(motion="lissajous", path=dataclasses.asdict(self.path))
        return d

    @classmethod
    def from_dict(cls, table: Any, where: str = "obstacle") -> Obstacle:
        """Build from a ``[[obstacles]]`` table (``path`` an inline Lissajous table)."""
        if not isinstance(table, Mapping):
            raise ValueError(f"{where} must be a table, got {table!r}")
        table = dict(table)
        if "path" in table:
            table["path"] = _build(Lissajous, table["path"], f"{where}.path")
        return _build(cls, table, where)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-agent reward terms (reward = -sum of weighted terms)."""

    tracking: float = 1.0
    """Weight of the squared distance to the own leader [1/m^2]."""
    effort: float = 0.01
    """Weight of the squared wheel speeds [s^2/m^2]."""
    proximity: float = 1.0
    """Weight of the squared intrusion into the safety distances [1/m^2]."""
    collision: float = 10.0
    """Penalty per step in contact with a robot or an obstacle."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_nonneg("RewardWeights", f.name, float(getattr(self, f.name)))


@dataclass(frozen=True)
class Scenario:
    """A complete task: n robots, one leader each, obstacles (static or moving), timing and rewards.

    Robot ``i`` tracks ``leaders[i]`` from ``starts[i]`` (x, y, theta). All robots share one
    :class:`RobotSpec`.
    """

    name: str = "custom"
    """Name shown in tables and files."""
    leaders: tuple[Lissajous, ...] = (Lissajous(),)
    """One leader per robot; the number of robots is ``len(leaders)``."""
    starts: tuple[tuple[float, float, float], ...] = ((0.25, 0.0, math.pi / 2),)
    """Start pose (x [m], y [m], theta [rad]) of each robot."""
    obstacles: tuple[Obstacle, ...] = ()
    """Circular obstacles, static or moving (see :class:`Obstacle`)."""
    robot: RobotSpec = field(default_factory=RobotSpec)
    """Geometry and limits shared by all robots."""
    dt: float = 0.1
    """Sampling time [s]: actions are held constant over one step."""
    max_steps: int = 3142
    """Episode length in steps (truncation)."""
    safety_distance: float = 0.30
    """Minimum centre-to-centre distance the robots should keep [m]."""
    obstacle_margin: float = 0.05
    """Clearance beyond contact the robots should keep from obstacles [m]."""
    weights: RewardWeights = field(default_factory=RewardWeights)
    """Reward weights."""
    n_obstacle_obs: int = 2
    """Number of nearest obstacles in each observation (padded when fewer)."""
    n_lookahead: int = 3
    """Number of future reference points in each observation."""
    lookahead_dt: float = 0.5
    """Time between the look-ahead reference points [s]."""

    def __post_init__(self) -> None:
        # normalise sequences to tuples so the dataclass stays hashable and immutable
        object.__setattr__(self, "leaders", tuple(self.leaders))
        object.__setattr__(self, "starts", tuple(tuple(float(v) for v in s) for s in self.starts))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Scenario.name must be a non-empty string, got {self.name!r}")
        if len(self.leaders) < 1:
            raise ValueError("Scenario.leaders must hold at least one leader (one per robot)")
        for i, lead in enumerate(self.leaders):
            if not isinstance(lead, Lissajous):
                raise ValueError(f"Scenario.leaders[{i}] must be a Lissajous, got {lead!r}")
        if len(self.starts) != len(self.leaders):
            raise ValueError(
                f"Scenario.starts must have one pose per leader ({len(self.leaders)}), "
                f"got {len(self.starts)}"
            )
        for i, s in enumerate(self.starts):
            if len(s) != 3 or not all(math.isfinite(v) for v in s):
                raise ValueError(f"Scenario.starts[{i}] must be a finite (x, y, theta), got {s!r}")
        for i, o in enumerate(self.obstacles):
            if not isinstance(o, Obstacle):
                raise ValueError(f"Scenario.obstacles[{i}] must be an Obstacle, got {o!r}")
        if not isinstance(self.robot, RobotSpec):
            raise ValueError(f"Scenario.robot must be a RobotSpec, got {self.robot!r}")
        if not isinstance(self.weights, RewardWeights):
            raise ValueError(f"Scenario.weights must be a RewardWeights, got {self.weights!r}")
        _check_positive("Scenario", "dt", float(self.dt))
        _check_positive("Scenario", "lookahead_dt", float(self.lookahead_dt))
        for name in ("max_steps", "n_obstacle_obs", "n_lookahead"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"Scenario.{name} must be an int, got {v!r}")
        if self.max_steps < 1:
            raise ValueError(f"Scenario.max_steps must be >= 1, got {self.max_steps}")
        if self.n_obstacle_obs < 0 or self.n_lookahead < 0:
            raise ValueError(
                "Scenario.n_obstacle_obs and Scenario.n_lookahead must be >= 0, got "
                f"{self.n_obstacle_obs} and {self.n_lookahead}"
            )
        _check_nonneg("Scenario", "obstacle_margin", float(self.obstacle_margin))
        _check_finite("Scenario", "safety_distance", float(self.safety_distance))
        if self.safety_distance < 2 * self.robot.radius:
            raise ValueError(
                f"Scenario.safety_distance must be >= 2 * robot.radius = "
                f"{2 * self.robot.radius:.3f} m, got {self.safety_distance}"
            )
        self.check_poses([s[:2] for s in self.starts], what="starts")

    # --- derived -------------------------------------------------------------------------
    @property
    def n_robots(self) -> int:
        """Number of robots (one per leader)."""
        return len(self.leaders)

    @property
    def duration(self) -> float:
        """Episode duration [s]."""
        return self.max_steps * self.dt

    def check_poses(self, xy: Sequence[Sequence[float]], what: str = "poses") -> None:
        """Raise ``ValueError`` if robots at ``xy`` would start in contact with anything.

        Obstacles are taken at their t = 0 centres (``Obstacle.x, y``).
        """
        r = self.robot.radius
        for i, (x, y) in enumerate(xy):
            for k, o in enumerate(self.obstacles):
                d = math.hypot(x - o.x, y - o.y)
                if d < o.radius + r:
                    raise ValueError(
                        f"Scenario.{what}[{i}] = ({x:.3f}, {y:.3f}) is inside obstacle {k} "
                        f"(distance {d:.3f} m < obstacle radius + robot radius "
                        f"{o.radius + r:.3f} m)"
                    )
            for j in range(i):
                d = math.hypot(x - xy[j][0], y - xy[j][1])
                if d < 2 * r:
                    raise ValueError(
                        f"Scenario.{what}[{i}] and [{j}] overlap (distance {d:.3f} m < "
                        f"2 * robot.radius = {2 * r:.3f} m)"
                    )

    def replace(self, **changes: Any) -> Scenario:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # --- TOML ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the TOML layout)."""
        d: dict[str, Any] = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ("leaders", "starts", "obstacles", "robot", "weights")
        }
        d["robot"] = dataclasses.asdict(self.robot)
        d["weights"] = dataclasses.asdict(self.weights)
        d["robots"] = [
            {"start": list(s), "leader": dataclasses.asdict(lead)}
            for s, lead in zip(self.starts, self.leaders, strict=True)
        ]
        d["obstacles"] = [o.to_dict() for o in self.obstacles]
        return d

    def to_toml(self) -> str:
        """Serialise to TOML text (readable back with :func:`load_scenario`)."""
        return _dump_toml(self.to_dict())

    def save(self, path: str | Path) -> None:
        """Write the scenario as TOML atomically."""
        from robotenv.io import atomic_write_text

        atomic_write_text(path, self.to_toml())

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "scenario") -> Scenario:
        """Build from the plain-data layout, naming the offending key on error."""
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)} - {"leaders", "starts"}
        known |= {"robots"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(
                f"{source}: unknown key(s) {sorted(unknown)}; allowed: {sorted(known)}"
            )
        kwargs: dict[str, Any] = {}
        try:
            robots = data.pop("robots", None)
            if robots is not None:
                if not isinstance(robots, list) or not robots:
                    raise ValueError(f"{source}: 'robots' must be a non-empty array of tables")
                leaders, starts = [], []
                for i, rb in enumerate(robots):
                    if not isinstance(rb, Mapping) or set(rb) - {"start", "leader"}:
                        raise ValueError(
                            f"{source}: robots[{i}] must be a table with keys 'start' and "
                            f"'leader', got {rb!r}"
                        )
                    if "start" not in rb:
                        raise ValueError(f"{source}: robots[{i}].start is missing")
                    starts.append(tuple(rb["start"]))
                    leaders.append(
                        _build(Lissajous, rb.get("leader", {}), f"{source}: robots[{i}].leader")
                    )
                kwargs["leaders"] = tuple(leaders)
                kwargs["starts"] = tuple(starts)
            if "obstacles" in data:
                kwargs["obstacles"] = tuple(
                    Obstacle.from_dict(o, f"{source}: obstacles[{k}]")
                    for k, o in enumerate(data.pop("obstacles"))
                )
            if "robot" in data:
                kwargs["robot"] = _build(RobotSpec, data.pop("robot"), f"{source}: robot")
            if "weights" in data:
                kwargs["weights"] = _build(RewardWeights, data.pop("weights"), f"{source}: weights")
            kwargs.update(data)
            return cls(**kwargs)
        except TypeError as exc:  # wrong value types reaching the dataclasses
            raise ValueError(f"{source}: {exc}") from exc


def _build(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, Mapping):
        raise ValueError(f"{where} must be a table, got {table!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(table) - names
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(names)}")
    try:
        return cls(**table)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc
    except TypeError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _dump_toml(d: Mapping[str, Any]) -> str:
    """Write the scenario layout: scalars, sub-tables and arrays of tables (one level)."""
    lines = []
    for k, v in d.items():
        if not isinstance(v, (Mapping, list)) or (
            isinstance(v, list) and not (v and isinstance(v[0], Mapping))
        ):
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, Mapping):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, v in d.items():
        if isinstance(v, list) and v and isinstance(v[0], Mapping):
            for item in v:
                lines.append(f"\n[[{k}]]")
                for kk, vv in item.items():
                    if isinstance(vv, Mapping):
                        inner = ", ".join(f"{a} = {_toml_value(b)}" for a, b in vv.items())
                        lines.append(f"{kk} = {{ {inner} }}")
                    else:
                        lines.append(f"{kk} = {_toml_value(vv)}")
    return "\n".join(lines) + "\n"


# --- presets -------------------------------------------------------------------------------
def _figure8_point(s: float) -> tuple[float, float]:
    return math.cos(s), math.sin(2 * s)


def _paper(w0: float, name: str) -> Scenario:
    obstacles = tuple(
        Obstacle(*_figure8_point(s), radius=0.10) for s in (math.pi / 4, 5 * math.pi / 4)
    )
    lap_steps = int(round(2 * math.pi / w0 / 0.1))
    return Scenario(
        name=name,
        leaders=(Lissajous(w0=w0, phase=0.0), Lissajous(w0=w0, phase=math.pi)),
        starts=((0.25, 0.0, math.pi / 2), (-0.75, 0.0, -math.pi / 2)),
        obstacles=obstacles,
        dt=0.1,
        max_steps=lap_steps,
    )


def _ring(n: int, w0: float = 0.2) -> Scenario:
    """N robots, leaders spread in phase on the same figure-8, no obstacles."""
    leaders = tuple(Lissajous(w0=w0, phase=2 * math.pi * i / n) for i in range(n))
    starts = []
    for lead in leaders:
        x, y = math.cos(lead.phase), math.sin(lead.phase)
        starts.append((0.8 * x, 0.8 * y, lead.phase + math.pi / 2))
    return Scenario(
        name=f"ring-{n}",
        leaders=leaders,
        starts=tuple(starts),
        max_steps=int(round(2 * math.pi / w0 / 0.1)),
    )


PRESETS: dict[str, Any] = {
    "paper": lambda: _paper(0.02, "paper"),
    "paper-fast": lambda: _paper(0.2, "paper-fast"),
    "single": lambda: Scenario(
        name="single",
        leaders=(Lissajous(w0=0.2),),
        starts=((0.25, 0.0, math.pi / 2),),
        max_steps=314,
    ),
    "ring-3": lambda: _ring(3),
    "ring-4": lambda: _ring(4),
}
"""Preset factories by name."""


def preset_names() -> list[str]:
    """Names accepted by :func:`get_scenario`."""
    return sorted(PRESETS)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario from a TOML file, naming the key that is wrong on error."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"scenario file {str(p)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"scenario file {str(p)!r} is not valid TOML: {exc}") from exc
    data.setdefault("name", p.stem)
    return Scenario.from_dict(data, source=str(p))


def get_scenario(scenario: str | Path | Scenario | None = None) -> Scenario:
    """Resolve a preset, suite name (``"suite:v1/test/7"``), TOML path or :class:`Scenario`.

    ``None`` is ``"paper"``.
    """
    if scenario is None:
        return PRESETS["paper"]()
    if isinstance(scenario, Scenario):
        return scenario
    s = str(scenario)
    if s.startswith("suite:"):
        from robotenv.suite import get_suite_scenario

        return get_suite_scenario(s)
    if s in PRESETS:
        return PRESETS[s]()
    if s.endswith(".toml") or Path(s).is_file():
        return load_scenario(s)
    raise ValueError(
        f"unknown scenario {s!r}: use a preset name ({', '.join(preset_names())}), a suite "
        "name such as 'suite:v1/train/0', or the path of a .toml file"
    )
