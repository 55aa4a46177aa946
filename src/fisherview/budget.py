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
* **evaluation truth and judge** (``scenario.truth_terrain``, ``evaluation/fast.py``,
  ``surface.py``), the largest of its phases (:func:`truth_bytes`): building the truth
  grid; building the landmarks (2 per ROI cell); one evaluation (the reconstructed
  positions and counts per landmark, the surface raster, its error map and the previous
  one per truth cell, the Delaunay mesh per reconstructed landmark, the z-buffers per
  image); the error-map picture (a hillshade of the truth grid and matplotlib's copies).
  How many landmarks can be reconstructed is bounded by the images
  (:class:`JudgedImages`); without that bound, all of them.

Limit: ``SAFETY_FRACTION`` of the machine's physical memory (``os.sysconf`` page counts),
or ``FISHERVIEW_MEMORY_GIB`` when set (for shared machines and for tests).
"""

from __future__ import annotations

import math
import os

from .errors import InputError

__all__ = ["TERRAIN_BYTES_PER_CELL", "MAP_BYTES_PER_CELL", "MAP_BYTES_PER_WINDOW_CELL", "TRUTH_KEPT_BYTES_PER_CELL",
           "LANDMARK_BYTES", "LANDMARK_BUILD_BYTES", "EVAL_BYTES_PER_LANDMARK", "EVAL_BYTES_PER_CELL",
           "SURFACE_BYTES_PER_POINT", "DEPTH_BYTES_PER_PIXEL", "PICTURE_BYTES_PER_CELL", "JudgedImages", "SAFETY_FRACTION", "RUNTIME_BYTES", "RESOLUTION_LADDER", "machine_memory_bytes", "memory_limit_bytes",
           "planning_bytes", "truth_bytes", "format_bytes", "check_fits", "GridExtent", "TimeEstimate",
           "planning_cycle_s", "evaluations_s", "survey_time", "nbv_time", "active_footprint_agl", "format_duration",
           "long_run_note", "LONG_RUN_S", "SETUP_S", "SETUP_S_PER_MAP_CELL", "REPLAY_S_PER_IMAGE", "PICTURES_S",
           "PICTURE_S_PER_CELL", "EVAL_S_PER_LANDMARK_VIEW", "SURFACE_S_PER_POINT", "NBV_OBS_S_PER_CANDIDATE_CELL"]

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
#: what the judge keeps of the truth grid while it works: elevation (8), normals (24),
#: area (8), ROI mask (1); measured 42 (tracemalloc, 9.7 M cells)
TRUTH_KEPT_BYTES_PER_CELL = 42
#: the fast evaluator's landmarks (``FastEvaluator.__init__``), kept: position (24), normal
#: (24), cell (j, i: 16), tangent basis (2 x 24), surface density (8), detection footprint
#: (8); measured 128 for 8.0 M landmarks
LANDMARK_BYTES = 128
#: ... and while they are built: the repeated cell indices before the finite filter (16),
#: the seeded x, y, z (24), the unfiltered column stack (24) and the tangent basis's helper
#: axis and norms (~32) besides the kept arrays; measured peak 233 for 8.0 M landmarks
LANDMARK_BUILD_BYTES = 235
#: one evaluation (``FastEvaluator.evaluate``), per landmark: the reconstructed positions
#: (24), visible observations and track lengths (2 x 8) and the two-view pair (16) of
#: ``reconstruct_landmarks`` and the two-view masks (~3)
EVAL_BYTES_PER_LANDMARK = 60
#: ... per truth cell: the surface raster, its difference to the truth and the error map
#: (3 x 8, ``error_map``), and the previous evaluation's error map the survey still holds (8)
EVAL_BYTES_PER_CELL = 32
#: ... per reconstructed landmark, the surface (``surface.rasterize_points``): the finite
#: and de-duplicated copies (~150), qhull's Delaunay triangulation (simplices, neighbours,
#: equations ~110, plus its own facets and vertices), the triangles' corners and edge
#: lengths (~130); measured 733-759 on 1 M and 4 M points; plus the pose error's
#: interpolation temporaries before it (~70, session 16: estimated, not measured)
SURFACE_BYTES_PER_POINT = 830
#: ... per image pixel: the z-buffers kept for every view (float32 at 1/4 of the image's
#: resolution: ``depth_buffer_scale`` 0.25, so 4 / 16 bytes)
DEPTH_BYTES_PER_PIXEL = 0.25
#: the error-map picture (``viz.plot_error_map``) per truth cell: the hillshade's
#: gradients and temporaries (~64), the masked error map (9), matplotlib's scaled copies
#: of the two images (~16); measured 85 (9.7 M cells)
PICTURE_BYTES_PER_CELL = 90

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


class JudgedImages:
    """The images a run's judge evaluates, as far as its memory goes: ``n_images`` of
    ``image_px`` pixels (their z-buffers), and what bounds the landmarks it can
    reconstruct (the surface's Delaunay mesh, :data:`SURFACE_BYTES_PER_POINT`).

    A landmark no image detects is not reconstructed. An image taken from ``h`` metres
    above the ground (``heights_m``: the lowest, the clearance, to the highest) covers at
    most ``footprint_per_m[0] h x footprint_per_m[1] h`` m² (across, along; nadir), the
    images along a path of ``path_m`` metres at most a strip ``footprint_per_m[0] h``
    wide and one footprint, and the judge detects at most ``detected_per_m2(h)``
    landmarks per m² there (its features per m² at the pixel footprint of a distance
    ``h``: no landmark is nearer). The bound is the largest over the heights."""

    def __init__(self, n_images: int, image_px: int, footprint_per_m, heights_m, detected_per_m2,
                 path_m: float | None = None):
        self.n_images, self.image_px = max(0, int(n_images)), int(image_px)
        self.footprint_per_m = (float(footprint_per_m[0]), float(footprint_per_m[1]))
        lo, hi = float(min(heights_m)), float(max(heights_m))
        self.heights_m = (max(lo, 1e-3), max(hi, lo, 1e-3))
        self.detected_per_m2 = detected_per_m2
        self.path_m = None if path_m is None else float(path_m)

    def surface_points(self, landmarks_per_m2: float) -> float:
        """The most landmarks these images let the judge reconstruct, at
        ``landmarks_per_m2`` landmarks per m² of ground."""
        lo, hi = self.heights_m
        best = 0.0
        for k in range(65):                     # the product is smooth in h: log-spaced samples
            h = lo * (hi / lo) ** (k / 64)
            w, l = self.footprint_per_m[0] * h, self.footprint_per_m[1] * h
            area = self.n_images * w * l
            if self.path_m is not None:
                area = min(area, self.path_m * w + w * l)
            best = max(best, area * min(float(landmarks_per_m2), float(self.detected_per_m2(h))))
        return best


def truth_bytes(extent: GridExtent, resolution: float, images: JudgedImages | None = None,
                landmarks_per_cell: int = 2) -> int:
    """Estimated peak bytes of the evaluation truth and the fast judge: the largest of
    building the truth grid, building its landmarks (``landmarks_per_cell`` per ROI
    cell), one evaluation (every landmark reconstructed unless ``images`` bounds them,
    :meth:`JudgedImages.surface_points`) and the error-map picture."""
    n, w = extent.cells(resolution)
    marks = int(landmarks_per_cell) * int(w * extent.roi_fraction)
    points, depth = float(marks), 0
    if images is not None:
        points = min(points, images.surface_points(landmarks_per_cell / float(resolution) ** 2))
        depth = int(images.n_images * images.image_px * DEPTH_BYTES_PER_PIXEL)
    kept = n * TRUTH_KEPT_BYTES_PER_CELL + marks * LANDMARK_BYTES + depth
    return max(n * TERRAIN_BYTES_PER_CELL,
               n * TRUTH_KEPT_BYTES_PER_CELL + marks * LANDMARK_BUILD_BYTES,
               kept + marks * EVAL_BYTES_PER_LANDMARK + n * EVAL_BYTES_PER_CELL + int(points * SURFACE_BYTES_PER_POINT),
               kept + n * (8 + PICTURE_BYTES_PER_CELL))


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


# --------------------------------------------------------------------------- wall time

#: the planning cycle's cost per cell-view update of the planning tree (seconds) and per
#: distinct tree segment (the tree's build and safety checks), fitted to the measured
#: cycle on the valley with the paper tree (7 maneuvers, depth 3, 5 views per segment,
#: 100 m above ground): 42 ms at 5 m and 922 ms at 1 m (``make bench``, 2 cores)
CYCLE_S_PER_UPDATE = 62e-9
CYCLE_S_PER_SEGMENT = 13e-6
#: the fast evaluator's cost per (view, landmark under its footprint) and per landmark of
#: the ROI and evaluation: 1.1 s for 100 views at 1 m (2 landmarks per cell, 200 x 150 m
#: footprints) on the 16 ha valley; 0.7 s for 10 views and 1.5 s for 60 over 4 km²
EVAL_S_PER_LANDMARK = 0.1e-6
EVAL_S_PER_VIEW_LANDMARK = (1.1 - EVAL_S_PER_LANDMARK * 2 * 157_000 - 100 * 1.9e-9 * 2 * 157_000) / (100 * 2 * 30_000)
#: building the evaluation truth or the fast evaluator, per cell of the truth grid: 3.6 s
#: each for the 3120 x 3120 cells of the 4 km² benchmark window at 1 m
TRUTH_S_PER_CELL = 0.37e-6
#: the judge's projection test of every landmark in every view of an evaluation (the view
#: loop of ``reconstruct_landmarks``, before the footprint): 3.5-3.7 ns of CPU per
#: (landmark, view) on the valley with views that see nothing, on 2 threads
EVAL_S_PER_LANDMARK_VIEW = 1.9e-9
#: an evaluation's surface (``surface.rasterize_points``: de-duplication, Delaunay, raster;
#: single-threaded), per landmark the images can have detected (:class:`JudgedImages`;
#: the valley reconstructs about a sixth of them): 8.3 s of CPU for the 20 evaluations of
#: the 400 s valley survey (0.31 M landmarks)
SURFACE_S_PER_POINT = 1.32e-6
#: the survey's set-up besides the truth (:data:`TRUTH_S_PER_CELL`) and the planning: the
#: interpreter and imports (1.2 s), loading the cached kernels, the command line, the
#: memory check, the terrain and the safety checker; and per planning map cell, the two
#: information maps (the planner's and the replay's: 0.19 s of CPU for the valley's 57,600
#: cells at 5 m). The process CPU time of the 400 s valley survey, median of 3 (these
#: parts are single-threaded, so their CPU time is their wall time on an idle machine)
SETUP_S = 2.3
SETUP_S_PER_MAP_CELL = 3.3e-6
#: replaying the flown images on a fresh map and its statistics at every evaluated mark,
#: per image: 0.19 s of CPU for the valley survey's 200 images
REPLAY_S_PER_IMAGE = 1e-3
#: the pictures (``viz``: the bound map with the path, the progress curves, the error map;
#: matplotlib's import included): 1.97 s of CPU on the valley, plus, per cell drawn, the
#: hillshade and image of the truth's error map and of the planning map: 0.40 us (the
#: valley's error map at 2, 1 and 0.5 m: 0.47 s + 0.40 us per cell)
PICTURES_S = 1.97
PICTURE_S_PER_CELL = 0.40e-6
#: one greedy next-best-view step, per (candidate, cell under its footprint): 2.3 ms at
#: 5 m and 70 ms at 1 m for 100 candidates on the valley
NBV_S_PER_CANDIDATE_CELL = 23e-9
#: a next-best-view run's cached visibility of its candidates (``InformationMap.observations``),
#: per (candidate, cell under its footprint): 0.11 s of CPU for 100 candidates on the
#: valley at 5 m (the footprint at their mean height, 100 m: 1,200 cells)
NBV_OBS_S_PER_CANDIDATE_CELL = 0.9e-6
#: runs estimated above this many seconds get a ``note:`` line with shorter settings
LONG_RUN_S = 600.0


class TimeEstimate:
    """Estimated wall time (seconds) of a run, by component: ``setup_s`` (before the first
    planning cycle, besides the truth), ``planning_s``, ``evaluation_s`` (the truth, the
    judge's set-up and evaluations), ``replay_s`` and ``pictures_s``."""

    def __init__(self, planning_s: float = 0.0, evaluation_s: float = 0.0, n_cycles: int = 0,
                 n_evaluations: int = 0, cycle_s: float = 0.0, setup_s: float = 0.0, replay_s: float = 0.0,
                 pictures_s: float = 0.0):
        self.planning_s, self.evaluation_s = float(planning_s), float(evaluation_s)
        self.n_cycles, self.n_evaluations, self.cycle_s = int(n_cycles), int(n_evaluations), float(cycle_s)
        self.setup_s, self.replay_s, self.pictures_s = float(setup_s), float(replay_s), float(pictures_s)

    @property
    def total_s(self) -> float:
        return self.setup_s + self.planning_s + self.evaluation_s + self.replay_s + self.pictures_s

    def to_dict(self) -> dict:
        return {"estimated_wall_time_s": round(self.total_s, 1), "estimated_planning_s": round(self.planning_s, 1),
                "estimated_evaluation_s": round(self.evaluation_s, 1), "estimated_planning_cycles": self.n_cycles,
                "estimated_evaluations": self.n_evaluations, "estimated_setup_s": round(self.setup_s, 1),
                "estimated_replay_s": round(self.replay_s, 1), "estimated_pictures_s": round(self.pictures_s, 1)}


def _footprint_cells(footprint_m, roi_area_m2: float, resolution: float) -> float:
    """ROI cells under one footprint (at most the ROI)."""
    return min(float(footprint_m[0]) * float(footprint_m[1]), float(roi_area_m2)) / float(resolution) ** 2


def active_footprint_agl(start_agl_m: float, max_agl_m: float) -> float:
    """The height above ground at which the active planner's tree footprints are counted:
    the middle of the start height and the height limit (the tree's climbing branches
    reach up, and the planner climbs when that pays: the 4 km² benchmark survey went from
    100 m to 380 m above ground in 120 s, its cycles from 0.3 s to 2-3 s at 5 m; the 400 s
    valley survey at 5 m: 40 cycles estimated 16 s, measured ~19 s)."""
    return 0.5 * (float(start_agl_m) + max(float(start_agl_m), float(max_agl_m)))


def planning_cycle_s(roi_area_m2: float, footprint_m, resolution: float, maneuvers: int = 7, depth: int = 3,
                     segment_s: float = 10.0, view_interval_s: float = 2.0, airspeed_mps: float = 15.0) -> float:
    """One planning cycle: the tree's ``sum M^l`` distinct segments, each with its views,
    each view updating the ROI cells under its footprint; the footprints of a tree that
    reaches ``depth x segment x airspeed`` metres cover the ROI in proportion to its share
    of that reach's disc (the measured growth with ROI area up to ~1 km², flat beyond, and
    the growth with depth, 3.2x and 4.4x per level)."""
    segments = sum(int(maneuvers) ** (level + 1) for level in range(int(depth)))
    views = max(1, int(round(segment_s / view_interval_s)))
    reach = depth * segment_s * airspeed_mps
    coverage = min(1.0, roi_area_m2 / (math.pi * reach * reach))
    updates = segments * views * _footprint_cells(footprint_m, roi_area_m2, resolution) * coverage
    return CYCLE_S_PER_SEGMENT * segments + CYCLE_S_PER_UPDATE * updates


def evaluations_s(n_images: int, every: int, roi_area_m2: float, footprint_m, resolution: float,
                  landmarks_per_cell: int = 2, surface_points: float = 0.0) -> tuple[float, int]:
    """(seconds, count) of the fast evaluator run on every ``every``-th image prefix and
    on the whole flight, each evaluation costing in proportion to its views x landmarks
    under a footprint, its views x all landmarks (the projection test) and, with
    ``surface_points`` (the landmarks the images can have detected), its surface."""
    n_images, every = max(0, int(n_images)), max(1, int(every))
    marks = list(range(every, n_images + 1, every))
    if n_images and (not marks or marks[-1] != n_images):
        marks.append(n_images)
    landmarks = landmarks_per_cell * float(roi_area_m2) / float(resolution) ** 2
    per_view = (EVAL_S_PER_VIEW_LANDMARK * landmarks_per_cell * _footprint_cells(footprint_m, roi_area_m2, resolution)
                + EVAL_S_PER_LANDMARK_VIEW * landmarks)
    per_eval = EVAL_S_PER_LANDMARK * landmarks + SURFACE_S_PER_POINT * min(landmarks, float(surface_points))
    return per_view * sum(marks) + per_eval * len(marks), len(marks)


def survey_time(roi_area_m2: float, footprint_m, duration_s: float, resolution: float, eval_resolution: float | None,
                planner: str = "active", maneuvers: int = 9, depth: int = 3, segment_s: float = 10.0,
                view_interval_s: float = 2.0, airspeed_mps: float = 15.0, every: int = 10,
                landmarks_per_cell: int = 2, n_images: int | None = None,
                map_area_m2: float | None = None, eval_footprint_m=None, surface_points=None,
                refine_levels: int = 0) -> TimeEstimate:
    """Estimated wall time of a survey: the set-up (:data:`SETUP_S`, the information maps
    per cell of the ``map_area_m2`` window at ``resolution``, default the ROI),
    ``duration / segment`` planning cycles (:func:`planning_cycle_s`; none for the
    coverage planner), the progress evaluations (:func:`evaluations_s`, plus building the
    truth and the evaluator over the window; none when ``eval_resolution`` is None, i.e.
    ``--evaluator none``), the replay of the images and the pictures (the bound map, and
    the error map of the truth when judged). ``n_images`` defaults to one image per
    ``view_interval_s``; ``eval_footprint_m`` (the flown images' footprint; default
    ``footprint_m``, the planning tree's) counts the evaluations' landmarks;
    ``surface_points(landmarks_per_m2)`` (:meth:`JudgedImages.surface_points`) bounds the
    landmarks their surfaces hold (default: none counted). Each of ``refine_levels``
    completeness levels found to one image (``evaluation.refine``) adds the bisection's
    ceil(log2(every)) evaluations, each costing the progress evaluations' mean."""
    n_cycles = int(math.ceil(duration_s / segment_s)) if planner == "active" else 0
    cyc = planning_cycle_s(roi_area_m2, footprint_m, resolution, maneuvers, depth, segment_s, view_interval_s,
                           airspeed_mps) if n_cycles else 0.0
    n_img = int(duration_s / view_interval_s) if n_images is None else int(n_images)
    window = float(map_area_m2 or roi_area_m2)
    map_cells = window / float(resolution) ** 2
    ev_s, n_ev, drawn = 0.0, 0, map_cells
    if eval_resolution is not None:
        points = 0.0 if surface_points is None else surface_points(landmarks_per_cell / float(eval_resolution) ** 2)
        ev_s, n_ev = evaluations_s(n_img, every, roi_area_m2, footprint_m if eval_footprint_m is None else
                                   eval_footprint_m, eval_resolution, landmarks_per_cell, points)
        if refine_levels and n_ev and every > 1:
            extra = int(refine_levels) * int(math.ceil(math.log2(every)))
            ev_s, n_ev = ev_s * (n_ev + extra) / n_ev, n_ev + extra
        ev_s += 2 * TRUTH_S_PER_CELL * window / float(eval_resolution) ** 2
        drawn += window / float(eval_resolution) ** 2
    return TimeEstimate(n_cycles * cyc, ev_s, n_cycles, n_ev, cyc, SETUP_S + SETUP_S_PER_MAP_CELL * map_cells,
                        REPLAY_S_PER_IMAGE * n_img, PICTURES_S + PICTURE_S_PER_CELL * drawn)


def nbv_time(roi_area_m2: float, footprint_m, resolution: float, eval_resolution: float | None, candidates: int,
             select: int, every: int = 5, landmarks_per_cell: int = 2,
             map_area_m2: float | None = None, maps: int = 1) -> TimeEstimate:
    """Estimated wall time of a next-best-view run: the set-up (:data:`SETUP_S`, ``maps``
    information maps over the ``map_area_m2`` window, each half of
    :data:`SETUP_S_PER_MAP_CELL`, and the candidates' cached visibility,
    :data:`NBV_OBS_S_PER_CANDIDATE_CELL`), ``select`` greedy steps over ``candidates``
    (each in proportion to candidates x cells under a footprint), the evaluations of every
    ``every``-th selected prefix (building the truth and the evaluator over the window,
    and each evaluation's surface counted for every landmark of the ROI: candidates of
    every height see all of it) and the progress picture (:data:`PICTURES_S`)."""
    window = float(map_area_m2 or roi_area_m2)
    fp_cells = _footprint_cells(footprint_m, roi_area_m2, resolution)
    step = NBV_S_PER_CANDIDATE_CELL * candidates * fp_cells
    setup = (SETUP_S + 0.5 * SETUP_S_PER_MAP_CELL * max(1, int(maps)) * window / float(resolution) ** 2
             + NBV_OBS_S_PER_CANDIDATE_CELL * candidates * fp_cells)
    ev_s, n_ev = (0.0, 0)
    if eval_resolution is not None:
        landmarks = landmarks_per_cell * float(roi_area_m2) / float(eval_resolution) ** 2
        ev_s, n_ev = evaluations_s(select, every, roi_area_m2, footprint_m, eval_resolution, landmarks_per_cell,
                                   landmarks)
        ev_s += 2 * TRUTH_S_PER_CELL * window / float(eval_resolution) ** 2
    return TimeEstimate(select * step, ev_s, select, n_ev, step, setup, 0.0, PICTURES_S)


def format_duration(s: float) -> str:
    """``~0.8 s``, ``~40 s``, ``~12 min``, ``~3.5 h``."""
    if s < 10:
        return f"~{s:.2g} s"
    if s < 90:
        return f"~{s:.0f} s"
    if s < 5400:
        return f"~{s / 60:.0f} min"
    return f"~{s / 3600:.1f} h"


def long_run_note(what: str, estimate: TimeEstimate, alternatives, threshold_s: float | None = None) -> str | None:
    """One ``note:`` line when ``estimate`` exceeds ``threshold_s``, else None.

    ``alternatives`` is a list of (option text, :class:`TimeEstimate`) of shorter settings;
    those that are shorter are named with their estimates. ``threshold_s`` defaults to
    :data:`LONG_RUN_S`."""
    if estimate.total_s <= (LONG_RUN_S if threshold_s is None else threshold_s):
        return None
    e = estimate
    parts = []
    if e.n_cycles and e.planning_s:
        parts.append(f"{e.n_cycles} planning cycles of {format_duration(e.cycle_s).lstrip('~')} each"
                     if what == "survey" else f"{e.n_cycles} greedy steps")
    if e.n_evaluations:
        parts.append(f"{e.n_evaluations} evaluations, {format_duration(e.evaluation_s)} in all")
    faster = [f"{opt} ({format_duration(a.total_s)})" for opt, a in alternatives if a.total_s < e.total_s * 0.9]
    line = f"note: this {what} will take about {format_duration(e.total_s).lstrip('~')} ({'; '.join(parts)})"
    if faster:
        line += "; shorter: " + ", ".join(faster)
    return line
