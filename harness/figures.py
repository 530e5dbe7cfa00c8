"""Evaluation figures drawn from recorded :class:`~robotenv.metrics.Episode` records.

Every function returns a matplotlib ``Figure`` on the Agg canvas (no pyplot, no display), so
figures can be drawn in worker processes and redrawn later from the saved ``.npz``
trajectories. :func:`save_figure` and :func:`write_animation` write atomically.

Conventions shared by all figures: legends sit outside the axes; axes fit what the scenario
and the episode show (:func:`robotenv.rendering.scene_limits`); every obstacle is one dark
disc with its dotted margin (a moving one with its path); every contact sample is a red x; a
limit is drawn as a red dotted line only where the signal comes near it, and is always given
in the panel's title.
"""

from __future__ import annotations

import io
import itertools
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from robotenv import metrics
from robotenv.geometry import pairwise_distances
from robotenv.io import atomic_write_bytes
from robotenv.metrics import Episode
from robotenv.rendering import (
    COLORS,
    CONTACT_STYLE,
    contact_mask,
    draw_scene,
    scene_legend_handles,
    scene_limits,
)
from robotenv.scenario import Scenario

__all__ = [
    "animate_all",
    "comparison_figure",
    "contact_samples",
    "episode_figure",
    "frame_indices",
    "pair_crossing_windows",
    "pareto_figure",
    "pick_fronts",
    "redraw",
    "save_figure",
    "write_animation",
    "write_figures",
]

def _panel(k: int) -> str:
    """Panel label ``k``: a..z, then aa, ab, ... (three panels per robot: 9 robots pass z)."""
    letters = ""
    k += 1
    while k:
        k, r = divmod(k - 1, 26)
        letters = "abcdefghijklmnopqrstuvwxyz"[r] + letters
    return letters


PAIR_COLORS = ("#66c2a5", "#fc8d62", "#8da0cb", "#e78ac3", "#a6d854", "#ffd92f", "#e5c494",
               "#b3b3b3")
"""Colours of robot pairs (crossing windows), distinct from the robots' and agents' colours."""
NEAR_LIMIT = 0.6
"""A limit line is drawn when the signal reaches this fraction of the limit."""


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


def _ticks(ax, n: int = 6) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.tick_params(labelsize=8)
    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "linear":
            axis.set_major_locator(MaxNLocator(n, steps=[1, 2, 2.5, 5, 10]))
    if ax.get_yscale() == "linear":
        ax.ticklabel_format(axis="y", useOffset=False)
    if ax.get_xscale() == "linear":
        ax.ticklabel_format(axis="x", useOffset=False)


# --- facts read off an episode -----------------------------------------------------------------
def contact_samples(ep: Episode) -> np.ndarray:
    """``(T + 1, n)`` bool: robot ``i`` touches a robot or an obstacle at sample ``k``."""
    return contact_mask(ep.poses[..., :2], ep.obstacle_centres, ep.obstacles[:, 2],
                        ep.robot_radius)


def pair_crossing_windows(
    ep: Episode, i: int, j: int, factor: float = metrics.DEFAULT_CROSSING_FACTOR
) -> list[tuple[float, float, float]]:
    """:func:`robotenv.metrics.crossing_windows` for the one pair of robots ``(i, j)``."""
    limit = factor * ep.safety_distance
    d_ref = np.linalg.norm(ep.references[:, i] - ep.references[:, j], axis=-1)
    d_rob = np.linalg.norm(ep.poses[:, i, :2] - ep.poses[:, j, :2], axis=-1)
    below = np.concatenate(([False], (d_ref < limit) | (d_rob < limit), [False]))
    edges = np.flatnonzero(np.diff(below.astype(np.int8)))
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if not (d_ref[a:b] < limit).any():
            continue
        k = a + int(np.argmin(d_ref[a:b]))
        out.append((float(ep.times[a]), float(ep.times[k]), float(ep.times[b - 1])))
    return out


