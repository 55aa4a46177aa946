"""Flight safety checks: terrain clearance along whole paths, height above ground, geofence.

Clearance is checked conservatively: paths are sampled at most half a cell apart, and
each sample is compared with the highest terrain within one cell of it (the bilinear
surface between cell centres never exceeds the corner maxima), so the continuous path
between samples keeps the clearance too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.ndimage import distance_transform_edt, maximum_filter

from .config import SafetyConfig
from .terrain import Terrain

__all__ = ["SafetyLimits", "SafetyChecker", "terrain_upper"]


@dataclass(frozen=True)
class SafetyLimits(SafetyConfig):
    """Clearance, height and geofence limits (metres): the fields, their defaults and
    their validation are :class:`~fisherview.config.SafetyConfig`'s."""


def terrain_upper(terrain: Terrain) -> np.ndarray:
    """Per cell (ny, nx), the highest terrain a path sample in that cell can be above or
    beside within the clearance check's tolerance (m; -1e9 where there is no data): a
    sample lies within one cell of its cell centre's neighbours, so the 3x3 maximum,
    twice (bilinear patches reach one cell beyond the centre, plus half a cell of travel)."""
    h = np.where(np.isfinite(terrain.elevation), terrain.elevation, -np.inf)
    up = maximum_filter(maximum_filter(h, size=3, mode="nearest"), size=3, mode="nearest")
    return np.ascontiguousarray(np.where(np.isfinite(up), up, -1e9))


@nb.njit(cache=True)
def _path_ok(xs, ys, zs, upper, elev, fence, x0, y0, res, clearance, max_agl):
    """All samples: clearance over the local terrain maximum, AGL below max, inside fence.
    Returns (ok, min clearance over the upper envelope)."""
    ny, nx = upper.shape
    worst = np.inf
    for k in range(xs.shape[0]):
        i = int(math.floor((xs[k] - x0) / res))
        j = int(math.floor((ys[k] - y0) / res))
        if i < 0 or j < 0 or i >= nx or j >= ny:
            return False, -np.inf
        if not fence[j, i]:
            return False, worst
        zlow = zs[k]
        if k + 1 < xs.shape[0]:
            zlow = min(zlow, zs[k + 1])
        c = zlow - upper[j, i]
        worst = min(worst, c)
        if c < clearance:
            return False, worst
        h = elev[j, i]
        if h == h and zs[k] - h > max_agl:
            return False, worst
    return True, worst


class SafetyChecker:
    """Checks sampled paths against a terrain, the limits and a geofence (the ROI
    buffered by ``geofence_margin_m``, within the map)."""

    def __init__(self, terrain: Terrain, limits: SafetyLimits):
        self.terrain = terrain
        self.limits = limits
        self.upper = terrain_upper(terrain)
        self.elev = np.ascontiguousarray(terrain.elevation)
        dist = distance_transform_edt(~terrain.roi_mask) * terrain.resolution
        self.fence = np.ascontiguousarray(dist <= limits.geofence_margin_m)
        # samples are checked against the fence shrunk by one cell, so the path between
        # samples (within half a cell of one) stays inside the fence itself
        from scipy.ndimage import binary_erosion
        self.fence_check = np.ascontiguousarray(binary_erosion(self.fence, np.ones((3, 3), bool), border_value=0))
        self.step_m = 0.5 * terrain.resolution

    def path_ok(self, xyz: np.ndarray) -> tuple[bool, float]:
        """``xyz`` (n, 3) samples at most ``step_m`` apart. (feasible, worst clearance)."""
        t = self.terrain
        return _path_ok(np.ascontiguousarray(xyz[:, 0]), np.ascontiguousarray(xyz[:, 1]),
                        np.ascontiguousarray(xyz[:, 2]), self.upper, self.elev, self.fence_check, t.x0, t.y0,
                        t.resolution, self.limits.clearance_m, self.limits.max_agl_m)

    def clearance_along(self, xyz: np.ndarray) -> np.ndarray:
        """Height above the bilinear terrain at each sample (m)."""
        return xyz[:, 2] - self.terrain.height_at(xyz[:, 0], xyz[:, 1])
