"""Exact line of sight from a cell to a camera, fast.

Definition (the oracle ``tests/reference.py:line_of_sight_clear`` implements exactly
this): points on the segment L→P at horizontal distances ``s = k · res/2``, ``k = 2, 3,
...`` while ``s`` is below the horizontal length of the segment; it is blocked when any
such point is strictly below the bilinear terrain (between cell centres; patches touching
a NaN cell, and points off the grid, never block). A segment exactly vertical is clear.

The kernels return exactly what testing every sample would, by proofs that runs of
samples are clear: the near and far sector horizons (two look-ups), a geometric ladder of
ray pieces against max-mip blocks of their own scale, and a per-view clear height.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._horizons import HORIZON_RADIUS, HQ
from ._types import JIT as _JIT
from ._types import Relief


@nb.njit(inline="always", **_JIT)
def ray_sector(dx, dy):
    """Azimuth sector (0..N_SECTORS-1, 45° each from east, counter-clockwise) of (dx, dy)."""
    if dy >= 0.0:
        if dx > 0.0:
            return 0 if dy < dx else 1
        return 2 if dy > -dx else 3
    if dx < 0.0:
        return 4 if -dy < -dx else 5
    return 6 if -dy > dx else 7


@nb.njit(inline="always", **_JIT)
def _bilinear(elev, fx, fy):
    """Bilinear height at node coordinates (fx, fy); NaN off the patch grid."""
    ny, nx = elev.shape
    pi = math.floor(fx)
    pj = math.floor(fy)
    if pi < 0 or pj < 0 or pi >= nx - 1 or pj >= ny - 1:
        return np.nan
    i = int(pi)
    j = int(pj)
    tx = fx - pi
    ty = fy - pj
    return ((1.0 - tx) * (1.0 - ty) * elev[j, i] + tx * (1.0 - ty) * elev[j, i + 1]
            + (1.0 - tx) * ty * elev[j + 1, i] + tx * ty * elev[j + 1, i + 1])


@nb.njit(inline="always", **_JIT)
def relief_of(sc, prm):
    """The :class:`Relief` of a scene: what the ray tests read."""
    return Relief(sc.elev, sc.mip, sc.mip_off, sc.mip_shape, prm.x0, prm.y0, prm.res)


@nb.njit(inline="always", **_JIT)
def _ray_setup(rl, lx, ly, dxh, dyh, dist):
    """Node coordinates of the ray's foot and their change per horizontal metre:
    ``(fx0, fy0, ax, ay)``. Every sample test uses these same expressions, so the fast
    paths decide exactly as the sample-by-sample walk does."""
    res = rl.res
    return (lx - rl.x0) / res - 0.5, (ly - rl.y0) / res - 0.5, dxh / dist / res, dyh / dist / res


@nb.njit(inline="always", **_JIT)
def _piece_max(mip, mip_off, mip_shape, xa, xb, ya, yb, lev):
    """Upper bound of the bilinear terrain over the node-coordinate box spanned by
    (xa, ya) and (xb, yb), whose extent is at most 2^lev patches per axis: the max of
    the (at most 2 x 2) level-``lev`` mip blocks that cover it; -inf off the grid."""
    npy, npx = mip_shape[0, 0], mip_shape[0, 1]
    xl = min(xa, xb)
    xh = max(xa, xb)
    yl = min(ya, yb)
    yh = max(ya, yb)
    if not (xh >= 0.0 and yh >= 0.0 and xl < npx and yl < npy):  # off the grid nothing blocks
        return -np.inf
    lv = min(lev, mip_shape.shape[0] - 1)
    o = mip_off[lv]
    w = mip_shape[lv, 1]
    a0 = int(max(xl, 0.0)) >> lv
    a1 = int(min(xh, npx - 1.0)) >> lv
    b0 = int(max(yl, 0.0)) >> lv
    b1 = int(min(yh, npy - 1.0)) >> lv
    return max(max(mip[o + b0 * w + a0], mip[o + b0 * w + a1]), max(mip[o + b1 * w + a0], mip[o + b1 * w + a1]))


@nb.njit(**_JIT)
def ladder_clear(rl, lx, ly, lz, dxh, dyh, dist, kz, zclear):
    """Line of sight of a rising ray (kz >= 0) beyond its first HORIZON_RADIUS cells,
    exactly (module doc). The ray is cut into pieces of 2^lev cells, each tested against
    the (at most 2 x 2) level-``lev`` max-mip blocks covering it: a clear piece advances
    the ray and lets the next piece be twice as long (up to the distance travelled, a
    geometric ladder); a failing one is retried one level finer, and at single patches its
    samples are tested one by one. ``rl`` is the scene's :class:`Relief`."""
    res = rl.res
    step = 0.5 * res
    inv_step = 1.0 / step
    fx0, fy0, ax, ay = _ray_setup(rl, lx, ly, dxh, dyh, dist)
    s = HORIZON_RADIUS * res
    lev = 2  # 2^2 = HORIZON_RADIUS
    while s < dist:
        za = lz + kz * s
        if za >= zclear:
            return True
        sb = min(dist, s + (1 << lev) * res)
        if za >= _piece_max(rl.mip, rl.mip_off, rl.mip_shape, fx0 + ax * s, fx0 + ax * sb, fy0 + ay * s,
                            fy0 + ay * sb, lev):
            s = sb
            if (2 << lev) * res <= s:
                lev += 1
        elif lev > 0:
            lev -= 1
        else:
            for k in range(max(2, int(s * inv_step)), int(sb * inv_step) + 1):
                sk = k * step
                if sk >= dist:
                    break
                if lz + kz * sk < _bilinear(rl.elev, fx0 + ax * sk, fy0 + ay * sk):
                    return False
            s = sb
    return True


