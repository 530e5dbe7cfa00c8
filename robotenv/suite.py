"""A procedural scenario suite: ``train``, ``val`` and ``dev`` (for choosing defaults), ``test``.

``suite("v1", split="train")`` returns the same list of validated :class:`Scenario` on every
call: scenario ``k`` of a split is drawn from ``numpy.random.default_rng([master, k])`` with the
split's fixed master seed (:data:`MASTER_SEEDS`; the splits use different seeds, so they are
disjoint). Names are ``"suite:v1/<split>/<k>"`` and resolve through
:func:`robotenv.scenario.get_scenario`. ``train`` and ``test`` hold 32 scenarios; ``val`` holds
64, drawn the same way: it checks that a default chosen on ``train`` carries over to scenarios
it was not chosen on, before anything is reported on ``test`` (which no default may look at).
``dev`` holds 256, drawn the same way: a pool large enough to count the rarer failure kinds
of the controllers and to tell a small gain from noise when a default is chosen.

The generator (parameters in :class:`SuiteParams`), per scenario:

1. Episode length (300-600 steps of 0.1 s), number of robots (2-6), a base leader speed
   (log-uniform in 0.02-0.3 m/s; each leader 0.7-1.4 x that, clipped).
2. Robot 0's leader: a Lissajous curve with frequency ratio 1, 1.5, 2 or 3, amplitudes
   0.5-1.5 m, centre within +-0.5 m; ``w0`` set from the desired mean speed over the closed
   curve (``w0 = v / mean_s |d/ds (ax cos s, ay sin(r s + psi))|``).
3. Every further robot ``j`` meets an earlier robot ``p`` in an *encounter* built around the
   point ``X`` where ``p``'s leader is at a time ``t_x`` inside the episode:
   ``head-on`` (a new curve through ``X`` whose leader arrives there about when ``p``'s does,
   heading the opposite way; or, for ratios != 1, ``p``'s own curve run backwards, phase
   ``-phi - pi / (r - 1)``), ``crossing`` (a new curve through ``X`` at 60-120 degrees) or
   ``following`` (a new curve through ``X`` in the same direction, arriving later, or ``p``'s
   own curve with a phase lag). A new curve is a random family member whose phase is picked so
   that its heading at the arrival time matches the wanted one, then translated so that it is
   at ``X`` at that time.
4. 0-6 obstacles of radius 0.06-0.15 m on or near a random leader's path (centre within
   ``radius + robot radius + margin + 0.05`` m of a path point reached inside the episode);
   40 % move: on a line across the path (ping-pong over 0.4-1.2 m, or unbounded and timed to
   cross 2-6 s before or after the leader) or on a small Lissajous orbit (0.15-0.4 m) around
   the path point, at 0.03-0.15 m/s.
5. Starts: 0.03-0.10 m off each leader's start point in a random direction, heading along the
   path.
6. Every leader and obstacle is checked as it is added and redrawn (from the same generator)
   until it passes; the whole scenario must pass :func:`feasibility_problems`. The numbers of
   robots and obstacles are drawn first and kept, so the checks do not thin out the crowded
   scenarios; they do reject moving obstacles more often than static ones (about a quarter of
   v1's obstacles move, for ``moving_fraction = 0.4``).

``robotenv.suite`` is this module's :func:`suite` function (it shadows the module as an
attribute of the package): import the rest with ``from robotenv.suite import SuiteParams``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from robotenv.leaders import LeaderParams, closed_period, reference
from robotenv.obstacles import obstacle_states
from robotenv.scenario import Lissajous, Obstacle, Scenario

__all__ = [
    "ENCOUNTERS",
    "MASTER_SEEDS",
    "SPLITS",
    "SPLIT_SIZES",
    "SuiteParams",
    "feasibility_problems",
    "generate_scenario",
    "parse_suite_name",
    "suite",
    "suite_names",
]

SPLITS = ("train", "val", "dev", "test")
"""The splits of every suite version."""

MASTER_SEEDS: dict[tuple[str, str], int] = {
    ("v1", "train"): 20261216_1,
    ("v1", "test"): 20261216_2,
    ("v1", "val"): 20261216_3,
    ("v1", "dev"): 20261217_4,
}
"""Fixed master seed of each (version, split)."""

SPLIT_SIZES: dict[tuple[str, str], int] = {("v1", "val"): 64, ("v1", "dev"): 256}
"""Scenarios of a (version, split) that does not hold :attr:`SuiteParams.n_scenarios`."""

ENCOUNTERS = ("head-on", "crossing", "following")
"""Kinds of robot-robot encounter the generator builds."""

PREFIX = "suite:"


def _check_range(name: str, lo: float, hi: float, low_bound: float = 0.0) -> None:
    if not (math.isfinite(lo) and math.isfinite(hi)) or not low_bound <= lo <= hi:
        raise ValueError(
            f"SuiteParams.{name} must be a range ({low_bound} <= lo <= hi), got ({lo}, {hi})"
        )


@dataclass(frozen=True)
class SuiteParams:
    """Parameters of the scenario generator (one set per suite version)."""

    n_scenarios: int = 32
    """Scenarios per split (unless :data:`SPLIT_SIZES` names another size)."""
    robots: tuple[int, int] = (2, 6)
    """Smallest and largest number of robots."""
    ratios: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0)
    """Frequency ratios of the Lissajous families."""
    amplitude: tuple[float, float] = (0.5, 1.5)
    """Range of the curves' amplitudes ax, ay [m]."""
    centre: float = 0.5
    """Half-width of the square holding robot 0's curve centre [m]."""
    arena: float = 2.5
    """Every leader curve stays inside [-arena, arena]^2 [m]."""
    speed: tuple[float, float] = (0.02, 0.3)
    """Range of the leaders' mean speeds [m/s] (base speed drawn log-uniform)."""
    speed_spread: tuple[float, float] = (0.7, 1.4)
    """Factor between each leader's mean speed and the scenario's base speed."""
    obstacles: tuple[int, int] = (0, 6)
    """Smallest and largest number of obstacles."""
    moving_fraction: float = 0.4
    """Probability that an obstacle moves."""
    obstacle_radius: tuple[float, float] = (0.06, 0.15)
    """Range of obstacle radii [m]."""
    obstacle_speed: tuple[float, float] = (0.03, 0.15)
    """Range of moving obstacles' (mean) speeds [m/s]."""
    line_travel: tuple[float, float] = (0.4, 1.2)
    """Range of the ping-pong stroke of line obstacles [m]."""
    unbounded_fraction: float = 0.3
    """Probability that a line obstacle moves unbounded (timed to cross the path once)."""
    orbit_amplitude: tuple[float, float] = (0.15, 0.4)
    """Range of the amplitudes of Lissajous obstacles' orbits [m]."""
    start_offset: tuple[float, float] = (0.03, 0.10)
    """Range of the distance from a robot's start to its leader's start [m]."""
    steps: tuple[int, int] = (300, 600)
    """Range of the episode length [steps]."""
    dt: float = 0.1
    """Sampling time [s]."""
    leader_conflict: float = 3.0
    """Longest time two leaders may be closer than the safety distance [s]."""
    moving_dwell: float = 3.0
    """Longest time a moving obstacle may block a leader's reference point [s] (blocked: within
    obstacle radius + robot radius + obstacle margin)."""
    static_dwell: float = 20.0
    """Longest time a leader's reference may stay inside one static obstacle's blocked disk [s]
    (the robot detours meanwhile)."""
    passage_margin: float = 0.05
    """Extra width beyond ``2 (robot radius + obstacle margin)`` that must stay free between two
    obstacles (always for static pairs; a moving one may close it for ``moving_dwell``) [m]."""
    wheel_fraction: float = 0.85
    """A leader's ``v + b |omega| / 2`` must stay below this fraction of the wheel-speed limit,
    so a robot on its path has wheel speed left to correct."""
    max_attempts: int = 400
    """Draws per scenario before giving up."""
    encounter_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Relative frequency of head-on, crossing and following encounters."""
    same_curve_fraction: float = 0.35
    """Probability that a head-on or following encounter uses the partner's own curve."""
    template: Scenario = field(default_factory=lambda: Scenario(max_steps=300))
    """Robot, safety distances, weights and observation settings every scenario copies."""

    def __post_init__(self) -> None:
        for name in ("n_scenarios", "max_attempts"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"SuiteParams.{name} must be an int >= 1, got {v!r}")
        lo, hi = self.robots
        if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
            raise ValueError(f"SuiteParams.robots must be ints 1 <= lo <= hi, got {self.robots}")
        lo, hi = self.obstacles
        if not (isinstance(lo, int) and isinstance(hi, int) and 0 <= lo <= hi):
            raise ValueError(
                f"SuiteParams.obstacles must be ints 0 <= lo <= hi, got {self.obstacles}"
            )
        lo, hi = self.steps
        if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
            raise ValueError(f"SuiteParams.steps must be ints 1 <= lo <= hi, got {self.steps}")
        for name in ("amplitude", "obstacle_radius", "line_travel", "orbit_amplitude"):
            lo, hi = getattr(self, name)
            _check_range(name, lo, hi, low_bound=1e-6)
        for name in ("speed", "speed_spread", "obstacle_speed"):
            lo, hi = getattr(self, name)
            _check_range(name, lo, hi, low_bound=1e-6)
        _check_range("start_offset", *self.start_offset)
        if not self.ratios or any(not (r > 0 and math.isfinite(r)) for r in self.ratios):
            raise ValueError(f"SuiteParams.ratios must be positive numbers, got {self.ratios}")
        for name in ("moving_fraction", "unbounded_fraction", "same_curve_fraction"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"SuiteParams.{name} must be in [0, 1], got {v!r}")
        for name in ("centre", "arena", "dt", "leader_conflict", "moving_dwell", "static_dwell"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SuiteParams.{name} must be > 0, got {v!r}")
        if not 0 < self.wheel_fraction <= 1:
            raise ValueError(
                f"SuiteParams.wheel_fraction must be in (0, 1], got {self.wheel_fraction!r}"
            )
        if len(self.encounter_weights) != 3 or min(self.encounter_weights) < 0:
            raise ValueError(
                "SuiteParams.encounter_weights must be 3 weights >= 0, got "
                f"{self.encounter_weights}"
            )
        if not isinstance(self.template, Scenario):
            raise ValueError(f"SuiteParams.template must be a Scenario, got {self.template!r}")

    @property
    def passage(self) -> float:
        """Free width two obstacles must leave between them [m]."""
        t = self.template
        return 2 * (t.robot.radius + t.obstacle_margin) + self.passage_margin


VERSIONS: dict[str, SuiteParams] = {"v1": SuiteParams()}
"""Generator parameters of each suite version (never changed once published)."""


# --- names --------------------------------------------------------------------------------
def suite_names(version: str = "v1", split: str = "test") -> list[str]:
    """The scenario names of a split, ``"suite:<version>/<split>/<k>"``."""
    return [f"{PREFIX}{version}/{split}/{k}" for k in range(_size(version, split))]


def parse_suite_name(name: str) -> tuple[str, str, int]:
    """``"suite:v1/test/7"`` -> ``("v1", "test", 7)``; ``ValueError`` naming the problem."""
    if not name.startswith(PREFIX):
        raise ValueError(f"suite scenario names start with {PREFIX!r}, got {name!r}")
    parts = name[len(PREFIX) :].split("/")
    if len(parts) != 3 or not parts[2].isdigit():
        raise ValueError(
            f"suite scenario name must look like 'suite:v1/test/7' (version/split/index), "
            f"got {name!r}"
        )
    version, split, k = parts[0], parts[1], int(parts[2])
    n = _size(version, split)
    if k >= n:
        raise ValueError(
            f"suite {version}/{split} has scenarios 0..{n - 1}, got {k} in "
            f"{name!r}"
        )
    return version, split, k


def _params(version: str, split: str) -> SuiteParams:
    if version not in VERSIONS:
        raise ValueError(f"unknown suite version {version!r}; known: {sorted(VERSIONS)}")
    if split not in SPLITS:
        raise ValueError(f"suite split must be one of {SPLITS}, got {split!r}")
    return VERSIONS[version]


def _size(version: str, split: str) -> int:
    """Number of scenarios of a split."""
    return SPLIT_SIZES.get((version, split), _params(version, split).n_scenarios)


# --- the suite ----------------------------------------------------------------------------
def suite(version: str = "v1", split: str = "test") -> list[Scenario]:
    """The scenarios of a suite split, deterministic (see the module docstring)."""
    return list(_suite(version, split))


def _suite(version: str, split: str) -> tuple[Scenario, ...]:
    return tuple(_scenario(version, split, k) for k in range(_size(version, split)))


@functools.lru_cache(maxsize=1024)
def _scenario(version: str, split: str, k: int) -> Scenario:
    """Scenario ``k`` of a split: its own generator, so it can be made alone."""
    params = _params(version, split)
    rng = np.random.default_rng([MASTER_SEEDS[(version, split)], k])
    return generate_scenario(rng, params, name=f"{PREFIX}{version}/{split}/{k}")


def get_suite_scenario(name: str) -> Scenario:
    """The scenario called ``name`` (``"suite:v1/test/7"``), generated alone (cached)."""
    version, split, k = parse_suite_name(name)
    return _scenario(version, split, k)


# --- generation ---------------------------------------------------------------------------
def _unit_speed(ax: float, ay: float, ratio: float, phase: np.ndarray) -> np.ndarray:
    """Mean of ``|d/ds (ax cos s, ay sin(r s + psi))|`` over the closed curve, per phase."""
    q = closed_period(Lissajous(w0=1.0, ratio=ratio)) / (2 * math.pi)
    s = np.linspace(0.0, 2 * math.pi * q, 256, endpoint=False)  # periodic: converges fast
    psi = (1.0 - ratio) * np.atleast_1d(phase)[:, None]
    sp = np.hypot(ax * np.sin(s), ratio * ay * np.cos(ratio * s + psi))
    return sp.mean(axis=1)


def _family(rng: np.random.Generator, p: SuiteParams) -> tuple[float, float, float]:
    ratio = float(p.ratios[rng.integers(len(p.ratios))])
    ax, ay = (float(v) for v in rng.uniform(*p.amplitude, 2))
    return ratio, ax, ay


def _leader_speed(rng: np.random.Generator, base: float, p: SuiteParams) -> float:
    return float(np.clip(base * rng.uniform(*p.speed_spread), *p.speed))


def _curve_through(
    rng: np.random.Generator,
    p: SuiteParams,
    speed: float,
    point: np.ndarray,
    t_arrive: float,
    heading: float,
) -> Lissajous:
    """A random family member at ``point`` at ``t_arrive`` with velocity heading ``heading``."""
    ratio, ax, ay = _family(rng, p)
    phases = np.linspace(0.0, 2 * math.pi, 144, endpoint=False)
    w0 = speed / _unit_speed(ax, ay, ratio, phases)
    a1 = w0 * t_arrive + phases
    a2 = ratio * w0 * t_arrive + phases
    h = np.arctan2(ratio * ay * np.cos(a2), -ax * np.sin(a1))
    miss = np.abs(np.angle(np.exp(1j * (h - heading))))
    best = np.argsort(miss)[:3]
    k = int(best[rng.integers(len(best))])
    cx = float(point[0] - ax * math.cos(a1[k]))
    cy = float(point[1] - ay * math.sin(a2[k]))
    return Lissajous(
        w0=float(w0[k]), phase=float(phases[k]), ax=ax, ay=ay, ratio=ratio, cx=cx, cy=cy
    )


def _first_leader(rng: np.random.Generator, p: SuiteParams, speed: float) -> Lissajous:
    ratio, ax, ay = _family(rng, p)
    phase = float(rng.uniform(0.0, 2 * math.pi))
    w0 = float(speed / _unit_speed(ax, ay, ratio, np.array([phase]))[0])
    cx, cy = (float(v) for v in rng.uniform(-p.centre, p.centre, 2))
    return Lissajous(w0=w0, phase=phase, ax=ax, ay=ay, ratio=ratio, cx=cx, cy=cy)


def _encounter(
    rng: np.random.Generator,
    p: SuiteParams,
    partner: Lissajous,
    kind: str,
    speed: float,
    duration: float,
) -> Lissajous:
    """A leader that meets ``partner``'s in an encounter of ``kind`` (see the module doc)."""
    two_pi = 2 * math.pi
    if kind in ("head-on", "following") and rng.uniform() < p.same_curve_fraction:
        r = partner.ratio
        if kind == "head-on" and r != 1.0:
            phase = (-partner.phase - math.pi / (r - 1.0)) % two_pi
            return Lissajous(**{**partner.__dict__, "phase": phase})
        if kind == "following":
            lag = rng.uniform(0.4, 1.2) if r == 1.0 else rng.uniform(0.3, 0.8)
            return Lissajous(**{**partner.__dict__, "phase": (partner.phase - lag) % two_pi})
    t_x = float(rng.uniform(0.2, 0.7) * duration)
    pos, vel, head = reference([partner], np.array([[t_x]]))
    point, heading = pos[0, 0], float(head[0, 0])
    v_partner = float(np.hypot(*vel[0, 0]))
    if kind == "head-on":
        target, t_arrive = heading + math.pi, t_x + rng.uniform(-3.0, 3.0)
    elif kind == "crossing":
        turn = rng.uniform(math.pi / 3, 2 * math.pi / 3) * rng.choice([-1.0, 1.0])
        target, t_arrive = heading + turn, t_x + rng.uniform(-4.0, 4.0)
    else:
        gap = p.template.safety_distance + rng.uniform(0.1, 0.4)
        target, t_arrive = heading, t_x + gap / max(v_partner, 1e-3)
    return _curve_through(rng, p, speed, point, t_arrive, target)


def _obstacle(
    rng: np.random.Generator,
    p: SuiteParams,
    leaders: list[Lissajous],
    duration: float,
) -> Obstacle:
    sc = p.template
    lead = leaders[int(rng.integers(len(leaders)))]
    t_o = float(rng.uniform(0.15, 0.85) * duration)
    pos, vel, _ = reference([lead], np.array([[t_o]]))
    point = pos[0, 0]
    tangent = vel[0, 0] / max(float(np.hypot(*vel[0, 0])), 1e-12)
    normal = np.array([-tangent[1], tangent[0]])
    radius = float(rng.uniform(*p.obstacle_radius))
    if rng.uniform() >= p.moving_fraction:
        reach = radius + sc.robot.radius + sc.obstacle_margin + 0.05
        c = point + normal * rng.uniform(-reach, reach)
        return Obstacle(float(c[0]), float(c[1]), radius)
    speed = float(rng.uniform(*p.obstacle_speed))
    if rng.uniform() < 0.5:  # line across the path
        tilt = rng.uniform(-0.5, 0.5)
        d = np.array(
            [
                math.cos(tilt) * normal[0] - math.sin(tilt) * normal[1],
                math.sin(tilt) * normal[0] + math.cos(tilt) * normal[1],
            ]
        ) * rng.choice([-1.0, 1.0])
        if rng.uniform() < p.unbounded_fraction:
            t_cross = t_o + rng.choice([-1.0, 1.0]) * rng.uniform(2.0, 6.0)
            start = point - d * speed * t_cross
            return Obstacle(
                float(start[0]),
                float(start[1]),
                radius,
                motion="line",
                vx=float(speed * d[0]),
                vy=float(speed * d[1]),
            )
        travel = float(rng.uniform(*p.line_travel))
        start = point - d * (travel * rng.uniform(0.3, 0.7))
        return Obstacle(
            float(start[0]),
            float(start[1]),
            radius,
            motion="line",
            vx=float(speed * d[0]),
            vy=float(speed * d[1]),
            travel=travel,
        )
    ratio = float(rng.choice([1.0, 2.0]))
    ax, ay = (float(v) for v in rng.uniform(*p.orbit_amplitude, 2))
    phase = float(rng.uniform(0.0, 2 * math.pi))
    w0 = float(speed / _unit_speed(ax, ay, ratio, np.array([phase]))[0])
    cx, cy = point + rng.uniform(-0.5, 0.5, 2) * [ax, ay]
    path = Lissajous(w0=w0, phase=phase, ax=ax, ay=ay, ratio=ratio, cx=float(cx), cy=float(cy))
    return Obstacle.on_path(path, radius)


def _starts(rng: np.random.Generator, p: SuiteParams, leaders: list[Lissajous]) -> list:
    pos0, _, head0 = reference(leaders, 0.0)
    ang = rng.uniform(0.0, 2 * math.pi, len(leaders))
    off = rng.uniform(*p.start_offset, len(leaders))
    return [
        (
            float(pos0[i, 0] + off[i] * math.cos(ang[i])),
            float(pos0[i, 1] + off[i] * math.sin(ang[i])),
            float(head0[i]),
        )
        for i in range(len(leaders))
    ]


_TRIES = 40  # draws of one leader / one obstacle before the whole scenario is drawn again


def _draw(rng: np.random.Generator, p: SuiteParams, name: str, n: int, m: int, steps: int):
    """One attempt: leaders one by one, starts, obstacles one by one, each checked as added."""
    t = p.dt * np.arange(steps + 1)
    duration = steps * p.dt
    tpl = p.template
    base = float(math.exp(rng.uniform(math.log(p.speed[0]), math.log(p.speed[1]))))
    weights = np.asarray(p.encounter_weights, float)
    leaders: list[Lissajous] = []
    for j in range(n):
        for _ in range(_TRIES):
            speed = _leader_speed(rng, base, p)
            if j == 0:
                cand = _first_leader(rng, p, speed)
            else:
                partner = leaders[int(rng.integers(len(leaders)))]
                kind = ENCOUNTERS[int(rng.choice(3, p=weights / weights.sum()))]
                cand = _encounter(rng, p, partner, kind, speed, duration)
            if not _leader_problems(p, tpl, [*leaders, cand], t):
                leaders.append(cand)
                break
        else:
            return None
    for _ in range(_TRIES):
        starts = _starts(rng, p, leaders)
        if not _start_problems(tpl, starts):
            break
    else:
        return None
    obstacles: list[Obstacle] = []
    for _ in range(m):
        for _ in range(_TRIES):
            cand = _obstacle(rng, p, leaders, duration)
            if not _obstacle_problems(p, tpl, leaders, starts, [*obstacles, cand], t):
                obstacles.append(cand)
                break
        else:
            return None
    return tpl.replace(
        name=name,
        leaders=tuple(leaders),
        starts=tuple(starts),
        obstacles=tuple(obstacles),
        dt=p.dt,
        max_steps=steps,
    )


def generate_scenario(
    rng: np.random.Generator, params: SuiteParams | None = None, *, name: str = "suite"
) -> Scenario:
    """Draw a scenario from ``rng`` that passes :func:`feasibility_problems`.

    The episode length and the numbers of robots and obstacles are drawn first and kept; the
    geometry is drawn again (from the same generator) until it is feasible, so the checks do
    not bias the suite towards few robots or obstacles.
    """
    p = params or SuiteParams()
    steps = int(rng.integers(p.steps[0], p.steps[1] + 1))
    n = int(rng.integers(p.robots[0], p.robots[1] + 1))
    m = int(rng.integers(p.obstacles[0], p.obstacles[1] + 1))
    for _ in range(p.max_attempts):
        sc = _draw(rng, p, name, n, m, steps)
        if sc is not None and not feasibility_problems(sc, p):
            return sc
    raise RuntimeError(
        f"no feasible scenario for {name!r} ({n} robots, {m} obstacles) in {p.max_attempts} draws"
    )


# --- feasibility --------------------------------------------------------------------------
def _longest_run(mask: np.ndarray) -> np.ndarray:
    """Longest run of True along axis 0 (per column), ``(T, ...)`` -> ``(...)`` samples."""
    if not len(mask):
        return np.zeros(mask.shape[1:], dtype=np.int64)
    idx = np.arange(len(mask)).reshape((-1,) + (1,) * (mask.ndim - 1))
    last_false = np.maximum.accumulate(np.where(mask, -1, idx), axis=0)
    return np.max(idx - last_false, axis=0)


@functools.lru_cache(maxsize=4096)
def _extent(lead: Lissajous) -> float:
    """Largest ``|x|`` or ``|y|`` on the closed curve [m]."""
    tc = np.linspace(0.0, closed_period(lead), 2000)
    pts, _, _ = reference([lead], tc[:, None])
    return float(np.max(np.abs(pts)))


def _leader_problems(
    p: SuiteParams, tpl: Scenario, leaders: list[Lissajous], t: np.ndarray
) -> list[str]:
    """Arena, wheel-speed need and leader-leader conflicts (see :func:`feasibility_problems`)."""
    rb = tpl.robot
    problems: list[str] = []
    for i, lead in enumerate(leaders):
        if _extent(lead) > p.arena:
            problems.append(f"leader {i} leaves the arena (|x|, |y| <= {p.arena} m)")
    lp = LeaderParams(leaders)
    ref, vel, _ = reference(lp, t[:, None])  # (T, n, 2)
    a1 = lp.w0 * t[:, None] + lp.phase
    a2 = lp.ratio * lp.w0 * t[:, None] + lp.phase
    acc = np.stack(
        [-lp.ax * lp.w0**2 * np.cos(a1), -lp.ay * (lp.ratio * lp.w0) ** 2 * np.sin(a2)], axis=-1
    )
    speed = np.hypot(vel[..., 0], vel[..., 1])
    omega = (vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0]) / np.maximum(speed, 1e-9) ** 2
    need = speed + 0.5 * rb.wheel_base * np.abs(omega)
    limit = p.wheel_fraction * rb.max_wheel_speed
    for i in np.flatnonzero(need.max(axis=0) > limit):
        problems.append(
            f"leader {i} needs wheel speed {need[:, i].max():.3f} m/s > {limit:.3f} m/s"
        )
    n = len(leaders)
    if n > 1:
        d = np.sqrt(np.sum((ref[:, :, None] - ref[:, None]) ** 2, axis=-1))  # (T, n, n)
        runs = _longest_run(d < tpl.safety_distance) * tpl.dt
        for i in range(n):
            for j in range(i):
                if runs[i, j] > p.leader_conflict:
                    problems.append(
                        f"leaders {j} and {i} are closer than the safety distance for "
                        f"{runs[i, j]:.1f} s (> {p.leader_conflict} s)"
                    )
    return problems


