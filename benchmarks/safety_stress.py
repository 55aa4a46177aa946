"""Zero clearance violations over random starts (issue: safety).

For each terrain, random starts (position in the ROI, heading, 60-200 m above ground,
wind 0-5 m/s from any direction) each fly N planning cycles of the active planner; every
executed segment is resampled densely and checked against the true bilinear terrain and
the geofence. Starts without a safe loiter are refused by the planner (counted apart).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

import fisherview as fv
from fisherview.planners.active import ActivePlanner, ActivePlannerConfig
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.utilities import make_utility
from fisherview.vehicle import FixedWing, sample_poses, sample_segment

DEMS = Path(__file__).resolve().parents[2] / "shared" / "data" / "dem"


def terrains(res):
    out = [("valley", fv.Terrain.synthetic("valley", res)), ("slope", fv.Terrain.synthetic("slope", res))]
    for name in ("davosdorf", "sertig", "hinwil"):
        p = DEMS / f"{name}.tif"
        if p.exists():
            out.append((name, fv.read_terrain(p, resolution=res)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", type=int, default=100, help="total random starts over all terrains")
    ap.add_argument("--cycles", type=int, default=8)
    ap.add_argument("--resolution", type=float, default=10.0)
    a = ap.parse_args(argv)
    ts = terrains(a.resolution)
    per = max(1, a.starts // len(ts))
    rng = np.random.default_rng(0)
    vehicle = FixedWing()
    total = viol = refused = fence = segs = 0
    worst = math.inf
    for name, t in ts:
        safety = SafetyChecker(t, SafetyLimits())
        cam = fv.Camera(360, 270, 90.0)
        for _ in range(per):
            jj, ii = np.nonzero(t.roi_mask)
            k = rng.integers(len(jj))
            x, y = t.centers_x[ii[k]], t.centers_y[jj[k]]
            state = np.array([x, y, float(t.height_at(x, y)) + rng.uniform(60, 200), rng.uniform(-math.pi, math.pi)])
            sp, d = rng.uniform(0, 5), math.radians(rng.uniform(0, 360))
            wind = (sp * math.sin(d), sp * math.cos(d))
            imap = fv.InformationMap(t, cam)
            pl = ActivePlanner(make_utility("fisher", imap), vehicle, safety,
                               ActivePlannerConfig(depth=2, maneuvers="9"), wind)
            total += 1
            if not pl.loiter_is_safe(state):
                refused += 1
                continue
            for _ in range(a.cycles):
                plan = pl.plan(state)
                m = plan.maneuvers[0]
                path = sample_segment(*state, m.omega, m.climb, vehicle.airspeed_mps, wind[0], wind[1], 10.0, 0.5)
                clear = path[:, 2] - t.height_at(path[:, 0], path[:, 1])
                worst = min(worst, float(np.nanmin(clear)))
                viol += int(np.any(clear < 30.0))
                j, i = t.cell_index(path[:, 0], path[:, 1])
                fence += int(np.any(j < 0) or not np.all(safety.fence[j, i]))
                segs += 1
                P, R, _ = sample_poses(state, m, vehicle, pl.view_times, wind)
                pl.commit(P, R)
                state = path[-1].copy()
        print(f"{name:10s} done", file=sys.stderr)
    print(f"random starts: {total} ({refused} refused: no safe loiter), segments flown: {segs}, "
          f"clearance violations: {viol}, geofence exits: {fence}, lowest clearance: {worst:.1f} m (limit 30 m)")
    return 1 if viol or fence else 0


if __name__ == "__main__":
    sys.exit(main())
