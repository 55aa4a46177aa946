"""Multirotor with a gimbal: its limits, the gimbal's reach, and the travel time between views.

World frame as everywhere (working projected CRS, metres, x east, y north, z up). Headings
here are **compass** headings: degrees clockwise from north (what DJI, Litchi and MAVLink
missions take), unlike the body frame's yaw (counter-clockwise from east, radians).

Travel model of one leg from view A to view B (straight line): the horizontal distance d
is flown with a trapezoidal speed profile (accelerate at a to the cruise speed v, cruise,
decelerate), the height change at the climb or descent rate, and the heading change at
the yaw rate, all at the same time, so the leg takes the longest of the three:

* horizontal, stopping at both ends (hover capture): ``d / v + v / a`` when ``d >= v² / a``,
  else ``2 sqrt(d / a)`` (a triangle profile that never reaches v);
* horizontal, flying through (no stop at views): ``d / v``;
* vertical: ``dz / climb`` up, ``-dz / descent`` down;
* yaw: the smaller angle between the headings over the yaw rate.

A view's capture time (hover: settle and photo; fly-through: the photo) is added per view
by the tour, not by the leg.

*Interval photos* (:func:`interval_photos`, the tour's ``--photo-interval``): the camera's
interval timer also fires along a view-to-view leg, every S seconds after leaving a view,
the last one at least S before the next view's photo (a camera cannot trigger faster).
The three motions are spread evenly over the leg, so a photo at time t of a leg of
duration T is at the fraction f = t / T of the straight line, its heading turned by f of
the short way between the two views' headings and its gimbal pitch f of the way. Taking
them adds no time: the aircraft does not slow down for them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._config_tour import MultirotorConfig
from .errors import InputError

__all__ = ["Multirotor", "leg_time_s", "travel_time_matrix", "heading_from_world_from_camera",
           "gimbal_view", "world_from_camera_gimbal", "interval_photos"]


@dataclass(frozen=True)
class Multirotor(MultirotorConfig):
    """A multirotor's limits (fields, defaults and validation:
    :class:`~fisherview._config_tour.MultirotorConfig`) and its motion model."""

    def horizontal_time_s(self, d_m, stop: bool = True) -> np.ndarray:
        """Time to fly ``d_m`` (array) horizontally: trapezoid from rest to rest when
        ``stop``, else at the cruise speed."""
        d = np.abs(np.asarray(d_m, dtype=np.float64))
        v, a = self.cruise_speed_mps, self.acceleration_mps2
        if not stop:
            return d / v
        return np.where(d >= v * v / a, d / v + v / a, 2.0 * np.sqrt(d / a))

    def vertical_time_s(self, dz_m) -> np.ndarray:
        """Time for a height change ``dz_m`` (array, + up)."""
        dz = np.asarray(dz_m, dtype=np.float64)
        return np.where(dz >= 0, dz / self.climb_rate_mps, -dz / self.descent_rate_mps)

    def yaw_time_s(self, from_deg, to_deg) -> np.ndarray:
        """Time to turn between two compass headings (arrays, degrees), the short way."""
        dh = np.abs((np.asarray(to_deg, dtype=np.float64) - np.asarray(from_deg, dtype=np.float64) + 180.0)
                    % 360.0 - 180.0)
        return dh / self.yaw_rate_deg_s

    def gimbal_reaches(self, pitch_deg) -> np.ndarray:
        """Which gimbal pitches (array, degrees) lie in the gimbal's range."""
        p = np.asarray(pitch_deg, dtype=np.float64)
        return (p >= self.gimbal_pitch_min_deg - 1e-9) & (p <= self.gimbal_pitch_max_deg + 1e-9)


def leg_time_s(vehicle: Multirotor, p_from, p_to, heading_from_deg=0.0, heading_to_deg=0.0,
               stop: bool | None = None) -> np.ndarray:
    """Time of the straight legs ``p_from`` -> ``p_to`` (arrays (..., 3), world frame,
    broadcast), seconds; ``stop`` defaults to the vehicle's capture mode (hover: stop)."""
    a = np.asarray(p_from, dtype=np.float64)
    b = np.asarray(p_to, dtype=np.float64)
    stop = vehicle.capture == "hover" if stop is None else stop
    d = np.hypot(b[..., 0] - a[..., 0], b[..., 1] - a[..., 1])
    return np.maximum(np.maximum(vehicle.horizontal_time_s(d, stop), vehicle.vertical_time_s(b[..., 2] - a[..., 2])),
                      vehicle.yaw_time_s(heading_from_deg, heading_to_deg))


