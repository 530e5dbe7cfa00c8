"""Compiled per-step kernel of the environment (numba, cached on disk).

One call does everything a step needs for all robots at once -- saturation, exact integration,
leader references, distances, the observation matrix and the reward terms -- because a chain of
small numpy calls costs more in dispatch than in arithmetic at n = 2 robots. The physics here is
:mod:`robotenv.dynamics` written for scalars; ``tests/env/test_kernels.py`` proves the two agree.
The observation layout is the one of :class:`robotenv.observations.ObservationLayout`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from robotenv._numba import ensure_cache_dir

ensure_cache_dir(__file__)  # before the first @njit(cache=True)

__all__ = [
    "env_step_kernel",
    "integrate_one",
    "obstacle_state_kernel",
    "obstacle_state_one",
    "saturate_one",
    "world_step",
]


@njit(cache=True, inline="always")
def saturate_one(vr, vl, b, vmax, omax):
    """Scalar :func:`robotenv.dynamics.saturate`: feasible (v_r, v_l) and the two excesses."""
    cr = min(max(vr, -vmax), vmax)
    cl = min(max(vl, -vmax), vmax)
    wex = max(abs(vr - cr), abs(vl - cl))
    v = 0.5 * (cr + cl)
    om = (cr - cl) / b
    oc = min(max(om, -omax), omax)
    oex = abs(om - oc)
    if oex > 0.0:
        half = 0.5 * b * oc
        cr = v + half
        cl = v - half
    return cr, cl, wex, oex


@njit(cache=True, inline="always")
def integrate_one(x, y, th, v, om, dt):
    """Scalar :func:`robotenv.dynamics.integrate` (exact arc, sinc form)."""
    half = 0.5 * om * dt
    if half == 0.0:
        sinc = 1.0
    else:
        sinc = math.sin(half) / half
    chord = v * dt * sinc
    mid = th + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), th + 2.0 * half


_SMALL_SORT = 15
"""numba's ``np.argsort`` sorts up to this many values by a stable insertion sort."""


@njit(cache=True, inline="always")
def _insertion_argsort(values, order):
    """``order[:] = np.argsort(values)`` without allocating, for ``len(values) <= 15``.

    The insertion sort (and NaN-last comparison) numba's quicksort runs on arrays this short,
    so the order, ties included, is the one ``np.argsort`` gave the env before.
    """
    m = values.shape[0]
    for i in range(m):
        order[i] = i
    for i in range(1, m):
        k = order[i]
        v = values[k]
        j = i
        while j > 0:
            w = values[order[j - 1]]
            if v < w or (math.isnan(w) and not math.isnan(v)):
                order[j] = order[j - 1]
                j -= 1
            else:
                break
        order[j] = k


