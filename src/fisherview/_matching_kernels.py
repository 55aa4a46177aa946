"""Numba kernels of the ``fisher-matched`` utility (model: :mod:`fisherview.matching`).

Oracles: :func:`fisherview.matching.matched_information_reference` (one cell, all its
observations at once) and ``MatchedFisherUtility.pair_gains_reference`` (each pair
committed on a copy); ``tests/test_matching_kernels.py`` keeps the straightforward
single-loop gain kernels, which the ones here equal bit for bit.

The gain kernels (issue 15) work per view in passes over buffers: the observations a
pair shares, compacted branch-free; their direction cosines; the match probability
(acos, log) only where the cosine passes; the information; then the bound of every
buffered cell at once (:func:`fisherview.kernels._bound.bound_e_select`, the E bound without branches, which LLVM
vectorises), summed in the observations' order. Views go to threads by estimated cost,
costliest first (:func:`thread_bins`), each thread with its own buffers. The slot memory
is stored slot by slot, ``slots[m, c]`` (slots, cells, 12), so a view's neighbouring cells
read neighbouring memory. Results equal the single loops' to the bit, whatever the
number of threads (each gain is summed by one thread, in order).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import prange

from . import kernels as K

_JIT = dict(cache=True, nogil=True, error_model="numpy")


@nb.njit(inline="always", **_JIT)
def _p_match(ax, ay, az, da, bx, by, bz, db, cos_max, th_max, ln_rmax):
    c = ax * bx + ay * by + az * bz
    if c <= cos_max:
        return 0.0
    th = math.acos(min(1.0, c))
    lr = abs(math.log(da / db))
    if lr >= ln_rmax:
        return 0.0
    u = th / th_max
    v = lr / ln_rmax
    return (1.0 - u * u) * (1.0 - v * v)


@nb.njit(**_JIT)
def bounds_of_columns(X, m, crit, smax, out):
    """out[j] = the bound of the matrix X[0:6, j] for j < m (X: (>= 6, >= m), rows the
    6 unique entries)."""
    x0, x1, x2, x3, x4, x5 = X[0], X[1], X[2], X[3], X[4], X[5]
    if crit == 0:
        for j in range(m):
            out[j] = K.bound_e_select(x0[j], x1[j], x2[j], x3[j], x4[j], x5[j], smax)
    else:
        for j in range(m):
            out[j] = K.bound_from_info(x0[j], x1[j], x2[j], x3[j], x4[j], x5[j], crit, smax)


@nb.njit(**_JIT)
def thread_bins(cost, T):
    """Units 0..n-1 with estimated ``cost`` to T threads, costliest first to the least
    loaded: (order, offsets), thread t's units ``order[offsets[t]:offsets[t + 1]]``."""
    n = cost.shape[0]
    load = np.zeros(T)
    tid = np.empty(n, dtype=np.int64)
    for u in np.argsort(-cost, kind="mergesort"):
        t = np.argmin(load)
        tid[u] = t
        load[t] += cost[u]
    offsets = np.zeros(T + 1, dtype=np.int64)
    for u in range(n):
        offsets[tid[u] + 1] += 1
    for t in range(T):
        offsets[t + 1] += offsets[t]
    fill = offsets[:T].copy()
    order = np.empty(n, dtype=np.int64)
    for u in range(n):
        order[fill[tid[u]]] = u
        fill[tid[u]] += 1
    return order, offsets


@nb.njit(inline="always", **_JIT)
def _rise(slots, m, c, t3):
    """What slot m's use probability rises by per unit match probability with a new
    observation: P(no match yet) = 1 - p_m (tracks of 2, ``t3`` false) or P(exactly one
    match yet) = slot 11 (tracks of 3)."""
    return slots[m, c, 11] if t3 else 1.0 - slots[m, c, 4]


@nb.njit(inline="always", **_JIT)
def use_probability(q0, q1, t3):
    """An observation's use probability from P(no match) ``q0`` and P(one match) ``q1``."""
    return 1.0 - q0 - q1 if t3 else 1.0 - q0


