"""Numba kernels of the information map (paper eq. 8-15, 19).

Everything here works on plain arrays. The public, documented entry point is
:class:`fisherview.information.InformationMap`; the slow, obvious reference these
kernels are tested against lives in ``tests/reference.py``.

Shared definitions (the reference implements exactly these):

* A cell (landmark at its centre ``L``) is *observed* by a view at ``P`` with rotation
  ``R = world_from_camera`` when, with ``c = Rᵀ (L - P)``: ``c_z > 0``,
  ``|c_x| <= c_z tan(hfov/2)``, ``|c_y| <= c_z tan(vfov/2)``; the angle α between the
  cell normal and ``P - L`` is below 90°; ``|L - P| <= max_range``; and, with occlusion
  on, the line of sight is clear.
* Line of sight: points on the segment L→P at horizontal distances ``s = k · res/2``,
  ``k = 2, 3, ...`` while ``s`` is below the horizontal length of the segment; it is
  blocked when any such point is strictly below the bilinear terrain (between cell
  centres; patches touching a NaN cell, and points off the grid, never block). A
  segment exactly vertical is clear.
* Observation information: ``w / (σ² d²) (I - u uᵀ)`` with ``u = (L - P)/d``,
  ``w = exp(-α² / (2 σ_k²))``.
* Bounds from the 6 unique entries (xx, xy, xz, yy, yz, zz) of the accumulated matrix:
  criterion 0 "E" = 1/sqrt(λ_min), 1 "diag" = sqrt(max diag F⁻¹), 2 "A" =
  sqrt(trace F⁻¹), 3 "D" = det(F)^(-1/6); clamped to ``sigma_max`` (non-positive or
  non-finite values count as ``sigma_max``).
"""

from __future__ import annotations

import functools
import math

import numba as nb
import numpy as np
from numba import prange

# indices into the float parameter vector
P_X0, P_Y0, P_RES, P_ZLO, P_ZHI, P_TANH, P_TANV, P_INVS2, P_TWOSK2, P_OCCL, P_RANGE, P_SMAX, P_CRIT = range(13)
#: P_WPOLY != 0: the incidence weight is evaluated with the Chebyshev series in
#: prm[P_WC:P_WC + W_DEG + 1] (see :func:`weight_series`), else with acos and exp
P_WPOLY = 13
P_WC = 14
W_DEG = 16
N_PARAMS = P_WC + W_DEG + 1

_JIT = dict(cache=True, nogil=True, error_model="numpy")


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
def ladder_clear(elev, mip, mip_off, mip_shape, prm, lx, ly, lz, dxh, dyh, dist, kz, zclear):
    """Line of sight of a rising ray (kz >= 0) beyond its first HORIZON_RADIUS cells,
    exactly (module doc). The ray is cut into pieces of 2^lev cells, each tested against
    the (at most 2 x 2) level-``lev`` max-mip blocks covering it: a clear piece advances
    the ray and lets the next piece be twice as long (up to the distance travelled, a
    geometric ladder); a failing one is retried one level finer, and at single patches its
    samples are tested one by one."""
    res = prm[P_RES]
    step = 0.5 * res
    inv_step = 1.0 / step
    # the expressions of line_of_sight_clear (and the reference) for the exact samples
    ax = dxh / dist / res
    ay = dyh / dist / res
    fx0 = (lx - prm[P_X0]) / res - 0.5
    fy0 = (ly - prm[P_Y0]) / res - 0.5
    s = HORIZON_RADIUS * res
    lev = 2  # 2^2 = HORIZON_RADIUS
    while s < dist:
        za = lz + kz * s
        if za >= zclear:
            return True
        sb = min(dist, s + (1 << lev) * res)
        if za >= _piece_max(mip, mip_off, mip_shape, fx0 + ax * s, fx0 + ax * sb, fy0 + ay * s, fy0 + ay * sb, lev):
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
                if lz + kz * sk < _bilinear(elev, fx0 + ax * sk, fy0 + ay * sk):
                    return False
            s = sb
    return True


