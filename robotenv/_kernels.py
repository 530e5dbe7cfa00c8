"""Compiled per-step kernel of the environment (numba, cached on disk).

One call does everything a step needs for all robots at once -- saturation, exact integration,
leader references, distances, the observation matrix and the reward terms -- because a chain of
small numpy calls costs more in dispatch than in arithmetic at n = 2 robots. The physics here is
:mod:`robotenv.dynamics` written for scalars; ``tests/env/test_kernels.py`` proves the two agree.
The observation layout is the one of :class:`robotenv.observations.ObservationLayout`.

:func:`batch_step` is the one definition of a step, for a batch of worlds: the single env's
:func:`env_step_kernel` runs it on one world and :class:`robotenv.vector.VectorRobotEnv`'s
:func:`vec_step_kernel` on many. Both are in this file because numba's disk cache checks the
cached function's own source file only: a kernel inlining code of another module would keep a
stale compiled copy after that module changed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from robotenv._numba import ensure_cache_dir

ensure_cache_dir(__file__)  # before the first @njit(cache=True)

__all__ = [
    "batch_step",
    "vec_step_kernel",
    "vec_step_kernel_threaded",
    "env_step_kernel",
    "integrate_one",
    "leader_terms",
    "obstacle_state_kernel",
    "obstacle_state_one",
    "saturate_one",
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


_U = np.uint64
"""Unsigned index type: numba adds no wraparound code for negative indices to its accesses."""

_SMALL_SORT = 15
"""numba's ``np.argsort`` sorts up to this many values by a stable insertion sort."""


@njit(cache=True)  # a call, not inlined: no reference counting of its arrays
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


LEADER_COLS = 6
"""Columns of :func:`leader_terms` before the look-ahead points (2 per offset)."""


@njit(cache=True)  # a call, not inlined: no reference counting of its arrays
def leader_terms(t, lead, k, look_t, lt):
    """Every robot's leader terms at time ``t``, written into ``lt (n, 6 + 2 K)``.

    Row i: reference x, y; cos, sin of the x-argument ``w0 t + phase``; the leader velocity
    (x, y); then the look-ahead points (x, y) at ``t + look_t[kk]``. ``lead`` is ``(E, 7, n)``
    (world ``k``'s rows as in :func:`env_step_kernel`). These are ten of a robot's fifteen
    sin/cos per step and depend on nothing but ``t`` and ``lead[k]``: :func:`batch_step`
    computes them once for consecutive worlds whose ``t`` and ``lead`` are the same bits.
    """
    n = lead.shape[2]
    for i in range(n):
        w0, ph, ax, ay, ratio, cx, cy = (
            lead[k, 0, i],
            lead[k, 1, i],
            lead[k, 2, i],
            lead[k, 3, i],
            lead[k, 4, i],
            lead[k, 5, i],
            lead[k, 6, i],
        )
        a1 = w0 * t + ph
        a2 = ratio * w0 * t + ph
        c1 = math.cos(a1)
        s1 = math.sin(a1)
        c2 = math.cos(a2)
        s2 = math.sin(a2)
        lt[i, 0] = cx + ax * c1
        lt[i, 1] = cy + ay * s2
        lt[i, 2] = c1
        lt[i, 3] = s1
        lt[i, 4] = -ax * w0 * s1
        lt[i, 5] = ay * ratio * w0 * c2
        p = LEADER_COLS
        for kk in range(look_t.shape[0]):
            tk = t + look_t[kk]
            lt[i, p] = cx + ax * math.cos(w0 * tk + ph)
            lt[i, p + 1] = cy + ay * math.sin(ratio * w0 * tk + ph)
            p += 2


@njit(cache=True, inline="always")
def _write_robot(obs, k, i, p, pose, j, x, y, trig, vel):
    """Write other robot ``j``'s six values into robot ``i``'s observation of world ``k`` at ``p``.

    Relative position, heading (cos, sin) and velocity, as in both robot layouts of
    :func:`batch_step` (agent order and nearest-K slots).
    """
    obs[k, i, p] = pose[k, j, 0] - x
    obs[k, i, p + _U(1)] = pose[k, j, 1] - y
    obs[k, i, p + _U(2)] = trig[j, 0]
    obs[k, i, p + _U(3)] = trig[j, 1]
    obs[k, i, p + _U(4)] = vel[j, 0] * trig[j, 0]
    obs[k, i, p + _U(5)] = vel[j, 0] * trig[j, 1]