@nb.njit(inline="always", **_JIT)
def _slot_terms(e, c, dirs, dists, slots, nmem, Sx, dp, pmo, cos_max, th_max, ln_rmax, t3, dbl):
    """Observation e against cell c's remembered slots: ``Sx`` = Σ_m dp[m] F_m with
    ``dp[m]`` = rise_m p(e, m), the rise of slot m's use probability (:func:`_rise`), and
    ``pmo[m]`` = p(e, m); returns (Π_m (1 - p(e, m)), P(e matches exactly one slot)), e's
    P(no match) and P(one match). ``dbl`` (tracks of 3: e is of the initial pair's second
    view): a match counts twice, since COLMAP triangulates the initial pair's two-view
    tracks; it moves both ends from fewer than two matches straight to used."""
    for r in range(6):
        Sx[r] = 0.0
    q = 1.0
    w = 0.0
    for m in range(nmem[c]):
        pm = _p_match(dirs[e, 0], dirs[e, 1], dirs[e, 2], dists[e], slots[m, c, 0], slots[m, c, 1], slots[m, c, 2],
                      slots[m, c, 3], cos_max, th_max, ln_rmax)
        pmo[m] = pm
        dp[m] = 0.0
        if pm > 0.0:
            if dbl:
                w = w * (1.0 - pm)
                d = (1.0 - slots[m, c, 4] + slots[m, c, 11]) * pm
            else:
                w = w * (1.0 - pm) + q * pm
                d = _rise(slots, m, c, t3) * pm
            q *= 1.0 - pm
            dp[m] = d
            for r in range(6):
                Sx[r] += d * slots[m, c, 5 + r]
    return q, w


@nb.njit(inline="always", **_JIT)
def _cell_commit(e, c, dirs, dists, info6, F, b, slots, nmem, Fn, Sx, dp, pmo, crit, smax, cos_max, th_max, ln_rmax,
                 t3, dbl):
    """Commit observation e to cell c: its information, bound, the slots' match
    probabilities, and e remembered in a free slot (``Fn``, ``Sx``, ``dp``, ``pmo``: scratch)."""
    q, w = _slot_terms(e, c, dirs, dists, slots, nmem, Sx, dp, pmo, cos_max, th_max, ln_rmax, t3, dbl)
    pe = use_probability(q, w, t3)
    for r in range(6):
        Fn[r] = F[c, r] + Sx[r] + pe * info6[e, r]
    for m in range(nmem[c]):
        if t3:
            pm = pmo[m]
            q0 = 1.0 - slots[m, c, 4]
            slots[m, c, 11] = slots[m, c, 11] * (1.0 - pm) + (0.0 if dbl else q0 * pm)
            slots[m, c, 4] += q0 * pm
        else:
            slots[m, c, 4] += dp[m]
    for r in range(6):
        F[c, r] = Fn[r]
    b[c] = K.bound_from_info(Fn[0], Fn[1], Fn[2], Fn[3], Fn[4], Fn[5], crit, smax)
    if nmem[c] < slots.shape[0]:
        m = nmem[c]
        slots[m, c, 0] = dirs[e, 0]
        slots[m, c, 1] = dirs[e, 1]
        slots[m, c, 2] = dirs[e, 2]
        slots[m, c, 3] = dists[e]
        slots[m, c, 4] = 1.0 - q
        for r in range(6):
            slots[m, c, 5 + r] = info6[e, r]
        slots[m, c, 11] = w
        nmem[c] += 1