@nb.njit(**_JIT)
def line_of_sight_clear(elev, mip, mip_off, mip_shape, prm, lx, ly, lz, px, py, pz, zclear):
    """True when the segment from (lx, ly, lz) to (px, py, pz) is not blocked (module doc).

    Returns exactly what testing every sample would: runs of samples are skipped only
    when they provably lie above the terrain (a max-mip pyramid walk). ``zclear`` is an
    upper bound of the terrain under the whole segment: a rising ray above it is clear.
    :func:`segment_clear` uses it for descending rays; rising ones take the ladder.
    """
    res = prm[P_RES]
    dxh = px - lx
    dyh = py - ly
    dist = math.sqrt(dxh * dxh + dyh * dyh)
    if dist < 1e-9:
        return True
    step = 0.5 * res
    dz = pz - lz
    kz = dz / dist          # rise per horizontal metre
    ax = dxh / dist / res   # change of node coordinates per horizontal metre
    ay = dyh / dist / res
    fx0 = (lx - prm[P_X0]) / res - 0.5
    fy0 = (ly - prm[P_Y0]) / res - 0.5
    inv_ax = 1.0 / ax if ax != 0.0 else 0.0
    inv_ay = 1.0 / ay if ay != 0.0 else 0.0
    inv_step = 1.0 / step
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
            h = _bilinear(elev, fx, fy)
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
def segment_clear(elev, occ, prm, j, i, px, py, pz, zclear):
    """Line of sight from grid cell (j, i) (in the ROI window of the horizon table) to P,
    exactly as the module doc defines it: the near samples by the near horizon of the
    ray's sector (or one by one where it is steep), the rest by the far horizon when it
    suffices, else by the ladder."""
    mip, mip_off, mip_shape, hnear, hfar, hoff, far_m = occ
    res = prm[P_RES]
    lx = prm[P_X0] + (i + 0.5) * res
    ly = prm[P_Y0] + (j + 0.5) * res
    lz = elev[j, i]
    dxh = px - lx
    dyh = py - ly
    dist = math.sqrt(dxh * dxh + dyh * dyh)
    if dist < 1e-9:
        return True
    kz = (pz - lz) / dist
    if kz < 0.0:  # descending ray (camera below the cell): the plain walk
        return line_of_sight_clear(elev, mip, mip_off, mip_shape, prm, lx, ly, lz, px, py, pz, zclear)
    sec = ray_sector(dxh, dyh)
    jj = j - hoff[0]
    ii = i - hoff[1]
    kq = kz * res * HQ
    if not (kq > hnear[sec, jj, ii]):
        # steep terrain near the cell in the ray's sector: its samples one by one (the
        # expressions of line_of_sight_clear, so the same decisions)
        step = 0.5 * res
        ax = dxh / dist / res
        ay = dyh / dist / res
        fx0 = (lx - prm[P_X0]) / res - 0.5
        fy0 = (ly - prm[P_Y0]) / res - 0.5
        for k in range(2, 2 * HORIZON_RADIUS + 1):
            s = k * step
            if s >= dist:
                return True
            if lz + kz * s < _bilinear(elev, fx0 + ax * s, fy0 + ay * s):
                return False
    if dist <= far_m and kq > hfar[sec, jj, ii]:
        return True  # the far horizon covers the rest of the ray
    return ladder_clear(elev, mip, mip_off, mip_shape, prm, lx, ly, lz, dxh, dyh, dist, kz, zclear)


# λ_min of a symmetric 3x3 matrix by the trigonometric formula needs cos(π/3 - acos(r)/3);
# as G(sqrt((1 - r)/2)) with G(u) = cos(π/3 - (2/3) asin u), which is analytic on [0, 1],
# it is one square root and a degree-18 polynomial (no libm call, short dependency chain),
# within 3e-15 of the libm composition (tests compare them).
def _eig_series(deg=18):
    """Power-basis coefficients in u of G(u) = cos(π/3 - (2/3) asin u) on [0, 1]."""
    from numpy.polynomial import Chebyshev, Polynomial
    g = lambda u: np.cos(np.pi / 3 - (2.0 / 3.0) * np.arcsin(np.clip(u, 0.0, 1.0)))  # noqa: E731
    ch = Chebyshev.interpolate(g, deg, domain=[0.0, 1.0])
    return tuple(float(c) for c in ch.convert(kind=Polynomial, domain=[0.0, 1.0], window=[0.0, 1.0]).coef)


#: _eig_series() as fitted once (literal, so results do not depend on the NumPy version)
_G = (0.5000000000000014, 0.5773502691890748, -0.11111111106537531,
      0.053458356625799536, -0.03292177828684379, 0.022867890383604622,
      -0.017067072212667924, 0.013348561564366954, -0.010740179635353054,
      0.008676163978969652, -0.006744197079617727, 0.004702834283785993,
      -0.0026305551199536583, 0.0009229752774301335, 4.410978994871417e-05,
      -0.00028998287100540944, 0.00018175024735300152, -5.5062143426192414e-05,
      7.027073910361842e-06)


@nb.njit(inline="always", **_JIT)
def _g_of_r(r):
    """cos(π/3 - acos(r)/3) for r in [-1, 1], as G(sqrt((1 - r)/2)) (acos r = 2 asin u)."""
    g0, g1, g2, g3, g4, g5, g6, g7, g8, g9, g10, g11, g12, g13, g14, g15, g16, g17, g18 = _G
    u = math.sqrt(0.5 * (1.0 - r))
    u2 = u * u
    u4 = u2 * u2
    u8 = u4 * u4
    u16 = u8 * u8
    e0 = (g0 + g1 * u) + (g2 + g3 * u) * u2
    e1 = (g4 + g5 * u) + (g6 + g7 * u) * u2
    e2 = (g8 + g9 * u) + (g10 + g11 * u) * u2
    e3 = (g12 + g13 * u) + (g14 + g15 * u) * u2
    return ((e0 + e1 * u4) + (e2 + e3 * u4) * u8) + ((g16 + g17 * u) + g18 * u2) * u16


