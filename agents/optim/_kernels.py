"""Numba kernels behind :mod:`agents.optim` (private; the public API is in pso/mopso/pareto).

Everything here is ``@njit(cache=True)`` and takes its random numbers as arguments, so the caller's
``numpy.random.Generator`` is the only source of randomness. Random numbers arrive as raw 64-bit
words (``BitGenerator.random_raw``); each word gives two uniforms in ``[0, 1)`` with 32 bits of
resolution, which halves the generator cost of the float64 path and is plenty for PSO coefficients.

Conventions: a constraint violation ``g <= 0`` means feasible; ``NaN`` objective values rank as
``+inf`` (never preferred); objective rows are compared with feasibility-first dominance.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_HI = np.uint64(32)
_MASK = np.uint64(0xFFFFFFFF)
_INV32 = 2.0**-32


@njit(cache=True, inline="always")
def _u_hi(r: np.uint64) -> float:
    return float(r >> _HI) * _INV32


@njit(cache=True, inline="always")
def _u_lo(r: np.uint64) -> float:
    return float(r & _MASK) * _INV32


@njit(cache=True)
def raw_to_uniform(raw, out):  # noqa: D103 - documented in the module docstring
    n = out.shape[0]
    half = (n + 1) // 2
    for k in range(half):
        r = raw[k]
        out[k] = _u_hi(r)
        if half + k < n:
            out[half + k] = _u_lo(r)


# --------------------------------------------------------------------------------------------
# PSO
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _better(f, g, f0, g0):
    """Feasibility-first strict improvement of (f, g) over (f0, g0); NaN ranks as +inf."""
    if g != g0:
        return g < g0
    if f < f0:
        return True
    return f0 != f0 and f == f


@njit(cache=True)
def pso_step(
    X, V, F, G, PX, PF, PG, GX, GF, GG, raw, w, c1, c2, vmax, lower, upper, tol, bounce, update,
    move,
):
    """Update personal/global bests from ``F(X)`` (``update``), then move the swarm (``move``).

    Shapes: ``X, V, PX`` (B, P, D); ``F, G, PF, PG`` (B, P); ``GX`` (B, D); ``GF, GG`` (B,);
    ``raw`` (>= B*P*D,) uint64; ``vmax, lower, upper`` (B, D). A component clipped to the box
    gets velocity ``-bounce * v``.
    Returns the number of batch members whose global best improved by more than
    ``tol * (1 + |f_old|)`` (a change of feasibility always counts).
    """
    B, P, D = X.shape
    n_improved = 0
    if update:
        for b in range(B):
            f_old = GF[b]
            g_old = GG[b]
            bf = f_old
            bg = g_old
            best = -1
            for p in range(P):
                f = F[b, p]
                g = G[b, p]
                if g < 0.0:
                    g = 0.0
                if _better(f, g, PF[b, p], PG[b, p]):
                    PF[b, p] = f
                    PG[b, p] = g
                    for d in range(D):
                        PX[b, p, d] = X[b, p, d]
                    if _better(f, g, bf, bg):
                        bf = f
                        bg = g
                        best = p
            if best >= 0:
                GF[b] = bf
                GG[b] = bg
                for d in range(D):
                    GX[b, d] = PX[b, best, d]
                if bg != g_old or not np.isfinite(f_old):
                    n_improved += 1
                elif f_old - bf > tol * (1.0 + abs(f_old)):
                    n_improved += 1
    if move:
        k = 0
        for b in range(B):
            for p in range(P):
                for d in range(D):
                    r = raw[k]
                    k += 1
                    x = X[b, p, d]
                    v = (
                        w * V[b, p, d]
                        + c1 * _u_hi(r) * (PX[b, p, d] - x)
                        + c2 * _u_lo(r) * (GX[b, d] - x)
                    )
                    vm = vmax[b, d]
                    if v > vm:
                        v = vm
                    elif v < -vm:
                        v = -vm
                    x += v
                    # Clip to the box (no wrap-around); bounce 1 reflects the velocity,
                    # 0 absorbs it, -1 keeps it.
                    if x < lower[b, d]:
                        x = lower[b, d]
                        v = -bounce * v
                    elif x > upper[b, d]:
                        x = upper[b, d]
                        v = -bounce * v
                    X[b, p, d] = x
                    V[b, p, d] = v
    return n_improved


# --------------------------------------------------------------------------------------------
# Dominance
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _pareto(A, i, B, j):
    """Row ``A[i]`` Pareto-dominates row ``B[j]`` (minimisation; NaN never dominates)."""
    strict = False
    for m in range(A.shape[1]):
        a = A[i, m]
        b = B[j, m]
        if not a <= b:
            if b != b and a == a:  # b is NaN, a is not: a is better here
                strict = True
                continue
            return False
        if a < b:
            strict = True
    return strict


@njit(cache=True, inline="always")
def _cdom(A, i, ga, B, j, gb):
    """Feasibility-first dominance of ``(A[i], ga)`` over ``(B[j], gb)``."""
    fa = ga <= 0.0
    fb = gb <= 0.0
    if fa and fb:
        return _pareto(A, i, B, j)
    if fa:
        return True
    if fb:
        return False
    if ga < gb:
        return True
    if ga > gb:
        return False
    return _pareto(A, i, B, j)


@njit(cache=True, inline="always")
def _same(A, i, ga, B, j, gb):
    if ga != gb:
        return False
    for m in range(A.shape[1]):
        if A[i, m] != B[j, m]:
            return False
    return True


@njit(cache=True)
def nondominated_mask(F, G):
    """Mask of rows of ``F`` (N, M) not dominated (feasibility-first with ``G`` (N,))."""
    n = F.shape[0]
    keep = np.ones(n, dtype=np.bool_)
    for i in range(n):
        for j in range(n):
            if j != i and _cdom(F, j, G[j], F, i, G[i]):
                keep[i] = False
                break
    return keep


# --------------------------------------------------------------------------------------------
# MOPSO: repository, grid, roulette, truncation, mutation
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def archive_insert(RX, RF, RG, n, X, F, G):
    """Insert the rows of ``(X, F, G)`` into the repository ``(RX, RF, RG)[:n]``; return new n.

    A candidate enters if no member dominates or equals it; members it dominates leave.
    Candidates are inserted one after another, so mutually dominated candidates are filtered too.
    The repository arrays need room for ``n + len(X)`` rows. Member order is preserved.
    """
    P = X.shape[0]
    D = X.shape[1]
    M = F.shape[1]
    for i in range(P):
        bad = False
        for m in range(M):
            if F[i, m] != F[i, m]:
                bad = True
        if bad or G[i] != G[i]:
            continue
        rejected = False
        for j in range(n):
            if _cdom(RF, j, RG[j], F, i, G[i]) or _same(RF, j, RG[j], F, i, G[i]):
                rejected = True
                break
        if rejected:
            continue
        k = 0
        for j in range(n):
            if not _cdom(F, i, G[i], RF, j, RG[j]):
                if k != j:
                    for d in range(D):
                        RX[k, d] = RX[j, d]
                    for m in range(M):
                        RF[k, m] = RF[j, m]
                    RG[k] = RG[j]
                k += 1
        n = k
        for d in range(D):
            RX[n, d] = X[i, d]
        for m in range(M):
            RF[n, m] = F[i, m]
        RG[n] = G[i]
        n += 1
    return n


@njit(cache=True)
def grid_update(RF, n, lo, hi, inflation):
    """Rebuild the grid bounds ``lo, hi`` (M,) in place if a member lies outside; return rebuilt.

    A rebuilt grid spans the members' range widened by ``inflation`` times that range on both
    sides. An empty grid (``lo > hi``) is always rebuilt.
    """
    M = RF.shape[1]
    outside = False
    for m in range(M):
        if lo[m] > hi[m]:
            outside = True
    if not outside:
        for j in range(n):
            for m in range(M):
                if RF[j, m] < lo[m] or RF[j, m] > hi[m]:
                    outside = True
                    break
            if outside:
                break
    if outside and n > 0:
        for m in range(M):
            mn = RF[0, m]
            mx = RF[0, m]
            for j in range(1, n):
                v = RF[j, m]
                if v < mn:
                    mn = v
                if v > mx:
                    mx = v
            r = mx - mn
            lo[m] = mn - inflation * r
            hi[m] = mx + inflation * r
    return outside


@njit(cache=True)
def grid_ids(RF, n, lo, hi, n_div, out):
    """Flat hypercube index of each of the first ``n`` rows of ``RF`` into ``out`` (int64)."""
    M = RF.shape[1]
    for j in range(n):
        idx = 0
        mult = 1
        for m in range(M):
            width = hi[m] - lo[m]
            c = 0
            if width > 0.0:
                c = int((RF[j, m] - lo[m]) / width * n_div)
                if c < 0:
                    c = 0
                elif c >= n_div:
                    c = n_div - 1
            idx += c * mult
            mult *= n_div
        out[j] = idx


@njit(cache=True)
def cube_groups(ids, n, order, starts, counts):
    """Group members by hypercube: ``order[starts[c]:starts[c]+counts[c]]`` are cube c's members.

    Returns the number of occupied cubes. Cubes come in increasing index order.
    """
    if n == 0:
        return 0
    o = np.argsort(ids[:n], kind="mergesort")
    n_cubes = 0
    prev = ids[o[0]] - 1
    for k in range(n):
        j = o[k]
        order[k] = j
        if ids[j] != prev:
            starts[n_cubes] = k
            counts[n_cubes] = 0
            n_cubes += 1
            prev = ids[j]
        counts[n_cubes - 1] += 1
    return n_cubes


@njit(cache=True)
def roulette(order, starts, counts, n_cubes, u_cube, u_member, out):
    """Pick one repository member per entry of ``out``.

    Roulette wheel over occupied cubes with fitness ``10 / members``, then a uniformly random
    member of the chosen cube. ``u_cube, u_member`` are uniforms in [0, 1), one per pick.
    """
    cum = np.empty(n_cubes)
    total = 0.0
    for c in range(n_cubes):
        total += 10.0 / counts[c]
        cum[c] = total
    for i in range(out.shape[0]):
        x = u_cube[i] * total
        c = np.searchsorted(cum[:n_cubes], x, side="right")
        if c >= n_cubes:
            c = n_cubes - 1
        m = int(u_member[i] * counts[c])
        if m >= counts[c]:
            m = counts[c] - 1
        out[i] = order[starts[c] + m]


@njit(cache=True)
def truncate_marks(ids, n, n_remove, u, order, starts, counts, removed):
    """Mark ``n_remove`` members for removal, each from a currently most crowded cube.

    Ties between equally crowded cubes and the member inside the cube are chosen with one
    uniform per removal (``u``). ``removed`` (bool, >= n) is set in place.
    """
    n_cubes = cube_groups(ids, n, order, starts, counts)
    for j in range(n):
        removed[j] = False
    for r in range(n_remove):
        maxc = 0
        n_tied = 0
        for c in range(n_cubes):
            if counts[c] > maxc:
                maxc = counts[c]
                n_tied = 1
            elif counts[c] == maxc:
                n_tied += 1
        if maxc == 0:
            break
        k = int(u[r] * n_tied * maxc)
        if k >= n_tied * maxc:
            k = n_tied * maxc - 1
        t = k // maxc
        pos = k - t * maxc
        seen = 0
        for c in range(n_cubes):
            if counts[c] == maxc:
                if seen == t:
                    s = starts[c]
                    last = s + counts[c] - 1
                    j = order[s + pos]
                    order[s + pos] = order[last]
                    order[last] = j
                    counts[c] -= 1
                    removed[j] = True
                    break
                seen += 1


@njit(cache=True)
def compact(RX, RF, RG, ids, n, removed):
    """Drop the rows marked ``removed`` (order preserved); return the new count."""
    k = 0
    for j in range(n):
        if not removed[j]:
            if k != j:
                RX[k, :] = RX[j, :]
                RF[k, :] = RF[j, :]
                RG[k] = RG[j]
                ids[k] = ids[j]
            k += 1
    return k


@njit(cache=True)
def mutate(X, prob, lower, upper, u_flip, u_dim, u_val):
    """Coello's mutation: with probability ``prob`` a particle re-draws one dimension.

    The dimension is uniform; the new value is uniform in ``x -/+ prob * (upper - lower)``
    intersected with the box (both limits computed from the same centre and clipped).
    """
    if prob <= 0.0:
        return
    P, D = X.shape
    for i in range(P):
        if u_flip[i] < prob:
            d = int(u_dim[i] * D)
            if d >= D:
                d = D - 1
            half = (upper[d] - lower[d]) * prob
            lb = X[i, d] - half
            ub = X[i, d] + half
            if lb < lower[d]:
                lb = lower[d]
            if ub > upper[d]:
                ub = upper[d]
            X[i, d] = lb + u_val[i] * (ub - lb)


@njit(cache=True)
def mopso_step(
    X, V, F, G, PX, PF, PG,
    RX, RF, RG, rids, n_rep, lo, hi, n_div, inflation, cap,
    raw, U, order, starts, counts, removed, leaders,
    w, c1, c2, vmax, lower, upper, mut_prob, move, bounce,
):  # fmt: skip
    """One MOPSO iteration after ``F, G = evaluate(X)``; returns the new repository size.

    Repository update (insert, grid, truncation), personal-best update, then, if ``move``,
    leader selection, velocity/position update with clip-and-reflect, and mutation.
    ``U`` is scratch for ``2 * len(raw)`` uniforms; needs ``2*P*D + 7*P`` of them.
    """
    P, D = X.shape
    raw_to_uniform(raw, U)
    o = 0
    u_coin = U[o : o + P]
    o += P
    u_trunc = U[o : o + P]
    o += P
    u_cube = U[o : o + P]
    o += P
    u_mem = U[o : o + P]
    o += P
    u_flip = U[o : o + P]
    o += P
    u_dim = U[o : o + P]
    o += P
    u_val = U[o : o + P]
    o += P
    u_r1 = U[o : o + P * D]
    o += P * D
    u_r2 = U[o : o + P * D]

    # Repository: insert, adapt the grid, truncate the most crowded cubes.
    n = archive_insert(RX, RF, RG, n_rep, X, F, G)
    grid_update(RF, n, lo, hi, inflation)
    grid_ids(RF, n, lo, hi, n_div, rids)
    if n > cap:
        truncate_marks(rids, n, n - cap, u_trunc, order, starts, counts, removed)
        n = compact(RX, RF, RG, rids, n, removed)

    # Personal best: replace if dominated, keep if dominating, coin flip otherwise.
    for i in range(P):
        if _cdom(PF, i, PG[i], F, i, G[i]):
            continue
        if _cdom(F, i, G[i], PF, i, PG[i]) or u_coin[i] < 0.5:
            PX[i, :] = X[i, :]
            PF[i, :] = F[i, :]
            PG[i] = G[i]

    if move and n > 0:
        n_cubes = cube_groups(rids, n, order, starts, counts)
        roulette(order, starts, counts, n_cubes, u_cube, u_mem, leaders)
        k = 0
        for i in range(P):
            h = leaders[i]
            for d in range(D):
                x = X[i, d]
                v = (
                    w * V[i, d]
                    + c1 * u_r1[k] * (PX[i, d] - x)
                    + c2 * u_r2[k] * (RX[h, d] - x)
                )
                k += 1
                vm = vmax[d]
                if v > vm:
                    v = vm
                elif v < -vm:
                    v = -vm
                x += v
                if x < lower[d]:
                    x = lower[d]
                    v = -bounce * v
                elif x > upper[d]:
                    x = upper[d]
                    v = -bounce * v
                X[i, d] = x
                V[i, d] = v
        mutate(X, mut_prob, lower, upper, u_flip, u_dim, u_val)
    return n
