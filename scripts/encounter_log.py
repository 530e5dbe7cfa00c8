"""What an NMPC controller decided while a robot was off its path: ranks, sides, neighbours.

Run: ``python scripts/encounter_log.py --agent pso --scenario suite:v1/train/23 --seed 0
--item4`` re-runs one episode (the same episode ``scripts/evaluate.py`` records for that agent,
scenario, seed and reset options) and prints, every ``--every`` steps while some robot's
tracking error exceeds ``--threshold``: the errors, the ranks of ``coordination="priority"``
(higher: right of way), the robot pairs closer than ``--near`` with their leaders' distance,
the pairs that pass each other on the left (side -1 of the right-hand rule) and the passing
sides a yielding robot took for room (``MPCWeights.side_room``). ``--item4`` sets the reset
noise and the moderate disturbance of issue #10 item 4. Use it to tell a search failure from a
coordination one (docs/robustness.md, sixth session).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ITEM4 = {"start_noise": 0.05, "heading_noise": 0.3, "phase_noise": 0.2, "obs_noise": 0.01,
         "actuation_noise": 0.02, "delay_steps": 1}
"""The reset options of issue #10 item 4 (reset noise and the moderate disturbance)."""


@dataclass(frozen=True)
class StepLog:
    """The coordination state of an NMPC controller after one step."""

    time: float
    """Time of the observation the controller acted on [s]."""
    errors: np.ndarray
    """``(n,)`` each robot's distance to its leader [m] (as observed)."""
    ranks: np.ndarray
    """``(n,)`` the priority ranks (higher has right of way)."""
    robots: np.ndarray
    """``(n, 2)`` observed robot positions [m]."""
    leaders: np.ndarray
    """``(n, 2)`` leader positions [m]."""
    sides: np.ndarray
    """``(n, n)`` passing side of the right-hand rule (+1 keep right, -1 keep left)."""
    room: np.ndarray
    """``(n, n)`` side a yielding robot took for room (``side_room``), 0 where none."""


def encounter_log(agent: str, scenario: str, seed: int,
                  reset_options: dict[str, Any] | None = None,
                  steps: int | None = None) -> tuple[list[StepLog], Any]:
    """Re-run one episode with ``agent`` and record its coordination state at every step.

    Returns the per-step records (the warm-up act excluded) and the recorded episode.

    Raises:
        ValueError: if ``agent`` is not an NMPC controller of this package (no ``problem``).
    """
    import agents
    from agents.mpc.controller import MPCController
    from harness import runner
    from robotenv.leaders import reference

    log: list[StepLog] = []
    make = agents.make

    def logging_make(name: str, sc: Any, **options: Any) -> Any:
        ctrl = make(name, sc, **options)
        if not isinstance(ctrl, MPCController):
            raise ValueError(f"agent must be an NMPC controller (pso, mopso, ws), got {name!r}")
        act = ctrl.act

        def logged_act(observations: dict, infos: dict | None = None) -> dict:
            out = act(observations, infos)
            w, prob = ctrl.world, ctrl.problem
            lp = prob._leaders
            lp.phase = np.asarray(w.phases, dtype=np.float64)
            lead = reference(lp, np.array([[w.time]]))[0][0]
            log.append(StepLog(
                time=float(w.time), errors=np.hypot(*(w.pose[:, :2] - lead).T),
                ranks=np.array(ctrl.priority, dtype=np.float64), robots=w.pose[:, :2].copy(),
                leaders=lead.copy(), sides=prob._side.copy(), room=prob._room.copy(),
            ))
            return out

        ctrl.act = logged_act
        return ctrl

    agents.make = logging_make
    try:
        ep = runner.run_episode(agent, scenario, seed, steps, reset_options=reset_options)
    finally:
        agents.make = make
    return log[1:], ep  # log[0] is the warm-up act on the initial observation


def describe(rec: StepLog, near: float = 0.5) -> str:
    """One line: errors, ranks, close pairs (robot gap / leader gap), left passes, room sides."""
    n = len(rec.errors)
    gap = np.hypot(*(rec.robots[:, None] - rec.robots[None]).transpose(2, 0, 1))
    lgap = np.hypot(*(rec.leaders[:, None] - rec.leaders[None]).transpose(2, 0, 1))
    pairs = [f"{i}-{j} {gap[i, j]:.2f}/{lgap[i, j]:.2f}" for i in range(n)
             for j in range(i + 1, n) if gap[i, j] < near]
    left = [f"{i}>{j}" for i, j in zip(*np.nonzero(rec.sides < 0), strict=True)]
    room = [f"{i}>{j}:{int(rec.room[i, j]):+d}" for i, j in
            zip(*np.nonzero(rec.room), strict=True)]
    return (f"t={rec.time:6.1f} err={np.array2string(rec.errors, precision=2)} "
            f"rank={rec.ranks.astype(int).tolist()} near={pairs} left={left} room={room}")


def main(argv: list[str] | None = None) -> int:
    """Command line: re-run one episode and print the steps where a robot is off its path."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agent", required=True, help="pso, mopso or ws (also NAME:paper)")
    ap.add_argument("--scenario", required=True, help="preset, suite name or .toml")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=None,
                    help="episode length (default: the scenario's)")
    ap.add_argument("--item4", action="store_true", help="issue #10 item 4's reset options")
    ap.add_argument("--threshold", type=float, default=0.2, help="error that prints a step [m]")
    ap.add_argument("--every", type=int, default=5, help="print every this many steps")
    ap.add_argument("--near", type=float, default=0.5, help="robot pairs closer than this [m]")
    a = ap.parse_args(argv)
    if a.every < 1 or a.threshold < 0 or a.near <= 0:
        ap.error("--every must be >= 1, --threshold >= 0 and --near > 0")
    log, _ = encounter_log(a.agent, a.scenario, a.seed, ITEM4 if a.item4 else None, a.steps)
    for k, rec in enumerate(log):
        if k % a.every == 0 and rec.errors.max() > a.threshold:
            print(describe(rec, a.near))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
