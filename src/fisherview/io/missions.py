"""Multirotor missions out: DJI WPML (KMZ), Litchi CSV and a QGroundControl ``.plan``.

A :class:`Mission` is one battery's flight: waypoints in the working projected CRS
(world frame, metres; z in the DEM's vertical datum), the aircraft's compass heading and
the gimbal pitch at each, which of them take a photo, and the take-off point on the
ground. The writers turn it into the files the pilots' tools read.

Vertical references (every export states its own; the DEM's datum is ``vertical_datum``):

* **DJI WPML**: ``relativeToStartPoint`` by default, heights above the take-off point
  (``z - z_takeoff``: a difference of two DEM heights, so it does not depend on the DEM's
  datum). ``dji_height_mode="WGS84"`` writes ellipsoidal heights instead, which needs the
  geoid undulation ``N`` at the site (ellipsoidal = AMSL + N) unless the DEM is
  ellipsoidal; the template then carries EGM96 heights (``heightMode`` EGM96) and the
  executable file WGS84 ellipsoidal ones (``executeHeightMode`` WGS84). The template's
  required ``ellipsoidHeight`` repeats the relative height when no ellipsoidal height is
  known (the heights flown are the executable file's).
* **Litchi CSV**: ``altitudemode`` 0, altitude above the take-off point (Litchi's valid
  range is -200..500 m; outside it is refused).
* **QGroundControl .plan**: MAVLink ``MAV_FRAME_GLOBAL`` (altitude AMSL), QGC altitude
  mode 2 (absolute). An ellipsoidal DEM needs ``N`` to get there.

Without a declared ``vertical_datum`` the DEM heights are assumed AMSL and one ``note:``
line on stderr says so; the manifest written next to the files (``missions.json``) and the
files themselves (XML comments, a ``fisherview`` key in the plan) state the reference.

Sources read (not copied): DJI Cloud API docs, "DJI WPML" overview, template.kml,
waylines.wpml and common elements (github.com/dji-sdk/Cloud-API-Doc,
docs/en/60.api-reference/00.dji-wpml/); the Litchi CSV column description of
litchiutilities.com and the enum values of JoeKae/litchi_wp; QGroundControl's plan file
format (docs.qgroundcontrol.com, dev guide "Plan File Format"); MAVSDK's plan importer
(mavlink/MAVSDK cpp/src/mavsdk/plugins/mission_raw/mission_import.cpp: params 5 and 6
are scaled by 1e7 unless the frame is ``MAV_FRAME_MISSION``, so the gimbal and camera
items use that frame); the MAVLink command definitions in pymavlink's ``common`` dialect
(MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW = 1000: pitch up positive, yaw relative to the
vehicle without the yaw-lock flag; MAV_CMD_IMAGE_START_CAPTURE = 2000: camera id,
interval, count, sequence number); ArduPilot's camera and gimbal pages (both commands in
missions from 4.3 / 4.4 on).
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import zipfile
from dataclasses import dataclass
from xml.etree import ElementTree as ET

import numpy as np

from ..errors import InputError
from .runs import atomic_path

__all__ = ["Mission", "MISSION_FORMATS", "VERTICAL_DATUMS", "DJI_DRONES", "mission_heights", "dji_wpml_texts",
           "litchi_csv_text", "qgc_plan_text", "qgc_geofence", "write_mission", "vertical_reference",
           "assumed_datum_note"]

MISSION_FORMATS = {"dji-wpml": ".kmz", "litchi": ".csv", "qgc-plan": ".plan"}
VERTICAL_DATUMS = ("AMSL", "ellipsoidal")
#: WPML drone / payload enums (common elements): name -> (droneEnumValue, droneSubEnumValue, payloadEnumValue)
DJI_DRONES = {"m3e": (77, 0, 66), "m30": (67, 0, 52)}

KML_NS = "http://www.opengis.net/kml/2.2"
WPML_NS = "http://www.dji.com/wpmz/1.0.2"

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW = 1000
MAV_CMD_IMAGE_START_CAPTURE = 2000
MAV_FRAME_GLOBAL = 0          # altitudes AMSL
MAV_FRAME_MISSION = 2         # not a position: MAVSDK leaves params 5 and 6 unscaled
MAV_TYPE_QUADROTOR = 2
AUTOPILOTS = {"px4": 12, "ardupilot": 3}
QGC_ALT_ABSOLUTE = 2


@dataclass(frozen=True, eq=False)
class Mission:
    """One battery's flight of a multirotor.

    Parameters
    ----------
    crs : the working projected CRS of the world frame (metres, x east, y north, z up)
    takeoff_xyz : (3,) take-off point on the ground, world frame; z = DEM height there
    positions : (n, 3) waypoints, world frame, z in the DEM's vertical datum
    heading_deg : (n,) aircraft (and camera) compass heading, degrees clockwise from north
    gimbal_pitch_deg : (n,) gimbal pitch, degrees: 0 at the horizon, -90 nadir
    capture : (n,) bool, a photo at this waypoint (others are transit points)
    speed_mps : cruise speed between waypoints, m/s (> 0)
    hover_s : hold before each photo, seconds; 0 = capture flying through
    geofence_xy : (m, 2) polygon in the world frame (the ROI plus margin) or None
    vertical_datum : the DEM's vertical datum, ``AMSL`` or ``ellipsoidal``; None: assume AMSL
    geoid_undulation_m : N at the site, ellipsoidal height minus AMSL height, metres
    name : mission name
    """

    crs: str
    takeoff_xyz: np.ndarray
    positions: np.ndarray
    heading_deg: np.ndarray
    gimbal_pitch_deg: np.ndarray
    capture: np.ndarray
    speed_mps: float = 8.0
    hover_s: float = 0.0
    geofence_xy: np.ndarray | None = None
    vertical_datum: str | None = None
    geoid_undulation_m: float | None = None
    name: str = "fisherview"

    def __post_init__(self):
        P = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        n = len(P)
        if n == 0:
            raise InputError("a mission needs at least one waypoint")
        arrays = {"heading_deg": self.heading_deg, "gimbal_pitch_deg": self.gimbal_pitch_deg}
        out = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in arrays.items()}
        cap = np.asarray(self.capture, dtype=bool).reshape(-1)
        for k, v in [*out.items(), ("capture", cap)]:
            if len(v) != n:
                raise InputError(f"mission {k} has {len(v)} values for {n} waypoints")
        T = np.asarray(self.takeoff_xyz, dtype=np.float64).reshape(-1)
        if T.shape != (3,) or not np.all(np.isfinite(T)) or not np.all(np.isfinite(P)):
            raise InputError("mission take-off point and waypoints must be finite")
        if not np.all(np.isfinite(out["heading_deg"])) or not np.all(np.isfinite(out["gimbal_pitch_deg"])):
            raise InputError("mission headings and gimbal pitches must be finite")
        if not (float(self.speed_mps) > 0) or not (float(self.hover_s) >= 0):
            raise InputError("mission speed must be positive and the hover time >= 0")
        if self.vertical_datum is not None and self.vertical_datum not in VERTICAL_DATUMS:
            raise InputError(f"unknown vertical datum {self.vertical_datum!r}; choose from {', '.join(VERTICAL_DATUMS)}")
        fence = None
        if self.geofence_xy is not None:
            fence = np.asarray(self.geofence_xy, dtype=np.float64).reshape(-1, 2)
            if len(fence) < 3:
                raise InputError("a geofence polygon needs at least 3 vertices")
        object.__setattr__(self, "positions", P)
        object.__setattr__(self, "takeoff_xyz", T)
        object.__setattr__(self, "heading_deg", out["heading_deg"] % 360.0)
        object.__setattr__(self, "gimbal_pitch_deg", out["gimbal_pitch_deg"])
        object.__setattr__(self, "capture", cap)
        object.__setattr__(self, "geofence_xy", fence)

    @property
    def datum(self) -> str:
        """The DEM's vertical datum used (AMSL when not declared)."""
        return self.vertical_datum or "AMSL"


