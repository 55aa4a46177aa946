"""``make demo``: active and coverage surveys of the built-in valley, side by side."""

from __future__ import annotations

import time
from argparse import Namespace
from pathlib import Path

from .errors import InputError


def _args(planner: str, quick: bool) -> Namespace:
    return Namespace(
        planner=planner, terrain="valley", terrain_seed=0, roi=None, resolution=10.0 if quick else 5.0, seed=0,
        duration=200.0 if quick else 420.0, wind=None, metric="fisher", width=720 if quick else 1440,
        height=540 if quick else 1080, hfov=90.0, sigma_px=1.0, airspeed=15.0, turn_radius=60.0, climb_rate=3.0,
        max_bank=35.0, clearance=30.0, max_agl=400.0, geofence_margin=400.0, depth=2 if quick else 3,
        maneuvers="9", gimbal=False, side_overlap=0.75, forward_overlap=0.80, grid_angle=None, start_agl=100.0,
        start_corner="sw", complete_bound=0.5, complete_fraction=0.99, criterion="E", no_occlusion=False,
        evaluator="fast", emax=[1.0], eval_resolution=2.0 if quick else 1.0)


def run_demo(out: Path, quick: bool = False) -> int:
    from .jobs.survey_job import run_survey, survey_config
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {out}: {exc}") from None
    t0 = time.perf_counter()
    results = {}
    for planner in ("active", "coverage"):
        args = _args(planner, quick)
        cfg = survey_config(args)
        results[planner] = run_survey(cfg, out / planner, overwrite=True, show_progress=True)
    print()
    print(f"valley, {'quick demo' if quick else 'paper setup'}: time to completeness (fast evaluator, e_max 1 m)")
    print(f"{'planner':10} {'images':>7} {'t90 (s)':>8} {'prec@90':>8} {'t95 (s)':>8} {'prec@95':>8} "
          f"{'min clearance (m)':>18}")
    for name, r in results.items():
        f = lambda v, spec: format("-", ">" + spec.split(".")[0]) if v is None else format(v, spec)
        print(f"{name:10} {r['n_images']:7d} {f(r['time_to_90_s'], '8.0f')} {f(r['precision_at_90'], '8.3f')} "
              f"{f(r['time_to_95_s'], '8.0f')} {f(r['precision_at_95'], '8.3f')} {r['min_clearance_m']:18.1f}")
    a, c = results["active"].get("time_to_95_s"), results["coverage"].get("time_to_95_s")
    if a and c:
        print(f"active reaches 95 % completeness {c / a:.1f}x faster than coverage (paper: 3.2x)")
    print(f"pictures: {out}/active/map.png, {out}/coverage/map.png, progress.png, error_map.png "
          f"({time.perf_counter() - t0:.0f} s)")
    return 0
