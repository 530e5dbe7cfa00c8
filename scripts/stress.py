"""Stress driver: every agent on scenarios, disturbances and vector envs outside the suite v1.

The suite covers 2-6 robots, leader speeds 0.02-0.3 m/s and 0-6 obstacles; this draws cases
outside those ranges (1 and 8-12 robots, leaders at 0.005 m/s and at or above the wheels'
limit, amplitudes of 0.05 m and 5 m, dt 0.01, 0.5 and 3 s, episodes of 1 and 5 steps, 15
obstacles, radii of 0.01 m and 1 m, obstacles crossing at 1 m/s, a wall, robots far from the
default geometry, every disturbance at its extreme, scenarios that must be refused at load) and runs
each agent for a bounded number of steps through the public route,
``robotenv.parallel_env(scenario=...)`` and ``agents.make(name, scenario)``. The vector env
runs with 1 and 4096 worlds under random actions.

Checked per (case, agent), as facts (nothing here is a pass/fail verdict on the controllers):
no exception (else its type, message and where it was raised), finite actions within the
wheel limit, finite observations, rewards and infos; reported: controller time per step (median
and max, ms: the machine's load shows in them), contact events and the longest standstill
(:mod:`robotenv.metrics`). A case the scenario checks refuse ends as ``refused`` with the
message; that is the wanted outcome for robots on top of each other or inside an obstacle.

Every random choice comes from ``numpy.random.default_rng([seed, case index])``::

    python scripts/stress.py                        # every case, every agent, 20 steps
    python scripts/stress.py --cases robots-12 dt-0.5 --agents pso tracker --steps 50
    python scripts/stress.py --list                 # the cases and what they try
    python scripts/stress.py --json out.json        # the records as JSON as well

Exit code 0 when no record has an exception or a non-finite / out-of-limit value (refusals
and contacts are facts, not failures), 1 otherwise, 2 on bad usage.
"""

from __future__ import annotations

import json
import math
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a clone, no install

import numpy as np  # noqa: E402

AGENTS = ("pso", "mopso", "ws", "tracker", "ipopt", "ipopt-central")
"""Agents run by default (``ppo`` with an untrained model can be added with ``--agents ppo``)."""


@dataclass(frozen=True)
class Case:
    """One stressed situation: how to build its scenario, and the env options."""

    name: str
    """Short name (``--cases`` selects by it)."""
    what: str
    """What it tries, in a few words."""
    build: Callable[[np.random.Generator], Any]
    """Scenario from the case's generator (may raise ValueError: the case is refused)."""
    reset_options: dict[str, Any] = field(default_factory=dict)
    """Options of ``env.reset``."""
    max_cycles: int | None = None
    """``max_cycles`` of the env (None: ``--steps``)."""
    vector: int = 0
    """0: agents in the parallel env; > 0: the vector env with this many worlds."""


@dataclass
class Record:
    """What happened to one (case, agent)."""

    case: str
    agent: str
    status: str = "ok"
    """``ok``, ``refused`` (the scenario or the agent refused it with a ValueError at build),
    ``error`` (an exception while running) or ``bad`` (ran, with non-finite or out-of-limit
    values)."""
    message: str = ""
    steps: int = 0
    n_robots: int = 0
    bad_actions: int = 0
    """Steps with a non-finite action or one beyond the wheel limit."""
    nonfinite: list[str] = field(default_factory=list)
    """Which of obs / reward / info held a non-finite value (first steps)."""
    act_ms_median: float = float("nan")
    act_ms_max: float = float("nan")
    env_ms_median: float = float("nan")
    contacts: int = 0
    longest_standstill_s: float = 0.0


