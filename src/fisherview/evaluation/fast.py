"""Fast triangulation simulator: what a photogrammetry pipeline would reconstruct.

A judge, not a copy of the planner's model: its code shares nothing with
``fisherview.kernels`` (the Numba loops are in :mod:`._fast_kernels`). It models what
real feature matching depends on, with a few parameters fitted to COLMAP on rendered
images (``scripts/calibrate_fast_evaluator.py`` writes
``fisherview/data/fast_evaluator_calibration.yaml``, which the defaults read):

* **Landmarks** on the true surface (an evaluation grid, default 1 m; on the built-in
  terrains the truth has boulders and undulation the planning prior lacks, see
  :func:`fisherview.scenario.truth_terrain`), several per cell at seeded positions.
* **Visibility**: the landmark projects inside the image, is in front, faces the camera
  within ``max_incidence_deg`` (hard limit) and is not hidden: each view renders a
  z-buffer of the terrain mesh (software rasteriser, 1/4 of the image resolution by
  default) and the landmark's depth must be within ``depth_tolerance`` of it.
* **Detection** from the pixel's ground footprint against the scene's texture. With
  J the 2x2 Jacobian (px per m) from the ground's tangent plane to the image, the
  pixel's longer ground footprint is fp = 1 / σ_min(J) (= GSD / cos(incidence) on the
  optical axis; exact off axis). How many features SIFT finds per pixel at a footprint
  is *measured* on the scene's own rendered images (:mod:`.texture`: a
  :class:`~.texture.FeatureDensity`, e.g. 850 per megapixel at 7 cm on the Sertig
  orthophoto, 2,000 on the built-in texture, 15,600 on Hinwil's), times
  ``detection_factor`` (fitted: the share of them that make landmarks). On the ground
  that is a density ρ(fp) = factor · κ(fp) 1e-6 / fp² per m² (fp clamped below at
  DETAIL_MIN_M / 2, where the texture ends). COLMAP keeps at most 8,192 features per
  image (the larger scales; ``max_features_per_image`` distinct locations,
  :data:`~.texture.SIFT_MAX_LOCATIONS`): a view whose z-buffer says it would find E_k
  features keeps the fraction c_k = min(1, max / E_k) of them, which on a rich texture
  makes a 1440 x 1080 image see little more than a 720 x 540 one. Landmarks are
  features of a scale rank u_l (uniform, seeded, the same in every view): landmark l is
  detected in view k while u_l ρ_L <= c_k ρ(fp) (ρ_L the landmarks' surface density),
  so a coarse or grazing view detects fewer, and the features it detects are the
  large-scale ones that finer views detect too. SIFT does not find the same feature in
  every view that resolves it: each (landmark, view) is re-detected with probability
  ``repeatability`` r (fitted; a counter-based draw) and the density is 1 / r higher, so
  a view keeps its number of features and two views share fewer of them (shorter tracks,
  more distinct points: COLMAP's sparse models on Sertig hold twice the points per m² of
  the model without it, at the same features per image). On a DEM with its orthophoto the
  density also varies over the ground as measured (:class:`~.texture.FeatureMap`, 10 m cells:
  shaded slopes, dark rock and forest have a fraction of the average): ρ_L is divided by
  the landmark's weight. The built-in texture's map follows from the truth's slopes and
  the sun (:func:`~.texture.shading_map`: its response to shading and tilt measured once
  on tilted planes, ``texture_builtin.shading``).
* **Noise**: each detected observation's pixel coordinates get Gaussian noise of
  σ = ``noise_scale`` ``sigma_px`` / cos(incidence)^``noise_growth`` (both fitted: how well
  SIFT localises on the rendered images; foreshortened blobs localise worse), from a
  counter-based generator keyed on (seed, landmark, view): the same for
  every thread count and every prefix of the views. Triangulation weights by 1/σ².
* **Matching** is pairwise: two observations of a landmark match with probability
  p = (1 - (Δθ / ``max_view_angle_deg``)²) (1 - (ln r / ln ``max_scale_ratio``)²),
  zero beyond either limit, where Δθ is the angle between the viewing directions and r
  the largest stretch of the local affine map between the two image patches
  (J_s J_q^-1: max(σ_1, 1 / σ_2)), which is the distance ratio times the change of
  foreshortening; a counter-based draw per (landmark, view pair). A track is one
  anchor observation (the one with the most matches) and the observations that match
  it: no chaining of tracks through intermediate views.
* **Two-view tracks are not triangulated** (``ignore_two_view_tracks``, COLMAP's default
  ``IncrementalTriangulator`` option, which our COLMAP route keeps): a landmark whose track
  has two observations makes no point, except in the *initial pair*, whose matches COLMAP's
  mapper triangulates directly. The judge takes the view pair holding the most two-view
  tracks as that pair (COLMAP picks the pair with the most verified matches: an
  approximation that matters only while a flight has few images). Measured: COLMAP's
  sparse models of our flights have 0-1 % two-view points, where the judge without the
  rule had 46-54 %; a nadir grid at 60 % forward and 40 % side overlap sees most ground in
  two images only, and COLMAP leaves it with holes (0.57 complete at 0.5 m on the slope
  where the judge without the rule said 0.97).
* **Triangulation**: tracks of >= 2 views (>= 3 outside the initial pair); linear least squares on the bearings, then
  weighted Gauss-Newton on the reprojection error (the ML estimate);
  observations over ``max_reprojection_px`` dropped (COLMAP's 4 px); rejected when the
  largest triangulation angle is below ``min_triangulation_deg`` (COLMAP's 1.5°).
* **Surface**: the Delaunay mesh of the reconstructed points (triangles longer than
  max(``max_edge_m``, 2.5 cells) dropped: 8 m, as the COLMAP judge) rasterised at the
  evaluation cell centres; e = |z_rec - z_gt|, NaN where there is no surface.

* **Pose and georegistration error**: COLMAP estimates the poses and aligns the model to
  the GNSS priors, so its points carry the error of the block (measured: camera centres
  0.02-0.09 m rms from the truth on our flights). The judge adds a smooth random
  displacement to every reconstructed point: three independent fields (x, y, z), seeded,
  of rms ``pose_sigma_m`` per axis (fitted), bilinear between nodes ``pose_length_m``
  apart (about an image footprint of a survey). On a slope a horizontal shift is a
  vertical error of shift x tan(slope), which is where COLMAP's errors grow and the judge's
  did not.

Not modelled (yet): images that fail to register.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, asdict
from functools import lru_cache

import numba as nb
import numpy as np

from ..camera import Camera
from ..errors import InputError
from ..terrain import Terrain
from ._fast_kernels import (landmark_log_threshold, reconstruct_landmarks, render_depth, triangulate,
                            view_feature_counts)
from .metrics import metrics_from_errors
from .render import DETAIL_MIN_M
from .surface import rasterize_points
from .texture import SIFT_MAX_LOCATIONS, FeatureDensity, ShadingResponse, shading_map

__all__ = ["FastEvaluator", "FastEvaluatorConfig", "CALIBRATED", "calibration", "builtin_density", "render_depth",
           "triangulate", "observation_sigma", "initial_pair"]

#: the parameters fitted to COLMAP (``fast_evaluator_calibration.yaml``)
CALIBRATED = ("detection_factor", "max_view_angle_deg", "max_scale_ratio", "noise_growth", "noise_scale",
              "repeatability", "pose_sigma_m")
#: physically motivated values, used where the calibration file gives none
_PRIOR = {"detection_factor": 1.0, "max_view_angle_deg": 50.0, "max_scale_ratio": 4.0, "noise_growth": 1.0,
          "noise_scale": 1.0, "repeatability": 1.0, "pose_sigma_m": 0.0}


@lru_cache(maxsize=1)
def calibration() -> dict:
    """The calibration file's content: ``parameters`` (the values of :data:`CALIBRATED`),
    ``texture_builtin`` (the built-in texture's measured feature density, a
    :meth:`FeatureDensity.to_dict`) and ``provenance`` (which flights, when, how well)."""
    from importlib.resources import files

    import yaml
    path = files("fisherview").joinpath("data/fast_evaluator_calibration.yaml")
    try:
        d = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        d = {}
    except yaml.YAMLError as exc:
        raise InputError(f"{path} is not valid YAML: {exc}") from None
    par = dict(_PRIOR)
    try:
        par.update({k: float(v) for k, v in (d.get("parameters") or {}).items() if k in CALIBRATED})
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"{path}: the parameters must be numbers ({exc})") from None
    return {"parameters": par, "provenance": d.get("provenance") or {}, "texture_builtin": d.get("texture_builtin")}


def builtin_density(truth: Terrain | None = None) -> FeatureDensity:
    """The curve measured on the built-in terrains' procedural texture on level ground
    (``fast_evaluator_calibration.yaml``, ``texture_builtin``); with ``truth``, also its
    :class:`~.texture.FeatureMap` from the truth's own slopes and the measured shading
    response (``texture_builtin.shading``, :func:`~.texture.shading_map`): the renderer
    shades the texture by the sun, and SIFT finds a fraction of the features on slopes
    turned away from it."""
    d = calibration().get("texture_builtin")
    if not d:
        raise InputError("fast_evaluator_calibration.yaml has no texture_builtin: run "
                         "scripts/calibrate_fast_evaluator.py --measure-builtin")
    dens = FeatureDensity.from_dict(d, "built-in texture (fast_evaluator_calibration.yaml)")
    if truth is not None and d.get("shading"):
        dens = dens._replace(fmap=shading_map(truth, ShadingResponse.from_dict(d["shading"])))
    return dens


def _cal(name):
    return calibration()["parameters"][name]


def observation_sigma(sigma_px: float, cos_incidence, noise_growth: float):
    """Pixel noise (px) of an observation at this incidence (the model above)."""
    return sigma_px * np.asarray(cos_incidence, dtype=float) ** (-noise_growth)


@dataclass(frozen=True)
class FastEvaluatorConfig:
    """Parameters of the fast evaluator (module docstring explains each). The defaults of
    :data:`CALIBRATED` come from ``fast_evaluator_calibration.yaml``."""

    landmarks_per_cell: int = 2
    max_incidence_deg: float = 75.0
    detection_factor: float = _cal("detection_factor")
    max_features_per_image: float = SIFT_MAX_LOCATIONS
    max_view_angle_deg: float = _cal("max_view_angle_deg")
    max_scale_ratio: float = _cal("max_scale_ratio")
    noise_growth: float = _cal("noise_growth")
    noise_scale: float = _cal("noise_scale")
    repeatability: float = _cal("repeatability")
    min_triangulation_deg: float = 1.5
    max_reprojection_px: float = 4.0
    depth_buffer_scale: float = 0.25
    depth_tolerance_m: float = 0.5
    depth_tolerance_rel: float = 0.01
    max_edge_m: float = 8.0
    ignore_two_view_tracks: bool = True
    pose_sigma_m: float = _cal("pose_sigma_m")
    pose_length_m: float = 50.0
    seed: int = 0

    def __post_init__(self):
        def num(name):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise InputError(f"fast evaluator: {name} must be a number, got {v!r}") from None
            if not math.isfinite(v):
                raise InputError(f"fast evaluator: {name} must be finite, got {v}")
            return v
        if int(self.landmarks_per_cell) != self.landmarks_per_cell or self.landmarks_per_cell < 1:
            raise InputError("landmarks_per_cell must be an integer of at least 1")
        if not (0 < num("max_incidence_deg") <= 90):
            raise InputError("max_incidence_deg must be in (0, 90]")
        if not (0 < num("depth_buffer_scale") <= 1):
            raise InputError("depth_buffer_scale must be in (0, 1]")
        for name in ("detection_factor", "max_features_per_image", "noise_scale"):
            if not num(name) > 0:
                raise InputError(f"{name} must be positive, got {getattr(self, name)}")
        if not (0 < num("repeatability") <= 1):
            raise InputError(f"repeatability must be in (0, 1], got {self.repeatability}")
        if not (0 < num("max_view_angle_deg") <= 180):
            raise InputError(f"max_view_angle_deg must be in (0, 180], got {self.max_view_angle_deg}")
        if not num("max_scale_ratio") > 1:
            raise InputError(f"max_scale_ratio must be > 1, got {self.max_scale_ratio}")
        if not num("noise_growth") >= 0:
            raise InputError(f"noise_growth must be >= 0, got {self.noise_growth}")
        for name in ("min_triangulation_deg", "max_reprojection_px", "max_edge_m", "pose_length_m"):
            if not num(name) > 0:
                raise InputError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("depth_tolerance_m", "depth_tolerance_rel", "pose_sigma_m"):
            if not num(name) >= 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not isinstance(self.ignore_two_view_tracks, (bool, np.bool_)):
            raise InputError(f"ignore_two_view_tracks must be true or false, got {self.ignore_two_view_tracks!r}")

    def to_dict(self):
        return asdict(self)


def initial_pair(pairs: np.ndarray) -> tuple[int, int]:
    """The view pair ``(a, b)`` (a < b) that occurs most often among the rows of ``pairs``
    (the two views of each reconstructed two-view track), the lowest on ties; ``(-1, -1)``
    when there is none. The fast judge's stand-in for the initial pair of COLMAP's
    incremental mapper, whose two-view matches it triangulates directly."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if len(pairs) == 0:
        return -1, -1
    a, b = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    base = int(b.max()) + 1
    keys, counts = np.unique(a * base + b, return_counts=True)
    k = int(keys[np.argmax(counts)])
    return k // base, k % base


