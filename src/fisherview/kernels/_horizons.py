"""Terrain tables for exact line-of-sight skipping: the max-mip pyramid and the near and
far horizons per ROI cell and azimuth sector.

Oracle: ``tests/reference.py`` (``bilinear``, ``line_of_sight_clear``); the tests check
that the horizons bound the terrain every ray samples, in every sector.
"""

from __future__ import annotations

import functools
import math

import numba as nb
import numpy as np
from numba import prange

from ._types import JIT as _JIT

def build_occlusion_tables(elevation: np.ndarray):
    """Max-mip pyramid of the bilinear terrain for exact line-of-sight skipping.

    Level ``l`` holds, per block of 2^l x 2^l patches (a patch is the square between four
    cell centres), the maximum height of the patches in the block **and the ring of one
    patch around it**, so a point anywhere in the closed block (even after rounding) is
    covered. Patches touching a NaN cell never block (-inf). Returns
    ``(mip, mip_offsets, mip_shapes)``: levels packed in one 1D array.
    """
    from scipy.ndimage import maximum_filter

    h = np.where(np.isfinite(elevation), elevation, np.nan)
    quad = np.stack([h[:-1, :-1], h[:-1, 1:], h[1:, :-1], h[1:, 1:]])
    pm = quad.max(axis=0)  # NaN if any corner is NaN
    pm = np.where(np.isfinite(pm), pm, -np.inf)
    dil = maximum_filter(pm, size=3, mode="constant", cval=-np.inf)
    levels = [dil]
    while max(levels[-1].shape) > 1:
        a = levels[-1]
        py, px = a.shape
        if py % 2:
            a = np.vstack([a, np.full((1, a.shape[1]), -np.inf)])
        if px % 2:
            a = np.hstack([a, np.full((a.shape[0], 1), -np.inf)])
        levels.append(a.reshape(a.shape[0] // 2, 2, a.shape[1] // 2, 2).max(axis=(1, 3)))
    offsets = np.cumsum([0] + [lv.size for lv in levels[:-1]]).astype(np.int64)
    shapes = np.array([lv.shape for lv in levels], dtype=np.int64)
    mip = np.concatenate([lv.ravel() for lv in levels])
    return mip, offsets, shapes


#: radius (patches) of the near-horizon quick accept
HORIZON_RADIUS = 4
#: azimuth sectors of the horizon tables (45° each, counter-clockwise from east)
N_SECTORS = 8
#: the far horizon reaches this many metres from the cell
FAR_RADIUS_M = 160.0
#: horizon tables hold ceil(H * HQ) as uint16 (H: height per cell), saturating
HQ = 256.0


def _box_sectors(x0, x1, y0, y1):
    """Bit mask of the azimuth sectors a closed box (relative to the apex, which it does
    not contain in its interior) touches, widened by 1e-7 rad so that a ray on a sector
    boundary sees the boxes of both sides."""
    if x0 < 0 < x1 and y0 < 0 < y1:
        return (1 << N_SECTORS) - 1
    width = 2.0 * math.pi / N_SECTORS
    corners = [(x, y) for x in (x0, x1) for y in (y0, y1) if (x, y) != (0.0, 0.0)]
    ac = math.atan2((y0 + y1) / 2, (x0 + x1) / 2)
    rel = [(math.atan2(y, x) - ac + math.pi) % (2 * math.pi) - math.pi for x, y in corners]
    lo, hi = ac + min(rel) - 1e-7, ac + max(rel) + 1e-7
    if hi - lo >= math.pi - 1e-6:
        return (1 << N_SECTORS) - 1
    mask = 0
    for k in range(math.floor(lo / width), math.floor(hi / width) + 1):
        mask |= 1 << (k % N_SECTORS)
    return mask


def _box_dist(x0, x1, y0, y1):
    dx = x0 if x0 > 0 else (-x1 if x1 < 0 else 0.0)
    dy = y0 if y0 > 0 else (-y1 if y1 < 0 else 0.0)
    return math.hypot(dx, dy), math.hypot(max(abs(x0), abs(x1)), max(abs(y0), abs(y1)))


@functools.lru_cache(maxsize=8)
def _near_stencil(radius: int):
    """Patches within ``radius`` cells of a cell node: offsets, distance (cells, at least
    1) and sector mask."""
    offs, dists, masks = [], [], []
    for oj in range(-radius, radius):
        for oi in range(-radius, radius):
            x0, x1, y0, y1 = float(oi), oi + 1.0, float(oj), oj + 1.0
            d, _ = _box_dist(x0, x1, y0, y1)
            if d > radius:
                continue
            offs.append((oj, oi))
            dists.append(max(1.0, d))
            masks.append(_box_sectors(x0, x1, y0, y1))
    return np.array(offs, dtype=np.int64), np.array(dists), np.array(masks, dtype=np.int64)


@functools.lru_cache(maxsize=8)
def _far_stencil(far_cells: int, nlev: int):
    """Blocks of the far horizon: distance bands [4 * 2^l, 8 * 2^l) cells from
    HORIZON_RADIUS out to ``far_cells``, band l made of level-l max-mip blocks (each with
    its ring of one patch), so a block is never large next to the distance. For each band
    and each position of the cell inside its level-l block, the blocks that reach into
    the band: offsets, distance (cells, at least HORIZON_RADIUS) and sector mask.
    Returns (levels, starts, dbj, dbi, dist, mask) with ``starts[b][sub]`` ranges."""
    levels, starts, dbj, dbi, dist, mask = [], [], [], [], [], []
    r_lo = float(HORIZON_RADIUS)
    lev = 0
    while r_lo < far_cells:
        r_hi = min(2.0 * r_lo, float(far_cells))
        lv = min(lev, nlev - 1)
        size = 1 << lv
        reach = int(r_hi // size) + 2
        st = []
        for oj in range(size):
            for oi in range(size):
                st.append(len(dist))
                for bj in range(-reach, reach + 1):
                    y0, y1 = bj * size - 1.0 - oj, (bj + 1) * size + 1.0 - oj
                    for bi in range(-reach, reach + 1):
                        x0, x1 = bi * size - 1.0 - oi, (bi + 1) * size + 1.0 - oi
                        dmin, dmax = _box_dist(x0, x1, y0, y1)
                        last = r_hi >= far_cells
                        if dmax < r_lo or dmin > r_hi or (dmin == r_hi and not last):
                            continue
                        dbj.append(bj)
                        dbi.append(bi)
                        dist.append(max(float(HORIZON_RADIUS), dmin))
                        mask.append(_box_sectors(x0, x1, y0, y1))
        st.append(len(dist))
        levels.append(lv)
        starts.append(np.array(st, dtype=np.int64))
        r_lo = r_hi
        lev += 1
    base = np.cumsum([0] + [len(x) for x in starts[:-1]]).astype(np.int64)
    return (np.array(levels, dtype=np.int64), base, np.concatenate(starts), np.array(dbj, dtype=np.int64),
            np.array(dbi, dtype=np.int64), np.array(dist), np.array(mask, dtype=np.int64))


def horizon_tables(elev, roi, win, mip, mip_off, mip_shape, res):
    """Near and far horizons of the ROI window cells per azimuth sector, each
    (N_SECTORS, wny, wnx) uint16 holding ceil(H * HQ) (H in height per cell, see
    :func:`_sector_horizons`), and the far reach (m). Outside the ROI: saturated."""
    far_cells = max(HORIZON_RADIUS + 1, int(FAR_RADIUS_M / res))
    offs, dists, masks = _near_stencil(HORIZON_RADIUS)
    levels, base, starts, dbj, dbi, fd, fm = _far_stencil(far_cells, int(mip_shape.shape[0]))
    near, far = _sector_horizons(elev, roi, int(win[0]), int(win[1]), int(win[2]), int(win[3]), offs, dists, masks,
                                 mip, mip_off, mip_shape, levels, base, starts, dbj, dbi, fd, fm)
    return near, far, far_cells * res


@nb.njit(inline="always", **_JIT)
def _quantize_up(h):
    q = math.ceil(h * HQ * (1.0 + 1e-12))
    return np.uint16(min(max(q, 0.0), 65535.0))


@nb.njit(parallel=True, **_JIT)
def _sector_horizons(elev, roi, wj0, wi0, wny, wnx, offs, dists, masks, mip, mip_off, mip_shape, levels, base, starts,
                     dbj, dbi, fdist, fmask):
    """Per ROI cell and azimuth sector s:

    * near: H_s = max(0, max over the patches p within HORIZON_RADIUS cells touching s of
      (max corner height of p - h_cell) / max(1, dist(cell, p))). A line-of-sight sample
      of a ray of sector s at 1 <= s_c <= HORIZON_RADIUS cells lies in such a patch, so a
      ray rising faster than H_s per cell is clear out to HORIZON_RADIUS.
    * far: the same over the blocks of :func:`_far_stencil` (the max-mip value of each
      covers the bilinear terrain in it, ring included) with distances of at least
      HORIZON_RADIUS: a ray of sector s rising faster than H_s is clear from
      HORIZON_RADIUS out to the far reach.
    """
    ny, nx = elev.shape
    near = np.full((N_SECTORS, wny, wnx), 65535, dtype=np.uint16)
    far = np.full((N_SECTORS, wny, wnx), 65535, dtype=np.uint16)
    for jj in prange(wny):
        H = np.zeros(N_SECTORS)
        G = np.zeros(N_SECTORS)
        for ii in range(wnx):
            j = jj + wj0
            i = ii + wi0
            if not roi[j, i]:
                continue
            hc = elev[j, i]
            for s in range(N_SECTORS):
                H[s] = 0.0
                G[s] = 0.0
            for e in range(offs.shape[0]):
                pj = j + offs[e, 0]
                pi = i + offs[e, 1]
                if pj < 0 or pi < 0 or pj >= ny - 1 or pi >= nx - 1:
                    continue
                m = max(max(elev[pj, pi], elev[pj, pi + 1]), max(elev[pj + 1, pi], elev[pj + 1, pi + 1]))
                if not (m > -np.inf):  # NaN corner: never blocks
                    continue
                v = (m - hc) / dists[e]
                mk = masks[e]
                for s in range(N_SECTORS):
                    if (mk >> s) & 1 and v > H[s]:
                        H[s] = v
            for b in range(levels.shape[0]):
                lv = levels[b]
                size = 1 << lv
                o = mip_off[lv]
                nby = mip_shape[lv, 0]
                nbx = mip_shape[lv, 1]
                bj0 = j >> lv
                bi0 = i >> lv
                sub = (j - (bj0 << lv)) * size + (i - (bi0 << lv))
                for e in range(starts[base[b] + sub], starts[base[b] + sub + 1]):
                    bj = bj0 + dbj[e]
                    bi = bi0 + dbi[e]
                    if bj < 0 or bi < 0 or bj >= nby or bi >= nbx:
                        continue
                    m = mip[o + bj * nbx + bi]
                    if not (m > -np.inf):
                        continue
                    v = (m - hc) / fdist[e]
                    mk = fmask[e]
                    for s in range(N_SECTORS):
                        if (mk >> s) & 1 and v > G[s]:
                            G[s] = v
            for s in range(N_SECTORS):
                near[s, jj, ii] = _quantize_up(H[s])
                far[s, jj, ii] = _quantize_up(G[s])
    return near, far