@njit(cache=True, inline="always")
def _same_leaders(k, prev, t_bits, lead_bits):
    """World ``k`` has the time and leader phases of world ``prev``, bit for bit.

    Only the phase row (1) is compared: the other leader rows are the scenario's, the same in
    every world (a precondition of :func:`batch_step`).
    """
    if t_bits[k] != t_bits[prev]:
        return False
    for i in range(lead_bits.shape[2]):
        if lead_bits[k, 1, i] != lead_bits[prev, 1, i]:
            return False
    return True


@njit(cache=True, inline="always")
def batch_step(
    idx,
    do_step,
    req,
    t_all,
    t_bits,
    lead,
    lead_bits,
    look_t,
    moving,
    motion,
    obs_c0,
    obs_v0,
    obs_r,
    robot,
    weights,
    n_obs_slots,
    n_robot_slots,
    pose,
    wheels,
    obs,
    rew,
    pose_out,
    ref,
    wheels_out,
    excess,
    terms,
    scal,
    hits,
    contacts,
):
    """Advance (if ``do_step``) and observe the worlds ``idx``, writing their rows in place.

    The single definition of a step: :func:`env_step_kernel` (one world) and
    :func:`vec_step_kernel` (a batch of worlds) both run it, so they cannot
    disagree. The loop over the worlds is in here, with the step written out in its body (no
    array-argument call per world: each would cost numba's reference counting per array).
    Two things are computed once for a run of consecutive worlds that share their inputs bit
    for bit (a deterministic function of the same bits gives the same bits): the leader terms
    (:func:`leader_terms`, shared by worlds at the same time with the same phases) and the
    states of moving obstacles (shared by worlds at the same time).

    Args:
        idx: ``(J,)`` int64 indices of the worlds to process; the other rows are left as they are.
        do_step: integrate one step (False at reset: only observe; wheels and velocities 0).
        req: ``(E, n, 2)`` requested wheel speeds (read only if ``do_step``).
        t_all: ``(E,)`` time of each world after the step [s].
        t_bits: ``t_all`` viewed as int64 (the bits compared).
        lead: ``(E, 7, n)`` leader rows per world (rows of :func:`env_step_kernel`); only the
            phases (row 1) may differ between worlds.
        lead_bits: ``lead`` viewed as int64.
        look_t: ``(K,)`` look-ahead offsets [s].
        moving: the obstacles move: their state at each world's time is computed from
            ``motion`` (else ``obs_c0``, ``obs_v0`` are used as they are).
        motion: ``(kind, start, v, travel, path)`` of :func:`obstacle_state_kernel`.
        obs_c0: ``(m, 2)`` obstacle centres when they do not move.
        obs_v0: ``(m, 2)`` obstacle velocities when they do not move.
        obs_r: ``(m,)`` obstacle radii.
        robot: ``[wheel_base, radius, vmax, omax, dt, safety_distance, obstacle_margin]``.
        weights: ``[tracking, effort, proximity, collision]``.
        n_obs_slots: obstacles in the observation.
        n_robot_slots: other robots in the observation, nearest first, 7 values per slot
            (with the present flag); -1: every other robot in agent order, 6 values each
            (``Scenario.n_robot_obs = None``).
        pose: ``(E, n, 3)`` state, updated in place.
        wheels: ``(E, n, 2)`` state, the applied wheels (set to 0 when not ``do_step``).
        obs: ``(E, n, obs_size)`` float32 observations.
        rew: ``(E, n)`` rewards, minus the left-to-right sum of the four terms.
        pose_out: ``(E, n, 3)`` a copy of the new poses.
        ref: ``(E, n, 2)`` leader points.
        wheels_out: ``(E, n, 2)`` a copy of the applied wheels.
        excess: ``(2, E, n)`` wheel and omega excess.
        terms: ``(4, E, n)`` weighted tracking, effort, proximity, collision terms.
        scal: ``(3, E, n)`` tracking error, nearest robot distance, min obstacle clearance.
        hits: ``(2, E, n)`` bool robot and obstacle contacts.
        contacts: ``(E,)`` bool, a robot of the world is in contact.

    Every element of the rows ``idx`` of the outputs (``obs`` to ``contacts``) is written.
    """
    n_worlds = pose.shape[0]
    n = pose.shape[1]
    m = obs_r.shape[0]
    d = obs.shape[2]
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
    lt = np.empty((n, LEADER_COLS + 2 * k_look))
    vel = np.empty((n, 2))
    trig = np.empty((n, 2))
    clr = np.empty(m)
    order = np.empty(m, dtype=np.int64)
    rd = np.empty(max(n - 1, 0))  # distances to the other robots, in agent order
    rorder = np.empty(max(n - 1, 0), dtype=np.int64)
    slots_on = n_robot_slots >= 0
    obs_c = obs_c0
    obs_v = obs_v0
    if moving:  # written below: not the caller's arrays
        obs_c = obs_c0.copy()
        obs_v = obs_v0.copy()
    lead_of = -1  # the world whose leader terms are in lt
    obst_of = -1  # the world whose obstacle states are in obs_c, obs_v
    for j in range(idx.shape[0]):
        k = idx[j]
        if k < 0 or k >= n_worlds:  # also tells the compiler k >= 0 (no wraparound code)
            raise IndexError("batch_step: world index out of range")
        t = t_all[k]
        if lead_of < 0 or not _same_leaders(k, lead_of, t_bits, lead_bits):
            leader_terms(t, lead, k, look_t, lt)
            lead_of = k
        if moving and (obst_of < 0 or t_bits[k] != t_bits[obst_of]):
            obstacle_state_one(
                t, motion[0], motion[1], motion[2], motion[3], motion[4], obs_c, obs_v
            )
            obst_of = k
        for i in range(n):
            if do_step:
                cr, cl, wex, oex = saturate_one(req[k, i, 0], req[k, i, 1], b, vmax, omax)
                v = 0.5 * (cr + cl)
                om = (cr - cl) / b
                x, y, th = integrate_one(pose[k, i, 0], pose[k, i, 1], pose[k, i, 2], v, om, dt)
            else:
                cr = 0.0
                cl = 0.0
                wex = 0.0
                oex = 0.0
                v = 0.0
                om = 0.0
                x = pose[k, i, 0]
                y = pose[k, i, 1]
                th = pose[k, i, 2]
            wheels[k, i, 0] = cr
            wheels[k, i, 1] = cl
            wheels_out[k, i, 0] = cr
            wheels_out[k, i, 1] = cl
            excess[0, k, i] = wex
            excess[1, k, i] = oex
            vel[i, 0] = v
            vel[i, 1] = om
            pose[k, i, 0] = x
            pose[k, i, 1] = y
            pose[k, i, 2] = th
            pose_out[k, i, 0] = x
            pose_out[k, i, 1] = y
            pose_out[k, i, 2] = th
            trig[i, 0] = math.cos(th)
            trig[i, 1] = math.sin(th)
        contact = False
        for i in range(n):
            x = pose[k, i, 0]
            y = pose[k, i, 1]
            rx = lt[i, 0]
            ry = lt[i, 1]
            ref[k, i, 0] = rx
            ref[k, i, 1] = ry
            ex = rx - x
            ey = ry - y
            err2 = ex * ex + ey * ey
            # nearest robot
            dmin = np.inf
            jj = 0
            for j in range(n):
                if j != i:
                    dx = pose[k, j, 0] - x
                    dy = pose[k, j, 1] - y
                    dd = math.sqrt(dx * dx + dy * dy)
                    if slots_on:
                        rd[jj] = dd
                        jj += 1
                    if dd < dmin:
                        dmin = dd
            # obstacles
            cmin = np.inf
            prox_obs = 0.0
            for q in range(m):
                dx = obs_c[q, 0] - x
                dy = obs_c[q, 1] - y
                clr[q] = math.sqrt(dx * dx + dy * dy) - obs_r[q]  # centre distance - radius
                c = clr[q] - rad
                if c < cmin:
                    cmin = c
                if c < margin:
                    prox_obs += (margin - c) ** 2
            robot_hit = dmin < 2.0 * rad
            obst_hit = cmin < 0.0
            # observation
            wheel_r = wheels[k, i, 0]
            wheel_l = wheels[k, i, 1]
            obs[k, i, 0] = x
            obs[k, i, 1] = y
            obs[k, i, 2] = trig[i, 0]
            obs[k, i, 3] = trig[i, 1]
            obs[k, i, 4] = vel[i, 0]
            obs[k, i, 5] = vel[i, 1]
            obs[k, i, 6] = t
            obs[k, i, 7] = lt[i, 2]
            obs[k, i, 8] = lt[i, 3]
            obs[k, i, 9] = ex
            obs[k, i, 10] = ey
            obs[k, i, 11] = lt[i, 4]
            obs[k, i, 12] = lt[i, 5]
            p = _U(13)  # unsigned offsets: no negative-index wraparound code
            for kk in range(k_look):
                obs[k, i, p] = lt[i, LEADER_COLS + 2 * kk] - x
                obs[k, i, p + _U(1)] = lt[i, LEADER_COLS + 2 * kk + 1] - y
                p += _U(2)
            if n_robot_slots < 0:  # every other robot, in agent order
                for j in range(n):
                    if j != i:
                        _write_robot(obs, k, i, p, pose, j, x, y, trig, vel)
                        p += _U(6)
            else:  # the nearest ones by centre distance (stable: ties in agent order)
                n_rs = min(n_robot_slots, n - 1)
                if n_rs > 0:
                    if n - 1 <= _SMALL_SORT:
                        _insertion_argsort(rd, rorder)
                    else:
                        rorder[:] = np.argsort(rd, kind="mergesort")
                for s in range(n_rs):
                    jo = rorder[s]  # index among the others: skip i
                    if jo >= i:
                        jo += 1
                    _write_robot(obs, k, i, p, pose, _U(jo), x, y, trig, vel)
                    obs[k, i, p + _U(6)] = 1.0
                    p += _U(7)
                for _ in range(7 * (n_robot_slots - n_rs)):  # the empty robot slots
                    obs[k, i, p] = 0.0
                    p += _U(1)
            # nearest obstacles by clearance (selection; m is small)
            n_slots = min(n_obs_slots, m)
            if n_slots > 0:
                if m <= _SMALL_SORT:
                    _insertion_argsort(clr, order)
                else:
                    order[:] = np.argsort(clr)
                for s in range(n_slots):
                    q = _U(order[s])  # in [0, m): unsigned, no wraparound code
                    obs[k, i, p] = obs_c[q, 0] - x
                    obs[k, i, p + _U(1)] = obs_c[q, 1] - y
                    obs[k, i, p + _U(2)] = obs_v[q, 0]
                    obs[k, i, p + _U(3)] = obs_v[q, 1]
                    obs[k, i, p + _U(4)] = obs_r[q]
                    obs[k, i, p + _U(5)] = 1.0
                    p += _U(6)
            for q in range(int(p), d):  # the empty obstacle slots
                obs[k, i, q] = 0.0
            # reward terms
            prox = prox_obs
            if dmin < safety:
                prox += (safety - dmin) ** 2
            t0 = weights[0] * err2
            t1 = weights[1] * (wheel_r**2 + wheel_l**2)
            t2 = weights[2] * prox
            t3 = weights[3] * (1.0 if (robot_hit or obst_hit) else 0.0)
            terms[0, k, i] = t0
            terms[1, k, i] = t1
            terms[2, k, i] = t2
            terms[3, k, i] = t3
            rew[k, i] = -(t0 + t1 + t2 + t3)
            scal[0, k, i] = math.sqrt(err2)
            scal[1, k, i] = dmin
            scal[2, k, i] = cmin
            hits[0, k, i] = robot_hit
            hits[1, k, i] = obst_hit
            contact = contact or robot_hit or obst_hit
        contacts[k] = contact


