"""``make demo``: active and coverage surveys of the built-in valley, side by side."""

from __future__ import annotations

import json
import time
from pathlib import Path

from .config import SurveyConfig, merge
from .errors import InputError

#: the demo's departures from the defaults: the paper's set-up, or small sizes (CI); it
#: flies until the budget ends or 99 % of the ROI is below the completeness bound
DEMO = {"complete.fraction": 0.99, "scenario.terrain": "valley"}
PAPER = {"scenario.resolution": 5.0, "duration_s": 420.0, "camera.width": 1440, "camera.height": 1080,
         "active.depth": 3, "evaluation.resolution": 1.0}
QUICK = {"scenario.resolution": 10.0, "duration_s": 200.0, "camera.width": 720, "camera.height": 540,
         "active.depth": 2, "evaluation.resolution": 2.0}


def demo_config(planner: str, quick: bool) -> SurveyConfig:
    """The survey configuration the demo flies with ``planner``."""
    return merge(SurveyConfig(), {**DEMO, **(QUICK if quick else PAPER), "planner": planner})


def run_demo(out: Path, quick: bool = False) -> int:
    from .jobs.survey_job import run_survey
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output folder {out}: {exc}") from None
    t0 = time.perf_counter()
    results = {}
    for planner in ("active", "coverage"):
        run = run_survey(demo_config(planner, quick), out / planner, overwrite=True, show_progress=True)
        results[planner] = json.loads((run / "summary.json").read_text())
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
