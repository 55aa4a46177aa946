"""The user's accuracy requirement and the settings it implies (pure: no I/O).

``fisherview survey --accuracy METRES`` (the vertical error the user needs) and/or
``--gsd CM`` (ground sampling distance, centimetres per pixel) drive both planners
(:func:`resolve_requirement`): the lawnmower's height above ground, the active planner's
completion test and clamp of the bound, and the evaluation thresholds.

The rule (:func:`stereo_depth_error`)
-------------------------------------
A nadir stereo pair of a pinhole camera with focal length ``f`` pixels, baseline ``b``
at height ``h`` above flat ground sees a ground point with disparity ``d = f b / h``
pixels, so ``h = f b / d`` and an error ``σ_px`` of the matched disparity gives

    σ_z = |∂h/∂d| σ_px = f b / d² · σ_px = h² σ_px / (f b).

Consecutive lawnmower images are ``b = (1 - forward_overlap) · L`` apart, with ``L``
the along-track footprint ``h · H / f`` (``H`` the image height in pixels: the image
top points along the lane), so ``f`` cancels and the error is linear in the height:

    σ_z = h σ_px / ((1 - forward_overlap) H),   h(σ_z) = σ_z (1 - forward_overlap) H / σ_px.

The ground sampling distance is ``GSD = h / f``. Example, the paper's camera
(1440 x 1080 px, 90° → f = 720 px, σ_px = 1) at 80 % forward overlap: ``h = 216 σ_z``,
so 0.5 m needs 108 m above ground (GSD 15 cm), 0.25 m needs 54 m, and 1 m 216 m.
"""

from __future__ import annotations

import dataclasses
import math

from .errors import InputError

__all__ = ["SIGMA_MAX_FACTOR", "COMPLETE_FACTOR", "ACTIVE_CEILING_FACTOR", "DENSITY_FACTOR", "stereo_depth_error", "height_for_accuracy", "height_for_gsd",
           "requirement_settings", "resolve_requirement"]

#: The active planner's clamp of the bound (``information.sigma_max``) is this multiple
#: of the accuracy (the defaults' ratio: 1 m clamp for 0.5 m).
SIGMA_MAX_FACTOR = 2.0

#: The active planner's completion bound (``complete.bound_m``) is this multiple of the
#: accuracy: it stops once ``complete.fraction`` of the ROI has a bound below it. The
#: bound is one standard deviation of a landmark at the cell centre; the judges' error
#: also holds the surface between sparse points, missed detections and failed matches,
#: and the map's bound runs ahead of their completeness (on the calibration seed the
#: bound calls the valley complete at 80 s, the judge reaches 95 % at 194 s). Measured
#: on the calibration seed (valley, fast judge, fraction 0.98): 0.5 x the accuracy
#: stops at 0.957 (0.5 m) but at 0.779 (1 m); 0.25 x stops at 0.979 and 0.985.
COMPLETE_FACTOR = 0.25

#: The active planner's own ceiling (``active.max_agl_m``) is this multiple of the
#: requirement's height. Above it one image covers more ground but with a coarser pixel
#: footprint: the judge detects fewer landmarks per cell and boulders between them are
#: missed, which the per-cell bound does not see (on the calibration seed, valley at
#: 0.5 m: no ceiling 232 s to 95 %, 1.5x 194 s, 1.25x 182 s; 1.5x keeps room for the
#: loiter circles' terrain relief). The start height is at most the requirement's.
ACTIVE_CEILING_FACTOR = 1.5