@nb.njit(**_JIT)
def line_of_sight_clear(rl, lx, ly, lz, px, py, pz, zclear):
    """True when the segment from (lx, ly, lz) to (px, py, pz) is not blocked (module doc).

    Returns exactly what testing every sample would: runs of samples are skipped only
    when they provably lie above the terrain (a max-mip pyramid walk). ``zclear`` is an
    upper bound of the terrain under the whole segment: a rising ray above it is clear.
    :func:`segment_clear` uses it for descending rays; rising ones take the ladder.
    ``rl`` is the scene's :class:`Relief`.
    """
    res = rl.res
    dxh = px - lx
    dyh = py - ly
    dist = math.sqrt(dxh * dxh + dyh * dyh)
    if dist < 1e-9:
        return True
    step = 0.5 * res
    dz = pz - lz
    kz = dz / dist          # rise per horizontal metre
    fx0, fy0, ax, ay = _ray_setup(rl, lx, ly, dxh, dyh, dist)
    inv_ax = 1.0 / ax if ax != 0.0 else 0.0
    inv_ay = 1.0 / ay if ay != 0.0 else 0.0
    inv_step = 1.0 / step
    mip, mip_off, mip_shape = rl.mip, rl.mip_off, rl.mip_shape
    k = 2
    lev = 0
    nlev = mip_shape.shape[0]
    npy, npx = mip_shape[0, 0], mip_shape[0, 1]
    while True:
        s = k * step
        if s >= dist:
            return True
        z = lz + kz * s
        if dz >= 0.0 and z >= zclear:
            return True
        fx = fx0 + ax * s
        fy = fy0 + ay * s
        pi = int(math.floor(fx))
        pj = int(math.floor(fy))
        if pi < 0 or pj < 0 or pi >= npx or pj >= npy:
            k += 1  # off the grid: nothing blocks here
            continue
        if lev < 0:
            h = _bilinear(rl.elev, fx, fy)
            if z < h:
                return False
            k += 1
            lev = 0
            continue
        size = 1 << lev
        bi = pi >> lev
        bj = pj >> lev
        s_exit = dist
        if ax > 0:
            s_exit = min(s_exit, s + ((bi + 1) * size - fx) * inv_ax)
        elif ax < 0:
            s_exit = min(s_exit, s + (bi * size - fx) * inv_ax)
        if ay > 0:
            s_exit = min(s_exit, s + ((bj + 1) * size - fy) * inv_ay)
        elif ay < 0:
            s_exit = min(s_exit, s + (bj * size - fy) * inv_ay)
        z_exit = lz + kz * s_exit
        if min(z, z_exit) >= mip[mip_off[lev] + bj * mip_shape[lev, 1] + bi]:
            k = max(k + 1, int(s_exit * inv_step) + 1)
            if lev + 1 < nlev:
                lev += 1
        else:
            lev -= 1