def travel_time_matrix(vehicle: Multirotor, P, heading_deg, stop: bool | None = None) -> np.ndarray:
    """Leg times (n, n), seconds: entry [i, j] flies from view i to view j (not
    symmetric: climbing and descending differ)."""
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    h = np.asarray(heading_deg, dtype=np.float64).reshape(-1)
    return leg_time_s(vehicle, P[:, None, :], P[None, :, :], h[:, None], h[None, :], stop)


def heading_from_world_from_camera(R) -> tuple[np.ndarray, np.ndarray]:
    """Compass heading and gimbal pitch (degrees) of cameras ``R`` (n, 3, 3) on a
    gimbal with yaw and pitch only: the heading is that of the optical axis (of the
    image top for a nadir view), the pitch its elevation (-90 = nadir).

    The camera's roll about its optical axis is not reproducible by a yaw/pitch gimbal;
    :func:`world_from_camera_gimbal` of the returned angles gives the pose flown."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    axis = R[:, :, 2]
    up = -R[:, :, 1]                                 # image top
    pitch = np.degrees(np.arcsin(np.clip(axis[:, 2], -1.0, 1.0)))
    horiz = np.hypot(axis[:, 0], axis[:, 1])
    ex = np.where(horiz > 1e-6, axis[:, 0], up[:, 0])
    ny = np.where(horiz > 1e-6, axis[:, 1], up[:, 1])
    heading = np.degrees(np.arctan2(ex, ny)) % 360.0
    return heading, pitch


def world_from_camera_gimbal(heading_deg: float, pitch_deg: float) -> np.ndarray:
    """``world_from_camera`` (3, 3) of a yaw/pitch gimbal camera: optical axis at compass
    ``heading_deg`` and elevation ``pitch_deg`` (-90 nadir, 0 horizon), image rows level
    (image right horizontal, to the right of the heading)."""
    if not (-90.0 - 1e-9 <= pitch_deg <= 90.0 + 1e-9):
        raise InputError(f"a gimbal pitch must be within -90..90 degrees, got {pitch_deg}")
    h, p = math.radians(heading_deg), math.radians(pitch_deg)
    fwd = np.array([math.sin(h), math.cos(h), 0.0])          # horizontal heading direction
    right = np.array([math.cos(h), -math.sin(h), 0.0])
    axis = math.cos(p) * fwd + math.sin(p) * np.array([0.0, 0.0, 1.0])
    down_img = np.cross(axis, right)                          # camera y = z x x
    return np.column_stack([right, down_img, axis])


def gimbal_view(position, heading_deg: float, pitch_deg: float):
    """The :class:`~fisherview.camera.Viewpoint` of a gimbal camera at ``position``."""
    from .camera import Viewpoint
    return Viewpoint(position, world_from_camera_gimbal(heading_deg, pitch_deg))


def interval_photos(vehicle: Multirotor, a, b, heading_a_deg: float, heading_b_deg: float, pitch_a_deg: float,
                    pitch_b_deg: float, interval_s: float):
    """The interval photos of the leg from view ``a`` to view ``b`` (positions (3,), world
    frame; module docstring): positions (k, 3), compass headings (k,), gimbal pitches (k,)
    and seconds after leaving ``a`` (k,). None of them when ``interval_s`` is None."""
    if interval_s is None:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0)
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    T = float(leg_time_s(vehicle, a, b, heading_a_deg, heading_b_deg))
    k = int(math.floor(T / interval_s + 1e-9)) - 1        # the last at least one interval before b's photo
    t = interval_s * np.arange(1, k + 1, dtype=np.float64) if k > 0 else np.zeros(0)
    f = t / T if T > 0 else t
    dh = (heading_b_deg - heading_a_deg + 180.0) % 360.0 - 180.0
    return (a[None, :] + f[:, None] * (b - a)[None, :], (heading_a_deg + f * dh) % 360.0,
            pitch_a_deg + f * (pitch_b_deg - pitch_a_deg), t)
