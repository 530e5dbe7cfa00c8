"""Numba kernels behind :mod:`agents.optim` (private; the public API is in pso/mopso/pareto).

Everything here is ``@njit(cache=True)`` and takes its random numbers as arguments, so the caller's
``numpy.random.Generator`` is the only source of randomness. Random numbers arrive as raw 64-bit
words (``BitGenerator.random_raw``), the cheapest way to get bits out of a numpy generator:

- the PSO coefficients ``r1, r2`` take 16 bits each (resolution 2**-16, ample for a random step
  factor), four per word (:func:`raw_to_u16`), so a swarm of ``n`` (particle, dimension)
  elements costs ``ceil(n / 2)`` words where ``Generator.random`` would make ``2 n`` doubles;
- other uniforms (coin flips, roulette, mutation) use 32 bits, two per word
  (:func:`raw_to_uniform`).

Stability: ``agents.mpc`` runs :func:`pso_step` and :func:`mopso_step` inside its own compiled
loops on the same draws as :class:`agents.optim.PSO` / ``MOPSO`` (bit-identical results), so
their signatures, the random-word layout and :func:`init_swarm` are an interface: change them
together with ``agents/mpc``.

Conventions: a constraint violation ``g <= 0`` means feasible; ``NaN`` objective values rank as
``+inf`` (never preferred); objective rows are compared with feasibility-first dominance.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from robotenv._numba import ensure_cache_dir

ensure_cache_dir(__file__)  # before the first @njit(cache=True)

_HI = np.uint64(32)
_MASK32 = np.uint64(0xFFFFFFFF)
_MASK16 = np.uint64(0xFFFF)
_S16 = np.uint64(16)
_INV32 = 2.0**-32
_INV16 = 2.0**-16


def n_raw_pairs(n_elements: int) -> int:
    """Raw words needed for the ``(r1, r2)`` pairs of ``n_elements`` elements (4 per word)."""
    return (2 * n_elements + 3) // 4


@njit(cache=True)
def raw_to_u16(raw, out):
    """Fill ``out`` with 16-bit uniforms in [0, 1): four per word of ``raw``.

    Quarter ``q`` of ``out`` takes bits ``16 q .. 16 q + 15`` of the words, so each pass is a
    contiguous, vectorisable loop.
    """
    m = out.shape[0]
    nw = (m + 3) // 4
    for q in range(4):
        base = q * nw
        shift = np.uint64(16 * q)
        for k in range(min(nw, m - base)):
            out[base + k] = float((raw[k] >> shift) & _MASK16) * _INV16


@njit(cache=True)
def raw_to_uniform(raw, out):
    """Fill ``out`` with 32-bit uniforms in [0, 1): two per word of ``raw`` (needs len/2 words)."""
    n = out.shape[0]
    half = (n + 1) // 2
    for k in range(half):
        r = raw[k]
        out[k] = float(r >> _HI) * _INV32
        if half + k < n:
            out[half + k] = float(r & _MASK32) * _INV32


# --------------------------------------------------------------------------------------------
# Initial swarm
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def init_swarm(X, V, seeds, n_warm, lower, upper, spread, vmax, raw):
    """Fill the initial positions ``X`` and velocities ``V`` (B, P, D) from ``raw`` words.

    Particles ``[0, S)`` of batch member b are ``seeds[b]`` (B, S, D) clipped to the box,
    ``[S, n_warm)`` are gaussian around seed ``(p - S) % S`` with standard deviation
    ``spread * (upper - lower)`` (Box-Muller) clipped to the box, the rest uniform in the box.
    Warm particles (``p < n_warm``) start at rest, the others with a velocity uniform in
    ``[-vmax, vmax]``. ``raw`` holds ``B * P * D`` words (32-bit uniforms, two per word).
    """
    B, P, D = X.shape
    S = seeds.shape[1]
    k = 0
    for b in range(B):
        for p in range(P):
            for d in range(0, D, 2):
                r = raw[k]
                k += 1
                u1 = float(r >> _HI) * _INV32
                u2 = float(r & _MASK32) * _INV32
                if p < n_warm:
                    V[b, p, d] = 0.0
                    if d + 1 < D:
                        V[b, p, d + 1] = 0.0
                else:
                    V[b, p, d] = (2.0 * u2 - 1.0) * vmax[b, d]
                    if d + 1 < D:
                        V[b, p, d + 1] = (2.0 * u1 - 1.0) * vmax[b, d + 1]
                if p < S:
                    for e in range(d, min(d + 2, D)):
                        X[b, p, e] = min(max(seeds[b, p, e], lower[b, e]), upper[b, e])
                elif p < n_warm:
                    rad = np.sqrt(-2.0 * np.log(1.0 - u1))
                    z = (rad * np.cos(2.0 * np.pi * u2), rad * np.sin(2.0 * np.pi * u2))
                    for q in range(min(2, D - d)):
                        e = d + q
                        c = min(max(seeds[b, (p - S) % S, e], lower[b, e]), upper[b, e])
                        x = c + z[q] * spread * (upper[b, e] - lower[b, e])
                        X[b, p, e] = min(max(x, lower[b, e]), upper[b, e])
                else:
                    X[b, p, d] = lower[b, d] + u1 * (upper[b, d] - lower[b, d])
                    if d + 1 < D:
                        X[b, p, d + 1] = lower[b, d + 1] + u2 * (upper[b, d + 1] - lower[b, d + 1])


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


@njit(cache=True, inline="always")
def _move_row(x, v, p, g, r1, r2, w, c1, c2, vmax, lower, upper, bounce):
    """Velocity and position update of one particle (1-D rows), branch-free so it vectorises.

    ``v = clamp(w v + c1 r1 (p - x) + c2 r2 (g - x), -vmax, vmax)``, ``x += v``, then clip to
    ``[lower, upper]``; a clipped component's velocity becomes ``-bounce * v`` (1 reflects,
    0 absorbs, -1 keeps it).
    """
    for d in range(x.shape[0]):
        xd = x[d]
        vd = w * v[d] + c1 * r1[d] * (p[d] - xd) + c2 * r2[d] * (g[d] - xd)
        vd = min(max(vd, -vmax[d]), vmax[d])
        xn = xd + vd
        hit = (xn < lower[d]) | (xn > upper[d])
        x[d] = min(max(xn, lower[d]), upper[d])
        v[d] = -bounce * vd if hit else vd


@njit(cache=True)
def pso_step(
    X, V, F, G, PX, PF, PG, GX, GF, GG, raw, R, w, c1, c2, vmax, lower, upper, tol, bounce,
    update, move,
):
    """Update personal/global bests from ``F(X)`` (``update``), then move the swarm (``move``).

    Shapes: ``X, V, PX`` (B, P, D); ``F, G, PF, PG`` (B, P); ``GX`` (B, D); ``GF, GG`` (B,);
    ``raw`` (>= ceil(B*P*D / 2),) uint64 and ``R`` (2, B, P, D) scratch for the decoded
    ``r1, r2``; ``vmax, lower, upper`` (B, D). A component clipped to the box gets velocity
    ``-bounce * v``.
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
        raw_to_u16(raw, R.reshape(-1))
        for b in range(B):
            for p in range(P):
                _move_row(X[b, p], V[b, p], PX[b, p], GX[b], R[0, b, p], R[1, b, p], w, c1, c2,
                          vmax[b], lower[b], upper[b], bounce)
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
def archive_insert(RX, RFt, RG, n, X, F, G, code):
    """Insert the rows of ``(X, F, G)`` into the repository; return the new member count.

    The repository holds ``n`` members: positions ``RX[:n]`` (n, D), objectives transposed
    ``RFt[:, :n]`` (M, n) so the dominance scan over members vectorises, violations ``RG[:n]``
    (stored clipped at 0). A candidate enters if no member dominates or equals it; members it
    dominates leave. Candidates are inserted one after another, so mutually dominated candidates
    are filtered too; candidates with NaN objectives or violation are skipped. The arrays need
    room for ``n + len(X)`` members; ``code`` is int8 scratch of that length. Order is kept.

    Feasibility-first dominance makes a non-dominated set either all feasible or all infeasible
    with one common violation, so the violation decides first and Pareto dominance only runs
    between candidates and members of equal violation.
    """
    P = X.shape[0]
    D = X.shape[1]
    M = F.shape[1]
    for i in range(P):
        gi = G[i]
        bad = gi != gi
        for m in range(M):
            if F[i, m] != F[i, m]:
                bad = True
        if bad:
            continue
        if gi < 0.0:
            gi = 0.0
        if n > 0:
            if gi > RG[0]:
                continue
            if gi < RG[0]:
                n = 0
        # code bit 0: candidate better in some objective; bit 1: member better in some.
        # Branch-free loops over the members so that they vectorise.
        a = F[i, 0]
        row = RFt[0]
        for j in range(n):
            code[j] = (a < row[j]) | ((a > row[j]) << 1)
        for m in range(1, M):
            a = F[i, m]
            row = RFt[m]
            for j in range(n):
                code[j] |= (a < row[j]) | ((a > row[j]) << 1)
        n_not_better = 0  # members that dominate or equal the candidate (code 0 or 2)
        n_dominated = 0  # members the candidate dominates (code 1)
        for j in range(n):
            c = code[j]
            n_not_better += 1 - (c & 1)
            n_dominated += c == 1
        if n_not_better:
            continue
        if n_dominated:
            k = 0
            for j in range(n):
                if code[j] != 1:
                    if k != j:
                        for d in range(D):
                            RX[k, d] = RX[j, d]
                        for m in range(M):
                            RFt[m, k] = RFt[m, j]
                        RG[k] = RG[j]
                    k += 1
            n = k
        for d in range(D):
            RX[n, d] = X[i, d]
        for m in range(M):
            RFt[m, n] = F[i, m]
        RG[n] = gi
        n += 1
    return n


