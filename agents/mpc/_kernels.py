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
   :meth:`agents.mpc.problem.NMPCProblem.evaluate`), and :func:`pso_solve`, the same global-best
   PSO as :mod:`agents.optim.pso` fused with that evaluation in one compiled loop.

Why a fused PSO: a solve of PSO-NMPC must take well under 0.2 ms per robot. The generic optimizer
calls back into Python once per iteration (array allocations, argument checks, the objective's
own dispatch), which costs a few tens of microseconds per iteration -- already the whole budget
at ten iterations. Fusing the iterations, the rollout and the cost into one compiled function
removes that overhead; the tests check that it reaches the same solution quality as the generic
optimizer driving :meth:`NMPCProblem.evaluate` on the same problems.

Layout conventions (all float64 unless noted):

* ``x0 (n, 3)`` current poses of all robots; ``ref (n, N, 4)`` each robot's reference position
  and direction of motion (x, y, cos, sin) after steps ``1..N``; ``u_prev (n, 2)`` wheels applied in the last env step;
  ``fixed (n, N, 2)`` predicted positions of robots that a sub-problem does not control.
* ``ctrl (B, C)`` int64: sub-problem ``b`` controls robots ``ctrl[b, 0..C-1]``; its decision
  vector is ``[robot c][block k][v_r, v_l]`` of length ``D = C * n_blocks * 2``.
* ``blk (N,)`` int64: the block of each horizon step (move blocking; ``arange(N)`` without).
* ``obst (M, 3)``: obstacle centre x, y and contact radius (obstacle radius + robot radius).
* ``prm``: the packed parameters, indices ``P_*`` below (see :meth:`NMPCProblem.packed`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
P_SIDE_RANGE = 15  # right-hand rule range [m]
P_W_HARD = 16  # penalty per metre of hard violation (PSO scalarization)
P_W_HEAD = 17  # heading alignment weight
N_PRM = 18

# PSO parameter indices
S_W_START = 0
S_W_END = 1
S_C1 = 2
S_C2 = 3
S_VCLAMP = 4  # velocity clamp as a fraction of the box width
S_SIGMA = 5  # warm-start spread as a fraction of the box half-width
S_UNIFORM = 6  # fraction of particles drawn uniformly over the box
N_SPRM = 7


# --- random numbers --------------------------------------------------------------------------
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)


@njit(cache=True)
def _next_u64(state):
    """SplitMix64: advance the one-word state ``state[0]`` and return 64 random bits."""
    state[0] = state[0] + _GOLDEN
    z = state[0]
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(cache=True)
def uniform(state):
    """A double uniform in [0, 1) from the 53 high bits of SplitMix64."""
    return float(_next_u64(state) >> _S11) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def normal(state):
    """A standard normal variate (Box-Muller, one of the pair)."""
    u1 = uniform(state)
    u2 = uniform(state)
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)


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
        c = 1.0 - h2 / 2.0 * (
            1.0
            - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0 * (1.0 - h2 / 90.0 * (1.0 - h2 / 132.0))))
        )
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


# --- cost --------------------------------------------------------------------------------------
@njit(cache=True, fastmath=FASTMATH)
def _eval_one(xv, b, ctrl, x0, cs0, ref, u_prev, fixed, obst, blk, nblk, prm, pos, F, G):
    """Objectives ``F[c]`` and hard violations ``G[c]`` of one candidate ``xv (D,)``.

    ``pos (C, N, 2)`` is scratch for the candidate's positions; ``cs0 (n, 2)`` holds the
    cos/sin of the current headings.
    """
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
    for c in range(C):
        i = ctrl[b, c]
        base = c * nblk * 2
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
                vr = xv[base + 2 * bk]
                vl = xv[base + 2 * bk + 1]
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
            pos[c, k, 0] = x
            pos[c, k, 1] = y
            ex = x - ref[i, k, 0]
            ey = y - ref[i, k, 1]
            if k == N - 1:
                track += qn * (ex * ex + ey * ey)
            else:
                track += q * (ex * ex + ey * ey)
            head += 1.0 - (cc * ref[i, k, 2] + ss * ref[i, k, 3])
            for m in range(M):
                dx = x - obst[m, 0]
                dy = y - obst[m, 1]
                d2 = dx * dx + dy * dy
                rs = obst[m, 2] + r_obs
                if d2 < rs * rs:
                    d = math.sqrt(d2)
                    e = rs - d
                    obs += e * e
                    rh = obst[m, 2] + h_obs
                    if d < rh:
                        hard += rh - d
        F[c] = track + w_head * head + r_u * eff + r_du * rate + w_obs * obs
        G[c] = hard
    if n > 1:
        _pair_costs(b, ctrl, ref, fixed, prm, pos, F, G)