def assumed_datum_note() -> str:
    return ("note: the DEM's vertical datum is not declared; its heights are taken as AMSL (MAVLink altitudes are "
            "AMSL; an ellipsoidal DEM differs by tens of metres): name it with --vertical-datum")


def mission_heights(m: Mission) -> dict:
    """Waypoint heights (n,) per reference: ``relative`` (above the take-off point),
    ``amsl`` and ``ellipsoidal`` (None where the datum and ``geoid_undulation_m`` do not
    determine them); ``takeoff_amsl`` / ``takeoff_ellipsoidal`` likewise for the take-off."""
    z, z0, N = m.positions[:, 2], float(m.takeoff_xyz[2]), m.geoid_undulation_m
    out = {"relative": z - z0}
    if m.datum == "AMSL":
        out["amsl"], out["takeoff_amsl"] = z.copy(), z0
        out["ellipsoidal"], out["takeoff_ellipsoidal"] = (None, None) if N is None else (z + N, z0 + N)
    else:
        out["ellipsoidal"], out["takeoff_ellipsoidal"] = z.copy(), z0
        out["amsl"], out["takeoff_amsl"] = (None, None) if N is None else (z - N, z0 - N)
    return out


def vertical_reference(m: Mission, fmt: str, dji_height_mode: str = "relativeToStartPoint") -> str:
    """The sentence each export states about its heights."""
    dem = f"DEM heights {m.datum}" + ("" if m.vertical_datum else " (assumed, not declared)")
    if fmt == "qgc-plan":
        return f"MAVLink MAV_FRAME_GLOBAL: altitudes AMSL; {dem}"
    if fmt == "litchi":
        return f"Litchi altitudemode 0: altitudes relative to the take-off point; {dem}"
    if dji_height_mode == "WGS84":
        return f"DJI executeHeightMode WGS84: ellipsoidal heights (template: EGM96 heights); {dem}"
    return f"DJI executeHeightMode relativeToStartPoint: heights relative to the take-off point; {dem}"