@njit(cache=True)
def grid_update(RFt, n, lo, hi, inflation):
    """Rebuild the grid bounds ``lo, hi`` (M,) in place if a member lies outside; return rebuilt.

    ``RFt`` is (M, >= n), objectives transposed. A rebuilt grid spans the members' range widened
    by ``inflation`` times that range on both sides. An empty grid (``lo > hi``) is always
    rebuilt.
    """
    M = RFt.shape[0]
    outside = False
    for m in range(M):
        if lo[m] > hi[m]:
            outside = True
    if not outside:
        for m in range(M):
            row = RFt[m]
            for j in range(n):
                if row[j] < lo[m] or row[j] > hi[m]:
                    outside = True
                    break
            if outside:
                break
    if outside and n > 0:
        for m in range(M):
            row = RFt[m]
            mn = row[0]
            mx = row[0]
            for j in range(1, n):
                v = row[j]
                if v < mn:
                    mn = v
                if v > mx:
                    mx = v
            r = mx - mn
            lo[m] = mn - inflation * r
            hi[m] = mx + inflation * r
    return outside


@njit(cache=True)
def grid_ids(RFt, n, lo, hi, n_div, out):
    """Flat hypercube index ``sum_m cell_m * n_div**m`` of the first ``n`` columns of ``RFt``."""
    M = RFt.shape[0]
    for j in range(n):
        out[j] = 0
    mult = 1
    for m in range(M):
        width = hi[m] - lo[m]
        row = RFt[m]
        if width > 0.0:
            scale = n_div / width
            for j in range(n):
                c = int((row[j] - lo[m]) * scale)
                if c < 0:
                    c = 0
                elif c >= n_div:
                    c = n_div - 1
                out[j] += c * mult
        mult *= n_div


