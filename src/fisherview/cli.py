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


def _add_scenario(s, cls):
    from .cli_options import SCENARIO, add_options
    add_options(s, cls, SCENARIO)
    s.add_argument("--camera", default=None, help="camera preset (see 'fisherview cameras'); overrides the size/FOV")
    s.add_argument("--out", required=True, help="run folder")
    s.add_argument("--overwrite", action="store_true", help="replace another run in --out")
    s.add_argument("--quiet", action="store_true", help="no progress bar")


def cmd_cameras(args):
    from .presets import camera_from_preset, camera_presets
    print(f"{'preset':22} {'pixels':>12} {'hfov':>7} {'vfov':>7} {'GSD@' + format(args.agl, 'g') + ' m':>12}  description")
    for name, p in camera_presets().items():
        c = camera_from_preset(name)
        print(f"{name:22} {c.width:>5} x {c.height:<5} {c.hfov_deg:6.1f}° {c.vfov_deg:6.1f}° "
              f"{c.gsd_m(args.agl) * 100:9.2f} cm  {p.get('description', '')}")
    return 0


def cmd_nbv(args):
    import warnings

    from .cli_options import NBV, SCENARIO, config_from_args
    from .config import NBVConfig
    from .io.runs import read_csv
    from .jobs.nbv_job import nbv_is_complete, run_nbv
    cfg = config_from_args(NBVConfig, args, SCENARIO + NBV)
    out = Path(args.out)
    complete = nbv_is_complete(cfg, out)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # libraries' deprecation notices (rasterio's Affine products) are for developers
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        run_nbv(cfg, out, args.overwrite, show_progress=not args.quiet)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    rows = read_csv(out / "progress.csv")
    last = rows[-1]
    print(f"{'complete' if complete else 'done'}: {len(rows)} views selected by {cfg.metric} -> {args.out}")
    print(f"uncertainty {float(last['uncertainty']):.3f} m, seen by 2+ views {float(last['observed']):.1%}"
          + (f", precision {float(last['precision']):.3f}, completeness {float(last['completeness']):.3f}"
             if last.get("precision") not in (None, "") else ""))
    return 0


def cmd_survey(args):
    import json

    from .cli_options import SCENARIO, SURVEY, survey_config_from_args
    from .jobs.survey_job import run_survey, survey_is_complete
    cfg = survey_config_from_args(args, SCENARIO + SURVEY)
    out = Path(args.out)
    complete = survey_is_complete(cfg, out)
    res = json.loads((run_survey(cfg, out, args.overwrite, show_progress=not args.quiet) / "summary.json").read_text())
    print(f"{'complete' if complete else 'done'}: {cfg.planner} survey, {res['n_images']} images in "
          f"{res['flight_time_s']:.0f} s -> {args.out}")
    t95 = res.get("time_to_95_s")
    print(f"time to 90% completeness: {res.get('time_to_90_s')}, to 95%: {t95}; "
          f"min clearance {res['min_clearance_m']:.1f} m, violations {res['clearance_violations']}")
    if res["clearance_violations"]:
        print(f"warning: the simulated flight went below the terrain clearance {cfg.safety.clearance_m:g} m "
              f"({res['clearance_violations']} trajectory samples, lowest {res['min_clearance_m']:.1f} m "
              "above ground): do not fly this plan as it is", file=sys.stderr)
    return 0


def cmd_evaluate(args):
    from .cli_options import EVALUATE, config_from_args
    from .config import EvaluateConfig
    from .io.runs import read_csv
    from .jobs.evaluate_job import run_evaluate
    cfg = config_from_args(EvaluateConfig, args, EVALUATE)
    run_dir = run_evaluate(cfg, Path(args.run_dir), show_progress=not args.quiet)
    rows = read_csv(run_dir / f"eval_{cfg.evaluator}.csv")
    last = [r for r in rows if r["n_images"] == rows[-1]["n_images"]]
    for r in last:
        print(f"{cfg.evaluator}: {r['n_images']} images, e_max {float(r['e_max']):g} m: precision "
              f"{float(r['precision']):.3f}, completeness {float(r['completeness']):.3f}")
    print(f"wrote {args.run_dir}/eval_{cfg.evaluator}.csv")
    return 0


def cmd_render(args):
    from .jobs.evaluate_job import run_render
    n = run_render(Path(args.run_dir), args.image_scale, args.max_images, show_progress=not args.quiet)
    print(f"rendered {n} new image(s) into {args.run_dir}/colmap/scale{args.image_scale:g}/images")
    return 0


