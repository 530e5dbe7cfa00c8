"""Numba kernels of the NMPC problem: rollout twin, repair, costs and a fused PSO solve.

Everything here works on plain arrays so that it compiles with ``numba.njit(cache=True)``; the
readable, documented API is :mod:`agents.mpc.problem`. Three layers:

1. :func:`rollout` -- a compiled twin of :func:`robotenv.dynamics.rollout` (the tests prove the
   two equal to 1e-9). It integrates the exact unicycle arc like the env, but rotates the heading
   with cos/sin recurrences instead of calling trigonometric functions every step: per block of
   constant wheel speeds it needs one ``sin``/``cos`` pair of ``omega dt / 2`` (a short
   polynomial, since ``|omega dt / 2| <= 0.25`` after repair), then every step costs a handful
   of multiplications.
2. :func:`repair_pair` / :func:`repair` -- the projection of :func:`robotenv.dynamics.saturate`
   (clip the wheels, then clip ``omega`` at constant ``v``), written with the same floating-point
   operations so the result is bit-identical.
3. :func:`evaluate` -- objectives ``F`` and hard-constraint violations ``G`` for a batch of
   candidate plans of ``B`` sub-problems (the generic optimizers call this through
   :meth:`agents.mpc.problem.NMPCProblem.evaluate`), and the fused solvers :func:`pso_fused`
   and :func:`mopso_fused`: the iterations of :mod:`agents.optim` 's PSO and MOPSO with that
   evaluation in one compiled loop.

Why fused solvers: a solve of PSO-NMPC must take well under 0.2 ms per robot. The generic
optimizers call back into Python once per iteration (the random draw, the step kernel, the
repair hook, the objective's own dispatch), a few microseconds each, which at ten iterations
is a large share of the budget. The fused loops call the optimizers' *own* compiled step kernels
(``agents.optim._kernels.pso_step`` / ``mopso_step``) -- the same algorithm, not a copy -- with
the swarm initialised by the optimizers' own Python code and the random words they would draw,
so the tests can require the same result as the generic optimizer to the last bit.

Layout conventions (all float64 unless noted):

* ``x0 (n, 3)`` current poses of all robots; ``ref (n, N, 4)`` each robot's reference
  position and direction of motion (x, y, cos, sin) after steps ``1..N``; ``u_prev (n, 2)``
  wheels applied in the last env step; ``fixed (B, n, N, 2)`` predicted positions of robots
  that a sub-problem does not control, as sub-problem ``b`` sees them (the same for every
  ``b`` unless the robots' information differs: delays, drops, noise); ``pair (n, n, 3)``
  for robot ``i`` against robot ``j``: the weight of its soft proximity and right-hand terms
  (1 or 0: the coordination), the range of its right-hand rule [m] (at least the soft
  distance) and the side it keeps (+1 right, -1 left: ``NMPCProblem.sides``).
* ``ctrl (B, C)`` int64: sub-problem ``b`` controls robots ``ctrl[b, 0..C-1]``; its decision
  vector is ``[robot c][block k][v_r, v_l]`` of length ``D = C * n_blocks * 2``.
* ``blk (N,)`` int64: the block of each horizon step (move blocking; ``arange(N)`` without).
* ``obst (M, N, 3)`` or ``(M, N, 3 + n)``: obstacle centre x, y after steps ``1..N``
  (predicted: obstacles may move) and contact radius (obstacle radius + robot radius); the
  optional columns ``3 + i`` hold robot ``i``'s soft zone beyond the contact radius [m] at that
  step (at most ``prm[P_R_OBS]``, which applies to every robot without them).
* ``prm``: the packed parameters, indices ``P_*`` below (see :meth:`NMPCProblem.packed`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from agents.optim import _kernels as opt
from robotenv._numba import ensure_cache_dir

ensure_cache_dir(__file__, depends=[opt.__file__])  # before the first @njit(cache=True)

# Fast-math flags that are safe here: no NaN/inf assumptions ("nnan", "ninf" are left out so a
# non-finite value still propagates and is caught by the fallback), only reassociation,
# contraction, reciprocal approximation and signed-zero freedom.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

# --- packed parameter indices ---------------------------------------------------------------
P_WHEEL_BASE = 0
P_DT = 1
P_VMAX = 2
P_OMAX = 3
P_Q = 4  # tracking weight per step
P_QN = 5  # terminal tracking weight
P_R = 6  # effort weight
P_RD = 7  # rate weight
P_W_OBS = 8  # soft obstacle intrusion weight
P_R_OBS = 9  # soft obstacle zone beyond contact radius [m] (margin + buffer)
P_H_OBS = 10  # hard obstacle zone beyond contact radius [m] (margin)
P_W_PROX = 11  # soft robot proximity weight
P_D_PROX = 12  # soft robot distance [m] (safety + buffer)
P_D_HARD = 13  # hard robot distance [m] (safety)
P_W_SIDE = 14  # right-hand rule weight
P_SIDE_RANGE = 15  # right-hand rule range [m] (symmetric pairs; per pair: ``pair``)
P_W_HARD = 16  # penalty per metre of hard violation (PSO scalarization)
P_W_HEAD = 17  # heading alignment weight
P_HEAD_LOOK = 18  # look-ahead of the heading's line-of-sight target [m] (0: the leader's heading)
P_HEAD_GATE = 19  # tracking error [m] at which the heading weight has halved (0: no gate)
P_PAIR_SHRINK = 20  # fraction of the soft buffer a pair gives up where its references are closer
N_PRM = 21

REACH_MARGIN = 1e-6
"""Slack [m] of the travel bound that skips far obstacles and robot pairs (rounding: ~1e-15)."""



# --- dynamics twin -----------------------------------------------------------------------------
@njit(cache=True, fastmath=FASTMATH)
def sincos_half(h):
    """``(sin h, cos h, sin(h) / h)`` with a polynomial for the small angles of one step."""
    if abs(h) < 0.3:
        h2 = h * h
        # Taylor series to h^11 / h^12: error < 1e-13 for |h| < 0.3
        s_over = 1.0 - h2 / 6.0 * (
            1.0 - h2 / 20.0 * (1.0 - h2 / 42.0 * (1.0 - h2 / 72.0 * (1.0 - h2 / 110.0)))
        )
        c5 = 1.0 - h2 / 90.0 * (1.0 - h2 / 132.0)
        c = 1.0 - h2 / 2.0 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0 * c5)))
        return h * s_over, c, s_over
    s = math.sin(h)
    return s, math.cos(h), s / h


@njit(cache=True, fastmath=FASTMATH)
def rollout_one(x0, wheels, wheel_base, dt, out):
    """Poses after each step of ``wheels (N, 2)`` from ``x0 (3,)`` into ``out (N, 3)``."""
    n = wheels.shape[0]
    c = math.cos(x0[2])
    s = math.sin(x0[2])
    x = x0[0]
    y = x0[1]
    th = x0[2]
    for k in range(n):
        v = 0.5 * (wheels[k, 0] + wheels[k, 1])
        om = (wheels[k, 0] - wheels[k, 1]) / wheel_base
        h = 0.5 * om * dt
        sh, ch, sinc = sincos_half(h)
        chord = v * dt * sinc
        cm = c * ch - s * sh
        sm = s * ch + c * sh
        x += chord * cm
        y += chord * sm
        # rotate by 2h: cos 2h = 1 - 2 sin^2 h, sin 2h = 2 sin h cos h
        c2 = 1.0 - 2.0 * sh * sh
        s2 = 2.0 * sh * ch
        c, s = c * c2 - s * s2, s * c2 + c * s2
        th += 2.0 * h
        out[k, 0] = x
        out[k, 1] = y
        out[k, 2] = th


@njit(cache=True)
def rollout(state, wheels, wheel_base, dt):
    """Twin of :func:`robotenv.dynamics.rollout` for ``state (B, 3)``, ``wheels (B, N, 2)``."""
    b, n = wheels.shape[0], wheels.shape[1]
    out = np.empty((b, n, 3))
    for i in range(b):
        rollout_one(state[i], wheels[i], wheel_base, dt, out[i])
    return out


# --- repair ----------------------------------------------------------------------------------
@njit(cache=True)
def repair_pair(vr, vl, wheel_base, vmax, omax):
    """Project one wheel pair exactly like :func:`robotenv.dynamics.saturate` (same float ops)."""
    if vr > vmax:
        vr = vmax
    elif vr < -vmax:
        vr = -vmax
    if vl > vmax:
        vl = vmax
    elif vl < -vmax:
        vl = -vmax
    om = (vr - vl) / wheel_base
    if om > omax or om < -omax:
        v = 0.5 * (vr + vl)
        oc = omax if om > omax else -omax
        half = 0.5 * wheel_base * oc
        return v + half, v - half
    return vr, vl


@njit(cache=True)
def repair(X, wheel_base, vmax, omax):
    """Project every consecutive (v_r, v_l) pair of ``X (..., 2k)`` in place (flattened view)."""
    flat = X.reshape(-1)
    for m in range(0, flat.shape[0], 2):
        a, b = repair_pair(flat[m], flat[m + 1], wheel_base, vmax, omax)
        flat[m] = a
        flat[m + 1] = b


@njit(cache=True)
def safe_actions(wheels, wheel_base, vmax, omax, out):
    """Float32 actions ``out (n, 2)`` from ``wheels (n, 2)`` inside the limits after casting.

    Non-finite values become 0 and each pair is repaired; if the float32 values still break a
    limit in float64 arithmetic (rounding), both wheels are scaled down by a few float32 ulps,
    which shrinks ``|v_r|``, ``|v_l|`` and ``|omega|`` together, until they hold.
    """
    for i in range(wheels.shape[0]):
        r = wheels[i, 0]
        left = wheels[i, 1]
        if not (np.isfinite(r) and np.isfinite(left)):
            r = 0.0
            left = 0.0
        r, left = repair_pair(r, left, wheel_base, vmax, omax)
        r32 = np.float32(r)
        l32 = np.float32(left)
        for attempt in range(40):
            fr = np.float64(r32)
            fl = np.float64(l32)
            if abs(fr) <= vmax and abs(fl) <= vmax and abs((fr - fl) / wheel_base) <= omax:
                break
            f = 1.0 - 1e-7 * 2.0**attempt
            r32 = np.float32(r * f)
            l32 = np.float32(left * f)
        out[i, 0] = r32
        out[i, 1] = l32


# --- cost --------------------------------------------------------------------------------------
# The loops over candidates live inside these functions: a numba call with a dozen array
# arguments costs ~150 ns (argument explosion and reference counting), more than a whole
# rollout, so it is paid once per swarm and not once per candidate.


@njit(cache=True, fastmath=FASTMATH)
def _eval_swarm(
    X, b, ctrl, x0, cs0, ref, u_prev, fixed, pair, obst, blk, nblk, prm, pos, F, G
):
    """Objectives ``F[p, c]`` and hard violations ``G[p, c]`` of candidates ``X (P, D)``.

    ``X`` are decision vectors of sub-problem ``b``; ``pos (P, C, N, 2)`` is scratch for the
    candidates' positions and ``cs0 (n, 2)`` holds the cos/sin of the current headings.

    Terms that are zero for a physical reason are skipped, not computed: a candidate's robot
    stays within ``reach = dt * sum_k |v_k|`` of its current position (every step's chord is at
    most ``|v| dt``), so an obstacle whose predicted centre stays farther than ``reach`` plus its
    soft zone from that position never enters the ``d2 < rs^2`` branch; the same bound skips far
    robot pairs in :func:`_pair_costs`. A skipped term would have added exactly 0.0, so the
    results are bit-identical (the bound keeps a margin of :data:`REACH_MARGIN`).
    """
    P = X.shape[0]
    C = ctrl.shape[1]
    N = blk.shape[0]
    n = x0.shape[0]
    M = obst.shape[0]
    wb = prm[P_WHEEL_BASE]
    dt = prm[P_DT]
    q = prm[P_Q]
    qn = prm[P_QN]
    r_u = prm[P_R]
    r_du = prm[P_RD]
    w_obs = prm[P_W_OBS]
    r_obs = prm[P_R_OBS]
    h_obs = prm[P_H_OBS]
    w_head = prm[P_W_HEAD]
    look = prm[P_HEAD_LOOK]
    gate = prm[P_HEAD_GATE]
    per_robot = obst.shape[2] > 3  # a soft zone per robot and step (NMPCProblem.hug)
    reach = np.empty((P, C))
    near = np.empty(M, dtype=np.int64)
    # closest approach of each obstacle's predicted centre to each controlled robot's position
    dmin = np.empty((C, M))
    for c in range(C):
        i = ctrl[b, c]
        for m in range(M):
            best = np.inf
            for k in range(N):
                dx = obst[m, k, 0] - x0[i, 0]
                dy = obst[m, k, 1] - x0[i, 1]
                d = math.sqrt(dx * dx + dy * dy) - obst[m, k, 2]
                if d < best:
                    best = d
            dmin[c, m] = best
    for p in range(P):
        for c in range(C):
            i = ctrl[b, c]
            base = c * nblk * 2
            travel = 0.0
            for k in range(N):
                bk = blk[k]
                travel += abs(X[p, base + 2 * bk] + X[p, base + 2 * bk + 1])
            rch = 0.5 * dt * travel * (1.0 + 1e-9) + REACH_MARGIN
            reach[p, c] = rch
            n_near = 0
            for m in range(M):
                if dmin[c, m] - rch < r_obs:
                    near[n_near] = m
                    n_near += 1
            x = x0[i, 0]
            y = x0[i, 1]
            cc = cs0[i, 0]
            ss = cs0[i, 1]
            track = 0.0
            eff = 0.0
            rate = 0.0
            obs = 0.0
            hard = 0.0
            head = 0.0
            w_hi = w_head
            if gate > 0.0:
                # the heading acts near the reference only: weight / (1 + (e / gate)^2) with
                # e the current tracking error (against the first reference of the horizon)
                gx = (x - ref[i, 0, 0]) / gate
                gy = (y - ref[i, 0, 1]) / gate
                w_hi = w_head / (1.0 + gx * gx + gy * gy)
            pr = u_prev[i, 0]
            pl = u_prev[i, 1]
            cur = -1
            vr = 0.0
            vl = 0.0
            chord = 0.0
            ch = 1.0
            sh = 0.0
            c2 = 1.0
            s2 = 0.0
            for k in range(N):
                bk = blk[k]
                if bk != cur:
                    cur = bk
                    vr = X[p, base + 2 * bk]
                    vl = X[p, base + 2 * bk + 1]
                    v = 0.5 * (vr + vl)
                    om = (vr - vl) / wb
                    h = 0.5 * om * dt
                    sh, ch, sinc = sincos_half(h)
                    chord = v * dt * sinc
                    c2 = 1.0 - 2.0 * sh * sh
                    s2 = 2.0 * sh * ch
                dr = vr - pr
                dl = vl - pl
                rate += dr * dr + dl * dl
                eff += vr * vr + vl * vl
                pr = vr
                pl = vl
                x += chord * (cc * ch - ss * sh)
                y += chord * (ss * ch + cc * sh)
                cc, ss = cc * c2 - ss * s2, ss * c2 + cc * s2
                pos[p, c, k, 0] = x
                pos[p, c, k, 1] = y
                ex = x - ref[i, k, 0]
                ey = y - ref[i, k, 1]
                if k == N - 1:
                    track += qn * (ex * ex + ey * ey)
                else:
                    track += q * (ex * ex + ey * ey)
                hx = ref[i, k, 2]
                hy = ref[i, k, 3]
                if look > 0.0:
                    # line of sight: the path direction turned towards the path by
                    # atan(lat / look), lat the reference's offset to the robot's left
                    lat = ex * hy - ey * hx
                    inv = 1.0 / math.sqrt(look * look + lat * lat)
                    hx, hy = (look * hx - lat * hy) * inv, (look * hy + lat * hx) * inv
                head += 1.0 - (cc * hx + ss * hy)
                for a in range(n_near):
                    m = near[a]
                    dx = x - obst[m, k, 0]
                    dy = y - obst[m, k, 1]
                    d2 = dx * dx + dy * dy
                    rs = obst[m, k, 2] + (obst[m, k, 3 + i] if per_robot else r_obs)
                    if d2 < rs * rs:
                        d = math.sqrt(d2)
                        e = rs - d
                        obs += e * e
                        rh = obst[m, k, 2] + h_obs
                        if d < rh:
                            hard += rh - d
            F[p, c] = track + w_hi * head + r_u * eff + r_du * rate + w_obs * obs
            G[p, c] = hard
    if n > 1:
        _pair_costs(b, ctrl, x0, ref, fixed, pair, prm, pos, reach, F, G)


@njit(cache=True, fastmath=FASTMATH)
def _pair_costs(b, ctrl, x0, ref, fixed, pair, prm, pos, reach, F, G):
    """Add robot-robot proximity, right-hand rule and hard distance terms to ``F`` and ``G``.

    The soft terms (proximity, right-hand rule) of robot ``i`` against ``j`` are scaled by
    ``pair[i, j, 0]``, the right-hand rule acts below ``pair[i, j, 1]`` and keeps the side
    ``pair[i, j, 2]`` (+1 right, -1 left, mirrored) (the coordination of
    :class:`agents.mpc.problem.NMPCProblem`); the hard distance violation counts for every pair.
    With ``prm[P_PAIR_SHRINK] > 0`` the soft distance of a step shrinks towards the hard one
    where the two references are closer than it (``MPCWeights.pair_shrink``).
    Every term needs ``d < pair[i, j, 1]``; a candidate whose pair cannot come that close (the
    start distance minus both robots' ``reach``, see :func:`_eval_swarm`) is skipped.
    """
    P = pos.shape[0]
    C = ctrl.shape[1]
    N = pos.shape[2]
    n = fixed.shape[1]
    w_prox = prm[P_W_PROX]
    d_prox = prm[P_D_PROX]
    d_hard = prm[P_D_HARD]
    w_side = prm[P_W_SIDE]
    shrink = prm[P_PAIR_SHRINK]
    buf = d_prox - d_hard
    for c in range(C):
        i = ctrl[b, c]
        for j in range(n):
            if j == i:
                continue
            soft = pair[i, j, 0]
            side_range = pair[i, j, 1]
            keep = pair[i, j, 2]
            r2 = side_range * side_range
            cj = -1
            for c2 in range(C):
                if ctrl[b, c2] == j:
                    cj = c2
            # closest approach of j's start (controlled) or predicted positions (fixed) to
            # i's current position
            if cj >= 0:
                dx = x0[j, 0] - x0[i, 0]
                dy = x0[j, 1] - x0[i, 1]
                start = math.sqrt(dx * dx + dy * dy)
            else:
                start = np.inf
                for k in range(N):
                    dx = fixed[b, j, k, 0] - x0[i, 0]
                    dy = fixed[b, j, k, 1] - x0[i, 1]
                    d = math.sqrt(dx * dx + dy * dy)
                    if d < start:
                        start = d
            for p in range(P):
                gap = start - reach[p, c]
                if cj >= 0:
                    gap -= reach[p, cj]
                if gap > side_range:
                    continue
                prox = 0.0
                side = 0.0
                hard = 0.0
                for k in range(N):
                    if cj >= 0:
                        jx = pos[p, cj, k, 0]
                        jy = pos[p, cj, k, 1]
                    else:
                        jx = fixed[b, j, k, 0]
                        jy = fixed[b, j, k, 1]
                    dx = jx - pos[p, c, k, 0]
                    dy = jy - pos[p, c, k, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < r2:
                        d = math.sqrt(d2)
                        if d < d_prox:
                            ds = d_prox
                            if shrink > 0.0:
                                # references closer than d_prox: keep only the margin they leave
                                gx = ref[j, k, 0] - ref[i, k, 0]
                                gy = ref[j, k, 1] - ref[i, k, 1]
                                g = math.sqrt(gx * gx + gy * gy)
                                if g < d_prox:
                                    ds = d_prox - shrink * min(d_prox - g, buf)
                            if d < ds:
                                e = ds - d
                                prox += e * e
                            if d < d_hard:
                                hard += d_hard - d
                        # right-hand rule (keep right of an oncoming robot), in the frame of
                        # the own reference direction -- not the own heading, which the robot
                        # could turn to dodge the term. A robot ahead whose leader comes the
                        # other way should be at least d_prox to the left (lat >= d_prox; to
                        # the right with keep = -1); the preference fades with distance and
                        # vanishes once it is beside or behind.
                        if w_side > 0.0 and soft > 0.0:
                            cc = ref[i, k, 2]
                            ss = ref[i, k, 3]
                            onc = -(cc * ref[j, k, 2] + ss * ref[j, k, 3])
                            lon = cc * dx + ss * dy
                            lat = keep * (-ss * dx + cc * dy)
                            if onc > 0.0 and lon > 0.0 and lat < d_prox:
                                e = (d_prox - lat) / d_prox
                                fade = 1.0 - d / side_range
                                side += fade * onc * (lon / (d + 1e-9)) * e * e
                F[p, c] += soft * (w_prox * prox + w_side * side)
                G[p, c] += hard


@njit(cache=True)
def _cos_sin(x0):
    n = x0.shape[0]
    cs = np.empty((n, 2))
    for i in range(n):
        cs[i, 0] = math.cos(x0[i, 2])
        cs[i, 1] = math.sin(x0[i, 2])
    return cs


@njit(cache=True)
def evaluate(X, ctrl, x0, ref, u_prev, fixed, pair, obst, blk, nblk, prm):
    """Objectives ``F (B, P, C)`` and violations ``G (B, P, C)`` of candidates ``X (B, P, D)``."""
    B, P = X.shape[0], X.shape[1]
    C = ctrl.shape[1]
    N = blk.shape[0]
    F = np.empty((B, P, C))
    G = np.empty((B, P, C))
    pos = np.empty((P, C, N, 2))
    cs0 = _cos_sin(x0)
    for b in range(B):
        _eval_swarm(X[b], b, ctrl, x0, cs0, ref, u_prev, fixed, pair, obst, blk, nblk, prm,
                    pos, F[b], G[b])
    return F, G


@njit(cache=True)
def _scalarize(Fb, Gb, w, w_hard, out):
    """``out[p] = sum_c w[c] (Fb[p, c] + w_hard Gb[p, c])``."""
    for p in range(Fb.shape[0]):
        tot = 0.0
        for c in range(Fb.shape[1]):
            tot += w[c] * (Fb[p, c] + w_hard * Gb[p, c])
        out[p] = tot


@njit(cache=True)
def evaluate_scalar(X, ctrl, x0, ref, u_prev, fixed, pair, obst, blk, nblk, prm, objw):
    """``F (B, P)``: the scalarised objective of :func:`pso_fused` (no repair)."""
    B, P = X.shape[0], X.shape[1]
    C = ctrl.shape[1]
    N = blk.shape[0]
    Fc = np.empty((P, C))
    Gc = np.empty((P, C))
    pos = np.empty((P, C, N, 2))
    F = np.empty((B, P))
    cs0 = _cos_sin(x0)
    for b in range(B):
        _eval_swarm(X[b], b, ctrl, x0, cs0, ref, u_prev, fixed, pair, obst, blk, nblk, prm,
                    pos, Fc, Gc)
        _scalarize(Fc, Gc, objw[b], prm[P_W_HARD], F[b])
    return F


# --- fused solvers -------------------------------------------------------------------------
@njit(cache=True)
def pso_fused(
    X, V, PX, PF, PG, GX, GF, GG, F, G, raw, R, inertia, c1, c2, vmax, lower, upper, bounce,
    ctrl, x0, ref, u_prev, fixed, pair, obst, blk, nblk, prm, objw,
):
    """:class:`agents.optim.PSO` 's iterations with the NMPC evaluation, in one compiled call.

    The swarm state (``X, V, PX, PF, PG, GX, GF, GG`` as in ``agents.optim.pso``) arrives
    initialised exactly as ``PSO.minimize`` initialises it; ``raw (T, n_raw)`` holds the random
    words ``PSO.minimize`` would draw at each of its ``T = len(inertia)`` iterations. Each
    iteration is the optimizer's own kernel ``agents.optim._kernels.pso_step`` followed by the
    repair and the scalarised NMPC objective (penalty form, so ``G`` stays zero), which makes
    the result identical to ``PSO.minimize`` on :class:`agents.mpc.swarm.ScalarNMPC`.
    """
    B, P = X.shape[0], X.shape[1]
    C = ctrl.shape[1]
    N = blk.shape[0]
    pos = np.empty((P, C, N, 2))
    Fc = np.empty((P, C))
    Gc = np.empty((P, C))
    cs0 = _cos_sin(x0)
    wb, vm, om, wh = prm[P_WHEEL_BASE], prm[P_VMAX], prm[P_OMAX], prm[P_W_HARD]
    T = inertia.shape[0]
    for t in range(T + 1):
        if t > 0:
            opt.pso_step(X, V, F, G, PX, PF, PG, GX, GF, GG, raw[t - 1], R, inertia[t - 1], c1,
                         c2, vmax, lower, upper, 0.0, bounce, True, True)
        repair(X, wb, vm, om)
        for b in range(B):
            _eval_swarm(X[b], b, ctrl, x0, cs0, ref, u_prev, fixed, pair, obst, blk, nblk,
                        prm, pos, Fc, Gc)
            _scalarize(Fc, Gc, objw[b], wh, F[b])
    opt.pso_step(X, V, F, G, PX, PF, PG, GX, GF, GG, raw[0], R, 0.0, c1, c2, vmax, lower,
                 upper, 0.0, bounce, True, False)


@njit(cache=True)
def _eval_multi(
    X, ctrl, x0, cs0, ref, u_prev, fixed, pair, obst, blk, nblk, prm, pos, Fc, Gc, F, G
):
    """Repair ``X (P, D)`` in place; per-robot objectives ``F (P, C)``, summed violation ``G``."""
    repair(X, prm[P_WHEEL_BASE], prm[P_VMAX], prm[P_OMAX])
    _eval_swarm(X, 0, ctrl, x0, cs0, ref, u_prev, fixed, pair, obst, blk, nblk, prm, pos, Fc, Gc)
    for p in range(X.shape[0]):
        g = 0.0
        for c in range(Fc.shape[1]):
            F[p, c] = Fc[p, c]
            g += Gc[p, c]
        G[p] = g


@njit(cache=True)
def mopso_fused(
    X, V, PX, PF, PG, RX, RFt, RG, rids, lo, hi, n_div, inflation, cap, raw, R, U, order,
    starts, counts, removed, code, newidx, leaders, w, c1, c2, vmax, lower, upper, mut, bounce,
    F, G, ctrl, x0, ref, u_prev, fixed, pair, obst, blk, nblk, prm,
):
    """:class:`agents.optim.MOPSO` 's iterations with the NMPC evaluation, in one compiled call.

    The arrays are ``MOPSO.minimize`` 's workspace, initialised as it initialises them;
    ``raw (T + 1, n_raw)`` holds the random words it would draw at each of its ``T + 1`` steps
    and ``mut (T + 1,)`` its mutation probabilities. Each step is the optimizer's own kernel
    ``agents.optim._kernels.mopso_step`` followed (while moving) by the repair and the NMPC
    evaluation of the centralized sub-problem: objectives per robot and the summed hard
    violation as constraint. Returns the repository size.
    """
    P = X.shape[0]
    C = ctrl.shape[1]
    N = blk.shape[0]
    pos = np.empty((P, C, N, 2))
    Fc = np.empty((P, C))
    Gc = np.empty((P, C))
    cs0 = _cos_sin(x0)
    _eval_multi(X, ctrl, x0, cs0, ref, u_prev, fixed, pair, obst, blk, nblk, prm, pos, Fc, Gc,
                F, G)
    T = mut.shape[0] - 1
    n_rep = 0
    for t in range(T + 1):
        move = t < T
        n_rep = opt.mopso_step(
            X, V, F, G, PX, PF, PG, RX, RFt, RG, rids, n_rep, lo, hi, n_div, inflation, cap,
            raw[t], R, U, order, starts, counts, removed, code, newidx, leaders,
            w, c1, c2, vmax, lower, upper, mut[t], move, bounce,
        )
        if move:
            _eval_multi(X, ctrl, x0, cs0, ref, u_prev, fixed, pair, obst, blk, nblk, prm, pos,
                        Fc, Gc, F, G)
    return n_rep


# --- cache coherence ---------------------------------------------------------------------------
def _flush_if_optim_changed() -> None:
    """Drop the cached fused solvers when ``agents/optim/_kernels.py`` has changed.

    Numba's on-disk cache is keyed by this file alone, but the fused solvers contain the
    compiled code of the optimizers' step kernels; after an edit there, the stale copies would
    keep running. A stamp of the optimizer kernels' source next to the cache decides.
    """
    import hashlib
    from pathlib import Path

    try:
        stamp = hashlib.sha256(Path(opt.__file__).read_bytes()).hexdigest()
        path = Path(pso_fused._cache._cache_path) / "agents_mpc_fused.optim-stamp"
        if not path.is_file() or path.read_text() != stamp:
            for fn in (pso_fused, mopso_fused):
                fn._cache.flush()
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(stamp)
    except (OSError, AttributeError):  # read-only tree or another numba layout: keep going
        pass


_flush_if_optim_changed()