def _closest_approach(ep: Episode) -> tuple[int, float] | None:
    if ep.n_robots < 2:
        return None
    d = pairwise_distances(ep.poses[..., :2]).min(axis=(1, 2))
    k = int(np.argmin(d))
    return k, float(d[k])


def _limit_view(ax, series: Sequence[tuple[np.ndarray, np.ndarray, str]], limit: float,
                floor: float, unit: str) -> str:
    """Fit ``ax``'s y range to the signal and return a note for the panel's title.

    ``series``: ``(t, y, colour)``. The range holds the bulk of the samples (0.5 to 99.5 %);
    when a few peaks reach much further (more than 3x that range), they are left beyond the
    view and marked by triangles at its edge in their colour, so a 0.04 m/s signal with 0.7
    m/s spikes shows both. ``+-limit`` is drawn where the view comes near it.
    """
    data = np.concatenate([np.asarray(y, dtype=float) for _, y, _ in series] or [np.zeros(1)])
    data = data[np.isfinite(data)]
    if not data.size:
        data = np.zeros(1)
    lo, hi = float(data.min()), float(data.max())
    qlo, qhi = (float(v) for v in np.percentile(data, [0.5, 99.5]))
    note = ""
    if hi - lo > 3 * max(qhi - qlo, floor):
        lo, hi = qlo, qhi
    span = max(hi - lo, floor)
    mid = 0.5 * (lo + hi)
    lo, hi = mid - 0.58 * span, mid + 0.58 * span
    for s in (1.0, -1.0):
        if s * (hi if s > 0 else lo) >= NEAR_LIMIT * limit:
            ax.axhline(s * limit, color="tab:red", ls=":", lw=1.0)
            if s > 0:
                hi = max(hi, limit + 0.06 * span)
            else:
                lo = min(lo, -limit - 0.06 * span)
    out_hi = out_lo = 0.0
    for t, y, c in series:
        y = np.asarray(y, dtype=float)
        up, down = y > hi, y < lo
        if up.any():
            ax.plot(t[up], np.full(up.sum(), hi), "^", color=c, ms=4, clip_on=False, zorder=5)
            out_hi = max(out_hi, float(y[up].max()))
        if down.any():
            ax.plot(t[down], np.full(down.sum(), lo), "v", color=c, ms=4, clip_on=False,
                    zorder=5)
            out_lo = min(out_lo, float(y[down].min()))
    if out_hi or out_lo:
        parts = [f"{v:+.2g}" for v in (out_hi, out_lo) if v]
        note = f"; \u25b2\u25bc peaks beyond the view, to {' / '.join(parts)} {unit}"
    ax.set_ylim(lo, hi)
    return note


