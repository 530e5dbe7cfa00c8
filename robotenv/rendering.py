"""Matplotlib drawing of the scene, shared by ``render()`` and the evaluation figures.

Imported only when rendering is asked for; uses the Agg canvas for ``rgb_array`` so it works
headless. Every obstacle is drawn one way (a dark disc with its dotted safety margin); a moving
one adds its path as a thin line of the same colour.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections import deque

import numpy as np

from robotenv.geometry import obstacle_clearance, pairwise_distances
from robotenv.leaders import LeaderParams, closed_period, reference
from robotenv.obstacles import obstacle_states
from robotenv.scenario import Scenario

__all__ = [
    "COLORS",
    "CONTACT_STYLE",
    "OBSTACLE_COLOR",
    "Renderer",
    "contact_mask",
    "draw_scene",
    "headless_reason",
    "obstacle_tracks",
    "scene_legend_handles",
    "scene_limits",
]

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
          "tab:olive", "tab:cyan")
"""Robot colours by index (red is kept for contacts and limits)."""

OBSTACLE_COLOR = "0.3"
"""The one colour of every obstacle, its margin and its path."""

CONTACT_STYLE = dict(marker="x", color="red", ms=7, mew=1.8, ls="none")
"""Marker of a contact sample, in every figure and animation."""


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


def contact_mask(
    xy: np.ndarray, obstacle_centres: np.ndarray, radii: np.ndarray, robot_radius: float
) -> np.ndarray:
    """Which robot touches a robot or an obstacle: ``(..., n)`` bool.

    ``xy`` ``(..., n, 2)`` robot centres; ``obstacle_centres`` ``(..., m, 2)`` at the same
    samples. The environment's definitions: centres closer than two body radii, or a negative
    air gap to an obstacle.
    """
    xy = np.asarray(xy, dtype=float)
    hit = np.zeros(xy.shape[:-1], dtype=bool)
    if xy.shape[-2] > 1:
        hit |= (pairwise_distances(xy) < 2 * robot_radius).any(axis=-1)
    if len(radii):
        hit |= (obstacle_clearance(xy, obstacle_centres, np.asarray(radii), robot_radius)
                < 0).any(axis=-1)
    return hit


def _reference_curves(scenario: Scenario, leaders: LeaderParams | None, n_curve: int):
    lp = leaders if leaders is not None else LeaderParams(scenario.leaders)
    curves = []
    for i, lead in enumerate(scenario.leaders):
        t = np.linspace(0.0, closed_period(lead), n_curve)
        one = LeaderParams([lead])
        one.phase = lp.phase[i : i + 1].copy()
        ref, _, _ = reference(one, t[:, None])
        curves.append(ref[:, 0])
    return curves


def draw_scene(
    ax,
    scenario: Scenario,
    leaders: LeaderParams | None = None,
    n_curve: int = 400,
    time: float = 0.0,
    *,
    references: bool = True,
    obstacles: bool = True,
):
    """Draw the reference curves, the obstacles (at ``time``, with their paths) and margins.

    Returns the obstacle patches (disc, margin) in the scenario's order, so that a caller
    can move them (:class:`Renderer`).
    """
    from matplotlib.patches import Circle

    if references:
        for i, ref in enumerate(_reference_curves(scenario, leaders, n_curve)):
            ax.plot(ref[:, 0], ref[:, 1], "--", lw=0.8, color=COLORS[i % len(COLORS)], alpha=0.5)
    patches = []
    if obstacles and scenario.obstacles:
        r = scenario.robot.radius
        centres, _ = obstacle_states(scenario.obstacles, float(time))
        if not all(o.is_static for o in scenario.obstacles):
            tracks = obstacle_tracks(scenario, n_points=n_curve)
            for k, o in enumerate(scenario.obstacles):
                if not o.is_static:
                    ax.plot(tracks[:, k, 0], tracks[:, k, 1], "-", lw=0.8, color=OBSTACLE_COLOR,
                            alpha=0.6, zorder=1)
        for o, (cx, cy) in zip(scenario.obstacles, centres, strict=True):
            disc = Circle((cx, cy), o.radius, color=OBSTACLE_COLOR, zorder=2)
            ring = Circle((cx, cy), o.radius + r + scenario.obstacle_margin, fill=False, ls=":",
                          color=OBSTACLE_COLOR, lw=0.8, zorder=2)
            ax.add_patch(disc)
            ax.add_patch(ring)
            patches.append((disc, ring))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return patches


def scene_legend_handles(scenario: Scenario) -> list[tuple]:
    """Legend proxies ``(handle, label)`` for what :func:`draw_scene` draws of ``scenario``."""
    from matplotlib.lines import Line2D

    out = []
    if scenario.obstacles:
        out.append((Line2D([], [], marker="o", ls="none", color=OBSTACLE_COLOR, ms=8),
                    "obstacle"))
        out.append((Line2D([], [], marker="o", ls="none", mfc="none", mec=OBSTACLE_COLOR, ms=11,
                           mew=0.8), "obstacle margin (+ body radius)"))
        if not all(o.is_static for o in scenario.obstacles):
            out.append((Line2D([], [], color=OBSTACLE_COLOR, lw=0.8, alpha=0.6),
                        "moving obstacle's path"))
    return out


def scene_limits(
    scenario: Scenario,
    pad: float = 0.25,
    least: float = 0.5,
    points: np.ndarray | None = None,
) -> tuple:
    """Square axis limits ``((x0, x1), (y0, y1))`` around everything the scene shows.

    The reference curves, the obstacles (discs and margins, along their paths) and ``points``
    ``(..., 2)`` (trajectories), plus ``pad`` metres; at least ``least`` metres half-width.
    """
    pts = []
    for lead in scenario.leaders:
        ref, _, _ = reference([lead], np.linspace(0.0, closed_period(lead), 400)[:, None])
        pts.append(ref[:, 0])
    if scenario.obstacles:
        tr = obstacle_tracks(scenario)
        rad = np.array([o.radius for o in scenario.obstacles])
        rad = rad + scenario.robot.radius + scenario.obstacle_margin
        pts += [(tr + rad[:, None]).reshape(-1, 2), (tr - rad[:, None]).reshape(-1, 2)]
    if points is not None:
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        pts.append(p[np.isfinite(p).all(axis=1)])
    allp = np.concatenate(pts) if pts else np.zeros((1, 2))
    lo = allp.min(axis=0) - pad
    hi = allp.max(axis=0) + pad
    half = max(0.5 * float(np.max(hi - lo)), least)
    mid = 0.5 * (lo + hi)
    return (mid[0] - half, mid[0] + half), (mid[1] - half, mid[1] + half)


def headless_reason(canvas=None) -> str | None:
    """Why a window cannot open here (no display, a non-interactive backend), else None.

    ``canvas``: the canvas of a pyplot figure, whose class tells whether the backend in use
    is interactive (Agg, the fallback without a display, is not).
    """
    import matplotlib

    if canvas is not None and getattr(canvas, "required_interactive_framework", None) is None:
        return f"matplotlib's backend is {matplotlib.get_backend()!r}, which has no window"
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no DISPLAY or WAYLAND_DISPLAY is set"
    return None


class Renderer:
    """One figure kept for a whole episode; :meth:`draw` moves its artists, returns RGB.

    The static scene (reference curves, obstacle paths, legend) is drawn once and kept as a
    bitmap; each frame only the moving artists (robots, trails, leader points, obstacles,
    contact marks, title) are drawn over it, which is what makes animations cheap to write.
    The robots' body edges turn red and a red x is left wherever a robot touches a robot or
    an obstacle. ``points`` ``(..., 2)``: positions the view must hold besides the scene (a
    recorded episode's paths).
    """

    def __init__(
        self,
        scenario: Scenario,
        human: bool = False,
        trail: int = 300,
        dpi: int = 80,
        *,
        title: str | None = None,
        size: float = 6.4,
        points: np.ndarray | None = None,
    ):
        self.scenario = scenario
        self.human = human
        self.title = title if title is not None else scenario.name
        if human:
            import matplotlib.pyplot as plt

            plt.ion()
            self.fig = plt.figure(figsize=(size, size), dpi=dpi)
            reason = headless_reason(self.fig.canvas)
            if reason is not None:
                warnings.warn(
                    f'render_mode="human" cannot open a window here ({reason}); nothing will '
                    'be shown. Use render_mode="rgb_array" and save the frames instead.',
                    RuntimeWarning,
                    stacklevel=4,
                )
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size, size), dpi=dpi)
            FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_subplot(1, 1, 1)
        self.trails = [deque(maxlen=trail) for _ in range(scenario.n_robots)]
        self._contacts: list[tuple[float, float]] = []
        self._limits = scene_limits(scenario, points=points)
        self._phases: np.ndarray | None = None
        self._background = None

    def reset(self) -> None:
        """Forget the trails and contact marks (new episode)."""
        for tr in self.trails:
            tr.clear()
        self._contacts.clear()

    # --- the static part -------------------------------------------------------------------
    def _build(self, leaders: LeaderParams) -> None:
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle

        sc, ax = self.scenario, self.ax
        ax.clear()
        self._obstacles = draw_scene(ax, sc, leaders, n_curve=300, time=0.0)
        r = sc.robot.radius
        self._trail_lines, self._bodies, self._safety, self._heads, self._refs = [], [], [], [], []
        for i in range(sc.n_robots):
            c = COLORS[i % len(COLORS)]
            (ln,) = ax.plot([], [], "-", color=c, lw=1.3)
            body = Circle((0.0, 0.0), r, fc=c, ec=c, lw=1.5, alpha=0.85)
            ring = Circle((0.0, 0.0), sc.safety_distance / 2, fill=False, color=c, lw=0.6,
                          ls="--")
            ax.add_patch(body)
            ax.add_patch(ring)
            (hd,) = ax.plot([], [], "k-", lw=1.5)
            (rf,) = ax.plot([], [], "+", color=c, ms=10, mew=2)  # "x" is a contact
            self._trail_lines.append(ln)
            self._bodies.append(body)
            self._safety.append(ring)
            self._heads.append(hd)
            self._refs.append(rf)
        (self._contact_marks,) = ax.plot([], [], zorder=5, **CONTACT_STYLE)
        ax.set_xlim(*self._limits[0])
        ax.set_ylim(*self._limits[1])
        handles = [(Line2D([], [], color=COLORS[i % len(COLORS)], lw=1.5, marker="o", ms=6),
                    f"robot_{i}") for i in range(sc.n_robots)]
        handles += [(Line2D([], [], color="0.4", marker="+", ls="--", lw=0.8, ms=9, mew=2),
                     "leader (+) and its curve"),
                    (Line2D([], [], color="0.4", marker="o", ls="none", mfc="none", ms=11,
                            mew=0.6), "safety distance / 2")]
        handles += scene_legend_handles(sc)
        handles.append((Line2D([], [], **CONTACT_STYLE), "contact"))
        h, lab = zip(*handles, strict=True)
        ax.legend(h, lab, loc="upper left", bbox_to_anchor=(-0.05, -0.08), ncol=3, fontsize=7,
                  frameon=False)
        self._title = ax.set_title(self.title, fontsize=10)
        self.fig.subplots_adjust(left=0.1, right=0.97, top=0.94, bottom=0.17)
        moving = [*self._trail_lines, *self._bodies, *self._safety, *self._heads, *self._refs,
                  self._contact_marks, self._title]
        for disc, ring in self._obstacles:
            moving += [disc, ring]
        for a in moving:
            a.set_animated(True)
        self._moving = moving
        self.fig.canvas.draw()
        self._background = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        self._phases = np.array(leaders.phase, dtype=float).copy()

    # --- one frame -------------------------------------------------------------------------
    def draw(
        self,
        pose: np.ndarray,
        ref: np.ndarray,
        t: float,
        leaders: LeaderParams,
        *,
        trail: np.ndarray | None = None,
        contacts: np.ndarray | None = None,
    ) -> np.ndarray:
        """Draw robot poses ``(n, 3)`` and leader points ``(n, 2)`` at time ``t``; uint8 RGB.

        ``trail`` ``(k, n, 2)``: the paths so far (else the renderer's own trail of the poses
        it was given); ``contacts`` ``(p, 2)``: contact points to mark so far (else those it
        saw itself).
        """
        sc = self.scenario
        phases = np.asarray(leaders.phase, dtype=float)
        if self._background is None or self._phases is None or not np.array_equal(
            phases, self._phases
        ):
            self._build(leaders)
        pose = np.asarray(pose, dtype=float)
        r = sc.robot.radius
        centres, _ = obstacle_states(sc.obstacles, float(t))
        radii = np.array([o.radius for o in sc.obstacles])
        touching = contact_mask(pose[:, :2], centres, radii, r)
        for i, (x, y, th) in enumerate(pose):
            self.trails[i].append((x, y))
            tr = trail[:, i] if trail is not None else np.asarray(self.trails[i])
            self._trail_lines[i].set_data(tr[:, 0], tr[:, 1])
            self._bodies[i].center = (x, y)
            self._bodies[i].set_edgecolor("red" if touching[i] else COLORS[i % len(COLORS)])
            self._safety[i].center = (x, y)
            self._heads[i].set_data([x, x + 1.5 * r * np.cos(th)], [y, y + 1.5 * r * np.sin(th)])
            self._refs[i].set_data([ref[i, 0]], [ref[i, 1]])
            if touching[i] and contacts is None:
                self._contacts.append((x, y))
        for (disc, ring), c in zip(self._obstacles, centres, strict=True):
            disc.center = ring.center = (c[0], c[1])
        pts = np.asarray(contacts if contacts is not None else self._contacts).reshape(-1, 2)
        self._contact_marks.set_data(pts[:, 0], pts[:, 1])
        flag = "   CONTACT" if touching.any() else ""
        self._title.set_text(f"{self.title}   t = {t:6.1f} s{flag}")
        self._title.set_color("red" if touching.any() else "black")
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for a in self._moving:
            self.fig.draw_artist(a)
        if self.human:
            import matplotlib.pyplot as plt

            canvas.blit(self.fig.bbox)
            canvas.flush_events()
            plt.pause(1e-3)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        """Release the figure."""
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig = None