@njit(cache=True)
def cube_groups(ids, n, order, starts, counts):
    """Group members by hypercube: ``order[starts[c]:starts[c]+counts[c]]`` are cube c's members.

    Returns the number of occupied cubes. Cubes come in increasing index order.
    """
    if n == 0:
        return 0
    o = np.argsort(ids[:n])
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
def truncate_marks(order, starts, counts, n_cubes, n, n_remove, u, removed):
    """Mark ``n_remove`` of ``n`` members for removal, each from a currently most crowded cube.

    Takes the groups of :func:`cube_groups` and updates them: a removed member is swapped past
    its cube's shrinking count. Ties between equally crowded cubes and the member inside the cube
    are chosen with one uniform per removal (``u``): member ``floor(u * n_tied * max_count)`` of
    the tied cubes' members. ``removed`` (bool, >= n) is set in place. O(n + n_remove): cubes are
    kept sorted by count (descending); a removal moves its cube to the end of its count block.
    """
    for j in range(n):
        removed[j] = False
    if n_cubes == 0 or n_remove <= 0:
        return
    maxc = 0
    for c in range(n_cubes):
        if counts[c] > maxc:
            maxc = counts[c]
    # ge[v] = number of cubes with count >= v; srt lists cubes by count, descending.
    ge = np.zeros(maxc + 2, np.int64)
    for c in range(n_cubes):
        ge[counts[c]] += 1
    for v in range(maxc - 1, -1, -1):
        ge[v] += ge[v + 1]
    fill = np.empty(maxc + 2, np.int64)
    for v in range(maxc + 1):
        fill[v] = ge[v + 1]
    srt = np.empty(n_cubes, np.int64)
    for c in range(n_cubes):
        v = counts[c]
        srt[fill[v]] = c
        fill[v] += 1
    for r in range(n_remove):
        while maxc > 0 and ge[maxc] == 0:
            maxc -= 1
        if maxc == 0:
            break
        n_tied = ge[maxc]
        k = int(u[r] * n_tied * maxc)
        if k >= n_tied * maxc:
            k = n_tied * maxc - 1
        t = k // maxc
        pos = k - t * maxc
        c = srt[t]
        s = starts[c]
        last = s + counts[c] - 1
        j = order[s + pos]
        order[s + pos] = order[last]
        order[last] = j
        counts[c] -= 1
        removed[j] = True
        # Cube c drops from the block of count maxc to the block of maxc - 1.
        q = ge[maxc] - 1
        srt[t] = srt[q]
        srt[q] = c
        ge[maxc] -= 1


