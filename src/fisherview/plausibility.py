"""Survey-level plausibility checks (no I/O): refuse a survey that cannot make sense
before any long work, each with an :class:`~fisherview.errors.InputError` that says why.

* :func:`check_wind` — a wind at or above the airspeed: the aircraft cannot make headway.
* :func:`check_roi_larger_than_footprint` — an ROI that one image already covers.
* :func:`check_time_budget` — an ROI far too large for the time budget, judged by the
  lawnmower's estimated flight time (:func:`lawnmower_estimate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = ["check_wind", "roi_rectangle", "check_roi_larger_than_footprint", "LawnmowerEstimate",
           "lawnmower_estimate", "check_time_budget", "BUDGET_FACTOR"]

#: A survey is refused when the lawnmower would need more than this many times the time
#: budget: the active planner reaches 95 % completeness up to ~9x sooner than the
#: lawnmower in our surveys, so with less than 1/60 of the lawnmower's time even it would
#: see less than about a sixth of the ROI. (Short smoke flights over small ROIs pass.)
BUDGET_FACTOR = 60.0


def check_wind(wind_mps, airspeed_mps: float) -> None:
    """``wind_mps`` (east, north) m/s must be slower than the airspeed (m/s).

    >>> check_wind((-30.0, 0.0), 15.0)
    Traceback (most recent call last):
    ...
    fisherview.errors.InputError: wind 30 m/s is at or above the airspeed 15 m/s: the aircraft cannot make headway
    """
    speed = math.hypot(float(wind_mps[0]), float(wind_mps[1]))
    if speed >= airspeed_mps:
        raise InputError(f"wind {speed:g} m/s is at or above the airspeed {airspeed_mps:g} m/s: the aircraft "
                         f"cannot make headway")


def _roi_outline_points(terrain) -> np.ndarray:
    """Corners (k, 2) of the first and last ROI cell of every row: their convex hull is
    the ROI cells' convex hull."""
    m = np.asarray(terrain.roi_mask, bool)
    rows = np.flatnonzero(m.any(axis=1))
    if len(rows) == 0:
        raise InputError("the region of interest is empty")
    sub = m[rows]
    first = sub.argmax(axis=1)
    last = m.shape[1] - 1 - sub[:, ::-1].argmax(axis=1)
    r = terrain.resolution
    pts = []
    for cols in (first, last):
        for di in (0, 1):
            for dj in (0, 1):
                pts.append(np.column_stack([terrain.x0 + (cols + di) * r, terrain.y0 + (rows + dj) * r]))
    return np.concatenate(pts)


def roi_rectangle(terrain, angle_deg: float | None = None) -> tuple[float, float, float]:
    """(length, width, angle) of the ROI: metres along and across ``angle_deg`` (degrees
    counter-clockwise from east), by default along the long side of its minimum rotated
    rectangle (the lawnmower's default lane direction)."""
    pts = _roi_outline_points(terrain)
    if angle_deg is None:
        import shapely
        rect = shapely.MultiPoint(pts).minimum_rotated_rectangle
        c = np.array(rect.exterior.coords)[:3] if rect.geom_type == "Polygon" else pts[:3]
        e1, e2 = c[1] - c[0], c[2] - c[1]
        long_edge = e1 if np.linalg.norm(e1) >= np.linalg.norm(e2) else e2
        angle_deg = math.degrees(math.atan2(long_edge[1], long_edge[0])) % 180.0
    a = math.radians(angle_deg)
    u = pts @ np.array([math.cos(a), math.sin(a)])
    v = pts @ np.array([-math.sin(a), math.cos(a)])
    return float(np.ptp(u)), float(np.ptp(v)), float(angle_deg)


def check_roi_larger_than_footprint(terrain, camera, agl_m: float) -> None:
    """The ROI must not fit inside one nadir image footprint at ``agl_m`` metres above
    ground (a survey of it would be one image)."""
    length, width, _ = roi_rectangle(terrain)
    across, along = camera.footprint_m(agl_m)
    big, small = max(across, along), min(across, along)
    if length <= big and width <= small:
        raise InputError(f"the region of interest ({length:.0f} x {width:.0f} m) fits inside one image footprint "
                         f"({big:.0f} x {small:.0f} m at {agl_m:g} m above ground): there is nothing to survey; "
                         f"choose a larger ROI, a lower height or a narrower field of view")


@dataclass(frozen=True)
class LawnmowerEstimate:
    """The lawnmower's flight over the ROI, estimated from its lanes and turns."""

    n_lanes: int
    lane_length_m: float
    lane_spacing_m: float
    turn_length_m: float        # one turn between neighbouring lanes (Dubins, minimum radius)
    flight_time_s: float        # at the airspeed, no wind


def lawnmower_estimate(terrain, camera, airspeed_mps: float, turn_radius_m: float, agl_m: float,
                       side_overlap: float, grid_angle_deg: float | None = None) -> LawnmowerEstimate:
    """Lanes ``footprint width x (1 - side_overlap)`` apart across the ROI rectangle,
    each as long as the ROI along them, joined by turns of the minimum radius: a half
    circle plus the rest of the lane spacing when the spacing exceeds the turn diameter,
    else about a half circle plus the missing offset."""
    length, width, _ = roi_rectangle(terrain, grid_angle_deg)
    spacing = camera.footprint_m(agl_m)[0] * (1 - side_overlap)
    n = max(1, int(math.ceil(width / spacing)))
    turn = math.pi * turn_radius_m + abs(spacing - 2 * turn_radius_m)
    total = n * length + (n - 1) * turn
    return LawnmowerEstimate(n, length, spacing, turn, total / airspeed_mps)


def check_time_budget(estimate: LawnmowerEstimate, duration_s: float, airspeed_mps: float) -> None:
    """Refuse a budget below 1/:data:`BUDGET_FACTOR` of the lawnmower's flight time."""
    if estimate.flight_time_s > BUDGET_FACTOR * duration_s:
        e = estimate
        raise InputError(f"the region of interest is too large for the time budget: a lawnmower over it needs about "
                         f"{e.flight_time_s:.0f} s ({e.n_lanes} lanes of {e.lane_length_m:.0f} m, "
                         f"{e.lane_spacing_m:.0f} m apart, and {e.n_lanes - 1} turns at {airspeed_mps:g} m/s), more "
                         f"than {BUDGET_FACTOR:g}x --duration {duration_s:g} s; raise --duration or choose a smaller "
                         f"ROI")
