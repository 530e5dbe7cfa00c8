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
import json
import math
import numbers
import sys
import warnings
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "FILE_DEFAULTS",
    "MAX_DELAY_STEPS",
    "MAX_MAGNITUDE",
    "MAX_RECORD_BYTES",
    "MIN_MAGNITUDE",
    "MAX_STEPS",
    "OBSTACLE_MOTIONS",
    "PRESETS",
    "Disturbances",
    "FieldError",
    "Lissajous",
    "Obstacle",
    "RewardWeights",
    "RobotSpec",
    "Scenario",
    "get_scenario",
    "load_scenario",
    "preset_names",
    "record_bytes",
]


MAX_STEPS = 10**7
"""Longest episode accepted [steps] (11.6 days at dt = 0.1 s)."""
MAX_RECORD_BYTES = 4 * 2**30
"""Largest estimated episode record accepted [bytes] (see :func:`record_bytes`)."""
MAX_MAGNITUDE = 1e6
"""Largest absolute value of any length [m], time [s], speed [m/s], rate [rad/s], ratio, weight
or noise level of a scenario (in those units; headings and phases are not bounded). Within it,
poses, velocities and squared distances stay finite over the longest episode, in the float32
observations and the float64 rewards; a finite 1e300 would overflow them to inf and NaN."""
MIN_MAGNITUDE = 1e-6
"""Smallest value of a quantity that must be > 0 (wheel base, radii, dt, w0, limits, ...): the
wheel base and its factor divide the wheel speeds, and below this the angular rate overflows."""
_SPAN = f"[-{MAX_MAGNITUDE:g}, {MAX_MAGNITUDE:g}]"
_POSITIVE = f"[{MIN_MAGNITUDE:g}, {MAX_MAGNITUDE:g}]"
_NONNEG = f"[0, {MAX_MAGNITUDE:g}]"
MAX_SLOTS = 1000
"""Upper bound of ``n_lookahead``, ``n_obstacle_obs`` and ``n_robot_obs`` (each costs observation
entries)."""


def record_bytes(n_robots: int, max_steps: int) -> int:
    """Lower estimate of the memory an episode record takes [bytes].

    Per step :class:`robotenv.metrics.Episode` holds a pose (3), a reference (2), applied and
    requested wheels (2 + 2) and a reward (1) per robot, and a time, two solve times, the
    iteration and evaluation counts and a status (6), all 8-byte values:
    ``max_steps * (48 + 80 * n_robots)``.
    """
    return int(max_steps) * (48 + 80 * int(n_robots))


def describe(value: Any) -> str:
    """A value as messages show it, with its TOML type: ``"0.2" (a string)``, ``true (a bool)``."""
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False) + " (a string)"
    if isinstance(value, bool):
        return ("true" if value else "false") + " (a bool)"
    if isinstance(value, Mapping):
        return f"{dict(value)!r} (a table)"
    if isinstance(value, (list, tuple)):
        return f"{list(value)!r} (an array)"
    if isinstance(value, numbers.Integral):
        return f"{int(value)} (an int)"
    if isinstance(value, numbers.Real):
        return f"{float(value)!r} (a float)"
    return f"{value!r} (a {type(value).__name__})"


def is_real(value: Any) -> bool:
    """True for a real number (Python or numpy int or float), False for bools and strings."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def is_array(value: Any) -> bool:
    """True for an ordered collection (list, tuple, numpy array), False for strings and tables."""
    return isinstance(value, Collection) and not isinstance(
        value, (str, bytes, Mapping, set, frozenset)
    )


def is_int(value: Any) -> bool:
    """True for a Python or numpy integer, False for bools and floats."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


class FieldError(ValueError):
    """A dataclass field with a value of the wrong type or out of range.

    ``str(exc)`` reads ``Owner.field must be <rule>, got <value>``; scenario loading rewrites
    it as ``file: path.to.field: expected <expected>, got <value> (<type>)``.
    """

    def __init__(self, owner: str, name: str, rule: str, expected: str, value: Any):
        self.owner, self.field, self.expected, self.value = owner, name, expected, value
        self.rule = rule
        shown = repr(value) if is_real(value) else describe(value)
        super().__init__(f"{owner}.{name} must be {rule}, got {shown}")

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.owner, self.field, self.rule, self.expected, self.value))


