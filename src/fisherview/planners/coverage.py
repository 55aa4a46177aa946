"""The coverage baseline: a lawnmower at constant height above ground.

Lanes over the ROI polygon at ``grid_angle_deg`` (default: by ``lane_direction``, along
the long side of the ROI's minimum rotated rectangle), spacing = footprint width x
(1 - side overlap), images every footprint length x (1 - forward overlap), Dubins turns
of the minimum radius between lanes, and an altitude profile that follows the terrain at
``agl_m`` but never needs more than the vehicle's climb or descent gradient (it starts
climbing early, so the planned height above ground is never below ``agl_m``).

The options a survey pilot has in QGroundControl's survey and more
(:class:`~fisherview.config.CoverageConfig`): the lane order (``boustrophedon``,
``alternate``, ``shortest``: :mod:`.lanes`), the lane direction (``long-side``,
``contour``, ``fastest``), images in the turns, a crosshatch grid, and the entry from
the aircraft's position (``plan_coverage(..., start=...)``). The defaults give the plan
of the earlier versions exactly.

``fastest`` flies the direction, among 0, 10, ..., 170°, the long side and the contour
direction, whose plan has the least flight time = path length / airspeed; the
climb-limited terrain following shows in the height above ground instead (steep lanes
make the plan fly higher), so among the directions within 1 % (:data:`FASTEST_TIE`) of
the least time the one of least mean planned height above ground is flown. On a slope
steeper than the climb gradient the fastest lanes may run up and down it, far above
``agl_m`` (the built-in slope: median 232 m for 100 m); ``contour`` keeps the height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from .. import config
from ..camera import Camera
from ..safety import terrain_upper
from ..terrain import Terrain
from ..vehicle import FixedWing
from .lanes import contour_angle, dubins_length, lane_grid, long_side_angle, order_lanes

__all__ = ["CoverageConfig", "CoveragePlan", "plan_coverage", "dubins_path", "dubins_length", "roi_polygon",
           "FASTEST_TIE"]

#: ``fastest``: directions whose flight time is within this fraction of the least count as tied
FASTEST_TIE = 0.01
#: at most this many climbing circles at a start below the plan
MAX_LOITERS = 20


@dataclass(frozen=True)
class CoverageConfig(config.CoverageConfig):
    """The lawnmower's options: :class:`fisherview.config.CoverageConfig` (height above
    ground, overlaps, lane direction), ``lead_m``, metres each lane is extended by
    beyond the ROI at both ends, and ``clearance_m``, the terrain clearance (m) the
    altitude profile keeps by the safety check's own rule (above the highest terrain
    near each sample, :func:`fisherview.safety.terrain_upper`; 0: follow ``agl_m`` alone)."""

    lead_m: float = 0.0
    clearance_m: float = 0.0


@dataclass
class CoveragePlan:
    xy: np.ndarray          # (n, 2) path samples, metres
    z: np.ndarray           # (n,) planned altitude (m)
    heading: np.ndarray     # (n,) path course (rad)
    on_lane: np.ndarray     # (n,) bool: samples on a survey lane
    s: np.ndarray           # (n,) arc length (m)
    lane_spacing_m: float
    trigger_spacing_m: float
    grid_angle_deg: float   # the (first) grid's lane direction, degrees from east
    n_lanes: int            # lanes flown (both grids of a crosshatch)
    trigger: np.ndarray | None = None   # (n,) bool: the camera triggers there (None: on_lane)
    z0: float | None = None             # the aircraft's altitude at the start (m; None: z[0])
    lanes: tuple = ()                   # the lanes in flown order: (grid, lane, reversed)
    loiters: int = 0                    # climbing circles at the start before the transit
    loiter_end: int = 0                 # the sample where they end


def roi_polygon(terrain: Terrain):
    """The ROI cells as one (multi)polygon in world coordinates."""
    r = terrain.resolution
    jj, ii = np.nonzero(terrain.roi_mask)
    boxes = shapely.box(terrain.x0 + ii * r, terrain.y0 + jj * r, terrain.x0 + (ii + 1) * r, terrain.y0 + (jj + 1) * r)
    return shapely.union_all(boxes).buffer(0)


# ---------------------------------------------------------------------- Dubins paths
def _mod2pi(a):
    return a % (2 * math.pi)


def _dubins_words(alpha, beta, d):
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    out = []
    tmp = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if tmp >= 0:
        th = math.atan2(cb - ca, d + sa - sb)
        out.append(("LSL", _mod2pi(-alpha + th), math.sqrt(tmp), _mod2pi(beta - th)))
    tmp = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if tmp >= 0:
        th = math.atan2(ca - cb, d - sa + sb)
        out.append(("RSR", _mod2pi(alpha - th), math.sqrt(tmp), _mod2pi(-beta + th)))
    tmp = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if tmp >= 0:
        p = math.sqrt(tmp)
        th = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out.append(("LSR", _mod2pi(-alpha + th), p, _mod2pi(-_mod2pi(beta) + th)))
    tmp = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if tmp >= 0:
        p = math.sqrt(tmp)
        th = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out.append(("RSL", _mod2pi(alpha - th), p, _mod2pi(beta - th)))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        p = _mod2pi(2 * math.pi - math.acos(tmp))
        t = _mod2pi(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2)
        out.append(("RLR", t, p, _mod2pi(alpha - beta - t + p)))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(tmp) <= 1:
        p = _mod2pi(2 * math.pi - math.acos(tmp))
        t = _mod2pi(-alpha - math.atan2(ca - cb, d + sa - sb) + p / 2)
        out.append(("LRL", t, p, _mod2pi(_mod2pi(beta) - alpha - t + p)))
    return out


def _sample_word(start, word, lengths, radius, step):
    x, y, th = start
    pts = [(x, y, th)]
    for kind, L in zip(word, lengths):
        n = max(1, int(math.ceil(L * radius / step)))
        dl = L / n
        for _ in range(n):
            if kind == "S":
                x += radius * dl * math.cos(th)
                y += radius * dl * math.sin(th)
            else:
                sgn = 1.0 if kind == "L" else -1.0
                nth = th + sgn * dl
                x += sgn * radius * (math.sin(nth) - math.sin(th))
                y -= sgn * radius * (math.cos(nth) - math.cos(th))
                th = nth
            pts.append((x, y, th))
    return np.array(pts)


def dubins_path(start, goal, radius: float, step: float = 2.5) -> np.ndarray:
    """Shortest Dubins path (x, y, heading) from ``start`` to ``goal`` poses, sampled at
    most ``step`` metres apart (samples (n, 3)). Every candidate word is integrated and
    kept only if it reaches the goal, so a formula slip can never give a wrong path."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    D = math.hypot(dx, dy)
    d = D / radius
    phi = math.atan2(dy, dx)
    alpha, beta = _mod2pi(start[2] - phi), _mod2pi(goal[2] - phi)
    best = None
    for word, t, p, q in sorted(_dubins_words(alpha, beta, d), key=lambda w: w[1] + w[2] + w[3]):
        pts = _sample_word(start, word, (t, p, q), radius, step)
        end = pts[-1]
        dth = abs(math.remainder(end[2] - goal[2], 2 * math.pi))
        if math.hypot(end[0] - goal[0], end[1] - goal[1]) < 1e-6 * max(1.0, D) + 1e-6 and dth < 1e-6:
            best = pts
            break
    if best is None:
        raise RuntimeError("no Dubins word reached the goal")  # pragma: no cover - a bug
    return best