@njit(cache=True)
def env_step_kernel(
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
    n_robot_slots,
    obs_size,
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
        n_robot_slots: other robots in the observation (-1: all, see :func:`batch_step`).
        obs_size: observation length.

    Returns:
        new pose ``(n, 3)``, applied wheels ``(n, 2)``, excess ``(n, 2)`` (wheel, omega),
        obs ``(n, obs_size)`` float32, weighted reward terms ``(n, 4)``, scalars ``(n, 5)``
        (tracking error, nearest robot distance, min obstacle clearance, robot contact,
        obstacle contact) and the leader points ``(n, 2)``.
    """
    n = pose.shape[0]
    p3 = np.empty((1, n, 3))
    r3 = np.empty((1, n, 2))
    lead3 = np.empty((1, lead.shape[0], n))
    for i in range(n):
        p3[0, i, 0] = pose[i, 0]
        p3[0, i, 1] = pose[i, 1]
        p3[0, i, 2] = pose[i, 2]
        if do_step:
            r3[0, i, 0] = req[i, 0]
            r3[0, i, 1] = req[i, 1]
        for r in range(lead.shape[0]):
            lead3[0, r, i] = lead[r, i]
    t1 = np.full(1, t)
    idx = np.zeros(1, dtype=np.int64)
    no_motion = (idx, obs_c, obs_v, obs_r, obs_c)  # typed placeholders: nothing moves here
    wheels = np.empty((1, n, 2))
    obs = np.empty((1, n, obs_size), dtype=np.float32)
    rew = np.empty((1, n))
    ref = np.empty((1, n, 2))
    excess = np.empty((2, 1, n))
    terms = np.empty((4, 1, n))
    scal = np.empty((3, 1, n))
    hits = np.empty((2, 1, n), dtype=np.bool_)
    contacts = np.empty(1, dtype=np.bool_)
    batch_step(
        idx,
        do_step,
        r3,
        t1,
        t1.view(np.int64),
        lead3,
        lead3.view(np.int64),
        look_t,
        False,
        no_motion,
        obs_c,
        obs_v,
        obs_r,
        robot,
        weights,
        n_obs_slots,
        n_robot_slots,
        p3,
        wheels,
        obs,
        rew,
        p3,  # pose_out: the same values as the state (the env copies what it hands out)
        ref,
        wheels,
        excess,
        terms,
        scal,
        hits,
        contacts,
    )
    scal5 = np.empty((n, 5))
    for i in range(n):
        scal5[i, 0] = scal[0, 0, i]
        scal5[i, 1] = scal[1, 0, i]
        scal5[i, 2] = scal[2, 0, i]
        scal5[i, 3] = 1.0 if hits[0, 0, i] else 0.0
        scal5[i, 4] = 1.0 if hits[1, 0, i] else 0.0
    return p3[0], wheels[0], excess[:, 0, :].T, obs[0], terms[:, 0, :].T, scal5, ref[0]


@njit(cache=True)
def vec_step_kernel(  # noqa: D417 (the arguments are batch_step's)
    idx,
    do_step,
    req,
    t,
    t_bits,
    lead,
    lead_bits,
    look_t,
    moving,
    motion,
    obs_c0,
    obs_v0,
    obs_r,
    robot,
    weights,
    n_obs_slots,
    n_robot_slots,
    pose,
    wheels,
    obs,
    rew,
    pose_out,
    ref,
    wheels_out,
    excess,
    terms,
    scal,
    hits,
    contact,
):
    """:func:`batch_step` compiled for the batched env (arguments as there; ``t`` is ``t_all``).

    Called by :class:`robotenv.vector.VectorRobotEnv` once per step for all its worlds, and at
    an automatic reset for the worlds that ended.
    """
    batch_step(
        idx,
        do_step,
        req,
        t,
        t_bits,
        lead,
        lead_bits,
        look_t,
        moving,
        motion,
        obs_c0,
        obs_v0,
        obs_r,
        robot,
        weights,
        n_obs_slots,
        n_robot_slots,
        pose,
        wheels,
        obs,
        rew,
        pose_out,
        ref,
        wheels_out,
        excess,
        terms,
        scal,
        hits,
        contact,
    )


@njit(cache=True, parallel=True)
def vec_step_kernel_threaded(  # noqa: D417 (the other arguments are batch_step's)
    n_chunks,
    idx,
    do_step,
    req,
    t,
    t_bits,
    lead,
    lead_bits,
    look_t,
    moving,
    motion,
    obs_c0,
    obs_v0,
    obs_r,
    robot,
    weights,
    n_obs_slots,
    n_robot_slots,
    pose,
    wheels,
    obs,
    rew,
    pose_out,
    ref,
    wheels_out,
    excess,
    terms,
    scal,
    hits,
    contact,
):
    """:func:`vec_step_kernel` on ``n_chunks`` consecutive slices of ``idx``, in numba threads.

    Each slice is one :func:`vec_step_kernel` call (the same compiled step), so every world's
    rows get the same bits as in one serial call: the worlds are independent and what
    :func:`batch_step` shares between consecutive worlds is a deterministic function of the
    same input bits. The slices write disjoint rows.
    """
    n_worlds = pose.shape[0]
    n_idx = idx.shape[0]
    for j in range(n_idx):  # checked here: the threads must not raise
        if idx[j] < 0 or idx[j] >= n_worlds:
            raise IndexError("vec_step_kernel_threaded: world index out of range")
    for c in prange(n_chunks):
        lo = c * n_idx // n_chunks
        hi = (c + 1) * n_idx // n_chunks
        if hi > lo:
            vec_step_kernel(
                idx[lo:hi],
                do_step,
                req,
                t,
                t_bits,
                lead,
                lead_bits,
                look_t,
                moving,
                motion,
                obs_c0,
                obs_v0,
                obs_r,
                robot,
                weights,
                n_obs_slots,
                n_robot_slots,
                pose,
                wheels,
                obs,
                rew,
                pose_out,
                ref,
                wheels_out,
                excess,
                terms,
                scal,
                hits,
                contact,
            )


@njit(cache=True)  # a call, not inlined: no reference counting of its arrays
def obstacle_state_one(t, kind, start, v, travel, path, pos, vel):
    """Write the obstacle centres ``pos (m, 2)`` and velocities ``vel (m, 2)`` at time ``t``.

    The one compiled definition of :meth:`robotenv.obstacles.ObstacleMotion.states` at a
    scalar time, shared by :func:`obstacle_state_kernel` (the env) and the batched kernel of
    :func:`vec_step_kernel`; arguments as in :func:`obstacle_state_kernel`.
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
