"""2.5D terrain grids (paper Sec. VII): elevation, normals, surface area, region of interest.

Conventions
-----------
* World frame: the working projected CRS, metres. ``x`` = easting, ``y`` = northing,
  ``z`` = elevation (up). Treated as a local east-north-up (ENU) frame.
* The grid is stored **south-up**: ``elevation[j, i]`` is the cell whose centre is
  ``(x0 + (i + 0.5) * resolution, y0 + (j + 0.5) * resolution)``; row ``j`` grows to
  the north. (GeoTIFFs are north-up and are flipped on reading.)
* Elevations are sampled at cell centres; between centres the surface is bilinear.
* Cells with no elevation are NaN and are never part of the region of interest (ROI).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

__all__ = ["Terrain", "SourceWindow", "normals_from_elevation", "contour_angle", "synthetic_shape", "SYNTHETIC_KINDS",
           "DEFAULT_SYNTHETIC_ORIGIN"]

#: Built-in procedural terrains and the size (x, y) of their ROI in metres.
SYNTHETIC_KINDS = {"valley": (382.0, 412.0), "slope": (400.0, 600.0)}

#: Where the built-in terrains sit by default: UTM zone 32N (EPSG:32632), near Davos,
#: Switzerland (lower-left corner of the map, metres).
DEFAULT_SYNTHETIC_ORIGIN = ("EPSG:32632", 562000.0, 5183000.0)


def normals_from_elevation(elevation: np.ndarray, resolution: float) -> np.ndarray:
    """Unit surface normals from central differences, pointing up.

    ``n ∝ (-dh/dx, -dh/dy, 1)``. At the map border, and next to NaN cells, a one-sided
    difference is used; a cell with no valid neighbour along an axis gets slope 0 there.

    Parameters
    ----------
    elevation : array, shape (ny, nx), metres, south-up (row j grows to the north)
    resolution : cell size, metres

    Returns
    -------
    normals : array, shape (ny, nx, 3); NaN where the elevation is NaN
    """
    h = np.asarray(elevation, dtype=np.float64)
    gx = _nan_gradient(h, axis=1, spacing=resolution)
    gy = _nan_gradient(h, axis=0, spacing=resolution)
    n = np.stack([-gx, -gy, np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n[np.isnan(h)] = np.nan
    return n


def contour_angle(terrain: "Terrain") -> float | None:
    """Direction (degrees in [0, 180)) of the ROI's contours: perpendicular to the
    principal axis of the area-weighted mean of g gᵀ over the ROI cells (g the terrain
    gradient, weights the cells' surface areas). On a single slope this is perpendicular
    to the mean gradient; unlike the mean gradient it does not cancel on a valley's two
    opposite faces (it gives lanes along the valley). None on flat terrain."""
    n = normals_from_elevation(terrain.elevation, terrain.resolution)[terrain.roi_mask]
    n = n[np.all(np.isfinite(n), axis=1)]
    if len(n) == 0:
        return None
    w = 1.0 / n[:, 2]                         # surface area per unit of map area
    g = -n[:, :2] * w[:, None]                # (dh/dx, dh/dy)
    T = (g * w[:, None]).T @ g / w.sum()
    vals, vecs = np.linalg.eigh(T)
    if vals[1] < 1e-8:
        return None
    v = vecs[:, 1]
    return (math.degrees(math.atan2(v[1], v[0])) + 90.0) % 180.0


def _nan_gradient(h: np.ndarray, axis: int, spacing: float) -> np.ndarray:
    """d h / d axis: central where both neighbours exist, else one-sided, else 0."""
    h = np.moveaxis(h, axis, -1)
    prev = np.full_like(h, np.nan)
    nxt = np.full_like(h, np.nan)
    prev[..., 1:] = h[..., :-1]
    nxt[..., :-1] = h[..., 1:]
    central = (nxt - prev) / (2.0 * spacing)
    forward = (nxt - h) / spacing
    backward = (h - prev) / spacing
    g = np.where(np.isfinite(central), central,
                 np.where(np.isfinite(forward), forward,
                          np.where(np.isfinite(backward), backward, 0.0)))
    return np.moveaxis(g, -1, axis)


@dataclass(frozen=True)
class SourceWindow:
    """Which part of a raster file a terrain was read from.

    ``col_off, row_off, width, height``: the pixel window in the file (north-up, row 0 at
    the top; at full resolution even when an overview was read); ``file_width,
    file_height``: the file's size in pixels; ``bounds``: (xmin, ymin, xmax, ymax) of the
    window in the file's CRS ``crs``; ``overview``: decimation factor of the overview read
    (1 = full resolution).
    """

    col_off: int
    row_off: int
    width: int
    height: int
    file_width: int
    file_height: int
    bounds: tuple[float, float, float, float]
    crs: str | None = None
    overview: int = 1

    @property
    def whole_file(self) -> bool:
        return (self.col_off == 0 and self.row_off == 0 and self.width == self.file_width
                and self.height == self.file_height)

    def to_dict(self) -> dict:
        """Plain types, for config.yaml / summary.json."""
        return {"col_off": int(self.col_off), "row_off": int(self.row_off), "width": int(self.width),
                "height": int(self.height), "file_width": int(self.file_width), "file_height": int(self.file_height),
                "bounds": [float(b) for b in self.bounds], "crs": self.crs, "overview": int(self.overview)}

    def describe(self) -> str:
        """One line: pixels and bounds of the window."""
        b = self.bounds
        part = "the whole file" if self.whole_file else (
            f"{100.0 * self.width * self.height / (self.file_width * self.file_height):.2g} % of the file")
        ov = f", overview 1/{self.overview}" if self.overview > 1 else ""
        return (f"cols {self.col_off}..{self.col_off + self.width}, rows {self.row_off}..{self.row_off + self.height} "
                f"of {self.file_width} x {self.file_height} px ({part}{ov}); "
                f"x {b[0]:.1f} .. {b[2]:.1f}, y {b[1]:.1f} .. {b[3]:.1f} ({self.crs})")


@dataclass(frozen=True, eq=False)
class Terrain:
    """A regular 2.5D elevation grid with a region of interest.

    Parameters
    ----------
    elevation : array, shape (ny, nx), metres; NaN = no data. South-up (see module doc).
    resolution : cell size in metres (square cells), > 0
    x0, y0 : world coordinates (metres) of the grid's lower-left (south-west) corner
    roi_mask : bool array, shape (ny, nx), or None for "every valid cell"
    crs : the working CRS as a string (e.g. ``"EPSG:21781"``), or None for a local frame
    source_crs : the CRS of the file it came from (differs from ``crs`` when a DEM in
        degrees was reprojected), or None
    name : a label (the file's stem for DEMs)
    source_window : :class:`SourceWindow`, the part of the file that was read (None for
        terrains not read from a file)

    Derived (read-only attributes): ``normals`` (ny, nx, 3), ``area`` (ny, nx) surface
    area of each cell in m², ``centers_x`` (nx,), ``centers_y`` (ny,).
    """

    elevation: np.ndarray
    resolution: float
    x0: float = 0.0
    y0: float = 0.0
    roi_mask: np.ndarray | None = None
    crs: str | None = None
    source_crs: str | None = None
    name: str = "terrain"
    source_window: SourceWindow | None = None
    normals: np.ndarray = field(init=False, repr=False)
    area: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        h = np.array(self.elevation, dtype=np.float64, copy=True)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise InputError(f"elevation must be a 2D grid of at least 2 x 2 cells, got shape {h.shape}")
        res = float(self.resolution)
        if not np.isfinite(res) or res <= 0:
            raise InputError(f"resolution must be a positive number of metres, got {self.resolution}")
        valid = np.isfinite(h)
        h[~valid] = np.nan
        if not valid.any():
            raise InputError("the terrain has no valid elevation (all cells are NaN / nodata)")
        if self.roi_mask is None:
            roi = valid.copy()
        else:
            roi = np.asarray(self.roi_mask, dtype=bool)
            if roi.shape != h.shape:
                raise InputError(f"roi_mask shape {roi.shape} does not match the elevation grid {h.shape}")
            roi = roi & valid
        if not roi.any():
            raise InputError("the region of interest contains no valid terrain cell")
        h.setflags(write=False)
        roi = np.ascontiguousarray(roi)
        roi.setflags(write=False)
        normals = normals_from_elevation(h, res)
        normals.setflags(write=False)
        with np.errstate(invalid="ignore"):
            area = res * res / normals[..., 2]  # = res² sqrt(1 + hx² + hy²)
        area.setflags(write=False)
        object.__setattr__(self, "elevation", h)
        object.__setattr__(self, "resolution", res)
        object.__setattr__(self, "x0", float(self.x0))
        object.__setattr__(self, "y0", float(self.y0))
        object.__setattr__(self, "roi_mask", roi)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "area", area)

    # ----------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx)"""
        return self.elevation.shape

    @property
    def centers_x(self) -> np.ndarray:
        """Cell-centre eastings, shape (nx,), metres."""
        return self.x0 + (np.arange(self.shape[1]) + 0.5) * self.resolution

    @property
    def centers_y(self) -> np.ndarray:
        """Cell-centre northings, shape (ny,), metres."""
        return self.y0 + (np.arange(self.shape[0]) + 0.5) * self.resolution

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the grid, metres."""
        ny, nx = self.shape
        return (self.x0, self.y0, self.x0 + nx * self.resolution, self.y0 + ny * self.resolution)

    @property
    def roi_bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the ROI cells (their outer edges), metres."""
        jj, ii = np.nonzero(self.roi_mask)
        r = self.resolution
        return (self.x0 + ii.min() * r, self.y0 + jj.min() * r,
                self.x0 + (ii.max() + 1) * r, self.y0 + (jj.max() + 1) * r)

    @property
    def roi_area_m2(self) -> float:
        """Planimetric ROI area (cells x cell size²), m²."""
        return float(self.roi_mask.sum()) * self.resolution ** 2

    @property
    def elevation_range(self) -> tuple[float, float]:
        return float(np.nanmin(self.elevation)), float(np.nanmax(self.elevation))

    def cell_index(self, x, y):
        """(j, i) integer indices of the cells containing world points (x, y); -1 outside."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        i = np.floor((x - self.x0) / self.resolution).astype(np.int64)
        j = np.floor((y - self.y0) / self.resolution).astype(np.int64)
        ny, nx = self.shape
        outside = (i < 0) | (i >= nx) | (j < 0) | (j >= ny)
        return np.where(outside, -1, j), np.where(outside, -1, i)

    def height_at(self, x, y) -> np.ndarray:
        """Bilinear elevation between cell centres at world points (x, y); NaN outside/no data.

        Points in the outer half cell of the map are clamped to the border centres.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        ny, nx = self.shape
        fx = np.clip((x - self.x0) / self.resolution - 0.5, 0.0, nx - 1.0)
        fy = np.clip((y - self.y0) / self.resolution - 0.5, 0.0, ny - 1.0)
        i = np.minimum(np.floor(fx).astype(np.int64), nx - 2)
        j = np.minimum(np.floor(fy).astype(np.int64), ny - 2)
        tx = fx - i
        ty = fy - j
        h = self.elevation
        z = ((1 - tx) * (1 - ty) * h[j, i] + tx * (1 - ty) * h[j, i + 1]
             + (1 - tx) * ty * h[j + 1, i] + tx * ty * h[j + 1, i + 1])
        inside = ((x >= self.x0) & (x <= self.x0 + nx * self.resolution)
                  & (y >= self.y0) & (y <= self.y0 + ny * self.resolution))
        return np.where(inside, z, np.nan)

    def with_roi(self, roi_mask: np.ndarray) -> "Terrain":
        """The same grid with another region of interest."""
        return Terrain(self.elevation, self.resolution, self.x0, self.y0, roi_mask,
                       self.crs, self.source_crs, self.name, self.source_window)

    # ------------------------------------------------------------ constructors
    @classmethod
    def flat(cls, bounds, resolution: float, elevation: float = 0.0, crs: str | None = None) -> "Terrain":
        """Level terrain over ``bounds = (xmin, ymin, xmax, ymax)`` (metres).

        Cell centres at ``xmin + (i + 0.5) * resolution``; the whole grid is the ROI.
        """
        xmin, ymin, xmax, ymax = (float(b) for b in bounds)
        res = _check_resolution(resolution)
        nx = int(round((xmax - xmin) / res))
        ny = int(round((ymax - ymin) / res))
        if nx < 2 or ny < 2:
            raise InputError(f"bounds {bounds} hold fewer than 2 x 2 cells of {res} m")
        _check_grid_memory(xmax - xmin, ymax - ymin, res)
        return cls(np.full((ny, nx), float(elevation)), res, xmin, ymin, None, crs, crs, "flat")

    @classmethod
    def synthetic(cls, kind: str = "valley", resolution: float = 5.0, seed: int = 0,
                  margin: float = 400.0, origin: tuple[str, float, float] | None = None) -> "Terrain":
        """Built-in deterministic procedural terrain.

        ``kind`` is ``"valley"`` (ROI 382 x 412 m, a U-shaped alpine valley like the
        paper's) or ``"slope"`` (ROI 400 x 600 m on an undulating 25-30° slope). The map
        extends ``margin`` metres beyond the ROI on every side so a fixed-wing aircraft can
        turn outside it. The surface is an analytic function of position, so every
        resolution samples the same terrain; ``seed`` changes the small-scale relief.
        ``origin = (crs, x, y)`` places the map's south-west corner; default
        :data:`DEFAULT_SYNTHETIC_ORIGIN`.
        """
        if kind not in SYNTHETIC_KINDS:
            raise InputError(f"unknown synthetic terrain {kind!r}; choose from {sorted(SYNTHETIC_KINDS)}")
        res = _check_resolution(resolution)
        crs, ox, oy = origin or DEFAULT_SYNTHETIC_ORIGIN
        rx, ry = SYNTHETIC_KINDS[kind]
        width, height = rx + 2 * margin, ry + 2 * margin
        _check_grid_memory(width, height, res)
        nx, ny = int(np.ceil(width / res)), int(np.ceil(height / res))
        # local coordinates relative to the ROI centre
        lx = (np.arange(nx) + 0.5) * res - width / 2
        ly = (np.arange(ny) + 0.5) * res - height / 2
        X, Y = np.meshgrid(lx, ly)
        Z = synthetic_height(kind, X, Y, seed)
        roi = (np.abs(X) <= rx / 2) & (np.abs(Y) <= ry / 2)
        # keep the ROI exactly rx x ry wide at resolutions that divide it
        return cls(Z, res, ox, oy, roi, crs, crs, f"{kind}-seed{seed}")



def synthetic_shape(kind: str, resolution: float, margin: float = 400.0) -> tuple[tuple[int, int], tuple[int, int]]:
    """Grid shape (ny, nx) of :meth:`Terrain.synthetic` and the approximate shape of its
    ROI window, without building it (for memory estimates)."""
    if kind not in SYNTHETIC_KINDS:
        raise InputError(f"unknown synthetic terrain {kind!r}; choose from {sorted(SYNTHETIC_KINDS)}")
    res = _check_resolution(resolution)
    rx, ry = SYNTHETIC_KINDS[kind]
    grid = (int(np.ceil((ry + 2 * margin) / res)), int(np.ceil((rx + 2 * margin) / res)))
    window = (max(1, int(np.ceil(ry / res))), max(1, int(np.ceil(rx / res))))
    return grid, window


def _check_grid_memory(width_m: float, height_m: float, res: float) -> None:
    """Refuse a terrain grid that would not fit in memory (before allocating it)."""
    from . import budget
    ext = budget.GridExtent((width_m, height_m), (width_m, height_m))
    budget.check_fits(lambda r: budget.TERRAIN_BYTES_PER_CELL * ext.cells(r)[0], res)


def _check_resolution(resolution) -> float:
    try:
        res = float(resolution)
    except (TypeError, ValueError):
        raise InputError(f"resolution must be a number of metres, got {resolution!r}") from None
    if not np.isfinite(res) or res <= 0:
        raise InputError(f"resolution must be a positive number of metres, got {resolution}")
    if res > 1000:
        raise InputError(f"resolution {res} m is too coarse for terrain planning (at most 1000 m)")
    return res


def synthetic_height(kind: str, x: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    """Elevation (m) of a built-in terrain at local coordinates relative to the ROI centre."""
    rng = np.random.default_rng([int(seed), 0x5EED, 1 if kind == "valley" else 2])
    # small-scale relief: a fixed number of sinusoids with seeded directions and phases
    n = 24
    wavelengths = np.geomspace(35.0, 260.0, n)
    theta = rng.uniform(0, np.pi, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    amp = 2.2 * (wavelengths / 35.0) ** 0.8
    k = 2 * np.pi / wavelengths
    relief = np.zeros_like(x)
    for a, kk, th, ph in zip(amp, k, theta, phase):
        relief += a * np.sin(kk * (np.cos(th) * x + np.sin(th) * y) + ph)
    relief *= 0.12
    if kind == "valley":
        # U-shaped valley running roughly south-north, floor rising to the north,
        # flanks ~30° at the ROI edge, a side ridge in the east
        u = x + 0.15 * y
        base = 1600.0 + 0.08 * y
        flanks = 100.0 * (1.0 - np.exp(-(u / 220.0) ** 2)) + 0.0003 * np.abs(u) ** 2
        ridge = 45.0 * np.exp(-(((x - 120.0) / 60.0) ** 2 + ((y - 80.0) / 110.0) ** 2))
        return base + flanks + ridge + relief
    # slope: a mountain side rising to the north at ~27°, with gullies and a shoulder
    base = 1900.0 + 0.5 * y + 0.00025 * y ** 2
    gullies = 6.0 * np.cos(2 * np.pi * x / 130.0) * (1 + 0.4 * np.sin(y / 90.0))
    shoulder = 40.0 * np.exp(-(((x + 90.0) / 80.0) ** 2 + ((y - 120.0) / 120.0) ** 2))
    return base + gullies + shoulder + relief
