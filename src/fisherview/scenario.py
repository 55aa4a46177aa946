"""From a run configuration to the objects of the math core: terrain, truth, camera."""

from __future__ import annotations

from . import budget
from .camera import Camera
from .errors import InputError
from .io.geotiff import DEFAULT_GEOFENCE_MARGIN_M
from .terrain import DEFAULT_SYNTHETIC_ORIGIN, SYNTHETIC_KINDS, Terrain, _check_resolution, synthetic_shape

__all__ = ["terrain_from_spec", "terrain_from_config", "truth_terrain", "truth_relief", "TRUTH_RELIEF", "check_budget",
           "judged_images", "camera_from_config", "FLAT_SPEC", "DEFAULT_GEOFENCE_MARGIN_M"]

#: the built-in "flat" scenario: a level 1200 m map with a 400 m square ROI in its centre
FLAT_SPEC = dict(size=1200.0, roi=400.0, elevation=1500.0)


def parse_origin(text):
    """'CRS,X,Y' (e.g. 'EPSG:2056,2783000,1186000') -> (crs, x, y); None -> default."""
    if text in (None, ""):
        return None
    if isinstance(text, (list, tuple)):
        return (str(text[0]), float(text[1]), float(text[2]))
    parts = str(text).split(",")
    try:
        crs, x, y = parts[0], float(parts[1]), float(parts[2])
        from pyproj import CRS
        c = CRS.from_user_input(crs)
        if not c.is_projected:
            raise ValueError("not a projected CRS")
    except Exception as exc:  # noqa: BLE001 - any parse failure is the user's input
        raise InputError(f"--origin takes CRS,X,Y with a projected CRS in metres, got {text!r} ({exc})") from None
    return (crs, x, y)


def _planning_check(extent, resolution):
    budget.check_fits(lambda r: budget.planning_bytes(extent, r), resolution, "resolution")


def judged_images(cfg: dict) -> budget.JudgedImages | None:
    """What a survey's images bound of the fast judge's memory
    (:class:`~fisherview.budget.JudgedImages`): one image per ``active.view_interval_s``
    (the lawnmower triggers less often), taken between the clearance and the height limit
    above the ground along ``duration x (airspeed + wind)`` metres, and the judge's
    detected features per m² (at most COLMAP's cap per image, times the calibrated
    ``detection_factor``); None for other runs
    (every landmark may then be reconstructed)."""
    if cfg.get("command") != "survey" or "duration_s" not in cfg:
        return None
    import math
    from .config import wind_vector
    from .evaluation.fast import calibration
    from .evaluation.render import DETAIL_MIN_M
    from .evaluation.texture import SIFT_MAX_LOCATIONS
    cam = camera_from_config(cfg["camera"])
    duration = float(cfg["duration_s"])
    interval = float(cfg.get("active", {}).get("view_interval_s", 2.0))
    safety = cfg.get("safety", {})
    speed = float(cfg.get("vehicle", {}).get("airspeed_mps", 15.0)) + math.hypot(*wind_vector(cfg.get("wind")))
    # whatever the texture, a view keeps at most the detector's cap of features (times
    # the share that make landmarks): per pixel at most that over the image's pixels
    per_px = calibration()["parameters"]["detection_factor"] * SIFT_MAX_LOCATIONS / (cam.width * cam.height)

    def detected(h):
        return per_px * max(h / cam.focal_px, DETAIL_MIN_M / 2) ** -2.0
    return budget.JudgedImages(int(duration / interval) + 1, cam.width * cam.height,
                               (cam.width / cam.focal_px, cam.height / cam.focal_px),
                               (float(safety.get("clearance_m", 30.0)), float(safety.get("max_agl_m", 400.0))),
                               detected, duration * speed)


def _truth_bytes(cfg: dict):
    """``f(extent, resolution)``: :func:`fisherview.budget.truth_bytes` for this run."""
    images = judged_images(cfg)
    k = int(cfg.get("evaluation", {}).get("landmarks_per_cell", 2))
    return lambda extent, r: budget.truth_bytes(extent, r, images, k)


