"""The multirotor's limits and the view tour's configuration (``fisherview tour``), part of
the one configuration tree (:mod:`fisherview.config` holds the fixed-wing parts)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from ._config_base import Config, check_bound_floor
from .errors import InputError

__all__ = ["MultirotorConfig", "TourConfig", "parse_latlon", "parse_takeoff"]


def _positive(name: str, v: float, unit: str):
    if not (v > 0) or not math.isfinite(v):
        raise InputError(f"multirotor {name} must be a positive number of {unit}, got {v}")


@dataclass(frozen=True)
class MultirotorConfig(Config):
    """A multirotor with a gimbal (defaults: a DJI Mavic 3 Enterprise flying a survey);
    :class:`~fisherview.multirotor.Multirotor` adds the motion model to these fields.
    SI units; angles in degrees."""

    cruise_speed_mps: float = 8.0
    """Horizontal speed between views, m/s (at most ``max_speed_mps``)."""
    max_speed_mps: float = 15.0
    """Maximum horizontal speed, m/s."""
    acceleration_mps2: float = 2.0
    """Horizontal acceleration and deceleration, m/s²."""
    yaw_rate_deg_s: float = 60.0
    """Heading rate, degrees per second."""
    climb_rate_mps: float = 4.0
    """Climb rate, m/s."""
    descent_rate_mps: float = 3.0
    """Descent rate, m/s."""
    gimbal_pitch_min_deg: float = -90.0
    """Lowest gimbal pitch, degrees (-90: nadir)."""
    gimbal_pitch_max_deg: float = 0.0
    """Highest gimbal pitch, degrees (0: the horizon)."""
    capture: str = "hover"
    """``hover`` (stop at each view, settle, photo) or ``fly-through`` (photo without stopping)."""
    hover_s: float = 1.0
    """Hover mode: time at each view (settling and the photo), seconds."""
    photo_s: float = 0.5
    """Fly-through mode: time a photo adds at each view, seconds."""
    battery_s: float = 1500.0
    """Usable flight time per battery (the reserve already taken off), seconds."""
    takeoff: str | None = None
    """Take-off point ``LAT,LON[,ALT]`` (WGS84 degrees; ALT metres in the DEM's datum, default the ground);
    None: the ROI's south-west corner cell."""
    CHOICES: ClassVar[dict] = {"capture": ("hover", "fly-through")}

    def to_dict(self) -> dict:
        d = super().to_dict()
        if d["takeoff"] is None:
            del d["takeoff"]
        return d

    def validate(self):
        for name, unit in (("cruise_speed_mps", "m/s"), ("max_speed_mps", "m/s"), ("acceleration_mps2", "m/s²"),
                           ("yaw_rate_deg_s", "degrees per second"), ("climb_rate_mps", "m/s"),
                           ("descent_rate_mps", "m/s"), ("battery_s", "seconds")):
            _positive(name, getattr(self, name), unit)
        if self.cruise_speed_mps > self.max_speed_mps:
            raise InputError(f"multirotor cruise speed {self.cruise_speed_mps:g} m/s exceeds its maximum speed "
                             f"{self.max_speed_mps:g} m/s")
        lo, hi = self.gimbal_pitch_min_deg, self.gimbal_pitch_max_deg
        if not (-180.0 <= lo <= hi <= 90.0):
            raise InputError(f"gimbal pitch range must satisfy -180 <= min <= max <= 90 degrees, got {lo:g}..{hi:g}")
        if self.capture not in self.CHOICES["capture"]:
            raise InputError(f"multirotor capture must be hover or fly-through, got {self.capture!r}")
        for name in ("hover_s", "photo_s"):
            v = getattr(self, name)
            if not (v >= 0) or not math.isfinite(v):
                raise InputError(f"multirotor {name} must be >= 0 seconds, got {v}")
        if self.takeoff is not None:
            parse_takeoff(self.takeoff)

    @property
    def capture_s(self) -> float:
        """Time each view adds at its position, seconds."""
        return self.hover_s if self.capture == "hover" else self.photo_s


def parse_takeoff(text: str) -> tuple[float, float, float | None]:
    """``LAT,LON[,ALT]`` (degrees; ALT metres in the DEM's datum, None when not given)."""
    parts = str(text).split(",")
    if len(parts) not in (2, 3):
        raise InputError(f"the take-off point takes LAT,LON[,ALT], got {text!r}")
    lat, lon = parse_latlon(",".join(parts[:2]), "take-off point")
    if len(parts) == 2:
        return lat, lon, None
    try:
        alt = float(parts[2])
    except ValueError:
        raise InputError(f"the take-off altitude must be metres, got {parts[2]!r}") from None
    if not math.isfinite(alt):
        raise InputError(f"the take-off altitude must be finite, got {parts[2]!r}")
    return lat, lon, alt


def parse_latlon(text: str, what: str) -> tuple[float, float]:
    """``LAT,LON`` in degrees; InputError when it is not one."""
    try:
        lat, lon = (float(v) for v in str(text).split(","))
    except ValueError:
        raise InputError(f"the {what} takes LAT,LON in degrees, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise InputError(f"the {what} {text} is not a latitude,longitude")
    return lat, lon


#: the shortest interval photos may be apart, seconds (DJI's Mavic 3E and P1 trigger every 0.7 s at best)
MIN_PHOTO_INTERVAL_S = 0.7


def _default_safety():
    from .config import SafetyConfig
    return SafetyConfig(clearance_m=30.0, max_agl_m=120.0, geofence_margin_m=100.0)


def _scenario():
    from .config import ScenarioConfig
    return ScenarioConfig()


def _camera():
    from .config import CameraConfig
    return CameraConfig()


@dataclass(frozen=True)
class TourConfig(Config):
    """``fisherview tour``: a multirotor's views and their tour over batteries
    (:mod:`fisherview.planners.tour`). ``config.yaml`` is :meth:`to_dict` plus
    ``command: tour``."""

    scenario: "ScenarioConfig" = field(default_factory=_scenario)
    """Terrain, ROI, resolution, seed."""
    camera: "CameraConfig" = field(default_factory=_camera)
    """The pinhole camera (set from ``camera_preset``)."""
    camera_preset: str | None = "dji-mavic3e"
    """Bundled camera preset: its gimbal range (a preset without one is body-fixed)."""
    vehicle: MultirotorConfig = field(default_factory=lambda: MultirotorConfig(capture="fly-through"))
    """The multirotor (its gimbal range is replaced by the preset's); photos flown through,
    as the baselines take theirs (``--capture hover`` stops at each view)."""
    safety: "SafetyConfig" = field(default_factory=_default_safety)
    """Terrain clearance, height ceiling (120 m: the usual legal limit) and geofence margin."""
    planner: str = "fisher"
    """``fisher`` (views by Fisher gain per second), or the DJI-style baselines ``nadir-grid``
    and ``oblique`` (the nadir grid plus four oblique grids), flown through at the accuracy's height."""
    metric: str = "fisher-matched"
    """Fisher planner's utility: ``fisher-matched`` (only the observations feature matching
    can use, in tracks of 3 or more, :mod:`fisherview.matching`; the default since session
    15, measured best), ``fisher-matched-pairs`` (tracks of 2 count, the model before
    session 18) or ``fisher`` (the paper's information)."""
    selection: str = "nearest"
    """Fisher planner's view cost: ``nearest`` (the flight from the last view chosen,
    :func:`~fisherview.planners.tour.select_views`) or ``insertion`` (the cheapest detour
    into the routes built so far, :mod:`fisherview.planners.insertion`)."""
    accuracy_m: float = 0.1
    """Vertical accuracy required, metres: the views' height range and the completion bound."""
    batteries: int = 1
    """Batteries (flights) available."""
    candidates: int = 2000
    """Candidate views drawn (4,000 did no better on the calibration seeds)."""
    max_views: int | None = None
    """At most this many views; None: until complete or out of batteries."""
    agl_range_m: tuple[float, ...] | None = None
    """Fisher planner's candidate heights above ground ``(lo, hi)``, metres, drawn uniformly;
    the baselines fly at ``hi``. None: ``hi`` the accuracy's height capped 20 m below the
    ceiling, ``lo`` the larger of 0.6 ``hi`` and the clearance plus 5 m."""
    max_tilt_deg: float = 45.0
    """Oblique views: gimbal pitch from -90 up to -90 + this, degrees (0: nadir only). 45: the
    fastest on the calibration seeds (fast judge; against 30, 40, 50 and 60). COLMAP on a
    result seed saw it far ahead of 30 on the slope and behind on Hinwil (README)."""
    complete_fraction: float = 0.98
    """Stop when this ROI fraction has a bound below ``complete_bound_m`` (the survey's 0.98)."""
    complete_bound_m: float | None = None
    """Completion bound, metres; None: :data:`~fisherview.requirement.COMPLETE_FACTOR` (a quarter)
    of the accuracy, the survey's rule (the bound runs ahead of the judges: stopping at the
    accuracy itself left the judge at 0.76-0.87 completeness on the calibration seeds)."""
    bound_floor_m: float = 0.0
    """Fisher planner (matched metrics): a view's gain counts each cell's bound only down to
    this, metres (:class:`~fisherview.matching.MatchedFisherUtility`'s ``floor_m``); 0: the
    paper's gain."""
    photo_interval_s: float | None = None
    """Interval photos: the camera's timer also takes a photo every this many seconds along
    each leg between views (:func:`~fisherview.multirotor.interval_photos`; at least
    :data:`MIN_PHOTO_INTERVAL_S`); the nearest selection commits them with each view. None:
    photos at the views only."""
    density_range_m: float | None = None
    """Fisher planner's feature-density distance (``InformationMap(density_range_m=)``: a view
    from farther carries (d_ref / d)² of its information), metres; None: the paper's model."""
    side_overlap: float = 0.7
    """Baselines: overlap of neighbouring lanes' footprints (DJI's default 70 %)."""
    forward_overlap: float = 0.8
    """Baselines: overlap of consecutive photos along a lane (DJI's default 80 %)."""
    oblique_pitch_deg: float = -45.0
    """Baseline ``oblique``: gimbal pitch of the four oblique grids, degrees (DJI's default -45)."""
    evaluator: str = "none"
    """``fast``: judge the views with the fast evaluator (precision / completeness at the accuracy)."""
    solver: str = "auto"
    """Ordering: ``auto`` (OR-Tools, else PyVRP when OR-Tools is missing, else 2-opt),
    ``ortools``, ``pyvrp``, ``2-opt``."""
    receding: bool = False
    """Receding horizon (:mod:`fisherview.planners.receding`): replan after each battery from the views flown."""
    replan_every: int | None = None
    """Receding horizon: replan after every this many views too (implies ``receding``); None: after each battery."""
    vertical_datum: str | None = None
    """The DEM's vertical datum, ``AMSL`` or ``ellipsoidal``; None: assumed AMSL (a note says so)."""
    geoid_undulation_m: float | None = None
    """N at the site, ellipsoidal minus AMSL height, metres (to convert between them)."""

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["command"] = "tour"
        for k in ("max_views", "vertical_datum", "geoid_undulation_m", "replan_every", "complete_bound_m",
                  "density_range_m", "agl_range_m", "photo_interval_s"):
            if d[k] is None:
                del d[k]
        if not d["receding"]:      # one-shot tours keep the config.yaml they had
            del d["receding"]
        if d["selection"] == "nearest":
            del d["selection"]
        return d

    @property
    def replans(self) -> bool:
        """The receding-horizon variant is asked for (``receding`` or ``replan_every``)."""
        return bool(self.receding) or self.replan_every is not None

    def validate(self):
        if not (self.accuracy_m > 0) or not math.isfinite(self.accuracy_m):
            raise InputError(f"the accuracy must be a positive number of metres, got {self.accuracy_m}")
        if self.batteries < 1:
            raise InputError(f"a tour needs at least one battery, got {self.batteries}")
        if self.candidates < 1:
            raise InputError(f"a tour needs at least one candidate view, got {self.candidates}")
        if self.max_views is not None and self.max_views < 1:
            raise InputError(f"--max-views must be at least 1, got {self.max_views}")
        if not (0 <= self.max_tilt_deg <= 90):
            raise InputError(f"the oblique tilt must be within 0..90 degrees from nadir, got {self.max_tilt_deg}")
        for name in ("complete_bound_m", "density_range_m"):
            v = getattr(self, name)
            if v is not None and (not (v > 0) or not math.isfinite(v)):
                raise InputError(f"{name} must be a positive number of metres, got {v}")
        v = self.photo_interval_s
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                              or v < MIN_PHOTO_INTERVAL_S):
            raise InputError(f"--photo-interval must be at least {MIN_PHOTO_INTERVAL_S:g} s (the fastest trigger of "
                             f"the survey cameras), got {v!r}")
        if self.agl_range_m is not None:
            r = self.agl_range_m
            if (isinstance(r, (str, bytes)) or len(r) != 2 or
                    not all(isinstance(v, (int, float)) and math.isfinite(v) for v in r) or not (0 < r[0] <= r[1])):
                raise InputError(f"the candidates' height range takes LO,HI metres above ground with 0 < LO <= HI, "
                                 f"got {r!r}")
        if not (0 < self.complete_fraction <= 1):
            raise InputError(f"the completion fraction must be in (0, 1], got {self.complete_fraction}")
        if self.planner not in ("fisher", "nadir-grid", "oblique"):
            raise InputError(f"unknown tour planner {self.planner!r}; choose fisher, nadir-grid or oblique")
        if self.metric not in ("fisher", "fisher-matched", "fisher-matched-pairs"):
            raise InputError(f"unknown tour metric {self.metric!r}; choose fisher, fisher-matched or "
                             "fisher-matched-pairs")
        check_bound_floor(self.bound_floor_m, 2.0 * self.accuracy_m, self.metric)    # the clamp: twice the accuracy
        if self.selection not in ("nearest", "insertion"):
            raise InputError(f"unknown tour selection {self.selection!r}; choose nearest or insertion")
        if self.selection != "nearest" and self.replans:
            raise InputError("the receding horizon continues each battery from the last view flown (selection "
                             "nearest); drop --receding / --replan-every or use --selection nearest")
        if self.evaluator not in ("none", "fast"):
            raise InputError(f"unknown evaluator {self.evaluator!r}; choose none or fast")
        if self.solver not in ("auto", "pyvrp", "ortools", "2-opt"):
            raise InputError(f"unknown solver {self.solver!r}; choose auto, pyvrp, ortools or 2-opt")
        if not isinstance(self.receding, bool):
            raise InputError(f"receding must be true or false, got {self.receding!r}")
        if self.replan_every is not None and (isinstance(self.replan_every, bool) or
                                              not isinstance(self.replan_every, int) or self.replan_every < 1):
            raise InputError(f"--replan-every must be a whole number of views >= 1, got {self.replan_every!r}")
        if self.replans and self.planner != "fisher":
            raise InputError(f"the receding horizon replans the Fisher planner's views; the {self.planner} baseline "
                             "flies a fixed pattern (drop --receding / --replan-every or use --planner fisher)")
        if self.vertical_datum is not None and self.vertical_datum not in ("AMSL", "ellipsoidal"):
            raise InputError(f"unknown vertical datum {self.vertical_datum!r}; choose AMSL or ellipsoidal")
