"""DEM GeoTIFFs in, GeoTIFF maps out (rasterio).

Reading: any projected CRS in metres is used as it is; a geographic CRS (degrees) or a
projected CRS in other units is reprojected to the local UTM zone. Nodata becomes NaN.
The grid is flipped to the south-up layout of :class:`~fisherview.terrain.Terrain`.

Only what the work needs is read: with a region of interest, the window of the file
covering the ROI's bounding box plus ``geofence_margin_m`` (where the aircraft may fly,
default 400 m as in the survey) plus ``sight_margin_m`` (default
:data:`LINE_OF_SIGHT_MARGIN_M` = 160 m, see there), by a windowed read (from an overview
when the requested cells are much coarser than the file's). The destination grid is the
sub-grid of the one a whole-file read would give (same lattice), so the values of the
cells are the same. :func:`dem_info` streams the file strip by strip (bounded memory).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import budget
from ..errors import InputError
from ..terrain import SourceWindow, Terrain, _check_resolution

__all__ = ["read_terrain", "dem_info", "window_extent", "write_grid_geotiff", "utm_crs_for", "DEFAULT_GEOFENCE_MARGIN_M",
           "LINE_OF_SIGHT_MARGIN_M", "PLAUSIBLE_ELEVATION_M"]

#: the survey's default geofence margin around the ROI (m): the aircraft stays inside it
DEFAULT_GEOFENCE_MARGIN_M = 400.0

#: terrain read beyond the geofence (m). Every camera is inside the geofence and every
#: ROI cell inside the ROI, so every line of sight the information map, the safety
#: checker and the fast evaluator test lies inside the fence already (the fence is the
#: ROI buffered, which holds the segments between its points and the ROI); the information
#: map's far horizon looks 160 m from a ROI cell, also inside. What lies beyond the fence
#: only shows in the images: 160 m is the information map's far horizon and the half
#: width of a nadir footprint of the 90° paper camera at 160 m above ground, so a nadir
#: image taken on the fence at the usual 100-160 m above ground is wholly textured for
#: the renderer (oblique views at the fence may still see the map's edge).
LINE_OF_SIGHT_MARGIN_M = 160.0

#: elevations outside this range (m) are not terrain in metres (centimetres? feet?)
PLAUSIBLE_ELEVATION_M = (-500.0, 9000.0)

#: |values| at least this large are undeclared nodata (e.g. float32 -3.4e38)
_ABSURD = 1e20
#: common integer nodata sentinels, named in the plausibility message
#: bytes per source pixel while a window is read: float32 + mask + float64 copy
_READ_BYTES_PER_PIXEL = 13
_SENTINELS = (-9999.0, -99999.0, -32768.0, -32767.0, 32767.0, -3.4028234663852886e38)


def utm_crs_for(lon: float, lat: float) -> str:
    """EPSG code string of the UTM zone holding (lon, lat)."""
    zone = int(math.floor((lon + 180.0) / 6.0)) % 60 + 1
    return f"EPSG:{32600 + zone if lat >= 0 else 32700 + zone}"


def _open(path):
    import rasterio
    from rasterio.errors import RasterioIOError

    p = Path(path)
    if not p.exists():
        raise InputError(f"DEM file not found: {path}")
    if p.is_dir():
        raise InputError(f"DEM path is a folder, not a file: {path}")
    if p.stat().st_size == 0:
        raise InputError(f"DEM file is empty: {path}")
    try:
        return rasterio.open(p)
    except RasterioIOError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else "unreadable"
        raise InputError(f"cannot read DEM {path}: not a readable raster ({msg})") from None


def _probe(src, path) -> None:
    """Read the first and the last pixel: a truncated or damaged file fails here, with a
    message that says so, rather than as a missing CRS or half-way through a read."""
    from rasterio.errors import RasterioError
    from rasterio.windows import Window
    try:
        for c, r in ((0, 0), (src.width - 1, src.height - 1)):
            src.read(1, window=Window(c, r, 1, 1))
    except RasterioError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else "unreadable"
        raise InputError(f"cannot read DEM {path}: the file is damaged or truncated ({msg})") from None


class _Grid:
    """The destination lattice of a whole-file read: working CRS, cell size, the
    top-left corner (L, T) and the size (NX, NY) in cells."""

    def __init__(self, src, path, resolution):
        from rasterio.crs import CRS
        from rasterio.warp import calculate_default_transform, transform_bounds

        if src.count < 1:
            raise InputError(f"DEM {path} has no raster band")
        _probe(src, path)
        if src.crs is None:
            raise InputError(f"DEM {path} has no coordinate reference system")
        t = src.transform
        if t.b != 0 or t.d != 0:
            raise InputError(f"DEM {path} has a rotated geotransform, which is not supported")
        self.path = path
        self.source_crs = src.crs
        self.source_crs_name = src.crs.to_string()
        try:
            units = (src.crs.linear_units or "").lower()
        except Exception:  # pragma: no cover - exotic CRS
            units = ""
        self.metric = src.crs.is_projected and units in ("metre", "meter", "m", "metres", "meters")
        self.native = abs(t.a), abs(t.e)
        if self.metric:
            self.dst_crs, self.dst_crs_name = src.crs, self.source_crs_name
            self.res = resolution or min(self.native)
            L, B, R, T = src.bounds
        else:
            lo, b, r, tp = transform_bounds(src.crs, "EPSG:4326", *src.bounds)
            if not all(np.isfinite([lo, b, r, tp])) or abs(b) > 84 or abs(tp) > 84:
                raise InputError(f"DEM {path} bounds cannot be placed in a UTM zone")
            self.dst_crs_name = utm_crs_for((lo + r) / 2, (b + tp) / 2)
            self.dst_crs = CRS.from_string(self.dst_crs_name)
            dt, _, _ = calculate_default_transform(src.crs, self.dst_crs, src.width, src.height, *src.bounds)
            self.res = resolution or min(abs(dt.a), abs(dt.e))
            L, B, R, T = transform_bounds(src.crs, self.dst_crs, *src.bounds)
        res = self.res
        self.L, self.T = L, T
        self.NX = int(math.floor((R - L) / res + 1e-9))
        self.NY = int(math.floor((T - B) / res + 1e-9))
        if self.NX < 2 or self.NY < 2:
            raise InputError(f"resolution {res:g} m leaves fewer than 2 x 2 cells of the DEM {path}")
        self.same_grid = self.metric and math.isclose(self.native[0], res) and math.isclose(self.native[1], res)

    @property
    def bounds(self):
        return (self.L, self.T - self.NY * self.res, self.L + self.NX * self.res, self.T)

    def window_for(self, geom, margin_m: float):
        """(r0, r1, i0, i1): destination rows (from the top) and columns covering the
        geometry's bounding box plus ``margin_m``, clipped to the map."""
        gx0, gy0, gx1, gy1 = geom.bounds
        res, m = self.res, float(margin_m)
        i0 = min(max(int(math.floor((gx0 - m - self.L) / res + 1e-9)), 0), self.NX)
        i1 = min(max(int(math.ceil((gx1 + m - self.L) / res - 1e-9)), 0), self.NX)
        r0 = min(max(int(math.floor((self.T - gy1 - m) / res + 1e-9)), 0), self.NY)
        r1 = min(max(int(math.ceil((self.T - gy0 + m) / res - 1e-9)), 0), self.NY)
        if i1 - i0 < 2:
            i0, i1 = max(0, min(i0, self.NX - 2)), max(0, min(i0, self.NX - 2)) + 2
        if r1 - r0 < 2:
            r0, r1 = max(0, min(r0, self.NY - 2)), max(0, min(r0, self.NY - 2)) + 2
        return r0, r1, i0, i1