def _truth_check(cfg: dict):
    planning_resolution = cfg.get("resolution")
    truth = _truth_bytes(cfg)

    def check(extent, resolution):
        base = budget.planning_bytes(extent, planning_resolution) if planning_resolution else 0
        budget.check_fits(lambda r: truth(extent, r), resolution, "evaluation resolution", base_bytes=base)
    return check


def _builtin_extent(spec, resolution) -> budget.GridExtent:
    res = _check_resolution(resolution)
    if spec == "flat":
        return budget.GridExtent((FLAT_SPEC["size"],) * 2, (FLAT_SPEC["roi"],) * 2)
    (ny, nx), _ = synthetic_shape(spec, res)
    return budget.GridExtent((nx * res, ny * res), SYNTHETIC_KINDS[spec])


def terrain_from_spec(spec: str, resolution: float = 5.0, roi=None, seed: int = 0, origin=None,
                      geofence_margin_m: float = DEFAULT_GEOFENCE_MARGIN_M, memory_check=None) -> Terrain:
    """Terrain from a spec: ``valley``, ``slope``, ``flat`` or a DEM path. ``origin``
    places a built-in terrain's south-west map corner (``CRS,X,Y``; default
    :data:`~fisherview.terrain.DEFAULT_SYNTHETIC_ORIGIN`, UTM 32N near Davos).

    A DEM is read only around the ROI (:func:`~fisherview.io.geotiff.read_terrain`: the
    ROI's bounding box + ``geofence_margin_m`` + the line-of-sight margin). Before any
    grid is built, its memory is estimated (default: the planning terrain, information
    map, planner and safety checker, :func:`fisherview.budget.planning_bytes`) and a
    setting that would not fit is refused with the nearest resolution that does.
    """
    check = memory_check or _planning_check
    org = parse_origin(origin)
    if spec in SYNTHETIC_KINDS or spec == "flat":
        check(_builtin_extent(spec, resolution), _check_resolution(resolution))
    if spec in SYNTHETIC_KINDS:
        t = Terrain.synthetic(spec, resolution=resolution, seed=seed, origin=org)
    elif spec == "flat":
        crs, ox, oy = org or DEFAULT_SYNTHETIC_ORIGIN
        s = FLAT_SPEC["size"]
        t = Terrain.flat((ox, oy, ox + s, oy + s), resolution, FLAT_SPEC["elevation"], crs=crs)
        half = FLAT_SPEC["roi"] / 2
        cx, cy = ox + s / 2, oy + s / 2
        import numpy as np
        X, Y = np.meshgrid(t.centers_x, t.centers_y)
        t = t.with_roi((abs(X - cx) <= half) & (abs(Y - cy) <= half))
    else:
        from .io.geotiff import read_terrain
        return read_terrain(spec, resolution=resolution, roi=roi, geofence_margin_m=geofence_margin_m,
                            memory_check=check)
    if roi is not None:
        from .io.roi import rasterize_roi, roi_in_crs
        geom = roi_in_crs(roi, t.crs)
        mask = rasterize_roi(geom, t.centers_x, t.centers_y)
        if not mask.any():
            from shapely.geometry import box
            if geom.intersects(box(*t.bounds)):
                gx0, gy0, gx1, gy1 = geom.bounds
                raise InputError(f"the region of interest ({gx1 - gx0:.0f} x {gy1 - gy0:.0f} m) holds no cell centre "
                                 f"of the {t.resolution:g} m grid: choose a larger ROI or a finer --resolution")
            raise InputError("the region of interest does not overlap the built-in terrain")
        t = t.with_roi(mask)
    return t


def _margin(cfg: dict) -> float:
    return float(cfg.get("safety", {}).get("geofence_margin_m", DEFAULT_GEOFENCE_MARGIN_M))


def terrain_from_config(cfg: dict) -> Terrain:
    """The planning terrain of a run configuration (its geofence margin included)."""
    return terrain_from_spec(cfg["terrain"], cfg["resolution"], cfg.get("roi"), int(cfg.get("terrain_seed", 0)),
                             cfg.get("origin"), geofence_margin_m=_margin(cfg))


