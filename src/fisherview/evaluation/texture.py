"""How many features COLMAP's SIFT finds on a scene's texture, as a function of the pixel's
ground footprint: the fast evaluator's detection law, measured, not assumed.

Feature detection depends on the texture: at 7 cm ground pixels SIFT finds about 850
features per megapixel on the Sertig orthophoto (5 m pixels, alpine grass), 2,000 on the
built-in procedural texture and 15,600 on the Hinwil one (2 m pixels, fields and houses).
One number for every scene, as the fast evaluator had, is wrong by 2-8x on one of them.
:func:`measure_feature_density` renders nadir views of the scene with
:class:`~.render.TerrainRenderer` (the COLMAP judge's own images: its texture, fine-detail
layer and sun; not its sensor noise, whose features never repeat) at heights that give
the footprints :data:`FOOTPRINTS_M`, runs COLMAP's SIFT with the pipeline's options except
the cap on the number of features (so the curve is the texture's, the cap is modelled
separately: :data:`SIFT_MAX_LOCATIONS`) and counts distinct keypoint locations per
megapixel.

The result is a :class:`FeatureDensity`; :func:`fisherview.evaluation.fast.builtin_density`
is the curve measured on the built-in terrains' texture (stored in
``fast_evaluator_calibration.yaml``).
"""

from __future__ import annotations

import hashlib
import math
import warnings
from typing import NamedTuple

import numpy as np

from ..camera import Camera
from ..errors import InputError
from ..terrain import Terrain
from .render import SUN_UNIT, shade_factor

__all__ = ["FeatureDensity", "FeatureMap", "ShadingResponse", "measure_feature_map", "FOOTPRINTS_M",
           "SIFT_MAX_LOCATIONS", "measure_feature_density", "measure_shading_response", "shading_map", "texture_key"]

#: pixel footprints (m) at which the density is measured: 3.5 cm to 56 cm, octaves (coarser
#: views would see past the edge of a small DEM; the density is held constant beyond the ends)
FOOTPRINTS_M = (0.035, 0.07, 0.14, 0.28, 0.56)
#: distinct keypoint locations COLMAP's SIFT keeps at most per image with its default
#: ``max_num_features`` = 8192 (it keeps the larger scales; extra orientations add
#: locations): measured 10,100-12,100 on 1.56 MP renders of the Hinwil orthophoto whose
#: uncapped count is 20,000-26,000 (session notes, 2026-12-18)
SIFT_MAX_LOCATIONS = 11000.0
#: the feature map: measured at this footprint (m), on cells of this size (m)
MAP_FOOTPRINT_M = 0.14
MAP_CELL_M = 10.0
#: rows of the truth :func:`shading_map` takes at a time
_MAP_BLOCK_ROWS = 256
#: the renderer's clear colour (sky), 8-bit
_SKY_RGB = np.array([0.55, 0.7, 0.9]) * 255.0
#: the measuring camera: 720 x 540 px, 90° horizontal field of view
_MEASURE_CAMERA = (720, 540, 90.0)


class FeatureMap(NamedTuple):
    """Where a scene has more or fewer features than on average: ``weight`` (ny, nx), mean
    1 over the region of interest, on cells of ``cell_m`` metres from (``x0``, ``y0``)
    (south-west corner, the terrain's CRS; row 0 south). Dark ground (shaded slopes, dark
    rock, forest) has a weight well under 1: the detail layer multiplies the colour."""

    x0: float
    y0: float
    cell_m: float
    weight: np.ndarray

    def at(self, x, y) -> np.ndarray:
        """The weight at map points (nearest cell; 1 outside the map)."""
        i = np.floor((np.asarray(x, dtype=float) - self.x0) / self.cell_m).astype(np.int64)
        j = np.floor((np.asarray(y, dtype=float) - self.y0) / self.cell_m).astype(np.int64)
        ny, nx = self.weight.shape
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        out = np.ones(np.shape(i))
        out[ok] = self.weight[j[ok], i[ok]]
        return out

    def to_dict(self):
        return {"x0": float(self.x0), "y0": float(self.y0), "cell_m": float(self.cell_m),
                "weight": np.round(np.asarray(self.weight, dtype=float), 4).tolist()}

    @classmethod
    def from_dict(cls, d):
        w = np.asarray(d["weight"], dtype=float)
        if w.ndim != 2 or not np.all(np.isfinite(w)) or not np.all(w > 0) or not float(d["cell_m"]) > 0:
            raise ValueError("feature map: weights must be a 2-D grid of positive numbers")
        return cls(float(d["x0"]), float(d["y0"]), float(d["cell_m"]), w)