def _check_real(owner: str, name: str, value: Any, expected: str) -> float:
    if not is_real(value):
        raise FieldError(owner, name, "a real number (not a bool or a string)", expected, value)
    return float(value)


def _check_finite(owner: str, name: str, value: Any, bounded: bool = False) -> None:
    """A finite number; with ``bounded``, also ``|value| <= MAX_MAGNITUDE``."""
    if not math.isfinite(_check_real(owner, name, value, "a finite number")):
        raise FieldError(owner, name, "finite", "a finite number", value)
    if bounded and abs(value) > MAX_MAGNITUDE:
        raise FieldError(owner, name, f"in {_SPAN}", f"a number in {_SPAN}", value)


def _check_positive(owner: str, name: str, value: Any) -> None:
    v = _check_real(owner, name, value, "a number > 0")
    if not math.isfinite(v):
        raise FieldError(owner, name, "finite", "a finite number > 0", value)
    if v <= 0:
        raise FieldError(owner, name, "> 0", "a number > 0", value)
    if not MIN_MAGNITUDE <= v <= MAX_MAGNITUDE:
        raise FieldError(owner, name, f"in {_POSITIVE}", f"a number in {_POSITIVE}", value)


def _check_nonneg(owner: str, name: str, value: Any) -> None:
    v = _check_real(owner, name, value, "a number >= 0")
    if not math.isfinite(v):
        raise FieldError(owner, name, "finite", "a finite number >= 0", value)
    if v < 0:
        raise FieldError(owner, name, ">= 0", "a number >= 0", value)
    if v > MAX_MAGNITUDE:
        raise FieldError(owner, name, f"in {_NONNEG}", f"a number in {_NONNEG}", value)


def _check_int(owner: str, name: str, value: Any, lo: int, hi: int | None = None) -> None:
    rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
    if not is_int(value):
        raise FieldError(owner, name, f"an int {rng}", f"an integer {rng}", value)
    if value < lo or (hi is not None and value > hi):
        raise FieldError(owner, name, rng, f"an integer {rng}", value)


def _max_steps(n_robots: int) -> int:
    return MAX_RECORD_BYTES // (48 + 80 * n_robots)


def _pose3(i: int, pose: Any) -> tuple[float, float, float]:
    """A start pose as three floats, or a :class:`FieldError` naming ``starts[i]``."""
    expected = (f"an array of 3 finite numbers (x [m], y [m], theta [rad]; x and y in {_SPAN})")
    ok = is_array(pose) and len(pose) == 3
    if not ok or not all(is_real(v) and math.isfinite(v) for v in pose):
        raise FieldError("Scenario", f"starts[{i}]", expected, expected, pose)
    if abs(pose[0]) > MAX_MAGNITUDE or abs(pose[1]) > MAX_MAGNITUDE:
        raise FieldError("Scenario", f"starts[{i}]", expected, expected, pose)
    return (float(pose[0]), float(pose[1]), float(pose[2]))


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
            _check_positive("RobotSpec", name, getattr(self, name))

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
        _check_positive("Lissajous", "w0", self.w0)
        _check_positive("Lissajous", "ax", self.ax)
        _check_positive("Lissajous", "ay", self.ay)
        _check_positive("Lissajous", "ratio", self.ratio)
        _check_finite("Lissajous", "phase", self.phase)
        for name in ("cx", "cy"):
            _check_finite("Lissajous", name, getattr(self, name), bounded=True)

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
    if abs(v) > MAX_MAGNITUDE:
        raise ValueError(f"Obstacle.{name} must be in {_SPAN}, got {value!r}")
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
    def from_dict(cls, table: Any, where: str = "obstacle", source: str = "scenario") -> Obstacle:
        """Build from a ``[[obstacles]]`` table (``path`` an inline Lissajous table)."""
        if not isinstance(table, Mapping):
            raise ValueError(f"{source}: {where}: expected a table, got {describe(table)}")
        table = dict(table)
        if "path" in table:
            table["path"] = _build(Lissajous, table["path"], f"{where}.path", source)
        return _build(cls, table, where, source)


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
            _check_nonneg("RewardWeights", f.name, getattr(self, f.name))


