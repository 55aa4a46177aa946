"""The per-view walk, written once: footprint → row span → visibility → line of sight.

Every kernel that applies views walks them the same way::

    pts, W, ID, IDX = walk_buffers(sc)
    view = view_begin(sc, prm, px, py, pz, R, pts)        # footprint box, clear height
    for jj in range(view[1], view[2]):                     # window rows of the box
        n = visible_row(sc, prm, px, py, pz, R, view, jj, (pts, W, ID, IDX))
        for q in range(n):                                 # the observed cells of the row
            ii = IDX[q]                                    # window column; W[ii], ID[ii]
            f = observed_info(sc, prm, jj, ii, px, py, pz, buf)  # its information (6)
            ... the kernel's own per-cell work ...

:func:`visible_row` fills an index buffer with the observed cells of one row, so the
kernels need neither generators nor callbacks (in Numba both cost ~30 % here), and the
walk is inlined into each of them. Definitions (the oracle ``tests/reference.py``
implements exactly these): a cell (landmark at its centre ``L``) is *observed* by a
view at ``P`` with rotation ``R = world_from_camera`` when, with ``c = Rᵀ (L - P)``:
``c_z > 0``, ``|c_x| <= c_z tan(hfov/2)``, ``|c_y| <= c_z tan(vfov/2)``; the angle α
between the cell normal and ``P - L`` is below 90°; ``|L - P| <= max_range``; it is in
the ROI; and, with occlusion on, the line of sight is clear. Its information is
``w / (σ² d²) (I - u uᵀ)`` with ``u = (L - P)/d``, ``w = exp(-α² / (2 σ_k²))``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._footprint import footprint, row_span
from ._los import clear_from_tables, view_zclear
from ._types import JIT as _JIT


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


@nb.njit(inline="always", **_JIT)
def observe_row(sc, prm, j, jj, a, b, px, py, pz, R, W, ID):
    """Visibility tests without the line of sight, for window cells [a, b) of window row
    ``jj`` (grid row ``j``), seen from P with rotation R: ``W[ii]`` = incidence weight
    when the cell is in the ROI, inside the image, facing the camera and within range,
    else -1; ``ID[ii]`` = 1 / |L - P|. The work is :func:`_row_pass` on the row's slices."""
    rng = prm.max_range
    _row_pass(sc.elev[j], sc.normals[0, j], sc.normals[1, j], sc.normals[2, j], sc.roi_w[jj], sc.wi0, prm.x0,
              prm.res, (prm.y0 + (j + 0.5) * prm.res) - py, px, pz, R, prm.tanh, prm.tanv, rng * rng, prm.wpoly,
              prm.wc, prm.twosk2, a, b, W, ID)