class ShadingResponse(NamedTuple):
    """How many features SIFT finds on the built-in texture against the sun shading and the
    tilt of the ground (:func:`measure_shading_response`): ``per_mpx[k]`` at shading
    ``shade[k]`` (:func:`~.render.shade_factor`, increasing knots; interpolated linearly
    in log) on level ground, times n_z^``nz_exponent`` on ground tilted to normal n (the
    texture is laid on the map plane, so it is stretched along the fall line), at the
    footprint :data:`MAP_FOOTPRINT_M` seen along the ground's normal."""

    shade: tuple
    per_mpx: tuple
    nz_exponent: float
    source: str = "measured"

    def rate(self, normals) -> np.ndarray:
        """Features per megapixel on ground with these unit normals (..., 3)."""
        nrm = np.asarray(normals, dtype=float)
        s = np.clip(shade_factor(nrm), self.shade[0], self.shade[-1])
        lr = np.interp(s, np.asarray(self.shade), np.log(np.asarray(self.per_mpx)))
        return np.exp(lr) * np.clip(np.abs(nrm[..., 2]), 1e-3, 1.0) ** self.nz_exponent

    def level_rate(self) -> float:
        """The rate on level ground (the reference of the weights)."""
        return float(self.rate(np.array([0.0, 0.0, 1.0])))

    def to_dict(self):
        return {"shade": [round(float(v), 4) for v in self.shade],
                "per_mpx": [round(float(v), 1) for v in self.per_mpx],
                "nz_exponent": round(float(self.nz_exponent), 4), "source": self.source}

    @classmethod
    def from_dict(cls, d):
        try:
            r = cls(tuple(float(v) for v in d["shade"]), tuple(float(v) for v in d["per_mpx"]),
                    float(d["nz_exponent"]), str(d.get("source", "given")))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"shading response: malformed ({exc})") from None
        sh, k = np.asarray(r.shade), np.asarray(r.per_mpx)
        if (sh.ndim != 1 or sh.size < 2 or sh.shape != k.shape or not np.all(np.diff(sh) > 0)
                or not np.all(np.isfinite(k)) or not np.all(k > 0) or not math.isfinite(r.nz_exponent)):
            raise InputError("shading response: needs >= 2 increasing shade knots with as many positive rates")
        return r


