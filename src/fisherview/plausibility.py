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

__all__ = ["check_wind", "roi_rectangle", "check_roi_larger_than_footprint", "LawnmowerEstimate", "uturn_length",
           "lawnmower_estimate", "check_time_budget", "BUDGET_FACTOR"]

_ORDERS = ("boustrophedon", "alternate", "shortest")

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

    n_lanes: int                # lanes flown (both grids of a crosshatch)
    lane_length_m: float        # the mean lane length
    lane_spacing_m: float
    turn_length_m: float        # the mean turn between consecutive lanes (Dubins, minimum radius)
    flight_time_s: float        # at the airspeed, no wind
    length_m: float = 0.0       # the whole path: lanes, turns (and the crosshatch's transit)
    n_images: int = 0           # images triggered over the whole path
    grid_angle_deg: float = 0.0  # the (first) grid's lane direction, degrees from east


def uturn_length(offset_m: float, radius_m: float) -> float:
    """The shortest Dubins turn from the end of a lane onto a parallel lane ``offset_m``
    across, flown back: two quarter circles and the straight between them when the
    offset is at least the turn's diameter, else a bulb turn (out by a, back by pi + 2a,
    out by a, with cos a = (offset / 2 + radius) / (2 radius)).

    >>> round(uturn_length(200.0, 60.0), 1), round(uturn_length(0.0, 60.0) / 60.0, 4)
    (268.5, 7.3304)
    """
    d, r = abs(float(offset_m)), float(radius_m)
    if d >= 2 * r:
        return math.pi * r + d - 2 * r
    return r * (math.pi + 4 * math.acos(min(1.0, (0.5 * d + r) / (2 * r))))


def _lanes(terrain, angle_deg: float, spacing: float):
    """The lanes as the lawnmower lays them at ``angle_deg``: lines ``spacing`` apart
    across the ROI, the first half a spacing inside it, each spanning the ROI cells it
    crosses (lanes crossing none are dropped). Returns their offsets across and their
    first and last positions along ``angle_deg`` (metres), arrays (n,)."""
    jj, ii = np.nonzero(np.asarray(terrain.roi_mask, bool))
    if len(jj) == 0:
        raise InputError("the region of interest is empty")
    r = terrain.resolution
    a = math.radians(angle_deg)
    c, s_ = math.cos(a), math.sin(a)
    x, y = terrain.x0 + (ii + 0.5) * r, terrain.y0 + (jj + 0.5) * r
    u, v = x * c + y * s_, -x * s_ + y * c
    half = 0.5 * r * (abs(c) + abs(s_))          # half a cell's extent along and across the lanes
    v0 = float(v.min()) - half
    n = max(1, int(math.ceil((float(v.max()) + half - v0) / spacing - 0.5)))
    first, last = np.full(n, np.inf), np.full(n, -np.inf)
    k_lo = np.ceil((v - half - v0) / spacing - 0.5).astype(int)
    for t in range(int(math.ceil(2 * half / spacing)) + 1):    # the lanes each cell touches
        k = k_lo + t
        ok = (k >= 0) & (k < n) & (np.abs(v0 + (k + 0.5) * spacing - v) <= half)
        np.minimum.at(first, k[ok], u[ok] - half)
        np.maximum.at(last, k[ok], u[ok] + half)
    keep = np.isfinite(first)
    return (v0 + (np.flatnonzero(keep) + 0.5) * spacing), first[keep], last[keep]


def _order(n: int, rule: str) -> list[int]:
    """The lanes in the order ``rule`` flies them (:mod:`fisherview.planners.lanes`)."""
    if rule == "alternate":
        return list(range(0, n, 2)) + list(range(n - 1, -1, -1))[n % 2::2]
    return list(range(n))


def _turns(offsets, first, last, order, radius: float) -> float:
    """The turns of lanes flown in ``order``, each the other way round from the last:
    a U-turn across the lanes' offset plus the difference of their ends along them."""
    total = 0.0
    for m in range(len(order) - 1):
        i, j = order[m], order[m + 1]
        along = last[j] - last[i] if m % 2 == 0 else first[i] - first[j]
        total += uturn_length(offsets[j] - offsets[i], radius) + abs(along)
    return total


def _entry_m(offsets, first, last, angle: float, rule: str, start_xy) -> float:
    """The straight distance from ``start_xy`` to the nearest lane end the lawnmower can
    enter by (either end of the first or the last lane; any lane's with ``shortest``)."""
    a = math.radians(angle)
    c, s_ = math.cos(a), math.sin(a)
    lanes = range(len(offsets)) if rule == "shortest" else sorted({0, len(offsets) - 1})
    ends = [(u * c - v * s_, u * s_ + v * c) for k in lanes for v in (offsets[k],) for u in (first[k], last[k])]
    return min(math.hypot(x - start_xy[0], y - start_xy[1]) for x, y in ends)