@njit(cache=True, inline="always")
def world_step(
    pose,
    req,
    do_step,
    t,
    lead,
    look_t,
    obs_c,
    obs_v,
    obs_r,
    robot,
    weights,
    n_obs_slots,
    new,
    wheels,
    excess,
    vel,
    obs,
    terms,
    scal,
    ref,
    trig,
    clr,
    order,
):
    """One world's step and observation, written into the given output arrays.

    The single definition of a step: :func:`env_step_kernel` (one world) and
    :func:`robotenv._vkernels.vec_step_kernel` (a batch of worlds) both call it, so they cannot
    disagree. Inputs as in :func:`env_step_kernel`; outputs (overwritten, zeros where nothing is
    written): ``new (n, 3)``, ``wheels (n, 2)``, ``excess (n, 2)``, ``vel (n, 2)`` (v, omega),
    ``obs (n, obs_size)``, ``terms (n, 4)``, ``scal (n, 5)``, ``ref (n, 2)``; ``trig (n, 2)``,
    ``clr (m,)`` and ``order (m,)`` (int64) are scratch, so that a step allocates nothing.
    """
    n = pose.shape[0]
    m = obs_r.shape[0]
    k_look = look_t.shape[0]
    b, rad, vmax, omax, dt, safety, margin = (
        robot[0],
        robot[1],
        robot[2],
        robot[3],
        robot[4],
        robot[5],
        robot[6],
    )
    for i in range(n):
        if do_step:
            cr, cl, wex, oex = saturate_one(req[i, 0], req[i, 1], b, vmax, omax)
            wheels[i, 0] = cr
            wheels[i, 1] = cl
            excess[i, 0] = wex
            excess[i, 1] = oex
            v = 0.5 * (cr + cl)
            om = (cr - cl) / b
            vel[i, 0] = v
            vel[i, 1] = om
            x, y, th = integrate_one(pose[i, 0], pose[i, 1], pose[i, 2], v, om, dt)
            new[i, 0] = x
            new[i, 1] = y
            new[i, 2] = th
        else:
            wheels[i, 0] = 0.0
            wheels[i, 1] = 0.0
            excess[i, 0] = 0.0
            excess[i, 1] = 0.0
            vel[i, 0] = 0.0
            vel[i, 1] = 0.0
            new[i, 0] = pose[i, 0]
            new[i, 1] = pose[i, 1]
            new[i, 2] = pose[i, 2]
        trig[i, 0] = math.cos(new[i, 2])
        trig[i, 1] = math.sin(new[i, 2])
    obs[:, :] = 0.0
    for i in range(n):
        x = new[i, 0]
        y = new[i, 1]
        w0, ph, ax, ay, ratio, cx, cy = (
            lead[0, i],
            lead[1, i],
            lead[2, i],
            lead[3, i],
            lead[4, i],
            lead[5, i],
            lead[6, i],
        )
        a1 = w0 * t + ph
        a2 = ratio * w0 * t + ph
        rx = cx + ax * math.cos(a1)
        ry = cy + ay * math.sin(a2)
        ref[i, 0] = rx
        ref[i, 1] = ry
        ex = rx - x
        ey = ry - y
        err2 = ex * ex + ey * ey
        # nearest robot
        dmin = np.inf
        for j in range(n):
            if j != i:
                dx = new[j, 0] - x
                dy = new[j, 1] - y
                d = math.sqrt(dx * dx + dy * dy)
                if d < dmin:
                    dmin = d
        # obstacles
        cmin = np.inf
        prox_obs = 0.0
        for k in range(m):
            dx = obs_c[k, 0] - x
            dy = obs_c[k, 1] - y
            c = math.sqrt(dx * dx + dy * dy) - obs_r[k] - rad
            if c < cmin:
                cmin = c
            if c < margin:
                prox_obs += (margin - c) ** 2
        robot_hit = dmin < 2.0 * rad
        obst_hit = cmin < 0.0
        # observation
        o = obs[i]
        o[0] = x
        o[1] = y
        o[2] = trig[i, 0]
        o[3] = trig[i, 1]
        o[4] = vel[i, 0]
        o[5] = vel[i, 1]
        o[6] = t
        o[7] = math.cos(a1)
        o[8] = math.sin(a1)
        o[9] = ex
        o[10] = ey
        o[11] = -ax * w0 * math.sin(a1)
        o[12] = ay * ratio * w0 * math.cos(a2)
        p = 13
        for kk in range(k_look):
            tk = t + look_t[kk]
            o[p] = cx + ax * math.cos(w0 * tk + ph) - x
            o[p + 1] = cy + ay * math.sin(ratio * w0 * tk + ph) - y
            p += 2
        for j in range(n):
            if j != i:
                o[p] = new[j, 0] - x
                o[p + 1] = new[j, 1] - y
                o[p + 2] = trig[j, 0]
                o[p + 3] = trig[j, 1]
                o[p + 4] = vel[j, 0] * trig[j, 0]
                o[p + 5] = vel[j, 0] * trig[j, 1]
                p += 6
        # nearest obstacles by clearance (selection; m is small)
        n_slots = min(n_obs_slots, m)
        if n_slots > 0:
            for k in range(m):
                dx = obs_c[k, 0] - x
                dy = obs_c[k, 1] - y
                clr[k] = math.sqrt(dx * dx + dy * dy) - obs_r[k]
            if m <= _SMALL_SORT:
                _insertion_argsort(clr, order)
            else:
                order[:] = np.argsort(clr)
            for s in range(n_slots):
                k = order[s]
                o[p] = obs_c[k, 0] - x
                o[p + 1] = obs_c[k, 1] - y
                o[p + 2] = obs_v[k, 0]
                o[p + 3] = obs_v[k, 1]
                o[p + 4] = obs_r[k]
                o[p + 5] = 1.0
                p += 6
        # reward terms
        prox = prox_obs
        if dmin < safety:
            prox += (safety - dmin) ** 2
        terms[i, 0] = weights[0] * err2
        terms[i, 1] = weights[1] * (wheels[i, 0] ** 2 + wheels[i, 1] ** 2)
        terms[i, 2] = weights[2] * prox
        terms[i, 3] = weights[3] * (1.0 if (robot_hit or obst_hit) else 0.0)
        scal[i, 0] = math.sqrt(err2)
        scal[i, 1] = dmin
        scal[i, 2] = cmin
        scal[i, 3] = 1.0 if robot_hit else 0.0
        scal[i, 4] = 1.0 if obst_hit else 0.0