# ---------------------------------------------------------------------- the plan
@dataclass
class _Route:
    """Grids and the flown (grid, node) visits; ``length_m`` the path length they give."""

    grids: list
    visits: list
    length_m: float


def _route(poly, angle: float, spacing: float, cfg, radius: float, step: float, start) -> _Route:
    """The lanes at ``angle`` (and the crosshatch at ``angle`` + 90°) in their flown order."""
    grids = [lane_grid(poly, angle, spacing, cfg.lead_m)]
    if cfg.crosshatch:
        grids.append(lane_grid(poly, (angle + 90.0) % 180.0, spacing, cfg.lead_m))
    visits, length, pose = [], 0.0, start
    for g, grid in enumerate(grids):
        entry, exit_ = grid.poses()
        tour, cost = order_lanes(entry, exit_, cfg.lane_order, radius, step, pose)
        visits += [(g, v) for v in tour]
        length += cost + grid.lane_length_m()
        pose = exit_[tour[-1]]               # the second grid is entered from the first's end
    return _Route(grids, visits, length)


def _path(route: _Route, radius: float, step: float, start, turn_images: bool, loiters: int = 0, side: str = "L"):
    """Samples (n, 3) of poses, on-lane and trigger flags of a route (from ``start``
    after ``loiters`` full circles turning to the ``side``, L or R), and the sample
    where the circles end."""
    pts, on_lane, trigger = [], [], []
    flown = False                            # a lane flown: turns follow, not the transit from the start
    if start is not None:
        pts.append(tuple(float(v) for v in start[:3]))
        if loiters:
            pts.extend(map(tuple, _sample_word(pts[0], side * loiters, (2 * math.pi,) * loiters, radius, step)[1:]))
        on_lane.extend([False] * len(pts))
        trigger.extend([False] * len(pts))
    loiter_end = len(pts) - 1 if loiters else 0
    for g, node in route.visits:
        lane = route.grids[g].lane_samples(node, step)
        if pts:
            turn = dubins_path(pts[-1], lane[0], radius, step)
            pts.extend(map(tuple, turn[1:-1]))
            on_lane.extend([False] * (len(turn) - 2))
            trigger.extend([turn_images and flown] * (len(turn) - 2))
        pts.extend(lane)
        on_lane.extend([True] * len(lane))
        trigger.extend([True] * len(lane))
        flown = True
    return np.array(pts), np.array(on_lane), np.array(trigger), loiter_end


