"""How many features COLMAP's SIFT finds on a scene's texture, as a function of the pixel's
ground footprint: the fast evaluator's detection law, measured, not assumed.

Feature detection depends on the texture: on the same 1440 x 1080 camera at 7 cm ground
pixels, SIFT finds about 700 features per megapixel on the Sertig orthophoto (5 m pixels,
alpine grass), 2,700 on the built-in procedural texture and 6,800 on the Hinwil one (2 m
pixels, fields and houses). One number for every scene, as the fast evaluator had, is
wrong by 3-10x on one of them. :func:`measure_feature_density` renders nadir views of the
scene with :class:`~.render.TerrainRenderer` (the COLMAP judge's own images: its texture,
fine-detail layer and sun; not its sensor noise, whose features never repeat) at heights that give the footprints
:data:`FOOTPRINTS_M`, runs COLMAP's SIFT with the pipeline's options except the cap on the
number of features (so the curve is the texture's, the cap is modelled separately:
:data:`SIFT_MAX_LOCATIONS`) and counts distinct keypoint locations per megapixel.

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

__all__ = ["FeatureDensity", "FOOTPRINTS_M", "SIFT_MAX_LOCATIONS", "measure_feature_density", "texture_key"]

#: pixel footprints (m) at which the density is measured: 3.5 cm to 56 cm, octaves (coarser
#: views would see past the edge of a small DEM; the density is held constant beyond the ends)
FOOTPRINTS_M = (0.035, 0.07, 0.14, 0.28, 0.56)
#: distinct keypoint locations COLMAP's SIFT keeps at most per image with its default
#: ``max_num_features`` = 8192 (it keeps the larger scales; extra orientations add
#: locations): measured 10,100-12,100 on 1.56 MP renders of the Hinwil orthophoto whose
#: uncapped count is 20,000-26,000 (session notes, 2026-12-18)
SIFT_MAX_LOCATIONS = 11000.0
#: the renderer's clear colour (sky), 8-bit
_SKY_RGB = np.array([0.55, 0.7, 0.9]) * 255.0
#: the measuring camera: 720 x 540 px, 90° horizontal field of view
_MEASURE_CAMERA = (720, 540, 90.0)


class FeatureDensity(NamedTuple):
    """Detected features per megapixel (distinct locations, no cap) against the pixel's
    ground footprint (m), for one scene. ``source`` says where it comes from."""

    footprint_m: tuple
    features_per_mpx: tuple
    source: str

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
        """(log footprint, log ground density per m²) knots: density = factor * per-mpx *
        1e-6 / footprint², the form the kernels interpolate (linearly in log-log)."""
        fp = np.asarray(self.footprint_m, dtype=float)
        k = np.asarray(self.features_per_mpx, dtype=float)
        return (np.ascontiguousarray(np.log(fp)),
                np.ascontiguousarray(np.log(factor * k * 1e-6) - 2.0 * np.log(fp)),
                np.ascontiguousarray(np.log(k * 1e-6)))

    def to_dict(self):
        return {"footprint_m": [float(v) for v in self.footprint_m],
                "features_per_mpx": [round(float(v), 1) for v in self.features_per_mpx], "source": self.source}

    @classmethod
    def from_dict(cls, d, source=None):
        try:
            return cls(tuple(float(v) for v in d["footprint_m"]), tuple(float(v) for v in d["features_per_mpx"]),
                       str(source or d.get("source", "given"))).validate()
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
    h.update(repr((FOOTPRINTS_M, _MEASURE_CAMERA, "v2: no sensor noise")).encode())
    return h.hexdigest()[:24]


def measure_feature_density(truth: Terrain, ortho=None, n_positions: int = 6, seed: int = 0,
                            footprints_m=FOOTPRINTS_M, source: str = "measured") -> FeatureDensity:
    """SIFT features per megapixel against the ground footprint on this scene: the
    median over ``n_positions`` nadir views above ROI cells drawn with ``seed``, at each
    footprint of ``footprints_m`` (height above the cell = footprint x focal length).
    Needs the renderer (EGL) and pycolmap; about 2 s per view on 2 cores."""
    import pycolmap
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
    eo = pycolmap.FeatureExtractionOptions()
    eo.use_gpu = False
    eo.num_threads = 2
    eo.sift.max_num_features = 1_000_000   # the texture's count; the cap is modelled apart
    with warnings.catch_warnings():   # pycolmap 3.13+ names it FeatureExtractor; Sift returns arrays
        warnings.simplefilter("ignore", DeprecationWarning)
        sift = pycolmap.Sift(eo, device=pycolmap.Device.cpu)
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
                g = np.ascontiguousarray(np.rint(img @ np.array([0.299, 0.587, 0.114])).clip(0, 255).astype(np.uint8))
                kp = np.asarray(sift.extract(g)[0])
                loc = np.unique(np.round(kp[:, :2], 2), axis=0) if len(kp) else np.zeros((0, 2))
                u = np.clip(loc[:, 0].astype(int), 0, W - 1)
                v = np.clip(loc[:, 1].astype(int), 0, H - 1)
                counts.append(ground[v, u].sum() / (ground.sum() / 1e6))
            out.append(max(float(np.median(counts)) if counts else 0.0, 1.0))
    finally:
        rend.release()
    return FeatureDensity(tuple(float(v) for v in footprints_m), tuple(out), source).validate()