@njit(cache=True)
def compact(RX, RFt, RG, ids, n, removed, order, starts, counts, n_cubes, newidx):
    """Drop the members marked ``removed`` (order kept) and remap the cube groups to match.

    Returns ``(n_members, n_cubes)``; cubes left empty are dropped from the groups.
    """
    k = 0
    for j in range(n):
        if not removed[j]:
            newidx[j] = k
            if k != j:
                RX[k, :] = RX[j, :]
                RFt[:, k] = RFt[:, j]
                RG[k] = RG[j]
                ids[k] = ids[j]
            k += 1
    # Survivors of cube c are order[starts[c] : starts[c] + counts[c]]; w <= starts[c] always,
    # so the groups can be packed in place.
    c2 = 0
    w = 0
    for c in range(n_cubes):
        cnt = counts[c]
        if cnt == 0:
            continue
        s = starts[c]
        for q in range(cnt):
            order[w + q] = newidx[order[s + q]]
        starts[c2] = w
        counts[c2] = cnt
        w += cnt
        c2 += 1
    return k, c2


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
def update_pbest(PX, PF, PG, X, F, G, u_coin):
    """Coello's personal-best rule, in place.

    Replaced if dominated by the new position, kept if it dominates the new position, replaced
    when ``u_coin < 0.5`` otherwise (neither dominates).
    """
    for i in range(X.shape[0]):
        if _cdom(PF, i, PG[i], F, i, G[i]):
            continue
        if _cdom(F, i, G[i], PF, i, PG[i]) or u_coin[i] < 0.5:
            PX[i, :] = X[i, :]
            PF[i, :] = F[i, :]
            PG[i] = G[i]


@njit(cache=True)
def mopso_step(
    X, V, F, G, PX, PF, PG,
    RX, RFt, RG, rids, n_rep, lo, hi, n_div, inflation, cap,
    raw, R, U, order, starts, counts, removed, code, newidx, leaders,
    w, c1, c2, vmax, lower, upper, mut_prob, move, bounce,
):  # fmt: skip
    """One MOPSO iteration after ``F, G = evaluate(X)``; returns the new repository size.

    Repository update (insert, grid, truncation), personal-best update, then, if ``move``,
    leader selection, velocity/position update with clip-to-box, and mutation. ``raw`` holds
    ``n_raw_pairs(P*D)`` words for the velocity coefficients (decoded into the scratch ``R``,
    (2, P, D)) followed by ``ceil(7*P/2)`` words for the other uniforms (decoded into the
    scratch ``U``, (7*P,)).
    """
    P, D = X.shape
    n_vel = (2 * P * D + 3) // 4  # n_raw_pairs(P * D)
    raw_to_uniform(raw[n_vel:], U)
    u_coin = U[0:P]
    u_trunc = U[P : 2 * P]
    u_cube = U[2 * P : 3 * P]
    u_mem = U[3 * P : 4 * P]
    u_flip = U[4 * P : 5 * P]
    u_dim = U[5 * P : 6 * P]
    u_val = U[6 * P : 7 * P]

    # Repository: insert, adapt the grid, truncate the most crowded cubes.
    n = archive_insert(RX, RFt, RG, n_rep, X, F, G, code)
    grid_update(RFt, n, lo, hi, inflation)
    grid_ids(RFt, n, lo, hi, n_div, rids)
    n_cubes = cube_groups(rids, n, order, starts, counts)
    if n > cap:
        truncate_marks(order, starts, counts, n_cubes, n, n - cap, u_trunc, removed)
        n, n_cubes = compact(
            RX, RFt, RG, rids, n, removed, order, starts, counts, n_cubes, newidx
        )

    update_pbest(PX, PF, PG, X, F, G, u_coin)

    if move and n > 0:
        roulette(order, starts, counts, n_cubes, u_cube, u_mem, leaders)
        raw_to_u16(raw[:n_vel], R.reshape(-1))
        for i in range(P):
            _move_row(X[i], V[i], PX[i], RX[leaders[i]], R[0, i], R[1, i], w, c1, c2,
                      vmax, lower, upper, bounce)
        mutate(X, mut_prob, lower, upper, u_flip, u_dim, u_val)
    return n
