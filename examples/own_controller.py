"""Your own controller beside PSO-NMPC, in one table.

A pursuit law (steer towards a point ahead of the own leader, no avoidance) as a subclass of
``agents.Controller``, registered under a name and evaluated with the harness like any agent:

    python examples/own_controller.py                # paper-fast, seeds 0-1, full episodes
    python examples/own_controller.py --steps 60     # a quick look
"""

import argparse
import time

import numpy as np

import agents
from agents import Controller, StepResult
from harness import report
from harness.evaluation import evaluate


class Pursuit(Controller):
    """Drive at the leader's speed plus ``gain`` times the distance, turn towards the leader."""

    name = "pursuit"

    def __init__(self, scenario=None, gain: float = 1.5, turn_gain: float = 4.0):
        super().__init__(scenario)
        self.gain, self.turn_gain = gain, turn_gain

    def act(self, observations, infos=None):  # noqa: D102 - Controller.act
        t0 = time.perf_counter()
        self.check_inputs(observations, infos)
        spec = self.scenario.robot
        wheels = []
        for a in self.agents:
            f = self.layout.decode(observations[a])
            cos_th, sin_th = f["pose"][2:]
            want = f["leader_vel"] + self.gain * f["leader_rel"]  # desired velocity [m/s]
            v = want @ (cos_th, sin_th)  # its component along the heading
            turn = np.arctan2(want[1] * cos_th - want[0] * sin_th, want @ (cos_th, sin_th))
            omega = np.clip(self.turn_gain * turn, -spec.max_angular_rate, spec.max_angular_rate)
            vr, vl = v + omega * spec.wheel_base / 2, v - omega * spec.wheel_base / 2
            scale = max(1.0, abs(vr) / spec.max_wheel_speed, abs(vl) / spec.max_wheel_speed)
            wheels.append((vr / scale, vl / scale))  # keep the turn, slow down
        actions = np.asarray(wheels)
        self.last_result = StepResult(actions=actions, solve_time=time.perf_counter() - t0)
        return self._actions_dict(actions)


agents.register("pursuit", f"{__name__}:Pursuit")

if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper-fast")
    p.add_argument("--seeds", type=int, default=2, help="seeds 0..N-1 (default: 2)")
    p.add_argument("--steps", type=int, default=None, help="episode length (default: full)")
    p.add_argument("--out", default="results/examples/own_controller")
    args = p.parse_args()
    res = evaluate(["pursuit", "pso"], args.scenario, range(args.seeds), out=args.out,
                   steps=args.steps, figures=False, say=print)
    print(report.summary_table(res.summary))
    print(f"episodes and summary in {res.out}")
