"""One planning cycle of the active planner on the valley, as the benchmark and the
timing experiment measure it (one definition for both; no I/O).

>>> pl, state, imap = make_planner(10.0)                      # doctest: +SKIP
>>> gains = cycle(pl, state)                                  # doctest: +SKIP
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from ..camera import PAPER_CAMERA, Viewpoint

__all__ = ["nadir_candidates", "make_planner", "cycle", "time_planning_cycle"]


def nadir_candidates(terrain, n, rng, agl=100.0):
    """``n`` nadir views (positions (n, 3), rotations (n, 3, 3)) ``agl`` metres above
    random ROI points, with random headings."""
    x0, y0, x1, y1 = terrain.roi_bounds
    x, y = rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)
    P = np.stack([x, y, terrain.height_at(x, y) + agl], axis=1)
    R = np.stack([Viewpoint.nadir(p, rng.uniform(0, 360)).world_from_camera for p in P])
    return P, R


def make_planner(res, maneuvers="7", depth=3, terrain=None, view_interval_s=2.0):
    """The paper's set-up: the Fisher utility on the valley at ``res`` metres with 20
    nadir images already taken, the paper's 7 maneuvers to ``depth`` segments, an image
    every ``view_interval_s`` (the paper's 2 s), from a state 100 m above ground at 30 %
    of the ROI. Returns (planner, state, map)."""
    from ..information import InformationMap
    from ..safety import SafetyChecker, SafetyLimits
    from ..terrain import Terrain
    from ..utilities import make_utility
    from ..vehicle import FixedWing
    from .active import ActivePlanner, ActivePlannerConfig
    t = terrain or Terrain.synthetic("valley", resolution=res)
    imap = InformationMap(t, PAPER_CAMERA)
    rng = np.random.default_rng(0)
    imap.add(nadir_candidates(t, 20, rng))
    pl = ActivePlanner(make_utility("fisher", imap), FixedWing(), SafetyChecker(t, SafetyLimits()),
                       ActivePlannerConfig(depth=depth, maneuvers=maneuvers, view_interval_s=view_interval_s))
    x0, y0, x1, y1 = t.roi_bounds
    xs, ys = x0 + 0.3 * (x1 - x0), y0 + 0.3 * (y1 - y0)
    state = np.array([xs, ys, float(t.height_at(xs, ys)) + 100.0, 0.7])
    return pl, state, imap


def cycle(pl, state):
    """One planning cycle: the tree from ``state`` and the gains of all its leaves."""
    SP, SR, feas, ends, worst, safe = pl.tree(state)
    return pl.leaf_gains(SP, SR, feas)


def time_planning_cycle(resolution: float, repeats: int) -> dict:
    """Median, min and max of ``repeats`` cycles (ms) after one warm-up, the distinct
    views of the tree, and the paper's figure (4.30 s)."""
    pl, state, imap = make_planner(resolution)
    cycle(pl, state)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        cycle(pl, state)
        ts.append(time.perf_counter() - t0)
    SP, SR, feas, *_ = pl.tree(state)
    return {"resolution_m": resolution, "cycle_ms_median": statistics.median(ts) * 1e3,
            "cycle_ms_min": min(ts) * 1e3, "cycle_ms_max": max(ts) * 1e3,
            "distinct_views": int(feas.sum()) * SP.shape[1], "paper_s": 4.30}
