"""A regional DEM with a small region of interest (issue 18): ``info`` and the survey's
set-up on a generated 10,000 x 10,000 cell DEM at 5 m (50 x 50 km, a tiled, compressed
GeoTIFF of ~300 MB) with a 400 x 400 m (16 ha) ROI.

Targets: ``fisherview info`` <= 5 s and <= 1 GB peak memory; the survey's set-up (all that
``fisherview survey --planner active`` does before its first planning cycle: reading the
window, planning terrain, evaluation truth, information maps, safety checker, planner)
<= 10 s and <= 2 GB. Each is measured in a fresh subprocess (wall time; peak resident
memory from ``getrusage(RUSAGE_CHILDREN)`` of a wrapper whose only child it is), after
one untimed warm-up run (Numba's on-disk cache).

The DEM is generated once, block by block (bounded memory), into the temp folder and
reused: ``python benchmarks/big_dem.py [--json]`` runs this benchmark alone. Human lines
go to stderr, JSON to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

N = 10_000               # cells per side
RES = 5.0                # m
CRS = "EPSG:2056"        # Swiss LV95
X0, Y0_TOP = 2_760_000.0, 1_220_000.0
BLOCK = 512
ROI_M = 400.0
GIB = float(1 << 30)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def dem_height(x, y):
    """Elevation (m) at LV95 coordinates: ridges and valleys of 2-20 km, relief of
    50-500 m, and decimetre noise (so the file compresses like a real DEM)."""
    u, v = (x - X0) / 1000.0, (Y0_TOP - y) / 1000.0
    z = 1500.0 + 600.0 * np.sin(u / 7.3) * np.cos(v / 5.1) + 250.0 * np.sin((u + 2 * v) / 2.3)
    z += 60.0 * np.cos((3 * u - v) / 0.7) + 15.0 * np.sin(u / 0.21) * np.sin(v / 0.17)
    return z


def generate(path: Path) -> Path:
    """Write the DEM block by block (one BLOCK-row strip in memory at a time), atomically."""
    import rasterio
    from rasterio.transform import from_origin

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    rng = np.random.default_rng(18)
    t0 = time.perf_counter()
    profile = dict(driver="GTiff", width=N, height=N, count=1, dtype="float32", crs=CRS,
                   transform=from_origin(X0, Y0_TOP, RES, RES), nodata=-9999.0, tiled=True, blockxsize=BLOCK,
                   blockysize=BLOCK, compress="deflate", zlevel=1, BIGTIFF="IF_SAFER")
    try:
        with rasterio.open(tmp, "w", **profile) as dst:
            xs = X0 + (np.arange(N) + 0.5) * RES
            for r0 in range(0, N, BLOCK):
                r1 = min(N, r0 + BLOCK)
                ys = Y0_TOP - (np.arange(r0, r1) + 0.5) * RES
                X, Y = np.meshgrid(xs, ys)
                z = dem_height(X, Y) + rng.uniform(0.0, 1.0, X.shape)
                dst.write(z.astype(np.float32), 1, window=rasterio.windows.Window(0, r0, N, r1 - r0))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    log(f"generated {path} ({path.stat().st_size / 1e6:.0f} MB) in {time.perf_counter() - t0:.1f} s")
    return path


def inputs(folder: Path | None = None) -> tuple[Path, Path]:
    folder = folder or Path(tempfile.gettempdir()) / "fisherview-bench"
    dem = folder / f"big_dem_{N}.tif"
    if not dem.is_file():
        generate(dem)
    roi = folder / "big_dem_roi.geojson"
    if not roi.is_file():
        from pyproj import Transformer
        tf = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
        cx, cy = X0 + N * RES / 2, Y0_TOP - N * RES / 2
        h = ROI_M / 2
        ring = [list(tf.transform(cx + dx, cy + dy)) for dx, dy in ((-h, -h), (h, -h), (h, h), (-h, h), (-h, -h))]
        roi.write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    return dem, roi


#: what ``fisherview survey --planner active`` builds before its first cycle, through the
#: library (defaults of the survey: 5 m cells, 1 m evaluation grid, paper camera)
SETUP = r"""
import sys, json
from fisherview import PAPER_CAMERA, InformationMap
from fisherview.scenario import terrain_from_config, truth_terrain, check_budget
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.utilities import make_utility
from fisherview.planners.active import ActivePlanner, ActivePlannerConfig
from fisherview.vehicle import FixedWing
from fisherview.evaluation import FastEvaluator, FastEvaluatorConfig
cfg = {"terrain": sys.argv[1], "roi": sys.argv[2], "resolution": 5.0, "terrain_seed": 0,
       "safety": {"clearance_m": 30.0, "max_agl_m": 400.0, "geofence_margin_m": 400.0},
       "evaluation": {"evaluator": "fast", "resolution": 1.0, "landmarks_per_cell": 2}}