@nb.njit(**_JIT)
def _row_pass(erow, n0, n1, n2, rrow, wi0, x0, res, dy, px, pz, R, tanh, tanv, rng2, wpoly, wc, twosk2, a, b, W, ID):
    """The branch-free row pass of :func:`observe_row`, so it runs in SIMD lanes (LLVM
    stops vectorising a loop that writes more than two arrays: keep it at W and ID). It
    takes the row's 1D slices and scalars, not the bundles: it is called once per row,
    and a call passes a bundle field by field (the Scene is ~85 machine words)."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    if wpoly:
        a0, a1, a2, a3 = wc[0], wc[1], wc[2], wc[3]
        a4, a5, a6, a7 = wc[4], wc[5], wc[6], wc[7]
        a8, a9, a10, a11 = wc[8], wc[9], wc[10], wc[11]
        a12, a13, a14, a15, a16 = wc[12], wc[13], wc[14], wc[15], wc[16]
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
                W[ii] = math.exp(-alpha * alpha / twosk2)


@nb.njit(inline="always", **_JIT)
def cell_info(sc, prm, j, i, px, py, pz, w, idist):
    """The 6 unique entries of w / (σ² d²) (I - u uᵀ) of grid cell (j, i) seen from P.

    With a density reference distance ``d_ref`` (``prm.dref2 = d_ref²``; inf: off) the entries are
    multiplied by ``min(1, d_ref² / d²)``: the cell stands for the features in it, whose
    number falls as 1/d² (the pixels it covers) beyond ``d_ref``, where one pixel's ground
    size becomes coarser than the one the requirement asks for; nearer views add no more,
    as the surface is wanted at the cell's scale, not finer. They are also multiplied by
    the cell's feature weight ``sc.fw_w`` (1 everywhere unless a feature prior is given:
    a cell with a fraction of the average features gives that fraction of the bearings)."""
    res = prm.res
    dx = (prm.x0 + (i + 0.5) * res) - px
    dy = (prm.y0 + (j + 0.5) * res) - py
    dz = sc.elev[j, i] - pz
    s = w * prm.invs2 * idist * idist * min(1.0, prm.dref2 * idist * idist)   # dref2 = inf: off (x 1.0 exactly)
    s *= sc.fw_w[j - sc.wj0, i - sc.wi0]                                       # 1.0 without a prior: exact
    ux = dx * idist
    uy = dy * idist
    uz = dz * idist
    return (s * (1.0 - ux * ux), -s * ux * uy, -s * ux * uz, s * (1.0 - uy * uy), -s * uy * uz,
            s * (1.0 - uz * uz))


@nb.njit(inline="always", **_JIT)
def observed_info(sc, prm, jj, ii, px, py, pz, buf):
    """:func:`cell_info` of window cell (jj, ii) of the row :func:`visible_row` just
    walked (its weight and inverse distance are in ``buf``)."""
    return cell_info(sc, prm, jj + sc.wj0, ii + sc.wi0, px, py, pz, buf[1][ii], buf[2][ii])


@nb.njit(inline="always", **_JIT)
def accumulate(F, f0, f1, f2, f3, f4, f5):
    """F[0:6] += (f0, ..., f5): one observation's information added to a cell's."""
    F[0] += f0
    F[1] += f1
    F[2] += f2
    F[3] += f3
    F[4] += f4
    F[5] += f5


@nb.njit(inline="always", **_JIT)
def bound_decrease(b_new, b_old, area, phi_a):
    """Area-weighted decrease of a cell's bound (eq. 15's summand), 0 if it does not drop.

    With ``phi_a = a / sqrt(2) > 0`` (the completeness objective, accuracy ``a``), the
    decrease of ``erfc(phi_a / b)`` instead: the probability that a Gaussian error with
    the bound as its standard deviation exceeds ``a``, so the gain is the increase of the
    expected area within the accuracy (it saturates once a cell is well below ``a``)."""
    if not (b_new < b_old):
        return 0.0
    if phi_a > 0.0:
        return (math.erfc(phi_a / b_old) - math.erfc(phi_a / b_new)) * area
    return (b_old - b_new) * area


@nb.njit(inline="always", **_JIT)
def walk_buffers(sc):
    """Scratch of one walker (one per thread): hull points (9, 2), weights and inverse
    distances of a row (wnx,), and the row's observed window columns (wnx,) int64."""
    return np.empty((9, 2)), np.empty(sc.wnx), np.empty(sc.wnx), np.empty(sc.wnx, dtype=np.int64)


@nb.njit(inline="always", **_JIT)
def view_begin(sc, prm, px, py, pz, R, pts):
    """Start walking a view: ``(npts, j0, j1, i0, i1, zclear)``, its footprint hull (in
    ``pts``) and window box, and an upper bound of the terrain under its lines of sight."""
    npts, j0, j1, i0, i1 = footprint(sc, prm, px, py, pz, R, pts)
    zc = view_zclear(sc, prm, px, py, j0, j1, i0, i1)
    return npts, j0, j1, i0, i1, zc


@nb.njit(inline="always", **_JIT)
def visible_row(sc, prm, px, py, pz, R, view, jj, buf):
    """The cells of window row ``jj`` the view observes: fills ``IDX[:n]`` (window
    columns, ascending) with their weights in ``W[ii]`` and 1/|L - P| in ``ID[ii]``, and
    returns n. ``view`` from :func:`view_begin`, ``buf`` from :func:`walk_buffers`."""
    pts, W, ID, IDX = buf
    npts, j0, j1, i0, i1, zc = view
    j = jj + sc.wj0
    a, b = row_span(sc, prm, pts, npts, prm.y0 + (j + 0.5) * prm.res, i0, i1)
    observe_row(sc, prm, j, jj, a, b, px, py, pz, R, W, ID)
    # the cell loop reads arrays and scalars only (no bundle alive through it: see row_span)
    elev, hnear, hfar, mip, mip_off, mip_shape = sc.elev, sc.hnear, sc.hfar, sc.mip, sc.mip_off, sc.mip_shape
    x0, y0, res, wj0, wi0, far_m, occlusion = prm.x0, prm.y0, prm.res, sc.wj0, sc.wi0, sc.far_m, prm.occlusion
    n = 0
    for ii in range(a, b):
        if W[ii] >= 0.0 and (not occlusion or clear_from_tables(elev, hnear, hfar, mip, mip_off, mip_shape, x0, y0,
                                                                res, wj0, wi0, far_m, j, ii + wi0, px, py, pz, zc)):
            IDX[n] = ii
            n += 1
    return n
