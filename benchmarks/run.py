"""``make bench`` / ``fisherview bench``: speed of the hot paths on this machine.

Every number is a median over repeats after warm-up, with min and max, and the ratio
against the straightforward implementation measured in the same run. The machine is
small and noisy: compare ratios, not absolute times, across machines.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import fisherview as fv  # noqa: E402
# the planning cycle is defined once, in the package (the timing experiment uses it too)
from fisherview.planners.cycle import cycle, make_planner, nadir_candidates  # noqa: E402,F401


def timed(fn, repeats, warmup=1):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), max(ts)


def fmt(name, med, lo, hi, unit="ms", extra=""):
    k = 1e3 if unit == "ms" else 1.0
    return f"{name:58s} {med * k:10.1f} {unit}  (min {lo * k:.1f}, max {hi * k:.1f}){extra}"


def bench_cycle(results, res, repeats, naive=True, key=None, view_interval_s=2.0, maneuvers="7"):
    pl, state, imap = make_planner(res, maneuvers=maneuvers, view_interval_s=view_interval_s)
    med, lo, hi = timed(lambda: cycle(pl, state), repeats)
    SP, SR, feas, ends, worst, safe = pl.tree(state)
    n_views = int(feas.sum()) * SP.shape[1]
    P, R = SP[feas].reshape(-1, 3), SR[feas].reshape(-1, 3, 3)
    updates = int(imap.observations((P, R)).n_cells().sum())
    tree = "paper tree (7^3)" if maneuvers == "7" else f"{len(pl.maneuvers)}^3 tree"
    line = fmt(f"planning cycle, {tree}, valley {res:g} m, 100 m AGL"
               + ("" if view_interval_s == 2.0 else f", an image every {view_interval_s:g} s"), med, lo, hi)
    extra = {}
    if naive:
        pl.leaf_gains_naive(SP, SR, feas)   # warm-up: a cold Numba cache would time compilation
        t0 = time.perf_counter()
        slow = pl.leaf_gains_naive(SP, SR, feas)
        tn = time.perf_counter() - t0
        fast = pl.leaf_gains(SP, SR, feas)
        ok = np.isfinite(slow)
        assert np.allclose(fast[ok], slow[ok], rtol=1e-9, atol=1e-15), "fast and naive planning disagree"
        line += f"; naive per-sequence {tn * 1e3:.0f} ms -> x{tn / med:.1f}"
        extra["naive_ms"] = tn * 1e3
        extra["ratio"] = tn / med
    print(line + f"; {n_views} distinct views, {updates / 1e6:.2f} M cell-view updates "
          f"({updates / med / 1e6:.1f} M/s)")
    key = key or f"cycle_ms_{res:g}m"
    results[key] = med * 1e3
    results[key + "_min"], results[key + "_max"] = lo * 1e3, hi * 1e3
    if "ratio" in extra:
        results[key + "_ratio_vs_naive"] = extra["ratio"]
    results[key + "_updates_per_s"] = updates / med
    return med, updates


def bench_nbv_step(results, res, repeats):
    import reference as ref
    t = fv.Terrain.synthetic("valley", resolution=res)
    imap = fv.InformationMap(t, fv.PAPER_CAMERA)
    from fisherview.nbv import nbv_candidates
    P, R, agl = nbv_candidates(t, 100, seed=0)
    obs = imap.observations((P, R))
    imap.add_observed(obs, [0, 1, 2, 3, 4])
    med, lo, hi = timed(lambda: imap.gains_observed(obs), repeats)
    m2, _, _ = timed(lambda: imap.gains_arrays(P, R), max(3, repeats // 2))
    line = fmt(f"greedy NBV step, 100 candidates, valley {res:g} m", med, lo, hi)
    line += f"; recomputing visibility each step {m2 * 1e3:.1f} ms -> x{m2 / med:.1f}"
    key = f"nbv_step_ms_{res:g}m"
    results[key] = med * 1e3
    results[key + "_ratio_vs_naive"] = m2 / med
    if res >= 5:
        views = [fv.Viewpoint(P[k], R[k]) for k in range(2)]
        t0 = time.perf_counter()
        for v in views:
            ref.information(t, fv.PAPER_CAMERA, [v])
        tr = (time.perf_counter() - t0) / 2 * 100
        line += f"; per-cell oracle (extrapolated from 2 views) {tr:.0f} s -> x{tr / med:,.0f}"
        results[key + "_ratio_vs_oracle"] = tr / med
    print(line)


def bench_nbv_variants(results, repeats):
    """Issue 15's greedy steps over 100 candidates at 5 m (target <= 20 ms each): the
    matched-observation utility and the two-step lookahead (6 shortlisted views), each
    against its straightforward implementation measured in the same run."""
    from fisherview.nbv import _potential, nbv_candidates, shortlist
    from fisherview.matching import MatchedFisherUtility
    t = fv.Terrain.synthetic("valley", resolution=5.0)
    imap = fv.InformationMap(t, fv.PAPER_CAMERA)
    P, R, agl = nbv_candidates(t, 100, seed=0)
    obs = imap.observations((P, R))
    u = MatchedFisherUtility(imap, floor_m=0.25)      # the NBV default: initial pair, floor e_max / 4
    u.commit(obs, [0, 1, 2, 3, 4])

    def gains_matched():
        u._kept = None                  # what a commit does: no terms kept from the last call
        return u.gains(obs)
    med, lo, hi = timed(gains_matched, repeats)
    u._set_gain(obs, [9])               # warm-up
    t0 = time.perf_counter()
    for k in range(5):
        u._set_gain(obs, [k + 10])      # straightforward: commit on a copy, measure
    tn = (time.perf_counter() - t0) / 5 * 100
    print(fmt("NBV step, matched-observation Fisher, 100 candidates, 5 m", med, lo, hi)
          + f"; commit-on-a-copy per candidate {tn * 1e3:.0f} ms -> x{tn / med:.1f}")
    results["nbv_step_matched_ms_5m"] = med * 1e3
    results["nbv_step_matched_ratio_vs_naive"] = tn / med
    u2 = MatchedFisherUtility(imap, min_track=2)     # tracks of 2 (the model before session 18)
    u2.commit(obs, [0, 1, 2, 3, 4])

    def gains_pairs():
        u2._kept = None
        return u2.gains(obs)
    med2, lo2, hi2 = timed(gains_pairs, repeats)
    print(fmt("NBV step, matched Fisher with tracks of 2, 100 candidates, 5 m", med2, lo2, hi2)
          + f"; tracks of 3 cost x{med / med2:.2f} of it")
    results["nbv_step_matched_pairs_ms_5m"] = med2 * 1e3
    avail_m = np.ones(len(P), bool)
    avail_m[:5] = False

    def step_matched():
        u._kept = None                  # each repeat a new step (gains, then pairs reusing its terms)
        g = u.gains(obs)
        return u.pair_gains(obs, shortlist(g, _potential(imap, obs), avail_m, 6))
    med, lo, hi = timed(step_matched, repeats)
    firsts = shortlist(u.gains(obs), _potential(imap, obs), avail_m, 6)
    u._set_gain(obs, [firsts[0], 9])    # warm-up
    t0 = time.perf_counter()
    for k in range(5):                  # straightforward: commit each pair on a copy, measure
        u._set_gain(obs, [firsts[0], k + 10])
    tn = (time.perf_counter() - t0) / 5 * 6 * 100
    print(fmt("NBV step, matched Fisher with lookahead 6, 100 candidates, 5 m", med, lo, hi)
          + f"; commit-on-a-copy per pair {tn * 1e3:.0f} ms -> x{tn / med:.1f}")
    results["nbv_step_matched_lookahead6_ms_5m"] = med * 1e3
    results["nbv_step_matched_lookahead6_ratio_vs_naive"] = tn / med
    imap.add_observed(obs, [0, 1, 2, 3, 4])
    avail = np.ones(len(P), bool)
    avail[:5] = False

    def step():
        g = imap.gains_observed(obs)
        firsts = shortlist(g, _potential(imap, obs), avail, 6)
        return imap.pair_gains_observed(obs, firsts)
    med, lo, hi = timed(step, repeats)
    firsts = shortlist(imap.gains_observed(obs), _potential(imap, obs), avail, 6)
    imap.gains_arrays(P[[firsts[0], 9]], R[[firsts[0], 9]], np.array([0, 2]))   # warm-up
    t0 = time.perf_counter()
    for k in range(10):                 # straightforward: each pair's gain with its visibility
        imap.gains_arrays(P[[firsts[0], k + 10]], R[[firsts[0], k + 10]], np.array([0, 2]))
    tn = (time.perf_counter() - t0) / 10 * 6 * 100
    print(fmt("NBV step, Fisher with lookahead 6, 100 candidates, 5 m", med, lo, hi)
          + f"; each pair's gain from scratch {tn * 1e3:.0f} ms -> x{tn / med:.1f}")
    results["nbv_step_lookahead6_ms_5m"] = med * 1e3
    results["nbv_step_lookahead6_ratio_vs_naive"] = tn / med


def bench_gains(results, repeats):
    import reference as ref
    t = fv.Terrain.synthetic("valley", resolution=5.0)
    imap = fv.InformationMap(t, fv.PAPER_CAMERA)
    rng = np.random.default_rng(0)
    imap.add(nadir_candidates(t, 40, rng))
    sets = [nadir_candidates(t, 2000, rng) for _ in range(repeats + 1)]
    it = iter(sets)
    med, lo, hi = timed(lambda: imap.gains_arrays(*next(it)), repeats)
    P, R = sets[0]
    t0 = time.perf_counter()
    for k in range(2):
        ref.information(t, fv.PAPER_CAMERA, [fv.Viewpoint(P[k], R[k])])
    tr = (time.perf_counter() - t0) / 2 * 2000
    print(fmt("gains, 2000 new single-view candidates, valley 5 m", med, lo, hi)
          + f"; per-cell oracle (extrapolated) {tr:.0f} s -> x{tr / med:,.0f}")
    results["gains2000_ms_5m"] = med * 1e3
    results["gains2000_ms_5m_ratio_vs_oracle"] = tr / med


def bench_fast_evaluator(results, repeats):
    from fisherview.evaluation import FastEvaluator
    truth = fv.Terrain.synthetic("valley", resolution=1.0)
    ev = FastEvaluator(truth, fv.PAPER_CAMERA)
    rng = np.random.default_rng(1)
    P, R = nadir_candidates(truth, 100, rng)
    ev.reconstruct(P, R)  # warm-up (and z-buffers)
    ev._depth_views = None
    med, lo, hi = timed(lambda: (setattr(ev, "_depth_views", None), ev.evaluate(P, R)), max(2, repeats // 3), 0)
    print(fmt(f"fast evaluator, 100 views, valley 1 m ({len(ev.landmarks) / 1e3:.0f} k landmarks)", med, lo, hi,
              "s"))
    results["fast_eval_100_views_1m_s"] = med


def lawnmower_views(truth, cam, n, agl=100.0, side_overlap=0.75, forward_overlap=0.8, speed=15.0):
    """``n`` nadir views of a lawnmower over the ROI (lanes east-west, image top along the
    lane), with their ground velocities: what a coverage flight gives COLMAP."""
    fw, fh = cam.footprint_m(agl)
    x0, y0, x1, y1 = truth.roi_bounds
    P, R, V = [], [], []
    for lane, y in enumerate(np.arange(y0 + fw / 4, y1, fw * (1 - side_overlap))):
        xs = np.arange(x0, x1 + 1e-9, fh * (1 - forward_overlap))
        d = 1.0 if lane % 2 == 0 else -1.0
        for x in (xs if d > 0 else xs[::-1]):
            p = np.array([x, y, float(truth.height_at(x, y)) + agl])
            P.append(p)
            R.append(fv.Viewpoint.nadir(p, 0.0 if d > 0 else 180.0).world_from_camera)
            V.append([d * speed, 0.0, 0.0])
    return np.array(P[:n]), np.stack(R[:n]), np.array(V[:n])


def colmap_route_times(truth, cam, n):
    """The COLMAP route on an ``n``-image lawnmower over ``truth`` in a temporary folder:
    ``(n, (t0, after render, after SIFT, after matching, after mapping), metrics,
    stats)`` with ``time.perf_counter`` stamps."""
    from fisherview.evaluation.colmap import ColmapPipeline
    P, R, V = lawnmower_views(truth, cam, n)
    n = len(P)
    with tempfile.TemporaryDirectory() as d:
        pipe = ColmapPipeline(Path(d), truth, cam)
        t = [time.perf_counter()]
        pipe.render(P, R, velocities=V)
        t.append(time.perf_counter())
        pipe.extract_features([pipe.name(k) for k in range(n)])
        t.append(time.perf_counter())
        pipe.features_and_matches(P, R)  # priors and spatial matching (features are there)
        t.append(time.perf_counter())
        mets, err, pts, st = pipe.evaluate(P, R, n)
        t.append(time.perf_counter())
    return n, tuple(t), mets, st


def bench_colmap(results):
    """The COLMAP route as the evaluation runs it (estimated poses, GNSS alignment) on a
    100-image lawnmower at half the paper camera's resolution: time per image of each
    stage and of the whole flight."""
    truth = fv.Terrain.synthetic("valley", resolution=1.0)
    cam = fv.PAPER_CAMERA.scaled(0.5)
    n, (t0, t1, t2, t3, t4), mets, st = colmap_route_times(truth, cam, 100)
    total = t4 - t0
    print(f"{'COLMAP route per image, 720 x 540, 100-image lawnmower':58s} render {(t1 - t0) / n:.2f} s, SIFT "
        f"{(t2 - t1) / n:.2f} s, matching {(t3 - t2) / n:.2f} s, mapping + alignment + surface "
        f"{(t4 - t3) / n:.2f} s")
    print(f"{'COLMAP route, whole 100-image flight (target <= 10 min)':58s} {total / 60:10.1f} min  "
        f"({st['n_registered']}/{n} registered, alignment rms {st['align_rms_m'] or float('nan'):.2f} m, "
        f"completeness {mets[0].completeness:.3f} at 1 m)")
    results["colmap_render_s_per_image"] = (t1 - t0) / n
    results["colmap_sift_s_per_image"] = (t2 - t1) / n
    results["colmap_match_s_per_image"] = (t3 - t2) / n
    results["colmap_map_s_per_image"] = (t4 - t3) / n
    results["colmap_100_images_half_res_min"] = total / 60
    results["colmap_100_images_registered"] = st["n_registered"]


def terrain_of_area(area_km2, res):
    from fisherview.terrain import synthetic_height
    side = math.sqrt(area_km2) * 1000.0
    margin = 400.0
    n = int(math.ceil((side + 2 * margin) / res))
    c = (np.arange(n) + 0.5) * res - (side + 2 * margin) / 2
    X, Y = np.meshgrid(c, c)
    Z = synthetic_height("valley", X * 382 / max(side, 382), Y * 412 / max(side, 412))
    roi = (np.abs(X) <= side / 2) & (np.abs(Y) <= side / 2)
    return fv.Terrain(Z, res, 562000.0, 5183000.0, roi, "EPSG:32632")


def bench_scaling(results, out_dir):
    rows = []
    for area in (0.04, 0.16, 1.0, 4.0):
        t = terrain_of_area(area, 5.0)
        t0 = time.perf_counter()
        pl, state, imap = make_planner(5.0, terrain=t)
        setup = time.perf_counter() - t0
        med, _, _ = timed(lambda: cycle(pl, state), 3)
        rows.append(("area_km2", area, med * 1e3, setup))
    for res in (10.0, 5.0, 2.0):
        pl, state, imap = make_planner(res)
        med, _, _ = timed(lambda: cycle(pl, state), 3)
        rows.append(("cell_m", res, med * 1e3, 0.0))
    for depth in (2, 3, 4):
        pl, state, imap = make_planner(5.0, depth=depth)
        med, _, _ = timed(lambda: cycle(pl, state), 2 if depth == 4 else 3)
        rows.append(("depth", depth, med * 1e3, 0.0))
    print("scaling of the planning cycle (paper maneuvers, 5 m unless varied):")
    for kind, v, ms, setup in rows:
        print(f"  {kind:9s} {v:>6g}: cycle {ms:8.1f} ms" + (f", map setup {setup:.2f} s" if setup else ""))
    results["scaling"] = [{"vary": k, "value": v, "cycle_ms": ms, "setup_s": s} for k, v, ms, s in rows]
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
        for ax, kind, label in zip(axes, ("area_km2", "cell_m", "depth"), ("ROI area (km²)", "cell size (m)",
                                                                          "tree depth")):
            pts = [(v, ms) for k, v, ms, _ in rows if k == kind]
            ax.plot(*zip(*pts), "o-")
            ax.set_xlabel(label)
            ax.set_ylabel("cycle (ms)")
            ax.grid(alpha=0.3)
            if kind == "depth":
                ax.set_yscale("log")
        fig.tight_layout()
        fig.savefig(out_dir / "scaling.png", dpi=100)
    except Exception as exc:  # noqa: BLE001 - the plot is a bonus
        print(f"  (no plot: {exc})")


MEM_SCRIPT = r"""
import resource, sys, numpy as np
sys.path.insert(0, sys.argv[1])
from run import terrain_of_area, make_planner, cycle
t = terrain_of_area(4.0, 1.0)
pl, state, imap = make_planner(1.0, terrain=t)
cycle(pl, state)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 / 1024)
"""


def bench_memory(results):
    p = subprocess.run([sys.executable, "-c", MEM_SCRIPT, str(Path(__file__).parent)], capture_output=True, text=True,
                       timeout=3000)
    if p.returncode != 0:
        print(f"memory benchmark failed: {p.stderr.strip().splitlines()[-1] if p.stderr else p.returncode}")
        return
    gib = float(p.stdout.strip().splitlines()[-1])
    print(f"{'peak memory, 2 km x 2 km ROI at 1 m, one planning cycle':58s} {gib:10.2f} GiB (target <= 2 GiB)")
    results["memory_gib_4km2_1m"] = gib


def peak_estimate(results):
    # one cell-view update: ~60 flops of projection/incidence/information + ~70 for the
    # eigenvalue (acos/cos/sqrt counted as ~20 each), scalar double precision
    flops = 130
    try:
        mhz = max(float(l.split(":")[1]) for l in open("/proc/cpuinfo") if l.startswith("cpu MHz"))
    except Exception:  # noqa: BLE001
        mhz = 2500.0
    cores = os.cpu_count() or 2
    for simd, label in ((1, "scalar"), (8, "AVX-512 doubles")):
        peak = cores * mhz * 1e6 * simd * 2 / flops  # 2 = one FMA per cycle
        print(f"  estimated limit ({label}): {cores} cores x {mhz:.0f} MHz x {simd} x 2 flop/cycle / {flops} flop "
              f"= {peak / 1e6:,.0f} M updates/s")
        results[f"peak_updates_per_s_{label.split()[0].lower()}"] = peak


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--json", action="store_true",
                   help="print only the results as JSON on stdout (the progress lines go to stderr)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--quick", action="store_true",
                   help="skip the slow parts (1 m cycle naive, COLMAP, memory, large ROIs)")
    p.add_argument("--out", default=str(ROOT / "bench-output"))
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    stdout = sys.stdout
    with contextlib.redirect_stdout(sys.stderr if a.json else stdout):
        results = run_all(a, out)
    (out / "bench.json").write_text(json.dumps(results, indent=2))
    if a.json:
        print(json.dumps(results, indent=2), file=stdout)
    return 0


def run_all(a, out):
    """Every benchmark; human-readable lines on stdout. Returns the results."""
    import numba
    results = {"numba_threads": numba.get_num_threads()}
    print(f"fisherview bench: {numba.get_num_threads()} numba threads, {os.cpu_count()} cores")
    bench_cycle(results, 5.0, a.repeats)
    bench_cycle(results, 1.0, max(3, a.repeats // 2), naive=not a.quick)
    # survey-fair's active planner: an image every second (the camera's fastest trigger), 10 per segment
    bench_cycle(results, 5.0, a.repeats, key="cycle_ms_5m_1s_images", view_interval_s=1.0)
    # ... with the 15 primitives (turns at R and 2R; `--maneuvers 15`)
    bench_cycle(results, 5.0, a.repeats, key="cycle_ms_5m_1s_images_m15", view_interval_s=1.0, maneuvers="15")
    bench_nbv_step(results, 5.0, a.repeats)
    bench_nbv_step(results, 1.0, max(3, a.repeats // 2))
    bench_nbv_variants(results, a.repeats)
    bench_gains(results, a.repeats)
    bench_fast_evaluator(results, a.repeats)
    if not a.quick:
        bench_colmap(results)
    bench_scaling(results, out)
    if not a.quick:
        bench_memory(results)
    import runpy  # issue 17: a multirotor tour, 200 of 2,000 views over 1 km² (benchmarks/tour_bench.py)
    runpy.run_path(str(Path(__file__).with_name("tour_bench.py")))["bench_tour"](results, 1 if a.quick else 3,
                                                                                 terrain_of_area)
    # issue 18: a regional DEM with a small ROI (benchmarks/big_dem.py)
    runpy.run_path(str(Path(__file__).with_name("big_dem.py")))["bench_big_dem"](results)
    if not a.quick:  # issue 18: a 4 km² ROI, and the judges' scaling with ROI area (~2.5 min)
        runpy.run_path(str(Path(__file__).with_name("large_roi.py")))["bench_large_roi"](results)
    print("cell-view updates per second:")
    print(f"  measured (5 m cycle): {results['cycle_ms_5m_updates_per_s'] / 1e6:,.1f} M/s")
    peak_estimate(results)
    return results


if __name__ == "__main__":
    sys.exit(main())