# --- scenarios ------------------------------------------------------------------------------
def _ring(n: int, radius: float, w0: float, *, ratio: float = 1.0, centre=(0.0, 0.0),
          offset: float = 0.0, rng: np.random.Generator | None = None):
    """``n`` leaders spread in phase on one curve of amplitude ``radius``; starts on them."""
    from robotenv.scenario import Lissajous

    phase0 = 0.0 if rng is None else float(rng.uniform(0, 2 * math.pi))
    leaders, starts = [], []
    for i in range(n):
        ph = phase0 + 2 * math.pi * i / n
        lead = Lissajous(w0=w0, phase=ph, ax=radius, ay=radius, ratio=ratio, cx=centre[0],
                         cy=centre[1])
        x = centre[0] + radius * math.cos(ph)
        y = centre[1] + radius * math.sin(ph)
        dx, dy = -radius * math.sin(ph), ratio * radius * math.cos(ph)  # d/dt over w0
        starts.append((x + offset, y, math.atan2(dy, dx)))
        leaders.append(lead)
    return leaders, starts


def _scenario(name: str, n: int = 3, radius: float = 1.0, speed: float = 0.1, *, ratio=1.0,
              rng=None, **kw):
    """A ring of ``n`` robots whose leaders move at ``speed`` [m/s] (for ratio 1)."""
    from robotenv.scenario import Scenario

    leaders, starts = _ring(n, radius, speed / radius, ratio=ratio, rng=rng)
    return Scenario(name=name, leaders=tuple(leaders), starts=tuple(starts), **kw)


def _obstacles_near(rng, sc, m: int, radius: float, clear: float = 0.25):
    """``m`` static obstacles near the leaders' paths, clear of every start."""
    from robotenv.leaders import LeaderParams, reference
    from robotenv.scenario import Obstacle

    lp = LeaderParams(sc.leaders)
    t = np.linspace(0.0, 2 * math.pi / min(lead.w0 for lead in sc.leaders), 400)
    path = reference(lp, t[:, None])[0].reshape(-1, 2)
    starts = np.array([s[:2] for s in sc.starts])
    out = []
    for _ in range(100 * m):
        if len(out) == m:
            break
        c = path[rng.integers(len(path))] + rng.normal(0.0, radius + 0.1, 2)
        if np.min(np.hypot(*(starts - c).T)) < radius + sc.robot.radius + clear:
            continue
        if any(math.hypot(c[0] - o.x, c[1] - o.y) < radius + o.radius for o in out):
            continue
        out.append(Obstacle(float(c[0]), float(c[1]), radius))
    return tuple(out)