def shading_map(truth: Terrain, response: ShadingResponse, cell_m: float = MAP_CELL_M) -> FeatureMap:
    """The :class:`FeatureMap` of a scene drawn with the built-in texture (the built-in
    terrains, DEMs without an orthophoto), from its own normals: each truth cell's rate
    (:meth:`ShadingResponse.rate`) over level ground's, averaged over map cells of
    ``cell_m`` over the ROI's bounding box; weights clipped to [0.02, 5] as a measured map's.
    Slopes turned away from the sun get a fraction of the features, sunlit ones more."""
    xmin, ymin, xmax, ymax = truth.roi_bounds
    nx, ny = int(np.ceil((xmax - xmin) / cell_m)), int(np.ceil((ymax - ymin) / cell_m))
    i0 = int(np.clip(np.floor((xmin - truth.x0) / truth.resolution), 0, truth.shape[1] - 1))
    i1 = int(np.clip(np.ceil((xmax - truth.x0) / truth.resolution), i0 + 1, truth.shape[1]))
    j0 = int(np.clip(np.floor((ymin - truth.y0) / truth.resolution), 0, truth.shape[0] - 1))
    j1 = int(np.clip(np.ceil((ymax - truth.y0) / truth.resolution), j0 + 1, truth.shape[0]))
    cx = truth.x0 + (np.arange(i0, i1) + 0.5) * truth.resolution
    ci = np.clip(np.floor((cx - xmin) / cell_m).astype(np.int64), 0, nx - 1)
    level = response.level_rate()
    tot = np.zeros(ny * nx)
    cnt = np.zeros(ny * nx)
    for a in range(j0, j1, _MAP_BLOCK_ROWS):   # a few MB at a time on a large truth
        b = min(a + _MAP_BLOCK_ROWS, j1)
        nrm = truth.normals[a:b, i0:i1]
        ok = np.all(np.isfinite(nrm), axis=-1)
        w = response.rate(np.where(ok[..., None], nrm, [0.0, 0.0, 1.0])) / level
        cy = truth.y0 + (np.arange(a, b) + 0.5) * truth.resolution
        cj = np.clip(np.floor((cy - ymin) / cell_m).astype(np.int64), 0, ny - 1)
        idx = (cj[:, None] * nx + ci[None, :])[ok]
        tot += np.bincount(idx, weights=w[ok], minlength=ny * nx)
        cnt += np.bincount(idx, minlength=ny * nx)
    tot, cnt = tot.reshape(ny, nx), cnt.reshape(ny, nx)
    weight = np.where(cnt > 0, np.clip(tot / np.maximum(cnt, 1.0), 0.02, 5.0), 1.0)
    return FeatureMap(float(xmin), float(ymin), float(cell_m), weight)


def measure_shading_response(tilts_deg=(0, 10, 20, 30, 40, 50), azimuths_deg=(0, 45, 90, 135, 180),
                             knots=(0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95, 1.0)) -> ShadingResponse:
    """Measure :class:`ShadingResponse`: planes of the built-in texture tilted by each of
    ``tilts_deg`` towards each azimuth of ``azimuths_deg`` from the sun's, each seen along
    its normal at :data:`MAP_FOOTPRINT_M` from 4 positions (the median of the distinct
    keypoints per megapixel, no cap, no sensor noise), then a least-squares fit of log rate
    = piecewise-linear in the shading (``knots``) + γ log n_z. About 80 s."""
    from .render import TerrainRenderer
    W, H, hfov = _MEASURE_CAMERA
    cam = Camera(W, H, hfov, 1.0)
    saz = math.atan2(SUN_UNIT[1], SUN_UNIT[0])
    sift = _uncapped_sift()
    X, Y = np.meshgrid(np.arange(301.0), np.arange(301.0))
    shades, nzs, rates = [], [], []
    for tilt in tilts_deg:
        for daz in (azimuths_deg if tilt else azimuths_deg[:1]):
            t, az = math.radians(tilt), saz + math.radians(daz)
            n = np.array([math.sin(t) * math.cos(az), math.sin(t) * math.sin(az), math.cos(t)])
            rend = TerrainRenderer(Terrain(-(n[0] * (X - 150) + n[1] * (Y - 150)) / n[2], 1.0), cam, None,
                                   crop_m=None)
            xc = np.cross([0.0, 0.0, 1.0], n)
            xc = xc / np.linalg.norm(xc) if np.linalg.norm(xc) > 1e-9 else np.array([1.0, 0.0, 0.0])
            R = np.column_stack([xc, np.cross(-n, xc), -n])    # looking down the normal
            counts = []
            try:
                for ox, oy in ((-40, -30), (0, 0), (40, 30), (-40, 30)):
                    c = np.array([150.0 + ox, 150.0 + oy, -(n[0] * ox + n[1] * oy) / n[2]])
                    img = rend.render(c + n * MAP_FOOTPRINT_M * cam.focal_px, R)
                    counts.append(max(len(_keypoint_locations(sift, img)), 1) / (W * H / 1e6))
            finally:
                rend.release()
            shades.append(float(shade_factor(n)))
            nzs.append(n[2])
            rates.append(float(np.median(counts)))
    knots = np.asarray(knots, dtype=float)
    eye = np.eye(len(knots))
    A = np.column_stack([np.array([np.interp(s, knots, eye[k]) for s in shades]) for k in range(len(knots))]
                        + [np.log(nzs)])
    coef = np.linalg.lstsq(A, np.log(rates), rcond=None)[0]
    rms = float(np.sqrt(np.mean((np.log(rates) - A @ coef) ** 2)))
    return ShadingResponse(tuple(knots), tuple(float(v) for v in np.exp(coef[:-1])), float(coef[-1]),
                           f"measured on {len(rates)} tilted planes of the built-in texture (fit rms {rms:.3f} in log)")


