"""Map updates and gains (paper eq. 11-12, 15, 19): apply views to the information of the
cells they observe, commit them or measure how much they would lower the bound.

Oracle: ``tests/reference.py`` (``information``, ``gain``), per cell and per view.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import prange

from ._bound import bound_from_info
from ._types import JIT as _JIT
from ._walk import accumulate, bound_decrease, cell_info, observed_info, view_begin, visible_row, walk_buffers


@nb.njit(parallel=True, **_JIT)
def gains_single(sc, prm, st, P, R):
    """Eq. 15 for each single view ``P[k], R[k]`` against the map state ``st``,
    area-weighted (eq. 19 units, metres). Returns array (n,)."""
    n = P.shape[0]
    out = np.zeros(n)
    for k in prange(n):
        buf = walk_buffers(sc)
        px, py, pz, Rk = P[k, 0], P[k, 1], P[k, 2], R[k]
        view = view_begin(sc, prm, px, py, pz, Rk, buf[0])
        g = 0.0
        for jj in range(view[1], view[2]):
            m = visible_row(sc, prm, px, py, pz, Rk, view, jj, buf)
            for q in range(m):
                ii = buf[3][q]
                f0, f1, f2, f3, f4, f5 = observed_info(sc, prm, jj, ii, px, py, pz, buf)
                F = st.info[jj, ii]
                b_new = bound_from_info(F[0] + f0, F[1] + f1, F[2] + f2, F[3] + f3, F[4] + f4, F[5] + f5,
                                        prm.crit, prm.smax)
                g += bound_decrease(b_new, st.bcache[jj, ii], sc.area_w[jj, ii], prm.phi_a)
        out[k] = g / sc.total_area
    return out


@nb.njit(parallel=True, **_JIT)
def gains_sets(sc, prm, st, P, R, offsets, n_chunks):
    """Eq. 15 for view sets: set s holds views ``offsets[s]:offsets[s+1]``, applied together."""
    n_sets = offsets.shape[0] - 1
    out = np.zeros(n_sets)
    wny, wnx = sc.wny, sc.wnx
    per = (n_sets + n_chunks - 1) // n_chunks
    for t in prange(n_chunks):
        scratch = np.zeros((wny, wnx, 6))
        stamp = np.full((wny, wnx), -1, dtype=np.int64)
        touched = np.empty(wny * wnx, dtype=np.int64)
        buf = walk_buffers(sc)
        for s in range(t * per, min((t + 1) * per, n_sets)):
            nt = 0
            for k in range(offsets[s], offsets[s + 1]):
                px, py, pz, Rk = P[k, 0], P[k, 1], P[k, 2], R[k]
                view = view_begin(sc, prm, px, py, pz, Rk, buf[0])
                for jj in range(view[1], view[2]):
                    m = visible_row(sc, prm, px, py, pz, Rk, view, jj, buf)
                    for q in range(m):
                        ii = buf[3][q]
                        f0, f1, f2, f3, f4, f5 = observed_info(sc, prm, jj, ii, px, py, pz, buf)
                        S = scratch[jj, ii]
                        if stamp[jj, ii] != s:
                            stamp[jj, ii] = s
                            for c in range(6):
                                S[c] = st.info[jj, ii, c]
                            touched[nt] = jj * wnx + ii
                            nt += 1
                        accumulate(S, f0, f1, f2, f3, f4, f5)
            g = 0.0
            for e in range(nt):
                jj = touched[e] // wnx
                ii = touched[e] % wnx
                S = scratch[jj, ii]
                b_new = bound_from_info(S[0], S[1], S[2], S[3], S[4], S[5], prm.crit, prm.smax)
                g += bound_decrease(b_new, st.bcache[jj, ii], sc.area_w[jj, ii], prm.phi_a)
            out[s] = g / sc.total_area
    return out


@nb.njit(**_JIT)
def add_views(sc, prm, st, P, R):
    """Commit views: accumulate their information, update counts and cached bounds."""
    touched = np.zeros((sc.wny, sc.wnx), dtype=np.bool_)
    buf = walk_buffers(sc)
    for k in range(P.shape[0]):
        px, py, pz, Rk = P[k, 0], P[k, 1], P[k, 2], R[k]
        view = view_begin(sc, prm, px, py, pz, Rk, buf[0])
        for jj in range(view[1], view[2]):
            m = visible_row(sc, prm, px, py, pz, Rk, view, jj, buf)
            for q in range(m):
                ii = buf[3][q]
                f0, f1, f2, f3, f4, f5 = observed_info(sc, prm, jj, ii, px, py, pz, buf)
                F = st.info[jj, ii]
                accumulate(F, f0, f1, f2, f3, f4, f5)
                st.counts[jj, ii] += 1
                touched[jj, ii] = True
    for jj in range(sc.wny):
        for ii in range(sc.wnx):
            if touched[jj, ii]:
                F = st.info[jj, ii]
                st.bcache[jj, ii] = bound_from_info(F[0], F[1], F[2], F[3], F[4], F[5], prm.crit, prm.smax)


@nb.njit(parallel=True, **_JIT)
def observation_weights(sc, prm, P, R):
    """(n_views, wny, wnx) incidence weight w of each ROI window cell in each view
    (0 where not observed)."""
    n = P.shape[0]
    out = np.zeros((n, sc.wny, sc.wnx))
    for k in prange(n):
        buf = walk_buffers(sc)
        px, py, pz, Rk = P[k, 0], P[k, 1], P[k, 2], R[k]
        view = view_begin(sc, prm, px, py, pz, Rk, buf[0])
        for jj in range(view[1], view[2]):
            m = visible_row(sc, prm, px, py, pz, Rk, view, jj, buf)
            for q in range(m):
                ii = buf[3][q]
                out[k, jj, ii] = buf[1][ii]
    return out


# ------------------------------------------------------------------ sparse observations
@nb.njit(parallel=True, **_JIT)
def count_observations(sc, prm, P, R):
    """Number of ROI window cells each view observes, (n,) int64."""
    n = P.shape[0]
    out = np.zeros(n, dtype=np.int64)
    for k in prange(n):
        buf = walk_buffers(sc)
        px, py, pz, Rk = P[k, 0], P[k, 1], P[k, 2], R[k]
        view = view_begin(sc, prm, px, py, pz, Rk, buf[0])
        c = 0
        for jj in range(view[1], view[2]):
            c += visible_row(sc, prm, px, py, pz, Rk, view, jj, buf)
        out[k] = c
    return out


@nb.njit(parallel=True, **_JIT)
def collect_observations(sc, prm, P, R, offsets, cells, weights, info6, dirs, dists):
    """Fill the sparse observation lists of each view k at ``offsets[k]:offsets[k+1]``:
    window cell index (jj * wnx + ii), incidence weight, information (6), unit direction
    cell→camera (3) and distance (m)."""
    n = P.shape[0]
    res = prm.res
    for k in prange(n):
        buf = walk_buffers(sc)
        px, py, pz, Rk = P[k, 0], P[k, 1], P[k, 2], R[k]
        view = view_begin(sc, prm, px, py, pz, Rk, buf[0])
        e = offsets[k]
        for jj in range(view[1], view[2]):
            m = visible_row(sc, prm, px, py, pz, Rk, view, jj, buf)
            j = jj + sc.wj0
            for q in range(m):
                ii = buf[3][q]
                i = ii + sc.wi0
                w = buf[1][ii]
                f0, f1, f2, f3, f4, f5 = cell_info(sc, prm, j, i, px, py, pz, w, buf[2][ii])
                cells[e] = jj * sc.wnx + ii
                weights[e] = w
                info6[e, 0] = f0
                info6[e, 1] = f1
                info6[e, 2] = f2
                info6[e, 3] = f3
                info6[e, 4] = f4
                info6[e, 5] = f5
                dx = px - (prm.x0 + (i + 0.5) * res)
                dy = py - (prm.y0 + (j + 0.5) * res)
                dz = pz - sc.elev[j, i]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                dirs[e, 0] = dx / d
                dirs[e, 1] = dy / d
                dirs[e, 2] = dz / d
                dists[e] = d
                e += 1


@nb.njit(inline="always", **_JIT)
def observation_decrease(sc, prm, st, c, info6, e, wnx):
    """Area-weighted decrease of window cell c's bound by observation e alone (eq. 15's
    summand, un-normalised)."""
    jj = c // wnx
    ii = c - jj * wnx
    F = st.info[jj, ii]
    b_new = bound_from_info(F[0] + info6[e, 0], F[1] + info6[e, 1], F[2] + info6[e, 2], F[3] + info6[e, 3],
                            F[4] + info6[e, 4], F[5] + info6[e, 5], prm.crit, prm.smax)
    return bound_decrease(b_new, st.bcache[jj, ii], sc.area_w[jj, ii], prm.phi_a)


@nb.njit(parallel=True, **_JIT)
def gains_from_observations(sc, prm, st, offsets, cells, info6):
    """Eq. 15 of single views given their sparse observation lists."""
    n = offsets.shape[0] - 1
    out = np.zeros(n)
    wnx = sc.wnx
    for k in prange(n):
        g = 0.0
        for e in range(offsets[k], offsets[k + 1]):
            g += observation_decrease(sc, prm, st, cells[e], info6, e, wnx)
        out[k] = g / sc.total_area
    return out


@nb.njit(**_JIT)
def add_from_observations(sc, prm, st, offsets, cells, info6, sel):
    """Commit the views ``sel`` given their sparse observation lists."""
    wnx = sc.wnx
    for q in range(sel.shape[0]):
        k = sel[q]
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            jj = c // wnx
            ii = c - jj * wnx
            F = st.info[jj, ii]
            for r in range(6):
                F[r] += info6[e, r]
            st.counts[jj, ii] += 1
            st.bcache[jj, ii] = bound_from_info(F[0], F[1], F[2], F[3], F[4], F[5], prm.crit, prm.smax)


@nb.njit(**_JIT)
def view_boxes(offsets, cells, wnx):
    """(n, 4) int64: per view of the observation lists, the window box of its cells
    (row min, row max, column min, column max); an empty view gets an empty box."""
    n = offsets.shape[0] - 1
    out = np.empty((n, 4), dtype=np.int64)
    for k in range(n):
        out[k, 0] = out[k, 2] = 1 << 40
        out[k, 1] = out[k, 3] = -(1 << 40)
        for e in range(offsets[k], offsets[k + 1]):
            jj = cells[e] // wnx
            ii = cells[e] - jj * wnx
            out[k, 0] = min(out[k, 0], jj)
            out[k, 1] = max(out[k, 1], jj)
            out[k, 2] = min(out[k, 2], ii)
            out[k, 3] = max(out[k, 3], ii)
    return out


@nb.njit(inline="always", **_JIT)
def boxes_disjoint(box, a, k):
    """Do views a and k of ``view_boxes`` see no common cell for certain?"""
    return box[a, 1] < box[k, 0] or box[k, 1] < box[a, 0] or box[a, 3] < box[k, 2] or box[k, 3] < box[a, 2]


@nb.njit(parallel=True, **_JIT)
def observation_decreases(sc, prm, st, offsets, cells, info6):
    """Per observation e of the sparse lists, the area-weighted decrease of its cell's
    bound were its view committed alone (the summands of eq. 15, un-normalised)."""
    n = offsets.shape[0] - 1
    wnx = sc.wnx
    dec = np.zeros(cells.shape[0])
    for k in prange(n):
        for e in range(offsets[k], offsets[k + 1]):
            dec[e] = observation_decrease(sc, prm, st, cells[e], info6, e, wnx)
    return dec


@nb.njit(parallel=True, **_JIT)
def pair_gains_from_observations(sc, prm, st, offsets, cells, info6, firsts):
    """Eq. 15 of the view pairs ``{firsts[q], k}`` for every view ``k``: out[q, k] (the
    single gain of ``firsts[q]`` where ``k == firsts[q]``), from the sparse observation
    lists. A pair's gain is the two single gains plus, on the cells both views see, the
    joint decrease minus the two single ones: only shared cells need a bound, and pairs
    whose cell boxes are disjoint none. Oracle: ``gains_arrays`` of the pair."""
    n = offsets.shape[0] - 1
    wnx = sc.wnx
    ncell = sc.wny * wnx
    box = view_boxes(offsets, cells, wnx)
    dec = observation_decreases(sc, prm, st, offsets, cells, info6)
    gsum = np.zeros(n)
    for k in range(n):
        for e in range(offsets[k], offsets[k + 1]):
            gsum[k] += dec[e]
    out = np.zeros((firsts.shape[0], n))
    mark = np.full(ncell, -1, dtype=np.int64)     # observation index of the first view per cell
    for q in range(firsts.shape[0]):
        a = firsts[q]
        for e in range(offsets[a], offsets[a + 1]):
            mark[cells[e]] = e
        for k in prange(n):
            if k == a:
                out[q, k] = gsum[a] / sc.total_area
                continue
            g = gsum[a] + gsum[k]
            if not boxes_disjoint(box, a, k):
                for e in range(offsets[k], offsets[k + 1]):
                    c = cells[e]
                    ea = mark[c]
                    if ea < 0:
                        continue
                    jj = c // wnx
                    ii = c - jj * wnx
                    F = st.info[jj, ii]
                    b = bound_from_info(F[0] + info6[e, 0] + info6[ea, 0], F[1] + info6[e, 1] + info6[ea, 1],
                                        F[2] + info6[e, 2] + info6[ea, 2], F[3] + info6[e, 3] + info6[ea, 3],
                                        F[4] + info6[e, 4] + info6[ea, 4], F[5] + info6[e, 5] + info6[ea, 5],
                                        prm.crit, prm.smax)
                    g += bound_decrease(b, st.bcache[jj, ii], sc.area_w[jj, ii], prm.phi_a) - dec[ea] - dec[e]
            out[q, k] = g / sc.total_area
        for e in range(offsets[a], offsets[a + 1]):
            mark[cells[e]] = -1
    return out