# --- one episode -------------------------------------------------------------------------------
def episode_figure(ep: Episode, scenario: Scenario | None = None, title: str | None = None):
    """The paper's panels for one episode: per robot its trajectory, wheel speeds and turn rate.

    Row ``i`` holds robot ``i``: on the left its path (thick) with its reference (dashed), the
    other robots' paths (thin), the obstacles (where they were at the closest approach, moving
    ones with their paths), every body at the closest approach between robots, and a red x at
    every sample in contact; on the right the applied wheel speeds and the angular rate
    ``omega = (v_r - v_l) / b`` over time (the requested values faint where they differ),
    each with its limit.
    """
    from matplotlib.legend_handler import HandlerTuple
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    sc = scenario if scenario is not None else ep.rebuild_scenario()
    n = ep.n_robots
    fig = _figure(11.0, 3.9 * n + 1.1)
    gs = fig.add_gridspec(2 * n, 2, width_ratios=[1.0, 1.35])
    xy = ep.poses[..., :2]
    close = _closest_approach(ep)
    t_show = 0.0 if close is None else float(ep.times[close[0]])
    t_steps = ep.times[:-1]
    limits = scene_limits(sc, points=np.concatenate([xy.reshape(-1, 2),
                                                      ep.references.reshape(-1, 2)]))
    touch = contact_samples(ep)
    vmax, wmax, b = ep.max_wheel_speed, ep.max_angular_rate, ep.wheel_base
    omega = (ep.wheels[..., 0] - ep.wheels[..., 1]) / b
    omega_req = (ep.requested[..., 0] - ep.requested[..., 1]) / b
    any_requested = False
    for i in range(n):
        c = COLORS[i % len(COLORS)]
        ax = fig.add_subplot(gs[2 * i : 2 * i + 2, 0])
        draw_scene(ax, sc, ep.leader_params, time=t_show, references=False)
        for j in range(n):
            if j != i:
                ax.plot(xy[:, j, 0], xy[:, j, 1], "-", color=COLORS[j % len(COLORS)], lw=0.7,
                        alpha=0.45)
        ax.plot(ep.references[:, i, 0], ep.references[:, i, 1], "--", color="k", lw=0.9)
        ax.plot(xy[:, i, 0], xy[:, i, 1], "-", color=c, lw=1.8)
        ax.plot(xy[0, i, 0], xy[0, i, 1], "o", color=c, ms=6, mec="k", mew=0.6)
        if close is not None:
            for j in range(n):
                ax.add_patch(Circle(tuple(xy[close[0], j]), ep.robot_radius,
                                    color=COLORS[j % len(COLORS)], alpha=0.6, zorder=3))
        hits = touch[:, i]
        if hits.any():
            ax.plot(xy[hits, i, 0], xy[hits, i, 1], zorder=6, **CONTACT_STYLE)
        ax.set_xlim(*limits[0])
        ax.set_ylim(*limits[1])
        _ticks(ax)
        ax.set_title(f"({_panel(3 * i)}) robot_{i} trajectory"
                     + (f": {int(hits.sum())} contact samples" if hits.any() else ""),
                     fontsize=10)
        ax = fig.add_subplot(gs[2 * i, 1])
        ax_w = fig.add_subplot(gs[2 * i + 1, 1], sharex=ax)
        shown, w_shown = [], []
        if ep.n_steps:
            for w, ls in ((0, "-"), (1, "--")):
                cw = c if w == 0 else "0.3"
                if not np.allclose(ep.requested[:, i, w], ep.wheels[:, i, w], atol=1e-6):
                    ax.step(t_steps, ep.requested[:, i, w], where="post", color=c, ls=ls,
                            lw=0.7, alpha=0.35)
                    shown.append((t_steps, ep.requested[:, i, w], cw))
                    any_requested = True
                ax.step(t_steps, ep.wheels[:, i, w], where="post", color=cw, ls=ls, lw=1.0)
                shown.append((t_steps, ep.wheels[:, i, w], cw))
            if not np.allclose(omega_req[:, i], omega[:, i], atol=1e-5):
                ax_w.step(t_steps, omega_req[:, i], where="post", color=c, lw=0.7, alpha=0.35)
                w_shown.append((t_steps, omega_req[:, i], c))
                any_requested = True
            ax_w.step(t_steps, omega[:, i], where="post", color=c, lw=1.0)
            w_shown.append((t_steps, omega[:, i], c))
        note_v = _limit_view(ax, shown, vmax, 0.05 * vmax, "m/s")
        note_w = _limit_view(ax_w, w_shown, wmax, 0.05 * wmax, "rad/s")
        ax_w.axhline(0.0, color="0.7", lw=0.5, zorder=0)
        ax.set_ylabel("wheel speed [m/s]", fontsize=9)
        ax_w.set_ylabel(r"$\omega$ [rad/s]", fontsize=9)
        ax_w.set_xlabel("t [s]")
        ax.tick_params(labelbottom=False)
        _ticks(ax, 5)
        _ticks(ax_w, 5)
        ax.set_title(f"({_panel(3 * i + 1)}) robot_{i} wheel speeds $v_r$, $v_l$ "
                     f"(limit \u00b1{vmax:g} m/s{note_v})", fontsize=9)
        ax_w.set_title(f"({_panel(3 * i + 2)}) robot_{i} angular rate $\\omega$ "
                       f"(limit \u00b1{wmax:g} rad/s{note_w})", fontsize=9)
    handles = [(Line2D([], [], color=COLORS[j % len(COLORS)], lw=1.8), f"robot_{j}")
               for j in range(n)]
    handles += [(Line2D([], [], color="k", ls="--", lw=0.9), "reference of the row's robot"),
                (Line2D([], [], color="0.5", marker="o", ls="none", mec="k", mew=0.6), "start")]
    if n > 1:
        handles.append((Line2D([], [], color="0.5", lw=0.7, alpha=0.6), "other robots' paths"))
    if close is not None:
        discs = tuple(Line2D([], [], marker="o", ls="none", ms=8, alpha=0.6,
                             color=COLORS[j % len(COLORS)]) for j in range(n))
        handles.append((discs, f"bodies at the closest approach (t = {t_show:.1f} s, "
                               f"d = {close[1]:.2f} m)"))
    scene = scene_legend_handles(sc)
    if scene and close is not None:
        scene[0] = (scene[0][0], f"obstacle (at t = {t_show:.1f} s)"
                    if not all(o.is_static for o in sc.obstacles) else "obstacle")
    handles += scene
    n_hits = int(touch.sum())
    handles.append((Line2D([], [], **CONTACT_STYLE),
                    f"contact ({n_hits} robot-samples)" if n_hits else "contact (none)"))
    handles += [(Line2D([], [], color="0.3", lw=1.0), "$v_r$ and $\\omega$ applied"),
                (Line2D([], [], color="0.3", ls="--", lw=1.0), "$v_l$ applied"),
                (Line2D([], [], color="tab:red", ls=":", lw=1.0), "limit")]
    if any_requested:
        handles.append((Line2D([], [], color="0.3", lw=0.7, alpha=0.35),
                        "requested (before saturation)"))
    h, lab = zip(*handles, strict=True)
    fig.legend(h, lab, loc="outside lower center", ncol=4, fontsize=8, frameon=False,
               handler_map={tuple: HandlerTuple(ndivide=None)})
    fig.suptitle(title or f"{ep.agent} on {ep.scenario} (seed {ep.seed})")
    return fig