# ---------------------------------------------------------------------- the evaluator
class FastEvaluator:
    """Simulated photogrammetry on a ground-truth terrain.

    Parameters
    ----------
    truth : Terrain at the evaluation resolution (default use: 1 m), with its ROI
    camera : Camera (its ``sigma_px`` is the pixel noise)
    config : FastEvaluatorConfig
    texture : FeatureDensity of the scene (:func:`~.texture.measure_feature_density`);
        default: the built-in texture's with the truth's shading map, :func:`builtin_density`
    """

    def __init__(self, truth: Terrain, camera: Camera, config: FastEvaluatorConfig | None = None,
                 texture: FeatureDensity | None = None):
        self.truth = truth
        self.camera = camera
        self.config = config or FastEvaluatorConfig()
        self.texture = (texture or builtin_density(truth)).validate()
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, 0xE7A1])
        jj, ii = np.nonzero(truth.roi_mask)
        k = cfg.landmarks_per_cell
        jj = np.repeat(jj, k)
        ii = np.repeat(ii, k)
        res = truth.resolution
        x = truth.x0 + (ii + rng.uniform(0, 1, ii.size)) * res
        y = truth.y0 + (jj + rng.uniform(0, 1, jj.size)) * res
        z = truth.height_at(x, y)
        keep = np.isfinite(z)
        self.landmarks = np.ascontiguousarray(np.column_stack([x, y, z])[keep])
        nrm = np.ascontiguousarray(truth.normals[jj[keep], ii[keep]])
        self.landmark_normals = nrm
        self.landmark_cells = (jj[keep], ii[keep])
        # an orthonormal basis of each landmark's tangent plane
        e = np.where(np.abs(nrm[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
        t1 = np.cross(e, nrm)
        t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
        self._t1 = np.ascontiguousarray(t1)
        self._t2 = np.ascontiguousarray(np.cross(nrm, t1))
        # surface density of the landmarks (per m² of ground, not of map)
        self._rho_landmarks = np.ascontiguousarray(k * np.abs(nrm[:, 2]) / res ** 2)
        self._threshold = landmark_log_threshold(np.uint64(cfg.seed), self._rho_landmarks)
        if self.texture.fmap is not None:   # where the scene has more or fewer features
            self._threshold = np.ascontiguousarray(
                self._threshold - np.log(self.texture.fmap.at(self.landmarks[:, 0], self.landmarks[:, 1])))
        self._tables()
        self._depth = None
        self._depth_views = None
        self._counts = None

    def _tables(self):
        """Detection: log footprint knots, log ground density (per m², times the factor)
        and log features per image pixel (for the per-image cap)."""
        self._lfp, self._lrho, self._lk = self.texture.log_tables(float(self.config.detection_factor))

    def with_config(self, config: FastEvaluatorConfig) -> "FastEvaluator":
        """The same truth, camera and texture with other parameters; the landmarks and the
        cached z-buffers are shared when ``config`` keeps what they depend on (for fitting)."""
        keep = ("landmarks_per_cell", "seed", "depth_buffer_scale")
        if any(getattr(config, k) != getattr(self.config, k) for k in keep):
            return FastEvaluator(self.truth, self.camera, config, self.texture)
        new = object.__new__(FastEvaluator)
        new.__dict__.update(self.__dict__)
        new.config = config
        new._tables()
        return new

    def view_features(self, P, R) -> np.ndarray:
        """Features (n,) the detector would find in each view before COLMAP's cap: the
        z-buffer's ground pixels at the measured per-pixel rate of their footprint."""
        P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
        R = np.ascontiguousarray(R, dtype=np.float64).reshape(-1, 3, 3)
        depth = self._render(P, R)
        if self._counts is None or self._counts[0] is not depth:
            self._counts = (depth, view_feature_counts(depth, self.camera.focal_px, self.config.depth_buffer_scale,
                                                       self._lfp, self._lk))
        return self._counts[1]

    def _render(self, P, R):
        key = (P.tobytes(), R.tobytes())
        if self._depth_views != key:
            t = self.truth
            cam = self.camera
            elev = np.ascontiguousarray(t.elevation)
            zlo, zhi = t.elevation_range
            self._depth = render_depth(elev, t.x0, t.y0, t.resolution, P, R, cam.focal_px, float(cam.width),
                                       float(cam.height), self.config.depth_buffer_scale, zlo, zhi)
            self._depth_views = key
        return self._depth

    def reconstruct(self, P: np.ndarray, R: np.ndarray, n_views: int | None = None):
        """``(X, n_obs, n_track)``: reconstructed landmark positions (N, 3) (NaN = not
        reconstructed), how many views see each landmark (visible, before detection) and
        how many observations its track has, using the first ``n_views`` of the views
        (all by default). With ``ignore_two_view_tracks`` a two-view track makes a point
        only in the initial pair (:func:`initial_pair`)."""
        P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
        R = np.ascontiguousarray(R, dtype=np.float64).reshape(-1, 3, 3)
        n = len(P) if n_views is None else int(n_views)
        cfg = self.config
        cam = self.camera
        depth = self._render(P, R)
        logc = np.ascontiguousarray(np.log(np.minimum(1.0, cfg.max_features_per_image
                                                      / np.maximum(self.view_features(P, R), 1e-9))))
        X, nobs, ntrack, pair = reconstruct_landmarks(
            self.landmarks, self.landmark_normals, self._t1, self._t2, self._threshold, self._lfp, self._lrho, logc,
            float(cfg.repeatability),
            P, R, n, depth,
            cam.focal_px, float(cam.width), float(cam.height), cfg.depth_buffer_scale, cam.sigma_px * cfg.noise_scale,
            np.uint64(cfg.seed), math.cos(math.radians(cfg.max_incidence_deg)), DETAIL_MIN_M / 2.0,
            float(cfg.noise_growth), math.radians(cfg.max_view_angle_deg), math.log(cfg.max_scale_ratio),
            math.cos(math.radians(cfg.min_triangulation_deg)), cfg.max_reprojection_px, cfg.depth_tolerance_m,
            cfg.depth_tolerance_rel, max(1, nb.get_num_threads() * 8))
        if cfg.ignore_two_view_tracks:
            two = pair[:, 0] >= 0
            init = initial_pair(pair[two & np.isfinite(X[:, 0])])
            drop = two & ~((pair[:, 0] == init[0]) & (pair[:, 1] == init[1]))
            X[drop] = np.nan
        if cfg.pose_sigma_m > 0:
            ok = np.isfinite(X[:, 0])
            X[ok] += self.pose_displacement(X[ok])
        return X, nobs, ntrack

    def pose_displacement(self, X: np.ndarray) -> np.ndarray:
        """The block's error at the points ``X`` (N, 3), metres: three seeded random fields
        (x, y, z), bilinear between nodes ``pose_length_m`` apart over the truth's extent,
        scaled so that their rms over the area is ``pose_sigma_m`` per axis (bilinear
        weights keep 2/3 of a node's rms on average). NaN rows stay NaN."""
        cfg, t = self.config, self.truth
        L = float(cfg.pose_length_m)
        nx = int(math.ceil(t.shape[1] * t.resolution / L)) + 2
        ny = int(math.ceil(t.shape[0] * t.resolution / L)) + 2
        nodes = np.random.default_rng([cfg.seed, 0x905E]).standard_normal((3, ny, nx)) * (1.5 * cfg.pose_sigma_m)
        u = np.clip((X[:, 0] - t.x0) / L, 0.0, nx - 1.000001)
        v = np.clip((X[:, 1] - t.y0) / L, 0.0, ny - 1.000001)
        ok = np.isfinite(u) & np.isfinite(v)
        u, v = np.where(ok, u, 0.0), np.where(ok, v, 0.0)
        i, j = u.astype(np.int64), v.astype(np.int64)
        a, b = u - i, v - j
        d = ((1 - a) * (1 - b) * nodes[:, j, i] + a * (1 - b) * nodes[:, j, i + 1]
             + (1 - a) * b * nodes[:, j + 1, i] + a * b * nodes[:, j + 1, i + 1])
        return d.T

    def error_map(self, X: np.ndarray) -> np.ndarray:
        """|z_surface - z_true| (m) at every ROI cell centre of the truth grid, where the
        surface is the Delaunay mesh of the reconstructed points (see
        :mod:`fisherview.evaluation.surface`); NaN where nothing was reconstructed."""
        t = self.truth
        # landmarks are ~resolution / sqrt(per cell) apart: keep the mesh closed at any grid
        max_edge = max(self.config.max_edge_m, 2.5 * t.resolution)
        z = rasterize_points(X, t.centers_x, t.centers_y, t.roi_mask, max_edge)
        return np.abs(z - t.elevation)

    def evaluate(self, P, R, n_views: int | None = None, e_max=(1.0,)):
        """Metrics at each ``e_max`` and the error map for the first ``n_views`` views."""
        X, nobs, ntrack = self.reconstruct(P, R, n_views)
        err = self.error_map(X)
        mets = [metrics_from_errors(err, self.truth.roi_mask, e) for e in e_max]
        return mets, err, X
