"""From a run configuration to the objects of the math core: terrain, truth, camera."""

from __future__ import annotations

from .camera import Camera
from .errors import InputError
from .terrain import DEFAULT_SYNTHETIC_ORIGIN, SYNTHETIC_KINDS, Terrain

__all__ = ["terrain_from_spec", "truth_terrain", "camera_from_config", "FLAT_SPEC"]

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


def terrain_from_spec(spec: str, resolution: float = 5.0, roi=None, seed: int = 0, origin=None) -> Terrain:
    """Terrain from a spec: ``valley``, ``slope``, ``flat`` or a DEM path. ``origin``
    places a built-in terrain's south-west map corner (``CRS,X,Y``; default
    :data:`~fisherview.terrain.DEFAULT_SYNTHETIC_ORIGIN`, UTM 32N near Davos)."""
    org = parse_origin(origin)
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
        return Terrain.from_geotiff(spec, resolution=resolution, roi=roi)
    if roi is not None:
        from .io.roi import rasterize_roi, roi_in_crs
        mask = rasterize_roi(roi_in_crs(roi, t.crs), t.centers_x, t.centers_y)
        if not mask.any():
            raise InputError("the region of interest does not overlap the built-in terrain")
        t = t.with_roi(mask)
    return t


def truth_terrain(cfg: dict) -> Terrain:
    """The ground truth for evaluation: the same terrain at the evaluation resolution."""
    ev = cfg.get("evaluation", {})
    res = float(ev.get("resolution", 1.0))
    spec = cfg["terrain"]
    if spec in SYNTHETIC_KINDS or spec == "flat":
        return terrain_from_spec(spec, res, cfg.get("roi"), int(cfg.get("terrain_seed", 0)), cfg.get("origin"))
    return Terrain.from_geotiff(spec, resolution=ev.get("resolution"), roi=cfg.get("roi"))


def camera_from_config(c: dict) -> Camera:
    return Camera(int(c["width"]), int(c["height"]), float(c.get("hfov_deg", 90.0)), float(c.get("sigma_px", 1.0)))
