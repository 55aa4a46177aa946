"""``make demo``: the core library on the built-in valley (a few views, the bound map)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .camera import PAPER_CAMERA, Viewpoint
from .errors import InputError
from .information import InformationMap
from .terrain import Terrain


def run_demo(out: Path, quick: bool = False) -> int:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {out}: {exc}") from None
    res = 10.0 if quick else 5.0
    t0 = time.perf_counter()
    terrain = Terrain.synthetic("valley", resolution=res)
    imap = InformationMap(terrain, PAPER_CAMERA)
    x0, y0, x1, y1 = terrain.roi_bounds
    # three north-south lines of nadir images, 100 m above the terrain
    views = []
    for x in np.linspace(x0 + 60, x1 - 60, 3):
        for y in np.arange(y0 + 20, y1, 40.0):
            z = float(terrain.height_at(x, y)) + 100.0
            views.append(Viewpoint.nadir((x, y, z), yaw_deg=90.0))
    rows = []
    for k in range(0, len(views), 6):
        imap.add(views[k:k + 6])
        rows.append((imap.n_views, imap.uncertainty(), imap.fraction_below(0.5), imap.fraction_observed(2)))
    print(f"terrain: {terrain.name}, {terrain.shape[1]} x {terrain.shape[0]} cells of {res:g} m, "
          f"ROI {terrain.roi_area_m2 / 1e4:.1f} ha")
    print(f"{'views':>6} {'uncertainty (m)':>16} {'bound<0.5 m':>12} {'seen by 2+':>11}")
    for n, u, f, o in rows:
        print(f"{n:6d} {u:16.3f} {f:12.1%} {o:11.1%}")
    from .viz import plot_bound_map
    P = np.stack([v.position for v in views])
    png = plot_bound_map(terrain, imap.bounds(), out / "bound_map.png", positions=P,
                         title=f"Cramér-Rao bound after {len(views)} nadir images")
    print(f"wrote {png} ({time.perf_counter() - t0:.1f} s)")
    return 0
