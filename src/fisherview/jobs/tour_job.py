"""``fisherview tour``: a multirotor's Fisher-planned views and their tour over batteries.

Everything is planned and checked before the output folder is touched, so bad input
(a take-off point outside the DEM, in the terrain or outside the geofence, a battery
too short for one view and back, obliques asked of a camera without a gimbal) leaves
nothing behind. The run folder then holds ``config.yaml``, ``views.csv`` (flight order,
battery, pose, compass heading and gimbal pitch, arrival time), ``batteries.csv``,
``progress.csv`` (the selection; of the first plan with the receding horizon),
``geofence.csv`` (the fence polygon, world frame), ``replans.csv`` (receding horizon: one
row per plan) and ``summary.json`` (take-off point, vertical datum, times, completeness);
each file is written atomically (:mod:`fisherview.io.runs`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from .._config_tour import TourConfig, parse_takeoff
from ..camera import quaternion_from_matrix
from ..errors import InputError
from ..information import InformationMap
from ..io.exports import fence_polygon
from ..io.missions import assumed_datum_note
from ..io.tour_export import dem_vertical_datum
from ..io.runs import atomic_write_text, prepare_run_dir, run_is_complete, write_config, write_csv, write_terrain_source
from ..multirotor import Multirotor
from ..multirotor import world_from_camera_gimbal
from ..planners.grid import five_direction_grids, nadir_grid
from ..planners.insertion import insert_views
from ..planners.interval import IntervalPhotos, flight_images, image_indices
from ..planners.receding import receding_tour
from ..planners.tour import TourLegs, TourSelection, gimbal_candidates, order_batteries, select_views, split_sequence
from ..requirement import height_for_accuracy
from ..safety import SafetyChecker, SafetyLimits
from ..scenario import terrain_from_spec
from ..utilities import make_utility

FLIGHT_COLUMNS = ["image", "battery", "t_s", "complete", "uncertainty"]
VIEW_COLUMNS = ["order", "battery", "x", "y", "z", "qw", "qx", "qy", "qz", "heading_deg", "gimbal_pitch_deg", "agl",
                "t", "candidate", "kind", "transit_out_z", "transit_back_z"]
PROGRESS_COLUMNS = ["n_views", "battery", "candidate", "gain", "cost_s", "gain_per_s", "battery_s", "uncertainty",
                    "complete"]
REPLAN_COLUMNS = ["replan", "views_flown", "battery", "battery_s_used", "complete", "uncertainty", "planned_views",
                  "planned_batteries", "stop"]
MARKERS = ["views.csv", "batteries.csv", "summary.json"]


def tour_is_complete(cfg: TourConfig, out) -> bool:
    return run_is_complete(out, cfg.to_dict(), MARKERS)


def view_heights(cfg, camera, limits) -> tuple[float, float]:
    """The Fisher candidates' height range above ground ``(lo, hi)``, metres (the baselines
    fly at ``hi``): ``cfg.agl_range_m`` (the user's, even above the accuracy's height, as the
    survey's ``--agl``), or the accuracy's height (capped 20 m below the
    ceiling, so that straight legs over uneven ground keep under it) and 0.6 of it."""
    h = height_for_accuracy(cfg.accuracy_m, camera.height, camera.sigma_px, 0.8)
    lo = limits.clearance_m + 5.0
    if cfg.agl_range_m is not None:
        a, b = cfg.agl_range_m
        if a < lo:
            raise InputError(f"--agl-range starts at {a:g} m above ground, below the terrain clearance plus 5 m "
                             f"({lo:g} m): start it at {lo:g} m or lower --clearance")
        if b > limits.max_agl_m:
            raise InputError(f"--agl-range ends at {b:g} m above ground, above the height ceiling "
                             f"({limits.max_agl_m:g} m): end it at {limits.max_agl_m:g} m or raise --max-agl")
        return float(a), float(b)
    hi = min(limits.max_agl_m - 20.0, h)      # 20 m below the ceiling: straight legs over uneven ground
    if hi < lo:
        raise InputError(f"an accuracy of {cfg.accuracy_m:g} m needs views at most {h:.0f} m above ground, below the "
                         f"terrain clearance plus 5 m ({lo:g} m): ask for a coarser accuracy or a lower --clearance")
    return max(lo, 0.6 * hi), hi


def _camera(cfg: TourConfig):
    from ..presets import camera_from_preset, camera_gimbal
    if cfg.camera_preset:
        return camera_from_preset(cfg.camera_preset, cfg.camera.sigma_px), camera_gimbal(cfg.camera_preset)
    return cfg.camera.camera(), {"pitch_min_deg": cfg.vehicle.gimbal_pitch_min_deg,
                                 "pitch_max_deg": cfg.vehicle.gimbal_pitch_max_deg, "dji_wpml": None}


def with_preset_camera(cfg: TourConfig) -> TourConfig:
    """``cfg`` with its camera part set to the preset's (the one :func:`_camera` flies), so
    ``config.yaml`` and the judges that read it name the camera used, however ``cfg`` was
    built (the CLI sets it; a configuration built in Python keeps the default camera)."""
    if not cfg.camera_preset:
        return cfg
    cam = _camera(cfg)[0]
    return dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, width=cam.width, height=cam.height,
                                                               hfov_deg=cam.hfov_deg))


def _vehicle(cfg: TourConfig, gimbal) -> Multirotor:
    d = cfg.vehicle.to_dict()
    lo, hi = (-90.0, -90.0) if gimbal is None else (gimbal["pitch_min_deg"], gimbal["pitch_max_deg"])
    d.update(gimbal_pitch_min_deg=lo, gimbal_pitch_max_deg=hi)
    return Multirotor.from_dict(d)


def takeoff_point(terrain, vehicle: Multirotor, checker: SafetyChecker) -> np.ndarray:
    """The take-off point (3,) in the world frame: ``vehicle.takeoff`` (LAT,LON[,ALT AMSL
    of the DEM datum]) or the ROI's south-west corner cell, on the ground."""
    if vehicle.takeoff is None:
        jj, ii = np.nonzero(terrain.roi_mask)
        k = int(np.argmin(jj + ii))
        x, y = terrain.x0 + (ii[k] + 0.5) * terrain.resolution, terrain.y0 + (jj[k] + 0.5) * terrain.resolution
        alt = None
    else:
        lat, lon, alt = parse_takeoff(vehicle.takeoff)
        from pyproj import Transformer
        x, y = Transformer.from_crs("EPSG:4326", terrain.crs, always_xy=True).transform(lon, lat)
    j, i = terrain.cell_index(x, y)
    ground = float(terrain.height_at(x, y))
    if j < 0 or not math.isfinite(ground):
        raise InputError(f"the take-off point {vehicle.takeoff or ''} lies outside the DEM (or on its no-data cells)")
    if alt is not None and alt < ground - 0.5:
        raise InputError(f"the take-off point lies in the terrain: {alt:g} m is {ground - alt:.1f} m below the "
                         f"ground there ({ground:.1f} m)")
    if not checker.fence[int(j), int(i)]:
        raise InputError("the take-off point lies outside the geofence (the ROI plus --geofence-margin)")
    return np.array([x, y, ground if alt is None else max(alt, ground)])


def plan_tour(cfg: TourConfig, on_step=None) -> dict:
    """Plan without writing: the terrain, the views per battery and their numbers."""
    sc = cfg.scenario
    camera, gimbal = _camera(cfg)
    vehicle = _vehicle(cfg, gimbal)
    if gimbal is None and cfg.max_tilt_deg > 0:
        raise InputError(f"the camera {cfg.camera_preset} has no gimbal, so it cannot take oblique views; use a camera "
                         "with a gimbal or --max-tilt 0 for nadir views")
    terrain = terrain_from_spec(sc.terrain, sc.resolution, sc.roi, sc.terrain_seed, sc.origin,
                                geofence_margin_m=cfg.safety.geofence_margin_m)
    if terrain.crs is None:
        raise InputError("the terrain has no CRS, so a mission cannot be georeferenced")
    limits = SafetyLimits(**cfg.safety.to_dict())
    checker = SafetyChecker(terrain, limits)
    home = takeoff_point(terrain, vehicle, checker)
    agl = view_heights(cfg, camera, limits)
    hi = agl[1]
    imap = tour_map(cfg, terrain, camera)
    bound = complete_bound(cfg)
    skipped, replans = 0, None
    if cfg.planner == "fisher":
        P, R, heading, pitch, agl_c = gimbal_candidates(terrain, vehicle, cfg.candidates, sc.seed, agl,
                                                        cfg.max_tilt_deg)
        obs = imap.observations((P, R))
        legs = TourLegs(vehicle, checker, home, P, heading)
        if cfg.replans:     # fly and replan; the gathered map is the predicted one (no link here)
            own = make_utility(cfg.metric, imap, sc.seed, cfg.bound_floor_m, False) if cfg.metric != "fisher" else None
            rt = receding_tour(lambda m: make_utility("fisher", m, sc.seed), imap, obs, legs, cfg.batteries,
                               bound, cfg.complete_fraction, cfg.max_views, cfg.replan_every, cfg.solver,
                               on_step=on_step, own=own)
            routes, times, solver, replans = rt.routes, rt.times, rt.solver, rt.replans
            sel = TourSelection(batteries=rt.first, rows=rt.rows, stop=rt.stop)
        else:
            # tours keep the model their defaults were calibrated with (session 18's): COLMAP's
            # initial pair was chosen for NBV and is a small share of a tour (README)
            u = make_utility(cfg.metric, imap, sc.seed, cfg.bound_floor_m, False)
            if cfg.selection == "insertion":
                sel = insert_views(u, obs, legs, cfg.batteries, bound, cfg.complete_fraction, cfg.max_views, on_step)
            else:       # the interval photos of each leg flown are committed with its view
                photos = _photos(cfg, imap, legs, heading, pitch)
                sel = select_views(u, obs, legs, cfg.batteries, bound, cfg.complete_fraction, cfg.max_views,
                                   on_step, photos=photos)
            routes, times, solver = order_batteries(legs, sel.batteries, cfg.batteries, cfg.solver)
            if cfg.metric != "fisher":      # its utility keeps its own map: the summary reports the paper's too
                imap.add_observed(obs, [c for r in routes for c in r])
    else:      # the DJI-style baselines, flown through at the accuracy's height as DJI's planners fly them
        if cfg.planner == "oblique":
            if not vehicle.gimbal_reaches(cfg.oblique_pitch_deg):
                raise InputError(f"the oblique grids need a gimbal pitch of {cfg.oblique_pitch_deg:g} degrees, which "
                                 f"the camera {cfg.camera_preset or ''} cannot reach")
            P, heading, pitch, _ = five_direction_grids(terrain, camera, hi, cfg.side_overlap, cfg.forward_overlap,
                                                        cfg.oblique_pitch_deg)
        else:
            P, heading, pitch = nadir_grid(terrain, camera, hi, cfg.side_overlap, cfg.forward_overlap)
        R = np.stack([world_from_camera_gimbal(h_, p_) for h_, p_ in zip(heading, pitch)])
        agl_c = P[:, 2] - terrain.height_at(P[:, 0], P[:, 1])
        vehicle = dataclasses.replace(vehicle, capture="fly-through")
        legs = TourLegs(vehicle, checker, home, P, heading)
        routes, times, skipped = split_sequence(legs, range(len(P)))
        sel, solver = TourSelection(batteries=routes, stop="grid"), "grid order"
        imap.add((P[[c for r in routes for c in r]], R[[c for r in routes for c in r]]))
    images, xP, xR, xh, xp = flight_images(legs, routes, vehicle.capture_s, _photos(cfg, imap, legs, heading, pitch))
    if len(xP):     # every image's pose; the summary's map is that of every image taken
        P, R = np.vstack([P, xP]), np.concatenate([R, xR])
        heading, pitch = np.concatenate([heading, xh]), np.concatenate([pitch, xp])
        agl_c = np.concatenate([agl_c, xP[:, 2] - terrain.height_at(xP[:, 0], xP[:, 1])])
        imap = tour_map(cfg, terrain, camera)
        taken = image_indices(images)
        imap.add((P[taken], R[taken]))
    return dict(terrain=terrain, camera=camera, vehicle=vehicle, checker=checker, home=home, P=P, R=R,
                heading=heading, pitch=pitch, agl=agl_c, legs=legs, selection=sel, routes=routes, times=times,
                solver=solver, imap=imap, agl_range=agl, fence=fence_polygon(terrain, checker.fence), skipped=skipped,
                replans=replans, images=images)


def _photos(cfg: TourConfig, imap, legs, heading, pitch):
    """The tour's :class:`IntervalPhotos` (None without ``--photo-interval``)."""
    if cfg.photo_interval_s is None:
        return None
    return IntervalPhotos(imap, legs, heading, pitch, cfg.photo_interval_s)


def tour_map(cfg: TourConfig, terrain, camera) -> InformationMap:
    """The tour's information map: E-criterion, the clamp at twice the accuracy, 30° incidence
    noise, occlusion, and the configuration's feature-density distance."""
    return InformationMap(terrain, camera, "E", 2.0 * cfg.accuracy_m, 30.0, True,
                          density_range_m=cfg.density_range_m)


def complete_bound(cfg: TourConfig) -> float:
    """The bound below which a cell counts as complete for the tour's stop and ``flight.csv``."""
    from ..requirement import COMPLETE_FACTOR
    return COMPLETE_FACTOR * cfg.accuracy_m if cfg.complete_bound_m is None else cfg.complete_bound_m


def flight_progress(cfg: TourConfig, plan) -> list[dict]:
    """The predicted map after each image in flight order (a fresh map): cumulative flight
    time (previous batteries' flights plus the arrival time; battery swaps not counted),
    the ROI fraction with a bound below the completion bound and the mean bound."""
    imap = tour_map(cfg, plan["terrain"], plan["camera"])
    bound = complete_bound(cfg)
    cap = plan["vehicle"].capture_s
    used = image_indices(plan["images"])
    obs = imap.observations((plan["P"][used], plan["R"][used]))
    # the Fisher planner's own measure (fisher-matched: the matched information); the baselines' the paper's
    own = cfg.planner == "fisher" and cfg.metric != "fisher"
    m = make_utility(cfg.metric, imap, initial_pair=False) if own else imap
    add = m.commit if own else m.add_observed
    rows, k, before = [], 0, 0.0
    for b, (images, ft) in enumerate(zip(plan["images"], plan["times"]), start=1):
        for _, t, kind in images:       # a view's photo once its capture time is over
            add(obs, [k])
            k += 1
            rows.append({"image": k, "battery": b, "t_s": before + t + (cap if kind == "view" else 0.0),
                         "complete": m.fraction_below(bound), "uncertainty": m.uncertainty()})
        before += ft
    return rows


def _judge(cfg: TourConfig, plan) -> dict:
    """The fast evaluator's precision and completeness at the accuracy (empty when not asked)."""
    if cfg.evaluator != "fast":
        return {}
    from .common import make_fast_evaluator, metrics_row
    flat = {**cfg.scenario.to_dict(), "evaluation": {"resolution": 1.0}}   # the judges' default grid (1 m)
    ev = make_fast_evaluator(flat, plan["camera"])
    used = image_indices(plan["images"])
    row, _ = metrics_row(ev, plan["P"][used], plan["R"][used], len(used), (cfg.accuracy_m,))
    return {"fast_precision": row["precision"], "fast_completeness": row["completeness"]}


def run_tour(cfg: TourConfig, out, overwrite: bool = False, on_step=None) -> Path:
    """Plan the tour of ``cfg`` and write its run folder ``out`` (module docstring)."""
    out = Path(out)
    cfg = with_preset_camera(cfg)
    if tour_is_complete(cfg, out):
        return out
    if out.is_dir() and any(out.iterdir()) and not overwrite and not (out / "config.yaml").is_file():
        raise InputError(f"output folder {out} already holds other files; use --overwrite or another --out")
    plan = plan_tour(cfg, on_step)
    datum, source = cfg.vertical_datum, "option" if cfg.vertical_datum else "assumed"
    declared, name = dem_vertical_datum(plan["terrain"].source_crs)
    if declared and not datum:
        datum, source = declared, f"DEM ({name})"
    elif declared and declared != datum:
        print(f"note: the DEM declares {declared} heights ({name}); --vertical-datum {datum} is used", file=sys.stderr)
    d = cfg.to_dict()
    prepare_run_dir(out, d, overwrite)
    legs, vehicle, terrain = plan["legs"], plan["vehicle"], plan["terrain"]
    rows, order = [], 0
    for b, (route, images) in enumerate(zip(plan["routes"], plan["images"]), start=1):
        for c, t, kind in images:
            q = quaternion_from_matrix(plan["R"][c])
            view = kind == "view"
            rows.append({"order": order, "battery": b, "x": plan["P"][c, 0], "y": plan["P"][c, 1],
                         "z": plan["P"][c, 2], "qw": q[0], "qx": q[1], "qy": q[2], "qz": q[3],
                         "heading_deg": plan["heading"][c], "gimbal_pitch_deg": plan["pitch"][c],
                         "agl": plan["agl"][c], "t": t, "candidate": c if view else -1, "kind": kind,
                         "transit_out_z": legs.z_transit[c] if view and c == route[0] else None,
                         "transit_back_z": legs.z_transit[c] if view and c == route[-1] else None})
            order += 1
    flight = flight_progress(cfg, plan)
    bound = complete_bound(cfg)
    reached = [r for r in flight if r["complete"] >= cfg.complete_fraction]
    write_csv(out / "flight.csv", FLIGHT_COLUMNS, flight)
    write_csv(out / "progress.csv", PROGRESS_COLUMNS, plan["selection"].rows)
    write_csv(out / "views.csv", VIEW_COLUMNS, rows)
    write_csv(out / "geofence.csv", ["x", "y"], [list(p) for p in plan["fence"]])
    if plan["replans"] is not None:
        write_csv(out / "replans.csv", REPLAN_COLUMNS, plan["replans"])
    write_csv(out / "batteries.csv", ["battery", "views", "flight_s", "battery_s"],
              [[b, len(r), t, vehicle.battery_s] for b, (r, t) in enumerate(zip(plan["routes"], plan["times"]), 1)])
    from pyproj import Transformer
    home = plan["home"]
    lon, lat = Transformer.from_crs(terrain.crs, "EPSG:4326", always_xy=True).transform(home[0], home[1])
    imap = plan["imap"]
    used = [c for r in plan["routes"] for c in r]
    safe = [plan["legs"].safe(legs.P[a][None], legs.P[b][None])[1][0] for r in plan["routes"]
            for a, b in zip(r[:-1], r[1:])]
    summary = {"views": len(used), "images": len(rows), "interval_photos": len(rows) - len(used),
               "photo_interval_s": cfg.photo_interval_s, "batteries_used": len(plan["routes"]),
               "batteries": cfg.batteries,
               "flight_s": [float(t) for t in plan["times"]], "total_flight_s": float(sum(plan["times"])),
               "solver": plan["solver"], "stop": plan["selection"].stop, "crs": terrain.crs,
               "takeoff_xyz": [float(v) for v in home], "takeoff_latlon": [float(lat), float(lon)],
               "vertical_datum": datum, "vertical_datum_declared": datum is not None,
               "vertical_datum_source": source,
               "geoid_undulation_m": cfg.geoid_undulation_m, "speed_mps": vehicle.cruise_speed_mps,
               "capture": vehicle.capture, "hover_s": vehicle.hover_s if vehicle.capture == "hover" else 0.0,
               "dji_wpml": (_camera(cfg)[1] or {}).get("dji_wpml"), "uncertainty_m": imap.uncertainty(),
               "complete_at_accuracy": imap.fraction_below(cfg.accuracy_m), "accuracy_m": cfg.accuracy_m,
               "complete_bound_m": bound, "complete_at_bound": imap.fraction_below(bound),
               "agl_range_m": list(plan["agl_range"]), "planner": cfg.planner, "views_skipped": plan["skipped"],
               "time_to_complete_s": reached[0]["t_s"] if reached else None,
               "images_to_complete": reached[0]["image"] if reached else None,
               "complete_fraction": cfg.complete_fraction, **_judge(cfg, plan),
               "receding": cfg.replans, "replan_every": cfg.replan_every,
               "replans": 0 if plan["replans"] is None else len(plan["replans"]) - 1,
               "min_clearance_m": float(min([*safe, float(np.min(plan["legs"].home_clearance[used]))]))}
    write_terrain_source(out, terrain)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    write_config(out / "config.yaml", d)
    if datum is None:
        print(assumed_datum_note(), file=sys.stderr)
    return out
