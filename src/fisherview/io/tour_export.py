"""Export a ``fisherview tour`` run folder as missions, one file per battery.

``export_tour(run_dir, fmt, out)`` fills the folder ``out`` (atomically: a temporary
folder renamed when complete) with ``flight01.kmz`` (``.csv``, ``.plan``), ... in flight
order and ``missions.json``: per file its battery, views, flight time and vertical
reference, the take-off point, the DEM's vertical datum (and whether it was declared) and
the geofence polygon (WGS84), which DJI WPML and Litchi CSV have no element for.

Each battery's mission starts above the take-off point at the transit height the planner
checked, flies level to above the first view, descends to it, flies the views, climbs
above the last one to the return's transit height and flies level to above the take-off
point (these transit waypoints take no photo); then DJI's ``goHome`` and the plan's
landing bring it down (Litchi: its finish action).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError
from .missions import MISSION_FORMATS, Mission, assumed_datum_note, write_mission
from .runs import atomic_dir, read_config, read_csv

__all__ = ["is_tour_run", "export_tour", "tour_missions", "dem_vertical_datum"]


def dem_vertical_datum(crs_text) -> tuple[str | None, str | None]:
    """The vertical datum a DEM's CRS declares: (``AMSL``, name) for a compound CRS with a
    gravity-related (geoid) height, (``ellipsoidal``, name) for a 3D CRS with ellipsoidal
    heights, (None, None) when it declares none (a 2D CRS) or cannot be read."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError
    try:
        crs = CRS.from_user_input(crs_text)
    except (CRSError, TypeError, ValueError):
        return None, None
    for sub in crs.sub_crs_list if crs.is_compound else [crs]:
        for axis in sub.axis_info:
            name = axis.name.lower()
            if "gravity-related" in name or (sub.is_vertical and "ellipsoidal" not in name):
                return "AMSL", sub.name
            if "ellipsoidal height" in name:
                return "ellipsoidal", sub.name
    return None, None


def is_tour_run(run_dir) -> bool:
    p = Path(run_dir) / "config.yaml"
    if not p.is_file():
        return False
    return read_config(run_dir).get("command") == "tour"


def tour_missions(run_dir, vertical_datum=None, geoid_undulation_m=None) -> list[Mission]:
    """The run's batteries as :class:`~fisherview.io.missions.Mission` s; the datum and
    undulation given here override the run's."""
    run_dir = Path(run_dir)
    summary_p = run_dir / "summary.json"
    if not summary_p.is_file():
        raise InputError(f"{run_dir} holds no finished tour (no summary.json)")
    s = json.loads(summary_p.read_text(encoding="utf-8"))
    rows = read_csv(run_dir / "views.csv")
    if not rows:
        raise InputError(f"{run_dir} has no views to export")
    fence = np.array([[float(r["x"]), float(r["y"])] for r in read_csv(run_dir / "geofence.csv")])
    datum = vertical_datum or s.get("vertical_datum")
    N = s.get("geoid_undulation_m") if geoid_undulation_m is None else geoid_undulation_m
    out = []
    home = s["takeoff_xyz"]
    for b in sorted({int(r["battery"]) for r in rows}):
        rs = sorted((r for r in rows if int(r["battery"]) == b), key=lambda r: int(r["order"]))
        P = [[float(r[k]) for k in ("x", "y", "z")] for r in rs]
        H = [float(r["heading_deg"]) for r in rs]
        G = [float(r["gimbal_pitch_deg"]) for r in rs]
        C = [True] * len(rs)
        # the transits the planner checked: climb above the take-off point, level to above the
        # first view, down to it; back the same way from the last view
        z_out, z_back = (float(rs[0].get("transit_out_z") or P[0][2]), float(rs[-1].get("transit_back_z") or P[-1][2]))
        head = [[home[0], home[1], z_out]] + ([[P[0][0], P[0][1], z_out]] if z_out > P[0][2] + 0.01 else [])
        tail = ([[P[-1][0], P[-1][1], z_back]] if z_back > P[-1][2] + 0.01 else []) + [[home[0], home[1], z_back]]
        P = head + P + tail
        H = [H[0]] * len(head) + H + [H[-1]] * len(tail)
        G = [G[0]] * len(head) + G + [G[-1]] * len(tail)
        C = [False] * len(head) + C + [False] * len(tail)
        out.append(Mission(crs=s["crs"], takeoff_xyz=home, positions=P, heading_deg=H, gimbal_pitch_deg=G,
                           capture=C, speed_mps=float(s["speed_mps"]),
                           hover_s=float(s.get("hover_s", 0.0)), geofence_xy=fence if len(fence) >= 3 else None,
                           vertical_datum=datum, geoid_undulation_m=N, name=f"fisherview battery {b}"))
    return out


