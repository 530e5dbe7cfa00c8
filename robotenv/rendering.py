"""Matplotlib drawing of the scene, shared by ``render()`` and the evaluation figures.

Imported only when rendering is asked for; uses the Agg canvas for ``rgb_array`` so it works
headless.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from robotenv.leaders import LeaderParams, reference
from robotenv.scenario import Scenario

__all__ = ["COLORS", "Renderer", "draw_scene"]

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def draw_scene(ax, scenario: Scenario, leaders: LeaderParams | None = None, n_curve: int = 400):
    """Draw the reference curves, obstacles and their safety margins on ``ax``."""
    from matplotlib.patches import Circle

    lp = leaders if leaders is not None else LeaderParams(scenario.leaders)
    t = np.linspace(0.0, float(np.max(2 * np.pi / lp.w0)), n_curve)
    ref, _, _ = reference(lp, t[:, None])
    for i in range(scenario.n_robots):
        ax.plot(ref[:, i, 0], ref[:, i, 1], "--", lw=0.8, color=COLORS[i % len(COLORS)], alpha=0.5)
    r = scenario.robot.radius
    for o in scenario.obstacles:
        ax.add_patch(Circle((o.x, o.y), o.radius, color="0.3"))
        ax.add_patch(
            Circle(
                (o.x, o.y),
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
        draw_scene(ax, sc, leaders, n_curve=200)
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
        ax.set_xlim(-1.4, 1.4)
        ax.set_ylim(-1.4, 1.4)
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