@njit(cache=True)
def env_step_kernel(
    pose, req, do_step, t, lead, look_t, obs_c, obs_v, obs_r, robot, weights, n_obs_slots, obs_size
):
    """Advance (if ``do_step``) and observe.

    Args:
        pose: ``(n, 3)`` poses before the step.
        req: ``(n, 2)`` requested wheel speeds (ignored when ``do_step`` is False).
        do_step: integrate one step (False at reset: only observe).
        t: time after the step [s].
        lead: ``(7, n)`` leader parameters rows w0, phase, ax, ay, ratio, cx, cy.
        look_t: ``(K,)`` look-ahead offsets [s].
        obs_c: obstacle centres at time ``t`` ``(m, 2)``.
        obs_v: obstacle velocities at time ``t`` ``(m, 2)`` (observed only).
        obs_r: obstacle radii ``(m,)``.
        robot: ``[wheel_base, radius, vmax, omax, dt, safety_distance, obstacle_margin]``.
        weights: ``[tracking, effort, proximity, collision]``.
        n_obs_slots: obstacles in the observation.
        obs_size: observation length.

    Returns:
        new pose ``(n, 3)``, applied wheels ``(n, 2)``, excess ``(n, 2)`` (wheel, omega),
        obs ``(n, obs_size)`` float32, weighted reward terms ``(n, 4)``, scalars ``(n, 5)``
        (tracking error, nearest robot distance, min obstacle clearance, robot contact,
        obstacle contact) and the leader points ``(n, 2)``.
    """
    n = pose.shape[0]
    new = np.empty((n, 3))
    wheels = np.empty((n, 2))
    excess = np.empty((n, 2))
    vel = np.empty((n, 2))
    obs = np.empty((n, obs_size), dtype=np.float32)
    terms = np.empty((n, 4))
    scal = np.empty((n, 5))
    ref = np.empty((n, 2))
    trig = np.empty((n, 2))
    m = obs_r.shape[0]
    clr = np.empty(m)
    order = np.empty(m, dtype=np.int64)
    world_step(
        pose,
        req,
        do_step,
        t,
        lead,
        look_t,
        obs_c,
        obs_v,
        obs_r,
        robot,
        weights,
        n_obs_slots,
        new,
        wheels,
        excess,
        vel,
        obs,
        terms,
        scal,
        ref,
        trig,
        clr,
        order,
    )
    return new, wheels, excess, obs, terms, scal, ref


@njit(cache=True, inline="always")
def obstacle_state_one(t, kind, start, v, travel, path, pos, vel):
    """Write the obstacle centres ``pos (m, 2)`` and velocities ``vel (m, 2)`` at time ``t``.

    The one compiled definition of :meth:`robotenv.obstacles.ObstacleMotion.states` at a
    scalar time, shared by :func:`obstacle_state_kernel` (the env) and the batched kernel of
    :mod:`robotenv._vkernels`; arguments as in :func:`obstacle_state_kernel`.
    """
    m = kind.shape[0]
    for k in range(m):
        if kind[k] == 1:
            speed = math.hypot(v[k, 0], v[k, 1])
            s = speed * t
            length = travel[k]
            d = s
            sign = 1.0
            if length > 0.0:
                folded = s % (2.0 * length)
                if folded < length:
                    d = folded
                else:
                    d = 2.0 * length - folded
                    sign = -1.0
            pos[k, 0] = start[k, 0] + d * (v[k, 0] / speed)
            pos[k, 1] = start[k, 1] + d * (v[k, 1] / speed)
            vel[k, 0] = sign * v[k, 0]
            vel[k, 1] = sign * v[k, 1]
        elif kind[k] == 2:
            w0, ph, ax, ay, ratio, cx, cy = (
                path[k, 0],
                path[k, 1],
                path[k, 2],
                path[k, 3],
                path[k, 4],
                path[k, 5],
                path[k, 6],
            )
            a1 = w0 * t + ph
            a2 = ratio * w0 * t + ph
            pos[k, 0] = cx + ax * math.cos(a1)
            pos[k, 1] = cy + ay * math.sin(a2)
            vel[k, 0] = -ax * w0 * math.sin(a1)
            vel[k, 1] = ay * ratio * w0 * math.cos(a2)
        else:
            pos[k, 0] = start[k, 0]
            pos[k, 1] = start[k, 1]
            vel[k, 0] = 0.0
            vel[k, 1] = 0.0


@njit(cache=True)
def obstacle_state_kernel(t, kind, start, v, travel, path):
    """Scalar-time :meth:`robotenv.obstacles.ObstacleMotion.states` (the env's fast path).

    Args:
        t: time [s].
        kind: ``(m,)`` 0 static, 1 line, 2 lissajous.
        start: ``(m, 2)`` centres at t = 0.
        v: ``(m, 2)`` line velocities (0 for the others).
        travel: ``(m,)`` line strokes (0: unbounded).
        path: ``(m, 7)`` Lissajous rows w0, phase, ax, ay, ratio, cx, cy (0 for the others).

    Returns:
        centres ``(m, 2)`` and velocities ``(m, 2)`` at ``t``.
    """
    m = kind.shape[0]
    pos = np.empty((m, 2))
    vel = np.empty((m, 2))
    obstacle_state_one(t, kind, start, v, travel, path, pos, vel)
    return pos, vel
