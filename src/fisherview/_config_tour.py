"""The multirotor's limits and the view tour's configuration (``fisherview tour``), part of
the one configuration tree (:mod:`fisherview.config` holds the fixed-wing parts)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from ._config_base import Config
from .errors import InputError

__all__ = ["MultirotorConfig"]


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
    """Take-off point ``LAT,LON`` (WGS84 degrees); None: the ROI's south-west corner."""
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
            parse_latlon(self.takeoff, "take-off point")

    @property
    def capture_s(self) -> float:
        """Time each view adds at its position, seconds."""
        return self.hover_s if self.capture == "hover" else self.photo_s


def parse_latlon(text: str, what: str) -> tuple[float, float]:
    """``LAT,LON`` in degrees; InputError when it is not one."""
    try:
        lat, lon = (float(v) for v in str(text).split(","))
    except ValueError:
        raise InputError(f"the {what} takes LAT,LON in degrees, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise InputError(f"the {what} {text} is not a latitude,longitude")
    return lat, lon
