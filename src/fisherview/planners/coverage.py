"""The coverage baseline: a Boustrophedon lawnmower at constant height above ground.

Lanes over the ROI polygon at ``grid_angle_deg`` (default: along the long side of the
ROI's minimum rotated rectangle), spacing = footprint width x (1 - side overlap),
images every footprint length x (1 - forward overlap), Dubins turns of the minimum
radius between lanes, and an altitude profile that follows the terrain at ``agl_m``
but never needs more than the vehicle's climb or descent gradient (it starts climbing
early, so the planned height above ground is never below ``agl_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import LineString, box

from .. import config
from ..camera import Camera
from ..errors import InputError
from ..terrain import Terrain
from ..vehicle import FixedWing

__all__ = ["CoverageConfig", "CoveragePlan", "plan_coverage", "dubins_path", "roi_polygon"]


@dataclass(frozen=True)
class CoverageConfig(config.CoverageConfig):
    """The lawnmower's options: :class:`fisherview.config.CoverageConfig` (height above
    ground, overlaps, lane direction) and ``lead_m``, metres each lane is extended by
    beyond the ROI at both ends."""

    lead_m: float = 0.0


@dataclass
class CoveragePlan:
    xy: np.ndarray          # (n, 2) path samples, metres
    z: np.ndarray           # (n,) planned altitude (m)
    heading: np.ndarray     # (n,) path course (rad)
    on_lane: np.ndarray     # (n,) bool: samples on a survey lane (camera triggers there)
    s: np.ndarray           # (n,) arc length (m)
    lane_spacing_m: float
    trigger_spacing_m: float
    grid_angle_deg: float
    n_lanes: int


def roi_polygon(terrain: Terrain):
    """The ROI cells as one (multi)polygon in world coordinates."""
    r = terrain.resolution
    jj, ii = np.nonzero(terrain.roi_mask)
    boxes = [box(terrain.x0 + i * r, terrain.y0 + j * r, terrain.x0 + (i + 1) * r, terrain.y0 + (j + 1) * r)
             for j, i in zip(jj, ii)]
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
def plan_coverage(terrain: Terrain, camera: Camera, vehicle: FixedWing, config: CoverageConfig | None = None,
                  wind_speed: float = 0.0) -> CoveragePlan:
    cfg = config or CoverageConfig()
    poly = roi_polygon(terrain)
    across, along = camera.footprint_m(cfg.agl_m)
    spacing = across * (1 - cfg.side_overlap)
    trig = along * (1 - cfg.forward_overlap)
    if cfg.grid_angle_deg is None:
        rect = poly.minimum_rotated_rectangle
        c = np.array(rect.exterior.coords)[:3]
        e1, e2 = c[1] - c[0], c[2] - c[1]
        long_edge = e1 if np.linalg.norm(e1) >= np.linalg.norm(e2) else e2
        angle = math.degrees(math.atan2(long_edge[1], long_edge[0])) % 180.0
    else:
        angle = float(cfg.grid_angle_deg) % 180.0
    cen = poly.centroid
    rot = affinity.rotate(poly, -angle, origin=cen)
    minx, miny, maxx, maxy = rot.bounds
    lanes = []
    y = miny + spacing / 2
    while y < maxy:
        inter = rot.intersection(LineString([(minx - 10, y), (maxx + 10, y)]))
        if not inter.is_empty:
            xs = np.array(inter.bounds)[[0, 2]]
            lanes.append((xs[0] - cfg.lead_m, xs[1] + cfg.lead_m, y))
        y += spacing
    if not lanes:
        raise InputError("the region of interest is too small for one coverage lane")
    ca, sa = math.cos(math.radians(angle)), math.sin(math.radians(angle))

    def to_world(x, y):
        x, y = x - cen.x, y - cen.y
        return cen.x + ca * x - sa * y, cen.y + sa * x + ca * y

    step = 0.5 * terrain.resolution
    R = vehicle.min_turn_radius_m
    pts, flags = [], []
    for k, (x0, x1, yl) in enumerate(lanes):
        a, b = (x0, x1) if k % 2 == 0 else (x1, x0)
        head = math.radians(angle) + (0.0 if k % 2 == 0 else math.pi)
        n = max(2, int(math.ceil(abs(b - a) / step)) + 1)
        lane = [(*to_world(a + (b - a) * i / (n - 1), yl), head) for i in range(n)]
        if pts:
            turn = dubins_path(pts[-1], lane[0], R, step)
            pts.extend(map(tuple, turn[1:-1]))
            flags.extend([False] * (len(turn) - 2))
        pts.extend(lane)
        flags.extend([True] * len(lane))
    P = np.array(pts)
    xy = P[:, :2]
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    ground = terrain.height_at(xy[:, 0], xy[:, 1])
    if not np.all(np.isfinite(ground)):
        ground = np.where(np.isfinite(ground), ground, np.nanmax(terrain.elevation))
    # slope-limited terrain following: the lower cone envelope of terrain + agl
    slope = min(vehicle.climb_rates_mps[-1], -min(vehicle.climb_rates_mps)) / (vehicle.airspeed_mps + wind_speed)
    slope = max(slope, 1e-3) * 0.9
    z = ground + cfg.agl_m
    ds = np.diff(s)
    for i in range(1, len(z)):
        z[i] = max(z[i], z[i - 1] - slope * ds[i - 1])
    for i in range(len(z) - 2, -1, -1):
        z[i] = max(z[i], z[i + 1] - slope * ds[i])
    return CoveragePlan(xy, z, P[:, 2], np.array(flags), s, spacing, trig, angle, len(lanes))