@nb.njit(parallel=True, **_JIT)
def matched_gains(offsets, cells, dirs, dists, info6, F, b, area, total, slots, nmem, dec, S1, q1, w1, poff, pmc, gsum,
                  box, wnx, T, crit, smax, cos_max, th_max, ln_rmax, t3, fl, dbl):
    """Single-view gains (``T`` threads); a bound counts only down to ``fl`` (the floor, m);
    ``dbl``: every view is scored as the initial pair's second (:func:`_slot_terms`). Per observation e it keeps what a pair needs again
    (:func:`matched_pair_gains`): ``dec[e]``, its area-weighted decrease; ``S1[e]``,
    ``q1[e]`` and ``w1[e]``, :func:`_slot_terms`' sum, product and P(one match); ``pmc[poff[e]:poff[e] + nmem[c]]``,
    its match probabilities with the cell's slots; per view, ``gsum[k]`` (Σ dec in
    order) and ``box[k]`` (as ``K.view_boxes``)."""
    n = offsets.shape[0] - 1
    out = np.zeros(n)
    cost = np.empty(n)
    nmax = 1
    for k in range(n):
        cost[k] = offsets[k + 1] - offsets[k]
        nmax = max(nmax, offsets[k + 1] - offsets[k])
    order, toff = thread_bins(cost, T)
    for t in prange(T):
        X = np.empty((6, nmax))
        bn = np.empty(nmax)
        dp = np.empty(slots.shape[0])
        for i in range(toff[t], toff[t + 1]):
            k = order[i]
            o0 = offsets[k]
            box[k, 0] = box[k, 2] = 1 << 40
            box[k, 1] = box[k, 3] = -(1 << 40)
            for e in range(o0, offsets[k + 1]):
                c = cells[e]
                jj = c // wnx
                ii = c - jj * wnx
                box[k, 0] = min(box[k, 0], jj)
                box[k, 1] = max(box[k, 1], jj)
                box[k, 2] = min(box[k, 2], ii)
                box[k, 3] = max(box[k, 3], ii)
                q, w = _slot_terms(e, c, dirs, dists, slots, nmem, S1[e], dp, pmc[poff[e]:poff[e] + nmem[c]], cos_max,
                                   th_max, ln_rmax, t3, dbl)
                q1[e] = q
                w1[e] = w
                pe = use_probability(q, w, t3)
                j = e - o0
                for r in range(6):
                    X[r, j] = F[c, r] + S1[e, r] + pe * info6[e, r]
            bounds_of_columns(X, offsets[k + 1] - o0, crit, smax, bn)
            g = 0.0
            for e in range(o0, offsets[k + 1]):
                c = cells[e]
                x = max(bn[e - o0], fl)
                bo = max(b[c], fl)
                dec[e] = (bo - x) * area[c] if x < bo else 0.0
                g += dec[e]
            gsum[k] = g
            out[k] = g / total
    return out


@nb.njit(**_JIT)
def matched_commit(offsets, cells, dirs, dists, info6, F, b, slots, nmem, counts, sel, crit, smax, cos_max, th_max,
                   ln_rmax, t3, fl, n0, ip):
    """Commit the views ``sel`` in order, ``n0`` views committed before (``ip``: the second
    view overall is the initial pair's, :func:`_slot_terms`; ``fl``, the gains' floor, does
    not change the state)."""
    Fn = np.empty(6)
    Sx = np.empty(6)
    dp = np.empty(slots.shape[0])
    pmo = np.empty(slots.shape[0])
    for q in range(sel.shape[0]):
        k = sel[q]
        dbl = ip and n0 + q == 1
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            _cell_commit(e, c, dirs, dists, info6, F, b, slots, nmem, Fn, Sx, dp, pmo, crit, smax, cos_max, th_max,
                         ln_rmax, t3, dbl)
            counts[c] += 1


@nb.njit(**_JIT)
def _slot_shift(slots, m, c, pa, t3):
    """How much observation ea, matching slot m with probability ``pa``, lowers the slot's
    rise (:func:`_rise`) for a later observation: (1 - p_m) pa, or for tracks of 3
    pa (P(one match) - P(no match)) (negative while the slot more likely has no match)."""
    if t3:
        return pa * (slots[m, c, 11] - (1.0 - slots[m, c, 4]))
    return (1.0 - slots[m, c, 4]) * pa


