"""``fisherview survey``: closed-loop simulated survey flights (paper Sec. X).

The active planner replans every segment from the true state; the coverage plan is
flown by an L1 path-following law with altitude hold, so wind pushes it off its lanes.
Wind is constant; the active planner knows it (it plans in the air mass).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..camera import BODY_FROM_CAMERA, quaternion_from_matrix, world_from_body
from ..errors import InputError
from ..information import InformationMap
from ..io.runs import atomic_write_text, prepare_run_dir, write_config, write_csv
from ..planners.active import ActivePlanner, ActivePlannerConfig
from ..planners.coverage import CoverageConfig, plan_coverage
from ..safety import SafetyChecker, SafetyLimits
from ..scenario import camera_from_config, terrain_from_spec
from ..utilities import UTILITIES, make_utility
from ..vehicle import FixedWing, sample_segment
from .common import evaluation_columns, make_fast_evaluator, metrics_row, progress

VIEW_COLUMNS = ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "agl", "roll_deg", "pitch_deg", "yaw_deg"]
TRAJ_COLUMNS = ["t", "x", "y", "z", "roll", "pitch", "yaw", "agl"]


def parse_wind(text: str | None):
    """'SPEED[,DIR_DEG]': m/s, and the direction the wind comes FROM, degrees clockwise
    from north (meteorological; default 90 = from the east). Returns (wx, wy) m/s."""
    if not text:
        return 0.0, 0.0
    parts = str(text).split(",")
    try:
        speed = float(parts[0])
        direction = float(parts[1]) if len(parts) > 1 else 90.0
    except ValueError:
        raise InputError(f"--wind takes SPEED[,DIR_DEG], got {text!r}") from None
    if not (0 <= speed < 100) or not math.isfinite(direction):
        raise InputError(f"wind speed must be between 0 and 100 m/s, got {speed}")
    to = math.radians(direction + 180.0)  # blowing towards
    return speed * math.sin(to), speed * math.cos(to)


def survey_config(args) -> dict:
    return {
        "command": "survey",
        "planner": args.planner,
        "terrain": args.terrain,
        "terrain_seed": int(args.terrain_seed),
        "roi": args.roi,
        **({"origin": args.origin} if getattr(args, "origin", None) else {}),
        "resolution": float(args.resolution),
        "seed": int(args.seed),
        "duration_s": float(args.duration),
        "wind": args.wind or "0",
        "metric": args.metric,
        "camera": {"width": int(args.width), "height": int(args.height), "hfov_deg": float(args.hfov),
                   "sigma_px": float(args.sigma_px)},
        "vehicle": {"airspeed_mps": float(args.airspeed), "min_turn_radius_m": float(args.turn_radius),
                    "climb_rates_mps": [-float(args.climb_rate), 0.0, float(args.climb_rate)],
                    "max_bank_deg": float(args.max_bank)},
        "safety": {"clearance_m": float(args.clearance), "max_agl_m": float(args.max_agl),
                   "geofence_margin_m": float(args.geofence_margin)},
        "active": {"segment_s": 10.0, "depth": int(args.depth), "view_interval_s": 2.0,
                   "maneuvers": str(args.maneuvers), "gimbal": bool(args.gimbal)},
        "coverage": {"agl_m": 100.0, "side_overlap": float(args.side_overlap),
                     "forward_overlap": float(args.forward_overlap), "grid_angle_deg": args.grid_angle},
        "start": {"agl_m": float(args.start_agl), "corner": args.start_corner},
        "complete": {"bound_m": float(args.complete_bound), "fraction": float(args.complete_fraction)},
        "information": {"criterion": args.criterion, "sigma_max": 1.0, "sigma_k_deg": 30.0,
                        "occlusion": not args.no_occlusion},
        "evaluation": {"evaluator": args.evaluator, "every": 10, "e_max": list(args.emax),
                       "resolution": float(args.eval_resolution), "landmarks_per_cell": 2},
    }


def start_state(terrain, corner: str, agl: float):
    """A corner of the ROI (sw, se, ne, nw), ``agl`` above ground, heading along its edge
    counter-clockwise around the ROI."""
    x0, y0, x1, y1 = terrain.roi_bounds
    corners = {"sw": (x0, y0, 0.0), "se": (x1, y0, math.pi / 2), "ne": (x1, y1, math.pi),
               "nw": (x0, y1, -math.pi / 2)}
    if corner not in corners:
        raise InputError(f"unknown start corner {corner!r}; choose sw, se, ne or nw")
    x, y, psi = corners[corner]
    ground = float(terrain.height_at(x, y))
    if not math.isfinite(ground):
        ground = float(np.nanmax(terrain.elevation))
    return np.array([x, y, ground + agl, psi])


def safe_start(planner, terrain, corner, agl):
    """The requested ROI corner, or the first point inwards along the diagonal (steps of
    one turn radius, up to half the diagonal) from which a loiter circle is safe."""
    import sys
    state = start_state(terrain, corner, agl)
    x0, y0, x1, y1 = terrain.roi_bounds
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    d = c - state[:2]
    dist = float(np.hypot(*d))
    step = planner.vehicle.min_turn_radius_m
    k = 0
    while True:
        moved = min(k * step, dist / 2)
        p = state[:2] + d / max(dist, 1e-9) * moved
        ground = float(terrain.height_at(*p))
        cand = np.array([p[0], p[1], ground + agl, state[3]])
        if math.isfinite(ground) and planner.loiter_is_safe(cand):
            if k:
                print(f"note: the {corner} corner leaves no room for a safe loiter; starting {moved:.0f} m inwards",
                      file=sys.stderr)
            return cand
        if moved >= dist / 2:
            raise InputError(f"no safe start near the {corner} corner at {agl:g} m above ground (no loiter circle "
                             f"fits within the clearance, height and geofence limits): raise --start-agl, widen "
                             f"--geofence-margin or choose another corner")
        k += 1


def _pose_rows(P, R, t, terrain):
    rows = []
    for k in range(len(P)):
        roll, pitch, yaw = _rpy(R[k])
        agl = P[k, 2] - float(terrain.height_at(P[k, 0], P[k, 1]))
        rows.append([t[k], *P[k], *quaternion_from_matrix(R[k]), agl, math.degrees(roll), math.degrees(pitch),
                     math.degrees(yaw)])
    return rows


def _rpy(Rc):
    from ..camera import rpy_from_world_from_body
    return rpy_from_world_from_body(Rc @ BODY_FROM_CAMERA.T)


def _save_checkpoint(path, cyc, t, state, traj, views_P, views_R, views_t, modes, previous):
    """Everything needed to continue the flight exactly, written atomically."""
    import os
    import tempfile
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez(tmp, cyc=cyc, t=t, state=state, traj=np.array(traj, dtype=float).reshape(-1, 7),
                 P=np.concatenate(views_P) if views_P else np.zeros((0, 3)),
                 R=np.concatenate(views_R) if views_R else np.zeros((0, 3, 3)),
                 vt=np.concatenate(views_t) if views_t else np.zeros(0),
                 modes=np.array(modes, dtype="U16"),
                 previous=np.array([[m.omega, m.climb] for m in previous], dtype=float).reshape(-1, 2))
        from ..io.runs import publish
        publish(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def fly_active(cfg, terrain, camera, imap, utility, vehicle, safety, wind, on_cycle=None, checkpoint=None):
    """Fly the active survey; with ``checkpoint`` (a path) the state is saved after every
    cycle and an existing checkpoint of the same run is continued exactly."""
    from ..vehicle import Maneuver, sample_poses
    pc = ActivePlannerConfig(**cfg["active"])
    planner = ActivePlanner(utility, vehicle, safety, pc, wind)
    state = safe_start(planner, terrain, cfg["start"]["corner"], cfg["start"]["agl_m"])
    t = 0.0
    traj, views_P, views_R, views_t, modes = [], [], [], [], []
    target = cfg["complete"]
    n_cycles = int(math.ceil(cfg["duration_s"] / pc.segment_s))
    first = 0
    if checkpoint is not None and checkpoint.is_file():
        ck = np.load(checkpoint)
        first, t, state = int(ck["cyc"]), float(ck["t"]), ck["state"].copy()
        traj = [tuple(r) for r in ck["traj"]]
        nv = len(planner.view_times)
        P0, R0, t0 = ck["P"], ck["R"], ck["vt"]
        for k in range(0, len(P0), nv):  # replay the committed images in their original batches
            planner.commit(P0[k:k + nv], R0[k:k + nv])
            views_P.append(P0[k:k + nv])
            views_R.append(R0[k:k + nv])
            views_t.append(t0[k:k + nv])
        modes = [str(m) for m in ck["modes"]]
        import sys
        print(f"note: resuming the interrupted flight at cycle {first} (t = {t:.0f} s)", file=sys.stderr)
        planner.previous = [Maneuver(float(o), float(c)) for o, c in ck["previous"]]
        if on_cycle:
            for c in range(first):
                on_cycle(None, None, None)
    done = imap.fraction_below(target["bound_m"]) >= target["fraction"] and first > 0
    for cyc in range(first, n_cycles):
        if done:
            break
        plan = planner.plan(state)
        m = plan.maneuvers[0]
        path = sample_segment(state[0], state[1], state[2], state[3], m.omega, m.climb, vehicle.airspeed_mps,
                              wind[0], wind[1], pc.segment_s, safety.step_m)
        tt = np.linspace(0.0, pc.segment_s, len(path))
        roll, pitch = (0.0, 0.0) if pc.gimbal else (vehicle.bank_rad(m.omega), math.asin(m.climb / vehicle.airspeed_mps))
        for k in range(len(path) - 1):
            traj.append((t + tt[k], path[k, 0], path[k, 1], path[k, 2], roll, pitch, path[k, 3]))
        P, R, _ = sample_poses(state, m, vehicle, planner.view_times, wind, pc.gimbal)
        planner.commit(P, R)
        views_P.append(P)
        views_R.append(R)
        views_t.append(t + planner.view_times)
        modes.append(plan.mode)
        state = path[-1].copy()
        t += pc.segment_s
        done = imap.fraction_below(target["bound_m"]) >= target["fraction"]
        if checkpoint is not None:
            _save_checkpoint(checkpoint, cyc + 1, t, state, traj, views_P, views_R, views_t, modes, planner.previous)
        if on_cycle:
            on_cycle(t, len(views_P) * len(planner.view_times), plan)
    last = state
    traj.append((t, last[0], last[1], last[2], traj[-1][4] if traj else 0.0, traj[-1][5] if traj else 0.0, last[3]))
    return traj, np.concatenate(views_P), np.concatenate(views_R), np.concatenate(views_t), modes


def fly_coverage(cfg, terrain, camera, imap, vehicle, safety, wind, on_image=None):
    cc = CoverageConfig(**{k: v for k, v in cfg["coverage"].items()})
    plan = plan_coverage(terrain, camera, vehicle, cc, wind_speed=math.hypot(*wind))
    v = vehicle.airspeed_mps
    dt = 0.1
    L1 = 40.0
    x, y = plan.xy[0]
    psi = plan.heading[0]
    z = plan.z[0]
    idx = 0
    t = 0.0
    traj, views_P, views_R, views_t = [], [], [], []
    last_trigger = None
    dist = 0.0
    climb_max = max(vehicle.climb_rates_mps)
    climb_min = min(vehicle.climb_rates_mps)
    n = len(plan.xy)
    steps = int(cfg["duration_s"] / dt)
    for step in range(steps):
        # closest path sample ahead of the current index (monotone progress)
        hi = min(n, idx + 200)
        d2 = (plan.xy[idx:hi, 0] - x) ** 2 + (plan.xy[idx:hi, 1] - y) ** 2
        idx = idx + int(np.argmin(d2))
        if idx >= n - 2:
            break
        # L1 carrot
        j = int(np.searchsorted(plan.s, plan.s[idx] + L1))
        j = min(j, n - 1)
        cx, cy = plan.xy[j]
        climb = float(np.clip(0.5 * (plan.z[idx] - z), climb_min, climb_max))
        vh = math.sqrt(v * v - climb * climb)
        gx, gy = vh * math.cos(psi) + wind[0], vh * math.sin(psi) + wind[1]
        gs = math.hypot(gx, gy)
        eta = math.remainder(math.atan2(cy - y, cx - x) - math.atan2(gy, gx), 2 * math.pi)
        omega = float(np.clip(2 * gs * math.sin(eta) / L1, -vehicle.max_turn_rate, vehicle.max_turn_rate))
        roll, pitch = vehicle.bank_rad(omega), math.asin(climb / v)
        if step % 5 == 0:
            traj.append((t, x, y, z, roll, pitch, psi))
        if plan.on_lane[idx]:
            if last_trigger is None or dist - last_trigger >= plan.trigger_spacing_m:
                last_trigger = dist
                Rc = world_from_body(roll, pitch, psi) @ BODY_FROM_CAMERA
                views_P.append((x, y, z))
                views_R.append(Rc)
                views_t.append(t)
                imap.add((np.array([[x, y, z]]), Rc[None]))
                if on_image:
                    on_image(t, len(views_P))
        else:
            last_trigger = None  # a new lane starts with an image
        x += gx * dt
        y += gy * dt
        z += climb * dt
        psi += omega * dt
        dist += gs * dt
        t += dt
    traj.append((t, x, y, z, 0.0, 0.0, psi))
    return traj, np.array(views_P).reshape(-1, 3), np.array(views_R).reshape(-1, 3, 3), np.array(views_t), plan


def time_to(rows, key, level):
    for r in rows:
        v = r.get(key)
        if v not in (None, "") and float(v) >= level:
            return float(r["time"]), float(r["precision"])
    return None, None


def run_survey(cfg: dict, out: Path, overwrite: bool = False, show_progress: bool = True) -> dict:
    if cfg["planner"] not in ("active", "coverage"):
        raise InputError(f"unknown planner {cfg['planner']!r}; choose active or coverage")
    if cfg["metric"] not in UTILITIES:
        raise InputError(f"unknown metric {cfg['metric']!r}; choose from {', '.join(UTILITIES)}")
    if not (cfg["duration_s"] > 0):
        raise InputError("--duration must be positive seconds")
    vehicle = FixedWing(**cfg["vehicle"])
    camera = camera_from_config(cfg["camera"])
    limits = SafetyLimits(**cfg["safety"])
    wind = parse_wind(cfg["wind"])
    ActivePlannerConfig(**cfg["active"])   # validate both planners' options before any work
    CoverageConfig(**cfg["coverage"])
    terrain = terrain_from_spec(cfg["terrain"], cfg["resolution"], cfg["roi"], cfg["terrain_seed"], cfg.get("origin"))
    status = prepare_run_dir(out, cfg, overwrite)
    if status == "same" and (out / "summary.json").is_file():
        return {"status": "complete", **json.loads((out / "summary.json").read_text())}
    if status == "new":
        (out / "checkpoint.npz").unlink(missing_ok=True)
    write_config(out / "config.yaml", cfg)
    info = cfg["information"]
    imap = InformationMap(terrain, camera, info["criterion"], info["sigma_max"], info["sigma_k_deg"], info["occlusion"])
    safety = SafetyChecker(terrain, limits)
    if cfg["planner"] == "active":
        utility = make_utility(cfg["metric"], imap, cfg["seed"])
        n_cyc = int(math.ceil(cfg["duration_s"] / cfg["active"]["segment_s"]))
        with progress("active survey", n_cyc, show_progress) as advance:
            traj, P, R, vt, modes = fly_active(cfg, terrain, camera, imap, utility, vehicle, safety, wind,
                                               on_cycle=lambda t, n, plan: advance(), checkpoint=out / "checkpoint.npz")
        extra = {"modes": {m: modes.count(m) for m in set(modes)}}
    else:
        with progress("coverage survey", int(cfg["duration_s"]), show_progress) as advance:
            state = {"t": 0}

            def tick(t, n):
                advance(int(t) - state["t"])
                state["t"] = int(t)
            traj, P, R, vt, plan = fly_coverage(cfg, terrain, camera, imap, vehicle, safety, wind, on_image=tick)
        extra = {"lanes": plan.n_lanes, "lane_spacing_m": plan.lane_spacing_m,
                 "trigger_spacing_m": plan.trigger_spacing_m, "grid_angle_deg": plan.grid_angle_deg}
    if len(P) == 0:
        raise InputError("the survey took no image (is the time budget long enough?)")
    T = np.array(traj)
    agl = T[:, 3] - terrain.height_at(T[:, 1], T[:, 2])
    clear = safety.clearance_along(T[:, 1:4])
    violations = int(np.sum(clear < limits.clearance_m - 1e-6))
    # progress: replay the images on a fresh map, evaluate every N images
    ev_cfg = cfg["evaluation"]
    evaluator = make_fast_evaluator(cfg, camera) if ev_cfg["evaluator"] == "fast" else None
    e_max = tuple(ev_cfg["e_max"])
    replay = InformationMap(terrain, camera, info["criterion"], info["sigma_max"], info["sigma_k_deg"],
                            info["occlusion"])
    rows = []
    every = int(ev_cfg["every"])
    marks = list(range(every, len(P) + 1, every))
    if not marks or marks[-1] != len(P):
        marks.append(len(P))
    done = 0
    err = None
    with progress("evaluating", len(marks), show_progress and evaluator is not None) as advance:
        for n in marks:
            replay.add((P[done:n], R[done:n]))
            done = n
            row = {"time": float(vt[n - 1]), "n_images": n, "uncertainty": replay.uncertainty(),
                   "observed": replay.fraction_observed(2),
                   "complete_pred": replay.fraction_below(cfg["complete"]["bound_m"])}
            if evaluator is not None:
                r2, err = metrics_row(evaluator, P, R, n, e_max)
                row.update(r2)
            rows.append(row)
            advance()
    cols = ["time", "n_images", "uncertainty", "observed", "complete_pred", "precision", "completeness"]
    cols += evaluation_columns(e_max)
    write_csv(out / "progress.csv", cols, rows)
    write_csv(out / "views.csv", VIEW_COLUMNS, _pose_rows(P, R, vt, terrain))
    write_csv(out / "trajectory.csv", TRAJ_COLUMNS, [[*r, a] for r, a in zip(traj, agl)])
    summary = {"planner": cfg["planner"], "n_images": int(len(P)), "flight_time_s": float(T[-1, 0]),
               "min_clearance_m": float(clear.min()), "clearance_violations": violations,
               "final_uncertainty_m": replay.uncertainty(), **extra}
    for level in (0.9, 0.95):
        tt, prec = time_to(rows, "completeness", level)
        summary[f"time_to_{int(level * 100)}_s"] = tt
        summary[f"precision_at_{int(level * 100)}"] = prec
    if rows and evaluator is not None:
        summary["final_precision"] = float(rows[-1]["precision"])
        summary["final_completeness"] = float(rows[-1]["completeness"])
    from ..viz import plot_bound_map, plot_survey_progress
    plot_bound_map(terrain, replay.bounds(), out / "map.png", positions=P, path_xy=T[:, 1:3],
                   title=f"{cfg['planner']} survey: {len(P)} images, {T[-1, 0]:.0f} s")
    plot_survey_progress(rows, out / "progress.png", title=f"{cfg['terrain']} · {cfg['planner']}")
    if err is not None:
        from ..viz import plot_error_map
        from ..scenario import truth_terrain
        from .evaluate_job import _save_error
        plot_error_map(truth_terrain(cfg), err, out / "error_map.png")
        _save_error(out, "fast", err)
    write_config(out / "config.yaml", cfg)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, sort_keys=True))
    (out / "checkpoint.npz").unlink(missing_ok=True)
    return {"status": "done", **summary}
