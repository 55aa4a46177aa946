"""``fisherview survey``: closed-loop simulated survey flights (paper Sec. X).

The stage is configuration -> simulation (:mod:`fisherview.simulate`, no I/O) -> files.
The active flight is checkpointed after every planning cycle (``checkpoint.npz``), so an
interrupted survey resumes exactly; ``summary.json`` is written last and marks the run
as complete.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from ..config import SurveyConfig
from ..errors import InputError
from ..information import InformationMap
from ..io.runs import FEATURE_WEIGHT_FILE, atomic_write_text, prepare_run_dir, run_is_complete, save_npy, save_npz, \
    write_config, write_csv, write_terrain_source
from ..plausibility import check_roi_larger_than_footprint, check_time_budget, check_wind, lawnmower_estimate
from ..safety import SafetyChecker, SafetyLimits
from ..scenario import check_budget, judged_images, terrain_from_spec
from ..simulate import ActiveFlight, fly_coverage, pose_rows, safe_start, start_state
from ..utilities import SURVEY_UTILITIES, make_utility
from ..vehicle import FixedWing
from .common import announce_long_run, evaluation_columns, feature_prior_weight, make_fast_evaluator, metrics_row, \
    progress

__all__ = ["run_survey", "survey_is_complete", "VIEW_COLUMNS", "TRAJ_COLUMNS"]

VIEW_COLUMNS = ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "agl", "roll_deg", "pitch_deg", "yaw_deg"]
TRAJ_COLUMNS = ["t", "x", "y", "z", "roll", "pitch", "yaw", "agl"]


def survey_is_complete(cfg: SurveyConfig, out: Path) -> bool:
    """Does ``out`` hold a finished survey of exactly this configuration?"""
    return run_is_complete(out, cfg.to_dict(), ["summary.json"])


def _fly_active(cfg: SurveyConfig, terrain, imap, vehicle, safety, wind, checkpoint: Path, show_progress: bool):
    from ..planners.active import ActivePlanner
    utility = make_utility(cfg.metric, imap, cfg.scenario.seed)
    planner = ActivePlanner(utility, vehicle, safety, cfg.active, wind)
    start, moved = safe_start(planner.loiter_is_safe, terrain, cfg.start.corner, cfg.start.agl_m,
                              vehicle.min_turn_radius_m, cfg.start.along_edge)
    if moved:
        where = (f"{cfg.start.corner} corner" if not cfg.start.along_edge
                 else f"start {cfg.start.along_edge:g} along the {cfg.start.corner} corner's edge")
        print(f"note: the {where} leaves no room for a safe loiter; starting {moved:.0f} m inwards", file=sys.stderr)
    flight = ActiveFlight(planner, imap, wind, cfg.duration_s, cfg.complete.bound_m, cfg.complete.fraction, start)
    with progress("active survey", flight.n_cycles, show_progress) as advance:
        if checkpoint.is_file():
            with np.load(checkpoint) as snap:
                flight.restore(snap)
            print(f"note: resuming the interrupted flight at cycle {flight.cycle} (t = {flight.t:.0f} s)",
                  file=sys.stderr)
            advance(flight.cycle)
        while not flight.finished:
            flight.step()
            save_npz(checkpoint, **flight.snapshot())
            advance()
    result = flight.result()
    return result, {"modes": {m: result.modes.count(m) for m in set(result.modes)}}


def _fly_coverage(cfg: SurveyConfig, terrain, camera, imap, vehicle, wind, show_progress: bool):
    from ..planners.coverage import CoverageConfig, plan_coverage
    start = (start_state(terrain, cfg.start.corner, cfg.start.agl_m, cfg.start.along_edge)
             if cfg.coverage.fly_from_start else None)
    ccfg = CoverageConfig(**cfg.coverage.to_dict(), clearance_m=cfg.safety.clearance_m)
    plan = plan_coverage(terrain, camera, vehicle, ccfg,
                         wind_speed=math.hypot(*wind), start=None if start is None else start[[0, 1, 3]],
                         start_z=None if start is None else float(start[2]))
    with progress("coverage survey", int(cfg.duration_s), show_progress) as advance:
        shown = {"t": 0}

        def tick(t, n):
            advance(int(t) - shown["t"])
            shown["t"] = int(t)
        result = fly_coverage(plan, vehicle, imap, wind, cfg.duration_s, on_image=tick)
    return result, {"lanes": plan.n_lanes, "lane_spacing_m": plan.lane_spacing_m,
                    "trigger_spacing_m": plan.trigger_spacing_m, "grid_angle_deg": plan.grid_angle_deg}


def first_reaching(rows, level, key="completeness"):
    """Index of the first row whose ``key`` reaches ``level`` (None: none does)."""
    return next((k for k, r in enumerate(rows) if r.get(key) not in (None, "") and float(r[key]) >= level), None)


def time_to(rows, key, level):
    k = first_reaching(rows, level, key)
    return (None, None) if k is None else (float(rows[k]["time"]), float(rows[k]["precision"]))


def path_length(xyz) -> float:
    """Length (metres) of the flown path (trajectory samples)."""
    return float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))) if len(xyz) > 1 else 0.0


def refine_first(rows, level, evaluate, key="completeness"):
    """The first image count whose ``key`` reaches ``level``, found to one image by
    bisection between the two evaluated marks that bracket it (``rows`` sorted by
    ``n_images``; ``evaluate(n)`` returns the row of the first ``n`` images). Returns the
    rows evaluated on the way; none when no mark reaches the level or the first does.
    It assumes the curve does not dip below the level inside the bracket, which holds
    for the judges' completeness up to their noise (one more image never removes a
    landmark)."""
    hi = first_reaching(rows, level, key)
    if hi is None or hi == 0:
        return []
    lo_n, hi_n = int(rows[hi - 1]["n_images"]), int(rows[hi]["n_images"])
    new = []
    while hi_n - lo_n > 1:
        mid = (lo_n + hi_n) // 2
        r = evaluate(mid)
        new.append(r)
        if float(r[key]) >= level:
            hi_n = mid
        else:
            lo_n = mid
    return new


def _evaluate_progress(cfg, replay, evaluator, P, R, vt, e_max, show_progress):
    """progress.csv's rows: the replayed map and the judge every ``evaluation.every``
    images and at the last, then (with a judge) the first image count of each level of
    ``evaluation.refine`` to one image (:func:`refine_first`; those rows carry only the
    judge's columns). Returns (rows, the judge's error map of the last mark or None)."""
    every = int(cfg.evaluation.every)
    marks = list(range(every, len(P) + 1, every))
    if not marks or marks[-1] != len(P):
        marks.append(len(P))
    rows, done, err = [], 0, None
    with progress("evaluating", len(marks), show_progress and evaluator is not None) as advance:
        for n in marks:
            replay.add((P[done:n], R[done:n]))
            done = n
            row = {"time": float(vt[n - 1]), "n_images": n, "uncertainty": replay.uncertainty(),
                   "observed": replay.fraction_observed(2),
                   "complete_pred": replay.fraction_below(cfg.complete.bound_m)}
            if evaluator is not None:
                r2, err = metrics_row(evaluator, P, R, n, e_max)
                row.update(r2)
            rows.append(row)
            advance()
    if evaluator is not None and cfg.evaluation.refine:
        def judge(n):
            return {"time": float(vt[n - 1]), "n_images": n, **metrics_row(evaluator, P, R, n, e_max)[0]}
        extra = []
        for level in cfg.evaluation.refine:
            extra += refine_first(rows, float(level), judge)
        seen = {r["n_images"] for r in rows}
        rows = sorted(rows + [r for r in extra if r["n_images"] not in seen], key=lambda r: r["n_images"])
    return rows, err


def check_survey(cfg: SurveyConfig, terrain, camera) -> None:
    """The plausibility checks that need the terrain (before any long work)."""
    agl = cfg.coverage.agl_m if cfg.planner == "coverage" else cfg.start.agl_m
    check_roi_larger_than_footprint(terrain, camera, agl)
    c = cfg.coverage
    est = lawnmower_estimate(terrain, camera, cfg.vehicle.airspeed_mps, cfg.vehicle.min_turn_radius_m, c.agl_m,
                             c.side_overlap, c.grid_angle_deg, c.lane_order, c.lane_direction, c.crosshatch,
                             c.turn_images, c.forward_overlap,
                             start_xy=(start_state(terrain, cfg.start.corner, agl, cfg.start.along_edge)[:2]
                                       if c.fly_from_start else None))
    check_time_budget(est, cfg.duration_s, cfg.vehicle.airspeed_mps)


def survey_time_estimate(cfg: SurveyConfig, terrain, camera):
    """The survey's estimated wall time (:func:`fisherview.budget.survey_time`) and its
    ``note:`` line when long (:func:`~.common.announce_long_run`)."""
    from .. import budget
    a, ev = cfg.active, cfg.evaluation
    roi_area = float(np.count_nonzero(terrain.roi_mask)) * terrain.resolution ** 2
    map_area = float(terrain.shape[0] * terrain.shape[1]) * terrain.resolution ** 2
    agl = (cfg.coverage.agl_m if cfg.planner == "coverage" else
           budget.active_footprint_agl(cfg.start.agl_m, cfg.safety.max_agl_m))
    fp = camera.footprint_m(agl)
    fp_flown = camera.footprint_m(cfg.coverage.agl_m if cfg.planner == "coverage" else cfg.start.agl_m)
    n_images = None
    if cfg.planner == "coverage":   # one image per forward-overlap spacing of the footprint
        n_images = int(cfg.duration_s * cfg.vehicle.airspeed_mps / (fp[1] * (1 - cfg.coverage.forward_overlap)))

    images = judged_images(cfg.to_dict())

    def at(res, ev_res):
        return budget.survey_time(roi_area, fp, cfg.duration_s, res, ev_res, cfg.planner, int(a.maneuvers), a.depth,
                                  a.segment_s, a.view_interval_s,
                                  cfg.vehicle.airspeed_mps, ev.every, ev.landmarks_per_cell, n_images, map_area,
                                  fp_flown, images.surface_points if images is not None else None,
                                  len(ev.refine or ()))
    ev_res = (ev.resolution or terrain.resolution) if ev.evaluator == "fast" else None
    return announce_long_run("survey", at, terrain.resolution, ev_res)


def run_survey(cfg: SurveyConfig, out: Path, overwrite: bool = False, show_progress: bool = True) -> Path:
    """Fly the survey of ``cfg`` into the run folder ``out`` and return it.

    A finished run of the same configuration is left as it is; an interrupted one is
    resumed from its checkpoint; another run in ``out`` needs ``overwrite``. The folder
    then holds ``config.yaml`` (``cfg.to_dict()``), ``views.csv``, ``trajectory.csv``,
    ``progress.csv``, pictures and, written last, ``summary.json`` (images, flight time,
    clearance, time to 90 / 95 % completeness, ...).
    """
    out = Path(out)
    if cfg.metric not in SURVEY_UTILITIES:
        raise InputError(f"unknown metric {cfg.metric!r} for a survey; choose from {', '.join(SURVEY_UTILITIES)}")
    d = cfg.to_dict()
    vehicle = FixedWing(**d["vehicle"])
    camera = cfg.camera.camera()
    limits = SafetyLimits(**d["safety"])
    wind = cfg.wind_mps
    check_wind(wind, vehicle.airspeed_mps)
    sc = cfg.scenario
    check_budget(d)   # memory of the planning grid and the truth, from the DEM's metadata only
    terrain = terrain_from_spec(sc.terrain, sc.resolution, sc.roi, sc.terrain_seed, sc.origin)
    check_survey(cfg, terrain, camera)
    fweight = feature_prior_weight(d, terrain)   # before the run folder: its errors leave nothing
    status = prepare_run_dir(out, d, overwrite)
    if status == "same" and (out / "summary.json").is_file():
        return out
    if status == "new":
        (out / "checkpoint.npz").unlink(missing_ok=True)
    write_config(out / "config.yaml", d)
    estimate = survey_time_estimate(cfg, terrain, camera)
    info = cfg.information
    if fweight is not None:
        save_npy(out / FEATURE_WEIGHT_FILE, fweight)
    imap = InformationMap.from_config(terrain, camera, info, fweight)
    safety = SafetyChecker(terrain, limits)
    if cfg.planner == "active":
        flight, extra = _fly_active(cfg, terrain, imap, vehicle, safety, wind, out / "checkpoint.npz", show_progress)
    else:
        flight, extra = _fly_coverage(cfg, terrain, camera, imap, vehicle, wind, show_progress)
    traj, P, R, vt = flight.traj, flight.P, flight.R, flight.t
    if len(P) == 0:
        raise InputError("the survey took no image (is the time budget long enough?)")
    T = np.array(traj)
    agl = T[:, 3] - terrain.height_at(T[:, 1], T[:, 2])
    clear = safety.clearance_along(T[:, 1:4])
    violations = int(np.sum(clear < limits.clearance_m - 1e-6))
    # progress: replay the images on a fresh map, evaluate every N images
    ev_cfg = cfg.evaluation
    evaluator = make_fast_evaluator(d, camera) if ev_cfg.evaluator == "fast" else None
    e_max = tuple(ev_cfg.e_max)
    replay = InformationMap.from_config(terrain, camera, info, fweight)
    rows, err = _evaluate_progress(cfg, replay, evaluator, P, R, vt, e_max, show_progress)
    cols = ["time", "n_images", "uncertainty", "observed", "complete_pred", "precision", "completeness"]
    cols += evaluation_columns(e_max)
    write_csv(out / "progress.csv", cols, rows)
    write_csv(out / "views.csv", VIEW_COLUMNS, pose_rows(P, R, vt, terrain))
    write_csv(out / "trajectory.csv", TRAJ_COLUMNS, [[*r, a] for r, a in zip(traj, agl)])
    summary = {"planner": cfg.planner, "n_images": int(len(P)), "flight_time_s": float(T[-1, 0]),
               "min_clearance_m": float(clear.min()), "clearance_violations": violations,
               "final_uncertainty_m": replay.uncertainty(), "distance_m": path_length(T[:, 1:4]), **extra,
               **estimate.to_dict()}
    for level in (0.9, 0.95):
        tt, prec = time_to(rows, "completeness", level)
        summary[f"time_to_{int(level * 100)}_s"] = tt
        summary[f"precision_at_{int(level * 100)}"] = prec
    if rows and evaluator is not None:
        summary["final_precision"] = float(rows[-1]["precision"])
        summary["final_completeness"] = float(rows[-1]["completeness"])
    from ..viz import plot_bound_map, plot_survey_progress
    plot_bound_map(terrain, replay.bounds(), out / "map.png", positions=P, path_xy=T[:, 1:3],
                   title=f"{cfg.planner} survey: {len(P)} images, {T[-1, 0]:.0f} s")
    plot_survey_progress(rows, out / "progress.png", title=f"{sc.terrain} · {cfg.planner}")
    if err is not None:
        from ..viz import plot_error_map
        from .evaluate_job import _save_error
        plot_error_map(evaluator.truth, err, out / "error_map.png")   # the evaluator's truth: not built twice
        _save_error(out, "fast", err)
    write_terrain_source(out, terrain)
    write_config(out / "config.yaml", d)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, sort_keys=True))
    (out / "checkpoint.npz").unlink(missing_ok=True)
    return out
