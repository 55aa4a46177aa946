"""Reconstructed surface on a 2.5D grid from scattered 3D points (both evaluators).

A 2.5D Delaunay triangulation of the points' (x, y); triangles with an edge longer than
``max_edge_m`` (horizontal) are dropped so holes stay holes; the surface is rasterised at
the cell centres by linear interpolation, like the paper's Delaunay mesh rasterised at
1 m.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from scipy.spatial import Delaunay, QhullError


def rasterize_points(points: np.ndarray, centers_x: np.ndarray, centers_y: np.ndarray, mask: np.ndarray,
                     max_edge_m: float) -> np.ndarray:
    """Interpolated z (ny, nx) at the cell centres where ``mask``; NaN elsewhere or in holes."""
    out = np.full(mask.shape, np.nan)
    pts = np.asarray(points, dtype=np.float64)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 3:
        return out
    xy = pts[:, :2]
    # exact duplicates upset qhull; keep the first of each
    _, keep = np.unique(np.round(xy, 6), axis=0, return_index=True)
    pts = pts[np.sort(keep)]
    xy = pts[:, :2]
    try:
        tri = Delaunay(xy - xy.mean(axis=0))  # centred: qhull is 2-3x faster away from 1e6 offsets
    except (QhullError, ValueError):
        return out
    simp = tri.simplices
    a, b, c = xy[simp[:, 0]], xy[simp[:, 1]], xy[simp[:, 2]]
    longest = np.maximum(np.maximum(np.linalg.norm(a - b, axis=1), np.linalg.norm(b - c, axis=1)),
                         np.linalg.norm(c - a, axis=1))
    good = longest <= max_edge_m
    x0 = centers_x[0]
    y0 = centers_y[0]
    res = centers_x[1] - centers_x[0] if len(centers_x) > 1 else 1.0
    _raster_triangles(pts, simp[good], x0, y0, res, np.ascontiguousarray(mask), out)
    return out


@nb.njit(cache=True)
def _raster_triangles(pts, simp, x0, y0, res, mask, out):
    """Linear interpolation of each triangle at the grid cell centres it contains."""
    ny, nx = mask.shape
    for t in range(simp.shape[0]):
        a, b, c = simp[t, 0], simp[t, 1], simp[t, 2]
        ax, ay, az = pts[a, 0], pts[a, 1], pts[a, 2]
        bx, by, bz = pts[b, 0], pts[b, 1], pts[b, 2]
        cx, cy, cz = pts[c, 0], pts[c, 1], pts[c, 2]
        det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
        if det == 0.0:
            continue
        i0 = max(int(np.ceil((min(ax, min(bx, cx)) - x0) / res)), 0)
        i1 = min(int(np.floor((max(ax, max(bx, cx)) - x0) / res)), nx - 1)
        j0 = max(int(np.ceil((min(ay, min(by, cy)) - y0) / res)), 0)
        j1 = min(int(np.floor((max(ay, max(by, cy)) - y0) / res)), ny - 1)
        for j in range(j0, j1 + 1):
            yq = y0 + j * res
            for i in range(i0, i1 + 1):
                if not mask[j, i]:
                    continue
                xq = x0 + i * res
                l1 = ((by - cy) * (xq - cx) + (cx - bx) * (yq - cy)) / det
                l2 = ((cy - ay) * (xq - cx) + (ax - cx) * (yq - cy)) / det
                l3 = 1.0 - l1 - l2
                if l1 < -1e-12 or l2 < -1e-12 or l3 < -1e-12:
                    continue
                out[j, i] = l1 * az + l2 * bz + l3 * cz
