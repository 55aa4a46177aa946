"""The ``fisherview`` command line: parses options and calls the library.

Every :class:`~fisherview.errors.InputError` becomes one ``error: ...`` line on stderr
and exit code 2, with nothing half-written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import InputError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: same one-line contract
        raise InputError(f"{self.prog}: {message}")


def cmd_info(args):
    from .io.geotiff import dem_info
    d = dem_info(args.dem, roi=args.roi, resolution=args.resolution)
    (xmin, ymin, xmax, ymax), (zlo, zhi), (nx, ny) = d["bounds"], d["elevation"], d["size"]
    lines = [
        f"file:           {args.dem}",
        f"source CRS:     {d['source_crs']}",
        f"working CRS:    {d['crs']}" + ("" if d["crs"] == d["source_crs"] else "  (reprojected: the DEM is not in metres)"),
        f"size:           {nx} x {ny} cells",
        f"resolution:     {d['resolution']:g} m",
        f"bounds:         x {xmin:.1f} .. {xmax:.1f}, y {ymin:.1f} .. {ymax:.1f} (m)",
        f"elevation:      {zlo:.1f} .. {zhi:.1f} m",
        f"valid cells:    {d['valid_cells']} of {d['cells']}",
    ]
    if d.get("window") is not None:
        lines.append(f"window:         {d['window'].describe()}: ROI + {d['window_margin_m']:g} m")
    lines.append(f"ROI area:       {d['roi_area_m2'] / 1e4:.2f} ha ({d['roi_cells']} cells)")
    print("\n".join(lines))
    return 0


def cmd_demo(args):
    from .demo import run_demo
    return run_demo(Path(args.out), quick=args.quick)


def _add_scenario(s, default_terrain="valley"):
    s.add_argument("--terrain", default=default_terrain,
                   help="valley | slope | flat | path to a DEM GeoTIFF (default %(default)s)")
    s.add_argument("--roi", default=None, help="GeoJSON (WGS84) or KML polygon of the region of interest")
    s.add_argument("--resolution", type=float, default=5.0, help="planning cell size, metres (default 5)")
    s.add_argument("--terrain-seed", type=int, default=0, help="relief of the built-in terrains (default 0)")
    s.add_argument("--origin", default=None,
                   help="georeference of a built-in terrain: CRS,X,Y of its south-west corner "
                        "(default EPSG:32632,562000,5183000 near Davos)")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument("--width", type=int, default=1440, help="image width, px (default 1440)")
    s.add_argument("--height", type=int, default=1080, help="image height, px (default 1080)")
    s.add_argument("--hfov", type=float, default=90.0, help="horizontal field of view, degrees (default 90)")
    s.add_argument("--sigma-px", type=float, default=1.0, help="bearing noise, pixels (default 1)")
    s.add_argument("--camera", default=None, help="camera preset (see 'fisherview cameras'); overrides the size/FOV")
    s.add_argument("--criterion", default="E", choices=["E", "diag", "A", "D"], help="bound criterion (default E)")
    s.add_argument("--no-occlusion", action="store_true", help="ignore terrain occlusion (the paper's model)")
    s.add_argument("--evaluator", default="fast", choices=["fast", "none"], help="progress evaluator")
    s.add_argument("--emax", type=float, nargs="+", default=[1.0], help="error thresholds, metres (default 1)")
    s.add_argument("--eval-resolution", type=float, default=1.0, help="evaluation grid, metres (default 1)")
    s.add_argument("--out", required=True, help="run folder")
    s.add_argument("--overwrite", action="store_true", help="replace another run in --out")
    s.add_argument("--quiet", action="store_true", help="no progress bar")


def _apply_camera_preset(args):
    if getattr(args, "camera", None):
        from .presets import camera_from_preset
        cam = camera_from_preset(args.camera, args.sigma_px)
        args.width, args.height, args.hfov = cam.width, cam.height, cam.hfov_deg


def cmd_cameras(args):
    from .presets import camera_from_preset, camera_presets
    print(f"{'preset':22} {'pixels':>12} {'hfov':>7} {'vfov':>7} {'GSD@' + format(args.agl, 'g') + ' m':>12}  description")
    for name, p in camera_presets().items():
        c = camera_from_preset(name)
        print(f"{name:22} {c.width:>5} x {c.height:<5} {c.hfov_deg:6.1f}° {c.vfov_deg:6.1f}° "
              f"{c.gsd_m(args.agl) * 100:9.2f} cm  {p.get('description', '')}")
    return 0


def cmd_nbv(args):
    _apply_camera_preset(args)
    import warnings
    from .jobs.nbv_job import nbv_config, run_nbv
    cfg = nbv_config(args)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run_nbv(cfg, Path(args.out), args.overwrite, show_progress=not args.quiet)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    rows = res["rows"]
    last = rows[-1]
    print(f"{res['status']}: {len(rows)} views selected by {cfg['metric']} -> {args.out}")
    print(f"uncertainty {float(last['uncertainty']):.3f} m, seen by 2+ views {float(last['observed']):.1%}"
          + (f", precision {float(last['precision']):.3f}, completeness {float(last['completeness']):.3f}"
             if last.get("precision") not in (None, "") else ""))
    return 0


def cmd_survey(args):
    _apply_camera_preset(args)
    from .jobs.survey_job import run_survey, survey_config
    cfg = survey_config(args)
    res = run_survey(cfg, Path(args.out), args.overwrite, show_progress=not args.quiet)
    print(f"{res['status']}: {cfg['planner']} survey, {res['n_images']} images in {res['flight_time_s']:.0f} s "
          f"-> {args.out}")
    t95 = res.get("time_to_95_s")
    print(f"time to 90% completeness: {res.get('time_to_90_s')}, to 95%: {t95}; "
          f"min clearance {res['min_clearance_m']:.1f} m, violations {res['clearance_violations']}")
    return 0


def cmd_evaluate(args):
    from .jobs.evaluate_job import run_evaluate
    res = run_evaluate(Path(args.run_dir), args.evaluator, args.every, args.max_images, args.image_scale,
                       tuple(args.emax), show_progress=not args.quiet)
    last = [r for r in res["rows"] if r["n_images"] == res["rows"][-1]["n_images"]]
    for r in last:
        print(f"{args.evaluator}: {r['n_images']} images, e_max {r['e_max']:g} m: precision {r['precision']:.3f}, "
              f"completeness {r['completeness']:.3f}")
    print(f"wrote {args.run_dir}/eval_{args.evaluator}.csv")
    return 0


def cmd_render(args):
    from .jobs.evaluate_job import run_render
    n = run_render(Path(args.run_dir), args.image_scale, args.max_images, show_progress=not args.quiet)
    print(f"rendered {n} new image(s) into {args.run_dir}/colmap/scale{args.image_scale:g}/images")
    return 0


def cmd_validate(args):
    from .jobs.evaluate_job import run_validate
    r = run_validate(Path(args.run_dir), args.evaluator, args.complete_bound, args.emax, show_progress=not args.quiet)
    print(f"{args.evaluator}: Spearman correlation of bound and RMS error over {r['n_cells']} cells: "
          f"{r['spearman']:.3f}")
    print(f"cells the bound calls complete (< {args.complete_bound:g} m) reconstructed within {args.emax:g} m: "
          f"{r['complete_fraction_reconstructed']:.1%}")
    for c in r["calibration"]:
        print(f"  bound {c['bound_lo']:.3f}-{c['bound_hi']:.3f} m -> RMS error {c['rms_error']:.3f} m "
              f"({c['cells']} cells)")
    return 0


def cmd_export(args):
    from .io.exports import export_run
    home = None
    if args.home:
        try:
            lat, lon = (float(v) for v in args.home.split(","))
        except ValueError:
            raise InputError(f"--home takes LAT,LON in degrees, got {args.home!r}") from None
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise InputError(f"--home {args.home} is not a latitude,longitude")
        home = (lat, lon)
    out = export_run(Path(args.run_dir), args.format, Path(args.out), home=home)
    print(f"wrote {out}")
    return 0


def cmd_bench(args):
    import runpy
    here = Path(__file__).resolve().parents[2] / "benchmarks" / "run.py"
    if not here.is_file():
        raise InputError("the benchmarks are part of the source tree (benchmarks/run.py); run from a checkout")
    mod = runpy.run_path(str(here))
    return mod["main"]((["--json"] if args.json else []) + (["--quick"] if args.quick else []))


def cmd_experiment(args):
    from .jobs.experiment_job import run_experiment
    terrains = args.terrain if args.terrain else None
    res = run_experiment(args.kind, args.preset, Path(args.out), args.seeds, terrains, args.scheduler, args.workers,
                         show_progress=not args.quiet)
    print(res["table"])
    return 0


def cmd_report(args):
    from .report import build_report
    out = build_report(Path(args.dir))
    print(f"wrote {out}")
    return 0


def build_parser():
    p = _Parser(prog="fisherview", description="Fisher-information based planning for aerial photogrammetry.")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("info", help="describe a DEM (CRS, size, resolution, bounds, ROI area)")
    s.add_argument("dem", help="DEM GeoTIFF")
    s.add_argument("--roi", default=None, help="GeoJSON (WGS84) or KML polygon")
    s.add_argument("--resolution", type=float, default=None, help="resample to this cell size (m)")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("nbv", help="next-best-view study: greedy selection from random candidates (paper Sec. IX)")
    _add_scenario(s)
    s.add_argument("--metric", default="fisher", help="fisher | spherical | exploration | geometric | random")
    s.add_argument("--candidates", type=int, default=100, help="candidate views (default 100)")
    s.add_argument("--select", type=int, default=50, help="views to select (default 50)")
    s.add_argument("--eval-every", type=int, default=5, help="evaluate every N views (default 5)")
    s.set_defaults(func=cmd_nbv)

    s = sub.add_parser("survey", help="simulated closed-loop survey flight, active or coverage (paper Sec. X)")
    _add_scenario(s)
    s.add_argument("--planner", default="active", help="active | coverage")
    s.add_argument("--metric", default="fisher", help="utility of the active planner (default fisher)")
    s.add_argument("--duration", type=float, default=400.0, help="time budget, s (default 400)")
    s.add_argument("--wind", default=None, help="SPEED[,DIR_DEG]: m/s and where it blows from (deg from north)")
    s.add_argument("--airspeed", type=float, default=15.0, help="m/s (default 15)")
    s.add_argument("--turn-radius", type=float, default=60.0, help="minimum turn radius, m (default 60)")
    s.add_argument("--climb-rate", type=float, default=3.0, help="m/s (default 3)")
    s.add_argument("--max-bank", type=float, default=35.0, help="bank limit, degrees (default 35)")
    s.add_argument("--clearance", type=float, default=30.0, help="minimum terrain clearance, m (default 30)")
    s.add_argument("--max-agl", type=float, default=400.0, help="maximum height above ground, m (default 400)")
    s.add_argument("--geofence-margin", type=float, default=400.0, help="geofence = ROI + margin, m (default 400)")
    s.add_argument("--depth", type=int, default=3, help="planning depth, segments (default 3)")
    s.add_argument("--maneuvers", default="9", choices=["9", "7", "5"], help="primitive set (default 9)")
    s.add_argument("--gimbal", action="store_true", help="keep the camera nadir")
    s.add_argument("--side-overlap", type=float, default=0.75)
    s.add_argument("--forward-overlap", type=float, default=0.80)
    s.add_argument("--grid-angle", type=float, default=None, help="coverage lane direction, degrees from east")
    s.add_argument("--start-agl", type=float, default=100.0)
    s.add_argument("--start-corner", default="sw", choices=["sw", "se", "ne", "nw"])
    s.add_argument("--complete-bound", type=float, default=0.5, help="stop when this bound (m) ...")
    s.add_argument("--complete-fraction", type=float, default=0.98, help="... covers this ROI fraction")
    s.set_defaults(func=cmd_survey)

    s = sub.add_parser("evaluate", help="judge a run's views: fast simulator or COLMAP on rendered images")
    s.add_argument("run_dir")
    s.add_argument("--evaluator", default="fast", choices=["fast", "colmap"])
    s.add_argument("--every", type=int, default=10, help="evaluate every N images (default 10)")
    s.add_argument("--max-images", type=int, default=None)
    s.add_argument("--image-scale", type=float, default=1.0, help="render at this fraction of the resolution")
    s.add_argument("--emax", type=float, nargs="+", default=[1.0])
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_evaluate)

    s = sub.add_parser("render", help="render a run's images (for COLMAP or inspection)")
    s.add_argument("run_dir")
    s.add_argument("--image-scale", type=float, default=1.0)
    s.add_argument("--max-images", type=int, default=None)
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_render)

    s = sub.add_parser("validate", help="does the predicted bound match the evaluator's error? (the paper's claim)")
    s.add_argument("run_dir")
    s.add_argument("--evaluator", default="fast", choices=["fast", "colmap"])
    s.add_argument("--complete-bound", type=float, default=0.5)
    s.add_argument("--emax", type=float, default=1.0)
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_validate)

    s = sub.add_parser("export", help="mission / model / map exports: qgc-plan wpl kml geojson csv colmap geotiff")
    s.add_argument("run_dir")
    s.add_argument("--format", required=True, help="qgc-plan | wpl | kml | geojson | csv | colmap | geotiff")
    s.add_argument("--out", required=True, help="file (folder for colmap and geotiff)")
    s.add_argument("--home", default=None, help="launch point LAT,LON (default: under the start of the path)")
    s.set_defaults(func=cmd_export)

    s = sub.add_parser("cameras", help="list the bundled camera presets with their ground sampling distance")
    s.add_argument("--agl", type=float, default=100.0, help="height above ground for the GSD, m (default 100)")
    s.set_defaults(func=cmd_cameras)

    s = sub.add_parser("bench", help="speed benchmarks (same as make bench)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--quick", action="store_true")
    s.set_defaults(func=cmd_bench)

    s = sub.add_parser("experiment", help="reproduce the paper's studies as a resumable Dask sweep")
    s.add_argument("kind", help="nbv | resolution | survey | timing")
    s.add_argument("--preset", default="paper", help="paper | quick (data/presets.yaml)")
    s.add_argument("--terrain", nargs="+", default=None, help="override the preset's terrains")
    s.add_argument("--seeds", type=int, default=None, help="override the number of seeds")
    s.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    s.add_argument("--workers", type=int, default=None, help="local worker processes (default: cores)")
    s.add_argument("--out", required=True)
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_experiment)

    s = sub.add_parser("report", help="one self-contained interactive HTML page of a run or experiment folder")
    s.add_argument("dir")
    s.set_defaults(func=cmd_report)

    s = sub.add_parser("demo", help="the main job on the built-in valley, pictures in OUT")
    s.add_argument("--out", default="demo-output")
    s.add_argument("--quick", action="store_true", help="small sizes (CI)")
    s.set_defaults(func=cmd_demo)
    return p


_INTERRUPTED = []


def _sigterm_as_interrupt():
    import signal

    def handler(signum, frame):
        _INTERRUPTED.append(signum)
        raise KeyboardInterrupt
    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        pass


def main(argv=None) -> int:
    _sigterm_as_interrupt()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except InputError as exc:
        msg = " ".join(str(exc).split())
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted; finished files are complete, rerun the same command to resume", file=sys.stderr)
        return 130
    except Exception:
        # an interrupt that arrived inside a library (e.g. while Numba compiles) may come
        # back wrapped in another exception: it is still an interruption, not a crash
        if _INTERRUPTED:
            print("error: interrupted; finished files are complete, rerun the same command to resume",
                  file=sys.stderr)
            return 130
        raise
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