MAX_DELAY_STEPS = 1000
"""Upper bound of :attr:`Disturbances.delay_steps` (the env keeps that many past states)."""


@dataclass(frozen=True)
class Disturbances:
    """Sensor, actuator and communication imperfections of the simulated robots; all off.

    Every value is drawn from the env's own generator (deterministic per seed) and reported in
    ``infos``; each field can be overridden per episode by the reset option of the same name.
    With every field at its default the env is bit-identical to the undisturbed one.
    """

    obs_noise: float = 0.0
    """Std of Gaussian noise on the robot's own observed x and y, each [m]."""
    obs_heading_noise: float = 0.0
    """Std of Gaussian noise on the robot's own observed heading [rad]."""
    others_noise: float = 0.0
    """Std of Gaussian noise on each other robot's observed x and y, per observer [m]."""
    others_heading_noise: float = 0.0
    """Std of Gaussian noise on each other robot's observed heading, per observer [rad]."""
    actuation_noise: float = 0.0
    """Std of additive Gaussian noise on each applied wheel speed, per step [m/s]."""
    wheel_base_factor: float = 1.0
    """True wheel base / nominal ``RobotSpec.wheel_base`` (1 = exact model) [-]."""
    wheel_accel_limit: float = 0.0
    """Largest change of a wheel speed per second, |dv/dt| [m/s^2] (0 = no limit)."""
    delay_steps: int = 0
    """Age of the other robots' information when it arrives [steps]."""
    drop_prob: float = 0.0
    """Probability per step and (observer, robot) pair that the update is lost [-]."""

    def __post_init__(self) -> None:
        for name in ("obs_noise", "obs_heading_noise", "others_noise", "others_heading_noise",
                     "actuation_noise", "wheel_accel_limit"):
            _check_nonneg("Disturbances", name, getattr(self, name))
        _check_positive("Disturbances", "wheel_base_factor", self.wheel_base_factor)
        _check_int("Disturbances", "delay_steps", self.delay_steps, 0, MAX_DELAY_STEPS)
        _check_nonneg("Disturbances", "drop_prob", self.drop_prob)
        if self.drop_prob >= 1:
            raise FieldError("Disturbances", "drop_prob", "in [0, 1)", "a number in [0, 1)",
                             self.drop_prob)

    @property
    def actuation(self) -> bool:
        """True if the applied wheels or the motion differ from the nominal model."""
        return (self.actuation_noise > 0 or self.wheel_base_factor != 1
                or self.wheel_accel_limit > 0)

    @property
    def sensing(self) -> bool:
        """True if any observation is noisy, delayed or dropped."""
        return (self.obs_noise > 0 or self.obs_heading_noise > 0 or self.others_noise > 0
                or self.others_heading_noise > 0 or self.delay_steps > 0 or self.drop_prob > 0)

    @property
    def active(self) -> bool:
        """True if anything is disturbed."""
        return self.actuation or self.sensing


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
    n_robot_obs: int | None = None
    """Number of nearest other robots in each observation, padded when fewer (``None``: every
    other robot in agent order, without a present flag; see :mod:`robotenv.observations`)."""
    n_lookahead: int = 3
    """Number of future reference points in each observation."""
    lookahead_dt: float = 0.5
    """Time between the look-ahead reference points [s]."""
    disturbances: Disturbances = field(default_factory=Disturbances)
    """Observation, actuation and communication disturbances (all off by default)."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise FieldError("Scenario", "name", "a non-empty string", "a non-empty string",
                             self.name)
        for name in ("leaders", "starts", "obstacles"):
            v = getattr(self, name)
            if not is_array(v):
                raise FieldError("Scenario", name, "a sequence", "an array", v)
        # normalise sequences to tuples so the dataclass stays hashable and immutable
        object.__setattr__(self, "leaders", tuple(self.leaders))
        object.__setattr__(self, "starts", tuple(_pose3(i, s) for i, s in enumerate(self.starts)))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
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
        for i, o in enumerate(self.obstacles):
            if not isinstance(o, Obstacle):
                raise ValueError(f"Scenario.obstacles[{i}] must be an Obstacle, got {o!r}")
            for name in ("x", "y", "radius"):  # Obstacle itself accepts numeric strings
                if not is_real(getattr(o, name)):
                    raise FieldError("Scenario", f"obstacles[{i}].{name}", "a real number",
                                     "a number", getattr(o, name))
        if not isinstance(self.robot, RobotSpec):
            raise ValueError(f"Scenario.robot must be a RobotSpec, got {self.robot!r}")
        if not isinstance(self.weights, RewardWeights):
            raise ValueError(f"Scenario.weights must be a RewardWeights, got {self.weights!r}")
        if not isinstance(self.disturbances, Disturbances):
            raise ValueError(
                f"Scenario.disturbances must be a Disturbances, got {self.disturbances!r}"
            )
        _check_positive("Scenario", "dt", self.dt)
        _check_positive("Scenario", "lookahead_dt", self.lookahead_dt)
        # the size guard first: ``max_steps = 1e10`` should say why it is refused
        if is_real(self.max_steps) and math.isfinite(self.max_steps):
            est = record_bytes(self.n_robots, math.ceil(self.max_steps))
            if self.max_steps > MAX_STEPS or est > MAX_RECORD_BYTES:
                raise FieldError(
                    "Scenario", "max_steps",
                    f"small enough for the episode record to fit in memory (estimate "
                    f"{est / 2**30:.3g} GiB for {self.n_robots} robot(s); limits {MAX_STEPS} "
                    f"steps and {MAX_RECORD_BYTES / 2**30:g} GiB)",
                    f"an integer in [1, {min(MAX_STEPS, _max_steps(self.n_robots))}] (the "
                    f"episode record would take about {est / 2**30:.3g} GiB)",
                    self.max_steps,
                )
        _check_int("Scenario", "max_steps", self.max_steps, 1)
        _check_int("Scenario", "n_obstacle_obs", self.n_obstacle_obs, 0, MAX_SLOTS)
        _check_int("Scenario", "n_lookahead", self.n_lookahead, 0, MAX_SLOTS)
        if self.n_robot_obs is not None and not (
            is_int(self.n_robot_obs) and 0 <= self.n_robot_obs <= MAX_SLOTS
        ):
            rule = f"None (every other robot) or an int in [0, {MAX_SLOTS}]"
            expected = f"an integer in [0, {MAX_SLOTS}] (leave the key out for every robot)"
            raise FieldError("Scenario", "n_robot_obs", rule, expected, self.n_robot_obs)
        _check_nonneg("Scenario", "obstacle_margin", self.obstacle_margin)
        _check_finite("Scenario", "safety_distance", self.safety_distance, bounded=True)
        if self.safety_distance < 2 * self.robot.radius:
            raise ValueError(
                f"Scenario.safety_distance must be >= 2 * robot.radius = "
                f"{2 * self.robot.radius:.3f} m, got {self.safety_distance}"
            )
        self.check_poses([s[:2] for s in self.starts], what="starts")
        self._warn_overlaps()

    def _warn_overlaps(self) -> None:
        """One warning if any two obstacles overlap at t = 0 (touching ones do not)."""
        obs = self.obstacles
        if len(obs) < 2:
            return
        import numpy as np  # vectorised over blocks of rows: 2000 obstacles in milliseconds

        c = np.array([(o.x, o.y) for o in obs])
        r = np.array([o.radius for o in obs])
        first, count = None, 0
        for a in range(0, len(obs), 256):
            d = np.hypot(c[a : a + 256, None, 0] - c[None, :, 0],
                         c[a : a + 256, None, 1] - c[None, :, 1])
            hit = d < r[a : a + 256, None] + r[None, :] - 1e-9
            hit &= np.arange(len(obs))[None, :] < np.arange(a, a + len(d))[:, None]  # j < k
            kk, jj = np.nonzero(hit)
            count += len(kk)
            if first is None and len(kk):
                first = (a + int(kk[0]), int(jj[0]), float(d[kk[0], jj[0]]))
        if first is None:
            return
        k, j, dist = first
        more = f"; and {count - 1} more pair(s)" if count > 1 else ""
        warnings.warn(
            f"Scenario {self.name!r}: obstacles[{j}] and obstacles[{k}] overlap at t = 0 "
            f"(centre distance {dist:.3f} m < sum of radii "
            f"{obs[k].radius + obs[j].radius:.3f} m){more}",
            UserWarning,
            stacklevel=4,
        )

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
            if f.name not in ("leaders", "starts", "obstacles", "robot", "weights", "disturbances")
        }
        d["robot"] = dataclasses.asdict(self.robot)
        d["weights"] = dataclasses.asdict(self.weights)
        if self.n_robot_obs is None:  # TOML has no null: absent means None (files stay as before)
            del d["n_robot_obs"]
        if self.disturbances != Disturbances():  # files of undisturbed scenarios stay as before
            d["disturbances"] = dataclasses.asdict(self.disturbances)
        d["robots"] = [
            {"start": list(s), "leader": dataclasses.asdict(lead)}
            for s, lead in zip(self.starts, self.leaders, strict=True)
        ]
        d["obstacles"] = [o.to_dict() for o in self.obstacles]
        return d

    def to_toml(self, comments: bool = False) -> str:
        """Serialise to TOML text (readable back with :func:`load_scenario`).

        ``comments``: a ``#`` line above each field with its meaning and unit (from the field
        docstrings), as :meth:`save` writes; the data read back are the same either way. Without
        them the text is the canonical form that episode records and scenario hashes use.
        """
        if not comments:
            return _dump_toml(self.to_dict())
        from robotenv._fielddocs import field_docs

        top = field_docs(Scenario)
        docs = {
            "": top,
            "robot": field_docs(RobotSpec),
            "weights": field_docs(RewardWeights),
            "disturbances": field_docs(Disturbances),
            "robots": {"start": top.get("starts", ""), "leader": top.get("leaders", "")},
            "robots.leader": field_docs(Lissajous),
            "obstacles": field_docs(Obstacle),
            "obstacles.path": field_docs(Lissajous),
        }
        head = (f"# robotenv scenario {self.name!r}: one '#' line per field says what it is "
                "and its unit.\n# Read back with robotenv.load_scenario(path).\n")
        return head + _dump_toml(self.to_dict(), docs)

    def save(self, path: str | Path) -> None:
        """Write the scenario as TOML atomically."""
        from robotenv.io import atomic_write_text

        atomic_write_text(path, self.to_toml(comments=True))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "scenario") -> Scenario:
        """Build from the plain-data (TOML) layout; every error names ``source`` and the field.

        Required: ``[[robots]]`` (at least one), each with ``start = [x, y, theta]`` and a
        ``leader`` table with at least ``w0``. Everything else has the documented default of
        its dataclass field (:data:`FILE_DEFAULTS` lists them). Types are checked strictly: a
        number must be a TOML integer or float (not a bool or a string), a count an integer.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: expected a table of scenario keys, got {describe(data)}")
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)} - {"leaders", "starts"}
        known |= {"robots"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(
                f"{source}: unknown key(s) {sorted(unknown)}; allowed: {sorted(known)}"
            )
        if "robots" not in data:
            raise ValueError(
                f"{source}: robots: missing; a scenario needs at least one [[robots]] table "
                "with a start = [x, y, theta] and a leader = { w0 = ... }"
            )
        robots = data.pop("robots")
        if not isinstance(robots, list) or not robots:
            raise ValueError(
                f"{source}: robots: expected a non-empty array of tables ([[robots]]), "
                f"got {describe(robots)}"
            )
        leaders, starts = [], []
        for i, rb in enumerate(robots):
            where = f"robots[{i}]"
            if not isinstance(rb, Mapping):
                raise ValueError(f"{source}: {where}: expected a table, got {describe(rb)}")
            extra = set(rb) - {"start", "leader"}
            if extra:
                raise ValueError(
                    f"{source}: {where}: unknown key(s) {sorted(extra)}; allowed: "
                    "['leader', 'start']"
                )
            for key in ("start", "leader"):
                if key not in rb:
                    raise ValueError(f"{source}: {where}.{key} is missing")
            start = rb["start"]
            if is_array(start) and len(start) == 3:
                for j, v in enumerate(start):
                    if not (is_real(v) and math.isfinite(v)):
                        raise ValueError(
                            f"{source}: {where}.start[{j}]: expected a finite number, "
                            f"got {describe(v)}"
                        )
            try:
                starts.append(_pose3(i, start))
            except FieldError as exc:
                raise ValueError(
                    f"{source}: {where}.start: expected {exc.expected}, got {describe(exc.value)}"
                ) from None
            leaders.append(
                _build(Lissajous, rb["leader"], f"{where}.leader", source, required=("w0",))
            )
        kwargs: dict[str, Any] = {"leaders": tuple(leaders), "starts": tuple(starts)}
        if "obstacles" in data:
            obstacles = data.pop("obstacles")
            if not isinstance(obstacles, list):
                raise ValueError(
                    f"{source}: obstacles: expected an array of tables ([[obstacles]]), "
                    f"got {describe(obstacles)}"
                )
            kwargs["obstacles"] = tuple(
                Obstacle.from_dict(o, f"obstacles[{k}]", source) for k, o in enumerate(obstacles)
            )
        if "robot" in data:
            kwargs["robot"] = _build(RobotSpec, data.pop("robot"), "robot", source)
        if "weights" in data:
            kwargs["weights"] = _build(RewardWeights, data.pop("weights"), "weights", source)
        if "disturbances" in data:
            kwargs["disturbances"] = _build(
                Disturbances, data.pop("disturbances"), "disturbances", source
            )
        kwargs.update(data)
        try:
            return cls(**kwargs)
        except FieldError as exc:
            name = exc.field
            if name.startswith("starts["):  # robots[i].start in the file
                name = "robots" + name[len("starts"):] + ".start"
            raise ValueError(
                f"{source}: {name}: expected {exc.expected}, got {describe(exc.value)}"
            ) from None
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{source}: {exc}") from None


FILE_DEFAULTS: dict[str, str] = {
    "name": "the file's stem (load_scenario) or 'custom'",
    "obstacles": "none",
    "robot": "RobotSpec(): wheel_base 0.15 m, radius 0.08 m, max_wheel_speed 0.7 m/s, "
    "max_angular_rate 5 rad/s",
    "dt": "0.1 s",
    "max_steps": "3142 (one lap of the paper's figure-8 at w0 = 0.02 rad/s)",
    "safety_distance": "0.30 m",
    "obstacle_margin": "0.05 m",
    "weights": "RewardWeights(): tracking 1, effort 0.01, proximity 1, collision 10",
    "n_obstacle_obs": "2",
    "n_robot_obs": "every other robot, in agent order (no present flag)",
    "n_lookahead": "3",
    "lookahead_dt": "0.5 s",
    "disturbances": "Disturbances(): all off",
    "robots[i].leader": "phase 0 rad, ax = ay = 1 m, ratio 2, cx = cy = 0 m (w0 is required)",
}
"""What a scenario file may leave out, and the value it then gets (robots are required)."""


def _type_ok(annotation: Any, value: Any) -> str | None:
    """The expected type if ``value`` does not match a simple field annotation, else None."""
    ann = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    if ann == "float" and not is_real(value):
        return "a number"
    if ann == "int" and not is_int(value):
        return "an integer"
    if ann == "str" and not isinstance(value, str):
        return "a string"
    return None


def _build(cls: type, table: Any, where: str, source: str, required: Sequence[str] = ()) -> Any:
    """``cls(**table)`` with the keys, simple types and field checks named ``source: where.key``."""
    if not isinstance(table, Mapping):
        raise ValueError(f"{source}: {where}: expected a table, got {describe(table)}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(table) - set(fields)
    if unknown:
        raise ValueError(
            f"{source}: {where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(fields)}"
        )
    nodefault = [
        k for k, f in fields.items()
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    missing = [k for k in (*nodefault, *required) if k not in table]
    if missing:
        raise ValueError(f"{source}: {where}: missing key(s) {sorted(set(missing))}")
    for k, v in table.items():
        expected = _type_ok(fields[k].type, v)
        if expected is not None:
            try:  # the class's own wording of the field's rule, if it checks the type first
                cls(**table)
            except FieldError as exc:
                if exc.field == k:
                    expected = exc.expected
            except (ValueError, TypeError):
                pass
            raise ValueError(f"{source}: {where}.{k}: expected {expected}, got {describe(v)}")
    try:
        return cls(**table)
    except FieldError as exc:
        raise ValueError(
            f"{source}: {where}.{exc.field}: expected {exc.expected}, got {describe(exc.value)}"
        ) from None
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{source}: {where}: {exc}") from None


def _toml_string(v: str) -> str:
    out = []
    for ch in v:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if is_int(v):
        return str(int(v))
    if is_real(v):
        return repr(float(v))
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _dump_toml(d: Mapping[str, Any], docs: Mapping[str, Mapping[str, str]] | None = None) -> str:
    """Write the scenario layout: scalars, sub-tables and arrays of tables (one level).

    ``docs`` maps a table (``""`` for the top level, ``"robots.leader"`` for an inline table)
    to ``{field: text}``; each text becomes ``#`` lines above its field (in an array of tables,
    where the field first appears).
    """
    import textwrap

    lines: list[str] = []

    def note(table: str, key: str, label: str | None = None) -> None:
        text = (docs or {}).get(table, {}).get(key, "")
        if text:
            lines.extend(textwrap.wrap(f"{label or key}: {text}", width=96,
                                       initial_indent="# ", subsequent_indent="#   "))

    for k, v in d.items():
        if not isinstance(v, (Mapping, list)) or (
            isinstance(v, list) and not (v and isinstance(v[0], Mapping))
        ):
            note("", k)
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, Mapping):
            lines.append("")
            note("", k)
            lines.append(f"[{k}]")
            for kk, vv in v.items():
                note(k, kk)
                lines.append(f"{kk} = {_toml_value(vv)}")
    for k, v in d.items():
        if isinstance(v, list) and v and isinstance(v[0], Mapping):
            seen: set[str] = set()
            for n_item, item in enumerate(v):
                lines.append("")
                if n_item == 0:
                    note("", k)
                lines.append(f"[[{k}]]")
                for kk, vv in item.items():
                    first = kk not in seen
                    seen.add(kk)
                    if first:
                        note(k, kk)
                    if isinstance(vv, Mapping):
                        if first:
                            for a in vv:
                                note(f"{k}.{kk}", a, f"{kk}.{a}")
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
    """Read a scenario from a TOML file; every error is one ``ValueError`` naming the file.

    Missing, directory, unreadable, non-UTF-8 and invalid TOML files are refused, and so is
    any wrong key or value (see :meth:`Scenario.from_dict` for what is required).
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"scenario file {str(p)!r} does not exist") from None
    except IsADirectoryError:
        raise ValueError(f"scenario file {str(p)!r} is a directory, not a TOML file") from None
    except PermissionError:
        raise ValueError(f"scenario file {str(p)!r} cannot be read (permission denied)") from None
    except OSError as exc:
        raise ValueError(f"scenario file {str(p)!r} cannot be read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"scenario file {str(p)!r} is not UTF-8 text (invalid byte at offset {exc.start})"
        ) from None
    try:
        data = tomllib.loads(text)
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
