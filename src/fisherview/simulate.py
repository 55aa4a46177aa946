"""Closed-loop simulated survey flights, with no I/O: no files, no printing.

* The **active** flight replans every segment from the true state (receding horizon) in
  a constant wind the planner knows. :class:`ActiveFlight` is a stepping object: the job
  calls :meth:`ActiveFlight.step` once per planning cycle and saves
  :meth:`ActiveFlight.snapshot` (plain arrays) after each; a new flight continues
  exactly from such a snapshot with :meth:`ActiveFlight.restore`.
* The **coverage** lawnmower (a :class:`~fisherview.planners.coverage.CoveragePlan`) is
  flown by an L1 path-following law with altitude hold (:func:`fly_coverage`), so wind
  pushes it off its lanes.
* :func:`safe_start` finds the start state; it reports how far it had to move inwards
  as data, the caller decides what to tell the user.

Trajectory rows are ``(t, x, y, z, roll, pitch, yaw)`` (s, m, rad); images are positions
(n, 3), ``world_from_camera`` rotations (n, 3, 3) and times (n,).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .camera import attitude_from_world_from_camera, quaternion_from_matrix, world_from_camera_from_attitude
from .errors import InputError
from .vehicle import Maneuver, sample_poses, sample_segment

__all__ = ["seed_start", "start_state", "safe_start", "ActiveFlight", "Flight", "fly_coverage", "pose_rows", "L1_DISTANCE_M",
           "GUIDANCE_STEP_S"]

#: L1 guidance look-ahead distance, metres
L1_DISTANCE_M = 40.0
#: integration step of the coverage flight, seconds (trajectory rows every 5 steps)
GUIDANCE_STEP_S = 0.1
#: proportional gain of the coverage flight's altitude hold, 1/s (on top of the plan's climb rate)
ALTITUDE_GAIN = 0.5


@dataclass
class Flight:
    """A flown survey: trajectory rows, the images and the planner's record."""

    traj: list                 # (t, x, y, z, roll, pitch, yaw) rows, s / m / rad
    P: np.ndarray              # (n, 3) image positions, m
    R: np.ndarray              # (n, 3, 3) world_from_camera
    t: np.ndarray              # (n,) image times, s
    modes: list = field(default_factory=list)   # active: "plan" | "previous" | "loiter" per cycle


#: the golden ratio's fractional part: consecutive multiples fill [0, 1) evenly
_PHI = 0.6180339887498949
CORNERS = ("sw", "se", "ne", "nw")