#: relief the built-in terrains' ground truth has and their planning prior does not
#: (hummocks and boulders, as on a real alpine slope): undulation, a sum of sinusoids of
#: wavelengths 12-60 m whose single peak-to-trough heights grow from 1 m to 5 m with the
#: wavelength (seeded directions and phases; the sum: 1.1 m standard deviation, 4-5 m
#: from trough to peak within 30 m, slopes of 10° median), and boulders, rounded caps (half
#: ellipsoids) of radius 0.75-2.5 m (log-uniform) and height 0.5-0.9 radius, 25 per
#: hectare on average (one candidate per 10 m lattice cell, probability 1/4). Both are
#: functions of the position relative to the map's south-west corner and of
#: ``terrain_seed``, so every evaluation resolution samples the same ground.
TRUTH_RELIEF = dict(undulation_wavelength_m=(12.0, 60.0), undulation_peak_to_trough_m=(1.0, 5.0),
                    undulation_components=8, boulder_radius_m=(0.75, 2.5), boulder_height_ratio=(0.5, 0.9),
                    boulder_lattice_m=10.0, boulder_probability=0.25)


def _hash01(seed: int, a, b, salt: int):
    """Uniform [0, 1) from integer arrays (a, b): splitmix64 of (seed, salt, a, b)."""
    import numpy as np

    def mix(z):
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))
    with np.errstate(over="ignore"):
        a = np.asarray(a, dtype=np.int64).astype(np.uint64)
        b = np.asarray(b, dtype=np.int64).astype(np.uint64)
        h = mix(mix(np.full(a.shape, (int(seed) * 1000003 + salt) % 2 ** 64, dtype=np.uint64)) ^ a)
        h = mix(h ^ (b * np.uint64(0x9E3779B1)))
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 2 ** 53)


