"""Fixed-wing vehicle: Dubins-airplane motion primitives and the camera poses along them.

State ``(x, y, z, heading)`` in the world frame (metres; heading = course of the air
velocity, radians counter-clockwise from east). A primitive flies for ``duration`` s at
constant turn rate ``omega`` (rad/s, + = left) and climb rate ``climb`` (m/s) through an
air mass moving with the constant ``wind`` (m/s, east/north). Airspeed is constant; the
horizontal air speed is ``sqrt(v² - climb²)``.

Camera attitude: roll = coordinated-turn bank ``atan(v ω / g)`` (right turn = right wing
down), pitch = flight-path angle ``asin(climb / v)``, yaw = heading (the body points
into the air flow, so with wind the camera is crabbed against the ground track); with a
gimbal the camera stays nadir with the image top along the heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .camera import world_from_camera_from_attitude
from .config import G, VehicleConfig
from .errors import InputError

__all__ = ["FixedWing", "Maneuver", "maneuver_set", "propagate", "sample_poses", "G"]


@dataclass(frozen=True)
class FixedWing(VehicleConfig):
    """Dubins-airplane limits (SI units; the paper's aircraft by default): the fields,
    their defaults and their validation are :class:`~fisherview.config.VehicleConfig`'s.

    airspeed_mps > 0; min_turn_radius_m must be flyable with the bank limit:
    ``R >= v² / (g tan(max_bank))``; climb_rates_mps, each |c| < airspeed.
    """

    @property
    def max_turn_rate(self) -> float:
        """rad/s at the minimum radius."""
        return self.airspeed_mps / self.min_turn_radius_m

    def bank_rad(self, omega: float) -> float:
        """Coordinated-turn bank for turn rate ``omega`` (+ left); right wing down is +."""
        return -math.atan(self.airspeed_mps * omega / G)


@dataclass(frozen=True)
class Maneuver:
    omega: float   # rad/s, + = left
    climb: float   # m/s

    @property
    def label(self) -> str:
        turn = "S" if self.omega == 0 else ("L" if self.omega > 0 else "R")
        return f"{turn}{'+' if self.climb > 0 else ('-' if self.climb < 0 else '0')}{abs(self.omega):.3f}"


def maneuver_set(vehicle: FixedWing, kind: str = "9") -> list[Maneuver]:
    """Symmetric primitive sets.

    * ``"9"``: straight, left and right at the minimum radius, each climbing, level and
      descending (3 x 3 = 9).
    * ``"7"``: the paper's count, symmetric: straight climbing/level/descending, and
      level left and right turns at the minimum radius and at twice it.
    * ``"5"``: straight climbing/level/descending, level left and right turns.
    * ``"15"``: straight, left and right at the minimum radius and at twice it, each
      climbing, level and descending (5 x 3 = 15).
    """
    w = vehicle.max_turn_rate
    rates = vehicle.climb_rates_mps
    climb_hi = max(rates)
    climb_lo = min(rates)
    if kind == "9":
        return [Maneuver(o, c) for o in (0.0, w, -w) for c in rates]
    if kind == "15":
        return [Maneuver(o, c) for o in (0.0, w / 2, -w / 2, w, -w) for c in rates]
    if kind == "7":
        return [Maneuver(0.0, climb_hi), Maneuver(0.0, 0.0), Maneuver(0.0, climb_lo), Maneuver(w, 0.0),
                Maneuver(-w, 0.0), Maneuver(w / 2, 0.0), Maneuver(-w / 2, 0.0)]
    if kind == "5":
        return [Maneuver(0.0, climb_hi), Maneuver(0.0, 0.0), Maneuver(0.0, climb_lo), Maneuver(w, 0.0),
                Maneuver(-w, 0.0)]
    raise InputError(f"unknown maneuver set {kind!r}; choose 9, 15, 7 or 5")


@nb.njit(cache=True)
def _propagate(x, y, z, psi, omega, climb, v, wx, wy, t):
    vh = math.sqrt(max(v * v - climb * climb, 0.0))
    if abs(omega) < 1e-12:
        nx = x + vh * math.cos(psi) * t
        ny = y + vh * math.sin(psi) * t
        npsi = psi
    else:
        npsi = psi + omega * t
        nx = x + vh / omega * (math.sin(npsi) - math.sin(psi))
        ny = y - vh / omega * (math.cos(npsi) - math.cos(psi))
    return nx + wx * t, ny + wy * t, z + climb * t, npsi


def propagate(state, m: Maneuver, vehicle: FixedWing, times, wind=(0.0, 0.0)) -> np.ndarray:
    """States (n, 4) = (x, y, z, heading) at ``times`` (s) after ``state``."""
    x, y, z, psi = state
    out = np.empty((len(times), 4))
    for k, t in enumerate(times):
        out[k] = _propagate(x, y, z, psi, m.omega, m.climb, vehicle.airspeed_mps, wind[0], wind[1], float(t))
    return out


def attitude_rpy(m: Maneuver, vehicle: FixedWing, heading: float, gimbal: bool = False):
    """(roll, pitch, yaw) of the camera carrier in radians."""
    if gimbal:
        return 0.0, 0.0, heading
    return vehicle.bank_rad(m.omega), math.asin(m.climb / vehicle.airspeed_mps), heading


def sample_poses(state, m: Maneuver, vehicle: FixedWing, times, wind=(0.0, 0.0), gimbal=False):
    """Camera positions (n, 3) and world_from_camera rotations (n, 3, 3) along a primitive."""
    S = propagate(state, m, vehicle, times, wind)
    R = np.empty((len(times), 3, 3))
    for k in range(len(times)):
        roll, pitch, yaw = attitude_rpy(m, vehicle, S[k, 3], gimbal)
        R[k] = world_from_camera_from_attitude(roll, pitch, yaw)
    return S[:, :3].copy(), R, S


@nb.njit(cache=True)
def sample_segment(x, y, z, psi, omega, climb, v, wx, wy, duration, step_m):
    """States (n, 4) along a primitive, at most ``step_m`` apart horizontally, both
    ends included."""
    vh = math.sqrt(max(v * v - climb * climb, 0.0))
    gs = vh + math.sqrt(wx * wx + wy * wy)
    n = max(2, int(math.ceil(duration * gs / step_m)) + 1)
    out = np.empty((n, 4))
    for k in range(n):
        t = duration * k / (n - 1)
        a, b, c, d = _propagate(x, y, z, psi, omega, climb, v, wx, wy, t)
        out[k, 0] = a
        out[k, 1] = b
        out[k, 2] = c
        out[k, 3] = d
    return out
