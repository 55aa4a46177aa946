"""The Fisher-information map (paper eq. 5, 11-15, 19).

Every ROI cell of a :class:`~fisherview.terrain.Terrain` holds a landmark at its centre
and the 3 x 3 Fisher information of the bearing observations committed so far. Its
Cramér-Rao bound (metres) says how precisely photogrammetry can triangulate it.
"""

from __future__ import annotations

import math
from typing import Sequence

import numba
import numpy as np

from . import kernels as K
from .camera import Camera, Viewpoint
from .errors import InputError
from .terrain import Terrain

__all__ = ["InformationMap", "CRITERIA", "as_view_arrays", "Observations"]


class Observations:
    """Sparse list of what each of n views observes (visibility computed once).

    Per view ``k`` the entries ``offsets[k]:offsets[k+1]`` hold the observed ROI window
    cells (``cells``, flat window index), incidence weights, information (6 unique
    entries), unit directions cell→camera (world frame) and distances (m).
    """

    def __init__(self, P, R, offsets, cells, weights, info6, dirs, dists):
        self.P, self.R = P, R
        self.offsets, self.cells, self.weights = offsets, cells, weights
        self.info6, self.dirs, self.dists = info6, dirs, dists

    def __len__(self):
        return len(self.offsets) - 1

    def n_cells(self) -> np.ndarray:
        """Number of observed cells per view."""
        return np.diff(self.offsets)

    def subset(self, idx) -> "Observations":
        """The observations of views ``idx`` (in that order) as their own list."""
        idx = np.asarray(idx, dtype=np.int64)
        lens = np.diff(self.offsets)[idx]
        offsets = np.zeros(len(idx) + 1, dtype=np.int64)
        np.cumsum(lens, out=offsets[1:])
        take = np.repeat(self.offsets[idx] - offsets[:-1], lens) + np.arange(offsets[-1], dtype=np.int64)
        return Observations(self.P[idx], self.R[idx], offsets, self.cells[take], self.weights[take],
                            self.info6[take], self.dirs[take], self.dists[take])

    def cell_sums(self, per_cell: np.ndarray) -> np.ndarray:
        """Per view, the sum of ``per_cell`` (a value per flat window cell) over the cells it
        observes."""
        cs = np.concatenate([[0.0], np.cumsum(np.asarray(per_cell, dtype=np.float64)[self.cells])])
        return cs[self.offsets[1:]] - cs[self.offsets[:-1]]

    def sharing(self, k: int) -> np.ndarray:
        """Bool per view: it observes at least one cell view ``k`` observes (``k`` included)."""
        n = len(self)
        if not hasattr(self, "_owner"):
            self._owner = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.offsets))
        mark = np.zeros(int(self.cells.max()) + 1 if len(self.cells) else 1, dtype=bool)
        mark[self.cells[self.offsets[k]:self.offsets[k + 1]]] = True
        out = np.zeros(n, dtype=bool)
        out[self._owner[mark[self.cells]]] = True
        out[k] = True
        return out

#: Bound criteria: name -> kernel code. All are lengths in metres.
CRITERIA = K.CRITERIA


