"""The named bundles the kernels take, and the Numba options they are compiled with.

Kernels take a few named bundles instead of a long list of positional arrays. They are
``NamedTuple`` classes: Numba types each field separately and resolves ``scene.elev`` at
compile time, so a bundle costs nothing at run time (no indexing, no boxing).

Index spaces (see DESIGN.md, "Glossary"):

* grid ``(j, i)``: row ``j`` (south to north), column ``i`` (west to east) of the
  terrain grid; cell centre ``(x0 + (i + 0.5) res, y0 + (j + 0.5) res)``;
* ROI window ``(jj, ii)``: the ROI's bounding box, ``j = jj + wj0``, ``i = ii + wi0``;
  per-cell state (information, bounds, counts) lives only here;
* node coordinates ``(fx, fy)``: continuous grid coordinates with cell centres at
  integers, ``fx = (x - x0) / res - 0.5``; a *patch* is the square between four cell
  centres, patch ``(pj, pi)`` spans ``[pi, pi + 1] x [pj, pj + 1]``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

#: options of every kernel: cached compilation, no GIL, NumPy's error model
JIT = dict(cache=True, nogil=True, error_model="numpy")

#: bound criteria: name -> code (see :func:`fisherview.kernels.bound_from_info`)
CRITERIA = {"E": 0, "diag": 1, "A": 2, "D": 3}

#: degree of the incidence-weight polynomial in cos α (see ``weight_series``)
W_DEG = 16


class Relief(NamedTuple):
    """What a ray test reads: the terrain, its max-mip pyramid and the grid's placement.
    Small on purpose: the ray tests are calls per cell, and a bundle is passed field by
    field (the whole :class:`Scene` per call cost ~8 % of a planning cycle). Built on the
    fly from the scene by ``relief_of`` (a tuple of references: no allocation); not a field
    of the Scene, as Numba's parallel loops refuse nested tuples."""

    elev: np.ndarray        #: (ny, nx) float64 elevation, m, grid (j, i); NaN = no data
    mip: np.ndarray         #: max-mip pyramid of the bilinear terrain, levels packed in 1D
    mip_off: np.ndarray     #: (nlev,) int64 offset of each level in ``mip``
    mip_shape: np.ndarray   #: (nlev, 2) int64 (rows, columns) of each level, in patches
    x0: float               #: west edge of the grid, m
    y0: float               #: south edge of the grid, m
    res: float              #: cell size, m


class Scene(NamedTuple):
    """The terrain and its precomputed tables (read-only for every kernel)."""

    elev: np.ndarray        #: (ny, nx) float64 elevation, m, grid (j, i); NaN = no data
    normals: np.ndarray     #: (3, ny, nx) float64 unit normals, planar (SIMD reads one component per row)
    roi_w: np.ndarray       #: (wny, wnx) bool, ROI mask over the window
    area_w: np.ndarray      #: (wny, wnx) float64 surface area per ROI cell, m², 0 outside the ROI
    fw_w: np.ndarray        #: (wny, wnx) float64 feature weight per window cell (features over the average; 1: the paper)
    zblo: np.ndarray        #: (nby, nbx) lowest ROI elevation per ZBLOCK² window block (+inf: none)
    zbhi: np.ndarray        #: (nby, nbx) highest ROI elevation per block (-inf: none)
    mip: np.ndarray         #: max-mip pyramid of the bilinear terrain, levels packed in 1D
    mip_off: np.ndarray     #: (nlev,) int64 offset of each level in ``mip``
    mip_shape: np.ndarray   #: (nlev, 2) int64 (rows, columns) of each level, in patches
    hnear: np.ndarray       #: (8, wny, wnx) uint16 near horizon per azimuth sector, ceil(H * HQ)
    hfar: np.ndarray        #: (8, wny, wnx) uint16 far horizon per sector
    far_m: float            #: horizontal reach of the far horizon, m
    wj0: int                #: grid row of window row 0
    wi0: int                #: grid column of window column 0
    wny: int                #: window rows
    wnx: int                #: window columns
    total_area: float       #: summed ROI surface area, m² (eq. 19 denominator)


class Params(NamedTuple):
    """Camera, information and grid parameters (scalars; ``wc`` a small array)."""

    x0: float               #: west edge of the grid, m (world x)
    y0: float               #: south edge of the grid, m (world y)
    res: float              #: cell size, m
    zlo: float              #: lowest ROI elevation, m
    zhi: float              #: highest ROI elevation, m
    tanh: float             #: tan(hfov / 2)
    tanv: float             #: tan(vfov / 2)
    invs2: float            #: 1 / σ², σ the bearing noise, rad⁻²
    twosk2: float           #: 2 σ_k², σ_k the incidence prior width, rad²
    occlusion: bool         #: test the line of sight over the terrain
    max_range: float        #: metres (inf: no limit)
    smax: float             #: clamp of the bound, m (eq. 14)
    crit: int               #: bound criterion code (CRITERIA)
    wpoly: bool             #: evaluate the incidence weight by the polynomial ``wc`` (else acos/exp)
    wc: np.ndarray          #: (W_DEG + 1,) power-basis coefficients in cos α of the weight
    phi_a: float            #: 0: gains are decreases of the bound (eq. 15); > 0: of erfc(phi_a / bound)
    dref2: float            #: d_ref², m², of the feature-density factor min(1, d_ref² / d²); inf: off


class MapState(NamedTuple):
    """The mutable per-cell state of an information map, over the ROI window."""

    info: np.ndarray        #: (wny, wnx, 6) unique entries xx, xy, xz, yy, yz, zz of F, m⁻²
    bcache: np.ndarray      #: (wny, wnx) current bound, m (NaN outside the ROI)
    counts: np.ndarray      #: (wny, wnx) int64 committed views observing the cell


def make_params(x0, y0, res, zlo, zhi, tan_half_h, tan_half_v, sigma_bearing_rad, sigma_k_rad, occlusion,
                max_range, sigma_max, criterion, weight_coef=None, completeness_m=None,
                density_range_m=None) -> Params:
    """A :class:`Params` with the right types (Numba compiles once per field types).
    ``completeness_m``: see :func:`fisherview.kernels._walk.bound_decrease` (None: eq. 15);
    ``density_range_m``: see :func:`fisherview.kernels._walk.cell_info` (None: the paper)."""
    wc = np.zeros(W_DEG + 1)
    if weight_coef is not None:
        wc[:len(weight_coef)] = weight_coef
    return Params(float(x0), float(y0), float(res), float(zlo), float(zhi), float(tan_half_h), float(tan_half_v),
                  1.0 / float(sigma_bearing_rad) ** 2, 2.0 * float(sigma_k_rad) ** 2, bool(occlusion),
                  float(np.inf if max_range is None else max_range), float(sigma_max), int(CRITERIA[criterion]
                  if isinstance(criterion, str) else criterion), weight_coef is not None, wc,
                  0.0 if completeness_m is None else float(completeness_m) / math.sqrt(2.0),
                  math.inf if density_range_m is None else float(density_range_m) ** 2)