def _wgs84(crs: str, x, y):
    from pyproj import Transformer
    tf = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    lon, lat = tf.transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    return np.atleast_1d(lon), np.atleast_1d(lat)


def _signed_heading(h):
    """Compass degrees in [-180, 180) (DJI's yaw range)."""
    return (np.asarray(h) + 180.0) % 360.0 - 180.0


# ------------------------------------------------------------------ DJI WPML
def _el(parent, tag, text=None, ns=WPML_NS):
    e = ET.SubElement(parent, f"{{{ns}}}{tag}")
    if text is not None:
        e.text = text if isinstance(text, str) else _num(text)
    return e


def _num(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.6f}".rstrip("0").rstrip(".") if abs(float(v)) < 1e9 else repr(float(v))


def _mission_config(doc, m: Mission, drone: str, rth_height_m: float):
    d, sub, payload = DJI_DRONES[drone]
    mc = _el(doc, "missionConfig")
    _el(mc, "flyToWaylineMode", "safely")
    _el(mc, "finishAction", "goHome")
    _el(mc, "exitOnRCLost", "executeLostAction")
    _el(mc, "executeRCLostAction", "goBack")
    _el(mc, "takeOffSecurityHeight", 20.0)          # m above the take-off point; DJI's range 1.2..1500
    _el(mc, "globalTransitionalSpeed", min(15.0, m.speed_mps))
    _el(mc, "globalRTHHeight", rth_height_m)
    di = _el(mc, "droneInfo")
    _el(di, "droneEnumValue", d)
    _el(di, "droneSubEnumValue", sub)
    pi = _el(mc, "payloadInfo")
    _el(pi, "payloadEnumValue", payload)
    _el(pi, "payloadPositionIndex", 0)
    return mc