def _start_problems(tpl: Scenario, starts: list) -> list[str]:
    xy = np.array(starts, float)[:, :2]
    problems = []
    for i in range(len(xy)):
        for j in range(i):
            d = float(np.hypot(*(xy[i] - xy[j])))
            if d < tpl.safety_distance:
                problems.append(f"starts {j} and {i} are {d:.3f} m apart (< safety distance)")
    return problems


def _obstacle_problems(
    p: SuiteParams,
    tpl: Scenario,
    leaders: list[Lissajous],
    starts: list,
    obstacles: list[Obstacle],
    t: np.ndarray,
) -> list[str]:
    """Obstacles against starts, leader references and each other."""
    m = len(obstacles)
    if not m:
        return []
    rb = tpl.robot
    problems: list[str] = []
    ref, _, _ = reference(leaders, t[:, None])
    xy = np.array(starts, float)[:, :2]
    centres, _ = obstacle_states(obstacles, t)  # (T, m, 2)
    radii = np.array([o.radius for o in obstacles])
    static = np.array([o.is_static for o in obstacles])
    blocked = radii + rb.radius + tpl.obstacle_margin
    gap0 = np.sqrt(np.sum((xy[:, None] - centres[0]) ** 2, axis=-1)) - radii - rb.radius
    for i, k in zip(*np.nonzero(gap0 < tpl.obstacle_margin), strict=True):
        problems.append(f"start {i} is within the obstacle margin of obstacle {k}")
    dist = np.sqrt(np.sum((ref[:, :, None] - centres[:, None]) ** 2, axis=-1))  # (T, n, m)
    for i, k in zip(*np.nonzero(dist[0] < blocked), strict=True):
        problems.append(f"leader {i} starts inside obstacle {k}'s blocked disk")
    runs = _longest_run(dist < blocked) * tpl.dt  # (n, m)
    for i in range(len(leaders)):
        for k in range(m):
            cap = p.static_dwell if static[k] else p.moving_dwell
            if runs[i, k] > cap:
                problems.append(
                    f"obstacle {k} ({obstacles[k].motion}) blocks leader {i}'s reference "
                    f"for {runs[i, k]:.1f} s (> {cap} s)"
                )
    if m > 1:
        cc = np.sqrt(np.sum((centres[:, :, None] - centres[:, None]) ** 2, axis=-1))
        narrow = cc - radii[:, None] - radii[None, :] < p.passage  # (T, m, m)
        runs = _longest_run(narrow) * tpl.dt
        for k in range(m):
            for j in range(k):
                both_static = static[k] and static[j]
                if (both_static and narrow[0, k, j]) or (
                    not both_static and runs[k, j] > p.moving_dwell
                ):
                    problems.append(
                        f"obstacles {j} and {k} leave less than {p.passage:.3f} m between them"
                    )
    return problems


def feasibility_problems(scenario: Scenario, params: SuiteParams | None = None) -> list[str]:
    """What makes ``scenario`` unfair to a controller (empty list: feasible).

    Sampled every ``dt`` over the episode: every leader curve inside the arena; each leader's
    ``v + b |omega| / 2`` below ``wheel_fraction`` of the wheel limit; starts at least the
    safety distance apart and the obstacle margin away from obstacles; every leader's start
    point clear of every obstacle's blocked disk (radius + robot radius + margin); two leaders
    closer than the safety distance for at most ``leader_conflict`` s in a row; a moving
    obstacle blocking a leader's reference for at most ``moving_dwell`` s in a row, a static
    one for at most ``static_dwell`` s; two obstacles leaving less than ``passage`` between
    them never (both static) or for at most ``moving_dwell`` s in a row.
    """
    p = params or SuiteParams()
    sc = scenario
    t = sc.dt * np.arange(sc.max_steps + 1)
    leaders = list(sc.leaders)
    return (
        _leader_problems(p, sc, leaders, t)
        + _start_problems(sc, list(sc.starts))
        + _obstacle_problems(p, sc, leaders, list(sc.starts), list(sc.obstacles), t)
    )