@njit(cache=True, fastmath=FASTMATH)
def _pair_costs(b, ctrl, ref, fixed, prm, pos, F, G):
    """Add robot-robot proximity, right-hand rule and hard distance terms to ``F`` and ``G``."""
    C = ctrl.shape[1]
    N = pos.shape[1]
    n = fixed.shape[0]
    w_prox = prm[P_W_PROX]
    d_prox = prm[P_D_PROX]
    d_hard = prm[P_D_HARD]
    w_side = prm[P_W_SIDE]
    side_range = prm[P_SIDE_RANGE]
    for c in range(C):
        i = ctrl[b, c]
        prox = 0.0
        side = 0.0
        hard = 0.0
        for j in range(n):
            if j == i:
                continue
            cj = -1
            for c2 in range(C):
                if ctrl[b, c2] == j:
                    cj = c2
            for k in range(N):
                if cj >= 0:
                    jx = pos[cj, k, 0]
                    jy = pos[cj, k, 1]
                else:
                    jx = fixed[j, k, 0]
                    jy = fixed[j, k, 1]
                dx = jx - pos[c, k, 0]
                dy = jy - pos[c, k, 1]
                d2 = dx * dx + dy * dy
                if d2 < side_range * side_range:
                    d = math.sqrt(d2)
                    if d < d_prox:
                        e = d_prox - d
                        prox += e * e
                        if d < d_hard:
                            hard += d_hard - d
                    # right-hand rule (keep right of an oncoming robot), in the frame of the
                    # own reference direction -- not the own heading, which the robot could
                    # turn to dodge the term. A robot ahead whose leader comes the other way
                    # should be at least d_prox to the left (lat >= d_prox); the preference
                    # fades with distance and vanishes once it is beside or behind.
                    if w_side > 0.0:
                        cc = ref[i, k, 2]
                        ss = ref[i, k, 3]
                        onc = -(cc * ref[j, k, 2] + ss * ref[j, k, 3])
                        lon = cc * dx + ss * dy
                        lat = -ss * dx + cc * dy
                        if onc > 0.0 and lon > 0.0 and lat < d_prox:
                            e = (d_prox - lat) / d_prox
                            fade = 1.0 - d / side_range
                            side += fade * onc * (lon / (d + 1e-9)) * e * e
        F[c] += w_prox * prox + w_side * side
        G[c] += hard


@njit(cache=True)
def _cos_sin(x0):
    n = x0.shape[0]
    cs = np.empty((n, 2))
    for i in range(n):
        cs[i, 0] = math.cos(x0[i, 2])
        cs[i, 1] = math.sin(x0[i, 2])
    return cs


@njit(cache=True)
def evaluate(X, ctrl, x0, ref, u_prev, fixed, obst, blk, nblk, prm):
    """Objectives ``F (B, P, C)`` and violations ``G (B, P, C)`` of candidates ``X (B, P, D)``."""
    B, P = X.shape[0], X.shape[1]
    C = ctrl.shape[1]
    N = blk.shape[0]
    F = np.empty((B, P, C))
    G = np.empty((B, P, C))
    pos = np.empty((C, N, 2))
    cs0 = _cos_sin(x0)
    for b in range(B):
        for p in range(P):
            _eval_one(
                X[b, p], b, ctrl, x0, cs0, ref, u_prev, fixed, obst, blk, nblk, prm, pos,
                F[b, p], G[b, p],
            )
    return F, G


@njit(cache=True, fastmath=FASTMATH)
def _scalar(Fc, Gc, w, w_hard):
    tot = 0.0
    for c in range(Fc.shape[0]):
        tot += w[c] * (Fc[c] + w_hard * Gc[c])
    return tot