def _placemark(folder, lon, lat, k):
    pm = ET.SubElement(folder, f"{{{KML_NS}}}Placemark")
    pt = ET.SubElement(pm, f"{{{KML_NS}}}Point")
    ET.SubElement(pt, f"{{{KML_NS}}}coordinates").text = f"{lon:.9f},{lat:.9f}"
    _el(pm, "index", k)
    return pm


def _heading_param(pm, heading, tag="waypointHeadingParam"):
    hp = _el(pm, tag)
    _el(hp, "waypointHeadingMode", "smoothTransition")
    _el(hp, "waypointHeadingAngle", float(heading))
    _el(hp, "waypointHeadingPathMode", "followBadArc")


def _turn_param(pm, m: Mission):
    tp = _el(pm, "waypointTurnParam")
    if m.hover_s > 0:
        _el(tp, "waypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
        _el(tp, "waypointTurnDampingDist", 0)
    else:   # flown through on a straight line, turning near the point
        _el(tp, "waypointTurnMode", "toPointAndPassWithContinuityCurvature")
        _el(tp, "waypointTurnDampingDist", 0.2)


def _actions(pm, m: Mission, k: int, group_id: int, pitch: float, heading: float):
    ag = _el(pm, "actionGroup")
    _el(ag, "actionGroupId", group_id)
    _el(ag, "actionGroupStartIndex", k)
    _el(ag, "actionGroupEndIndex", k)
    _el(ag, "actionGroupMode", "sequence")
    _el(_el(ag, "actionTrigger"), "actionTriggerType", "reachPoint")
    aid = 0
    a = _el(ag, "action")
    _el(a, "actionId", aid)
    _el(a, "actionActuatorFunc", "gimbalRotate")
    p = _el(a, "actionActuatorFuncParam")
    for tag, val in (("gimbalHeadingYawBase", "north"), ("gimbalRotateMode", "absoluteAngle"),
                     ("gimbalPitchRotateEnable", 1), ("gimbalPitchRotateAngle", pitch),
                     ("gimbalRollRotateEnable", 0), ("gimbalRollRotateAngle", 0),
                     ("gimbalYawRotateEnable", 1), ("gimbalYawRotateAngle", heading),
                     ("gimbalRotateTimeEnable", 0), ("gimbalRotateTime", 0), ("payloadPositionIndex", 0)):
        _el(p, tag, val)
    if m.hover_s > 0:
        aid += 1
        a = _el(ag, "action")
        _el(a, "actionId", aid)
        _el(a, "actionActuatorFunc", "hover")
        _el(_el(a, "actionActuatorFuncParam"), "hoverTime", m.hover_s)
    aid += 1
    a = _el(ag, "action")
    _el(a, "actionId", aid)
    _el(a, "actionActuatorFunc", "takePhoto")
    p = _el(a, "actionActuatorFuncParam")
    _el(p, "fileSuffix", f"fv{k:04d}")
    _el(p, "payloadPositionIndex", 0)
    _el(p, "payloadLensIndex", "wide")
    _el(p, "useGlobalPayloadLensIndex", 0)


def _xml(root, comment: str) -> str:
    ET.register_namespace("", KML_NS)
    ET.register_namespace("wpml", WPML_NS)
    body = ET.tostring(root, encoding="unicode")
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<!-- {comment} -->\n{body}\n'


def dji_wpml_texts(m: Mission, drone: str = "m3e", dji_height_mode: str = "relativeToStartPoint"):
    """(template.kml, waylines.wpml) texts of a waypoint mission."""
    if drone not in DJI_DRONES:
        raise InputError(f"unknown DJI aircraft {drone!r} for WPML; choose from {', '.join(DJI_DRONES)}")
    if dji_height_mode not in ("relativeToStartPoint", "WGS84"):
        raise InputError(f"DJI height mode must be relativeToStartPoint or WGS84, got {dji_height_mode!r}")
    h = mission_heights(m)
    if dji_height_mode == "WGS84":
        if h["ellipsoidal"] is None or h["amsl"] is None:
            raise InputError("DJI WGS84 heights need the geoid undulation at the site (--geoid-undulation, metres, "
                             "ellipsoidal minus AMSL); or use the default relativeToStartPoint heights")
        exec_h, tmpl_h, tmpl_mode = h["ellipsoidal"], h["amsl"], "EGM96"
    else:
        exec_h, tmpl_h, tmpl_mode = h["relative"], h["relative"], "relativeToStartPoint"
    ell = h["ellipsoidal"] if h["ellipsoidal"] is not None else h["relative"]
    lon, lat = _wgs84(m.crs, m.positions[:, 0], m.positions[:, 1])
    heading = _signed_heading(m.heading_deg)
    rth = float(max(h["relative"].max(), 20.0))
    ref = vertical_reference(m, "dji-wpml", dji_height_mode)

    # template.kml: the waypoint template, points with their own height, heading and gimbal pitch
    troot = ET.Element(f"{{{KML_NS}}}kml")
    tdoc = ET.SubElement(troot, f"{{{KML_NS}}}Document")
    _el(tdoc, "author", "fisherview")
    mc = _mission_config(tdoc, m, drone, rth)
    if h["takeoff_ellipsoidal"] is not None:   # DJI: the reference take-off point is in ellipsoidal heights
        tlon, tlat = _wgs84(m.crs, m.takeoff_xyz[0], m.takeoff_xyz[1])
        _el(mc, "takeOffRefPoint", f"{tlat[0]:.9f},{tlon[0]:.9f},{h['takeoff_ellipsoidal']:.3f}")
        _el(mc, "takeOffRefPointAGLHeight", 0)
    tf = ET.SubElement(tdoc, f"{{{KML_NS}}}Folder")
    _el(tf, "templateType", "waypoint")
    _el(tf, "templateId", 0)
    cs = _el(tf, "waylineCoordinateSysParam")
    _el(cs, "coordinateMode", "WGS84")
    _el(cs, "heightMode", tmpl_mode)
    _el(cs, "positioningType", "GPS")
    _el(tf, "autoFlightSpeed", m.speed_mps)
    _el(tf, "globalHeight", float(h["relative"][0]))   # DJI: relative to the take-off point
    _el(tf, "gimbalPitchMode", "usePointSetting")
    _heading_param(tf, heading[0], "globalWaypointHeadingParam")
    _el(tf, "globalWaypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
    _el(tf, "globalUseStraightLine", 1)
    # waylines.wpml: what the aircraft executes
    wroot = ET.Element(f"{{{KML_NS}}}kml")
    wdoc = ET.SubElement(wroot, f"{{{KML_NS}}}Document")
    _mission_config(wdoc, m, drone, rth)
    wf = ET.SubElement(wdoc, f"{{{KML_NS}}}Folder")
    _el(wf, "templateId", 0)
    _el(wf, "executeHeightMode", dji_height_mode)
    _el(wf, "waylineId", 0)
    _el(wf, "autoFlightSpeed", m.speed_mps)
    group = 0
    for k in range(len(m.positions)):
        pm = _placemark(tf, lon[k], lat[k], k)
        _el(pm, "ellipsoidHeight", float(ell[k]))
        _el(pm, "height", float(tmpl_h[k]))
        for tag in ("useGlobalHeight", "useGlobalSpeed", "useGlobalHeadingParam", "useGlobalTurnParam"):
            _el(pm, tag, 0 if tag != "useGlobalSpeed" else 1)
        _heading_param(pm, heading[k])
        _turn_param(pm, m)
        _el(pm, "useStraightLine", 1)
        _el(pm, "gimbalPitchAngle", float(m.gimbal_pitch_deg[k]))
        wp = _placemark(wf, lon[k], lat[k], k)
        _el(wp, "executeHeight", float(exec_h[k]))
        _el(wp, "waypointSpeed", m.speed_mps)
        _heading_param(wp, heading[k])
        _turn_param(wp, m)
        _el(wp, "useStraightLine", 1)
        if m.capture[k]:
            for parent in (pm, wp):
                _actions(parent, m, k, group, float(m.gimbal_pitch_deg[k]), float(heading[k]))
            group += 1
    return _xml(troot, ref), _xml(wroot, ref)


# ------------------------------------------------------------------ Litchi
LITCHI_COLUMNS = (["latitude", "longitude", "altitude(m)", "heading(deg)", "curvesize(m)", "rotationdir", "gimbalmode",
                   "gimbalpitchangle"] + [f"action{w}{i}" for i in range(1, 16) for w in ("type", "param")]
                  + ["altitudemode", "speed(m/s)", "poi_latitude", "poi_longitude", "poi_altitude(m)",
                     "poi_altitudemode", "photo_timeinterval", "photo_distinterval"])


def litchi_csv_text(m: Mission) -> str:
    """Litchi waypoint CSV (metric): gimbal mode 2 (interpolate), one take-photo action
    (type 1) per capture, preceded by a stay (type 0, milliseconds) when hovering. The
    mission's global Heading Mode must be "Custom" for the headings to be flown."""
    rel = mission_heights(m)["relative"]
    bad = np.flatnonzero((rel < -200) | (rel > 500))
    if len(bad):
        raise InputError(f"Litchi altitudes must be within -200..500 m of the take-off point; waypoint {bad[0]} is "
                         f"{rel[bad[0]]:.0f} m")
    lon, lat = _wgs84(m.crs, m.positions[:, 0], m.positions[:, 1])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LITCHI_COLUMNS)
    for k in range(len(m.positions)):
        acts = []
        if m.capture[k]:
            if m.hover_s > 0:
                acts.append((0, int(round(m.hover_s * 1000))))
            acts.append((1, 0))
        acts += [(-1, 0)] * (15 - len(acts))
        row = [f"{lat[k]:.9f}", f"{lon[k]:.9f}", f"{rel[k]:.3f}", f"{m.heading_deg[k]:.3f}", 0, 0, 2,
               f"{m.gimbal_pitch_deg[k]:.3f}"] + [v for a in acts for v in a] + \
              [0, _num(m.speed_mps), 0, 0, 0, 0, -1, -1]
        w.writerow(row)
    return buf.getvalue()


# ------------------------------------------------------------------ QGroundControl / MAVLink
def _item(command, frame, params, jump, amsl=None):
    d = {"autoContinue": True, "command": command, "doJumpId": jump, "frame": frame,
         "params": [None if (isinstance(p, float) and math.isnan(p)) else p for p in params], "type": "SimpleItem"}
    if frame == MAV_FRAME_GLOBAL:
        d.update({"AMSLAltAboveTerrain": None, "Altitude": amsl, "AltitudeMode": QGC_ALT_ABSOLUTE})
    return d


def qgc_geofence(crs: str, fence_xy) -> dict:
    """A plan's ``geoFence``: the polygon ``fence_xy`` ((m, 2), world frame; None: none) as
    one inclusion polygon of [lat, lon] vertices."""
    polygons = []
    if fence_xy is not None:
        flon, flat = _wgs84(crs, fence_xy[:, 0], fence_xy[:, 1])
        polygons.append({"inclusion": True, "polygon": [[float(a), float(b)] for a, b in zip(flat, flon)],
                         "version": 1})
    return {"circles": [], "polygons": polygons, "version": 2}


def qgc_plan_text(m: Mission, autopilot: str = "px4") -> str:
    """A QGroundControl plan: take-off at the take-off point to the first waypoint's
    altitude, then per waypoint the gimbal setpoint (executed on the way to it), the
    waypoint (hold = ``hover_s`` before a photo, yaw = heading) and an image capture,
    finally a landing at the take-off point. The geofence polygon is an inclusion fence."""
    if autopilot not in AUTOPILOTS:
        raise InputError(f"unknown autopilot {autopilot!r}; choose from {', '.join(AUTOPILOTS)}")
    h = mission_heights(m)
    if h["amsl"] is None:
        raise InputError("MAVLink altitudes are AMSL and the DEM is ellipsoidal: give the geoid undulation at the "
                         "site (--geoid-undulation, metres, ellipsoidal minus AMSL)")
    amsl = h["amsl"]
    lon, lat = _wgs84(m.crs, m.positions[:, 0], m.positions[:, 1])
    tlon, tlat = _wgs84(m.crs, m.takeoff_xyz[0], m.takeoff_xyz[1])
    tlat, tlon = float(tlat[0]), float(tlon[0])
    nan = float("nan")
    items = [_item(MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL, [0.0, 0.0, 0.0, float(m.heading_deg[0]), tlat, tlon,
                                                          float(amsl[0])], 1, float(amsl[0]))]
    shot = 0
    for k in range(len(m.positions)):
        items.append(_item(MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, MAV_FRAME_MISSION,
                           [float(m.gimbal_pitch_deg[k]), 0.0, nan, nan, 0, 0, 0], len(items) + 1))
        hold = float(m.hover_s) if m.capture[k] else 0.0
        items.append(_item(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL,
                           [hold, 0.0, 0.0, float(m.heading_deg[k]), float(lat[k]), float(lon[k]), float(amsl[k])],
                           len(items) + 1, float(amsl[k])))
        if m.capture[k]:
            shot += 1
            items.append(_item(MAV_CMD_IMAGE_START_CAPTURE, MAV_FRAME_MISSION, [0, 0.0, 1, shot, 0, 0, nan],
                               len(items) + 1))
    items.append(_item(MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL, [0.0, 0.0, 0.0, nan, tlat, tlon, float(h["takeoff_amsl"])],
                       len(items) + 1, float(h["takeoff_amsl"])))
    plan = {"fileType": "Plan", "version": 1, "groundStation": "fisherview",
            "fisherview": {"verticalReference": vertical_reference(m, "qgc-plan"), "demVerticalDatum": m.datum,
                           "datumDeclared": m.vertical_datum is not None},
            "geoFence": qgc_geofence(m.crs, m.geofence_xy), "rallyPoints": {"points": [], "version": 2},
            "mission": {"version": 2, "firmwareType": AUTOPILOTS[autopilot], "vehicleType": MAV_TYPE_QUADROTOR,
                        "cruiseSpeed": float(m.speed_mps), "hoverSpeed": float(m.speed_mps),
                        "globalPlanAltitudeMode": QGC_ALT_ABSOLUTE,
                        "plannedHomePosition": [tlat, tlon, float(h["takeoff_amsl"])], "items": items}}
    return json.dumps(plan, indent=2)


# ------------------------------------------------------------------ writing
def write_mission(path, m: Mission, fmt: str, *, drone: str = "m3e", dji_height_mode: str = "relativeToStartPoint",
                  autopilot: str = "px4", note: bool = True):
    """Write ``m`` as ``fmt`` (dji-wpml | litchi | qgc-plan) to ``path`` atomically;
    prints the assumed-datum ``note:`` on stderr when ``note`` and no datum is declared.
    Returns the vertical reference stated."""
    if fmt not in MISSION_FORMATS:
        raise InputError(f"unknown mission format {fmt!r}; choose from {', '.join(MISSION_FORMATS)}")
    if fmt == "dji-wpml":
        template, waylines = dji_wpml_texts(m, drone, dji_height_mode)
        with atomic_path(path) as tmp:
            with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
                z.writestr("wpmz/template.kml", template)
                z.writestr("wpmz/waylines.wpml", waylines)
    else:
        text = litchi_csv_text(m) if fmt == "litchi" else qgc_plan_text(m, autopilot)
        with atomic_path(path) as tmp:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
    if note and m.vertical_datum is None:
        print(assumed_datum_note(), file=sys.stderr)
    return vertical_reference(m, fmt, dji_height_mode)
