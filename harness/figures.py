"""Evaluation figures drawn from recorded :class:`~robotenv.metrics.Episode` records.

Every function returns a matplotlib ``Figure`` on the Agg canvas (no pyplot, no display), so
figures can be drawn in worker processes and redrawn later from the saved ``.npz``
trajectories. :func:`save_figure` and :func:`write_animation` write atomically.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from robotenv import metrics
from robotenv.io import atomic_write_bytes
from robotenv.metrics import Episode
from robotenv.rendering import COLORS, draw_scene, scene_limits
from robotenv.scenario import Scenario

__all__ = [
    "animate_all",
    "comparison_figure",
    "episode_figure",
    "pareto_figure",
    "redraw",
    "save_figure",
    "write_animation",
    "write_figures",
]

_PANEL = "abcdefghijklmnopqrstuvwxyz"


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return atomic_write_bytes(path, buf.getvalue())


def _agent_color(k: int) -> str:
    return COLORS[k % len(COLORS)]


def episode_figure(ep: Episode, scenario: Scenario | None = None, title: str | None = None):
    """The paper's panels for one episode: per robot, its trajectory and its wheel speeds.

    Row ``i`` holds robot ``i``: on the left its path (solid) with its reference (dashed), the
    obstacles with their margins, the other robots' paths (thin) and both robots' bodies at the
    moment of closest approach; on the right the applied wheel speeds ``v_r``, ``v_l`` over
    time with the limits ``+-max_wheel_speed`` drawn (and the requested speeds, faint, where
    they differ).
    """
    from matplotlib.patches import Circle

    sc = scenario if scenario is not None else ep.rebuild_scenario()
    n = ep.n_robots
    fig = _figure(11.0, 4.2 * n)
    axes = fig.subplots(n, 2, squeeze=False, gridspec_kw={"width_ratios": [1.0, 1.3]})
    xy = ep.poses[..., :2]
    if n > 1:
        from robotenv.geometry import pairwise_distances

        d = pairwise_distances(xy).min(axis=2)  # (T + 1, n)
        k_close = int(np.argmin(d.min(axis=1)))
    else:
        k_close = None
    t_steps = ep.times[:-1]
    limits = scene_limits(sc)
    for i in range(n):
        c = COLORS[i % len(COLORS)]
        ax = axes[i, 0]
        # obstacles where they were at the closest approach (the bodies drawn below)
        draw_scene(ax, sc, ep.leader_params, time=0.0 if k_close is None else ep.times[k_close])
        for j in range(n):
            if j != i:
                ax.plot(xy[:, j, 0], xy[:, j, 1], "-", color=COLORS[j % len(COLORS)], lw=0.8,
                        alpha=0.5, label=f"robot_{j}")
        ax.plot(ep.references[:, i, 0], ep.references[:, i, 1], "--", color="k", lw=0.9,
                label=f"reference {i}")
        ax.plot(xy[:, i, 0], xy[:, i, 1], "-", color=c, lw=1.8, label=f"robot_{i}")
        ax.plot(xy[0, i, 0], xy[0, i, 1], "o", color=c, ms=6)
        if k_close is not None:
            for j in range(n):
                ax.add_patch(Circle(tuple(xy[k_close, j]), ep.robot_radius,
                                    color=COLORS[j % len(COLORS)], alpha=0.6))
            ax.plot([], [], "o", color="0.5", alpha=0.6,
                    label=f"closest approach t={ep.times[k_close]:.1f} s")
        ax.set_xlim(*limits[0])
        ax.set_ylim(*limits[1])
        ax.legend(loc="upper right", fontsize=7)
        ax.set_title(f"({_PANEL[2 * i]}) robot_{i} trajectory", fontsize=10)
        ax = axes[i, 1]
        vmax = ep.max_wheel_speed
        if ep.n_steps:
            for w, (name, ls) in enumerate((("v_r", "-"), ("v_l", "--"))):
                differs = not np.allclose(ep.requested[:, i, w], ep.wheels[:, i, w], atol=1e-6)
                if differs:
                    ax.step(t_steps, ep.requested[:, i, w], where="post", color=c, ls=ls,
                            lw=0.6, alpha=0.35, label=f"{name} requested")
                ax.step(t_steps, ep.wheels[:, i, w], where="post", color=c if w == 0 else "0.3",
                        ls=ls, lw=1.0, label=f"{name} applied")
        for lim in (vmax, -vmax):
            ax.axhline(lim, color="tab:red", lw=0.9, ls=":")
        ax.text(0.01, 0.98, f"limits +-{vmax:g} m/s", transform=ax.transAxes, va="top",
                fontsize=7, color="tab:red")
        ax.set_ylim(-1.15 * vmax, 1.15 * vmax)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("wheel speed [m/s]")
        ax.legend(loc="lower right", fontsize=7, ncol=2)
        ax.set_title(f"({_PANEL[2 * i + 1]}) robot_{i} wheel velocities", fontsize=10)
    fig.suptitle(title or f"{ep.agent} on {ep.scenario} (seed {ep.seed})")
    return fig


def comparison_figure(episodes: Mapping[str, Episode]):
    """All agents on one figure: inter-robot distance and tracking error over time.

    Top: the smallest centre distance between any two robots, with the safety distance and the
    contact distance (two body radii); bottom: the tracking error averaged over robots (log
    scale). One episode per agent (the first seed).
    """
    fig = _figure(10.0, 7.0)
    ax_d, ax_e = fig.subplots(2, 1, sharex=True)
    any_pair = False
    ep0 = next(iter(episodes.values()), None)
    for k, (name, ep) in enumerate(episodes.items()):
        c = _agent_color(k)
        if ep.n_robots > 1:
            from robotenv.geometry import pairwise_distances

            d = pairwise_distances(ep.poses[..., :2]).min(axis=(1, 2))
            ax_d.plot(ep.times, d, color=c, lw=1.1, label=name)
            any_pair = True
        e = metrics.tracking_errors(ep).mean(axis=1)
        ax_e.plot(ep.times[1:], np.maximum(e[1:], 1e-6), color=c, lw=1.1, label=name)
    if ep0 is not None and any_pair:
        ax_d.axhline(ep0.safety_distance, color="tab:red", ls="--", lw=0.9,
                     label=f"safety distance {ep0.safety_distance:g} m")
        ax_d.axhline(2 * ep0.robot_radius, color="k", ls=":", lw=0.9,
                     label=f"contact {2 * ep0.robot_radius:g} m")
        for w in metrics.crossing_windows(ep0):
            ax_d.axvspan(w[0], w[2], color="0.9", zorder=0)
        ax_d.set_ylim(bottom=0)
    elif not any_pair:
        ax_d.text(0.5, 0.5, "single robot: no inter-robot distance", ha="center",
                  transform=ax_d.transAxes)
    ax_d.set_ylabel("min robot distance [m]")
    ax_d.legend(fontsize=8, loc="upper right")
    ax_e.set_yscale("log")
    ax_e.set_ylabel("mean tracking error [m]")
    ax_e.set_xlabel("t [s]")
    ax_e.legend(fontsize=8, loc="upper right")
    if ep0 is not None:
        fig.suptitle(f"{ep0.scenario}: all agents (seed {ep0.seed})")
    return fig


def pareto_figure(ep: Episode, max_panels: int = 6):
    """The recorded Pareto fronts (first two objectives) with the applied member marked.

    Returns ``None`` if the episode has no fronts.
    """
    if not ep.fronts:
        return None
    k = len(ep.fronts)
    pick = np.unique(np.linspace(0, k - 1, min(k, max_panels)).round().astype(int))
    cols = min(3, len(pick))
    rows = int(np.ceil(len(pick) / cols))
    fig = _figure(4.0 * cols, 3.6 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    cross = metrics.crossing_windows(ep)
    for ax, idx in zip(axes, pick, strict=False):
        F = np.asarray(ep.fronts[idx])
        step = int(ep.front_steps[idx])
        if F.ndim == 2 and F.shape[1] >= 2 and len(F):
            order = np.argsort(F[:, 0])
            ax.plot(F[order, 0], F[order, 1], "o", ms=3.5, color="tab:blue", label="repository")
            ch = int(ep.front_chosen[idx]) if len(ep.front_chosen) > idx else -1
            if 0 <= ch < len(F):
                ax.plot(F[ch, 0], F[ch, 1], "*", ms=14, color="tab:red", label="applied")
        elif F.ndim == 2 and F.shape[1] == 1:
            ax.plot(np.zeros(len(F)), F[:, 0], "o", ms=3.5)
        t = step * ep.dt
        rel = ""
        if cross:
            tc = min(cross, key=lambda w: abs(w[1] - t))[1]
            rel = f" (crossing {t - tc:+.1f} s)"
        ax.set_title(f"step {step}, t = {t:.1f} s{rel}", fontsize=9)
        ax.set_xlabel("J_1 (robot_0)")
        ax.set_ylabel("J_2 (robot_1)")
        ax.legend(fontsize=7)
    for ax in axes[len(pick):]:
        ax.set_visible(False)
    fig.suptitle(f"{ep.agent}: Pareto fronts on {ep.scenario} (seed {ep.seed})")
    return fig


def write_animation(
    ep: Episode,
    path: str | Path,
    scenario: Scenario | None = None,
    *,
    max_frames: int = 150,
    fps: int = 10,
) -> Path:
    """Animate one episode to ``path`` (``.gif`` with Pillow, ``.mp4`` with imageio-ffmpeg).

    At most ``max_frames`` frames, evenly spaced over the episode; the frames are the
    environment's own renderer (:class:`robotenv.rendering.Renderer`).
    """
    from robotenv.rendering import Renderer

    path = Path(path)
    sc = scenario if scenario is not None else ep.rebuild_scenario()
    lp = ep.leader_params
    ks = np.unique(np.linspace(0, len(ep.times) - 1, min(max_frames, len(ep.times))).astype(int))
    # 6 in x 64 dpi = 384 px, a multiple of the 16-pixel blocks video codecs want
    r = Renderer(sc, human=False, trail=len(ks) + 1, dpi=64)
    frames = [r.draw(ep.poses[k], ep.references[k], float(ep.times[k]), lp) for k in ks]
    r.close()
    if path.suffix.lower() == ".gif":
        from PIL import Image

        imgs = [Image.fromarray(f) for f in frames]
        buf = io.BytesIO()
        imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:],
                     duration=int(1000 / fps), loop=0)
        return atomic_write_bytes(path, buf.getvalue())
    try:
        import imageio.v3 as iio
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "writing a video needs imageio with ffmpeg: pip install imageio imageio-ffmpeg"
        ) from exc
    data = iio.imwrite("<bytes>", np.stack(frames), extension=path.suffix, fps=fps)
    return atomic_write_bytes(path, data)


def redraw(paths: Sequence[str | Path], out_dir: str | Path) -> list[Path]:
    """Redraw the per-episode and comparison figures from saved ``.npz`` trajectories."""
    eps = [Episode.from_npz(p) for p in paths]
    out = Path(out_dir)
    written = []
    first: dict[str, Episode] = {}
    from harness.storage import safe_name

    for ep in eps:
        first.setdefault(ep.agent, ep)
        written.append(save_figure(episode_figure(ep),
                                   out / f"{safe_name(ep.agent)}_seed{ep.seed}.png"))
    if first:
        written.append(save_figure(comparison_figure(first), out / "comparison.png"))
    return written


def write_figures(directory: str | Path, first: Mapping[str, Episode]) -> list[Path]:
    """The figures of a summary into ``directory``: per agent its episode and Pareto fronts.

    ``first`` maps each agent's label to one episode (its first seed); file names are the
    labels made safe (:func:`harness.storage.safe_name`), plus ``comparison.png``.
    """
    from harness.storage import safe_name

    d = Path(directory)
    written = []
    for name, ep in first.items():
        sc = ep.rebuild_scenario()
        stem = safe_name(name)
        written.append(save_figure(episode_figure(ep, sc, title=f"{name} on {ep.scenario} "
                                                  f"(seed {ep.seed})"), d / f"{stem}.png"))
        fig = pareto_figure(ep)
        if fig is not None:
            written.append(save_figure(fig, d / f"{stem}_pareto.png"))
    if first:
        written.append(save_figure(comparison_figure(first), d / "comparison.png"))
    return written


def animate_all(directory: str | Path, first: Mapping[str, Episode], fmt: str) -> list[Path]:
    """One animation per agent (``fmt``: ``"gif"`` or ``"mp4"``) into ``directory``."""
    from harness.storage import safe_name

    return [write_animation(ep, Path(directory) / f"{safe_name(name)}.{fmt}")
            for name, ep in first.items()]
