"""Receding-horizon active planner over Dubins-airplane motion primitives (eq. 16-17).

Every cycle: build the full tree of ``M`` maneuvers to ``depth`` segments from the true
state, prune every segment that breaks the safety limits anywhere along its path, score
every leaf sequence by the utility of all its views together (for the Fisher utility
with work shared along common prefixes), keep only sequences that end where a level
loiter circle is safe, fly the first segment of the best one, replan.

A primitive climbs at its own constant rate (``active.vertical: rate``, the paper's) or,
with ``agl``, at the constant rate that ends the segment at the start's height above the
terrain plus a step (:func:`segment_climb`): terrain following, which keeps a narrow band
between the clearance and the planner's ceiling feasible (at 0.25 m: 30-81 m above ground).

Safety invariant (constant known wind): every executed segment belongs to a sequence
that is safe to its end and ends in a safe loiter. When no sequence qualifies the
aircraft continues the previous sequence, and when that is used up it flies the safe
loiter circle, so it never goes below the clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..camera import BODY_FROM_CAMERA
from ..config import ActiveConfig
from ..safety import SafetyChecker, _path_ok
from ..utilities import Utility, tree_gains_by_sequences
from ..vehicle import FixedWing, Maneuver, _propagate, maneuver_set, sample_segment

__all__ = ["ActivePlannerConfig", "ActivePlanner", "PlanResult"]


#: the planner's parameters are the configuration tree's (one declaration, one validation)
ActivePlannerConfig = ActiveConfig


@dataclass
class PlanResult:
    maneuvers: list            # the chosen sequence (first one is flown)
    gain: float                # its utility
    n_leaves: int
    n_feasible: int            # leaves safe to their end with a safe loiter
    mode: str                  # "plan" | "previous" | "loiter"
    leaf_gains: np.ndarray


@nb.njit(cache=True)
def _camera_R(roll, pitch, yaw, BC):
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(-pitch), math.sin(-pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return Rz @ Ry @ Rx @ BC


@nb.njit(cache=True)
def _grid_at(g, x, y, x0, y0, res):
    """The value of the cell holding (x, y) (the border cell outside the grid)."""
    ny, nx = g.shape
    i = min(max(int(math.floor((x - x0) / res)), 0), nx - 1)
    j = min(max(int(math.floor((y - y0) / res)), 0), ny - 1)
    return g[j, i]


@nb.njit(cache=True)
def segment_climb(sx, sy, sz, sp, omega, climb, agl_mode, v, wx, wy, seg_s, upper, x0, y0, res, climb_lo, climb_hi):
    """The climb rate (m/s) a primitive flies from (sx, sy, sz, heading sp). Rate mode:
    its own ``climb``. Height-above-ground mode (``agl_mode``): ``climb`` is the change of
    height above the local terrain envelope ``upper`` (m) the segment aims for, so the
    rate ends it at the start's height above ``upper`` plus ``climb`` (0 follows the
    terrain), clipped to [``climb_lo``, ``climb_hi``]; the end point is the level one."""
    if not agl_mode:
        return climb
    ex, ey, _, _ = _propagate(sx, sy, sz, sp, omega, 0.0, v, wx, wy, seg_s)
    above = sz - _grid_at(upper, sx, sy, x0, y0, res)
    target = _grid_at(upper, ex, ey, x0, y0, res) + above + climb
    return min(max((target - sz) / seg_s, climb_lo), climb_hi)


@nb.njit(cache=True, parallel=True)
def build_tree(x, y, z, psi, omegas, climbs, v, wx, wy, D, seg_s, view_times, step_m, upper, elev, fence, x0, y0,
               res, clearance, max_agl, gimbal, BC, loiter_omega, loiter_climb, loiter_max_agl, agl_mode=False,
               climb_lo=0.0, climb_hi=0.0):
    """All segments of the tree: view poses, feasibility (under ``max_agl``, the planner's
    ceiling), end states and the climb rate flown (``ends``: x, y, z, heading, climb);
    leaf terminal safety (a loiter under ``loiter_max_agl``, the safety limit). With
    ``agl_mode`` the primitives' ``climbs`` are changes of height above ground
    (:func:`segment_climb`)."""
    M = omegas.shape[0]
    n_seg = 0
    p = 1
    for l in range(D):
        p *= M
        n_seg += p
    V = view_times.shape[0]
    SP = np.zeros((n_seg, V, 3))
    SR = np.zeros((n_seg, V, 3, 3))
    for s in range(n_seg):
        for k in range(V):
            SR[s, k, 0, 0] = 1.0
            SR[s, k, 1, 1] = 1.0
            SR[s, k, 2, 2] = 1.0
    feas = np.zeros(n_seg, dtype=np.bool_)
    ends = np.zeros((n_seg, 5))
    worst = np.full(n_seg, -np.inf)
    off = 0
    prev_off = 0
    count = 1
    for l in range(D):
        for q in nb.prange(count * M):
            parent = q // M
            m = q % M
            sid = off + q
            if l == 0:
                sx, sy, sz, sp = x, y, z, psi
                pf = True
            else:
                pid = prev_off + parent
                pf = feas[pid]
                sx, sy, sz, sp = ends[pid, 0], ends[pid, 1], ends[pid, 2], ends[pid, 3]
            if not pf:
                continue
            c = segment_climb(sx, sy, sz, sp, omegas[m], climbs[m], agl_mode, v, wx, wy, seg_s, upper, x0, y0, res,
                              climb_lo, climb_hi)
            ends[sid, 4] = c
            path = sample_segment(sx, sy, sz, sp, omegas[m], c, v, wx, wy, seg_s, step_m)
            ok, wc = _path_ok(np.ascontiguousarray(path[:, 0]), np.ascontiguousarray(path[:, 1]),
                              np.ascontiguousarray(path[:, 2]), upper, elev, fence, x0, y0, res, clearance, max_agl)
            worst[sid] = wc
            e = path.shape[0] - 1
            ends[sid, 0] = path[e, 0]
            ends[sid, 1] = path[e, 1]
            ends[sid, 2] = path[e, 2]
            ends[sid, 3] = path[e, 3]
            feas[sid] = ok
            if not ok:
                continue
            if gimbal:
                roll = 0.0
                pitch = 0.0
            else:
                roll = -math.atan(v * omegas[m] / 9.80665)
                pitch = math.asin(c / v)
            for k in range(V):
                a, b, cz, d = _propagate(sx, sy, sz, sp, omegas[m], c, v, wx, wy, view_times[k])
                SP[sid, k, 0] = a
                SP[sid, k, 1] = b
                SP[sid, k, 2] = cz
                SR[sid, k] = _camera_R(roll, pitch, d, BC)
        prev_off = off
        off += count * M
        count *= M
    # terminal safety of the leaves: a safe loiter circle from the end state
    n_leaf = count
    safe = np.zeros(n_leaf, dtype=np.bool_)
    for q in nb.prange(n_leaf):
        sid = prev_off + q
        if feas[sid]:
            safe[q] = loiter_ok(ends[sid, 0], ends[sid, 1], ends[sid, 2], ends[sid, 3], v, wx, wy, step_m, upper, elev,
                                fence, x0, y0, res, clearance, loiter_max_agl, loiter_omega, loiter_climb)
    return SP, SR, feas, ends, worst, safe


@nb.njit(cache=True)
def loiter_ok(x, y, z, psi, v, wx, wy, step_m, upper, elev, fence, x0, y0, res, clearance, max_agl, omega, climb):
    """A full circle at the minimum radius, left or right, level or climbing, is safe.

    Level: repeating it stays safe forever. Climbing: the next turns repeat the same
    ground track higher, so they stay clear until the height limit, where the level
    circle over the same track is then safe too."""
    loiter_s = 2.0 * math.pi / omega
    for c in (0.0, climb):
        for sgn in (1.0, -1.0):
            path = sample_segment(x, y, z, psi, sgn * omega, c, v, wx, wy, loiter_s, step_m)
            ok, wc = _path_ok(np.ascontiguousarray(path[:, 0]), np.ascontiguousarray(path[:, 1]),
                              np.ascontiguousarray(path[:, 2]), upper, elev, fence, x0, y0, res, clearance, max_agl)
            if ok:
                return True
    return False


def terminal_field(imap, length_m: float):
    """The terminal value's field (issue 14): for coarse cells of about ``length_m`` / 4,
    the map's eq.-19 uncertainty still left near each, Σ_c a_c σ_c / A exp(-d²/(2 L²))
    with L = ``length_m`` (a_c the cell's surface area, σ_c its clamped bound, A the ROI's
    area: the units of the fisher utility's gains). Returns (field, cell size in m); the
    field's cell (0, 0) has the terrain's lower-left corner."""
    from scipy.ndimage import gaussian_filter
    t = imap.terrain
    need = np.nan_to_num(imap.to_grid(imap.area_w * imap.state.bcache, fill=0.0))
    k = max(1, int(length_m / (4.0 * t.resolution)))
    need = np.pad(need, ((0, -need.shape[0] % k), (0, -need.shape[1] % k)))
    coarse = need.reshape(need.shape[0] // k, k, need.shape[1] // k, k).sum(axis=(1, 3)) / imap.total_area
    sig = length_m / (k * t.resolution)
    return gaussian_filter(coarse, sig, mode="constant", truncate=3.0) * (2.0 * math.pi * sig * sig), k * t.resolution


def terminal_values(field, cell_m: float, x0: float, y0: float, xy) -> np.ndarray:
    """The field at points ``xy`` (n, 2), world metres (nearest coarse cell, clipped)."""
    i = np.clip(np.floor((xy[:, 0] - x0) / cell_m).astype(np.int64), 0, field.shape[1] - 1)
    j = np.clip(np.floor((xy[:, 1] - y0) / cell_m).astype(np.int64), 0, field.shape[0] - 1)
    return field[j, i]


class ActivePlanner:
    """Plans with any :class:`~fisherview.utilities.Utility` (it scores the tree's leaves:
    fisher with the prefix-sharing tree kernel, the others sequence by sequence)."""

    def __init__(self, utility: Utility, vehicle: FixedWing, safety: SafetyChecker, config: ActivePlannerConfig | None = None,
                 wind=(0.0, 0.0)):
        self.utility = utility
        self.imap = utility.imap
        self.vehicle = vehicle
        self.safety = safety
        self.config = config or ActivePlannerConfig()
        self.wind = (float(wind[0]), float(wind[1]))
        self.maneuvers = maneuver_set(vehicle, self.config.maneuvers)
        self._om = np.array([m.omega for m in self.maneuvers])
        self._cl = np.array([m.climb for m in self.maneuvers])
        self.agl_mode = self.config.vertical == "agl"
        if self.agl_mode:
            # a primitive's climb rate becomes a change of height above ground: half of
            # what the rate reaches in one segment (segment_climb)
            self._cl = self._cl * (0.5 * self.config.segment_s)
        n = int(round(self.config.segment_s / self.config.view_interval_s))
        self.view_times = self.config.view_interval_s * np.arange(1, n + 1)
        self.previous: list[Maneuver] = []
        ceiling = self.config.max_agl_m
        #: the height limit the tree and the loiter checks use: the safety limit or the
        #: planner's own lower ceiling (ActiveConfig.max_agl_m)
        self.max_agl_m = min(safety.limits.max_agl_m, ceiling if ceiling is not None else math.inf)

    def commit(self, P, R):
        """Add executed views, positions (n, 3) and rotations (n, 3, 3), to the utility
        (and so to the map)."""
        self.utility.commit_views(P, R)

    # ----------------------------------------------------------------- planning
    def tree(self, state, max_agl_m: float | None = None):
        """The planning tree from ``state`` (:func:`build_tree`) under the height limit
        ``max_agl_m`` (default: :attr:`max_agl_m`)."""
        s = self.safety
        t = s.terrain
        lim = s.limits
        return build_tree(float(state[0]), float(state[1]), float(state[2]), float(state[3]), self._om, self._cl,
                          self.vehicle.airspeed_mps, self.wind[0], self.wind[1], self.config.depth,
                          self.config.segment_s, self.view_times, s.step_m, s.upper, s.elev, s.fence_check, t.x0, t.y0,
                          t.resolution, lim.clearance_m, self.max_agl_m if max_agl_m is None else max_agl_m,
                          self.config.gimbal, BODY_FROM_CAMERA,
                          self.vehicle.max_turn_rate, max(self.vehicle.climb_rates_mps), lim.max_agl_m,
                          self.agl_mode, min(self.vehicle.climb_rates_mps), max(self.vehicle.climb_rates_mps))

    def leaf_gains(self, SP, SR, feas):
        """Gains of every leaf sequence of the tree (-inf where infeasible)."""
        return self.utility.tree_gains(SP, SR, feas, len(self.maneuvers), self.config.depth)

    def leaf_gains_naive(self, SP, SR, feas):
        """Every leaf sequence scored on its own (no shared prefixes): the reference."""
        return tree_gains_by_sequences(self.utility, SP, SR, feas, len(self.maneuvers), self.config.depth)

    def loiter_is_safe(self, state) -> bool:
        """Is a loiter circle (see :func:`loiter_ok`) safe from ``state``? (The safety
        limits: the planner's ceiling only shapes the segments it plans.)"""
        s = self.safety
        t = s.terrain
        return bool(loiter_ok(float(state[0]), float(state[1]), float(state[2]), float(state[3]),
                              self.vehicle.airspeed_mps, self.wind[0], self.wind[1], s.step_m, s.upper, s.elev,
                              s.fence_check, t.x0, t.y0, t.resolution, s.limits.clearance_m, s.limits.max_agl_m,
                              self.vehicle.max_turn_rate, max(self.vehicle.climb_rates_mps)))

    def terminal_values(self, ends) -> np.ndarray:
        """The terminal value of every leaf (:func:`terminal_field` at its end; L = half
        the horizon's flown length, airspeed x segment x depth / 2)."""
        M, D = len(self.maneuvers), self.config.depth
        length = 0.5 * self.vehicle.airspeed_mps * self.config.segment_s * D
        field, cell = terminal_field(self.imap, length)
        off = sum(M ** (level + 1) for level in range(D - 1))
        t = self.safety.terrain
        return terminal_values(field, cell, t.x0, t.y0, ends[off:off + M ** D, :2])

    def _sequence(self, leaf: int, ends) -> list[Maneuver]:
        """The maneuvers of leaf sequence ``leaf`` with the climb rates the tree flew
        (``ends[:, 4]``: the primitives' own in rate mode, the terrain's in AGL mode)."""
        M, D = len(self.maneuvers), self.config.depth
        seq, off = [], 0
        for level in range(D):
            prefix = leaf // M ** (D - 1 - level)       # the segment's index within its level
            seq.append(Maneuver(self.maneuvers[prefix % M].omega, float(ends[off + prefix, 4])))
            off += M ** (level + 1)
        return seq

    def plan(self, state) -> PlanResult:
        M, D = len(self.maneuvers), self.config.depth
        SP, SR, feas, ends, worst, safe = self.tree(state)
        if not safe.any() and self.max_agl_m < self.safety.limits.max_agl_m:
            # nothing fits under the planner's own ceiling (it was pushed above it, e.g. by
            # a climbing loiter): plan under the safety limit, which always applies
            SP, SR, feas, ends, worst, safe = self.tree(state, self.safety.limits.max_agl_m)
        gains = self.leaf_gains(SP, SR, feas)
        gains = np.where(safe, gains, -np.inf)
        if self.config.terminal_weight > 0:
            gains = gains + self.config.terminal_weight * self.terminal_values(ends)
        n_ok = int(np.isfinite(gains).sum())
        if n_ok:
            best = int(np.argmax(gains))
            seq = self._sequence(best, ends)
            self.previous = seq[1:]
            return PlanResult(seq, float(gains[best]), M ** D, n_ok, "plan", gains)
        if self.previous:
            seq = self.previous
            self.previous = seq[1:]
            return PlanResult(seq, 0.0, M ** D, 0, "previous", gains)
        # loiter: the circle that was found safe at the end of the last sequence
        w = self.vehicle.max_turn_rate
        c = max(self.vehicle.climb_rates_mps)
        for m in (Maneuver(w, 0.0), Maneuver(-w, 0.0), Maneuver(w, c), Maneuver(-w, c)):
            path = sample_segment(state[0], state[1], state[2], state[3], m.omega, m.climb, self.vehicle.airspeed_mps,
                                  self.wind[0], self.wind[1], self.config.segment_s, self.safety.step_m)
            if self.safety.path_ok(path[:, :3])[0]:
                return PlanResult([m], 0.0, M ** D, 0, "loiter", gains)
        # no safe option is known (the start itself was unsafe): climb in a turn
        return PlanResult([Maneuver(w, c)], 0.0, M ** D, 0, "escape", gains)