def as_view_arrays(views) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) and rotations (n, 3, 3) from Viewpoints or an (P, R) tuple."""
    if isinstance(views, Viewpoint):
        views = [views]
    if isinstance(views, tuple) and len(views) == 2 and isinstance(views[0], np.ndarray):
        P = np.ascontiguousarray(views[0], dtype=np.float64).reshape(-1, 3)
        R = np.ascontiguousarray(views[1], dtype=np.float64).reshape(-1, 3, 3)
        if P.shape[0] != R.shape[0]:
            raise InputError("positions and rotations differ in number")
        return P, R
    views = list(views)
    for v in views:
        if not isinstance(v, Viewpoint):
            raise InputError(f"expected Viewpoint objects, got {type(v).__name__}")
    if not views:
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    P = np.ascontiguousarray(np.stack([v.position for v in views]))
    R = np.ascontiguousarray(np.stack([v.world_from_camera for v in views]))
    return P, R


class InformationMap:
    """Per-cell accumulated Fisher information and Cramér-Rao bounds over a terrain's ROI.

    Parameters
    ----------
    terrain : Terrain
    camera : Camera
    criterion : ``"E"`` (paper eq. 13: sqrt of the largest eigenvalue of F⁻¹),
        ``"diag"`` (the authors' code: sqrt of the largest diagonal entry of F⁻¹),
        ``"A"`` (sqrt of trace F⁻¹, the RMS 3D error) or ``"D"`` (det(F)^(-1/6)).
    sigma_max : clamp of the bound, metres (eq. 14); cells seen by fewer than two
        independent views have this bound.
    sigma_k_deg : width of the incidence prior exp(-α²/(2σ_k²)), degrees; cells at
        α >= 90° are not seen.
    occlusion : test the line of sight over the terrain (the paper did not).
    max_range : metres, or None for no range limit.
    prior_sigma_m : None (the paper: no prior) or the vertical accuracy (1 sigma, metres)
        of the prior DEM itself. A landmark lies on the prior surface, so every cell starts
        with the rank-one information ``n nᵀ / σ_n²`` along its unit normal ``n`` (nothing
        within the surface: a feature can be anywhere on it), with
        ``σ_n² = (σ_v n_z)² + σ_h² (1 - n_z²)`` (a horizontal error of the DEM moves a
        sloped surface along its normal). Alone it is singular (bound = ``sigma_max``);
        with one view it is not, so a first view already lowers a cell's bound to about
        σ_n when σ_n < ``sigma_max``.
    prior_sigma_h_m : the prior DEM's horizontal accuracy (1 sigma, metres), with
        ``prior_sigma_m`` only.
    density_range_m : None (the paper: one landmark per cell) or a distance ``d_ref``,
        metres: an observation from ``d > d_ref`` carries ``(d_ref / d)²`` of its
        information, as the features a cell yields fall with the pixels it covers
        (:func:`fisherview.kernels.cell_info`).
    feature_weight : None (the paper: every cell yields the same features) or an array of
        the terrain's shape, > 0: how many features a cell yields over the average (a
        feature prior: from the sun and the slopes, or an orthophoto; mean about 1). Every
        observation of a cell carries this factor of its information, so a dark cell needs
        more or closer views to reach the same bound. Cells outside the ROI are ignored.

    The map holds information for the ROI's bounding window only; cells outside the
    ROI have NaN bounds. ``version`` changes on every commit and reset (planners that
    keep working copies of the state compare it). Units: metres throughout, gains in eq.-19 units (metres of
    area-weighted mean bound).
    """

    def __init__(self, terrain: Terrain, camera: Camera, criterion: str = "E", sigma_max: float = 1.0,
                 sigma_k_deg: float = 30.0, occlusion: bool = True, max_range: float | None = None,
                 completeness_m: float | None = None, prior_sigma_m: float | None = None,
                 prior_sigma_h_m: float = 0.0, density_range_m: float | None = None,
                 feature_weight: np.ndarray | None = None):
        if not isinstance(terrain, Terrain):
            raise InputError("terrain must be a fisherview.Terrain")
        if not isinstance(camera, Camera):
            raise InputError("camera must be a fisherview.Camera")
        if criterion not in CRITERIA:
            raise InputError(f"unknown criterion {criterion!r}; choose from {list(CRITERIA)}")
        if not (sigma_max > 0) or not math.isfinite(sigma_max):
            raise InputError(f"sigma_max must be a positive number of metres, got {sigma_max}")
        if not (0 < sigma_k_deg) or not math.isfinite(sigma_k_deg):
            raise InputError(f"sigma_k_deg must be positive, got {sigma_k_deg}")
        if max_range is not None and not (max_range > 0):
            raise InputError(f"max_range must be positive or None, got {max_range}")
        if completeness_m is not None and not (completeness_m > 0 and math.isfinite(completeness_m)):
            raise InputError(f"the completeness objective's accuracy must be positive metres, got {completeness_m}")
        if prior_sigma_m is not None and not (prior_sigma_m > 0 and math.isfinite(prior_sigma_m)):
            raise InputError(f"the prior DEM's vertical accuracy must be positive metres, got {prior_sigma_m}")
        if not (prior_sigma_h_m >= 0 and math.isfinite(prior_sigma_h_m)):
            raise InputError(f"the prior DEM's horizontal accuracy must be zero or positive metres, got {prior_sigma_h_m}")
        if density_range_m is not None and not (density_range_m > 0 and math.isfinite(density_range_m)):
            raise InputError(f"the density reference distance must be positive metres, got {density_range_m}")
        if feature_weight is not None:
            feature_weight = np.asarray(feature_weight, dtype=float)
            if feature_weight.shape != terrain.shape:
                raise InputError(f"the feature weight must have the terrain's shape {terrain.shape}, "
                                 f"got {feature_weight.shape}")
            fw_roi = feature_weight[terrain.roi_mask]
            if not (np.all(np.isfinite(fw_roi)) and np.all(fw_roi > 0)):
                raise InputError("the feature weight must be positive and finite over the ROI")
        self.feature_weight = feature_weight
        self.density_range_m = None if density_range_m is None else float(density_range_m)
        self.completeness_m = None if completeness_m is None else float(completeness_m)
        self.prior_sigma_m = None if prior_sigma_m is None else float(prior_sigma_m)
        self.prior_sigma_h_m = float(prior_sigma_h_m)
        self.terrain = terrain
        self.camera = camera
        self.criterion = criterion
        self.sigma_max = float(sigma_max)
        self.sigma_k_deg = float(sigma_k_deg)
        self.occlusion = bool(occlusion)
        self.max_range = None if max_range is None else float(max_range)

        self._scene = K.build_scene(terrain.elevation, terrain.normals, terrain.roi_mask, terrain.area,
                                    terrain.resolution, feature_weight)
        roi_z = terrain.elevation[terrain.roi_mask]
        self._params = K.make_params(terrain.x0, terrain.y0, terrain.resolution, float(roi_z.min()),
                                     float(roi_z.max()), camera.tan_half_h, camera.tan_half_v,
                                     camera.sigma_bearing_rad, math.radians(sigma_k_deg), occlusion, max_range,
                                     self.sigma_max, criterion, K.weight_series(math.radians(sigma_k_deg)),
                                     self.completeness_m, self.density_range_m)
        self.reset()

    @classmethod
    def from_config(cls, terrain: Terrain, camera: Camera, info, feature_weight=None) -> "InformationMap":
        """The map an :class:`~fisherview.config.InformationConfig` describes (its
        ``feature_prior`` names where ``feature_weight`` comes from; the jobs build it)."""
        return cls(terrain, camera, info.criterion, info.sigma_max, info.sigma_k_deg, info.occlusion,
                   completeness_m=info.completeness_m, prior_sigma_m=info.prior_sigma_m,
                   prior_sigma_h_m=info.prior_sigma_h_m,
                   density_range_m=None if info.density_range_m == math.inf else info.density_range_m,
                   feature_weight=feature_weight)

    # ------------------------------------------------- read-only views for planners
    @property
    def scene(self) -> K.Scene:
        """The kernels' read-only terrain tables (:class:`fisherview.kernels.Scene`)."""
        return self._scene

    @property
    def params(self) -> K.Params:
        """The kernels' parameters (:class:`fisherview.kernels.Params`)."""
        return self._params

    @property
    def state(self) -> K.MapState:
        """The per-cell state over the ROI window (:class:`fisherview.kernels.MapState`:
        information (wny, wnx, 6), bounds (wny, wnx), counts). Change it only through
        :meth:`add`/:meth:`add_observed`/:meth:`reset`."""
        return self._state

    @property
    def window(self) -> tuple[int, int, int, int]:
        """``(wj0, wi0, wny, wnx)``: the ROI's bounding window in the grid; window cell
        ``(jj, ii)`` is grid cell ``(jj + wj0, ii + wi0)``."""
        sc = self._scene
        return sc.wj0, sc.wi0, sc.wny, sc.wnx

    @property
    def roi_w(self) -> np.ndarray:
        """(wny, wnx) bool: the ROI over the window (read-only)."""
        return _read_only(self._scene.roi_w)

    @property
    def area_w(self) -> np.ndarray:
        """(wny, wnx) surface area per ROI window cell, m², 0 outside the ROI (read-only)."""
        return _read_only(self._scene.area_w)

    @property
    def normals_w(self) -> np.ndarray:
        """(wny, wnx, 3) unit normals of the window cells (0 where undefined; a copy)."""
        wj0, wi0, wny, wnx = self.window
        return np.moveaxis(self._scene.normals[:, wj0:wj0 + wny, wi0:wi0 + wnx], 0, -1).copy()

    @property
    def total_area(self) -> float:
        """Summed surface area of the ROI, m² (eq. 19's denominator)."""
        return self._scene.total_area

    # ------------------------------------------------------------------ state
    def prior_information(self) -> np.ndarray:
        """(wny, wnx, 6) the information every ROI cell starts with, m⁻² (zero without a
        prior; see ``prior_sigma_m``)."""
        sc = self._scene
        F0 = np.zeros((sc.wny, sc.wnx, 6))
        if self.prior_sigma_m is None:
            return F0
        n = self.normals_w
        nz2 = n[..., 2] ** 2
        var = self.prior_sigma_m ** 2 * nz2 + self.prior_sigma_h_m ** 2 * (1.0 - nz2)
        ok = sc.roi_w & (np.linalg.norm(n, axis=-1) > 0.5) & (var > 0)
        inv = np.where(ok, 1.0 / np.where(ok, var, 1.0), 0.0)
        for k, (a, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            F0[..., k] = inv * n[..., a] * n[..., b]
        return F0

    def reset(self) -> None:
        """Forget every committed view (the cells keep only the prior information)."""
        sc = self._scene
        F0 = self.prior_information()
        # the prior is rank one, so singular: every criterion's bound is the clamp (tested)
        self._state = K.MapState(F0, np.where(sc.roi_w, self.sigma_max, np.nan),
                                 np.zeros((sc.wny, sc.wnx), dtype=np.int64))
        self.n_views = 0
        self.version = getattr(self, "version", 0) + 1

    def copy(self) -> "InformationMap":
        """An independent copy sharing the (read-only) terrain tables."""
        new = object.__new__(InformationMap)
        new.__dict__.update(self.__dict__)
        new._state = K.MapState(*(a.copy() for a in self._state))
        return new

    # ---------------------------------------------------------------- commits
    def add(self, views) -> None:
        """Commit views (a Viewpoint, a sequence of them, or a (positions, rotations) pair)."""
        P, R = as_view_arrays(views)
        if len(P) == 0:
            return
        _check_finite(P, R)
        K.add_views(self._scene, self._params, self._state, P, R)
        self.n_views += len(P)
        self.version += 1

    # ----------------------------------------------------------------- gains
    def gain(self, views) -> float:
        """Eq. 15: decrease of :meth:`uncertainty` if ``views`` were added together (m)."""
        P, R = as_view_arrays(views)
        if len(P) == 0:
            return 0.0
        return float(self.gains_arrays(P, R, np.array([0, len(P)]))[0])

    def gains(self, view_sets: Sequence) -> np.ndarray:
        """:meth:`gain` of many candidate sets in one call; each item a Viewpoint or a
        sequence of Viewpoints. Returns array (n_sets,)."""
        Ps, Rs, offsets = [], [], [0]
        for item in view_sets:
            P, R = as_view_arrays(item)
            Ps.append(P)
            Rs.append(R)
            offsets.append(offsets[-1] + len(P))
        if not Ps:
            return np.zeros(0)
        return self.gains_arrays(np.concatenate(Ps), np.concatenate(Rs), np.array(offsets, dtype=np.int64))

    def gains_arrays(self, P: np.ndarray, R: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
        """Array form of :meth:`gains`: positions (n, 3), rotations (n, 3, 3), and set
        boundaries ``offsets`` (n_sets + 1,); None means every view is its own set."""
        P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
        R = np.ascontiguousarray(R, dtype=np.float64).reshape(-1, 3, 3)
        _check_finite(P, R)
        if offsets is None or (len(offsets) == len(P) + 1 and np.all(np.diff(offsets) == 1)):
            return K.gains_single(self._scene, self._params, self._state, P, R)
        offsets = np.ascontiguousarray(offsets, dtype=np.int64)
        n_sets = len(offsets) - 1
        n_chunks = max(1, min(n_sets, numba.get_num_threads() * 4))
        return K.gains_sets(self._scene, self._params, self._state, P, R, offsets, n_chunks)

    # ------------------------------------------------- cached visibility (NBV)
    def observations(self, views) -> Observations:
        """Visibility and information of each view, computed once (map-independent)."""
        P, R = as_view_arrays(views)
        _check_finite(P, R)
        counts = K.count_observations(self._scene, self._params, P, R)
        offsets = np.zeros(len(P) + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        n = int(offsets[-1])
        cells = np.empty(n, dtype=np.int64)
        weights = np.empty(n)
        info6 = np.empty((n, 6))
        dirs = np.empty((n, 3))
        dists = np.empty(n)
        K.collect_observations(self._scene, self._params, P, R, offsets, cells, weights, info6, dirs, dists)
        return Observations(P, R, offsets, cells, weights, info6, dirs, dists)

    def gains_observed(self, obs: Observations) -> np.ndarray:
        """:meth:`gains` of each single view of ``obs`` (same numbers, no visibility work)."""
        return K.gains_from_observations(self._scene, self._params, self._state, obs.offsets, obs.cells, obs.info6)

    def pair_gains_observed(self, obs: Observations, firsts) -> np.ndarray:
        """(len(firsts), len(obs)): the gain of each view pair ``{firsts[q], k}`` of
        ``obs`` committed together (row q, column ``firsts[q]``: its single gain)."""
        firsts = np.ascontiguousarray(np.atleast_1d(firsts), dtype=np.int64)
        return K.pair_gains_from_observations(self._scene, self._params, self._state, obs.offsets, obs.cells,
                                              obs.info6, firsts)

    def add_observed(self, obs: Observations, indices) -> None:
        """Commit views ``indices`` of ``obs``."""
        sel = np.atleast_1d(np.asarray(indices, dtype=np.int64))
        K.add_from_observations(self._scene, self._params, self._state, obs.offsets, obs.cells, obs.info6, sel)
        self.n_views += len(sel)
        self.version += 1

    # -------------------------------------------------------------- read-out
    def to_grid(self, window_values: np.ndarray, fill=np.nan) -> np.ndarray:
        """Window values (wny, wnx, ...) placed on the terrain grid (ny, nx, ...); ``fill``
        elsewhere, and NaN outside the ROI for floating-point values."""
        out = np.full(self.terrain.shape + window_values.shape[2:], fill, dtype=window_values.dtype)
        j0, i0, wny, wnx = self.window
        out[j0:j0 + wny, i0:i0 + wnx] = window_values
        if np.issubdtype(out.dtype, np.floating):
            out[~self.terrain.roi_mask] = np.nan
        return out

    def bounds(self) -> np.ndarray:
        """Bound per cell, shape (ny, nx), metres, clamped at sigma_max; NaN outside the ROI."""
        return self.to_grid(self._state.bcache.copy())

    def information(self) -> np.ndarray:
        """Accumulated information, shape (ny, nx, 3, 3), m⁻²; zero outside the ROI."""
        F = np.zeros(self.terrain.shape + (6,))
        j0, i0, wny, wnx = self.window
        F[j0:j0 + wny, i0:i0 + wnx] = self._state.info
        idx = [[0, 1, 2], [1, 3, 4], [2, 4, 5]]
        return F[..., idx]

    def counts(self) -> np.ndarray:
        """Number of committed views observing each cell, shape (ny, nx), int; 0 outside the ROI."""
        return self.to_grid(self._state.counts.copy(), fill=0)

    def bound_at(self, x: float, y: float) -> float:
        """Bound of the cell containing world point (x, y); NaN outside the ROI."""
        j, i = self.terrain.cell_index(x, y)
        j, i = int(j), int(i)
        if j < 0 or not self.terrain.roi_mask[j, i]:
            return float("nan")
        return float(self._state.bcache[j - self._scene.wj0, i - self._scene.wi0])

    def uncertainty(self) -> float:
        """Eq. 19: surface-area weighted mean of the clamped bound over the ROI, metres."""
        return float(np.nansum(self._state.bcache * self._scene.area_w) / self._scene.total_area)

    def objective(self) -> float:
        """What the gains are decreases of: :meth:`uncertainty` (eq. 19), or with
        ``completeness_m`` = a the expected area fraction of the ROI whose error exceeds
        a, a Gaussian error with the bound as its standard deviation: mean of
        erfc(a / (sqrt(2) bound)) (:func:`fisherview.kernels._walk.bound_decrease`)."""
        if self.completeness_m is None:
            return self.uncertainty()
        from scipy.special import erfc
        b = self._state.bcache
        phi = np.where(self._scene.roi_w, erfc(self.completeness_m / (math.sqrt(2.0) * np.where(
            self._scene.roi_w, b, 1.0))), 0.0)
        return float(np.sum(phi * self._scene.area_w) / self._scene.total_area)

    def fraction_below(self, threshold: float) -> float:
        """Area fraction of the ROI whose bound is below ``threshold`` metres."""
        sc = self._scene
        good = np.where(sc.roi_w, self._state.bcache < threshold, False)
        return float((sc.area_w * good).sum() / sc.total_area)

    def fraction_observed(self, min_views: int = 2) -> float:
        """Fraction of ROI cells observed by at least ``min_views`` committed views."""
        return float((self._state.counts[self._scene.roi_w] >= min_views).mean())

    def observed_mask(self, views) -> np.ndarray:
        """Boolean (n_views, ny, nx): which ROI cells each view observes."""
        P, R = as_view_arrays(views)
        _check_finite(P, R)
        m = K.observation_weights(self._scene, self._params, P, R) > 0
        out = np.zeros((len(P),) + self.terrain.shape, dtype=bool)
        j0, i0, wny, wnx = self.window
        out[:, j0:j0 + wny, i0:i0 + wnx] = m
        return out


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


def _check_finite(P, R):
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(R))):
        raise InputError("view positions and rotations must be finite")