class FeatureDensity(NamedTuple):
    """Detected features per megapixel (distinct locations, no cap) against the pixel's
    ground footprint (m), for one scene, and optionally its :class:`FeatureMap` (None:
    the same everywhere). ``source`` says where it comes from."""

    footprint_m: tuple
    features_per_mpx: tuple
    source: str
    fmap: FeatureMap | None = None

    def validate(self):
        fp = np.asarray(self.footprint_m, dtype=float)
        k = np.asarray(self.features_per_mpx, dtype=float)
        if fp.ndim != 1 or fp.size < 2 or fp.shape != k.shape:
            raise InputError(f"feature density ({self.source}): needs >= 2 footprints and as many densities")
        if not (np.all(np.isfinite(fp)) and np.all(fp > 0) and np.all(np.diff(fp) > 0)):
            raise InputError(f"feature density ({self.source}): footprints must be positive and increasing")
        if not (np.all(np.isfinite(k)) and np.all(k > 0)):
            raise InputError(f"feature density ({self.source}): densities must be positive numbers")
        return self

    def log_tables(self, factor: float = 1.0):
        """The knots the kernels interpolate (linearly in log-log): log footprint, log
        ground density per m² (factor x per-mpx x 1e-6 / footprint²) and log features per
        image pixel (per-mpx x 1e-6, for the per-image cap)."""
        fp = np.asarray(self.footprint_m, dtype=float)
        k = np.asarray(self.features_per_mpx, dtype=float)
        return (np.ascontiguousarray(np.log(fp)),
                np.ascontiguousarray(np.log(factor * k * 1e-6) - 2.0 * np.log(fp)),
                np.ascontiguousarray(np.log(k * 1e-6)))

    def to_dict(self):
        d = {"footprint_m": [float(v) for v in self.footprint_m],
             "features_per_mpx": [round(float(v), 1) for v in self.features_per_mpx], "source": self.source}
        if self.fmap is not None:
            d["map"] = self.fmap.to_dict()
        return d

    @classmethod
    def from_dict(cls, d, source=None):
        try:
            fmap = FeatureMap.from_dict(d["map"]) if d.get("map") else None
            return cls(tuple(float(v) for v in d["footprint_m"]), tuple(float(v) for v in d["features_per_mpx"]),
                       str(source or d.get("source", "given")), fmap).validate()
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"feature density: malformed ({exc})") from None


