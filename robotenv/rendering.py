"""Matplotlib drawing of the scene, shared by ``render()`` and the evaluation figures.

Imported only when rendering is asked for; uses the Agg canvas for ``rgb_array`` so it works
headless.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from robotenv.leaders import LeaderParams, closed_period, reference
from robotenv.obstacles import obstacle_states
from robotenv.scenario import Scenario

__all__ = ["COLORS", "Renderer", "draw_scene", "obstacle_tracks", "scene_limits"]

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def obstacle_tracks(scenario: Scenario, n_points: int = 200) -> np.ndarray:
    """Centres ``(n_points, m, 2)`` of every obstacle over what its path shows [m].

    A bounded line over one back-and-forth, an unbounded one over the episode, a Lissajous
    obstacle over its closed curve; static obstacles stay at their centre.
    """
    obstacles = scenario.obstacles
    track = np.empty((n_points, len(obstacles), 2))
    for k, o in enumerate(obstacles):
        if o.motion == "line" and o.travel > 0:
            span = 2 * o.travel / np.hypot(o.vx, o.vy)
        elif o.motion == "line":
            span = scenario.duration
        elif o.motion == "lissajous":
            span = closed_period(o.path)
        else:
            span = 0.0
        pos, _ = obstacle_states([o], np.linspace(0.0, span, n_points))
        track[:, k] = pos[:, 0]
    return track


def draw_scene(
    ax,
    scenario: Scenario,
    leaders: LeaderParams | None = None,
    n_curve: int = 400,
    time: float = 0.0,
):
    """Draw the reference curves, obstacles (at ``time``, with their paths) and margins on ``ax``.

    A moving obstacle's path is a thin solid grey line under the obstacle, drawn the same way for
    line and Lissajous motion.
    """
    from matplotlib.patches import Circle

    lp = leaders if leaders is not None else LeaderParams(scenario.leaders)
    for i, lead in enumerate(scenario.leaders):
        t = np.linspace(0.0, closed_period(lead), n_curve)
        one = LeaderParams([lead])
        one.phase = lp.phase[i : i + 1].copy()
        ref, _, _ = reference(one, t[:, None])
        ax.plot(ref[:, 0, 0], ref[:, 0, 1], "--", lw=0.8, color=COLORS[i % len(COLORS)], alpha=0.5)
    r = scenario.robot.radius
    centres, _ = obstacle_states(scenario.obstacles, float(time))
    if not all(o.is_static for o in scenario.obstacles):
        tracks = obstacle_tracks(scenario, n_points=n_curve)
        for k, o in enumerate(scenario.obstacles):
            if not o.is_static:
                ax.plot(tracks[:, k, 0], tracks[:, k, 1], "-", lw=0.6, color="0.5")
    for o, (cx, cy) in zip(scenario.obstacles, centres, strict=True):
        ax.add_patch(Circle((cx, cy), o.radius, color="0.3"))
        ax.add_patch(
            Circle(
                (cx, cy),
                o.radius + r + scenario.obstacle_margin,
                fill=False,
                ls=":",
                color="0.3",
                lw=0.8,
            )
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def scene_limits(scenario: Scenario, pad: float = 0.4, least: float = 1.4) -> tuple:
    """Square axis limits ``((x0, x1), (y0, y1))`` holding every curve and obstacle path.

    At least ``[-least, least]`` around the origin (the paper's view), widened for larger scenes.
    """
    pts = [np.zeros((1, 2))]
    for lead in scenario.leaders:
        ref, _, _ = reference([lead], np.linspace(0.0, closed_period(lead), 400)[:, None])
        pts.append(ref[:, 0])
    if scenario.obstacles:
        tr = obstacle_tracks(scenario)
        rad = np.array([o.radius for o in scenario.obstacles])
        pts += [(tr + rad[:, None]).reshape(-1, 2), (tr - rad[:, None]).reshape(-1, 2)]
    allp = np.concatenate(pts)
    lo = np.minimum(allp.min(axis=0) - pad, -least)
    hi = np.maximum(allp.max(axis=0) + pad, least)
    half = 0.5 * float(np.max(hi - lo))
    mid = 0.5 * (lo + hi)
    return (mid[0] - half, mid[0] + half), (mid[1] - half, mid[1] + half)


class Renderer:
    """Keeps a figure and the robots' trails; :meth:`draw` returns an RGB image."""

    def __init__(self, scenario: Scenario, human: bool = False, trail: int = 300, dpi: int = 80):
        import matplotlib

        self.scenario = scenario
        self.human = human
        if human:
            import matplotlib.pyplot as plt

            plt.ion()
            self.fig = plt.figure(figsize=(6, 6), dpi=dpi)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(6, 6), dpi=dpi)
            FigureCanvasAgg(self.fig)
        del matplotlib
        self.ax = self.fig.add_subplot(1, 1, 1)
        self.trails = [deque(maxlen=trail) for _ in range(scenario.n_robots)]
        self._scene_leaders = None
        self._limits = scene_limits(scenario)

    def reset(self) -> None:
        """Forget the trails (new episode)."""
        for tr in self.trails:
            tr.clear()

    def draw(self, pose: np.ndarray, ref: np.ndarray, t: float, leaders: LeaderParams):
        """Redraw at robot poses ``(n, 3)`` and leader points ``(n, 2)``; return uint8 RGB."""
        from matplotlib.patches import Circle

        sc = self.scenario
        ax = self.ax
        ax.clear()
        draw_scene(ax, sc, leaders, n_curve=200, time=t)
        r = sc.robot.radius
        for i, (x, y, th) in enumerate(pose):
            c = COLORS[i % len(COLORS)]
            self.trails[i].append((x, y))
            tr = np.asarray(self.trails[i])
            ax.plot(tr[:, 0], tr[:, 1], "-", color=c, lw=1.2)
            ax.add_patch(Circle((x, y), r, color=c, alpha=0.8))
            ax.add_patch(
                Circle((x, y), sc.safety_distance / 2, fill=False, color=c, lw=0.6, ls="--")
            )
            ax.plot([x, x + 1.5 * r * np.cos(th)], [y, y + 1.5 * r * np.sin(th)], "k-", lw=1.5)
            ax.plot(ref[i, 0], ref[i, 1], "x", color=c, ms=8, mew=2)
        ax.set_xlim(*self._limits[0])
        ax.set_ylim(*self._limits[1])
        ax.set_title(f"{sc.name}  t = {t:6.1f} s")
        self.fig.canvas.draw()
        img = np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            import matplotlib.pyplot as plt

            plt.pause(1e-3)
        return img

    def close(self) -> None:
        """Release the figure."""
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig = None
