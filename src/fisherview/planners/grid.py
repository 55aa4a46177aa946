"""The multirotor baselines, as DJI's planners build them: a nadir grid ("mapping2d") and the
five-direction oblique pattern ("smart oblique" / "mapping3d": the nadir grid plus four
grids with the gimbal tilted towards north, east, south and west).

World frame (metres, z up); headings compass degrees, gimbal pitch degrees (-90 nadir).
No I/O.

* Lanes run along the long side of the ROI's bounding box, boustrophedon; the aircraft's
  heading is along the lane (the image's long side across it). Lane spacing
  ``(1 - side_overlap) x`` the across-track footprint ``2 h tan(hfov / 2)``, photo spacing
  ``(1 - forward_overlap) x`` the along-track footprint ``2 h tan(vfov / 2)``, both over flat
  ground at the height h above ground; lanes and photos span the box with at most that
  spacing, photos are kept where the footprint centre lies within half a footprint of
  the ROI (the lanes are clipped to the ROI as the planners clip them to the polygon).
* Terrain following: each photo is taken h above the ground under the aircraft.
* Obliques: gimbal pitch ``oblique_pitch_deg`` (DJI's default -45), the camera looking in
  the grid's direction; the aircraft sits ``h / tan(|pitch|)`` behind the ground point its
  optical axis aims at, so the aimed points cover the ROI like the nadir grid's centres.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from ..errors import InputError

__all__ = ["nadir_grid", "five_direction_grids", "grid_spacing"]


def grid_spacing(camera, agl_m: float, side_overlap: float, forward_overlap: float) -> tuple[float, float]:
    """(lane spacing, photo spacing) in metres of a nadir grid at ``agl_m`` above flat ground."""
    if not (0 <= side_overlap < 1 and 0 <= forward_overlap < 1):
        raise InputError(f"grid overlaps must be in [0, 1), got side {side_overlap}, forward {forward_overlap}")
    if not (agl_m > 0):
        raise InputError(f"grid height above ground must be positive, got {agl_m}")
    across, along = camera.footprint_m(agl_m)
    return (1.0 - side_overlap) * across, (1.0 - forward_overlap) * along


def _ticks(lo: float, hi: float, step: float) -> np.ndarray:
    n = max(1, int(math.ceil((hi - lo) / step - 1e-9))) + 1
    return np.linspace(lo, hi, n) if hi > lo else np.array([0.5 * (lo + hi)])


def _aim_points(terrain, camera, agl_m, side_overlap, forward_overlap):
    """Aimed ground points (k, 2) in flight order and the lane heading of each (k,)."""
    lane, photo = grid_spacing(camera, agl_m, side_overlap, forward_overlap)
    x0, y0, x1, y1 = terrain.roi_bounds
    along_x = (x1 - x0) >= (y1 - y0)
    across_ticks = _ticks(*(y0, y1) if along_x else (x0, x1), lane)
    along_ticks = _ticks(*(x0, x1) if along_x else (y0, y1), photo)
    dist = distance_transform_edt(~terrain.roi_mask) * terrain.resolution
    reach = 0.5 * camera.footprint_m(agl_m)[0] + terrain.resolution
    pts, heads = [], []
    for k, c in enumerate(across_ticks):
        a = along_ticks if k % 2 == 0 else along_ticks[::-1]
        xy = np.column_stack([a, np.full(len(a), c)] if along_x else [np.full(len(a), c), a])
        j, i = terrain.cell_index(xy[:, 0], xy[:, 1])
        near = (j >= 0) & (dist[np.maximum(j, 0), np.maximum(i, 0)] <= reach)
        if near.any():
            pts.append(xy[near])
            forward = k % 2 == 0
            heads.append(np.full(int(near.sum()), (90.0 if forward else 270.0) if along_x else
                                 (0.0 if forward else 180.0)))
    if not pts:
        raise InputError("the grid holds no photo over the region of interest")
    return np.concatenate(pts), np.concatenate(heads)


def _terrain_following(terrain, xy, agl_m):
    z = terrain.height_at(xy[:, 0], xy[:, 1])
    ok = np.isfinite(z)
    return np.column_stack([xy[ok], z[ok] + agl_m]), ok


def nadir_grid(terrain, camera, agl_m: float, side_overlap: float = 0.7, forward_overlap: float = 0.8):
    """The nadir grid: positions (n, 3), compass headings (n,), gimbal pitches (n,) in flight order."""
    xy, heading = _aim_points(terrain, camera, agl_m, side_overlap, forward_overlap)
    P, ok = _terrain_following(terrain, xy, agl_m)
    return P, heading[ok], np.full(len(P), -90.0)


def five_direction_grids(terrain, camera, agl_m: float, side_overlap: float = 0.7, forward_overlap: float = 0.8,
                         oblique_pitch_deg: float = -45.0):
    """The nadir grid, then the four oblique grids looking north, east, south, west:
    positions (n, 3), headings (n,), pitches (n,) in flight order and the grid of each view (n,)
    (0 nadir, 1-4 the obliques)."""
    if not (-90.0 < oblique_pitch_deg < 0.0):
        raise InputError(f"the oblique gimbal pitch must be between -90 and 0 degrees, got {oblique_pitch_deg}")
    P0, h0, p0 = nadir_grid(terrain, camera, agl_m, side_overlap, forward_overlap)
    Ps, hs, ps, gs = [P0], [h0], [p0], [np.zeros(len(P0), int)]
    aim, _ = _aim_points(terrain, camera, agl_m, side_overlap, forward_overlap)
    off = agl_m / math.tan(math.radians(-oblique_pitch_deg))
    for g, d in enumerate((0.0, 90.0, 180.0, 270.0), start=1):
        u = np.array([math.sin(math.radians(d)), math.cos(math.radians(d))])
        P, ok = _terrain_following(terrain, aim - off * u, agl_m)
        Ps.append(P)
        hs.append(np.full(len(P), d))
        ps.append(np.full(len(P), float(oblique_pitch_deg)))
        gs.append(np.full(len(P), g))
    return np.concatenate(Ps), np.concatenate(hs), np.concatenate(ps), np.concatenate(gs)
