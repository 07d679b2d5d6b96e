"""Numba CPU kernels: parallel tempering over many replicas, parallel over replicas.

Every energy change is priced from the QUBO's own coefficients through maintained local fields
(see :mod:`planners.engine.problem`), so the kernels know nothing about paths or assignments:

* free variables: single-flip Metropolis;
* one-way one-hot groups: exchange moves (the 1 moves to another variable of its group);
* permutation blocks: *row-set moves* that give a set of rows new columns while keeping a
  permutation: a swap of two rows' columns, a reversal of the columns of a run of rows, and a
  shift (rotation) of a run of rows. Reversals and shifts are compositions of swaps that are
  accepted or rejected as a whole; their energy change is
  ``sum_k (f[new_k] - f[old_k] - J[old_k, new_k])`` plus the pair terms between changed rows,
  which are looked up only for row pairs that share a coupling at all (precomputed row graph),
  so a reversal on a chain-like QUBO costs O(length) lookups, not O(length^2).

Randomness comes from one splitmix64 stream per replica (plus one for replica exchange), so the
result depends only on the seed and the amount of work, never on thread scheduling.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "compute_fields",
    "run_chunk",
    "run_chunk_dense",
    "sample_deltas",
    "sample_deltas_dense",
]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, inline="always")
def _next_u64(rng, r):  # type: ignore[no-untyped-def]
    z = rng[r] + _GOLDEN
    rng[r] = z
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _uniform(rng, r):  # type: ignore[no-untyped-def]
    return float(_next_u64(rng, r) >> np.uint64(11)) * _INV53


@njit(cache=True, inline="always")
def _randint(rng, r, k):  # type: ignore[no-untyped-def]
    v = int(_uniform(rng, r) * k)
    return v if v < k else k - 1


@njit(cache=True, inline="always")
def _coupling(indptr, indices, data, i, j):  # type: ignore[no-untyped-def]
    lo = indptr[i]
    hi = indptr[i + 1]
    while lo < hi:
        mid = (lo + hi) >> 1
        c = indices[mid]
        if c < j:
            lo = mid + 1
        elif c > j:
            hi = mid
        else:
            return data[mid]
    return 0.0


@njit(cache=True, inline="always")
def _flip(x, f, r, i, indptr, indices, data):  # type: ignore[no-untyped-def]
    if x[r, i] == 1:
        x[r, i] = 0
        for p in range(indptr[i], indptr[i + 1]):
            f[r, indices[p]] -= data[p]
    else:
        x[r, i] = 1
        for p in range(indptr[i], indptr[i + 1]):
            f[r, indices[p]] += data[p]


@njit(cache=True, inline="always")
def _accept(delta, beta, rng, r):  # type: ignore[no-untyped-def]
    if delta <= 0.0:
        return True
    a = beta * delta
    if a > 40.0:
        return False
    return _uniform(rng, r) < np.exp(-a)


@njit(cache=True)
def compute_fields(x, h, indptr, indices, data, const):  # type: ignore[no-untyped-def]
    """Local fields ``f = h + J x`` and energies for every replica (exact, from scratch)."""
    n_rep, n = x.shape
    f = np.empty((n_rep, n), dtype=np.float64)
    e = np.empty(n_rep, dtype=np.float64)
    for r in prange(n_rep):
        for i in range(n):
            s = h[i]
            for p in range(indptr[i], indptr[i + 1]):
                s += data[p] * x[r, indices[p]]
            f[r, i] = s
        tot = const
        for i in range(n):
            if x[r, i] == 1:
                # f includes each pair from both ends, so halve the coupling part.
                tot += 0.5 * (f[r, i] + h[i])
        e[r] = tot
    return f, e


@njit(cache=True, inline="always")
def _propose_rows(kind, m, rng, r, perm, off, rows, newc, max_seg):  # type: ignore[no-untyped-def]
    """Fill rows/newc with a permutation-keeping move in a block; return how many rows change."""
    if kind == 0 or m < 3:
        a = _randint(rng, r, m)
        b = _randint(rng, r, m - 1)
        if b >= a:
            b += 1
        rows[0] = a
        newc[0] = perm[r, off + b]
        rows[1] = b
        newc[1] = perm[r, off + a]
        return 2
    span = min(m - 1, max_seg)
    # Log-uniform run length in 2 .. span+1: short runs (cheap, local) are common, but every
    # scale is tried as often as every other.
    length = int(2.0 * np.exp(_uniform(rng, r) * np.log((span + 2) / 2.0)))
    if length < 2:
        length = 2
    if length > span + 1:
        length = span + 1
    a = _randint(rng, r, m - length + 1)
    if kind == 1:
        for k in range(length):
            rows[k] = a + k
            newc[k] = perm[r, off + a + length - 1 - k]
        return length
    # Shift: rotate the run by s = 1..3 positions (or-opt of a short segment), either way.
    s = 1 + _randint(rng, r, min(3, length - 1))
    if _uniform(rng, r) < 0.5:
        s = length - s
    for k in range(length):
        rows[k] = a + k
        newc[k] = perm[r, off + a + (k + s) % length]
    return length


@njit(cache=True, inline="always")
def _rows_delta(  # type: ignore[no-untyped-def]
    r,
    cnt,
    rows,
    newc,
    perm,
    off,
    grid,
    goff,
    m,
    f,
    indptr,
    indices,
    data,
    rcptr,
    rcind,
    mark,
    old_v,
    new_v,
):
    """Energy change of giving block rows ``rows[:cnt]`` the columns ``newc[:cnt]``.

    Returns (delta, ok); ok is False when a new (row, column) has no variable.
    """
    delta = 0.0
    for k in range(cnt):
        row = rows[k]
        o = grid[goff + row * m + perm[r, off + row]]
        nv = grid[goff + row * m + newc[k]]
        if nv < 0:
            return 0.0, False
        old_v[k] = o
        new_v[k] = nv
        delta += f[r, nv] - f[r, o] - _coupling(indptr, indices, data, o, nv)
        mark[r, off + row] = k
    for k in range(cnt):
        g = off + rows[k]
        ok_ = old_v[k]
        nk = new_v[k]
        for p in range(rcptr[g], rcptr[g + 1]):
            l_ = mark[r, rcind[p]]
            if l_ > k:
                ol = old_v[l_]
                nl = new_v[l_]
                delta += (
                    _coupling(indptr, indices, data, ok_, ol)
                    - _coupling(indptr, indices, data, ok_, nl)
                    - _coupling(indptr, indices, data, nk, ol)
                    + _coupling(indptr, indices, data, nk, nl)
                )
    for k in range(cnt):
        mark[r, off + rows[k]] = -1
    return delta, True


@njit(cache=True)
def _sweep(  # type: ignore[no-untyped-def]
    r,
    beta,
    x,
    f,
    e,
    perm,
    hot,
    rng,
    mark,
    rows_buf,
    newc_buf,
    oldv_buf,
    newv_buf,
    indptr,
    indices,
    data,
    free,
    gptr,
    gvars,
    bm,
    boff,
    bgoff,
    grid,
    rcptr,
    rcind,
    p_swap,
    p_rev,
    max_seg,
):
    # Free variables: single flips.
    for t in range(free.shape[0]):
        i = free[t]
        d = f[r, i] if x[r, i] == 0 else -f[r, i]
        if _accept(d, beta, rng, r):
            _flip(x, f, r, i, indptr, indices, data)
            e[r] += d
    # One-way groups: exchange moves.
    for g in range(gptr.shape[0] - 1):
        size = gptr[g + 1] - gptr[g]
        if size < 2:
            continue
        for _ in range(size - 1):
            cur = hot[r, g]
            j = gvars[gptr[g] + _randint(rng, r, size)]
            if j == cur:
                continue
            d = f[r, j] - f[r, cur] - _coupling(indptr, indices, data, cur, j)
            if _accept(d, beta, rng, r):
                _flip(x, f, r, cur, indptr, indices, data)
                _flip(x, f, r, j, indptr, indices, data)
                hot[r, g] = j
                e[r] += d
    # Permutation blocks: row-set moves.
    for b in range(bm.shape[0]):
        m = bm[b]
        if m < 2:
            continue
        off = boff[b]
        goff = bgoff[b]
        for _ in range(m):
            u = _uniform(rng, r)
            kind = 0 if u < p_swap else (1 if u < p_swap + p_rev else 2)
            cnt = _propose_rows(kind, m, rng, r, perm, off, rows_buf[r], newc_buf[r], max_seg)
            d, ok = _rows_delta(
                r,
                cnt,
                rows_buf[r],
                newc_buf[r],
                perm,
                off,
                grid,
                goff,
                m,
                f,
                indptr,
                indices,
                data,
                rcptr,
                rcind,
                mark,
                oldv_buf[r],
                newv_buf[r],
            )
            if ok and _accept(d, beta, rng, r):
                for k in range(cnt):
                    _flip(x, f, r, oldv_buf[r, k], indptr, indices, data)
                    _flip(x, f, r, newv_buf[r, k], indptr, indices, data)
                for k in range(cnt):
                    perm[r, off + rows_buf[r, k]] = newc_buf[r, k]
                e[r] += d


@njit(cache=True, inline="always")
def _track_best(r, e, x, best_e, best_x, best_chunk, chunk_id):  # type: ignore[no-untyped-def]
    if e[r] < best_e[r] - 1e-9 * (1.0 + abs(best_e[r])):
        best_e[r] = e[r]
        best_x[r, :] = x[r, :]
        best_chunk[r] = chunk_id


@njit(cache=True, inline="always")
def _exchange_temperatures(parity, order, ladder, e, beta_of, ex_rng):  # type: ignore[no-untyped-def]
    """Replica exchange: swap temperatures between ladder neighbours (even or odd pairs)."""
    n_chains, n_temps = order.shape
    for c in range(n_chains):
        for k in range(parity, n_temps - 1, 2):
            r1 = order[c, k]
            r2 = order[c, k + 1]
            a = (ladder[k] - ladder[k + 1]) * (e[r1] - e[r2])
            if a >= 0.0 or _uniform(ex_rng, 0) < np.exp(a):
                order[c, k] = r2
                order[c, k + 1] = r1
                beta_of[r2] = ladder[k]
                beta_of[r1] = ladder[k + 1]


@njit(cache=True, parallel=True)
def run_chunk(  # type: ignore[no-untyped-def]
    n_rounds,
    round0,
    sweeps_per_round,
    chunk_id,
    x,
    f,
    e,
    perm,
    hot,
    rng,
    ex_rng,
    beta_of,
    ladder,
    order,
    best_e,
    best_x,
    best_chunk,
    mark,
    rows_buf,
    newc_buf,
    oldv_buf,
    newv_buf,
    indptr,
    indices,
    data,
    free,
    gptr,
    gvars,
    bm,
    boff,
    bgoff,
    grid,
    rcptr,
    rcind,
    p_swap,
    p_rev,
    max_seg,
):
    """Run ``n_rounds`` rounds: each replica does ``sweeps_per_round`` sweeps, then exchange.

    ``order[c, k]`` is the replica at temperature ``ladder[k]`` in chain ``c``; exchange swaps
    temperatures between neighbours on the ladder (states stay where they are).
    """
    n_rep = x.shape[0]
    for rnd in range(n_rounds):
        for r in prange(n_rep):
            for _ in range(sweeps_per_round):
                _sweep(
                    r,
                    beta_of[r],
                    x,
                    f,
                    e,
                    perm,
                    hot,
                    rng,
                    mark,
                    rows_buf,
                    newc_buf,
                    oldv_buf,
                    newv_buf,
                    indptr,
                    indices,
                    data,
                    free,
                    gptr,
                    gvars,
                    bm,
                    boff,
                    bgoff,
                    grid,
                    rcptr,
                    rcind,
                    p_swap,
                    p_rev,
                    max_seg,
                )
                _track_best(r, e, x, best_e, best_x, best_chunk, chunk_id)
        # The global round number, so the result does not depend on how rounds are chunked.
        _exchange_temperatures((round0 + rnd) & 1, order, ladder, e, beta_of, ex_rng)


@njit(cache=True)
def sample_deltas(  # type: ignore[no-untyped-def]
    n_samples,
    walk,
    x,
    f,
    perm,
    hot,
    rng,
    mark,
    rows_buf,
    newc_buf,
    oldv_buf,
    newv_buf,
    indptr,
    indices,
    data,
    free,
    gptr,
    gvars,
    bm,
    boff,
    bgoff,
    grid,
    rcptr,
    rcind,
    p_swap,
    p_rev,
    max_seg,
):
    """|energy change| of random moves from replica 0's state.

    With ``walk`` every move is applied (an infinite-temperature walk: deltas of random
    states); without, the state stays put (deltas around it). Used to set the temperature
    ladder from the problem's own scale.
    """
    out = np.full(n_samples, np.nan)
    n_free = free.shape[0]
    n_grp = gptr.shape[0] - 1
    n_blk = bm.shape[0]
    kinds = n_free + (n_grp if n_grp > 0 else 0) + n_blk
    if kinds == 0:
        return out
    r = 0
    for s in range(n_samples):
        pick = _randint(rng, r, kinds)
        if pick < n_free:
            i = free[pick]
            d = f[r, i] if x[r, i] == 0 else -f[r, i]
            out[s] = d
            if walk:
                _flip(x, f, r, i, indptr, indices, data)
        elif pick < n_free + n_grp:
            g = pick - n_free
            size = gptr[g + 1] - gptr[g]
            cur = hot[r, g]
            j = gvars[gptr[g] + _randint(rng, r, size)]
            if j == cur:
                continue
            d = f[r, j] - f[r, cur] - _coupling(indptr, indices, data, cur, j)
            out[s] = d
            if walk:
                _flip(x, f, r, cur, indptr, indices, data)
                _flip(x, f, r, j, indptr, indices, data)
                hot[r, g] = j
        else:
            b = pick - n_free - n_grp
            m = bm[b]
            if m < 2:
                continue
            off = boff[b]
            u = _uniform(rng, r)
            kind = 0 if u < p_swap else (1 if u < p_swap + p_rev else 2)
            cnt = _propose_rows(kind, m, rng, r, perm, off, rows_buf[r], newc_buf[r], max_seg)
            d, ok = _rows_delta(
                r,
                cnt,
                rows_buf[r],
                newc_buf[r],
                perm,
                off,
                grid,
                bgoff[b],
                m,
                f,
                indptr,
                indices,
                data,
                rcptr,
                rcind,
                mark,
                oldv_buf[r],
                newv_buf[r],
            )
            if not ok:
                continue
            out[s] = d
            if not walk:
                continue
            for k in range(cnt):
                _flip(x, f, r, oldv_buf[r, k], indptr, indices, data)
                _flip(x, f, r, newv_buf[r, k], indptr, indices, data)
            for k in range(cnt):
                perm[r, off + rows_buf[r, k]] = newc_buf[r, k]
    return out


# --- Dense row-pair mode -------------------------------------------------------------------
# When every variable sits in a permutation block, a state is just the column of each row, and
# a variable's local field is a sum over the rows coupled to its row:
#   f(g, c) = h(g, c) + sum_{g' ~ g} J[(g, c), (g', perm[g'])]  (+ same-row couplings).
# Storing the couplings of each coupled row pair as a dense (m x m) block makes every term one
# lookup, and an accepted move only rewrites the changed rows' columns: no field upkeep, which
# costs 2 x degree per changed row in the field mode (196 per row on the 10x10 path QUBO).


@njit(cache=True, inline="always")
def _dfield(r, g, c, perm, hg, rgoff, rm, rcptr, rcind, dd, doff, ds, soff, has_self):  # type: ignore[no-untyped-def]
    s = hg[rgoff[g] + c]
    for p in range(rcptr[g], rcptr[g + 1]):
        g2 = rcind[p]
        s += dd[doff[p] + c * rm[g2] + perm[r, g2]]
    if has_self:
        s += ds[soff[g] + c * rm[g] + perm[r, g]]
    return s


@njit(cache=True, inline="always")
def _dense_delta(  # type: ignore[no-untyped-def]
    r,
    cnt,
    rows,
    newc,
    perm,
    off,
    grid,
    goff,
    m,
    hg,
    rgoff,
    rm,
    rcptr,
    rcind,
    dd,
    doff,
    ds,
    soff,
    has_self,
    mark,
    oldc,
):
    """Energy change of giving block rows ``rows[:cnt]`` the columns ``newc[:cnt]``.

    Only the terms that touch a changed row differ: its linear term, its couplings to
    unchanged rows (new minus old column against their current column) and, counted once per
    pair, its couplings to other changed rows (new-new minus old-old). Returns (delta, ok); ok
    is False when a new (row, column) has no variable.
    """
    for k in range(cnt):
        if grid[goff + rows[k] * m + newc[k]] < 0:
            for q in range(k):
                mark[r, off + rows[q]] = -1
            return 0.0, False
        g = off + rows[k]
        oldc[k] = perm[r, g]
        # A row that keeps its column (the middle of an odd reversal) counts as unchanged.
        if oldc[k] != newc[k]:
            mark[r, g] = k
    delta = 0.0
    for k in range(cnt):
        g = off + rows[k]
        oc = oldc[k]
        nc = newc[k]
        if oc == nc:
            continue
        delta += hg[rgoff[g] + nc] - hg[rgoff[g] + oc]
        for p in range(rcptr[g], rcptr[g + 1]):
            g2 = rcind[p]
            l_ = mark[r, g2]
            base = doff[p]
            m2 = rm[g2]
            if l_ < 0:
                c2 = perm[r, g2]
                delta += dd[base + nc * m2 + c2] - dd[base + oc * m2 + c2]
            elif l_ > k:
                delta += dd[base + nc * m2 + newc[l_]] - dd[base + oc * m2 + oldc[l_]]
    for k in range(cnt):
        mark[r, off + rows[k]] = -1
    return delta, True


@njit(cache=True)
def _dense_sweep(  # type: ignore[no-untyped-def]
    r,
    beta,
    x,
    e,
    perm,
    rng,
    mark,
    rows_buf,
    newc_buf,
    oldc_buf,
    bm,
    boff,
    bgoff,
    grid,
    rcptr,
    rcind,
    hg,
    rgoff,
    rm,
    dd,
    doff,
    ds,
    soff,
    has_self,
    p_swap,
    p_rev,
    max_seg,
):
    for b in range(bm.shape[0]):
        m = bm[b]
        if m < 2:
            continue
        off = boff[b]
        goff = bgoff[b]
        for _ in range(m):
            u = _uniform(rng, r)
            kind = 0 if u < p_swap else (1 if u < p_swap + p_rev else 2)
            rows = rows_buf[r]
            newc = newc_buf[r]
            cnt = _propose_rows(kind, m, rng, r, perm, off, rows, newc, max_seg)
            d, ok = _dense_delta(
                r,
                cnt,
                rows,
                newc,
                perm,
                off,
                grid,
                goff,
                m,
                hg,
                rgoff,
                rm,
                rcptr,
                rcind,
                dd,
                doff,
                ds,
                soff,
                has_self,
                mark,
                oldc_buf[r],
            )
            if ok and _accept(d, beta, rng, r):
                for k in range(cnt):
                    row = rows[k]
                    x[r, grid[goff + row * m + oldc_buf[r, k]]] = 0
                for k in range(cnt):
                    row = rows[k]
                    x[r, grid[goff + row * m + newc[k]]] = 1
                    perm[r, off + row] = newc[k]
                e[r] += d


@njit(cache=True, parallel=True)
def run_chunk_dense(  # type: ignore[no-untyped-def]
    n_rounds,
    round0,
    sweeps_per_round,
    chunk_id,
    x,
    e,
    perm,
    rng,
    ex_rng,
    beta_of,
    ladder,
    order,
    best_e,
    best_x,
    best_chunk,
    mark,
    rows_buf,
    newc_buf,
    oldc_buf,
    bm,
    boff,
    bgoff,
    grid,
    rcptr,
    rcind,
    hg,
    rgoff,
    rm,
    dd,
    doff,
    ds,
    soff,
    has_self,
    p_swap,
    p_rev,
    max_seg,
):
    """Dense-mode twin of :func:`run_chunk` (same rounds, exchanges and best tracking)."""
    n_rep = x.shape[0]
    for rnd in range(n_rounds):
        for r in prange(n_rep):
            for _ in range(sweeps_per_round):
                _dense_sweep(
                    r,
                    beta_of[r],
                    x,
                    e,
                    perm,
                    rng,
                    mark,
                    rows_buf,
                    newc_buf,
                    oldc_buf,
                    bm,
                    boff,
                    bgoff,
                    grid,
                    rcptr,
                    rcind,
                    hg,
                    rgoff,
                    rm,
                    dd,
                    doff,
                    ds,
                    soff,
                    has_self,
                    p_swap,
                    p_rev,
                    max_seg,
                )
                _track_best(r, e, x, best_e, best_x, best_chunk, chunk_id)
        # The global round number, so the result does not depend on how rounds are chunked.
        _exchange_temperatures((round0 + rnd) & 1, order, ladder, e, beta_of, ex_rng)


@njit(cache=True)
def sample_deltas_dense(  # type: ignore[no-untyped-def]
    n_samples,
    walk,
    x,
    e,
    perm,
    rng,
    mark,
    rows_buf,
    newc_buf,
    oldc_buf,
    bm,
    boff,
    bgoff,
    grid,
    rcptr,
    rcind,
    hg,
    rgoff,
    rm,
    dd,
    doff,
    ds,
    soff,
    has_self,
    p_swap,
    p_rev,
    max_seg,
):
    """Dense-mode twin of :func:`sample_deltas`."""
    out = np.full(n_samples, np.nan)
    r = 0
    n_blk = bm.shape[0]
    for s in range(n_samples):
        b = _randint(rng, r, n_blk)
        m = bm[b]
        if m < 2:
            continue
        off = boff[b]
        goff = bgoff[b]
        u = _uniform(rng, r)
        kind = 0 if u < p_swap else (1 if u < p_swap + p_rev else 2)
        rows = rows_buf[r]
        newc = newc_buf[r]
        cnt = _propose_rows(kind, m, rng, r, perm, off, rows, newc, max_seg)
        d, ok = _dense_delta(
            r,
            cnt,
            rows,
            newc,
            perm,
            off,
            grid,
            goff,
            m,
            hg,
            rgoff,
            rm,
            rcptr,
            rcind,
            dd,
            doff,
            ds,
            soff,
            has_self,
            mark,
            oldc_buf[r],
        )
        if not ok:
            continue
        out[s] = d
        if not walk:
            continue
        for k in range(cnt):
            x[r, grid[goff + rows[k] * m + oldc_buf[r, k]]] = 0
        for k in range(cnt):
            x[r, grid[goff + rows[k] * m + newc[k]]] = 1
            perm[r, off + rows[k]] = newc[k]
        e[r] += d
    return out


# --- Table building (one pass over the couplings; numpy fancy indexing is ~20x slower) -------


@njit(cache=True)
def row_pair_mask(indptr, indices, var_row, n_rows):  # type: ignore[no-untyped-def]
    """``mask[g, g2]``: some variable of block row ``g`` couples to one of row ``g2 != g``."""
    mask = np.zeros((n_rows, n_rows), dtype=np.bool_)
    for v in range(indptr.shape[0] - 1):
        g = var_row[v]
        if g < 0:
            continue
        for p in range(indptr[v], indptr[v + 1]):
            g2 = var_row[indices[p]]
            if g2 >= 0 and g2 != g:
                mask[g, g2] = True
    return mask


@njit(cache=True)
def row_pairs_sparse(indptr, indices, var_row, order, n_rows):  # type: ignore[no-untyped-def]
    """Distinct coupled row pairs ``(g, g2)``, ``g2 != g``, in O(couplings) memory and time.

    ``order`` lists the variables sorted by row, so each row's variables are visited together
    and a per-row marker finds its distinct partner rows (the ``n_rows^2`` mask of
    :func:`row_pair_mask` would take gigabytes for batches of thousands of small blocks).
    Pairs come out grouped by ``g``; partner rows are not sorted.
    """
    seen = np.full(n_rows, -1, dtype=np.int64)
    cap = 16
    pa = np.empty(cap, dtype=np.int64)
    pb = np.empty(cap, dtype=np.int64)
    count = 0
    for t in range(order.shape[0]):
        v = order[t]
        g = var_row[v]
        if g < 0:
            continue
        for p in range(indptr[v], indptr[v + 1]):
            g2 = var_row[indices[p]]
            if g2 >= 0 and g2 != g and seen[g2] != g:
                seen[g2] = g
                if count == cap:
                    cap *= 2
                    na = np.empty(cap, dtype=np.int64)
                    nb = np.empty(cap, dtype=np.int64)
                    na[:count] = pa[:count]
                    nb[:count] = pb[:count]
                    pa = na
                    pb = nb
                pa[count] = g
                pb[count] = g2
                count += 1
    return pa[:count].copy(), pb[:count].copy()


@njit(cache=True)
def fill_dense(indptr, indices, data, var_row, var_col, rcptr, rcind, doff, rm, dd):  # type: ignore[no-untyped-def]
    """Scatter the CSR couplings between different block rows into the dense row-pair blocks.

    The row-pair entry ``g -> g2`` is found by binary search in the sorted ``rcind`` of row
    ``g`` (no ``n_rows^2`` index, so batches of many small blocks stay in the dense mode).
    """
    for v in range(indptr.shape[0] - 1):
        g = var_row[v]
        c = var_col[v]
        for p in range(indptr[v], indptr[v + 1]):
            u = indices[p]
            g2 = var_row[u]
            if g2 != g:
                lo = rcptr[g]
                hi = rcptr[g + 1]
                while lo < hi:
                    mid = (lo + hi) >> 1
                    if rcind[mid] < g2:
                        lo = mid + 1
                    else:
                        hi = mid
                dd[doff[lo] + c * rm[g2] + var_col[u]] = data[p]