# --- all agents --------------------------------------------------------------------------------
def comparison_figure(episodes: Mapping[str, Episode]):
    """All agents on one figure: inter-robot distance and tracking error over time.

    Top (two or more robots): the crossing windows of every robot pair, one row per pair in
    the pair's colour (read off the first agent's episode); middle: the smallest centre
    distance between any two robots, with the safety distance and the contact distance (two
    body radii); bottom: the tracking error averaged over robots (log scale). One episode per
    agent (the first seed).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    ep0 = next(iter(episodes.values()), None)
    n = ep0.n_robots if ep0 is not None else 1
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    multi = bool(pairs) and any(ep.n_robots > 1 for ep in episodes.values())
    if multi:
        fig = _figure(10.5, 7.0 + 0.18 * len(pairs))
        ax_s, ax_d, ax_e = fig.subplots(3, 1, sharex=True, height_ratios=[
            0.25 + 0.12 * len(pairs), 1.0, 1.0])
    else:
        fig = _figure(10.5, 6.0)
        ax_d, ax_e = fig.subplots(2, 1, sharex=True)
        ax_s = None
    handles = []
    for k, (name, ep) in enumerate(episodes.items()):
        c = _agent_color(k)
        if ep.n_robots > 1:
            d = pairwise_distances(ep.poses[..., :2]).min(axis=(1, 2))
            ax_d.plot(ep.times, d, color=c, lw=1.1)
            hits = d < 2 * ep.robot_radius
            if hits.any():
                ax_d.plot(ep.times[hits], d[hits], zorder=6, **CONTACT_STYLE)
        e = metrics.tracking_errors(ep).mean(axis=1)
        ax_e.plot(ep.times[1:], np.maximum(e[1:], 1e-6), color=c, lw=1.1)
        handles.append((Line2D([], [], color=c, lw=1.5), name))
    if multi:
        ax_d.axhline(ep0.safety_distance, color="tab:red", ls="--", lw=0.9)
        ax_d.axhline(2 * ep0.robot_radius, color="k", ls=":", lw=0.9)
        handles += [
            (Line2D([], [], color="tab:red", ls="--", lw=0.9),
             f"safety distance {ep0.safety_distance:g} m"),
            (Line2D([], [], color="k", ls=":", lw=0.9),
             f"contact {2 * ep0.robot_radius:g} m (2 radii)"),
            (Line2D([], [], **CONTACT_STYLE), "robot-robot contact" + ("" if any(
                (pairwise_distances(ep.poses[..., :2]) < 2 * ep.robot_radius).any()
                for ep in episodes.values() if ep.n_robots > 1) else " (none)")),
        ]
        any_window = False
        for p, (i, j) in enumerate(pairs):
            pc = PAIR_COLORS[p % len(PAIR_COLORS)]
            wins = pair_crossing_windows(ep0, i, j)
            if wins:
                any_window = True
                ax_s.broken_barh([(w[0], w[2] - w[0]) for w in wins], (p - 0.38, 0.76),
                                 color=pc)
                ax_s.plot([w[1] for w in wins], [p] * len(wins), "|", color="k", ms=7, mew=1)
                if len(pairs) == 1:
                    for w in wins:
                        ax_d.axvspan(w[0], w[2], color=pc, alpha=0.18, lw=0, zorder=0)
            handles.append((Patch(color=pc), f"crossing window, robots {i}-{j}"))
        ax_s.set_yticks(range(len(pairs)), [f"{i}-{j}" for i, j in pairs], fontsize=8)
        ax_s.set_ylim(len(pairs) - 0.5, -0.5)
        ax_s.set_ylabel("pair", fontsize=9)
        ax_s.tick_params(labelsize=8)
        ax_s.set_title("crossing windows per robot pair (leaders closer than "
                       f"{metrics.DEFAULT_CROSSING_FACTOR:g}\u00d7 the safety distance; "
                       f"| = leaders' closest point; episode of {next(iter(episodes))})"
                       + ("" if any_window else ": none"), fontsize=9)
        ax_d.set_ylim(bottom=0)
    else:
        ax_d.text(0.5, 0.5, "single robot: no inter-robot distance", ha="center",
                  transform=ax_d.transAxes)
    ax_d.set_ylabel("min robot distance [m]", fontsize=9)
    ax_e.set_yscale("log")
    ax_e.set_ylabel("mean tracking error [m]", fontsize=9)
    ax_e.set_xlabel("t [s]")
    for ax in (ax_d, ax_e):
        _ticks(ax)
    h, lab = zip(*handles, strict=True) if handles else ((), ())
    fig.legend(h, lab, loc="outside right upper", fontsize=8, frameon=False)
    if ep0 is not None:
        fig.suptitle(f"{ep0.scenario}: all agents (seed {ep0.seed})")
    return fig


# --- Pareto fronts -----------------------------------------------------------------------------
def pick_fronts(ep: Episode, k: int = 6, spacing: int = 3) -> list[int]:
    """Indices of the ``k`` most informative recorded fronts, in time order.

    First the largest front inside each crossing window (where the objectives conflict),
    then the largest of the rest; fronts of one member only when nothing larger is left, and
    no two picks closer than ``spacing`` steps.
    """
    if not ep.fronts:
        return []
    sizes = np.array([len(np.asarray(F)) for F in ep.fronts])
    steps = np.asarray(ep.front_steps, dtype=int)
    t = steps * ep.dt
    wins = metrics.crossing_windows(ep)
    picked: list[int] = []

    def free(idx: int) -> bool:
        return all(abs(steps[idx] - steps[p]) >= spacing for p in picked)

    by_size = sorted(range(len(sizes)), key=lambda q: (-sizes[q], steps[q]))
    for w in wins:
        inside = [q for q in by_size if w[0] <= t[q] <= w[2] and free(q)
                  and (sizes[q] > 1 or sizes.max() <= 1)]
        if inside and len(picked) < k:
            picked.append(inside[0])
    for q in by_size:
        if len(picked) >= k:
            break
        if q not in picked and free(q) and (sizes[q] > 1 or sizes.max() <= 1):
            picked.append(q)
    return sorted(picked, key=lambda q: steps[q])


def _objective_label(m: int, n_robots: int) -> str:
    who = f" (robot_{m})" if m < n_robots else ""
    return f"$J_{{{m + 1}}}${who}"


def pareto_figure(ep: Episode, max_panels: int = 6):
    """Recorded Pareto fronts, the most informative ones (:func:`pick_fronts`), applied marked.

    Two objectives: one panel per front. Three or more (one per robot): per front a row of
    pair plots of every two objectives. Returns ``None`` if the episode has no fronts.
    """
    from matplotlib.lines import Line2D

    if not ep.fronts:
        return None
    n_obj = max(np.asarray(F).shape[1] if np.asarray(F).ndim == 2 else 1 for F in ep.fronts)
    pairs = list(itertools.combinations(range(n_obj), 2))[:6] if n_obj >= 2 else [(0, 0)]
    cross = metrics.crossing_windows(ep)
    picks = pick_fronts(ep, k=max_panels if len(pairs) == 1 else min(max_panels, 4))

    def caption(idx: int) -> str:
        step = int(ep.front_steps[idx])
        t = step * ep.dt
        rel = ""
        if cross:
            tc = min(cross, key=lambda w: abs(w[1] - t))[1]
            rel = f", crossing {t - tc:+.1f} s"
        return f"t = {t:.1f} s (step {step}{rel}), {len(np.asarray(ep.fronts[idx]))} members"

    def panel(ax, idx: int, a: int, b: int) -> None:
        F = np.asarray(ep.fronts[idx])
        ch = int(ep.front_chosen[idx]) if len(ep.front_chosen) > idx else -1
        if F.ndim == 2 and F.shape[1] > max(a, b) and len(F):
            ax.plot(F[:, a], F[:, b], "o", ms=3.5, color="tab:blue")
            if 0 <= ch < len(F):
                ax.plot(F[ch, a], F[ch, b], "*", ms=13, color="tab:red", mec="k", mew=0.5)
        ax.set_xlabel(_objective_label(a, ep.n_robots), fontsize=9)
        ax.set_ylabel(_objective_label(b, ep.n_robots), fontsize=9)
        _ticks(ax, 4)

    if len(pairs) == 1:
        cols = min(3, len(picks))
        rows = int(np.ceil(len(picks) / cols))
        fig = _figure(4.0 * cols, 3.5 * rows + 0.6)
        axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
        for ax, idx in zip(axes, picks, strict=False):
            panel(ax, idx, *pairs[0])
            ax.set_title(caption(idx), fontsize=9)
        for ax in axes[len(picks):]:
            ax.set_visible(False)
    else:
        cols = len(pairs)
        fig = _figure(3.3 * cols, 3.1 * len(picks) + 0.6)
        subs = np.atleast_1d(fig.subfigures(len(picks), 1))
        for sub, idx in zip(subs, picks, strict=True):
            axes = np.atleast_1d(sub.subplots(1, cols))
            for ax, (a, b) in zip(axes, pairs, strict=True):
                panel(ax, idx, a, b)
            sub.suptitle(caption(idx), fontsize=9)
    handles = [Line2D([], [], marker="o", ls="none", ms=4, color="tab:blue"),
               Line2D([], [], marker="*", ls="none", ms=11, color="tab:red", mec="k", mew=0.5)]
    fig.legend(handles, ["repository (non-dominated members)", "applied member"],
               loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    shown = f"{len(picks)} of {len(ep.fronts)} recorded fronts, largest and at crossings"
    rest = [len(np.asarray(F)) for q, F in enumerate(ep.fronts) if q not in picks]
    if rest:
        shown += f" (the others have {max(rest)} member{'s' if max(rest) > 1 else ''} or fewer)"
    objs = "" if len(pairs) == 1 else f"; {n_obj} objectives, every pair"
    fig.suptitle(f"{ep.agent}: Pareto fronts on {ep.scenario} (seed {ep.seed})\n"
                 f"{shown}{objs}", fontsize=11)
    return fig


# --- animations --------------------------------------------------------------------------------
def frame_indices(ep: Episode, max_frames: int = 150) -> np.ndarray:
    """Sample indices of at most ``max_frames`` frames, denser where things move fast.

    Evenly spaced in a progress measure that is half time and half motion (the largest
    displacement of any robot or obstacle per step), so a standstill gets few frames and a
    crossing many; the first and last samples always included.
    """
    T = len(ep.times) - 1
    if T + 1 <= max_frames:
        return np.arange(T + 1)
    xy = np.concatenate([ep.poses[..., :2], ep.obstacle_centres], axis=1)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=-1).max(axis=1)
    motion = np.concatenate(([0.0], np.cumsum(step)))
    time = np.arange(T + 1) / T
    prog = 0.5 * time + (0.5 * motion / motion[-1] if motion[-1] > 0 else 0.5 * time)
    ks = np.searchsorted(prog, np.linspace(0.0, prog[-1], max_frames), side="left")
    return np.unique(np.concatenate(([0], np.clip(ks, 0, T), [T])))


def write_animation(
    ep: Episode,
    path: str | Path,
    scenario: Scenario | None = None,
    *,
    max_frames: int = 150,
    fps: int = 10,
    title: str | None = None,
    progress: bool = False,
) -> Path:
    """Animate one episode to ``path`` (``.gif`` with Pillow, ``.mp4`` with imageio-ffmpeg).

    A GIF has at most ``max_frames`` frames (:func:`frame_indices`), each shown for the
    episode time it stands for, the whole lasting ``max_frames / fps`` seconds; a video
    spaces its frames evenly in time. The frames are the environment's renderer
    (:class:`robotenv.rendering.Renderer`): the agent and scenario in the title, a legend,
    full trails, and contacts flagged (red edge, red title, a red x left behind).
    ``progress`` shows a tqdm bar over the frames on stderr.
    """
    from robotenv.rendering import Renderer

    path = Path(path)
    sc = scenario if scenario is not None else ep.rebuild_scenario()
    lp = ep.leader_params
    gif = path.suffix.lower() == ".gif"
    T = len(ep.times) - 1
    if gif:
        ks = frame_indices(ep, max_frames)
    else:
        ks = np.unique(np.linspace(0, T, min(max_frames, T + 1)).round().astype(int))
    touch = contact_samples(ep)
    r = Renderer(sc, human=False, trail=T + 2, dpi=80, points=ep.poses[..., :2],
                 title=title or f"{ep.agent} on {ep.scenario} (seed {ep.seed})")
    frames = []
    it = ks
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(ks, desc=f"animating {path.name}", unit="frame", file=sys.stderr)
        it = bar
    try:
        for k in it:
            hit = touch[: k + 1]
            pts = ep.poses[: k + 1, :, :2][hit]
            frames.append(r.draw(ep.poses[k], ep.references[k], float(ep.times[k]), lp,
                                 trail=ep.poses[: k + 1, :, :2], contacts=pts))
    finally:
        if bar is not None:
            bar.close()
        r.close()
    if gif:
        from PIL import Image

        # each frame lasts the time up to the next one, scaled to max_frames / fps overall
        total_ms = 1000.0 * max(len(ks), 2) / fps
        t = ep.times[ks]
        gaps = np.diff(np.append(t, t[-1] + (t[-1] - t[0]) / max(len(ks) - 1, 1)))
        dur = np.maximum(20, np.round(gaps / max(gaps.sum(), 1e-9) * total_ms / 10) * 10)
        # one palette for all frames, from the last (it holds every trail and contact mark):
        # mapping onto a fixed palette is ~10x cheaper than an adaptive one per frame
        # (and a swatch of pure red, the contact colour, which may not be in it)
        swatch = np.zeros((4, frames[-1].shape[1], 3), np.uint8)
        swatch[..., 0] = 255
        src = np.concatenate([frames[-1], frames[len(frames) // 2], swatch])
        pal = Image.fromarray(src).quantize(colors=96, method=Image.Quantize.MEDIANCUT)
        imgs = [Image.fromarray(f).quantize(palette=pal, dither=Image.Dither.NONE)
                for f in frames]
        buf = io.BytesIO()
        imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:],
                     duration=[int(d) for d in dur], loop=0)
        return atomic_write_bytes(path, buf.getvalue())
    try:
        import imageio.v3 as iio
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "writing a video needs imageio with ffmpeg: pip install imageio imageio-ffmpeg"
        ) from exc
    data = iio.imwrite("<bytes>", np.stack(frames), extension=path.suffix, fps=fps)
    return atomic_write_bytes(path, data)


# --- whole summaries ---------------------------------------------------------------------------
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


def _steps(items: Sequence, desc: str, unit: str, progress: bool,
           say: Callable[[str], None] | None):
    """Iterate ``items`` with a tqdm bar (``progress``) or one line through ``say``."""
    if progress and items:
        from tqdm import tqdm

        return tqdm(items, desc=desc, unit=unit, file=sys.stderr)
    if say is not None and items:
        say(f"{desc}: {len(items)} {unit}(s)")
    return items


def write_figures(
    directory: str | Path,
    first: Mapping[str, Episode],
    *,
    progress: bool = False,
    say: Callable[[str], None] | None = None,
) -> list[Path]:
    """The figures of a summary into ``directory``: per agent its episode and Pareto fronts.

    ``first`` maps each agent's label to one episode (its first seed); file names are the
    labels made safe (:func:`harness.storage.safe_name`), plus ``comparison.png``.
    ``progress``: a tqdm bar per figure on stderr; else one line through ``say``.
    """
    from harness.storage import safe_name

    d = Path(directory)
    jobs = [(name, kind) for name, ep in first.items()
            for kind in (("episode", "pareto") if ep.fronts else ("episode",))]
    if first:
        jobs.append(("", "comparison"))
    written = []
    for name, kind in _steps(jobs, "drawing figures", "figure", progress, say):
        try:
            if kind == "comparison":
                written.append(save_figure(comparison_figure(first), d / "comparison.png"))
                continue
            ep = first[name]
            stem = safe_name(name)
            if kind == "episode":
                fig = episode_figure(ep, ep.rebuild_scenario(),
                                     title=f"{name} on {ep.scenario} (seed {ep.seed})")
                written.append(save_figure(fig, d / f"{stem}.png"))
            else:
                fig = pareto_figure(ep)
                if fig is not None:
                    written.append(save_figure(fig, d / f"{stem}_pareto.png"))
        except OSError:
            raise  # the disk: the caller keeps the previous outputs and says so
        except Exception as exc:  # noqa: BLE001 - a figure never costs the summary
            if say is not None:
                say(f"warning: the {kind} figure{' of ' + name if name else ''} could not be "
                    f"drawn ({type(exc).__name__}: {' '.join(str(exc).split())}); skipped")
    return written


def animate_all(
    directory: str | Path,
    first: Mapping[str, Episode],
    fmt: str,
    *,
    progress: bool = False,
    say: Callable[[str], None] | None = None,
) -> list[Path]:
    """One animation per agent (``fmt``: ``"gif"`` or ``"mp4"``) into ``directory``.

    ``progress``: a tqdm bar over each animation's frames; else one line per animation.
    """
    from harness.storage import safe_name

    out = []
    for k, (name, ep) in enumerate(first.items()):
        path = Path(directory) / f"{safe_name(name)}.{fmt}"
        if not progress and say is not None:
            say(f"writing animation {k + 1}/{len(first)}: {path.name}")
        out.append(write_animation(ep, path, title=f"{name} on {ep.scenario} (seed {ep.seed})",
                                   progress=progress))
    return out
