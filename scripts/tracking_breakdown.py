"""Where a controller's tracking error comes from: lag or offset, near obstacles and robots or not.

Run: ``python scripts/tracking_breakdown.py RESULTS_DIR [--near-obstacle M] [--near-robot M]``
on a folder written by ``scripts/evaluate.py`` (its ``trajectories/*.npz``). Per agent, over
the settled samples (from 10 % of each episode on) of every robot and episode:

* the RMS of the error ``e = leader - robot`` split along the leader's direction of travel
  (*along*: > 0 when the robot trails its leader, so a positive mean is lag) and across it
  (*cross*: a lateral offset or weaving);
* the RMS of ``|e|`` near an obstacle or another robot (air gap below ``--near-obstacle``, or
  centre distance below ``--near-robot``) and away from both, with the share of samples near;
* the mean ``|omega_k - omega_(k-1)|`` of the applied angular rate (jitter).

A policy that tracks badly only near obstacles is timid or detours; one that is also off away
from them is imprecise everywhere (lag, offset or oscillation, told apart by the columns).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def breakdown(
    times: np.ndarray,
    poses: np.ndarray,
    references: np.ndarray,
    wheels: np.ndarray,
    obstacle_centres: np.ndarray,
    obstacle_radii: np.ndarray,
    *,
    robot_radius: float,
    wheel_base: float,
    near_obstacle: float = 0.25,
    near_robot: float = 0.6,
    settling_fraction: float = 0.10,
) -> dict[str, np.ndarray]:
    """Settled samples of one episode: along / cross error [m], |e| [m], near flags, jitter.

    Args:
        times: ``(T + 1,)`` sample times [s].
        poses: ``(T + 1, n, 3)`` robot poses.
        references: ``(T + 1, n, 2)`` leader positions.
        wheels: ``(T, n, 2)`` applied wheel speeds (v_r, v_l).
        obstacle_centres: ``(T + 1, m, 2)`` obstacle centres at each sample.
        obstacle_radii: ``(m,)`` obstacle radii.
        robot_radius: body radius [m].
        wheel_base: wheel base [m].
        near_obstacle: air gap below which a sample counts as near an obstacle [m].
        near_robot: centre distance below which a sample counts as near a robot [m].
        settling_fraction: the settled part starts at this fraction of the episode.
    """
    dt = float(times[1] - times[0])
    settled = times >= settling_fraction * times[-1] - 1e-9
    vel = np.gradient(references, dt, axis=0)
    u = vel / np.maximum(np.linalg.norm(vel, axis=-1, keepdims=True), 1e-12)
    e = references - poses[..., :2]
    along = (e * u).sum(-1)
    cross = e[..., 0] * u[..., 1] - e[..., 1] * u[..., 0]
    xy = poses[..., :2]
    near = np.zeros(along.shape, dtype=bool)
    if obstacle_centres.shape[1]:
        gap = (
            np.linalg.norm(xy[:, :, None, :] - obstacle_centres[:, None, :, :], axis=-1)
            - obstacle_radii[None, None, :]
            - robot_radius
        )
        near |= gap.min(axis=-1) < near_obstacle
    n = poses.shape[1]
    if n > 1:
        d = np.linalg.norm(xy[:, :, None, :] - xy[:, None, :, :], axis=-1)
        d[:, np.arange(n), np.arange(n)] = np.inf
        near |= d.min(axis=-1) < near_robot
    omega = (wheels[..., 0] - wheels[..., 1]) / wheel_base
    jitter = np.abs(np.diff(omega, axis=0))
    return {
        "along": along[settled].ravel(),
        "cross": cross[settled].ravel(),
        "error": np.linalg.norm(e, axis=-1)[settled].ravel(),
        "near": near[settled].ravel(),
        "jitter": jitter.ravel(),
    }


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def summarize(parts: list[dict[str, np.ndarray]]) -> dict[str, float]:
    """Pool the samples of several episodes into the table's figures."""
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    near = cat["near"]
    return {
        "rmse": _rms(cat["error"]),
        "along_mean": float(cat["along"].mean()),
        "along_rms": _rms(cat["along"]),
        "cross_rms": _rms(cat["cross"]),
        "near_share": float(near.mean()),
        "rmse_near": _rms(cat["error"][near]),
        "rmse_away": _rms(cat["error"][~near]),
        "jitter": float(cat["jitter"].mean()),
    }


def main(argv: list[str] | None = None) -> int:
    """Print the table; 0 on success, 2 on a bad argument."""
    p = argparse.ArgumentParser(
        prog="tracking_breakdown.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("results", help="an --out folder of scripts/evaluate.py")
    p.add_argument("--near-obstacle", type=float, default=0.25, help="air gap [m]")
    p.add_argument("--near-robot", type=float, default=0.6, help="centre distance [m]")
    args = p.parse_args(argv)
    files = sorted(Path(args.results).glob("trajectories/*.npz"))
    if not files:
        p.error(f"no trajectories/*.npz in {args.results!r}")

    from robotenv.metrics import Episode

    by_agent: dict[str, list[dict[str, np.ndarray]]] = {}
    for f in files:
        ep = Episode.from_npz(f)
        by_agent.setdefault(ep.agent, []).append(
            breakdown(
                ep.times,
                ep.poses,
                ep.references,
                ep.wheels,
                ep.obstacle_centres,
                ep.obstacles[:, 2],
                robot_radius=ep.robot_radius,
                wheel_base=ep.wheel_base,
                near_obstacle=args.near_obstacle,
                near_robot=args.near_robot,
            )
        )
    print(
        "| agent | episodes | settled RMSE [m] | along mean (lag > 0) [m] | along RMS [m] | "
        "cross RMS [m] | share near | RMSE near [m] | RMSE away [m] | mean abs d omega [rad/s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for agent, parts in by_agent.items():
        s = summarize(parts)
        print(
            f"| {agent} | {len(parts)} | {s['rmse']:.3f} | {s['along_mean']:+.3f} | "
            f"{s['along_rms']:.3f} | {s['cross_rms']:.3f} | {s['near_share']:.2f} | "
            f"{s['rmse_near']:.3f} | {s['rmse_away']:.3f} | {s['jitter']:.3f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