def texture_key(truth: Terrain, ortho) -> str:
    """A digest of what the measurement depends on: the scene (its heights, the
    orthophoto), the measuring method (footprints, camera, this module's version)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(truth.elevation, dtype=np.float32).tobytes())
    h.update(np.asarray([truth.x0, truth.y0, truth.resolution], dtype=float).tobytes())
    h.update(np.ascontiguousarray(truth.roi_mask).tobytes())
    if ortho is not None:
        h.update(np.ascontiguousarray(ortho.rgb).tobytes())
        h.update(np.asarray(list(ortho.bounds) + [ortho.pixel_m], dtype=float).tobytes())
    h.update(repr((FOOTPRINTS_M, _MEASURE_CAMERA, MAP_FOOTPRINT_M, MAP_CELL_M, "v3: no sensor noise, map")).encode())
    return h.hexdigest()[:24]


def _uncapped_sift():
    """COLMAP's SIFT on the CPU with the pipeline's options but no cap on the number of
    features (the texture's count; the cap is modelled apart)."""
    import pycolmap
    eo = pycolmap.FeatureExtractionOptions()
    eo.use_gpu = False
    eo.num_threads = 2
    eo.sift.max_num_features = 1_000_000
    with warnings.catch_warnings():   # pycolmap 3.13+ names it FeatureExtractor; Sift returns arrays
        warnings.simplefilter("ignore", DeprecationWarning)
        return pycolmap.Sift(eo, device=pycolmap.Device.cpu)


def _keypoint_locations(sift, img) -> np.ndarray:
    """Distinct keypoint positions (m, 2), pixels, of an RGB image (extra orientations of
    one keypoint count once)."""
    g = np.ascontiguousarray(np.rint(img @ np.array([0.299, 0.587, 0.114])).clip(0, 255).astype(np.uint8))
    kp = np.asarray(sift.extract(g)[0])
    return np.unique(np.round(kp[:, :2], 2), axis=0) if len(kp) else np.zeros((0, 2))


def measure_feature_density(truth: Terrain, ortho=None, n_positions: int = 6, seed: int = 0,
                            footprints_m=FOOTPRINTS_M, source: str = "measured") -> FeatureDensity:
    """SIFT features per megapixel against the ground footprint on this scene: the
    median over ``n_positions`` nadir views above ROI cells drawn with ``seed``, at each
    footprint of ``footprints_m`` (height above the cell = footprint x focal length).
    Needs the renderer (EGL) and pycolmap; about 2 s per view on 2 cores."""
    from scipy.ndimage import binary_dilation

    from .render import TerrainRenderer
    W, H, hfov = _MEASURE_CAMERA
    cam = Camera(W, H, hfov, 1.0)
    jj, ii = np.nonzero(truth.roi_mask)
    if not len(jj):
        raise InputError("feature density: the region of interest is empty")
    rng = np.random.default_rng([seed, 0x7E47])
    pick = rng.choice(len(jj), min(n_positions, len(jj)), replace=False)
    R = np.column_stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])   # nadir, image x east
    sift = _uncapped_sift()
    rend = TerrainRenderer(truth, cam, ortho)
    out = []
    try:
        for fp in footprints_m:
            counts = []
            for p in pick:
                z = float(truth.elevation[jj[p], ii[p]])
                if not math.isfinite(z):
                    continue
                pos = np.array([truth.x0 + (ii[p] + 0.5) * truth.resolution,
                                truth.y0 + (jj[p] + 0.5) * truth.resolution, z + fp * cam.focal_px])
                # without sensor noise: its blobs are features too (thousands per megapixel
                # on a uniform grey image) but never the same in two views, so they make no
                # landmark. The ground only: sky (the clear colour) and a margin of 8 px
                # around it (its edge makes features of its own) are left out
                img = rend.render(pos, R)
                sky = np.all(np.abs(img.astype(int) - _SKY_RGB) <= 1, axis=-1)
                ground = ~binary_dilation(sky, iterations=8) if sky.any() else ~sky
                if ground.sum() < 0.25 * W * H:
                    continue
                loc = _keypoint_locations(sift, img)
                u = np.clip(loc[:, 0].astype(int), 0, W - 1)
                v = np.clip(loc[:, 1].astype(int), 0, H - 1)
                counts.append(ground[v, u].sum() / (ground.sum() / 1e6))
            out.append(max(float(np.median(counts)) if counts else 0.0, 1.0))
    finally:
        rend.release()
    return FeatureDensity(tuple(float(v) for v in footprints_m), tuple(out), source).validate()