#: The information map's feature-density reference distance (``information.density_range_m``)
#: is this multiple of the requirement's height: a view from farther carries
#: ``(d_ref / d)²`` of its information, as the cell yields fewer features at a pixel
#: footprint coarser than the requirement's GSD (:func:`fisherview.kernels.cell_info`).
#: 1.0 by the rule itself (the GSD at which the lawnmower meets the requirement), not
#: fitted; on the calibration seeds 100 and 101 at 0.5 m (fast judge) it brought the time
#: to 95 % from 194 / 206 s to 172 / 160 s on the valley and from 440 / 382 s to
#: 320 / 426 s on the slope (0.75 gave 174 / 152 and 302 / 390 s). Session 8 tried
#: 0.75 on the calibration seeds of all four terrains (valley and slope 100-104, Sertig
#: and Hinwil 100-101): the effect depends on the terrain, -8.4 and -21.2 s (-4.8 %,
#: -5.9 %) on the synthetic valley and slope, +3 and +7 s (+1.3 %, +7.9 %) on the real
#: DEMs, about nothing on average; the result seeds agreed (-6.8, -21.6, +4.8, +7.2 s), so
#: the rule's 1.0 stays (``--density-range`` sets another distance).
DENSITY_FACTOR = 1.0


def stereo_depth_error(agl_m: float, focal_px: float, height_px: float, sigma_px: float,
                       forward_overlap: float) -> float:
    """Vertical error σ_z (metres) of a nadir stereo pair at ``agl_m`` metres above
    ground, one forward-overlap spacing apart (the rule of the module docstring):
    ``σ_z = h² σ_px / (f b)`` with ``b = (1 - forward_overlap) h H / f``.

    >>> round(stereo_depth_error(100.0, 720.0, 1080, 1.0, 0.8), 4)   # the paper's camera
    0.463
    """
    baseline = (1.0 - forward_overlap) * agl_m * height_px / focal_px
    return agl_m * agl_m * sigma_px / (focal_px * baseline)


def height_for_accuracy(accuracy_m: float, height_px: float, sigma_px: float, forward_overlap: float) -> float:
    """The highest height above ground (metres) whose :func:`stereo_depth_error` is at
    most ``accuracy_m``: ``σ_z (1 - forward_overlap) H / σ_px``.

    >>> round(height_for_accuracy(0.5, 1080, 1.0, 0.8), 6)
    108.0
    """
    return accuracy_m * (1.0 - forward_overlap) * height_px / sigma_px


def height_for_gsd(gsd_cm: float, focal_px: float) -> float:
    """Height above ground (metres) of a ground sampling distance of ``gsd_cm`` cm/px: ``GSD f``."""
    return gsd_cm / 100.0 * focal_px


def _positive(name: str, v) -> float:
    v = float(v)
    if not (v > 0) or not math.isfinite(v):
        raise InputError(f"{name} must be a positive finite number, got {v:g}")
    return v


def _up(x: float, digits: int = 3) -> float:
    """``x`` rounded up to ``digits`` decimals (a feasible value to suggest)."""
    s = 10 ** digits
    return math.ceil(x * s - 1e-9) / s


def requirement_settings(camera, forward_overlap: float, clearance_m: float, max_agl_m: float,
                         accuracy_m: float | None = None, gsd_cm: float | None = None) -> tuple[float, float]:
    """(height above ground, accuracy) of a requirement, metres: the highest height that
    meets ``accuracy_m`` (by :func:`stereo_depth_error`) and, when given, the height of
    ``gsd_cm``, at most ``max_agl_m``; the accuracy is ``accuracy_m`` or, with only a
    GSD, the accuracy at the GSD's height. InputError when the height is below the
    terrain clearance or the GSD's height misses the accuracy (the message names the
    nearest feasible value)."""
    f, H, s = camera.focal_px, camera.height, camera.sigma_px
    fo = forward_overlap
    heights = []
    if accuracy_m is not None:
        acc = _positive("--accuracy", accuracy_m)
        h = height_for_accuracy(acc, H, s, fo)
        if h < clearance_m:
            best = stereo_depth_error(clearance_m, f, H, s, fo) if clearance_m > 0 else 0.0
            raise InputError(f"--accuracy {acc:g} m needs a height of {h:.1f} m above ground, below the terrain "
                             f"clearance {clearance_m:g} m: this camera reaches about {_up(best)} m at the "
                             f"clearance (image height {H} px, sigma {s:g} px, forward overlap {fo:g})")
        heights.append(h)
    if gsd_cm is not None:
        gsd = _positive("--gsd", gsd_cm)
        h = height_for_gsd(gsd, f)
        if h < clearance_m:
            raise InputError(f"--gsd {gsd:g} cm needs a height of {h:.1f} m above ground, below the terrain clearance "
                             f"{clearance_m:g} m: this camera's GSD at the clearance is about "
                             f"{_up(clearance_m / f * 100, 2)} cm")
        err = stereo_depth_error(h, f, H, s, fo)
        if accuracy_m is not None and err > accuracy_m * (1 + 1e-9):
            finest = _gsd_floor(heights[0] / f * 100)
            raise InputError(f"--gsd {gsd:g} cm and --accuracy {accuracy_m:g} m contradict: at the GSD's height "
                             f"({h:.1f} m above ground) the vertical error is {err:.3f} m, worse than "
                             f"{accuracy_m:g} m; for {accuracy_m:g} m choose --gsd {finest:g} or finer")
        heights.append(h)
        if accuracy_m is None:
            accuracy_m = round(err, 6)
    if not heights:
        raise InputError("a requirement needs --accuracy or --gsd")
    h = min(min(heights), max_agl_m)
    return math.floor(h * 1000 + 1e-6) / 1000, float(accuracy_m)   # down to the millimetre: still meets it