@nb.njit(inline="always", **_JIT)
def segment_clear(sc, prm, j, i, px, py, pz, zclear):
    """Line of sight from grid cell (j, i) (inside the ROI window) to P, exactly as the
    module doc defines it (see :func:`clear_from_tables`)."""
    return clear_from_tables(sc.elev, sc.hnear, sc.hfar, sc.mip, sc.mip_off, sc.mip_shape, prm.x0, prm.y0, prm.res,
                             sc.wj0, sc.wi0, sc.far_m, j, i, px, py, pz, zclear)


@nb.njit(inline="always", **_JIT)
def clear_from_tables(elev, hnear, hfar, mip, mip_off, mip_shape, x0, y0, res, wj0, wi0, far_m, j, i, px, py, pz,
                      zclear):
    """:func:`segment_clear` on the scene's arrays and scalars (the per-cell entry: a
    bundle kept alive through an inlined helper's loop is copied at every call): the near
    samples by the near horizon of the ray's sector (or one by one where it is steep),
    the rest by the far horizon when it suffices, else by the ladder."""
    lx = x0 + (i + 0.5) * res
    ly = y0 + (j + 0.5) * res
    lz = elev[j, i]
    dxh = px - lx
    dyh = py - ly
    dist = math.sqrt(dxh * dxh + dyh * dyh)
    if dist < 1e-9:
        return True
    kz = (pz - lz) / dist
    rl = Relief(elev, mip, mip_off, mip_shape, x0, y0, res)
    if kz < 0.0:  # descending ray (camera below the cell): the plain walk
        return line_of_sight_clear(rl, lx, ly, lz, px, py, pz, zclear)
    sec = ray_sector(dxh, dyh)
    jj = j - wj0
    ii = i - wi0
    kq = kz * res * HQ
    if not (kq > hnear[sec, jj, ii]):
        # steep terrain near the cell in the ray's sector: its samples one by one
        step = 0.5 * res
        fx0, fy0, ax, ay = _ray_setup(rl, lx, ly, dxh, dyh, dist)
        for k in range(2, 2 * HORIZON_RADIUS + 1):
            s = k * step
            if s >= dist:
                return True
            if lz + kz * s < _bilinear(elev, fx0 + ax * s, fy0 + ay * s):
                return False
    if dist <= far_m and kq > hfar[sec, jj, ii]:
        return True  # the far horizon covers the rest of the ray
    return ladder_clear(rl, lx, ly, lz, dxh, dyh, dist, kz, zclear)


@nb.njit(inline="always", **_JIT)
def cell_clear(sc, prm, j, i, px, py, pz, zclear):
    """Line of sight from grid cell (j, i) to P (True when occlusion is off)."""
    if not prm.occlusion:
        return True
    return segment_clear(sc, prm, j, i, px, py, pz, zclear)


@nb.njit(**_JIT)
def view_zclear(sc, prm, px, py, j0, j1, i0, i1):
    """Upper bound (m) of the terrain under every line of sight from the window box
    [j0, j1) x [i0, i1) to the camera at (px, py): max-mip query over their xy box."""
    mip, mip_off, mip_shape = sc.mip, sc.mip_off, sc.mip_shape
    res = prm.res
    fpx = (px - prm.x0) / res - 0.5
    fpy = (py - prm.y0) / res - 0.5
    a0 = min(float(i0 + sc.wi0), fpx) - 1.0
    a1 = max(float(i1 - 1 + sc.wi0), fpx) + 1.0
    b0 = min(float(j0 + sc.wj0), fpy) - 1.0
    b1 = max(float(j1 - 1 + sc.wj0), fpy) + 1.0
    npy, npx = mip_shape[0, 0], mip_shape[0, 1]
    pa0 = max(int(math.floor(a0)), 0)
    pa1 = min(int(math.floor(a1)), npx - 1)
    pb0 = max(int(math.floor(b0)), 0)
    pb1 = min(int(math.floor(b1)), npy - 1)
    if pa1 < pa0 or pb1 < pb0:
        return -np.inf
    lev = 0
    while lev + 1 < mip_shape.shape[0] and ((pa1 >> lev) - (pa0 >> lev) > 1 or (pb1 >> lev) - (pb0 >> lev) > 1):
        lev += 1
    z = -np.inf
    for bj in range(pb0 >> lev, (pb1 >> lev) + 1):
        for bi in range(pa0 >> lev, (pa1 >> lev) + 1):
            z = max(z, mip[mip_off[lev] + bj * mip_shape[lev, 1] + bi])
    return z
