"""``make bench``: speed of the hot paths, with ratios against the reference measured in
the same run. Medians over repeats after warm-up (the machine is noisy)."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fisherview as fv  # noqa: E402
import reference as ref  # noqa: E402


def timed(fn, repeats):
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def candidates(terrain, n, rng, agl=100.0):
    x0, y0, x1, y1 = terrain.roi_bounds
    x, y = rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)
    P = np.stack([x, y, terrain.height_at(x, y) + agl], axis=1)
    R = np.stack([fv.Viewpoint.nadir(p, rng.uniform(0, 360)).world_from_camera for p in P])
    return P, R


def bench_gains(results, repeats, occlusion=True):
    terrain = fv.Terrain.synthetic("valley", resolution=5.0)
    imap = fv.InformationMap(terrain, fv.PAPER_CAMERA, occlusion=occlusion)
    rng = np.random.default_rng(0)
    imap.add(candidates(terrain, 40, rng))
    imap.gains_arrays(*candidates(terrain, 50, rng))  # warm-up / compile
    sets = [candidates(terrain, 2000, rng) for _ in range(repeats)]
    it = iter(sets)
    ts = timed(lambda: imap.gains_arrays(*next(it)), repeats)  # new candidates every time
    med = statistics.median(ts)
    # reference: the per-cell oracle on a few candidates, per-candidate time extrapolated
    P, R = sets[0]
    views = [fv.Viewpoint(P[k], R[k]) for k in range(3)]
    base = None
    t0 = time.perf_counter()
    for v in views:
        ref.information(terrain.with_roi(terrain.roi_mask), fv.PAPER_CAMERA, [v], occlusion=occlusion)
    t_ref = (time.perf_counter() - t0) / len(views) * 2000
    tag = "occl" if occlusion else "noocc"
    results[f"gains2000_ms_{tag}"] = med * 1e3
    results[f"gains2000_ms_{tag}_min"] = min(ts) * 1e3
    results[f"gains2000_ms_{tag}_max"] = max(ts) * 1e3
    results[f"gains2000_{tag}_ratio_vs_reference"] = t_ref / med
    print(f"gains, 2000 single-view candidates, valley 5 m, 100 m AGL, occlusion={occlusion}: "
          f"median {med * 1e3:.1f} ms (min {min(ts) * 1e3:.1f}, max {max(ts) * 1e3:.1f}, n={repeats}); "
          f"reference (per-cell oracle, extrapolated from 3 views) {t_ref:.1f} s -> x{t_ref / med:,.0f}; "
          f"target <= 100 ms")


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--json", action="store_true")
    p.add_argument("--repeats", type=int, default=7)
    a = p.parse_args(argv)
    results = {}
    import numba
    print(f"numba threads: {numba.get_num_threads()}")
    bench_gains(results, a.repeats, occlusion=True)
    bench_gains(results, a.repeats, occlusion=False)
    if a.json:
        print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