def _gsd_floor(cm: float) -> float:
    return math.floor(cm * 100 + 1e-6) / 100


def resolve_requirement(cfg, explicit=frozenset()):
    """``cfg`` (a :class:`~fisherview.config.SurveyConfig`) with the settings its
    requirement (``accuracy_m`` / ``gsd_cm``) implies, except those whose dotted paths
    are in ``explicit`` (set by the user):

    * ``coverage.agl_m``: the height of :func:`requirement_settings`;
    * ``complete.bound_m``: :data:`COMPLETE_FACTOR` x the accuracy; ``information.sigma_max``:
      :data:`SIGMA_MAX_FACTOR` x the accuracy;
    * ``active.max_agl_m``: :data:`ACTIVE_CEILING_FACTOR` x the height (at most the
      safety limit); ``start.agl_m``: at most the height;
    * ``information.density_range_m``: :data:`DENSITY_FACTOR` x the height;
    * ``evaluation.e_max``: ``(accuracy,)``.

    Without a requirement ``cfg`` is returned as it is. An explicit ``coverage.agl_m``
    below the terrain clearance is an InputError, with or without a requirement.
    """
    explicit = set(explicit)
    clearance = cfg.safety.clearance_m
    if "coverage.agl_m" in explicit:
        agl = _positive("--agl", cfg.coverage.agl_m)
        if agl < clearance:
            raise InputError(f"--agl {agl:g} m is below the terrain clearance {clearance:g} m; fly at least "
                             f"{clearance:g} m above ground (or lower --clearance)")
    if cfg.accuracy_m is None and cfg.gsd_cm is None:
        return cfg
    h, acc = requirement_settings(cfg.camera.camera(), cfg.coverage.forward_overlap, clearance, cfg.safety.max_agl_m,
                                  cfg.accuracy_m, cfg.gsd_cm)
    ceiling = min(ACTIVE_CEILING_FACTOR * h, cfg.safety.max_agl_m)
    parts = {"coverage": {"agl_m": h}, "complete": {"bound_m": round(COMPLETE_FACTOR * acc, 6)},
             "active": {"max_agl_m": round(ceiling, 3)}, "start": {"agl_m": min(cfg.start.agl_m, h)},
             "information": {"sigma_max": SIGMA_MAX_FACTOR * acc, "density_range_m": round(DENSITY_FACTOR * h, 3)},
             "evaluation": {"e_max": (acc,)}}
    changes = {}
    for part, fields in parts.items():
        keep = {k: v for k, v in fields.items() if f"{part}.{k}" not in explicit}
        if keep:
            changes[part] = dataclasses.replace(getattr(cfg, part), **keep)
    return dataclasses.replace(cfg, **changes)