def cases() -> list[Case]:
    """The stress cases, in report order."""
    import robotenv
    from robotenv.scenario import Disturbances, Obstacle, RobotSpec

    def dist(**kw):
        return lambda rng: _scenario("dist", 3, rng=rng).replace(disturbances=Disturbances(**kw))

    def with_obstacles(m, r, n=3, radius=1.0):
        def build(rng):
            sc = _scenario(f"obstacles-{m}", n, radius, rng=rng)
            return sc.replace(obstacles=_obstacles_near(rng, sc, m, r))
        return build

    def fast_obstacles(rng):
        sc = _scenario("fast-obstacles", 3, 1.0, rng=rng)
        obs = tuple(
            Obstacle(-3.0, y, 0.1, motion="line", vx=1.0, vy=0.0) for y in (-0.5, 0.0, 0.5)
        ) + (Obstacle(0.0, -3.0, 0.15, motion="line", vx=0.0, vy=1.0, travel=6.0),)
        return sc.replace(obstacles=obs)

    def wall(rng):
        sc = _scenario("wall", 2, 1.0, rng=rng)
        # touching obstacles from the centre out across the path at angle a
        a = float(rng.uniform(0, 2 * math.pi))
        starts = np.array([s[:2] for s in sc.starts])
        obs = []
        for k in range(9):
            c = np.array([math.cos(a), math.sin(a)]) * (0.6 + 0.1 * k)
            if np.min(np.hypot(*(starts - c).T)) > 0.05 + sc.robot.radius + 0.05:
                obs.append(Obstacle(float(c[0]), float(c[1]), 0.05))
        return sc.replace(obstacles=tuple(obs))

    def big_robot(rng):
        sc = _scenario("big-robot", 3, 2.0, rng=rng)
        return sc.replace(robot=RobotSpec(wheel_base=0.5, radius=0.3, max_wheel_speed=1.5,
                                          max_angular_rate=3.0), safety_distance=0.9)

    def tiny_robot(rng):
        sc = _scenario("tiny-robot", 3, 0.3, speed=0.05, rng=rng)
        return sc.replace(robot=RobotSpec(wheel_base=0.03, radius=0.02, max_wheel_speed=0.2,
                                          max_angular_rate=10.0), safety_distance=0.06)

    def on_top(rng):
        sc = _scenario("on-top", 2, 1.0, rng=rng)
        return sc.replace(starts=(sc.starts[0], sc.starts[0]))

    def in_obstacle(rng):
        sc = _scenario("in-obstacle", 2, 1.0, rng=rng)
        x, y, _ = sc.starts[0]
        return sc.replace(obstacles=(Obstacle(x + 0.05, y, 0.2),))

    def crossing(n):
        def build(rng):
            from robotenv.scenario import Scenario
            leaders, starts = _ring(n, 1.5, 0.1 / 1.5, ratio=2.0, rng=rng)
            return Scenario(name=f"crossing-{n}", leaders=tuple(leaders), starts=tuple(starts))
        return build

    extreme = dict(obs_noise=1.0, obs_heading_noise=1.0, others_noise=1.0,
                   others_heading_noise=1.0, actuation_noise=0.5, wheel_base_factor=2.0,
                   wheel_accel_limit=0.01, delay_steps=1000, drop_prob=0.999)
    return [
        Case("robots-1", "one robot, no other robot to avoid",
             lambda rng: _scenario("robots-1", 1, rng=rng)),
        Case("robots-8", "8 robots on one circle", lambda rng: _scenario("robots-8", 8, 1.2,
                                                                          rng=rng)),
        Case("robots-12", "12 robots on one circle",
             lambda rng: _scenario("robots-12", 12, 1.6, rng=rng)),
        Case("crossing-12", "12 robots on one figure-8 (many crossings)", crossing(12)),
        Case("leader-0.005", "leaders at 0.005 m/s",
             lambda rng: _scenario("leader-0.005", 3, 1.0, 0.005, rng=rng)),
        Case("leader-0.7", "leaders at the wheel limit, 0.7 m/s",
             lambda rng: _scenario("leader-0.7", 3, 1.0, 0.7, rng=rng)),
        Case("leader-1.0", "leaders above the wheel limit, 1 m/s",
             lambda rng: _scenario("leader-1.0", 3, 1.0, 1.0, rng=rng)),
        Case("amplitude-0.05", "two leaders on 5 cm circles, 3 m apart",
             lambda rng: _two_small(rng)),
        Case("amplitude-5", "three leaders on a 5 m circle",
             lambda rng: _scenario("amplitude-5", 3, 5.0, 0.2, rng=rng)),
        Case("dt-0.01", "dt 0.01 s", lambda rng: _scenario("dt-0.01", 3, rng=rng, dt=0.01)),
        Case("dt-0.5", "dt 0.5 s", lambda rng: _scenario("dt-0.5", 3, rng=rng, dt=0.5)),
        Case("dt-3", "dt 3 s, longer than the rank averaging time (it hung pso before)",
             lambda rng: _scenario("dt-3", 4, rng=rng, speed=0.05, dt=3.0),
             reset_options={"start_noise": 0.1}),
        Case("cycles-1", "an episode of one step", lambda rng: _scenario("cycles-1", 3, rng=rng),
             max_cycles=1),
        Case("cycles-5", "an episode of five steps",
             lambda rng: _scenario("cycles-5", 3, rng=rng), max_cycles=5),
        Case("obstacles-15", "15 obstacles of r 0.1 m near the paths", with_obstacles(15, 0.1)),
        Case("radius-0.01", "6 obstacles of r 0.01 m", with_obstacles(6, 0.01)),
        Case("radius-1", "one obstacle of r 1 m inside a 2 m ring",
             lambda rng: _scenario("radius-1", 3, 2.0, rng=rng).replace(
                 obstacles=(Obstacle(0.0, 0.0, 1.0),))),
        Case("fast-obstacles", "obstacles crossing the paths at 1 m/s", fast_obstacles),
        Case("wall", "touching obstacles forming a wall across the path", wall),
        Case("big-robot", "wheel base 0.5 m, radius 0.3 m", big_robot),
        Case("tiny-robot", "wheel base 3 cm, radius 2 cm", tiny_robot),
        Case("on-top", "two robots starting on top of each other (must be refused)", on_top),
        Case("in-obstacle", "a robot starting inside an obstacle (must be refused)",
             in_obstacle),
        Case("drop-1", "drop_prob 1 (must be refused: in [0, 1))", dist(drop_prob=1.0)),
        Case("drop-0.999", "drop_prob 0.999", dist(drop_prob=0.999)),
        Case("delay-1000", "delay_steps 1000, longer than the episode", dist(delay_steps=1000)),
        Case("obs-noise-1", "obs_noise and others_noise 1 m",
             dist(obs_noise=1.0, others_noise=1.0)),
        Case("wheel-base-0.5", "true wheel base 0.5 x nominal", dist(wheel_base_factor=0.5)),
        Case("wheel-base-2", "true wheel base 2 x nominal", dist(wheel_base_factor=2.0)),
        Case("accel-tiny", "wheel_accel_limit 0.001 m/s^2", dist(wheel_accel_limit=0.001)),
        Case("all-extreme", "every disturbance at its extreme together", dist(**extreme),
             reset_options={"start_noise": 0.3, "heading_noise": 3.0, "phase_noise": 3.0}),
        Case("vector-1", "vector env, 1 world, random actions",
             lambda rng: robotenv.get_scenario("paper-fast"), vector=1),
        Case("vector-4096", "vector env, 4096 worlds, random actions",
             lambda rng: robotenv.get_scenario("paper-fast"), vector=4096),
        Case("vector-4096-dist", "vector env, 4096 worlds, extreme disturbances",
             dist(**extreme), vector=4096),
    ]