# --- fused PSO -----------------------------------------------------------------------------------
@njit(cache=True, fastmath=FASTMATH)
def pso_solve(
    ctrl, x0, ref, u_prev, fixed, obst, blk, nblk, prm, objw, warm, n_particles, iters, sprm,
    seed, out_X, out_F, out_G,
):
    """Global-best PSO over the B sub-problems at once, fused with the NMPC evaluation.

    The algorithm is :class:`agents.optim.pso` 's: inertia decreasing linearly from
    ``sprm[S_W_START]`` to ``sprm[S_W_END]``, cognitive/social ``c1``, ``c2`` with fresh uniform
    numbers per dimension, velocity clamp, positions clipped to the box with the velocity
    reflected, then the repair hook (projection onto the wheel/omega limits). Particle 0 starts at
    the warm plan, particle 1 at standstill (the safe fallback is always a candidate), a fraction
    uniformly over the box and the rest around the warm plan.

    Objective of sub-problem ``b``: ``sum_c objw[b, c] * (F_c + w_hard * G_c)``.

    Returns:
        The number of candidate evaluations; the best plan, its objectives and violations are
        written to ``out_X (B, D)``, ``out_F (B, C)``, ``out_G (B, C)``.
    """
    B = ctrl.shape[0]
    C = ctrl.shape[1]
    D = warm.shape[1]
    N = blk.shape[0]
    P = n_particles
    wb = prm[P_WHEEL_BASE]
    vmax = prm[P_VMAX]
    omax = prm[P_OMAX]
    w_hard = prm[P_W_HARD]
    lo = -vmax
    hi = vmax
    width = hi - lo
    vcl = sprm[S_VCLAMP] * width
    sigma = sprm[S_SIGMA] * vmax
    n_uni = int(sprm[S_UNIFORM] * P + 0.5)
    c1 = sprm[S_C1]
    c2 = sprm[S_C2]
    state = np.empty(1, dtype=np.uint64)
    state[0] = np.uint64(seed)
    X = np.empty((B, P, D))
    V = np.zeros((B, P, D))
    PB = np.empty((B, P, D))
    PBf = np.empty((B, P))
    GB = np.empty((B, D))
    GBf = np.empty(B)
    GBF = np.empty((B, C))
    GBG = np.empty((B, C))
    NBf = np.empty(B)
    NBp = np.empty(B, dtype=np.int64)
    NBF = np.empty((B, C))
    NBG = np.empty((B, C))
    Fc = np.empty(C)
    Gc = np.empty(C)
    pos = np.empty((C, N, 2))
    cs0 = _cos_sin(x0)
    n_eval = 0
    # initial swarm
    for b in range(B):
        GBf[b] = np.inf
        for p in range(P):
            for d in range(D):
                if p == 0:
                    val = warm[b, d]
                elif p == 1:
                    val = 0.0
                elif p < 2 + n_uni:
                    val = lo + width * uniform(state)
                else:
                    val = warm[b, d] + sigma * normal(state)
                X[b, p, d] = min(max(val, lo), hi)
            for m in range(0, D, 2):
                a, e = repair_pair(X[b, p, m], X[b, p, m + 1], wb, vmax, omax)
                X[b, p, m] = a
                X[b, p, m + 1] = e
            _eval_one(X[b, p], b, ctrl, x0, cs0, ref, u_prev, fixed, obst, blk, nblk, prm,
                      pos, Fc, Gc)
            n_eval += 1
            f = _scalar(Fc, Gc, objw[b], w_hard)
            PBf[b, p] = f
            for d in range(D):
                PB[b, p, d] = X[b, p, d]
            if f < GBf[b]:
                GBf[b] = f
                for d in range(D):
                    GB[b, d] = X[b, p, d]
                for cc in range(C):
                    GBF[b, cc] = Fc[cc]
                    GBG[b, cc] = Gc[cc]
    for it in range(iters):
        if iters > 1:
            w = sprm[S_W_START] + (sprm[S_W_END] - sprm[S_W_START]) * it / (iters - 1)
        else:
            w = sprm[S_W_START]
        for b in range(B):
            NBf[b] = GBf[b]
            NBp[b] = -1
            for p in range(P):
                for d in range(D):
                    vel = (
                        w * V[b, p, d]
                        + c1 * uniform(state) * (PB[b, p, d] - X[b, p, d])
                        + c2 * uniform(state) * (GB[b, d] - X[b, p, d])
                    )
                    if vel > vcl:
                        vel = vcl
                    elif vel < -vcl:
                        vel = -vcl
                    xn = X[b, p, d] + vel
                    if xn > hi:
                        xn = hi
                        vel = -vel
                    elif xn < lo:
                        xn = lo
                        vel = -vel
                    V[b, p, d] = vel
                    X[b, p, d] = xn
                for m in range(0, D, 2):
                    a, e = repair_pair(X[b, p, m], X[b, p, m + 1], wb, vmax, omax)
                    X[b, p, m] = a
                    X[b, p, m + 1] = e
                _eval_one(X[b, p], b, ctrl, x0, cs0, ref, u_prev, fixed, obst, blk, nblk, prm,
                          pos, Fc, Gc)
                n_eval += 1
                f = _scalar(Fc, Gc, objw[b], w_hard)
                if f < PBf[b, p]:
                    PBf[b, p] = f
                    for d in range(D):
                        PB[b, p, d] = X[b, p, d]
                    # synchronous global best: committed after the whole swarm has moved
                    if f < NBf[b]:
                        NBf[b] = f
                        NBp[b] = p
                        for cc in range(C):
                            NBF[b, cc] = Fc[cc]
                            NBG[b, cc] = Gc[cc]
            if NBp[b] >= 0:
                GBf[b] = NBf[b]
                for d in range(D):
                    GB[b, d] = PB[b, NBp[b], d]
                for cc in range(C):
                    GBF[b, cc] = NBF[b, cc]
                    GBG[b, cc] = NBG[b, cc]
    for b in range(B):
        for d in range(D):
            out_X[b, d] = GB[b, d]
        for cc in range(C):
            out_F[b, cc] = GBF[b, cc]
            out_G[b, cc] = GBG[b, cc]
    return n_eval
