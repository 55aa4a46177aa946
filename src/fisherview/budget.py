"""Memory estimates before large allocations, and the nearest setting that fits.

Pure arithmetic on grid sizes (no I/O): the callers (scenario, DEM reading) know the
extent of the grids they are about to build and ask here whether it fits; if not, they
get an :class:`~fisherview.errors.InputError` that says how much the setting needs and
which coarser round resolution would fit.

The model counts bytes per cell of the three kinds of grid a run builds, read off the
code (float64 = 8 bytes) and checked against measured peaks (``benchmarks/big_dem.py``):

* **terrain grid** (every cell of the map; :class:`~fisherview.terrain.Terrain`):
  elevation, normals (3), area, ROI mask, plus the temporaries of the central
  differences while it is built; and the raw window read from the file.
* **information map** (``information.py``), per cell of the map: a planar copy of the
  normals (3), the max-mip line-of-sight pyramid (4/3) and its temporaries; per cell of
  the ROI's bounding window: 6 information entries, counts, cached bounds, areas, two
  uint16 horizon tables of 8 sectors, the min/max elevation blocks; the planner's
  per-thread working copies (information and bounds) and the safety checker's grids.
* **evaluation truth** (``evaluation/fast.py``): a terrain grid at the evaluation
  resolution, plus 2 landmarks per ROI cell (position, normal, cell index).

Limit: ``SAFETY_FRACTION`` of the machine's physical memory (``os.sysconf`` page counts),
or ``FISHERVIEW_MEMORY_GIB`` when set (for shared machines and for tests).
"""

from __future__ import annotations

import math
import os

from .errors import InputError

__all__ = ["TERRAIN_BYTES_PER_CELL", "MAP_BYTES_PER_CELL", "MAP_BYTES_PER_WINDOW_CELL", "TRUTH_BYTES_PER_ROI_CELL",
           "SAFETY_FRACTION", "RUNTIME_BYTES", "RESOLUTION_LADDER", "machine_memory_bytes", "memory_limit_bytes", "planning_bytes",
           "truth_bytes", "format_bytes", "check_fits", "GridExtent"]

#: peak bytes per terrain cell while a Terrain is built from a read window: the source
#: window (float32 read + float64 copy + mask, ~21), elevation (8), normals (24), area
#: (8), mask (1) and the central-difference temporaries (~7 float64 alive at once)
TERRAIN_BYTES_PER_CELL = 120
#: information map + safety checker per cell of the whole map: planar normals (24),
#: max-mip pyramid (~11) and its build temporaries (quad stack 32 + filters 16), the
#: safety checker's dilated maximum (8), fence masks and distance transform (~20)
MAP_BYTES_PER_CELL = 110
#: per cell of the ROI's bounding window: information (48), counts (8), bounds (8),
#: areas (8), ROI (1), horizons (2 x 8 x 2 = 32), elevation blocks (16); the planner's
#: working copies for 2 threads (2 x 56) and the replayed map of the survey job (~120)
MAP_BYTES_PER_WINDOW_CELL = 360
#: the fast evaluator: 2 landmarks per ROI cell of the truth grid (~100 bytes each)
TRUTH_BYTES_PER_ROI_CELL = 200

#: the process itself: Python, NumPy, rasterio/GDAL, the loaded Numba kernels (measured
#: ~0.2 GiB after import, ~0.35 GiB once the planner's and the evaluator's kernels are in)
RUNTIME_BYTES = 400 << 20

#: the share of the machine's memory a run may plan to use (the rest: the OS, Python,
#: Numba, other processes, and the error of this model)
SAFETY_FRACTION = 0.6

#: round resolutions offered as the nearest feasible setting (metres)
RESOLUTION_LADDER = (0.01, 0.02, 0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0,
                     200.0, 250.0, 500.0, 1000.0)

GIB = 1 << 30