@nb.njit(**_JIT)
def _first_terms(offsets, cells, info6, F, slots, nmem, firsts, S1, q1, w1, poff, pmc, t3):
    """What the pairs need of their first views, per observation ea of a first view
    (row t, in the firsts' order): ``mark[q, c]`` = t for the cell c that first view q
    sees (else -1), ``ea_of[t]`` = ea, ``Fa[t, :6]`` = the cell's information with ea
    applied, ``Fa[t, 6]`` = ea's rise as a slot for the second view (:func:`_rise`),
    and the slots whose rise ea changed
    (:func:`_slot_shift` != 0; the others cannot change a pair): ``sm``, ``sd``, ``sF``
    (slot, shift, its information) at ``soff[t]:soff[t + 1]``."""
    nq = firsts.shape[0]
    mark = np.full((nq, F.shape[0]), -1, dtype=np.int64)
    nfo = 0
    nsl = 0
    for q in range(nq):
        for e in range(offsets[firsts[q]], offsets[firsts[q] + 1]):
            c = cells[e]
            nfo += 1
            for m in range(nmem[c]):
                if _slot_shift(slots, m, c, pmc[poff[e] + m], t3) != 0.0:
                    nsl += 1
    ea_of = np.empty(nfo, dtype=np.int64)
    Fa = np.empty((nfo, 7))
    soff = np.zeros(nfo + 1, dtype=np.int64)
    sm = np.empty(nsl, dtype=np.int64)
    sd = np.empty(nsl)
    sF = np.empty((nsl, 6))
    t = 0
    s = 0
    for q in range(nq):
        for e in range(offsets[firsts[q]], offsets[firsts[q] + 1]):
            c = cells[e]
            ea_of[t] = e
            pe = use_probability(q1[e], w1[e], t3)
            for r in range(6):
                Fa[t, r] = F[c, r] + S1[e, r] + pe * info6[e, r]
            Fa[t, 6] = w1[e] if t3 else q1[e]
            soff[t] = s
            for m in range(nmem[c]):
                d = _slot_shift(slots, m, c, pmc[poff[e] + m], t3)
                if d != 0.0:
                    sm[s] = m
                    sd[s] = d
                    for r in range(6):
                        sF[s, r] = slots[m, c, 5 + r]
                    s += 1
            mark[q, c] = t
            t += 1
    soff[t] = s
    return mark, ea_of, Fa, soff, sm, sd, sF