@nb.njit(inline="always", **_JIT)
def bound_from_info(a, b, c, d, e, f, crit, smax):
    """Cramér-Rao bound (metres) of the symmetric matrix [[a b c][b d e][c e f]]."""
    if crit == 0:
        # λ_min <= 3 det / (sum of principal 2x2 minors): when that is below 1/smax²
        # the bound is clamped and no eigenvalue is needed
        c00 = d * f - e * e
        c11 = a * f - c * c
        c22 = a * d - b * b
        det = a * c00 + b * (c * e - b * f) + c * (b * e - c * d)
        if not (3.0 * det * smax * smax >= c00 + c11 + c22):
            return smax
        q = (a + d + f) / 3.0
        p1 = b * b + c * c + e * e
        aq = a - q
        dq = d - q
        fq = f - q
        p2 = aq * aq + dq * dq + fq * fq + 2.0 * p1
        if p2 <= 0.0:
            lam = q
        else:
            p = math.sqrt(p2 / 6.0)
            ip = 1.0 / p
            # det((A - qI)/p) / 2
            r = 0.5 * ip * ip * ip * (aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c))
            # λ_min = q + 2 p cos(acos(r)/3 + 2π/3) = q - 2 p cos(π/3 - acos(r)/3)
            lam = q - 2.0 * p * _g_of_r(min(max(r, -1.0), 1.0))
        if not (lam > 0.0):
            return smax
        val = 1.0 / math.sqrt(lam)
    else:
        c00 = d * f - e * e
        c11 = a * f - c * c
        c22 = a * d - b * b
        det = a * c00 + b * (c * e - b * f) + c * (b * e - c * d)
        if not (det > 0.0):
            return smax
        if crit == 1:
            val = math.sqrt(max(c00, max(c11, c22)) / det)
        elif crit == 2:
            val = math.sqrt((c00 + c11 + c22) / det)
        else:
            val = det ** (-1.0 / 6.0)
    if not (val < smax):
        return smax
    return val


def weight_series(sigma_k_rad: float, tol: float = 1e-12):
    """Power-basis coefficients a_0..a_W_DEG in c = cos α of a polynomial equal to the
    incidence weight w(c) = exp(-α² / (2 σ_k²)) on c in [0, 1] to ``tol`` (relative), as
    :func:`observe_row` evaluates it; None when no such polynomial of degree W_DEG exists.

    w is analytic in c on [0, 1] (α² is an even function of α, so a function of
    cos α, singular only at c = -1), so its Chebyshev interpolant converges fast and its
    power-basis coefficients stay small (their sum is about 1, so Estrin's scheme is
    stable); it replaces two libm calls per cell by arithmetic the compiler vectorises.
    Narrow σ_k (below about 24°, tiny weights at grazing angles) fail the check and
    keep acos/exp.
    """
    from numpy.polynomial import Chebyshev, Polynomial

    def exact(c):
        return np.exp(-np.arccos(np.clip(c, -1.0, 1.0)) ** 2 / (2.0 * sigma_k_rad ** 2))

    cheb = Chebyshev.interpolate(exact, W_DEG, domain=[0.0, 1.0])
    coef = cheb.convert(kind=Polynomial, domain=[0.0, 1.0], window=[0.0, 1.0]).coef
    coef = np.concatenate([coef, np.zeros(W_DEG + 1 - len(coef))])
    c = np.concatenate([np.linspace(0.0, 1.0, 20001), np.cos(np.linspace(0.0, np.pi / 2, 20001)), [1.0, 0.0]])
    want = exact(c)
    got = _estrin_np(coef, c)
    with np.errstate(all="ignore"):
        err = np.abs(got - want) / want
    if not np.all(np.isfinite(got)) or not (np.max(err) <= tol):
        return None
    return coef


def _estrin_np(a, c):
    """Degree-16 polynomial by Estrin's scheme, in :func:`observe_row`'s operation order."""
    c2 = c * c
    c4 = c2 * c2
    c8 = c4 * c4
    c16 = c8 * c8
    e = [a[2 * q] + a[2 * q + 1] * c for q in range(8)]
    f = [e[2 * q] + e[2 * q + 1] * c2 for q in range(4)]
    g = [f[0] + f[1] * c4, f[2] + f[3] * c4]
    return (g[0] + g[1] * c8) + a[16] * c16


@nb.njit(inline="always", **_JIT)
def _cell_geometry(erow, n0, n1, n2, rrow, ii, wi0, x0, res, dy, px, pz, r00, r01, r02, r10, r11, r12, r20, r21, r22,
                   tanh, tanv, rng2):
    """(passes the tests of observe_row, cos α, 1 / |L - P|) of window cell ii of a row."""
    i = ii + wi0
    dx = (x0 + (i + 0.5) * res) - px
    dz = erow[i] - pz
    cz = r02 * dx + r12 * dy + r22 * dz
    cx = r00 * dx + r10 * dy + r20 * dz
    cy = r01 * dx + r11 * dy + r21 * dz
    d2 = dx * dx + dy * dy + dz * dz
    idist = 1.0 / math.sqrt(d2)
    cosa = -(n0[i] * dx + n1[i] * dy + n2[i] * dz) * idist
    ok = rrow[ii] & (cz > 0.0) & (abs(cx) <= cz * tanh) & (abs(cy) <= cz * tanv) & (cosa > 0.0) & (d2 <= rng2)
    return ok, cosa, idist


