"""Large regions of interest (issue 18): a 4 km² ROI (2 km x 2 km) planned, flown and
judged at 1 m, and the scaling of the fast judge and of the COLMAP route with ROI area.

* **4 km² survey**: ``fisherview survey`` (active planner, 5 m planning cells, 120 s of
  flight = 12 planning cycles, the fast evaluator at 1 m every 10 images) on a generated
  DEM GeoTIFF at 1 m (the valley stretched to 2 km, ``run.terrain_of_area``) with a
  2 x 2 km ROI, in a fresh subprocess: wall time and peak resident memory
  (``getrusage(RUSAGE_CHILDREN)`` of a wrapper whose only child it is) against the memory
  ``check_budget`` estimated (and the wall time ``budget.survey_time`` estimated).
  (120 s, not 60 s: a budget below 1/60 of the lawnmower's ~5,600 s is refused.)
* **Fast judge vs area**: the same 100 random nadir views at 1 m over 0.16, 1 and 4 km².
* **COLMAP route vs area**: a 20-image lawnmower at half resolution (720 x 540) over 0.16,
  1 and 4 km²: the cost per image (the render's grows with the terrain mesh).

``python benchmarks/large_roi.py [--json]`` runs it alone (human lines on stdout).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
GIB = float(1 << 30)
CRS = "EPSG:32632"
X0, Y0 = 562000.0, 5183000.0    # south-west corner of the generated DEM
MARGIN = 600.0                  # DEM beyond the ROI (the geofence's 400 m + the 160 m line of sight)


def write_dem(folder: Path, area_km2: float = 4.0, res: float = 1.0) -> tuple[Path, Path]:
    """A DEM GeoTIFF at ``res`` (the valley of ``run.terrain_of_area`` stretched to the
    ROI's side) and the ROI as GeoJSON (WGS84), written block by block."""
    import rasterio
    from pyproj import Transformer
    from rasterio.transform import from_origin
    from fisherview.terrain import synthetic_height
    side = math.sqrt(area_km2) * 1000.0
    total = side + 2 * MARGIN
    n = int(math.ceil(total / res))
    dem, roi = folder / f"large_roi_{area_km2:g}km2.tif", folder / f"large_roi_{area_km2:g}km2.geojson"
    c = (np.arange(n) + 0.5) * res - total / 2
    with rasterio.open(dem, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32", crs=CRS,
                       transform=from_origin(X0, Y0 + n * res, res, res), tiled=True, blockxsize=512,
                       blockysize=512, compress="deflate", zlevel=1) as dst:
        for r0 in range(0, n, 512):
            r1 = min(n, r0 + 512)
            yc = c[::-1][r0:r1]              # north-up rows
            X, Y = np.meshgrid(c, yc)
            Z = synthetic_height("valley", X * 382 / max(side, 382), Y * 412 / max(side, 412))
            dst.write(Z.astype(np.float32), 1, window=rasterio.windows.Window(0, r0, n, r1 - r0))
    tf = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    cx, cy, h = X0 + n * res / 2, Y0 + n * res / 2, side / 2
    ring = [list(tf.transform(cx + dx, cy + dy)) for dx, dy in ((-h, -h), (h, -h), (h, h), (-h, h), (-h, -h))]
    roi.write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    return dem, roi


def bench_survey_4km2(results: dict, folder: Path) -> None:
    from big_dem import measured
    from fisherview.config import SurveyConfig
    from fisherview.scenario import check_budget, terrain_from_spec
    from fisherview.jobs.survey_job import survey_time_estimate
    dem, roi = write_dem(folder)
    out = folder / "survey_4km2"
    args = ["survey", "--terrain", str(dem), "--roi", str(roi), "--resolution", "5", "--eval-resolution", "1",
            "--duration", "120", "--quiet", "--overwrite", "--out", str(out)]
    from fisherview.cli_options import SCENARIO, SURVEY, config_from_args
    from fisherview.cli import build_parser
    cfg = config_from_args(SurveyConfig, build_parser().parse_args(args), SCENARIO + SURVEY)
    d = cfg.to_dict()
    est = check_budget(d) / GIB
    t = terrain_from_spec(d["terrain"], d["resolution"], d["roi"],
                          geofence_margin_m=d["safety"]["geofence_margin_m"])
    te = survey_time_estimate(cfg, t, cfg.camera.camera())
    t_est = te.total_s
    del t
    r = measured([sys.executable, "-m", "fisherview.cli", *args])
    s = json.loads((out / "summary.json").read_text())
    gib = r["peak"] / GIB
    print(f"{'4 km² ROI (2 x 2 km): survey, 120 s, 12 cycles at 5 m, fast judge at 1 m':58s} {r['s']:6.1f} s "
          f"(estimated {t_est:.0f} s: planning {te.planning_s:.0f}, evaluation {te.evaluation_s:.0f}), "
          f"peak {gib:.2f} GiB (budget estimate {est:.2f} GiB); "
          f"{s['n_images']} images, completeness {s.get('final_completeness', float('nan')):.3f}")
    results.update({"large_roi_4km2_survey_s": round(r["s"], 2), "large_roi_4km2_survey_estimated_s": round(t_est, 1),
                    "large_roi_4km2_survey_estimated_planning_s": round(te.planning_s, 1),
                    "large_roi_4km2_survey_estimated_evaluation_s": round(te.evaluation_s, 1),
                    "large_roi_4km2_peak_gib": round(gib, 3), "large_roi_4km2_budget_estimate_gib": round(est, 3),
                    "large_roi_4km2_images": s["n_images"],
                    "large_roi_4km2_final_completeness": s.get("final_completeness")})


def bench_fast_judge_area(results: dict) -> None:
    import fisherview as fv
    from fisherview.evaluation import FastEvaluator
    from run import nadir_candidates, terrain_of_area
    rows = []
    for area in (0.16, 1.0, 4.0):
        truth = terrain_of_area(area, 1.0)
        t0 = time.perf_counter()
        ev = FastEvaluator(truth, fv.PAPER_CAMERA)
        setup = time.perf_counter() - t0
        P, R = nadir_candidates(truth, 100, np.random.default_rng(1))
        t0 = time.perf_counter()
        ev.evaluate(P, R)
        dt = time.perf_counter() - t0
        rows.append({"area_km2": area, "eval_s": dt, "setup_s": setup, "landmarks": len(ev.landmarks)})
        print(f"  fast judge, 100 views at 1 m, {area:>4g} km²: {dt:6.2f} s (set-up {setup:.1f} s, "
              f"{len(ev.landmarks) / 1e6:.2f} M landmarks)")
        del ev, truth
    results["large_roi_fast_judge"] = rows


def bench_colmap_area(results: dict) -> None:
    import fisherview as fv
    from run import colmap_route_times, terrain_of_area
    cam = fv.PAPER_CAMERA.scaled(0.5)
    rows = []
    for area in (0.16, 1.0, 4.0):
        truth = terrain_of_area(area, 1.0)
        n, (t0, t1, _, t2, t3), mets, st = colmap_route_times(truth, cam, 20)
        rows.append({"area_km2": area, "n_images": n, "s_per_image": (t3 - t0) / n, "render_s_per_image": (t1 - t0) / n,
                     "features_matching_s_per_image": (t2 - t1) / n, "mapping_s_per_image": (t3 - t2) / n,
                     "registered": st["n_registered"]})
        print(f"  COLMAP route, {n} images (720 x 540), {area:>4g} km²: {(t3 - t0) / n:.2f} s per image (render "
              f"{(t1 - t0) / n:.2f}, SIFT + matching {(t2 - t1) / n:.2f}, mapping + surface {(t3 - t2) / n:.2f}); "
              f"{st['n_registered']}/{n} registered")
        del truth
    results["large_roi_colmap"] = rows


def bench_large_roi(results: dict, folder: Path | None = None) -> dict:
    """Add ``large_roi_*`` keys to ``results``; human lines on stdout."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        print("large ROIs (issue 18):")
        bench_survey_4km2(results, Path(folder or tmp))
    print("scaling with ROI area (planning: see the scaling table above):")
    bench_fast_judge_area(results)
    bench_colmap_area(results)
    results["large_roi_bench_s"] = round(time.perf_counter() - t0, 1)
    print(f"  (large-ROI benchmarks: {results['large_roi_bench_s']:.0f} s)")
    return results


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout (human lines on stderr)")
    a = p.parse_args(argv)
    import contextlib
    out = sys.stdout
    with contextlib.redirect_stdout(sys.stderr if a.json else out):
        results = bench_large_roi({})
    if a.json:
        print(json.dumps(results, indent=2), file=out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