def seed_start(seed: int) -> tuple[str, float]:
    """The start an experiment's ``seed`` stands for: the corner ``seed mod 4`` and the
    fraction ``frac((seed // 4) phi)`` of the way along its edge, so every seed flies from
    its own place (seeds 0-3 start at the corners, as before this rule; seed 4 no longer
    repeats seed 0, nor calibration seed 100 result seed 0)."""
    seed = int(seed)
    return CORNERS[seed % 4], round(((seed // 4) * _PHI) % 1.0, 6)


def start_state(terrain, corner: str, agl: float, along_edge: float = 0.0) -> np.ndarray:
    """A corner of the ROI (sw, se, ne, nw), or the point ``along_edge`` of the way from
    it along its edge counter-clockwise around the ROI, ``agl`` metres above ground,
    heading along that edge: (x, y, z, heading)."""
    x0, y0, x1, y1 = terrain.roi_bounds
    corners = {"sw": (x0, y0, 0.0), "se": (x1, y0, math.pi / 2), "ne": (x1, y1, math.pi),
               "nw": (x0, y1, -math.pi / 2)}
    if corner not in corners:
        raise InputError(f"unknown start corner {corner!r}; choose sw, se, ne or nw")
    if not (0.0 <= along_edge < 1.0):
        raise InputError(f"the start's fraction along the edge must be in [0, 1), got {along_edge}")
    x, y, psi = corners[corner]
    edge = (x1 - x0) if corner in ("sw", "ne") else (y1 - y0)
    x += along_edge * edge * math.cos(psi)
    y += along_edge * edge * math.sin(psi)
    ground = float(terrain.height_at(x, y))
    if not math.isfinite(ground):
        ground = float(np.nanmax(terrain.elevation))
    return np.array([x, y, ground + agl, psi])


def safe_start(loiter_is_safe, terrain, corner: str, agl: float, step_m: float,
               along_edge: float = 0.0) -> tuple[np.ndarray, float]:
    """The requested start (:func:`start_state`), or the first point inwards towards the
    ROI's centre (steps of ``step_m``, up to half the distance) from which a loiter circle
    is safe (``loiter_is_safe(state) -> bool``). Returns (state, metres moved inwards)."""
    state = start_state(terrain, corner, agl, along_edge)
    x0, y0, x1, y1 = terrain.roi_bounds
    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    d = c - state[:2]
    dist = float(np.hypot(*d))
    k = 0
    while True:
        moved = min(k * step_m, dist / 2)
        p = state[:2] + d / max(dist, 1e-9) * moved
        ground = float(terrain.height_at(*p))
        cand = np.array([p[0], p[1], ground + agl, state[3]])
        if math.isfinite(ground) and loiter_is_safe(cand):
            return cand, (moved if k else 0.0)
        if moved >= dist / 2:
            raise InputError(f"no safe start near the {corner} corner at {agl:g} m above ground (no loiter circle "
                             f"fits within the clearance, height and geofence limits): raise --start-agl, widen "
                             f"--geofence-margin or choose another corner")
        k += 1


class ActiveFlight:
    """The active survey, one planning cycle per :meth:`step`.

    ``planner`` is an :class:`~fisherview.planners.active.ActivePlanner` whose utility
    works on ``imap``; the flight stops after ``duration_s`` or once ``complete_fraction``
    of the ROI has a bound below ``complete_bound_m``.
    """

    def __init__(self, planner, imap, wind, duration_s: float, complete_bound_m: float, complete_fraction: float,
                 start: np.ndarray):
        self.planner = planner
        self.imap = imap
        self.vehicle = planner.vehicle
        self.wind = wind
        self.segment_s = planner.config.segment_s
        self.gimbal = planner.config.gimbal
        self.n_cycles = int(math.ceil(duration_s / self.segment_s))
        self.bound_m, self.fraction = complete_bound_m, complete_fraction
        self.cycle = 0
        self.t = 0.0
        self.state = start
        self.traj: list = []
        self.views_P: list = []
        self.views_R: list = []
        self.views_t: list = []
        self.modes: list = []
        self.done = False

    @property
    def finished(self) -> bool:
        return self.done or self.cycle >= self.n_cycles

    def _complete(self) -> bool:
        return self.imap.fraction_below(self.bound_m) >= self.fraction

    def step(self):
        """Plan from the current state, fly the first segment, commit its images.
        Returns the planner's :class:`~fisherview.planners.active.PlanResult`."""
        planner, vehicle, wind, state = self.planner, self.vehicle, self.wind, self.state
        plan = planner.plan(state)
        m = plan.maneuvers[0]
        path = sample_segment(state[0], state[1], state[2], state[3], m.omega, m.climb, vehicle.airspeed_mps,
                              wind[0], wind[1], self.segment_s, planner.safety.step_m)
        tt = np.linspace(0.0, self.segment_s, len(path))
        if self.gimbal:
            roll, pitch = 0.0, 0.0
        else:
            roll, pitch = vehicle.bank_rad(m.omega), math.asin(m.climb / vehicle.airspeed_mps)
        t = self.t
        for k in range(len(path) - 1):
            self.traj.append((t + tt[k], path[k, 0], path[k, 1], path[k, 2], roll, pitch, path[k, 3]))
        P, R, _ = sample_poses(state, m, vehicle, planner.view_times, wind, self.gimbal)
        planner.commit(P, R)
        self.views_P.append(P)
        self.views_R.append(R)
        self.views_t.append(t + planner.view_times)
        self.modes.append(plan.mode)
        self.state = path[-1].copy()
        self.t = t + self.segment_s
        self.cycle += 1
        self.done = self._complete()
        return plan

    @property
    def n_images(self) -> int:
        return len(self.views_P) * len(self.planner.view_times)

    def snapshot(self) -> dict:
        """Everything needed to continue the flight exactly, as plain arrays."""
        return dict(cyc=self.cycle, t=self.t, state=self.state,
                    traj=np.array(self.traj, dtype=float).reshape(-1, 7),
                    P=np.concatenate(self.views_P) if self.views_P else np.zeros((0, 3)),
                    R=np.concatenate(self.views_R) if self.views_R else np.zeros((0, 3, 3)),
                    vt=np.concatenate(self.views_t) if self.views_t else np.zeros(0),
                    modes=np.array(self.modes, dtype="U16"),
                    previous=np.array([[m.omega, m.climb] for m in self.planner.previous],
                                      dtype=float).reshape(-1, 2))

    def restore(self, snap) -> None:
        """Continue from a :meth:`snapshot` of the same flight (a fresh planner and map):
        the committed images are replayed in their original batches."""
        planner = self.planner
        self.cycle, self.t, self.state = int(snap["cyc"]), float(snap["t"]), snap["state"].copy()
        self.traj = [tuple(r) for r in snap["traj"]]
        nv = len(planner.view_times)
        P0, R0, t0 = snap["P"], snap["R"], snap["vt"]
        self.views_P, self.views_R, self.views_t = [], [], []
        for k in range(0, len(P0), nv):
            planner.commit(P0[k:k + nv], R0[k:k + nv])
            self.views_P.append(P0[k:k + nv])
            self.views_R.append(R0[k:k + nv])
            self.views_t.append(t0[k:k + nv])
        self.modes = [str(m) for m in snap["modes"]]
        planner.previous = [Maneuver(float(o), float(c)) for o, c in snap["previous"]]
        self.done = self._complete() and self.cycle > 0

    def result(self) -> Flight:
        """The flight so far, with the final state as the last trajectory row."""
        last = self.state
        traj = self.traj + [(self.t, last[0], last[1], last[2], self.traj[-1][4] if self.traj else 0.0,
                             self.traj[-1][5] if self.traj else 0.0, last[3])]
        return Flight(traj, np.concatenate(self.views_P), np.concatenate(self.views_R), np.concatenate(self.views_t),
                      list(self.modes))


def fly_coverage(plan, vehicle, imap, wind, duration_s: float, on_image=None) -> Flight:
    """Fly a coverage plan with L1 guidance and altitude hold for at most ``duration_s``,
    from its first sample (at ``plan.z0`` when set); images are triggered every
    ``plan.trigger_spacing_m`` of ground track where ``plan.trigger`` (default: on the
    lanes; each stretch starts with one) and added to ``imap``. ``on_image(t, n_images)``
    is called after each image."""
    v = vehicle.airspeed_mps
    dt = GUIDANCE_STEP_S
    L1 = L1_DISTANCE_M
    x, y = plan.xy[0]
    psi = plan.heading[0]
    z = plan.z[0] if plan.z0 is None else plan.z0
    triggers = plan.on_lane if plan.trigger is None else plan.trigger
    idx = 0
    t = 0.0
    traj, views_P, views_R, views_t = [], [], [], []
    last_trigger = None
    dist = 0.0
    climb_max = max(vehicle.climb_rates_mps)
    climb_min = min(vehicle.climb_rates_mps)
    n = len(plan.xy)
    steps = int(duration_s / dt)
    for step in range(steps):
        # closest path sample ahead of the current index (monotone progress), no farther
        # than the L1 carrot: a path that comes back near itself (a transit's loop)
        # must not be skipped
        hi = min(n, idx + 200, int(np.searchsorted(plan.s, plan.s[idx] + L1)) + 1)
        if idx < plan.loiter_end:   # on the start's climbing circles, which overlap: at most half a circle ahead
            hi = min(hi, int(np.searchsorted(plan.s, plan.s[idx] + math.pi * vehicle.min_turn_radius_m)))
        d2 = (plan.xy[idx:hi, 0] - x) ** 2 + (plan.xy[idx:hi, 1] - y) ** 2
        idx = idx + int(np.argmin(d2))
        if idx >= n - 2:
            break
        # L1 carrot
        j = int(np.searchsorted(plan.s, plan.s[idx] + L1))
        j = min(j, n - 1)
        cx, cy = plan.xy[j]
        # altitude: the plan's climb gradient here times the ground speed (feed-forward,
        # as TECS-style autopilots track a height-rate demand) plus a proportional correction
        gs = math.hypot(v * math.cos(psi) + wind[0], v * math.sin(psi) + wind[1])
        grad = (plan.z[idx + 1] - plan.z[idx]) / max(plan.s[idx + 1] - plan.s[idx], 1e-9)
        climb = float(np.clip(grad * gs + ALTITUDE_GAIN * (plan.z[idx] - z), climb_min, climb_max))
        vh = math.sqrt(v * v - climb * climb)
        gx, gy = vh * math.cos(psi) + wind[0], vh * math.sin(psi) + wind[1]
        gs = math.hypot(gx, gy)
        eta = math.remainder(math.atan2(cy - y, cx - x) - math.atan2(gy, gx), 2 * math.pi)
        omega = float(np.clip(2 * gs * math.sin(eta) / L1, -vehicle.max_turn_rate, vehicle.max_turn_rate))
        roll, pitch = vehicle.bank_rad(omega), math.asin(climb / v)
        if step % 5 == 0:
            traj.append((t, x, y, z, roll, pitch, psi))
        if triggers[idx]:
            if last_trigger is None or dist - last_trigger >= plan.trigger_spacing_m:
                last_trigger = dist
                Rc = world_from_camera_from_attitude(roll, pitch, psi)
                views_P.append((x, y, z))
                views_R.append(Rc)
                views_t.append(t)
                imap.add((np.array([[x, y, z]]), Rc[None]))
                if on_image:
                    on_image(t, len(views_P))
        else:
            last_trigger = None  # a new lane (or stretch) starts with an image
        x += gx * dt
        y += gy * dt
        z += climb * dt
        psi += omega * dt
        dist += gs * dt
        t += dt
    traj.append((t, x, y, z, 0.0, 0.0, psi))
    return Flight(traj, np.array(views_P).reshape(-1, 3), np.array(views_R).reshape(-1, 3, 3), np.array(views_t))


def pose_rows(P, R, t, terrain) -> list[list]:
    """Rows of ``views.csv``: t, position, world_from_camera quaternion (w, x, y, z),
    height above ground, and the carrier's roll, pitch, yaw in degrees."""
    rows = []
    for k in range(len(P)):
        roll, pitch, yaw = attitude_from_world_from_camera(R[k])
        agl = P[k, 2] - float(terrain.height_at(P[k, 0], P[k, 1]))
        rows.append([t[k], *P[k], *quaternion_from_matrix(R[k]), agl, math.degrees(roll), math.degrees(pitch),
                     math.degrees(yaw)])
    return rows