def _read_cells(src, g: _Grid, r0, r1, i0, i1):
    """Destination cells rows r0:r1 (from the top), columns i0:i1 of the lattice, as a
    float64 north-up array with NaN for nodata, and the :class:`SourceWindow` read."""
    from rasterio.enums import Resampling
    from rasterio.transform import from_origin
    from rasterio.warp import reproject, transform_bounds
    from rasterio.windows import Window, from_bounds

    res = g.res
    ny, nx = r1 - r0, i1 - i0
    xmin, xmax = g.L + i0 * res, g.L + i1 * res
    ymax, ymin = g.T - r0 * res, g.T - r1 * res
    factor = 1
    if g.same_grid:
        # native grid: the lattice's cells are the file's pixels
        col0, row0, col1, row1 = i0, r0, i1, r1
    else:
        if g.metric:
            w = from_bounds(xmin, ymin, xmax, ymax, transform=src.transform)
        else:
            w = from_bounds(*transform_bounds(g.dst_crs, g.source_crs, xmin, ymin, xmax, ymax, densify_pts=21),
                            transform=src.transform)
        pad = 2  # the bilinear kernel's support, and rounding
        col0 = max(0, int(math.floor(w.col_off)) - pad)
        row0 = max(0, int(math.floor(w.row_off)) - pad)
        col1 = min(src.width, int(math.ceil(w.col_off + w.width)) + pad)
        row1 = min(src.height, int(math.ceil(w.row_off + w.height)) + pad)
        if g.metric:
            # much coarser cells than the file's: read an overview where the file has one
            fits = [f for f in src.overviews(1) if f * max(g.native) <= res]
            if fits:
                factor = max(fits)
                col0, row0 = col0 // factor * factor, row0 // factor * factor
                col1 = min(src.width, -(-col1 // factor) * factor)
                row1 = min(src.height, -(-row1 // factor) * factor)
        if col1 - col0 < 1 or row1 - row0 < 1:
            raise InputError(f"the region of interest lies outside the data of the DEM {g.path}")
    win = Window(col0, row0, col1 - col0, row1 - row0)
    shape = (-(-win.height // factor), -(-win.width // factor))
    need = shape[0] * shape[1] * _READ_BYTES_PER_PIXEL
    limit = budget.memory_limit_bytes()
    if need > limit:
        raise InputError(f"reading {shape[1]} x {shape[0]} pixels of the DEM {g.path} needs "
                         f"{budget.format_bytes(need)}, more than the {budget.format_bytes(limit)} this machine "
                         f"allows: use a smaller region of interest, or add overviews to the file (gdaladdo)")
    band = src.read(1, window=win, out_shape=shape, resampling=Resampling.nearest, masked=True)
    data = band.astype(np.float64).filled(np.nan)
    del band
    nod = src.nodata
    if nod is not None and np.isfinite(nod):
        data[data == nod] = np.nan
    with np.errstate(invalid="ignore"):
        data[~(np.abs(data) < _ABSURD)] = np.nan  # NaN, inf and undeclared float32 nodata (-3.4e38)
    sw = SourceWindow(col0, row0, col1 - col0, row1 - row0, src.width, src.height,
                      tuple(float(v) for v in src.window_bounds(win)), g.source_crs_name, factor)
    if g.same_grid:
        return data, sw
    st = src.window_transform(win)
    if factor > 1:
        from rasterio.transform import Affine
        st = st @ Affine.scale(win.width / shape[1], win.height / shape[0])
    out = np.full((ny, nx), np.nan)
    coarser = res > 1.5 * min(g.native) if g.metric else False
    reproject(data, out, src_transform=st, src_crs=g.source_crs, src_nodata=np.nan,
              dst_transform=from_origin(xmin, ymax, res, res), dst_crs=g.dst_crs, dst_nodata=np.nan,
              resampling=Resampling.average if coarser else Resampling.bilinear)
    return out, sw


def _check_plausible(lo: float, hi: float, path) -> None:
    pl, ph = PLAUSIBLE_ELEVATION_M
    if lo >= pl and hi <= ph:
        return
    hint = ""
    for v in (lo, hi):
        if any(math.isclose(v, s, rel_tol=1e-6) for s in _SENTINELS):
            hint = f" ({v:g} may be an undeclared nodata value)"
            break
    raise InputError(f"DEM elevations {lo:.0f}..{hi:.0f} are outside {pl:.0f}..{ph:.0f} m: "
                     f"are they in centimetres or feet?{hint} ({path})")


def _default_memory_check(extent, resolution):
    budget.check_fits(lambda r: budget.TERRAIN_BYTES_PER_CELL * extent.cells(r)[0], resolution)


def _plan(src, path, resolution, roi, margin):
    """The lattice, the ROI in the working CRS, the destination window (r0, r1, i0, i1)
    and its :class:`~fisherview.budget.GridExtent`: metadata only, no pixel read."""
    from shapely.geometry import box

    g = _Grid(src, path, resolution)
    geom = None
    if roi is not None:
        from .roi import roi_in_crs
        geom = roi_in_crs(roi, g.dst_crs_name)
        if not geom.intersects(box(*g.bounds)):
            raise InputError(f"the region of interest does not overlap the DEM {path} "
                             f"(ROI bounds {tuple(round(v, 1) for v in geom.bounds)}, "
                             f"DEM bounds {tuple(round(v, 1) for v in g.bounds)} in {g.dst_crs_name})")
        r0, r1, i0, i1 = g.window_for(geom, margin)
    else:
        r0, r1, i0, i1 = 0, g.NY, 0, g.NX
    res = g.res
    map_m = ((i1 - i0) * res, (r1 - r0) * res)
    if geom is not None:
        gx0, gy0, gx1, gy1 = geom.bounds
        win_m = (gx1 - gx0, gy1 - gy0)
        frac = geom.area / max(win_m[0] * win_m[1], 1e-9)
    else:
        win_m, frac = map_m, 1.0
    return g, geom, (r0, r1, i0, i1), budget.GridExtent(map_m, win_m, frac)


def window_extent(path, resolution: float | None = None, roi=None,
                  geofence_margin_m: float = DEFAULT_GEOFENCE_MARGIN_M,
                  sight_margin_m: float = LINE_OF_SIGHT_MARGIN_M):
    """``(GridExtent, resolution)`` of what :func:`read_terrain` would read, from the
    file's metadata only (for memory estimates before any work)."""
    if resolution is not None:
        resolution = _check_resolution(resolution)
    from rasterio.errors import RasterioError
    with _open(path) as src:
        try:
            g, _, _, extent = _plan(src, path, resolution, roi, float(geofence_margin_m) + float(sight_margin_m))
        except RasterioError as exc:
            raise InputError(f"cannot read DEM {path}: {exc}") from None
    return extent, g.res


def read_terrain(path, resolution: float | None = None, roi=None,
                 geofence_margin_m: float = DEFAULT_GEOFENCE_MARGIN_M,
                 sight_margin_m: float = LINE_OF_SIGHT_MARGIN_M, memory_check=None) -> Terrain:
    """Read the part of a DEM that a survey of ``roi`` needs into a :class:`Terrain`.

    Parameters
    ----------
    path : GeoTIFF (or any GDAL raster) with a CRS; band 1 = elevation, metres
    resolution : planning cell size (m); None keeps the native size (square cells)
    roi : shapely polygon in the working CRS, or a GeoJSON / KML file path; None = all
        valid cells of the whole file
    geofence_margin_m, sight_margin_m : with a ROI, the window read is the ROI's
        bounding box plus both margins (clipped to the file), see
        :data:`LINE_OF_SIGHT_MARGIN_M`
    memory_check : ``f(extent: budget.GridExtent, resolution)`` called before any pixel
        is read, raising :class:`InputError` when the grids would not fit; default: the
        terrain grid alone (:func:`fisherview.budget.check_fits`)

    The returned terrain's ``source_window`` says which pixels of the file were read.
    """
    from rasterio.errors import RasterioError

    if resolution is not None:
        resolution = _check_resolution(resolution)
    margin = float(geofence_margin_m) + float(sight_margin_m)
    if not (margin >= 0) or not math.isfinite(margin):
        raise InputError(f"the window margins must be >= 0 m, got {geofence_margin_m} + {sight_margin_m}")
    with _open(path) as src:
        try:
            g, geom, (r0, r1, i0, i1), extent = _plan(src, path, resolution, roi, margin)
            res = g.res
            (memory_check or _default_memory_check)(extent, res)
            out, sw = _read_cells(src, g, r0, r1, i0, i1)
        except RasterioError as exc:
            raise InputError(f"cannot read DEM {path}: the file is damaged or truncated ({exc})") from None
    finite = np.isfinite(out)
    if not finite.any():
        where = " in the window around the region of interest" if roi is not None else ""
        raise InputError(f"DEM {path} holds no valid elevation{where} (all cells are nodata)")
    _check_plausible(float(out[finite].min()), float(out[finite].max()), path)
    del finite
    elevation = np.ascontiguousarray(out[::-1])  # south-up
    del out
    x0, y0 = g.L + i0 * res, g.T - r1 * res
    terrain = Terrain(elevation, res, x0, y0, None, g.dst_crs_name, g.source_crs_name, Path(path).stem, sw)
    del elevation
    if geom is not None:
        from .roi import rasterize_roi
        mask = rasterize_roi(geom, terrain.centers_x, terrain.centers_y)
        if not (mask & np.isfinite(terrain.elevation)).any():
            raise InputError("the region of interest covers no valid DEM cell (too small, or only nodata)")
        terrain = terrain.with_roi(mask)
    return terrain


def dem_info(path, roi=None, resolution: float | None = None,
             geofence_margin_m: float = DEFAULT_GEOFENCE_MARGIN_M,
             sight_margin_m: float = LINE_OF_SIGHT_MARGIN_M, strip_cells: int = 1 << 22) -> dict:
    """What ``fisherview info`` prints, computed strip by strip over the whole file
    (memory bounded by ``strip_cells`` cells, whatever the DEM's size).

    Returns a dict: ``file, source_crs, crs, size (nx, ny), resolution, bounds, elevation
    (lo, hi), valid_cells, cells, roi_area_m2, roi_cells`` and, with a ROI, ``window``
    (:class:`~fisherview.terrain.SourceWindow` of the file read for it) and
    ``window_margin_m``.
    """
    from rasterio.errors import RasterioError

    if resolution is not None:
        resolution = _check_resolution(resolution)
    import rasterio
    from rasterio.windows import Window

    # each strip's blocks are read once: GDAL's block cache (default 5 % of the RAM)
    # would only grow the memory
    with rasterio.Env(GDAL_CACHEMAX=64), _open(path) as src:
        try:
            g = _Grid(src, path, resolution)
            step = max(1, int(strip_cells) // g.NX)
            if g.same_grid:
                bh = src.block_shapes[0][0] if src.block_shapes else 1
                step = max(bh, step // bh * bh)
            lo, hi, valid = math.inf, -math.inf, 0
            nod = src.nodata
            from rasterio.enums import MaskFlags
            plain = g.same_grid and not (set(src.mask_flag_enums[0]) & {MaskFlags.per_dataset, MaskFlags.alpha})
            for r0 in range(0, g.NY, step):
                r1 = min(g.NY, r0 + step)
                if plain:  # the file's own pixels, no mask band: no copy to float64
                    data = src.read(1, window=Window(0, r0, g.NX, r1 - r0))
                    with np.errstate(invalid="ignore"):
                        ok = np.abs(data) < _ABSURD
                    if nod is not None and np.isfinite(nod):
                        ok &= data != data.dtype.type(nod)
                else:
                    data, _ = _read_cells(src, g, r0, r1, 0, g.NX)
                    ok = np.isfinite(data)
                n = int(np.count_nonzero(ok))
                if n:
                    valid += n
                    lo = min(lo, float(np.min(data, where=ok, initial=np.inf)))
                    hi = max(hi, float(np.max(data, where=ok, initial=-np.inf)))
                del data, ok
        except RasterioError as exc:
            raise InputError(f"cannot read DEM {path}: {exc}") from None
    if valid == 0:
        raise InputError(f"DEM {path} holds no valid elevation (all cells are nodata)")
    _check_plausible(lo, hi, path)
    info = {"file": str(path), "source_crs": g.source_crs_name, "crs": g.dst_crs_name, "size": (g.NX, g.NY),
            "resolution": g.res, "bounds": g.bounds, "elevation": (lo, hi), "valid_cells": valid,
            "cells": g.NX * g.NY, "roi_area_m2": valid * g.res ** 2, "roi_cells": valid}
    if roi is not None:
        t = read_terrain(path, resolution, roi, geofence_margin_m, sight_margin_m)
        info.update(roi_area_m2=t.roi_area_m2, roi_cells=int(t.roi_mask.sum()), window=t.source_window,
                    window_margin_m=float(geofence_margin_m) + float(sight_margin_m))
    return info


def write_grid_geotiff(path, terrain: Terrain, values: np.ndarray, description: str = "") -> Path:
    """Write a (ny, nx) south-up grid as a float32 GeoTIFF in the terrain's CRS, atomically."""
    import rasterio
    from rasterio.transform import from_origin

    path = Path(path)
    ny, nx = terrain.shape
    xmin, ymin, xmax, ymax = terrain.bounds
    arr = np.asarray(values, dtype=np.float32)[::-1]
    from .runs import atomic_path
    with atomic_path(path, ".tif") as tmp:
        with rasterio.open(tmp, "w", driver="GTiff", width=nx, height=ny, count=1, dtype="float32",
                           crs=terrain.crs, transform=from_origin(xmin, ymax, terrain.resolution, terrain.resolution),
                           nodata=np.nan, compress="deflate") as dst:
            dst.write(arr, 1)
            if description:
                dst.set_band_description(1, description)
    return path