def machine_memory_bytes() -> int:
    """Physical memory of this machine (``os.sysconf`` page count x page size)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 8 * GIB


def memory_limit_bytes() -> int:
    """What a run may allocate: ``FISHERVIEW_MEMORY_GIB`` if set, else
    :data:`SAFETY_FRACTION` of :func:`machine_memory_bytes`."""
    env = os.environ.get("FISHERVIEW_MEMORY_GIB")
    if env:
        try:
            v = float(env)
            if v > 0 and math.isfinite(v):
                return int(v * GIB)
        except ValueError:
            pass
        raise InputError(f"FISHERVIEW_MEMORY_GIB must be a positive number of GiB, got {env!r}")
    return int(SAFETY_FRACTION * machine_memory_bytes())


class GridExtent:
    """The extent (metres) of a map and of its ROI window, and the ROI's share of the
    window: enough to count cells at any resolution.

    ``map_m = (width, height)``, ``window_m = (width, height)``, ``roi_fraction`` in (0, 1].
    """

    def __init__(self, map_m, window_m, roi_fraction: float = 1.0):
        self.map_m = (float(map_m[0]), float(map_m[1]))
        self.window_m = (min(float(window_m[0]), self.map_m[0]), min(float(window_m[1]), self.map_m[1]))
        self.roi_fraction = min(1.0, max(0.0, float(roi_fraction)))

    def cells(self, resolution: float) -> tuple[int, int]:
        """(map cells, ROI window cells) at ``resolution`` metres."""
        r = float(resolution)
        n = math.ceil(self.map_m[0] / r) * math.ceil(self.map_m[1] / r)
        w = math.ceil(self.window_m[0] / r) * math.ceil(self.window_m[1] / r)
        return n, min(w, n)


def planning_bytes(extent: GridExtent, resolution: float) -> int:
    """Estimated peak bytes of the process with the planning terrain, information map(s),
    planner and safety checker at ``resolution`` (:data:`RUNTIME_BYTES` included)."""
    n, w = extent.cells(resolution)
    return RUNTIME_BYTES + n * (TERRAIN_BYTES_PER_CELL + MAP_BYTES_PER_CELL) + w * MAP_BYTES_PER_WINDOW_CELL


def truth_bytes(extent: GridExtent, resolution: float) -> int:
    """Estimated peak bytes of the evaluation truth and the fast evaluator's landmarks."""
    n, w = extent.cells(resolution)
    return n * TERRAIN_BYTES_PER_CELL + int(w * extent.roi_fraction) * TRUTH_BYTES_PER_ROI_CELL


def format_bytes(b: float) -> str:
    """``~107 GiB``, ``~1.4 TiB``, ``~0.31 GiB``."""
    g = b / GIB
    if g >= 1024:
        return f"~{g / 1024:.2g} TiB" if g < 10 * 1024 else f"~{g / 1024:,.0f} TiB"
    if g >= 10:
        return f"~{g:,.0f} GiB"
    return f"~{g:.2g} GiB"


def check_fits(estimate, resolution: float, what: str = "resolution", limit: int | None = None,
               base_bytes: int = 0) -> int:
    """Raise :class:`InputError` when ``estimate(resolution) + base_bytes`` exceeds the
    limit, naming the nearest coarser resolution of :data:`RESOLUTION_LADDER` that fits.

    ``estimate`` maps a resolution (m) to bytes; ``base_bytes`` is what is already
    planned (e.g. the planning grid when the truth is checked). Returns the estimate.
    """
    limit = memory_limit_bytes() if limit is None else int(limit)
    need = int(estimate(resolution)) + int(base_bytes)
    if need <= limit:
        return need
    head = (f"{what} {resolution:g} m needs {format_bytes(need)} for this ROI window, more than the "
            f"{format_bytes(limit)} this machine allows")
    for r in RESOLUTION_LADDER:
        if r <= resolution:
            continue
        other = int(estimate(r)) + int(base_bytes)
        if other <= limit:
            raise InputError(f"{head}; {r:g} m needs {format_bytes(other)}")
    raise InputError(f"{head}; even {RESOLUTION_LADDER[-1]:g} m does not fit: use a smaller region of interest")