def _grid(terrain, angle: float, spacing: float, radius: float, rule: str):
    """(lane lengths, turns' length) of one grid flown by ``rule``. ``shortest`` is the
    least of the boustrophedon, the alternate order and, for evenly spaced lanes, every
    turn across the cheapest whole number of spacings (what the planner's ordering
    approaches: its turns go as many lanes across as make one U-turn shortest)."""
    offsets, first, last = _lanes(terrain, angle, spacing)
    lengths = last - first
    n = len(lengths)
    if rule != "shortest":
        return lengths, _turns(offsets, first, last, _order(n, rule), radius), (offsets, first, last)
    cands = [_turns(offsets, first, last, _order(n, o), radius) for o in ("boustrophedon", "alternate")]
    if n > 2:
        along = float(np.mean(np.abs(np.diff(last))) + np.mean(np.abs(np.diff(first)))) / 2
        best = min(uturn_length(k * spacing, radius) for k in range(1, n))
        cands.append((n - 1) * (best + along))
    return lengths, min(cands), (offsets, first, last)


def lawnmower_estimate(terrain, camera, airspeed_mps: float, turn_radius_m: float, agl_m: float,
                       side_overlap: float, grid_angle_deg: float | None = None, lane_order: str = "boustrophedon",
                       lane_direction: str = "long-side", crosshatch: bool = False, turn_images: bool = False,
                       forward_overlap: float = 0.8, start_xy=None) -> LawnmowerEstimate:
    """The lawnmower of these options (:class:`~fisherview.config.CoverageConfig`) in
    closed form: lanes ``footprint width x (1 - side_overlap)`` apart across the ROI at
    the lane direction (``grid_angle_deg``, else ``lane_direction``: ``long-side`` of the
    ROI's minimum rotated rectangle, ``contour``, or ``fastest``: the direction of
    0, 10, ..., 170°, the long side and the contour with the shortest path), each lane as
    long as the ROI cells it crosses; Dubins turns of the minimum radius between the
    lanes in ``lane_order`` (:func:`uturn_length` plus the offset of the lanes' ends);
    with ``crosshatch`` a second grid at +90° after a transit of about a turn;
    ``turn_images`` changes the image count only (one image every footprint length x
    (1 - forward_overlap) from the start of each lane, or along the whole path). No
    wind. With ``start_xy`` (the aircraft's start, ``fly_from_start``) the transit to the
    nearest lane entry is added: the straight distance plus a quarter turn (the heading
    change; a climb from below the plan is not counted). Within 4 % of
    the planned path on the built-in terrains, 6 % on an L-shaped ROI
    (``tests/test_config.py``), in milliseconds where the planner's ``shortest`` and
    ``fastest`` take seconds."""
    from .terrain import contour_angle
    if lane_order not in _ORDERS:
        raise InputError(f"unknown coverage lane order {lane_order!r}; choose {', '.join(_ORDERS)}")
    across, along = camera.footprint_m(agl_m)
    spacing = across * (1 - side_overlap)
    trigger = along * (1 - forward_overlap)
    radius = float(turn_radius_m)
    if grid_angle_deg is not None:
        angles = [float(grid_angle_deg) % 180.0]
    else:
        long_side = roi_rectangle(terrain)[2]
        contour = contour_angle(terrain) if lane_direction in ("contour", "fastest") else None
        if lane_direction == "fastest":
            angles = [10.0 * k for k in range(18)] + [long_side] + ([contour] if contour is not None else [])
        else:
            angles = [contour if lane_direction == "contour" and contour is not None else long_side]

    def plan(angle):
        grids = [_grid(terrain, angle, spacing, radius, lane_order)]
        if crosshatch:
            grids.append(_grid(terrain, (angle + 90.0) % 180.0, spacing, radius, lane_order))
        lanes = np.concatenate([g[0] for g in grids])
        turns = sum(g[1] for g in grids) + (1.5 * math.pi * radius if crosshatch else 0.0)
        if start_xy is not None:
            turns += _entry_m(*grids[0][2], angle, lane_order, start_xy) + 0.5 * math.pi * radius
        return angle, lanes, turns

    angle, lanes, turns = min((plan(a) for a in angles), key=lambda p: p[1].sum() + p[2])
    length = float(lanes.sum() + turns)
    n = len(lanes)
    # each triggered stretch starts with an image: every lane, or (images in the turns too) the whole path
    images = int(length / trigger) + 1 if turn_images else int(np.sum(np.floor(lanes / trigger) + 1))
    return LawnmowerEstimate(n, float(lanes.mean()), spacing, float(turns) / max(1, n - 1), length / airspeed_mps, length,
                             images, float(angle))


def check_time_budget(estimate: LawnmowerEstimate, duration_s: float, airspeed_mps: float) -> None:
    """Refuse a budget below 1/:data:`BUDGET_FACTOR` of the lawnmower's flight time."""
    if estimate.flight_time_s > BUDGET_FACTOR * duration_s:
        e = estimate
        raise InputError(f"the region of interest is too large for the time budget: a lawnmower over it needs about "
                         f"{e.flight_time_s:.0f} s ({e.n_lanes} lanes of {e.lane_length_m:.0f} m, "
                         f"{e.lane_spacing_m:.0f} m apart, and {e.n_lanes - 1} turns at {airspeed_mps:g} m/s), more "
                         f"than {BUDGET_FACTOR:g}x --duration {duration_s:g} s; raise --duration or choose a smaller "
                         f"ROI")
