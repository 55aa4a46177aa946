import math
from pathlib import Path

import numpy as np
import pytest

import fisherview as fv

DEM_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "dem"


def hills_terrain(seed=0, ny=22, nx=26, res=5.0, nan_cells=0, roi_frac=0.8, x0=1000.0, y0=2000.0):
    """A small random terrain of Gaussian hills and a ridge, partly NaN, ROI a sub-box."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:ny, 0:nx] * res
    h = np.full((ny, nx), 500.0)
    for _ in range(5):
        cx, cy = rng.uniform(0, nx * res), rng.uniform(0, ny * res)
        s = rng.uniform(10, 40)
        h += rng.uniform(-25, 40) * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))
    h += rng.uniform(-1, 1, size=h.shape)
    if nan_cells:
        jj = rng.integers(0, ny, nan_cells)
        ii = rng.integers(0, nx, nan_cells)
        h[jj, ii] = np.nan
    roi = np.zeros((ny, nx), bool)
    mj, mi = int(ny * (1 - roi_frac) / 2), int(nx * (1 - roi_frac) / 2)
    roi[mj:ny - mj, mi:nx - mi] = True
    return fv.Terrain(h, res, x0, y0, roi)


def random_views(terrain, n, seed=0, agl=(40, 120), tilt_deg=45.0):
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = terrain.bounds
    views = []
    for _ in range(n):
        x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
        h = terrain.height_at(x, y)
        z = (np.nanmax(terrain.elevation) if not np.isfinite(h) else h) + rng.uniform(*agl)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = math.radians(rng.uniform(-tilt_deg, tilt_deg))
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        Rt = np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K
        base = fv.Viewpoint.nadir((x, y, z), rng.uniform(0, 360)).world_from_camera
        views.append(fv.Viewpoint((x, y, z), Rt @ base))
    return views


@pytest.fixture
def small_camera():
    # wide, low-resolution camera: large footprints on small test terrains
    return fv.Camera(160, 120, 90.0)


def dem(name):
    p = DEM_DIR / name
    if not p.exists():
        pytest.skip(f"shared DEM {p} not present (the ../shared/data folder is absent)")
    return p