@nb.njit(**_JIT)
def observe_row(elev, normals, roi_w, prm, j, jj, a, b, wi0, px, py, pz, R, W, ID):
    """Visibility tests without the line of sight, for window cells [a, b) of window row
    ``jj`` (grid row ``j``), seen from P with rotation R: ``W[ii]`` = incidence weight
    when the cell is in the ROI, inside the image, facing the camera and within range,
    else -1; ``ID[ii]`` = 1 / |L - P|. Branch-free, so it runs in SIMD lanes.
    ``normals`` is planar, (3, ny, nx)."""
    res = prm[P_RES]
    x0 = prm[P_X0]
    dy = (prm[P_Y0] + (j + 0.5) * res) - py
    tanh = prm[P_TANH]
    tanv = prm[P_TANV]
    rng = prm[P_RANGE]
    rng2 = rng * rng
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    erow = elev[j]
    n0 = normals[0, j]
    n1 = normals[1, j]
    n2 = normals[2, j]
    rrow = roi_w[jj]
    if prm[P_WPOLY] != 0.0:
        a0, a1, a2, a3 = prm[P_WC], prm[P_WC + 1], prm[P_WC + 2], prm[P_WC + 3]
        a4, a5, a6, a7 = prm[P_WC + 4], prm[P_WC + 5], prm[P_WC + 6], prm[P_WC + 7]
        a8, a9, a10, a11 = prm[P_WC + 8], prm[P_WC + 9], prm[P_WC + 10], prm[P_WC + 11]
        a12, a13, a14, a15, a16 = prm[P_WC + 12], prm[P_WC + 13], prm[P_WC + 14], prm[P_WC + 15], prm[P_WC + 16]
        for ii in range(a, b):
            ok, cosa, idist = _cell_geometry(erow, n0, n1, n2, rrow, ii, wi0, x0, res, dy, px, pz, r00, r01, r02, r10,
                                             r11, r12, r20, r21, r22, tanh, tanv, rng2)
            c = min(cosa, 1.0)
            c2 = c * c
            c4 = c2 * c2
            c8 = c4 * c4
            c16 = c8 * c8
            f0 = (a0 + a1 * c) + (a2 + a3 * c) * c2
            f1 = (a4 + a5 * c) + (a6 + a7 * c) * c2
            f2 = (a8 + a9 * c) + (a10 + a11 * c) * c2
            f3 = (a12 + a13 * c) + (a14 + a15 * c) * c2
            w = ((f0 + f1 * c4) + (f2 + f3 * c4) * c8) + a16 * c16
            W[ii] = w if ok else -1.0
            ID[ii] = idist
    else:
        for ii in range(a, b):
            ok, cosa, idist = _cell_geometry(erow, n0, n1, n2, rrow, ii, wi0, x0, res, dy, px, pz, r00, r01, r02, r10,
                                             r11, r12, r20, r21, r22, tanh, tanv, rng2)
            W[ii] = -1.0
            ID[ii] = idist
            if ok:
                alpha = math.acos(min(cosa, 1.0))
                W[ii] = math.exp(-alpha * alpha / prm[P_TWOSK2])


@nb.njit(inline="always", **_JIT)
def cell_clear(elev, occ, prm, j, i, px, py, pz, zclear):
    """Line of sight from grid cell (j, i) to P (True when occlusion is off)."""
    if prm[P_OCCL] == 0.0:
        return True
    return segment_clear(elev, occ, prm, j, i, px, py, pz, zclear)