def measure_feature_map(truth: Terrain, ortho=None, footprint_m: float = MAP_FOOTPRINT_M,
                        cell_m: float = MAP_CELL_M) -> FeatureMap:
    """Where the scene's features are: nadir views tiled over the region of interest at
    ``footprint_m``, SIFT on each (no cap, no sensor noise), every keypoint and every
    ground pixel placed on the terrain through the view's z-buffer; a cell's weight is its
    keypoints per ground pixel over the ROI's mean (cells seen by fewer than 200 pixels,
    and cells outside the ROI, get 1; weights clipped to [0.02, 5]). About 1 s per view;
    a 400 m x 400 m ROI takes ~25 views."""
    from ._fast_kernels import render_depth
    from .render import TerrainRenderer
    W, H, hfov = _MEASURE_CAMERA
    cam = Camera(W, H, hfov, 1.0)
    f = cam.focal_px
    xmin, ymin, xmax, ymax = truth.roi_bounds
    gx, gy = 0.85 * W * footprint_m, 0.85 * H * footprint_m      # tile spacing: 15 % overlap
    xs = np.arange(xmin + gx / 2, xmax + gx / 2, gx)
    ys = np.arange(ymin + gy / 2, ymax + gy / 2, gy)
    R = np.column_stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    sift = _uncapped_sift()
    x0, y0 = xmin, ymin
    nx, ny = int(np.ceil((xmax - xmin) / cell_m)), int(np.ceil((ymax - ymin) / cell_m))
    feats = np.zeros((ny, nx))
    pix = np.zeros((ny, nx))
    elev = np.ascontiguousarray(truth.elevation)
    zlo, zhi = truth.elevation_range
    rend = TerrainRenderer(truth, cam, ortho)
    vv, uu = np.mgrid[0:H:2, 0:W:2]
    try:
        for y in ys:
            for x in xs:
                z = float(truth.height_at(min(max(x, truth.bounds[0]), truth.bounds[2] - 1e-6),
                                          min(max(y, truth.bounds[1]), truth.bounds[3] - 1e-6)))
                if not math.isfinite(z):
                    continue
                P = np.array([x, y, z + footprint_m * f])
                depth = render_depth(elev, truth.x0, truth.y0, truth.resolution, P[None], R[None], f, float(W),
                                     float(H), 1.0, zlo, zhi)[0]
                img = rend.render(P, R)
                loc = _keypoint_locations(sift, img)
                for (u, v), w, acc in (((loc[:, 0], loc[:, 1]), 1.0, feats),
                                       ((uu.ravel() + 0.5, vv.ravel() + 0.5), 4.0, pix)):
                    iu = np.clip(u.astype(int), 0, W - 1)
                    iv = np.clip(v.astype(int), 0, H - 1)
                    d = depth[iv, iu].astype(float)
                    ok = np.isfinite(d)
                    # ground point of the pixel: the camera ray scaled to the z-buffer's depth
                    gx_ = P[0] + d[ok] * ((u[ok] - W / 2) / f)
                    gy_ = P[1] - d[ok] * ((v[ok] - H / 2) / f)
                    ci = np.floor((gx_ - x0) / cell_m).astype(int)
                    cj = np.floor((gy_ - y0) / cell_m).astype(int)
                    inside = (ci >= 0) & (ci < nx) & (cj >= 0) & (cj < ny)
                    np.add.at(acc, (cj[inside], ci[inside]), w)
    finally:
        rend.release()
    cx = x0 + (np.arange(nx) + 0.5) * cell_m
    cy = y0 + (np.arange(ny) + 0.5) * cell_m
    X, Y = np.meshgrid(cx, cy)
    i = np.clip(((X - truth.x0) / truth.resolution).astype(int), 0, truth.shape[1] - 1)
    j = np.clip(((Y - truth.y0) / truth.resolution).astype(int), 0, truth.shape[0] - 1)
    in_roi = truth.roi_mask[j, i]
    seen = pix >= 200
    rate = np.where(seen, feats / np.maximum(pix, 1.0), np.nan)
    use = seen & in_roi
    mean = float(np.mean(rate[use])) if use.any() else float("nan")
    if not (math.isfinite(mean) and mean > 0):
        return FeatureMap(x0, y0, cell_m, np.ones((ny, nx)))
    w = np.where(use, np.clip(rate / mean, 0.02, 5.0), 1.0)
    return FeatureMap(float(x0), float(y0), float(cell_m), w)