@nb.njit(parallel=True, **_JIT)
def matched_pair_gains(offsets, cells, dirs, dists, info6, F, b, area, total, slots, nmem, firsts, dec, S1, q1, w1,
                       poff, pmc, gsum, box, T, crit, smax, cos_max, th_max, ln_rmax, t3, fl, dbl):
    """out[q, k]: gain of the pair {firsts[q], k} (column firsts[q]: its single gain),
    from what :func:`matched_gains` kept per observation: only the cells both views see
    are scored again, the second view e after the first ea. Against the slots as ea left
    them, e's slot sum is ``S1[e]`` less the shift ea gave each slot's rise times p(e, m),
    and its product ``q1[e]`` times (1 - p(e, ea)) when ea is remembered; so no match
    probability but p(e, ea) is computed again. One unit per second view k, all first
    views in turn, so k's observations stay in cache; ``T`` threads. ``dbl`` (nothing
    committed yet, tracks of 3): the pair is the initial pair, its matches count twice
    (:func:`_slot_terms`); the caller passes it only then."""
    n = offsets.shape[0] - 1
    S = slots.shape[0]
    nq = firsts.shape[0]
    out = np.zeros((nq, n))
    mark, ea_of, Fa, soff, sm, sd, sF = _first_terms(offsets, cells, info6, F, slots, nmem, firsts, S1, q1, w1, poff,
                                                     pmc, t3)
    cost = np.zeros(n)
    nmax = 1
    for k in range(n):
        nk = offsets[k + 1] - offsets[k]
        nmax = max(nmax, nk)
        for q in range(nq):        # the scan, and the box overlap as the shared cells' estimate
            a = firsts[q]
            if k != a and not K.boxes_disjoint(box, a, k):
                cost[k] += 0.2 * nk + ((min(box[a, 1], box[k, 1]) - max(box[a, 0], box[k, 0]) + 1)
                                       * (min(box[a, 3], box[k, 3]) - max(box[a, 2], box[k, 2]) + 1))
    order, toff = thread_bins(cost, T)
    for t in prange(T):
        X = np.empty((10, nmax))      # per shared cell: the pair's information, b, area, dec[ea], dec[e]
        E = np.empty(nmax, dtype=np.int64)
        TA = np.empty(nmax, dtype=np.int64)
        PM = np.empty(nmax)
        CAND = np.empty(nmax, dtype=np.int64)
        bn = np.empty(nmax)
        for i in range(toff[t], toff[t + 1]):
            k = order[i]
            for q in range(nq):
                a = firsts[q]
                g = gsum[a] + gsum[k]
                if k == a:
                    out[q, k] = gsum[a] / total
                    continue
                if K.boxes_disjoint(box, a, k):
                    out[q, k] = g / total
                    continue
                mq = mark[q]
                ns = 0
                for e in range(offsets[k], offsets[k + 1]):     # the shared cells, compacted
                    ta = mq[cells[e]]
                    E[ns] = e
                    TA[ns] = ta
                    ns += ta >= 0
                for j in range(ns):
                    e = E[j]
                    ea = ea_of[TA[j]]
                    PM[j] = dirs[e, 0] * dirs[ea, 0] + dirs[e, 1] * dirs[ea, 1] + dirs[e, 2] * dirs[ea, 2]
                nc = 0
                for j in range(ns):     # p(e, ea) only where the first view is remembered and the cosine passes
                    CAND[nc] = j
                    nc += (PM[j] > cos_max) & (nmem[cells[E[j]]] < S)
                    PM[j] = 0.0
                for i2 in range(nc):
                    j = CAND[i2]
                    e = E[j]
                    ea = ea_of[TA[j]]
                    PM[j] = _p_match(dirs[e, 0], dirs[e, 1], dirs[e, 2], dists[e], dirs[ea, 0], dirs[ea, 1],
                                     dirs[ea, 2], dists[ea], cos_max, th_max, ln_rmax)
                # a cell without slots where e does not match ea: S1[e] = 0, q1[e] = 1, so the
                # pair's information is Fa, its term (dec[ea] - dec[ea]) - dec[e]; dropped when
                # that is exactly 0.0 (dec[e] = 0), adding it would not change g
                nk = 0
                for j in range(ns):
                    e = E[j]
                    E[nk] = e
                    TA[nk] = TA[j]
                    PM[nk] = PM[j]
                    nk += not (nmem[cells[e]] == 0 and PM[j] == 0.0 and dec[e] == 0.0)
                ns = nk
                for j in range(ns):
                    e = E[j]
                    ta = TA[j]
                    ea = ea_of[ta]
                    c = cells[e]
                    f0 = Fa[ta, 0] + S1[e, 0]
                    f1 = Fa[ta, 1] + S1[e, 1]
                    f2 = Fa[ta, 2] + S1[e, 2]
                    f3 = Fa[ta, 3] + S1[e, 3]
                    f4 = Fa[ta, 4] + S1[e, 4]
                    f5 = Fa[ta, 5] + S1[e, 5]
                    o = poff[e]
                    for s in range(soff[ta], soff[ta + 1]):
                        d = sd[s] * pmc[o + sm[s]]
                        if d != 0.0:
                            f0 -= d * sF[s, 0]
                            f1 -= d * sF[s, 1]
                            f2 -= d * sF[s, 2]
                            f3 -= d * sF[s, 3]
                            f4 -= d * sF[s, 4]
                            f5 -= d * sF[s, 5]
                    qk = q1[e]
                    wk = w1[e]
                    pm = PM[j]
                    if pm > 0.0:
                        if dbl:     # no slots: ea had no match, its use rises by pm
                            wk = wk * (1.0 - pm)
                            d = pm
                        else:
                            wk = wk * (1.0 - pm) + qk * pm
                            d = Fa[ta, 6] * pm
                        qk *= 1.0 - pm
                        f0 += d * info6[ea, 0]
                        f1 += d * info6[ea, 1]
                        f2 += d * info6[ea, 2]
                        f3 += d * info6[ea, 3]
                        f4 += d * info6[ea, 4]
                        f5 += d * info6[ea, 5]
                    pe = use_probability(qk, wk, t3)
                    X[0, j] = f0 + pe * info6[e, 0]
                    X[1, j] = f1 + pe * info6[e, 1]
                    X[2, j] = f2 + pe * info6[e, 2]
                    X[3, j] = f3 + pe * info6[e, 3]
                    X[4, j] = f4 + pe * info6[e, 4]
                    X[5, j] = f5 + pe * info6[e, 5]
                    X[6, j] = max(b[c], fl)
                    X[7, j] = area[c]
                    X[8, j] = dec[ea]
                    X[9, j] = dec[e]
                bounds_of_columns(X, ns, crit, smax, bn)
                xb, xa, xda, xde = X[6], X[7], X[8], X[9]
                for j in range(ns):
                    x = max(bn[j], fl)
                    bn[j] = ((xb[j] - x) * xa[j] if x < xb[j] else 0.0) - xda[j] - xde[j]
                for j in range(ns):
                    g += bn[j]
                out[q, k] = g / total
    return out