@nb.njit(inline="always", **_JIT)
def cell_info(elev, prm, j, i, px, py, pz, w, idist):
    """The 6 unique entries of w / (σ² d²) (I - u uᵀ) of grid cell (j, i) seen from P."""
    res = prm[P_RES]
    dx = (prm[P_X0] + (i + 0.5) * res) - px
    dy = (prm[P_Y0] + (j + 0.5) * res) - py
    dz = elev[j, i] - pz
    s = w * prm[P_INVS2] * idist * idist
    ux = dx * idist
    uy = dy * idist
    uz = dz * idist
    return (s * (1.0 - ux * ux), -s * ux * uy, -s * ux * uz, s * (1.0 - uy * uy), -s * uy * uz,
            s * (1.0 - uz * uz))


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
def footprint(prm, win, zblo, zbhi, px, py, pz, R, pts):
    """Region of the window that may hold cells the view observes.

    Fills ``pts`` (9, 2) with points whose convex hull contains the xy of every point of
    the frustum between the lowest and highest ROI elevation there (the slab is
    narrowed iteratively with the block table), and returns ``(npts, j0, j1, i0, i1)``:
    the hull's index box in window coordinates; ``npts == 0`` when the frustum is
    unbounded (use the box alone); an empty box when nothing can be seen.
    """
    wj0, wi0, wny, wnx = win[0], win[1], win[2], win[3]
    res = prm[P_RES]
    zlo = prm[P_ZLO]
    zhi = prm[P_ZHI]
    rng = prm[P_RANGE]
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
                vx = sx * prm[P_TANH]
                vy = sy * prm[P_TANV]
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
        i0, i1 = _index_range(xmin, xmax, prm[P_X0], res, wi0, wnx)
        j0, j1 = _index_range(ymin, ymax, prm[P_Y0], res, wj0, wny)
        if i1 <= i0 or j1 <= j0:
            return 0, 0, 0, 0, 0
        if unbounded:
            break
        # narrow the slab to the ROI elevations inside the box
        nlo = np.inf
        nhi = -np.inf
        for bj in range(j0 // ZBLOCK, (j1 - 1) // ZBLOCK + 1):
            for bi in range(i0 // ZBLOCK, (i1 - 1) // ZBLOCK + 1):
                nlo = min(nlo, zblo[bj, bi])
                nhi = max(nhi, zbhi[bj, bi])
        if nlo > nhi:
            return 0, 0, 0, 0, 0
        if nlo <= zlo and nhi >= zhi:
            break
        zlo = max(zlo, nlo)
        zhi = min(zhi, nhi)
    return npts, j0, j1, i0, i1


@nb.njit(inline="always", **_JIT)
def row_span(pts, npts, y, prm, win, i0, i1):
    """Index range [a, b) of window row cells (centre ordinate ``y``) inside the convex
    hull of ``pts[:npts]``, clipped to [i0, i1)."""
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
    slack = 1e-6 * prm[P_RES] + 1e-9 * (abs(xl) + abs(xr))
    a, b = _index_range(xl - slack, xr + slack, prm[P_X0], prm[P_RES], win[1], win[3])
    return max(a, i0), min(b, i1)


# Each kernel below walks the same way over the cells a view may observe:
#   npts, j0, j1, i0, i1 = footprint(...); for each row: row_span(...), observe_row(...) (SIMD),
#   then per cell that passed: cell_clear(...) (line of sight), cell_info(...)
# (written out in every kernel: Numba generators and callbacks cost 30 % here).


@nb.njit(**_JIT)
def view_zclear(occ, prm, win, px, py, j0, j1, i0, i1):
    """Upper bound (m) of the terrain under every line of sight from the window box
    [j0, j1) x [i0, i1) to the camera at (px, py): max-mip query over their xy box."""
    mip, mip_off, mip_shape = occ[0], occ[1], occ[2]
    res = prm[P_RES]
    fpx = (px - prm[P_X0]) / res - 0.5
    fpy = (py - prm[P_Y0]) / res - 0.5
    a0 = min(float(i0 + win[1]), fpx) - 1.0
    a1 = max(float(i1 - 1 + win[1]), fpx) + 1.0
    b0 = min(float(j0 + win[0]), fpy) - 1.0
    b1 = max(float(j1 - 1 + win[0]), fpy) + 1.0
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


@nb.njit(parallel=True, **_JIT)
def gains_single(elev, normals, occ, roi_w, zblk, area_w, bcache, info, prm, win, P, R, total_area):
    """Eq. 15 for each single view ``P[k], R[k]`` against the current map, area-weighted
    (eq. 19 units, metres). Returns array (n,)."""
    n = P.shape[0]
    out = np.zeros(n)
    crit = int(prm[P_CRIT])
    smax = prm[P_SMAX]
    wj0, wi0 = win[0], win[1]
    for k in prange(n):
        px, py, pz = P[k, 0], P[k, 1], P[k, 2]
        Rk = R[k]
        pts = np.empty((9, 2))
        W = np.empty(win[3])
        ID = np.empty(win[3])
        npts, j0, j1, i0, i1 = footprint(prm, win, zblk[0], zblk[1], px, py, pz, Rk, pts)
        zc = view_zclear(occ, prm, win, px, py, j0, j1, i0, i1)
        g = 0.0
        for jj in range(j0, j1):
            a, b = row_span(pts, npts, prm[P_Y0] + (jj + wj0 + 0.5) * prm[P_RES], prm, win, i0, i1)
            observe_row(elev, normals, roi_w, prm, jj + wj0, jj, a, b, wi0, px, py, pz, Rk, W, ID)
            for ii in range(a, b):
                w = W[ii]
                if w < 0.0 or not cell_clear(elev, occ, prm, jj + wj0, ii + wi0, px, py, pz, zc):
                    continue
                f0, f1, f2, f3, f4, f5 = cell_info(elev, prm, jj + wj0, ii + wi0, px, py, pz, w, ID[ii])
                F = info[jj, ii]
                b_new = bound_from_info(F[0] + f0, F[1] + f1, F[2] + f2, F[3] + f3, F[4] + f4, F[5] + f5,
                                        crit, smax)
                b_old = bcache[jj, ii]
                if b_new < b_old:
                    g += (b_old - b_new) * area_w[jj, ii]
        out[k] = g / total_area
    return out


@nb.njit(parallel=True, **_JIT)
def gains_sets(elev, normals, occ, roi_w, zblk, area_w, bcache, info, prm, win, P, R, offsets, total_area,
               n_chunks):
    """Eq. 15 for view sets: set s holds views ``offsets[s]:offsets[s+1]``, applied together."""
    n_sets = offsets.shape[0] - 1
    out = np.zeros(n_sets)
    crit = int(prm[P_CRIT])
    smax = prm[P_SMAX]
    wj0, wi0, wny, wnx = win[0], win[1], win[2], win[3]
    per = (n_sets + n_chunks - 1) // n_chunks
    for t in prange(n_chunks):
        scratch = np.zeros((wny, wnx, 6))
        stamp = np.full((wny, wnx), -1, dtype=np.int64)
        touched = np.empty(wny * wnx, dtype=np.int64)
        pts = np.empty((9, 2))
        W = np.empty(win[3])
        ID = np.empty(win[3])
        for s in range(t * per, min((t + 1) * per, n_sets)):
            nt = 0
            for k in range(offsets[s], offsets[s + 1]):
                px, py, pz = P[k, 0], P[k, 1], P[k, 2]
                Rk = R[k]
                npts, j0, j1, i0, i1 = footprint(prm, win, zblk[0], zblk[1], px, py, pz, Rk, pts)
                zc = view_zclear(occ, prm, win, px, py, j0, j1, i0, i1)
                for jj in range(j0, j1):
                    a, b = row_span(pts, npts, prm[P_Y0] + (jj + wj0 + 0.5) * prm[P_RES], prm, win, i0, i1)
                    observe_row(elev, normals, roi_w, prm, jj + wj0, jj, a, b, wi0, px, py, pz, Rk, W, ID)
                    for ii in range(a, b):
                        w = W[ii]
                        if w < 0.0 or not cell_clear(elev, occ, prm, jj + wj0, ii + wi0, px, py, pz, zc):
                            continue
                        f0, f1, f2, f3, f4, f5 = cell_info(elev, prm, jj + wj0, ii + wi0, px, py, pz, w, ID[ii])
                        S = scratch[jj, ii]
                        if stamp[jj, ii] != s:
                            stamp[jj, ii] = s
                            for q in range(6):
                                S[q] = info[jj, ii, q]
                            touched[nt] = jj * wnx + ii
                            nt += 1
                        S[0] += f0
                        S[1] += f1
                        S[2] += f2
                        S[3] += f3
                        S[4] += f4
                        S[5] += f5
            g = 0.0
            for m in range(nt):
                jj = touched[m] // wnx
                ii = touched[m] % wnx
                S = scratch[jj, ii]
                b_new = bound_from_info(S[0], S[1], S[2], S[3], S[4], S[5], crit, smax)
                b_old = bcache[jj, ii]
                if b_new < b_old:
                    g += (b_old - b_new) * area_w[jj, ii]
            out[s] = g / total_area
    return out


@nb.njit(**_JIT)
def add_views(elev, normals, occ, roi_w, zblk, bcache, info, counts, prm, win, P, R):
    """Commit views: accumulate their information, update counts and cached bounds."""
    crit = int(prm[P_CRIT])
    smax = prm[P_SMAX]
    wj0, wi0, wny, wnx = win[0], win[1], win[2], win[3]
    touched = np.zeros((wny, wnx), dtype=np.bool_)
    pts = np.empty((9, 2))
    W = np.empty(win[3])
    ID = np.empty(win[3])
    for k in range(P.shape[0]):
        px, py, pz = P[k, 0], P[k, 1], P[k, 2]
        Rk = R[k]
        npts, j0, j1, i0, i1 = footprint(prm, win, zblk[0], zblk[1], px, py, pz, Rk, pts)
        zc = view_zclear(occ, prm, win, px, py, j0, j1, i0, i1)
        for jj in range(j0, j1):
            a, b = row_span(pts, npts, prm[P_Y0] + (jj + wj0 + 0.5) * prm[P_RES], prm, win, i0, i1)
            observe_row(elev, normals, roi_w, prm, jj + wj0, jj, a, b, wi0, px, py, pz, Rk, W, ID)
            for ii in range(a, b):
                w = W[ii]
                if w < 0.0 or not cell_clear(elev, occ, prm, jj + wj0, ii + wi0, px, py, pz, zc):
                    continue
                f0, f1, f2, f3, f4, f5 = cell_info(elev, prm, jj + wj0, ii + wi0, px, py, pz, w, ID[ii])
                F = info[jj, ii]
                F[0] += f0
                F[1] += f1
                F[2] += f2
                F[3] += f3
                F[4] += f4
                F[5] += f5
                counts[jj, ii] += 1
                touched[jj, ii] = True
    for jj in range(wny):
        for ii in range(wnx):
            if touched[jj, ii]:
                F = info[jj, ii]
                bcache[jj, ii] = bound_from_info(F[0], F[1], F[2], F[3], F[4], F[5], crit, smax)


@nb.njit(parallel=True, **_JIT)
def observation_weights(elev, normals, occ, roi_w, zblk, prm, win, P, R):
    """(n_views, wny, wnx) incidence weight w of each ROI window cell in each view
    (0 where not observed)."""
    n = P.shape[0]
    wj0, wi0, wny, wnx = win[0], win[1], win[2], win[3]
    out = np.zeros((n, wny, wnx))
    for k in prange(n):
        px, py, pz = P[k, 0], P[k, 1], P[k, 2]
        Rk = R[k]
        pts = np.empty((9, 2))
        W = np.empty(win[3])
        ID = np.empty(win[3])
        npts, j0, j1, i0, i1 = footprint(prm, win, zblk[0], zblk[1], px, py, pz, Rk, pts)
        zc = view_zclear(occ, prm, win, px, py, j0, j1, i0, i1)
        for jj in range(j0, j1):
            a, b = row_span(pts, npts, prm[P_Y0] + (jj + wj0 + 0.5) * prm[P_RES], prm, win, i0, i1)
            observe_row(elev, normals, roi_w, prm, jj + wj0, jj, a, b, wi0, px, py, pz, Rk, W, ID)
            for ii in range(a, b):
                if W[ii] >= 0.0 and cell_clear(elev, occ, prm, jj + wj0, ii + wi0, px, py, pz, zc):
                    out[k, jj, ii] = W[ii]
    return out


# ------------------------------------------------------------------ sparse observations
@nb.njit(parallel=True, **_JIT)
def count_observations(elev, normals, occ, roi_w, zblk, prm, win, P, R):
    """Number of ROI window cells each view observes, (n,) int64."""
    n = P.shape[0]
    wj0, wi0 = win[0], win[1]
    out = np.zeros(n, dtype=np.int64)
    for k in prange(n):
        px, py, pz = P[k, 0], P[k, 1], P[k, 2]
        Rk = R[k]
        pts = np.empty((9, 2))
        W = np.empty(win[3])
        ID = np.empty(win[3])
        npts, j0, j1, i0, i1 = footprint(prm, win, zblk[0], zblk[1], px, py, pz, Rk, pts)
        zc = view_zclear(occ, prm, win, px, py, j0, j1, i0, i1)
        c = 0
        for jj in range(j0, j1):
            a, b = row_span(pts, npts, prm[P_Y0] + (jj + wj0 + 0.5) * prm[P_RES], prm, win, i0, i1)
            observe_row(elev, normals, roi_w, prm, jj + wj0, jj, a, b, wi0, px, py, pz, Rk, W, ID)
            for ii in range(a, b):
                if W[ii] >= 0.0 and cell_clear(elev, occ, prm, jj + wj0, ii + wi0, px, py, pz, zc):
                    c += 1
        out[k] = c
    return out


@nb.njit(parallel=True, **_JIT)
def collect_observations(elev, normals, occ, roi_w, zblk, prm, win, P, R, offsets, cells, weights, info6, dirs,
                         dists):
    """Fill the sparse observation lists of each view k at ``offsets[k]:offsets[k+1]``:
    window cell index (jj * wnx + ii), incidence weight, information (6), unit direction
    cell→camera (3) and distance (m)."""
    n = P.shape[0]
    wj0, wi0, wnx = win[0], win[1], win[3]
    res = prm[P_RES]
    for k in prange(n):
        px, py, pz = P[k, 0], P[k, 1], P[k, 2]
        Rk = R[k]
        pts = np.empty((9, 2))
        W = np.empty(win[3])
        ID = np.empty(win[3])
        npts, j0, j1, i0, i1 = footprint(prm, win, zblk[0], zblk[1], px, py, pz, Rk, pts)
        zc = view_zclear(occ, prm, win, px, py, j0, j1, i0, i1)
        e = offsets[k]
        for jj in range(j0, j1):
            a, b = row_span(pts, npts, prm[P_Y0] + (jj + wj0 + 0.5) * res, prm, win, i0, i1)
            observe_row(elev, normals, roi_w, prm, jj + wj0, jj, a, b, wi0, px, py, pz, Rk, W, ID)
            for ii in range(a, b):
                w = W[ii]
                if w < 0.0 or not cell_clear(elev, occ, prm, jj + wj0, ii + wi0, px, py, pz, zc):
                    continue
                f0, f1, f2, f3, f4, f5 = cell_info(elev, prm, jj + wj0, ii + wi0, px, py, pz, w, ID[ii])
                cells[e] = jj * wnx + ii
                weights[e] = w
                info6[e, 0] = f0
                info6[e, 1] = f1
                info6[e, 2] = f2
                info6[e, 3] = f3
                info6[e, 4] = f4
                info6[e, 5] = f5
                dx = px - (prm[P_X0] + (ii + wi0 + 0.5) * res)
                dy = py - (prm[P_Y0] + (jj + wj0 + 0.5) * res)
                dz = pz - elev[jj + wj0, ii + wi0]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                dirs[e, 0] = dx / d
                dirs[e, 1] = dy / d
                dirs[e, 2] = dz / d
                dists[e] = d
                e += 1


@nb.njit(parallel=True, **_JIT)
def gains_from_observations(offsets, cells, info6, area_w, bcache, info, crit, smax, total_area, wnx):
    """Eq. 15 of single views given their sparse observation lists."""
    n = offsets.shape[0] - 1
    out = np.zeros(n)
    for k in prange(n):
        g = 0.0
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            jj = c // wnx
            ii = c - jj * wnx
            F = info[jj, ii]
            b_new = bound_from_info(F[0] + info6[e, 0], F[1] + info6[e, 1], F[2] + info6[e, 2], F[3] + info6[e, 3],
                                    F[4] + info6[e, 4], F[5] + info6[e, 5], crit, smax)
            b_old = bcache[jj, ii]
            if b_new < b_old:
                g += (b_old - b_new) * area_w[jj, ii]
        out[k] = g / total_area
    return out


@nb.njit(**_JIT)
def add_from_observations(offsets, cells, info6, sel, bcache, info, counts, crit, smax, wnx):
    """Commit the views ``sel`` given their sparse observation lists."""
    for q in range(sel.shape[0]):
        k = sel[q]
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            jj = c // wnx
            ii = c - jj * wnx
            F = info[jj, ii]
            for r in range(6):
                F[r] += info6[e, r]
            counts[jj, ii] += 1
            bcache[jj, ii] = bound_from_info(F[0], F[1], F[2], F[3], F[4], F[5], crit, smax)


# ------------------------------------------------------------------ planning trees
@nb.njit(**_JIT)
def _tree_apply(elev, normals, occ, roi_w, zblk, area_w, prm, win, SP, SR, sid, bc, F, stamp, stamp_id,
                log_cell, log_F, log_b, lev):
    """Apply the views of segment ``sid`` to the working map; log first touches at level
    ``lev``; return the area-weighted decrease of the bound (not yet divided by area)."""
    crit = int(prm[P_CRIT])
    smax = prm[P_SMAX]
    wj0, wi0, wnx = win[0], win[1], win[3]
    n = 0
    pts = np.empty((9, 2))
    W = np.empty(win[3])
    ID = np.empty(win[3])
    for v in range(SP.shape[1]):
        px, py, pz = SP[sid, v, 0], SP[sid, v, 1], SP[sid, v, 2]
        Rk = SR[sid, v]
        npts, j0, j1, i0, i1 = footprint(prm, win, zblk[0], zblk[1], px, py, pz, Rk, pts)
        zc = view_zclear(occ, prm, win, px, py, j0, j1, i0, i1)
        for jj in range(j0, j1):
            a, b = row_span(pts, npts, prm[P_Y0] + (jj + wj0 + 0.5) * prm[P_RES], prm, win, i0, i1)
            observe_row(elev, normals, roi_w, prm, jj + wj0, jj, a, b, wi0, px, py, pz, Rk, W, ID)
            for ii in range(a, b):
                w = W[ii]
                if w < 0.0 or not cell_clear(elev, occ, prm, jj + wj0, ii + wi0, px, py, pz, zc):
                    continue
                f0, f1, f2, f3, f4, f5 = cell_info(elev, prm, jj + wj0, ii + wi0, px, py, pz, w, ID[ii])
                Fc = F[jj, ii]
                if stamp[jj, ii] != stamp_id:
                    stamp[jj, ii] = stamp_id
                    log_cell[lev, n] = jj * wnx + ii
                    for q in range(6):
                        log_F[lev, n, q] = Fc[q]
                    log_b[lev, n] = bc[jj, ii]
                    n += 1
                Fc[0] += f0
                Fc[1] += f1
                Fc[2] += f2
                Fc[3] += f3
                Fc[4] += f4
                Fc[5] += f5
    g = 0.0
    for m in range(n):
        c = log_cell[lev, m]
        jj = c // wnx
        ii = c - jj * wnx
        Fc = F[jj, ii]
        b_new = bound_from_info(Fc[0], Fc[1], Fc[2], Fc[3], Fc[4], Fc[5], crit, smax)
        b_old = log_b[lev, m]
        if b_new < b_old:
            g += (b_old - b_new) * area_w[jj, ii]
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
def tree_gains(elev, normals, occ, roi_w, zblk, area_w, prm, win, SP, SR, feasible, M, D, total_area,
               work_F, work_b, stamps, log_cell, log_F, log_b, counters, unit_thread):
    """Gains (eq. 15) of every leaf sequence of a full M-ary planning tree of depth D.

    Segment ids: level l (0-based) holds M^(l+1) segments starting at sum_{i<=l-1} M^(i+1);
    within a level, the id of digits (m_0..m_l) is their base-M value. ``SP``/``SR`` hold
    each segment's view positions (n_seg, V, 3) and rotations (n_seg, V, 3, 3);
    ``feasible[sid]`` False prunes the subtree (gain -inf). Work is shared along prefixes:
    each segment's views are applied once, on per-thread working copies of the map
    (``work_F`` (T, wny, wnx, 6), ``work_b`` (T, wny, wnx), which must equal the map and
    are restored on return), with undo logs per level. ``counters`` (T,) int64 persist the
    stamp numbering across calls (stamps of earlier calls must never be mistaken for the
    current node's). ``unit_thread`` (n_leaf / M^(D-2),) assigns each unit of leaves
    sharing their first min(D, 2) segments to a thread.
    """
    n_leaf = M ** D
    out = np.full(n_leaf, -np.inf)
    T = work_F.shape[0]
    wnx = win[3]
    level_off = np.zeros(D + 1, dtype=np.int64)
    p = 1
    for l in range(D):
        p *= M
        level_off[l + 1] = level_off[l] + p
    for t in prange(T):
        F = work_F[t]
        bc = work_b[t]
        stamp = stamps[t]
        lc = log_cell[t]
        lF = log_F[t]
        lb = log_b[t]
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
                g, n = _tree_apply(elev, normals, occ, roi_w, zblk, area_w, prm, win, SP, SR, sid, bc, F,
                                   stamp, sid_id, lc, lF, lb, l)
                nlog[l] = n
                cum[l + 1] = cum[l] + g
                applied = l + 1
            if ok:
                out[leaf] = cum[D] / total_area
        for l in range(applied - 1, -1, -1):
            _tree_undo(bc, F, lc, lF, lb, l, nlog[l], wnx)
            nlog[l] = 0
        counters[t] = sid_id
    return out


@nb.njit(parallel=True, **_JIT)
def segment_boxes(prm, win, zblk, SP, SR, feasible):
    """Per segment: the summed footprint box sizes (cells) of its views, 0 if infeasible
    (an upper bound of the cells the segment touches, and a cost estimate)."""
    n, V = SP.shape[0], SP.shape[1]
    out = np.zeros(n, dtype=np.int64)
    for sid in prange(n):
        if not feasible[sid]:
            continue
        pts = np.empty((9, 2))
        tot = 0
        for v in range(V):
            npts, j0, j1, i0, i1 = footprint(prm, win, zblk[0], zblk[1], SP[sid, v, 0], SP[sid, v, 1], SP[sid, v, 2],
                                             SR[sid, v], pts)
            tot += max(0, j1 - j0) * max(0, i1 - i0)
        out[sid] = tot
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
