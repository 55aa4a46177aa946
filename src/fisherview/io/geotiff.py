"""DEM GeoTIFFs in, GeoTIFF maps out (rasterio).

Reading: any projected CRS in metres is used as it is; a geographic CRS (degrees) or a
projected CRS in other units is reprojected to the local UTM zone. Nodata becomes NaN.
The grid is flipped to the south-up layout of :class:`~fisherview.terrain.Terrain`.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..terrain import Terrain, _check_resolution

__all__ = ["read_dem", "write_grid_geotiff", "utm_crs_for"]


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


def read_dem(path, resolution: float | None = None, roi=None) -> Terrain:
    """Read a DEM GeoTIFF into a :class:`Terrain`.

    Parameters
    ----------
    path : GeoTIFF (or any GDAL raster) with a CRS; band 1 = elevation, metres
    resolution : planning cell size (m); None keeps the native size (square cells)
    roi : shapely polygon in the working CRS, or a GeoJSON / KML file path; None = all
        valid cells
    """
    from rasterio.crs import CRS
    from rasterio.errors import RasterioError
    from rasterio.warp import Resampling, reproject, transform_bounds

    if resolution is not None:
        resolution = _check_resolution(resolution)
    with _open(path) as src:
        if src.count < 1:
            raise InputError(f"DEM {path} has no raster band")
        if src.crs is None:
            raise InputError(f"DEM {path} has no coordinate reference system")
        t = src.transform
        if t.b != 0 or t.d != 0:
            raise InputError(f"DEM {path} has a rotated geotransform, which is not supported")
        source_crs = src.crs
        source_crs_name = source_crs.to_string()
        try:
            units = (source_crs.linear_units or "").lower()
        except Exception:  # pragma: no cover - exotic CRS
            units = ""
        metric = source_crs.is_projected and units in ("metre", "meter", "m", "metres", "meters")
        try:
            if metric:
                dst_crs = source_crs
                dst_crs_name = source_crs_name
            else:
                l, b, r, tp = transform_bounds(source_crs, "EPSG:4326", *src.bounds)
                if not all(np.isfinite([l, b, r, tp])) or abs(b) > 84 or abs(tp) > 84:
                    raise InputError(f"DEM {path} bounds cannot be placed in a UTM zone")
                dst_crs_name = utm_crs_for((l + r) / 2, (b + tp) / 2)
                dst_crs = CRS.from_string(dst_crs_name)
            native = abs(t.a), abs(t.e)
            if metric:
                res = resolution or min(native)
            else:
                from rasterio.warp import calculate_default_transform
                dt, _, _ = calculate_default_transform(source_crs, dst_crs, src.width, src.height, *src.bounds)
                res = resolution or min(abs(dt.a), abs(dt.e))
            # destination grid: square cells of `res`, covering the source bounds
            l, b, r, tp = transform_bounds(source_crs, dst_crs, *src.bounds) if not metric else src.bounds
            nx = int(math.floor((r - l) / res + 1e-9))
            ny = int(math.floor((tp - b) / res + 1e-9))
            if nx < 2 or ny < 2:
                raise InputError(f"resolution {res} m leaves fewer than 2 x 2 cells of the DEM {path}")
            if nx * ny > 200_000_000:
                raise InputError(f"resolution {res} m makes a grid of {nx} x {ny} cells, too large")
            from rasterio.transform import from_origin
            dst_t = from_origin(l, tp, res, res)
            band = src.read(1, masked=True).astype(np.float64)
            data = band.filled(np.nan)
            if src.nodata is not None and np.isfinite(src.nodata):
                data[data == src.nodata] = np.nan
            data[~np.isfinite(data)] = np.nan
            data[np.abs(data) > 1e5] = np.nan  # e.g. -3.4e38 "nodata" not declared
            same_grid = metric and math.isclose(native[0], res) and math.isclose(native[1], res)
            if same_grid:
                # native grid: crop to whole cells from the top-left corner
                out = data[:ny, :nx]
            else:
                out = np.full((ny, nx), np.nan)
                coarser = res > 1.5 * min(native) if metric else False
                reproject(data, out, src_transform=t, src_crs=source_crs, src_nodata=np.nan,
                          dst_transform=dst_t, dst_crs=dst_crs, dst_nodata=np.nan,
                          resampling=Resampling.average if coarser else Resampling.bilinear)
        except RasterioError as exc:
            raise InputError(f"cannot read DEM {path}: {exc}") from None
    if not np.isfinite(out).any():
        raise InputError(f"DEM {path} holds no valid elevation (all cells are nodata)")
    elevation = np.ascontiguousarray(out[::-1])  # south-up
    x0, y0 = l, tp - ny * res
    terrain = Terrain(elevation, res, x0, y0, None, dst_crs_name, source_crs_name, Path(path).stem)
    if roi is not None:
        from .roi import rasterize_roi, roi_in_crs
        geom = roi_in_crs(roi, dst_crs_name)
        xmin, ymin, xmax, ymax = terrain.bounds
        from shapely.geometry import box
        if not geom.intersects(box(xmin, ymin, xmax, ymax)):
            raise InputError(f"the region of interest does not overlap the DEM {path} "
                             f"(ROI bounds {tuple(round(v, 1) for v in geom.bounds)}, "
                             f"DEM bounds {tuple(round(v, 1) for v in terrain.bounds)} in {dst_crs_name})")
        mask = rasterize_roi(geom, terrain.centers_x, terrain.centers_y)
        if not (mask & np.isfinite(elevation)).any():
            raise InputError("the region of interest covers no valid DEM cell (too small, or only nodata)")
        terrain = terrain.with_roi(mask)
    return terrain


def write_grid_geotiff(path, terrain: Terrain, values: np.ndarray, description: str = "") -> Path:
    """Write a (ny, nx) south-up grid as a float32 GeoTIFF in the terrain's CRS, atomically."""
    import rasterio
    from rasterio.transform import from_origin

    path = Path(path)
    ny, nx = terrain.shape
    xmin, ymin, xmax, ymax = terrain.bounds
    arr = np.asarray(values, dtype=np.float32)[::-1]
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".tif", dir=path.parent)
    os.close(fd)
    try:
        with rasterio.open(tmp, "w", driver="GTiff", width=nx, height=ny, count=1, dtype="float32",
                           crs=terrain.crs, transform=from_origin(xmin, ymax, terrain.resolution, terrain.resolution),
                           nodata=np.nan, compress="deflate") as dst:
            dst.write(arr, 1)
            if description:
                dst.set_band_description(1, description)
        from .runs import publish
        publish(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path