estimate = check_budget(cfg)
terrain = terrain_from_config(cfg)
imap = InformationMap(terrain, PAPER_CAMERA, "E", 1.0, 30.0, True)
safety = SafetyChecker(terrain, SafetyLimits(**cfg["safety"]))
planner = ActivePlanner(make_utility("fisher", imap, 0), FixedWing(), safety, ActivePlannerConfig())
replay = InformationMap(terrain, PAPER_CAMERA, "E", 1.0, 30.0, True)
truth = truth_terrain(cfg)
evaluator = FastEvaluator(truth, PAPER_CAMERA, FastEvaluatorConfig(seed=0, landmarks_per_cell=2))
print(json.dumps({"grid": list(terrain.shape), "truth_grid": list(truth.shape), "estimate_bytes": estimate,
                  "window": terrain.source_window.to_dict()}))
"""

#: runs argv[1:] as its only child; prints wall seconds and the child's peak RSS (bytes)
WRAP = r"""
import resource, subprocess, sys, time, json
t0 = time.perf_counter()
p = subprocess.run(sys.argv[1:], capture_output=True, text=True)
dt = time.perf_counter() - t0
rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
print(json.dumps({"s": dt, "peak": rss, "rc": p.returncode, "stdout": p.stdout, "stderr": p.stderr[-2000:]}))
"""


def measured(args: list[str]) -> dict:
    p = subprocess.run([sys.executable, "-c", WRAP, *args], capture_output=True, text=True, timeout=1800)
    if p.returncode != 0:
        raise RuntimeError(p.stderr.strip()[-500:])
    r = json.loads(p.stdout)
    if r["rc"] != 0:
        raise RuntimeError(f"{' '.join(args[:4])} ...: exit {r['rc']}: {r['stderr'].strip()}")
    return r


def bench_big_dem(results: dict, folder: Path | None = None) -> dict:
    """Add ``big_dem_*`` keys to ``results`` (seconds, GiB); human lines on stderr."""
    dem, roi = inputs(folder)
    cli = [sys.executable, "-m", "fisherview.cli"]
    setup = [sys.executable, "-c", SETUP, str(dem), str(roi)]
    measured(setup)  # warm-up: Numba's cache, the file in the page cache
    cases = [("info", cli + ["info", str(dem)], 5.0, 1.0),
             ("info_roi", cli + ["info", str(dem), "--roi", str(roi)], 5.0, 1.0),
             ("setup", setup, 10.0, 2.0)]
    size_mb = dem.stat().st_size / 1e6
    log(f"big DEM: {N} x {N} cells at {RES:g} m ({size_mb:.0f} MB, tiled, deflate), ROI {ROI_M:g} x {ROI_M:g} m")
    results["big_dem_file_mb"] = round(size_mb, 1)
    for key, args, t_max, gb_max in cases:
        r = measured(args)
        s, gib = r["s"], r["peak"] / GIB
        results[f"big_dem_{key}_s"] = round(s, 3)
        results[f"big_dem_{key}_peak_gib"] = round(gib, 3)
        gb = r["peak"] / 1e9
        ok = "ok" if s <= t_max and gb <= gb_max else "OVER TARGET"
        label = {"info": "fisherview info DEM", "info_roi": "fisherview info DEM --roi ROI",
                 "setup": "survey set-up (active, 5 m, truth 1 m)"}[key]
        log(f"  {label:42s} {s:6.2f} s  peak {gib:5.2f} GiB ({gb:.2f} GB)  target <= {t_max:g} s, "
            f"<= {gb_max:g} GB: {ok}")
        if key == "info_roi":
            win = [ln for ln in r["stdout"].splitlines() if ln.startswith("window:")]
            if win:
                log(f"    {win[0]}")
        if key == "setup":
            d = json.loads(r["stdout"].strip().splitlines()[-1])
            est = d["estimate_bytes"] / GIB
            results["big_dem_setup_estimate_gib"] = round(est, 3)
            results["big_dem_setup_grid"] = d["grid"]
            results["big_dem_setup_truth_grid"] = d["truth_grid"]
            log(f"    planning grid {d['grid'][1]} x {d['grid'][0]} cells, truth {d['truth_grid'][1]} x "
                f"{d['truth_grid'][0]}; memory estimate before reading {est:.2f} GiB (measured {gib:.2f})")
    return results


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    p.add_argument("--folder", default=None, help="where the DEM is generated (default: the temp folder)")
    a = p.parse_args(argv)
    results = bench_big_dem({}, Path(a.folder) if a.folder else None)
    if a.json:
        print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