def _two_small(rng):
    from robotenv.scenario import Lissajous, Scenario

    leaders, starts = [], []
    for cx in (0.0, 3.0):
        ph = float(rng.uniform(0, 2 * math.pi))
        leaders.append(Lissajous(w0=1.0, phase=ph, ax=0.05, ay=0.05, ratio=1.0, cx=cx))
        starts.append((cx + 0.05 * math.cos(ph), 0.05 * math.sin(ph), ph + math.pi / 2))
    return Scenario(name="amplitude-0.05", leaders=tuple(leaders), starts=tuple(starts))


# --- running --------------------------------------------------------------------------------
def _where(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    if not tb:
        return ""
    f = tb[-1]
    return f" (at {Path(f.filename).name}:{f.lineno} in {f.name})"


def _finite_infos(infos: dict) -> bool:
    """True if every float in the infos is finite (clearance / distance may be +inf: none)."""
    def ok(v: Any) -> bool:
        if isinstance(v, dict):
            return all(ok(x) for x in v.values())
        a = np.asarray(v)
        if a.dtype.kind != "f":
            return True
        return not np.any(np.isnan(a)) and not np.any(np.isneginf(a))
    return all(ok(v) for v in infos.values())


def run_agent(case: Case, agent: str, seed: int, steps: int) -> Record:
    """Run ``agent`` on ``case`` for at most ``steps`` steps (see the module docstring)."""
    import agents
    import robotenv
    from robotenv.metrics import Episode, collisions, longest_standstill

    rec = Record(case.name, agent)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # overlapping obstacles of the wall warn
            sc = case.build(np.random.default_rng([seed, _index(case.name)]))
        env = robotenv.parallel_env(scenario=sc, collision_mode="continue",
                                    max_cycles=case.max_cycles or steps)
        sc = env.scenario
        ctrl = agents.make(agent, sc)
    except ValueError as exc:
        rec.status, rec.message = "refused", f"{exc}"
        return rec
    except Exception as exc:  # noqa: BLE001 - the point is to catch anything
        rec.status, rec.message = "error", f"{type(exc).__name__}: {exc}{_where(exc)}"
        return rec
    rec.n_robots = sc.n_robots
    names = env.possible_agents
    vmax = sc.robot.max_wheel_speed
    act_t, env_t = [], []
    poses, wheels = [], []
    try:
        obs, infos = env.reset(seed=seed, options=case.reset_options)
        ctrl.reset(seed)
        poses.append([infos[a]["pose"] for a in names])
        while env.agents:
            t0 = time.perf_counter()
            actions = ctrl.act(obs, infos)
            act_t.append(time.perf_counter() - t0)
            a = np.array([np.asarray(actions[x], dtype=np.float64) for x in names])
            if a.shape != (sc.n_robots, 2) or not np.all(np.isfinite(a)) or np.any(
                np.abs(a) > vmax * (1 + 1e-6)
            ):
                rec.bad_actions += 1
                a = np.clip(np.nan_to_num(a.reshape(sc.n_robots, 2)), -vmax, vmax)
                actions = dict(zip(names, a.astype(np.float32), strict=True))
            t0 = time.perf_counter()
            obs, rew, _, _, infos = env.step(actions)
            env_t.append(time.perf_counter() - t0)
            rec.steps += 1
            for what, ok in (("obs", all(np.all(np.isfinite(o)) for o in obs.values())),
                             ("reward", all(math.isfinite(r) for r in rew.values())),
                             ("info", _finite_infos(infos))):
                if not ok and len(rec.nonfinite) < 5:
                    rec.nonfinite.append(f"{what}@{rec.steps}")
            poses.append([infos[x]["pose"] for x in names])
            wheels.append([infos[x]["wheels"] for x in names])
    except Exception as exc:  # noqa: BLE001
        rec.status, rec.message = "error", f"{type(exc).__name__}: {exc}{_where(exc)}"
    if act_t:
        rec.act_ms_median = round(1e3 * float(np.median(act_t)), 3)
        rec.act_ms_max = round(1e3 * float(np.max(act_t)), 3)
        rec.env_ms_median = round(1e3 * float(np.median(env_t)), 3)
    if wheels and rec.status == "ok":
        ep = Episode.from_trajectory(sc, np.array(poses), np.array(wheels), agent=agent,
                                     seed=seed)
        rec.contacts = int(collisions(ep)["total"])
        rec.longest_standstill_s = float(np.max(longest_standstill(ep)))
    if rec.status == "ok" and (rec.bad_actions or rec.nonfinite):
        rec.status = "bad"
    return rec


def run_vector(case: Case, seed: int, steps: int) -> Record:
    """The vector env of ``case`` under uniform random actions for ``steps`` steps."""
    import robotenv

    rec = Record(case.name, f"vector x{case.vector}")
    rng = np.random.default_rng([seed, _index(case.name)])
    try:
        sc = case.build(rng)
        venv = robotenv.vector_env(case.vector, scenario=sc, collision_mode="continue",
                                   max_cycles=max(steps // 2, 1))  # autoresets included
        obs, _ = venv.reset(seed=seed, options=case.reset_options)
    except ValueError as exc:
        rec.status, rec.message = "refused", f"{exc}"
        return rec
    except Exception as exc:  # noqa: BLE001
        rec.status, rec.message = "error", f"{type(exc).__name__}: {exc}{_where(exc)}"
        return rec
    rec.n_robots = sc.n_robots
    env_t = []
    vmax = sc.robot.max_wheel_speed
    try:
        for _ in range(steps):
            a = rng.uniform(-vmax, vmax, venv.action_space.shape).astype(np.float32)
            t0 = time.perf_counter()
            obs, rew, term, trunc, infos = venv.step(a)
            env_t.append(time.perf_counter() - t0)
            rec.steps += 1
            for what, ok in (("obs", np.all(np.isfinite(obs))), ("reward",
                                                                   np.all(np.isfinite(rew)))):
                if not ok and len(rec.nonfinite) < 5:
                    rec.nonfinite.append(f"{what}@{rec.steps}")
            rec.contacts += int(np.sum(infos["robot_collision"]) + np.sum(
                infos["obstacle_collision"]))
    except Exception as exc:  # noqa: BLE001
        rec.status, rec.message = "error", f"{type(exc).__name__}: {exc}{_where(exc)}"
    if env_t:
        rec.env_ms_median = round(1e3 * float(np.median(env_t)), 3)
    if rec.status == "ok" and rec.nonfinite:
        rec.status = "bad"
    return rec


def write_tomls(folder: str | Path, case_names: Sequence[str] | None, seed: int) -> int:
    """Save the scenario of every selected case that builds as ``folder/<case>.toml``."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    for case in cases():
        if case_names and case.name not in case_names:
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sc = case.build(np.random.default_rng([seed, _index(case.name)]))
                if case.max_cycles is not None:
                    sc = sc.replace(max_steps=case.max_cycles)
        except ValueError as exc:
            print(f"{case.name}: refused: {exc}")
            continue
        sc.replace(name=case.name).save(out / f"{case.name}.toml")
        print(f"{case.name}: {out / (case.name + '.toml')}")
    return 0


def _index(name: str) -> int:
    return [c.name for c in cases()].index(name)


def run(case_names: Sequence[str] | None, agent_names: Sequence[str], seed: int, steps: int,
        say: Callable[[str], None] = lambda s: None) -> list[Record]:
    """Run the selected cases (all when None) with the agents; one record per pair."""
    records = []
    for case in cases():
        if case_names and case.name not in case_names:
            continue
        if case.vector:
            todo = [lambda c=case: run_vector(c, seed, steps)]
        else:
            todo = [lambda c=case, a=a: run_agent(c, a, seed, steps) for a in agent_names]
        for job in todo:
            rec = job()
            say(_row(rec))
            records.append(rec)
    return records


HEADER = ("| case | agent | status | steps | act ms median / max | env ms | contacts | "
          "longest standstill [s] | note |\n|---|---|---|---|---|---|---|---|---|")


def _row(r: Record) -> str:
    def ms(x):
        return "-" if not math.isfinite(x) else f"{x:.2f}"
    note = r.message or ", ".join(
        ([f"{r.bad_actions} bad actions"] if r.bad_actions else []) + r.nonfinite
    )
    note = " ".join(note.split()).replace("|", "/")
    if len(note) > 160:
        note = note[:157] + "..."
    return (f"| {r.case} | {r.agent} | {r.status} | {r.steps} | {ms(r.act_ms_median)} / "
            f"{ms(r.act_ms_max)} | {ms(r.env_ms_median)} | {r.contacts} | "
            f"{r.longest_standstill_s:.1f} | {note} |")


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    from harness.args import ArgumentParser

    names = [c.name for c in cases()]
    p = ArgumentParser(prog="scripts/stress.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", nargs="+", default=list(AGENTS), metavar="NAME")
    p.add_argument("--cases", nargs="+", default=None, metavar="CASE",
                   help="cases to run (default all; --list shows them)")
    p.add_argument("--steps", type=int, default=20, help="steps per episode (at most)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cases, envs and agents")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the records here")
    p.add_argument("--toml", default=None, metavar="DIR",
                   help="write each case's scenario to DIR/<case>.toml and exit (run one with "
                   "scripts/evaluate.py --scenario DIR/<case>.toml)")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    args = p.parse_args(argv)
    if args.list:
        for c in cases():
            print(f"{c.name:18s} {c.what}")
        return 0
    if args.toml:
        return write_tomls(args.toml, args.cases, args.seed)
    bad = [c for c in args.cases or [] if c not in names]
    if bad:
        p.error(f"unknown case(s) {bad}; choose from {', '.join(names)}")
    if args.steps < 1:
        p.error(f"--steps must be >= 1, got {args.steps}")
    if args.seed < 0:
        p.error(f"--seed must be >= 0, got {args.seed}")
    import agents

    for a in args.agents:
        try:
            agents.resolve(a)
        except ValueError as exc:
            p.error(str(exc))
    print(HEADER, flush=True)
    records = run(args.cases, args.agents, args.seed, args.steps,
                  say=lambda s: print(s, flush=True))
    if args.json:
        from robotenv.io import atomic_write_text

        atomic_write_text(args.json, json.dumps([asdict(r) for r in records], indent=1,
                                                default=str) + "\n")
    return 1 if any(r.status in ("error", "bad") for r in records) else 0


if __name__ == "__main__":
    sys.exit(main())