def _altitude(terrain: Terrain, xy, s, agl_m: float, slope: float, start_z, upper=None, clearance_m: float = 0.0):
    """Slope-limited terrain following: the lower cone envelope of terrain + agl, never
    below ``upper`` (the safety check's per-cell terrain envelope) + ``clearance_m`` (and,
    from a start, of the start's altitude descending at ``slope``)."""
    ground = terrain.height_at(xy[:, 0], xy[:, 1])
    if not np.all(np.isfinite(ground)):
        ground = np.where(np.isfinite(ground), ground, np.nanmax(terrain.elevation))
    z = ground + agl_m
    if upper is not None:
        j, i = terrain.cell_index(xy[:, 0], xy[:, 1])
        inside = j >= 0
        z[inside] = np.maximum(z[inside], upper[j[inside], i[inside]] + clearance_m)
    ds = np.diff(s)
    for i in range(1, len(z)):
        z[i] = max(z[i], z[i - 1] - slope * ds[i - 1])
    for i in range(len(z) - 2, -1, -1):
        z[i] = max(z[i], z[i + 1] - slope * ds[i])
    if start_z is not None:
        z = np.maximum(z, float(start_z) - slope * s)
    return z, ground


def _angles(cfg, poly, terrain: Terrain) -> list[float]:
    """The lane direction(s) to consider, degrees in [0, 180)."""
    if cfg.grid_angle_deg is not None:
        return [float(cfg.grid_angle_deg) % 180.0]
    long_side = long_side_angle(poly)
    contour = contour_angle(terrain) if cfg.lane_direction != "long-side" else None
    if cfg.lane_direction == "long-side" or (cfg.lane_direction == "contour" and contour is None):
        return [long_side]
    if cfg.lane_direction == "contour":
        return [contour]
    out = []
    for a in [10.0 * k for k in range(18)] + [long_side] + ([contour] if contour is not None else []):
        if all(abs(math.remainder(a - b, 180.0)) > 1e-9 for b in out):
            out.append(a)
    return out


def plan_coverage(terrain: Terrain, camera: Camera, vehicle: FixedWing, config: CoverageConfig | None = None,
                  wind_speed: float = 0.0, start=None, start_z: float | None = None) -> CoveragePlan:
    """The lawnmower of ``config`` over the terrain's ROI.

    ``start``: the aircraft's pose ``(x, y, heading_rad)`` (world metres) or None. With a
    start, the lane order (any rule) is the cheapest from there and the plan begins with
    the Dubins transit from the start to the first lane (no images); ``start_z`` is the
    aircraft's altitude there (m, ``CoveragePlan.z0``): the plan descends from it no
    faster than the vehicle can, never below the terrain-following envelope, and when the
    envelope starts above it (lanes climbing a slope) the plan first climbs in full
    circles of the minimum radius at the start (``CoveragePlan.loiters``, the side over
    the lower terrain), as few as make the envelope reachable; a start below its own
    coverage height cannot be helped so: the aircraft then climbs to the plan.
    ``wind_speed`` (m/s) lowers the climb gradient the altitude profile may need.
    """
    cfg = config or CoverageConfig()
    poly = roi_polygon(terrain)
    across, along = camera.footprint_m(cfg.agl_m)
    spacing = across * (1 - cfg.side_overlap)
    trig = along * (1 - cfg.forward_overlap)
    step = 0.5 * terrain.resolution
    R = vehicle.min_turn_radius_m
    slope = min(vehicle.climb_rates_mps[-1], -min(vehicle.climb_rates_mps)) / (vehicle.airspeed_mps + wind_speed)
    slope = max(slope, 1e-3) * 0.9

    z0 = float(start_z) if start is not None and start_z is not None else None
    upper = terrain_upper(terrain) if cfg.clearance_m > 0 else None

    def make(route, loiters=0, side="L"):
        P, on_lane, trigger, end = _path(route, R, step, start, cfg.turn_images, loiters, side)
        xy = P[:, :2]
        s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
        z, ground = _altitude(terrain, xy, s, cfg.agl_m, slope, z0, upper, cfg.clearance_m)
        lanes = tuple((g, v // 2, bool(v % 2)) for g, v in route.visits)
        return CoveragePlan(xy, z, P[:, 2], on_lane, s, spacing, trig, route.grids[0].angle_deg, len(lanes),
                            trigger, z0, lanes, loiters, end), float(np.mean(z - ground))

    def build(route):
        best = make(route)
        if z0 is None or best[0].z[0] <= z0 + 1e-6:
            return best
        k = max(1, int(math.ceil((best[0].z[0] - z0) / (slope * 2 * math.pi * R))))
        while k <= MAX_LOITERS:
            cand = min((make(route, k, side) for side in "LR"), key=lambda pm: pm[0].z[0])
            if cand[0].z[0] >= best[0].z[0] - 1e-6:
                break                        # more circles do not help: the start is below its coverage height
            best = cand
            if cand[0].z[0] <= z0 + 1e-6:
                break
            k += 1
        return best

    routes = [_route(poly, a, spacing, cfg, R, step, start) for a in _angles(cfg, poly, terrain)]
    if len(routes) == 1:
        return build(routes[0])[0]
    least = min(r.length_m for r in routes)
    tied = [build(r) for r in routes if r.length_m <= least * (1 + FASTEST_TIE)]
    return min(tied, key=lambda pa: (pa[1], pa[0].s[-1]))[0]