def export_tour(run_dir, fmt: str, out, vertical_datum=None, geoid_undulation_m=None,
                dji_height_mode: str = "relativeToStartPoint", autopilot: str = "px4", drone: str | None = None) -> Path:
    """Write the tour's missions in ``fmt`` (dji-wpml | litchi | qgc-plan) into the folder ``out``."""
    run_dir, out = Path(run_dir), Path(out)
    if fmt not in MISSION_FORMATS:
        raise InputError(f"a tour exports as {', '.join(MISSION_FORMATS)}, not {fmt!r}")
    if not out.parent.exists():
        raise InputError(f"the folder of {out} does not exist")
    s = json.loads((run_dir / "summary.json").read_text(encoding="utf-8")) if (run_dir / "summary.json").is_file() \
        else {}
    missions = tour_missions(run_dir, vertical_datum, geoid_undulation_m)
    if fmt == "dji-wpml":
        drone = drone or s.get("dji_wpml")
        if drone is None:
            raise InputError("the tour's camera is not on a DJI WPML aircraft (WPML covers the M300/M350, M30 and "
                             "Mavic 3 Enterprise series); export it as litchi or qgc-plan, or name one with --drone")
    from .missions import vertical_reference
    m0 = missions[0]
    fence = None
    if m0.geofence_xy is not None:
        from pyproj import Transformer
        lon, lat = Transformer.from_crs(m0.crs, "EPSG:4326", always_xy=True).transform(m0.geofence_xy[:, 0],
                                                                                        m0.geofence_xy[:, 1])
        fence = [[float(a), float(b)] for a, b in zip(lat, lon)]
    manifest = {"format": fmt, "run": str(run_dir), "vertical_reference": vertical_reference(m0, fmt, dji_height_mode),
                "dem_vertical_datum": m0.datum, "vertical_datum_declared": m0.vertical_datum is not None,
                "vertical_datum_source": "option" if vertical_datum else s.get("vertical_datum_source"),
                "geoid_undulation_m": m0.geoid_undulation_m, "takeoff_latlon": s.get("takeoff_latlon"),
                "takeoff_height_m": float(m0.takeoff_xyz[2]), "geofence_latlon": fence,
                "geofence_in_file": fmt == "qgc-plan", "files": []}
    times = s.get("flight_s", [])
    with atomic_dir(out) as tmp:
        for k, m in enumerate(missions):
            name = f"flight{k + 1:02d}{MISSION_FORMATS[fmt]}"
            write_mission(tmp / name, m, fmt, drone=drone or "m3e", dji_height_mode=dji_height_mode,
                          autopilot=autopilot, note=False)
            manifest["files"].append({"file": name, "battery": k + 1, "views": int(m.capture.sum()),
                                      "flight_s": times[k] if k < len(times) else None})
        if fmt == "litchi":
            manifest["litchi_global_settings"] = "set Heading Mode to Custom and Gimbal Pitch to Interpolate"
        (tmp / "missions.json").write_text(json.dumps(manifest, indent=2), encoding="utf-8")
    if m0.vertical_datum is None:
        print(assumed_datum_note(), file=sys.stderr)
    return out
