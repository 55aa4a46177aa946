"""Which window cells a view may observe: the footprint of its frustum, row by row.

A view's possible cells are the convex hull of its frustum between the lowest and highest
ROI elevation (narrowed iteratively with a block table of ROI elevations), walked row by
row: an exact superset of the observed cells, so nothing is missed (the tests compare the
walk's result with the oracle's, which tests every cell).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._types import JIT as _JIT

ZBLOCK = 8  # window cells per block of the ROI elevation range table


def build_roi_elevation_blocks(elev_w: np.ndarray, roi_w: np.ndarray):
    """Min and max ROI elevation per block of ZBLOCK x ZBLOCK window cells (+inf/-inf
    for blocks without ROI cells)."""
    wny, wnx = roi_w.shape
    nby, nbx = -(-wny // ZBLOCK), -(-wnx // ZBLOCK)
    lo = np.full((nby * ZBLOCK, nbx * ZBLOCK), np.inf)
    hi = np.full((nby * ZBLOCK, nbx * ZBLOCK), -np.inf)
    lo[:wny, :wnx] = np.where(roi_w, elev_w, np.inf)
    hi[:wny, :wnx] = np.where(roi_w, elev_w, -np.inf)
    lo = lo.reshape(nby, ZBLOCK, nbx, ZBLOCK).min(axis=(1, 3))
    hi = hi.reshape(nby, ZBLOCK, nbx, ZBLOCK).max(axis=(1, 3))
    return np.ascontiguousarray(lo), np.ascontiguousarray(hi)


@nb.njit(**_JIT)
def _index_range(vmin, vmax, origin, res, offset, n):
    """Half-open index range [a, b) of cells (window offset ``offset``, n cells) whose
    centre coordinate lies in [vmin, vmax] (a little tolerance outwards)."""
    tol = 1e-7
    f0 = (vmin - origin) / res - 0.5 - offset - tol
    f1 = (vmax - origin) / res - 0.5 - offset + tol
    if not (f1 >= 0.0) or not (f0 <= n - 1.0):
        return 0, 0
    a = 0 if f0 <= 0.0 else int(math.ceil(f0))
    b = n if f1 >= n - 1.0 else int(math.floor(f1)) + 1
    return a, b


@nb.njit(**_JIT)
def footprint(sc, prm, px, py, pz, R, pts):
    """Region of the window that may hold cells the view observes.

    Fills ``pts`` (9, 2) with points whose convex hull contains the xy of every point of
    the frustum between the lowest and highest ROI elevation there (the slab is
    narrowed iteratively with the block table), and returns ``(npts, j0, j1, i0, i1)``:
    the hull's index box in window coordinates; ``npts == 0`` when the frustum is
    unbounded (use the box alone); an empty box when nothing can be seen.
    """
    wj0, wi0, wny, wnx = sc.wj0, sc.wi0, sc.wny, sc.wnx
    res = prm.res
    zlo = prm.zlo
    zhi = prm.zhi
    rng = prm.max_range
    npts = 0
    j0 = 0
    j1 = wny
    i0 = 0
    i1 = wnx
    for it in range(4):
        unbounded = pz < zlo
        ztop = min(zhi, pz)
        npts = 0
        xmin = np.inf
        xmax = -np.inf
        ymin = np.inf
        ymax = -np.inf
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                vx = sx * prm.tanh
                vy = sy * prm.tanv
                dx = R[0, 0] * vx + R[0, 1] * vy + R[0, 2]
                dy = R[1, 0] * vx + R[1, 1] * vy + R[1, 2]
                dz = R[2, 0] * vx + R[2, 1] * vy + R[2, 2]
                if dz >= -1e-12:
                    unbounded = True
                    continue
                for zz in (zlo, ztop):
                    t = max((zz - pz) / dz, 0.0)
                    x = px + t * dx
                    y = py + t * dy
                    pts[npts, 0] = x
                    pts[npts, 1] = y
                    npts += 1
                    xmin = min(xmin, x)
                    xmax = max(xmax, x)
                    ymin = min(ymin, y)
                    ymax = max(ymax, y)
        if unbounded:
            npts = 0
            xmin = -np.inf
            xmax = np.inf
            ymin = -np.inf
            ymax = np.inf
        if rng < np.inf:
            xmin = max(xmin, px - rng)
            xmax = min(xmax, px + rng)
            ymin = max(ymin, py - rng)
            ymax = min(ymax, py + rng)
        i0, i1 = _index_range(xmin, xmax, prm.x0, res, wi0, wnx)
        j0, j1 = _index_range(ymin, ymax, prm.y0, res, wj0, wny)
        if i1 <= i0 or j1 <= j0:
            return 0, 0, 0, 0, 0
        if unbounded:
            break
        # narrow the slab to the ROI elevations inside the box
        nlo = np.inf
        nhi = -np.inf
        for bj in range(j0 // ZBLOCK, (j1 - 1) // ZBLOCK + 1):
            for bi in range(i0 // ZBLOCK, (i1 - 1) // ZBLOCK + 1):
                nlo = min(nlo, sc.zblo[bj, bi])
                nhi = max(nhi, sc.zbhi[bj, bi])
        if nlo > nhi:
            return 0, 0, 0, 0, 0
        if nlo <= zlo and nhi >= zhi:
            break
        zlo = max(zlo, nlo)
        zhi = min(zhi, nhi)
    return npts, j0, j1, i0, i1


@nb.njit(inline="always", **_JIT)
def row_span(sc, prm, pts, npts, y, i0, i1):
    """Index range [a, b) of window row cells (centre ordinate ``y``) inside the convex
    hull of ``pts[:npts]``, clipped to [i0, i1)."""
    # fields first: a bundle still needed after a loop of an inlined helper is copied
    # at every call (measured: 2.5x slower row spans)
    x0, res, wi0, wnx = prm.x0, prm.res, sc.wi0, sc.wnx
    if npts == 0:
        return i0, i1
    xl = np.inf
    xr = -np.inf
    for a in range(npts):
        ya = pts[a, 1]
        xa = pts[a, 0]
        for b in range(a, npts):
            yb = pts[b, 1]
            if (ya - y) * (yb - y) > 0.0:
                continue
            xb = pts[b, 0]
            if ya == yb:
                xl = min(xl, min(xa, xb))
                xr = max(xr, max(xa, xb))
            else:
                x = xa + (y - ya) * (xb - xa) / (yb - ya)
                xl = min(xl, x)
                xr = max(xr, x)
    if xl > xr:
        return 0, 0
    slack = 1e-6 * res + 1e-9 * (abs(xl) + abs(xr))
    a, b = _index_range(xl - slack, xr + slack, x0, res, wi0, wnx)
    return max(a, i0), min(b, i1)


@nb.njit(parallel=True, **_JIT)
def segment_boxes(sc, prm, SP, SR, feasible):
    """Per segment: the summed footprint box sizes (cells) of its views, 0 if infeasible
    (an upper bound of the cells the segment touches, and a cost estimate)."""
    n, V = SP.shape[0], SP.shape[1]
    out = np.zeros(n, dtype=np.int64)
    for sid in nb.prange(n):
        if not feasible[sid]:
            continue
        pts = np.empty((9, 2))
        tot = 0
        for v in range(V):
            npts, j0, j1, i0, i1 = footprint(sc, prm, SP[sid, v, 0], SP[sid, v, 1], SP[sid, v, 2], SR[sid, v], pts)
            tot += max(0, j1 - j0) * max(0, i1 - i0)
        out[sid] = tot
    return out
