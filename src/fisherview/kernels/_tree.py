"""Gains of every leaf of a receding-horizon planning tree, with shared prefixes.

All segments of an M-ary depth-D tree are scored by a depth-first walk that applies each
segment's views once, on per-thread working copies of the map with undo logs (prefix
sharing). Oracle: scoring every leaf sequence on its own
(``ActivePlanner.leaf_gains_naive``), equal to 1e-15.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np
from numba import prange

from ._bound import bound_from_info
from ._types import JIT as _JIT
from ._walk import accumulate, bound_decrease, observed_info, view_begin, visible_row, walk_buffers


class TreeWork(NamedTuple):
    """Per-thread working copies of the map and undo logs of :func:`tree_gains`.

    The working copies must equal the map when :func:`tree_gains` is called, and are
    restored on return; the logs hold, per tree level, the first touch of each cell."""

    F: np.ndarray           #: (T, wny, wnx, 6) information
    b: np.ndarray           #: (T, wny, wnx) bounds
    stamp: np.ndarray       #: (T, wny, wnx) int64 id of the node that last touched the cell
    log_cell: np.ndarray    #: (T, D, cap) int64 window cell index (jj * wnx + ii)
    log_F: np.ndarray       #: (T, D, cap, 6) information before the touch
    log_b: np.ndarray       #: (T, D, cap) bound before the touch
    counters: np.ndarray    #: (T,) int64 stamp numbering, persisted across calls


# ------------------------------------------------------------------ planning trees
@nb.njit(**_JIT)
def _tree_apply(sc, prm, SP, SR, sid, bc, F, stamp, stamp_id, log_cell, log_F, log_b, lev, buf):
    """Apply the views of segment ``sid`` to the working map; log first touches at level
    ``lev``; return the area-weighted decrease of the bound (not yet divided by area)."""
    wnx = sc.wnx
    n = 0
    for v in range(SP.shape[1]):
        px, py, pz, Rk = SP[sid, v, 0], SP[sid, v, 1], SP[sid, v, 2], SR[sid, v]
        view = view_begin(sc, prm, px, py, pz, Rk, buf[0])
        for jj in range(view[1], view[2]):
            m = visible_row(sc, prm, px, py, pz, Rk, view, jj, buf)
            for q in range(m):
                ii = buf[3][q]
                f0, f1, f2, f3, f4, f5 = observed_info(sc, prm, jj, ii, px, py, pz, buf)
                Fc = F[jj, ii]
                if stamp[jj, ii] != stamp_id:
                    stamp[jj, ii] = stamp_id
                    log_cell[lev, n] = jj * wnx + ii
                    for c in range(6):
                        log_F[lev, n, c] = Fc[c]
                    log_b[lev, n] = bc[jj, ii]
                    n += 1
                accumulate(Fc, f0, f1, f2, f3, f4, f5)
    g = 0.0
    for e in range(n):
        c = log_cell[lev, e]
        jj = c // wnx
        ii = c - jj * wnx
        Fc = F[jj, ii]
        b_new = bound_from_info(Fc[0], Fc[1], Fc[2], Fc[3], Fc[4], Fc[5], prm.crit, prm.smax)
        g += bound_decrease(b_new, log_b[lev, e], sc.area_w[jj, ii], prm.phi_a)
        bc[jj, ii] = b_new
    return g, n


@nb.njit(**_JIT)
def _tree_undo(bc, F, log_cell, log_F, log_b, lev, n, wnx):
    for m in range(n):
        c = log_cell[lev, m]
        jj = c // wnx
        ii = c - jj * wnx
        for q in range(6):
            F[jj, ii, q] = log_F[lev, m, q]
        bc[jj, ii] = log_b[lev, m]


@nb.njit(parallel=True, **_JIT)
def tree_gains(sc, prm, SP, SR, feasible, M, D, work, unit_thread):
    """Gains (eq. 15) of every leaf sequence of a full M-ary planning tree of depth D.

    Segment ids: level l (0-based) holds M^(l+1) segments starting at sum_{i<=l-1} M^(i+1);
    within a level, the id of digits (m_0..m_l) is their base-M value. ``SP``/``SR`` hold
    each segment's view positions (n_seg, V, 3) and rotations (n_seg, V, 3, 3);
    ``feasible[sid]`` False prunes the subtree (gain -inf). Work is shared along prefixes:
    each segment's views are applied once, on the per-thread working copies of the map in
    ``work`` (a :class:`TreeWork`, equal to the map on entry and restored on return), with
    undo logs per level; ``work.counters`` persist the stamp numbering across calls
    (stamps of earlier calls must never be mistaken for the current node's). ``unit_thread`` (n_leaf / M^(D-2),) assigns each unit of leaves
    sharing their first min(D, 2) segments to a thread.
    """
    n_leaf = M ** D
    out = np.full(n_leaf, -np.inf)
    T = work.F.shape[0]
    wnx = sc.wnx
    counters = work.counters  # bound outside the parallel loop: a write through the tuple there is lost
    level_off = np.zeros(D + 1, dtype=np.int64)
    p = 1
    for l in range(D):
        p *= M
        level_off[l + 1] = level_off[l] + p
    for t in prange(T):
        F = work.F[t]
        bc = work.b[t]
        stamp = work.stamp[t]
        lc = work.log_cell[t]
        lF = work.log_F[t]
        lb = work.log_b[t]
        buf = walk_buffers(sc)
        digits = np.zeros(D, dtype=np.int64)
        nd = np.zeros(D, dtype=np.int64)
        nlog = np.zeros(D, dtype=np.int64)
        cum = np.zeros(D + 1)
        sid_id = counters[t]
        # leaves in lexicographic order; thread t takes the (root, child) units u with
        # unit_thread[u] == t (see balance_units), and still applies each prefix once
        unit = M ** (D - 2) if D >= 2 else 1
        applied = 0
        started = False
        for leaf in range(n_leaf):
            if unit_thread[leaf // unit] != t:
                continue
            rem = leaf
            for l in range(D - 1, -1, -1):
                nd[l] = rem % M
                rem //= M
            first = 0
            if started:
                first = D
                for l in range(D):
                    if nd[l] != digits[l]:
                        first = l
                        break
            started = True
            for l in range(applied - 1, first - 1, -1):
                _tree_undo(bc, F, lc, lF, lb, l, nlog[l], wnx)
                nlog[l] = 0
            applied = min(applied, first)
            for l in range(D):
                digits[l] = nd[l]
            ok = True
            for l in range(applied, D):
                idx = 0
                for i in range(l + 1):
                    idx = idx * M + digits[i]
                sid = level_off[l] + idx
                if not feasible[sid]:
                    ok = False
                    break
                sid_id += 1
                g, n = _tree_apply(sc, prm, SP, SR, sid, bc, F, stamp, sid_id, lc, lF, lb, l, buf)
                nlog[l] = n
                cum[l + 1] = cum[l] + g
                applied = l + 1
            if ok:
                out[leaf] = cum[D] / sc.total_area
        for l in range(applied - 1, -1, -1):
            _tree_undo(bc, F, lc, lF, lb, l, nlog[l], wnx)
            nlog[l] = 0
        counters[t] = sid_id
    return out



def leaf_segment_ids(M: int, D: int) -> np.ndarray:
    """(M^D, D) int64: the segment id at each level of every leaf, in the numbering of
    :func:`tree_gains` (level l holds M^(l+1) segments from sum_{i<l} M^(i+1); within
    a level, the id of digits (m_0..m_l) is their base-M value)."""
    level_off = np.cumsum([0] + [M ** (l + 1) for l in range(D)])
    leaves = np.arange(M ** D)
    out = np.zeros((M ** D, D), dtype=np.int64)
    for l in range(D):
        out[:, l] = level_off[l] + leaves // M ** (D - 1 - l)
    return out


def balance_units(seg_cost, M, D, T):
    """Assign the units of :func:`tree_gains` to T threads, costliest first to the least
    loaded. A unit is a (root, child) pair (a root when D = 1); its cost is that of its
    child and descendant segments, plus its root's the first time a thread gets the root.
    Returns (n_units,) int64 thread ids."""
    level_off = [0]
    for l in range(D):
        level_off.append(level_off[-1] + M ** (l + 1))
    if D == 1:
        cost = seg_cost[:M].astype(float)
        root_of = np.full(M, -1)
    else:
        cost = np.zeros(M * M)
        for u in range(M * M):
            c = float(seg_cost[level_off[1] + u])
            for l in range(2, D):
                per = M ** (l - 1)
                a = level_off[l] + u * per
                c += float(seg_cost[a:a + per].sum())
            cost[u] = c
        root_of = np.arange(M * M) // M
    load = np.zeros(T)
    roots = [set() for _ in range(T)]
    out = np.zeros(len(cost), dtype=np.int64)
    for u in np.argsort(-cost, kind="stable"):
        r = int(root_of[u])
        extra = np.array([0.0 if (r < 0 or r in roots[t]) else float(seg_cost[r]) for t in range(T)])
        t = int(np.argmin(load + extra))
        out[u] = t
        load[t] += cost[u] + extra[t]
        roots[t].add(r)
    return out


def tree_gains_by_sequences(utility, SP, SR, feasible, M, D) -> np.ndarray:
    """Every leaf sequence of a planning tree scored on its own by
    ``utility.sequence_gains`` (no shared prefixes): the reference of the tree kernel."""
    V = SP.shape[1]
    sids = leaf_segment_ids(M, D)
    ok = np.all(feasible[sids], axis=1)
    out = np.full(M ** D, -np.inf)
    good = np.flatnonzero(ok)
    if len(good) == 0:
        return out
    P = SP[sids[good]].reshape(-1, 3)
    R = SR[sids[good]].reshape(-1, 3, 3)
    offsets = np.arange(len(good) + 1, dtype=np.int64) * (D * V)
    out[good] = utility.sequence_gains(P, R, offsets)
    return out