@nb.njit(**_JIT)
def matched_set_gains(offsets, cells, dirs, dists, info6, F, b, area, total, slots, nmem, set_offsets, crit, smax,
                      cos_max, th_max, ln_rmax, t3, fl, n0, ip):
    """Gains of view sets (views ``set_offsets[s]:set_offsets[s+1]`` of the observation
    lists, applied in order, ``n0`` views committed before; ``ip`` as :func:`matched_commit`):
    each set is committed in place with an undo log of the cells it touches, measured, and
    undone, so the state is unchanged afterwards."""
    n_sets = set_offsets.shape[0] - 1
    S = slots.shape[0]
    ncell = F.shape[0]
    out = np.zeros(n_sets)
    stamp = np.full(ncell, -1, dtype=np.int64)
    logc = np.empty(ncell, dtype=np.int64)
    logF = np.empty((ncell, 6))
    logb = np.empty(ncell)
    logn = np.empty(ncell, dtype=np.int64)
    logp = np.empty((ncell, S))
    logw = np.empty((ncell, S))
    Fn = np.empty(6)
    Sx = np.empty(6)
    dp = np.empty(S)
    pmo = np.empty(S)
    for s in range(n_sets):
        nlog = 0
        for k in range(set_offsets[s], set_offsets[s + 1]):
            dbl = ip and n0 + k - set_offsets[s] == 1
            for e in range(offsets[k], offsets[k + 1]):
                c = cells[e]
                if stamp[c] != s:
                    stamp[c] = s
                    logc[nlog] = c
                    for r in range(6):
                        logF[nlog, r] = F[c, r]
                    logb[nlog] = b[c]
                    logn[nlog] = nmem[c]
                    for m in range(nmem[c]):
                        logp[nlog, m] = slots[m, c, 4]
                        logw[nlog, m] = slots[m, c, 11]
                    nlog += 1
                _cell_commit(e, c, dirs, dists, info6, F, b, slots, nmem, Fn, Sx, dp, pmo, crit, smax, cos_max, th_max,
                             ln_rmax, t3, dbl)
        g = 0.0
        for q in range(nlog):
            c = logc[q]
            bo = max(logb[q], fl)
            bn = max(b[c], fl)
            if bn < bo:
                g += (bo - bn) * area[c]
            for r in range(6):
                F[c, r] = logF[q, r]
            b[c] = logb[q]
            for m in range(logn[q], nmem[c]):     # slots this set filled: empty again
                for r in range(12):
                    slots[m, c, r] = 0.0
            nmem[c] = logn[q]
            for m in range(logn[q]):
                slots[m, c, 4] = logp[q, m]
                slots[m, c, 11] = logw[q, m]
        out[s] = g / total
    return out