def cmd_validate(args):
    import json

    from .cli_options import VALIDATE, config_from_args
    from .config import ValidateConfig
    from .jobs.evaluate_job import run_validate, validate_suffix
    cfg = config_from_args(ValidateConfig, args, VALIDATE)
    run_dir = run_validate(cfg, Path(args.run_dir), show_progress=not args.quiet)
    r = json.loads((run_dir / f"validate_{cfg.evaluator}{validate_suffix(cfg)}.json").read_text())
    print(f"{cfg.evaluator}, first {r['n_images']} images: Spearman correlation of bound and RMS error over "
          f"{r['n_cells']} cells: "
          f"{r['spearman']:.3f} (if every error were as the bound says: {r['spearman_ideal']:.3f})")
    print(f"cells the bound calls complete (< {cfg.complete_bound:g} m) reconstructed within {cfg.e_max:g} m: "
          f"{r['complete_fraction_reconstructed']:.1%}")
    for c in r["calibration"]:
        print(f"  bound {c['bound_lo']:.3f}-{c['bound_hi']:.3f} m -> RMS error {c['rms_error']:.3f} m "
              f"({c['cells']} cells)")
    return 0


def cmd_export(args):
    from .io.tour_export import is_tour_run
    if is_tour_run(args.run_dir):      # multirotor tours: dji-wpml | litchi | qgc-plan, one file per battery
        from .cli_tour import export_tour_run
        return export_tour_run(args)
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
    out = export_run(Path(args.run_dir), args.format, Path(args.out), home=home, overwrite=args.overwrite)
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
    from .cli_options import EXPERIMENT, config_from_args
    from .config import ExperimentConfig, merge
    from .jobs.experiment_job import run_experiment
    cfg = config_from_args(ExperimentConfig, args, EXPERIMENT, base=merge(ExperimentConfig(), {"kind": args.kind}))
    out = run_experiment(cfg, Path(args.out), show_progress=not args.quiet)
    print((out / f"{cfg.kind.replace('-', '_')}_summary.md").read_text())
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

    from .cli_options import EVALUATE, EXPERIMENT, NBV, SURVEY, VALIDATE, add_options
    from .config import EvaluateConfig, ExperimentConfig, NBVConfig, SurveyConfig, ValidateConfig
    s = sub.add_parser("nbv", help="next-best-view study: greedy selection from random candidates (paper Sec. IX)")
    _add_scenario(s, NBVConfig)
    add_options(s, NBVConfig, NBV)
    s.set_defaults(func=cmd_nbv)

    s = sub.add_parser("survey", help="simulated closed-loop survey flight, active or coverage (paper Sec. X)")
    _add_scenario(s, SurveyConfig)
    add_options(s, SurveyConfig, SURVEY)
    s.set_defaults(func=cmd_survey)

    s = sub.add_parser("evaluate", help="judge a run's views: fast simulator or COLMAP on rendered images")
    s.add_argument("run_dir")
    add_options(s, EvaluateConfig, EVALUATE)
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
    add_options(s, ValidateConfig, VALIDATE)
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_validate)

    s = sub.add_parser("export", help="mission / model / map exports: qgc-plan wpl kml geojson csv colmap geotiff; "
                                      "tours: dji-wpml litchi qgc-plan (a folder, one file per battery)")
    s.add_argument("run_dir")
    s.add_argument("--format", required=True, help="qgc-plan | wpl | kml | geojson | csv | colmap | geotiff; "
                                                  "a tour: dji-wpml | litchi | qgc-plan")
    s.add_argument("--out", required=True, help="file (folder for colmap and geotiff)")
    s.add_argument("--home", default=None, help="launch point LAT,LON (default: under the start of the path)")
    s.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out folder that is not a previous export of this format")
    from .cli_tour import add_tour_export_options, add_tour_parser
    add_tour_export_options(s)
    s.set_defaults(func=cmd_export)

    add_tour_parser(sub)

    s = sub.add_parser("cameras", help="list the bundled camera presets with their ground sampling distance")
    s.add_argument("--agl", type=float, default=100.0, help="height above ground for the GSD, m (default 100)")
    s.set_defaults(func=cmd_cameras)

    s = sub.add_parser("bench", help="speed benchmarks (same as make bench)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--quick", action="store_true")
    s.set_defaults(func=cmd_bench)

    s = sub.add_parser("experiment", help="reproduce the paper's studies as a resumable Dask sweep")
    s.add_argument("kind", help="nbv | resolution | survey | timing | survey-fair")
    add_options(s, ExperimentConfig, EXPERIMENT)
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
