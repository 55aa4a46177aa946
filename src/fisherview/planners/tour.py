"""View tours for a multirotor with a gimbal: which views, in which order, on which battery.

World frame (working projected CRS, metres, z up); headings are compass degrees
(clockwise from north), gimbal pitch degrees (-90 nadir). No I/O.

1. **Candidates** (:func:`gimbal_candidates`): the NBV module's positions (xy uniform over
   the ROI, z = ground + U(agl range)), each with a uniform heading and a gimbal pitch
   -90 + U(0, max tilt), clipped to the gimbal's range.
2. **Reach** (:class:`TourLegs`): a battery's flight climbs vertically above the take-off
   point to a transit height that clears the terrain on the straight line to the first
   view, flies level to above it and descends to it, flies straight view to view, and
   returns the same way. Every straight leg is checked with the safety module's path test
   (terrain clearance over the local terrain maximum, the height ceiling and the
   geofence, samples half a cell apart; the level transit legs without the ceiling); the
   vertical climbs and descents are not (above the take-off point they are the take-off
   and the landing, above a view they end at a safe view). Views whose transit is unsafe
   are dropped; unsafe legs between views are never flown.
3. **Selection** (:func:`select_views`): greedy by the Fisher utility *per second*: a
   candidate's gain divided by the travel time from the current position plus its
   capture time, among the candidates that still leave time to fly home within the
   battery; when none fits, the next battery starts at the take-off point. It stops when
   the batteries are used, no candidate gains, or the ROI fraction whose bound is below
   the completion bound (the job's ``complete_bound_m``, by default a quarter of the
   accuracy) reaches the target; a utility with its own map (``fisher-matched``) is tested
   on that map. The first step, where no single view lowers any bound (a cell needs two
   views), ranks by the unfinished ROI area observed (bound at or above the completion
   bound) per second instead, as the NBV greedy breaks that tie. A later step where no
   single view gains (with tracks of 3, ``fisher-matched``, a cell seen once gains nothing
   from a second view) scores the :data:`PLATEAU_SHORTLIST` candidates observing the most
   unfinished area per second by their best pair with any other (``pair_gains``); it stops
   only when no pair gains either.
4. **Ordering** (:func:`order_batteries`): the selected views are routed again as a
   vehicle-routing problem (one vehicle per battery, a time dimension whose capacity is
   the battery's flight time, the take-off point as depot, unsafe legs forbidden) with
   Google OR-Tools' routing solver, or PyVRP when OR-Tools is missing (``--solver pyvrp``:
   shorter flights, but later to 95 % on the result seeds measured; :mod:`.routing`). Without either, each battery's greedy order is improved by an
   asymmetric 2-opt over the travel-time matrix instead. The result replaces the greedy
   batteries only when it visits every view and is not longer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from ..errors import InputError
from ..multirotor import Multirotor, leg_time_s, travel_time_matrix, world_from_camera_gimbal
from ..nbv import PLATEAU_SHORTLIST, best_pair_gains, nbv_candidates
from ..safety import SafetyChecker, _path_ok
from .routing import ortools_routes, pyvrp_routes, two_opt

__all__ = ["gimbal_candidates", "TourLegs", "select_views", "order_batteries", "two_opt", "TourSelection",
           "GainCache", "completion_measure", "log_step", "refuse_unreachable", "split_sequence"]


def gimbal_candidates(terrain, vehicle: Multirotor, n: int, seed: int, agl_m, max_tilt_deg: float):
    """Candidate views of a gimbal camera: positions (n, 3), rotations (n, 3, 3), compass
    headings (n,), gimbal pitches (n,) and heights above ground (n,)."""
    if max_tilt_deg > 0 and vehicle.gimbal_pitch_max_deg <= -90.0:
        raise InputError("the camera has no gimbal, so it cannot take oblique views; use a camera with a gimbal or "
                         "--max-tilt 0 for nadir views")
    if not (0 <= max_tilt_deg <= 90):
        raise InputError(f"the oblique tilt must be within 0..90 degrees from nadir, got {max_tilt_deg}")
    P, _, agl = nbv_candidates(terrain, n, seed, tuple(agl_m), 0.0)
    rng = np.random.default_rng([int(seed), 0x7A11])
    heading = rng.uniform(0.0, 360.0, n)
    pitch = np.clip(-90.0 + rng.uniform(0.0, max_tilt_deg, n), max(vehicle.gimbal_pitch_min_deg, -90.0),
                    vehicle.gimbal_pitch_max_deg)
    R = np.stack([world_from_camera_gimbal(h, p) for h, p in zip(heading, pitch)])
    return P, R, heading, pitch, agl


@nb.njit(cache=True)
def _legs_ok(A, B, upper, elev, fence, x0, y0, res, step, clearance, max_agl):
    """Straight legs A[k] -> B[k] sampled at most ``step`` apart horizontally: (ok, worst clearance)."""
    k = A.shape[0]
    ok = np.zeros(k, np.bool_)
    worst = np.empty(k)
    for m in range(k):
        dx, dy, dz = B[m, 0] - A[m, 0], B[m, 1] - A[m, 1], B[m, 2] - A[m, 2]
        n = max(2, int(math.ceil(math.sqrt(dx * dx + dy * dy) / step)) + 1)
        xs, ys, zs = np.empty(n), np.empty(n), np.empty(n)
        for s in range(n):
            t = s / (n - 1)
            xs[s], ys[s], zs[s] = A[m, 0] + t * dx, A[m, 1] + t * dy, A[m, 2] + t * dz
        ok[m], worst[m] = _path_ok(xs, ys, zs, upper, elev, fence, x0, y0, res, clearance, max_agl)
    return ok, worst


@nb.njit(cache=True)
def _transit_heights(hx, hy, P, upper, x0, y0, res, step, clearance):
    """Per view: the lowest height clearing the local terrain maximum by ``clearance``
    (plus 1 m) along the straight line from (hx, hy) to the view; inf off the map."""
    ny, nx = upper.shape
    out = np.empty(P.shape[0])
    for m in range(P.shape[0]):
        dx, dy = P[m, 0] - hx, P[m, 1] - hy
        n = max(2, int(math.ceil(math.sqrt(dx * dx + dy * dy) / step)) + 1)
        z = -np.inf
        for s in range(n):
            t = s / (n - 1)
            i = int(math.floor((hx + t * dx - x0) / res))
            j = int(math.floor((hy + t * dy - y0) / res))
            if i < 0 or j < 0 or i >= nx or j >= ny:
                z = np.inf
                break
            z = max(z, upper[j, i] + clearance + 1.0)
        out[m] = z
    return out


class TourLegs:
    """Leg times and safety of a candidate set for one take-off point.

    A battery's flight to view i climbs vertically above the take-off point to the transit
    height ``z_transit[i]`` (the lowest clearing the terrain along the straight line by the
    clearance, at least the view's height), flies level to above the view and descends to
    it; the return mirrors it. ``out_s[i]`` / ``back_s[i]`` are those times (s);
    ``reachable[i]``: the level transit leg keeps the clearance and the geofence (not the
    height ceiling: it climbs as high as the terrain on the way needs) and the view itself
    is safe. :meth:`between` gives view-to-view times (inf where unsafe)."""

    def __init__(self, vehicle: Multirotor, checker: SafetyChecker, home_xyz, P, heading):
        self.vehicle, self.checker = vehicle, checker
        self.home = np.asarray(home_xyz, dtype=np.float64)
        self.P = np.ascontiguousarray(np.asarray(P, dtype=np.float64).reshape(-1, 3))
        self.heading = np.asarray(heading, dtype=np.float64)
        t, lim = checker.terrain, checker.limits
        req = _transit_heights(self.home[0], self.home[1], self.P, checker.upper, t.x0, t.y0, t.resolution,
                               checker.step_m, lim.clearance_m)
        self.z_transit = np.maximum(req, self.P[:, 2])
        n = len(self.P)
        zt = np.where(np.isfinite(self.z_transit), self.z_transit, self.P[:, 2])
        above_home = np.column_stack([np.full(n, self.home[0]), np.full(n, self.home[1]), zt])
        above_view = np.column_stack([self.P[:, :2], zt])
        level = leg_time_s(vehicle, above_home, above_view, self.heading, self.heading, stop=True)
        self.out_s = vehicle.vertical_time_s(zt - self.home[2]) + level + vehicle.vertical_time_s(self.P[:, 2] - zt)
        self.back_s = vehicle.vertical_time_s(zt - self.P[:, 2]) + level + vehicle.vertical_time_s(self.home[2] - zt)
        c = checker
        ok_level, w_level = _legs_ok(np.ascontiguousarray(above_home), np.ascontiguousarray(above_view), c.upper,
                                     c.elev, c.fence_check, t.x0, t.y0, t.resolution, c.step_m, lim.clearance_m,
                                     np.inf)
        ok_view, w_view = self.safe(self.P, self.P)
        self.reachable = np.isfinite(self.z_transit) & ok_level & ok_view & (self.P[:, 2] > self.home[2])
        self.home_clearance = np.minimum(w_level, w_view)

    def safe(self, A, B):
        """(ok, worst clearance) of straight legs A[k] -> B[k] (arrays (k, 3))."""
        c, t, lim = self.checker, self.checker.terrain, self.checker.limits
        A = np.ascontiguousarray(np.asarray(A, dtype=np.float64).reshape(-1, 3))
        B = np.ascontiguousarray(np.asarray(B, dtype=np.float64).reshape(-1, 3))
        return _legs_ok(A, B, c.upper, c.elev, c.fence_check, t.x0, t.y0, t.resolution, c.step_m,
                        lim.clearance_m, lim.max_agl_m)

    def from_view(self, i: int) -> np.ndarray:
        """Times (n,) from view i to every view (not safety-checked: selection uses them
        as estimates; the ordering forbids unsafe legs)."""
        return leg_time_s(self.vehicle, self.P[i], self.P, self.heading[i], self.heading)

    def between(self, idx) -> np.ndarray:
        """Times (m, m) between the views ``idx``; inf on unsafe legs and the diagonal."""
        idx = np.asarray(idx, dtype=np.int64)
        T = travel_time_matrix(self.vehicle, self.P[idx], self.heading[idx])
        m = len(idx)
        a, b = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        off = a != b
        ok, _ = self.safe(self.P[idx][a[off]], self.P[idx][b[off]])
        T[a[off][~ok], b[off][~ok]] = np.inf
        np.fill_diagonal(T, np.inf)
        return T


@dataclass
class TourSelection:
    batteries: list = field(default_factory=list)     # candidate indices per battery, in flight order
    rows: list = field(default_factory=list)          # one progress row per selected view
    stop: str = ""                                    # why the selection stopped


def _flight_s(legs: TourLegs, route, capture_s, T=None, pos=None) -> float:
    """Flight time of one battery visiting candidates ``route`` in order."""
    if not len(route):
        return 0.0
    t = legs.out_s[route[0]] + legs.back_s[route[-1]] + capture_s * len(route)
    for a, b in zip(route[:-1], route[1:]):
        t += T[pos[a], pos[b]] if T is not None else float(legs.from_view(a)[b])
    return float(t)


def _first_safe(legs: TourLegs, cur, rate, chunk: int = 16) -> int:
    """The best-rated candidate whose leg from ``cur`` is safe (-1: none)."""
    order = np.argsort(-rate, kind="stable")
    order = order[np.isfinite(rate[order])]
    if cur is None:         # legs from the take-off point were checked up front
        return int(order[0]) if len(order) else -1
    for k in range(0, len(order), chunk):
        c = order[k:k + chunk]
        ok, _ = legs.safe(np.repeat(legs.P[cur][None], len(c), axis=0), legs.P[c])
        if ok.any():
            return int(c[np.argmax(ok)])
    return -1


def refuse_unreachable(avail, single, budget):
    """InputError when no available candidate gets there and back within one battery
    (``single``: take-off leg + capture + return leg per candidate, s)."""
    if np.any(avail & (single <= budget)):
        return
    if not avail.any():
        raise InputError("no candidate view is reachable from the take-off point within the clearance, the "
                         "height limit and the geofence")
    raise InputError(f"a battery of {budget:.0f} s is too short for one view and back: the nearest view needs "
                     f"{single[avail].min():.0f} s (take-off, flight, capture, return, landing)")


class GainCache:
    """The utility's gains of every candidate; after a commit, a utility with
    ``local_gains`` has only the gains of the candidates sharing a cell with the committed
    view recomputed (exact, tested), others all of them."""

    def __init__(self, utility, obs, n: int):
        self.utility, self.obs = utility, obs
        self.local = getattr(utility, "local_gains", False)
        self.known, self.dirty = None, np.zeros(n, dtype=bool)

    def current(self) -> np.ndarray:
        if self.known is None or not self.local:
            self.known = np.asarray(self.utility.gains(self.obs), dtype=np.float64)
        elif self.dirty.any():
            idx = np.flatnonzero(self.dirty)
            self.known[idx] = np.asarray(self.utility.gains(self.obs.subset(idx)), dtype=np.float64)
        self.dirty[:] = False
        return self.known

    def commit(self, best: int, avail):
        self.utility.commit(self.obs, [best])
        if self.local:
            self.dirty |= self.obs.sharing(best) & avail

    def touched(self, cells, avail):
        """Mark for recomputing the ``avail`` candidates that observe any of ``cells`` (flat
        window indices), after something else was committed there."""
        if self.local:
            seen = np.zeros(self.utility.imap.area_w.size)
            seen[cells] = 1.0
            self.dirty |= (self.obs.cell_sums(seen) > 0) & avail


def completion_measure(utility):
    """The map the completion test and the logged bound read: the utility's own when it
    keeps one (``fisher-matched``: the matched information), else its paper map."""
    return utility if hasattr(utility, "fraction_below") else utility.imap


def plateau_gains(utility, obs, fits, avail, rank) -> np.ndarray:
    """Gains for a step where no single view gains: the ``PLATEAU_SHORTLIST`` candidates
    in ``fits`` of highest ``rank`` get the gain of their best pair with another ``avail``
    one; every other candidate 0 (all of them when the utility scores no pairs)."""
    g = np.zeros(len(fits))
    idx = np.flatnonzero(fits & (rank > 0))
    if not len(idx) or not hasattr(utility, "pair_gains"):
        return g
    firsts = idx[np.argsort(-rank[idx], kind="stable")[:PLATEAU_SHORTLIST]]
    # the partner: any candidate not flown (it may fit a later battery)
    g[firsts] = np.maximum(best_pair_gains(utility, obs, firsts, avail), 0.0)
    return g


def unfinished_area(measure, obs, bound_m: float) -> np.ndarray:
    """Per candidate, the ROI area (m²) it observes whose bound in ``measure`` (the
    completion map) is at or above ``bound_m``."""
    b = measure.b if hasattr(measure, "b") else measure.state.bcache.ravel()
    with np.errstate(invalid="ignore"):
        w = np.where(b >= bound_m, measure.area if hasattr(measure, "area") else measure.area_w.ravel(), 0.0)
    return obs.cell_sums(w)


def log_step(sel: TourSelection, row: dict, measure, bound_m: float, complete_fraction: float, on_step) -> bool:
    """Complete a progress row with the map's state, record it; True when the map is complete."""
    row.update(uncertainty=measure.uncertainty(), complete=measure.fraction_below(bound_m))
    sel.rows.append(row)
    if on_step is not None:
        on_step(row)
    if row["complete"] >= complete_fraction:
        sel.stop = "complete"
        return True
    return False


def select_views(utility, obs, legs: TourLegs, batteries: int, accuracy_m: float, complete_fraction: float,
                 max_views: int | None = None, on_step=None, start=None, exclude=None, photos=None) -> TourSelection:
    """Greedy selection by gain per second of flight (module docstring, step 3).

    ``photos`` (:class:`~fisherview.planners.interval.IntervalPhotos`, optional): the interval photos of each leg flown
    from view to view are committed with the view, so later gains and the stop know them.

    A replanning (:mod:`fisherview.planners.receding`) continues a battery in flight:
    ``start`` = (seconds since its take-off, candidate it is at), the first of the
    ``batteries``; ``exclude`` (bool mask) marks candidates already flown. It then
    returns what fits (possibly nothing) instead of refusing."""
    v = legs.vehicle
    cap, budget = v.capture_s, v.battery_s
    avail = legs.reachable & (obs.n_cells() > 0)
    if exclude is not None:
        avail &= ~np.asarray(exclude, dtype=bool)
    if start is None and exclude is None:
        refuse_unreachable(avail, legs.out_s + cap + legs.back_s, budget)
    sel = TourSelection(batteries=[[]])
    imap = utility.imap
    measure = completion_measure(utility)
    t, cur = (0.0, None) if start is None else (float(start[0]), int(start[1]))
    gains = GainCache(utility, obs, len(avail))
    while True:
        if max_views is not None and sum(map(len, sel.batteries)) >= max_views:
            sel.stop = "views"
            break
        g = gains.current()
        cost = (legs.out_s if cur is None else legs.from_view(cur)) + cap
        if not (g[avail] > 0).any():         # no single view lowers a bound (see docstring)
            g = unfinished_area(measure, obs, accuracy_m)
            if sel.rows or imap.n_views:
                g = plateau_gains(utility, obs, avail & (t + cost + legs.back_s <= budget), avail, g / cost)
        fits = avail & (t + cost + legs.back_s <= budget) & (g > 0)
        if not fits.any():
            if cur is None or len(sel.batteries) >= batteries or not (avail & (g > 0)).any():
                sel.stop = "batteries" if (avail & (g > 0)).any() else "no gain"
                break
            sel.batteries.append([])
            t, cur = 0.0, None
            continue
        rate = np.where(fits, g / cost, -np.inf)
        best = _first_safe(legs, cur, rate)
        if best < 0:          # every fitting view is behind terrain from here: next battery
            if len(sel.batteries) >= batteries:
                sel.stop = "batteries"
                break
            sel.batteries.append([])
            t, cur = 0.0, None
            continue
        t += float(cost[best])
        prev, cur = cur, best
        avail[best] = False
        sel.batteries[-1].append(best)
        gains.commit(best, avail)
        if photos is not None and prev is not None:
            photos.commit(utility, gains, prev, best, avail)
        row = {"n_views": sum(map(len, sel.batteries)), "battery": len(sel.batteries), "candidate": best,
               "gain": float(g[best]), "cost_s": float(cost[best]), "gain_per_s": float(rate[best]),
               "battery_s": t + float(legs.back_s[best])}
        if log_step(sel, row, measure, accuracy_m, complete_fraction, on_step):
            break
    if not sel.batteries[-1]:
        sel.batteries.pop()
    return sel


def order_batteries(legs: TourLegs, batteries, n_batteries: int, solver: str = "auto"):
    """Reorder (and re-split) the selected views (module docstring, step 4). Returns
    (routes, flight times (s), solver used: ``pyvrp`` | ``ortools`` | ``2-opt`` | ``greedy``);
    ``solver`` ``auto`` tries OR-Tools, then PyVRP when OR-Tools is missing
    (:mod:`fisherview.planners.routing`)."""
    v = legs.vehicle
    cap, budget = v.capture_s, v.battery_s
    idx = np.array([i for b in batteries for i in b], dtype=np.int64)
    pos = {int(c): k for k, c in enumerate(idx)}
    T = legs.between(idx)
    times = lambda rs: [_flight_s(legs, r, cap, T, pos) for r in rs]
    greedy = [list(b) for b in batteries]
    best, best_t, used = greedy, times(greedy), "greedy"
    tried = {"pyvrp": pyvrp_routes, "ortools": ortools_routes}
    names = {"pyvrp": "PyVRP", "ortools": "the OR-Tools routing solver"}
    for name in ([solver] if solver in tried else ["ortools", "pyvrp"] if solver == "auto" else []):
        routes = tried[name](idx, T, legs.out_s, legs.back_s, cap, budget, n_batteries)
        if routes is None and solver == name:
            raise InputError(f"{names[name]} is not installed or found no tour; use --solver 2-opt")
        if routes is None:
            continue                       # auto: the next solver
        if sum(map(len, routes)) == len(idx):
            rt = times(routes)
            if max(rt) <= budget + 1e-6 and sum(rt) <= sum(best_t) + 1e-6:
                best, best_t, used = routes, rt, name
        break
    if used == "greedy" and solver not in tried:
        routes = [two_opt(b, T, legs.out_s, legs.back_s, pos) for b in greedy]
        rt = times(routes)
        if sum(rt) <= sum(best_t) + 1e-6:
            best, best_t, used = routes, rt, "2-opt"
    assert all(t <= budget + 1e-6 for t in best_t), "a battery's flight exceeds its time"
    return best, best_t, used


def split_sequence(legs: TourLegs, order) -> tuple[list, list, int]:
    """A fixed flight order (a baseline's grid) cut into batteries: views are flown in
    ``order`` while the battery still gets home; an unsafe leg between two views also ends
    the battery (the next starts from the take-off point). Views whose take-off or return
    leg is unsafe are skipped. Returns (routes, flight times (s), views skipped)."""
    v = legs.vehicle
    cap, budget = v.capture_s, v.battery_s
    order = [int(c) for c in order]
    skipped = sum(not legs.reachable[c] for c in order)
    order = [c for c in order if legs.reachable[c]]
    if not order:
        raise InputError("no view of the grid is reachable from the take-off point within the clearance, the height "
                         "limit and the geofence")
    single = legs.out_s[order] + cap + legs.back_s[order]
    if single.min() > budget:
        raise InputError(f"a battery of {budget:.0f} s is too short for one view and back: the nearest view needs "
                         f"{single.min():.0f} s (take-off, flight, capture, return, landing)")
    routes, times, cur, t = [], [], [], 0.0
    for k, c in enumerate(order):
        if single[k] > budget:          # too far for any battery
            skipped += 1
            continue
        if cur:
            leg = float(leg_time_s(v, legs.P[cur[-1]], legs.P[c], legs.heading[cur[-1]], legs.heading[c]))
            safe = bool(legs.safe(legs.P[cur[-1]][None], legs.P[c][None])[0][0])
            if safe and t + leg + cap + legs.back_s[c] <= budget:
                cur.append(c)
                t += leg + cap
                continue
            routes.append(cur)
            times.append(t + float(legs.back_s[cur[-1]]))
        cur, t = [c], float(legs.out_s[c]) + cap
    routes.append(cur)
    times.append(t + float(legs.back_s[cur[-1]]))
    return routes, times, skipped