def truth_relief(terrain: Terrain, seed: int = 0, out=None):
    """The :data:`TRUTH_RELIEF` (metres, shape of ``terrain``) at the cell centres of
    ``terrain``, a built-in map, relative to its south-west corner; added into ``out``
    (in place, block by block: no full-grid temporaries) when given."""
    import numpy as np
    rp = TRUTH_RELIEF
    cx = terrain.centers_x - terrain.x0
    cy = terrain.centers_y - terrain.y0
    z = np.zeros(terrain.shape) if out is None else out
    rng = np.random.default_rng([int(seed), 0x7A07])
    n = rp["undulation_components"]
    wl = np.geomspace(*rp["undulation_wavelength_m"], n)
    lo, hi = rp["undulation_wavelength_m"]
    h0, h1 = rp["undulation_peak_to_trough_m"]
    amp = 0.5 * (h0 + (h1 - h0) * (wl - lo) / (hi - lo))   # half of the peak-to-trough height
    amp *= 0.8 / np.sqrt(n / 2)   # the sum: standard deviation 1.1 m, 4-5 m peak to trough within 30 m
    theta = rng.uniform(0, np.pi, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    for r0 in range(0, len(cy), 256):
        yb = cy[r0:r0 + 256, None]
        blk = z[r0:r0 + 256]
        for a, w, th, ph in zip(amp, wl, theta, phase):
            blk += a * np.sin(2 * np.pi / w * (np.cos(th) * cx[None, :] + np.sin(th) * yb) + ph)
    # boulders: one candidate per lattice cell
    L = rp["boulder_lattice_m"]
    res = terrain.resolution
    ny, nx = terrain.shape
    ca, cb = np.meshgrid(np.arange(int(np.ceil(nx * res / L)) + 1), np.arange(int(np.ceil(ny * res / L)) + 1))
    ca, cb = ca.ravel(), cb.ravel()
    take = _hash01(seed, ca, cb, 1) < rp["boulder_probability"]
    ca, cb = ca[take], cb[take]
    bx = (ca + _hash01(seed, ca, cb, 2)) * L
    by = (cb + _hash01(seed, ca, cb, 3)) * L
    r0, r1 = rp["boulder_radius_m"]
    rad = r0 * (r1 / r0) ** _hash01(seed, ca, cb, 4)
    q0, q1 = rp["boulder_height_ratio"]
    hgt = rad * (q0 + (q1 - q0) * _hash01(seed, ca, cb, 5))
    for x, y, r, h in zip(bx, by, rad, hgt):
        i0, i1 = np.searchsorted(cx, x - r), np.searchsorted(cx, x + r)
        j0, j1 = np.searchsorted(cy, y - r), np.searchsorted(cy, y + r)
        if i1 <= i0 or j1 <= j0:
            continue
        d2 = ((cx[None, i0:i1] - x) ** 2 + (cy[j0:j1, None] - y) ** 2) / (r * r)
        z[j0:j1, i0:i1] += h * np.sqrt(np.clip(1.0 - d2, 0.0, None))
    return z


def truth_terrain(cfg: dict) -> Terrain:
    """The ground truth for evaluation: the same terrain (the same window of a DEM) at the
    evaluation resolution. On the built-in terrains (valley, slope, flat) the truth also
    has the :data:`TRUTH_RELIEF` (undulation and boulders, seeded by ``terrain_seed``)
    that the planner's smooth prior does not have; a DEM is its own truth. Refused
    before any allocation when the planning grid and the truth together would not fit in
    memory (:func:`fisherview.budget.truth_bytes`)."""
    ev = cfg.get("evaluation", {})
    spec = cfg["terrain"]
    check = _truth_check(cfg)
    if spec in SYNTHETIC_KINDS or spec == "flat":
        res = float(ev.get("resolution", 1.0))
        seed = int(cfg.get("terrain_seed", 0))
        t = terrain_from_spec(spec, res, cfg.get("roi"), seed, cfg.get("origin"), memory_check=check)
        import numpy as np
        elev = np.array(t.elevation, dtype=np.float64)
        truth_relief(t, seed, out=elev)
        keep = (t.resolution, t.x0, t.y0, t.roi_mask, t.crs, t.source_crs, t.name, t.source_window)
        del t   # its normals and areas: the new terrain's peak stays within the estimate
        return Terrain(elev, *keep)
    return terrain_from_spec(spec, ev.get("resolution"), cfg.get("roi"), geofence_margin_m=_margin(cfg),
                             memory_check=check)


def check_budget(cfg: dict) -> int:
    """Refuse, before any work, a run configuration whose planning grid and evaluation
    truth (with the fast judge's phases, :func:`fisherview.budget.truth_bytes`, bounded
    by a survey's images, :func:`judged_images`) would not fit in memory together
    (:class:`InputError` naming the nearest resolution that fits, the other one kept);
    from the DEM's metadata only. Returns the estimate (bytes)."""
    spec = cfg["terrain"]
    ev = cfg.get("evaluation", {})
    if spec in SYNTHETIC_KINDS or spec == "flat":
        res = _check_resolution(cfg["resolution"])
        ev_res = _check_resolution(ev.get("resolution", 1.0))
        ext_p, ext_t = _builtin_extent(spec, res), _builtin_extent(spec, ev_res)
    else:
        from .io.geotiff import window_extent
        ext_p, res = window_extent(spec, cfg.get("resolution"), cfg.get("roi"), _margin(cfg))
        ext_t, ev_res = window_extent(spec, ev.get("resolution"), cfg.get("roi"), _margin(cfg))
    judged = ev.get("evaluator", "fast") not in (None, "none")
    truth = _truth_bytes(cfg)(ext_t, ev_res) if judged else 0
    # a planning resolution named on refusal leaves room for the judge at its resolution
    # (unless the judge does not fit at all: its own check then names an evaluation resolution)
    fits = truth + budget.planning_bytes(ext_p, budget.RESOLUTION_LADDER[-1]) <= budget.memory_limit_bytes()
    budget.check_fits(lambda r: budget.planning_bytes(ext_p, r), res, "resolution", base_bytes=truth if fits else 0)
    need = budget.planning_bytes(ext_p, res)
    if judged:
        _truth_check({**cfg, "resolution": res})(ext_t, ev_res)
        need += truth
    return need


def camera_from_config(c: dict) -> Camera:
    return Camera(int(c["width"]), int(c["height"]), float(c.get("hfov_deg", 90.0)), float(c.get("sigma_px", 1.0)))
