"""View selection by Fisher gain per second of *detour*: the tour is kept as routes (one
per battery, each from and back to the take-off point) and a candidate's cost is the
cheapest insertion into them (Golden's insertion heuristic for the orienteering problem).

The nearest-view greedy of :func:`fisherview.planners.tour.select_views` charges a view
the flight from the last view to it, so that a view next to the aircraft is nearly free
and one the aircraft will pass later is dear; with photos taken flying through, the
selection fills the neighbourhood densely and comes back for the rest. Here a view costs
what adding it to the whole tour costs: ``T[a, v] + T[v, b] - T[a, b]`` between two
consecutive stops ``a, b`` of a battery's route (the take-off point at both ends), plus
its capture time, and it is inserted where that is cheapest and the battery still gets
home. When no route has room, a new battery's route starts (``out + back``) while
batteries remain. World frame and units as :mod:`fisherview.planners.tour`. No I/O.

Leg times are those of :meth:`TourLegs.from_view`; a chosen insertion's two new legs are
checked with the safety module's path test before it is made (the take-off and return
legs were checked up front), and an insertion with an unsafe leg is not made.
"""

from __future__ import annotations

import numpy as np

from ..multirotor import leg_time_s
from .tour import (GainCache, TourLegs, TourSelection, completion_measure, log_step, plateau_gains, refuse_unreachable,
                   unfinished_area)

__all__ = ["insert_views"]


class _Routes:
    """Routes under construction and every candidate's cheapest feasible insertion."""

    def __init__(self, legs: TourLegs, cap: float, budget: float):
        self.legs, self.cap, self.budget = legs, cap, budget
        self.routes: list[list[int]] = []
        self.time: list[float] = []
        self._fr: dict[int, np.ndarray] = {}      # node -> leg times node -> every candidate
        self._to: dict[int, np.ndarray] = {}      # node -> leg times every candidate -> node

    def _legs_of(self, node: int):
        if node not in self._fr:
            L = self.legs
            self._fr[node] = leg_time_s(L.vehicle, L.P[node], L.P, L.heading[node], L.heading)
            self._to[node] = leg_time_s(L.vehicle, L.P, L.P[node], L.heading, L.heading[node])
        return self._fr[node], self._to[node]

    def insertions(self):
        """Per candidate: (detour seconds incl. capture, battery, position); inf where no
        open battery has room."""
        L = self.legs
        n = len(L.P)
        best = np.full(n, np.inf)
        where_r = np.full(n, -1, dtype=np.int64)
        where_k = np.full(n, -1, dtype=np.int64)
        for r, route in enumerate(self.routes):
            slack = self.budget - self.time[r]
            rows = []
            for k in range(len(route) + 1):       # insert before route[k] (k = len: after the last)
                a = route[k - 1] if k else None
                b = route[k] if k < len(route) else None
                into = L.out_s if a is None else self._legs_of(a)[0]
                out = L.back_s if b is None else self._legs_of(b)[1]
                old = (L.out_s[b] if a is None else (L.back_s[a] if b is None else self._legs_of(a)[0][b]))
                rows.append(into + out - old + self.cap)
            d = np.stack(rows)
            k = np.argmin(d, axis=0)
            dk = d[k, np.arange(n)]
            dk = np.where(dk <= slack + 1e-9, dk, np.inf)
            better = dk < best
            best[better], where_r[better], where_k[better] = dk[better], r, k[better]
        return best, where_r, where_k

    def new_route_cost(self):
        return self.legs.out_s + self.cap + self.legs.back_s

    def legs_safe(self, c: int, r: int, k: int) -> bool:
        """The two new legs of inserting c into route r before position k are safe."""
        route = self.routes[r]
        A, B = [], []
        if k:
            A.append(self.legs.P[route[k - 1]])
            B.append(self.legs.P[c])
        if k < len(route):
            A.append(self.legs.P[c])
            B.append(self.legs.P[route[k]])
        if not A:
            return True
        ok, _ = self.legs.safe(np.array(A), np.array(B))
        return bool(ok.all())

    def insert(self, c: int, r: int, k: int, cost: float):
        if r == len(self.routes):
            self.routes.append([c])
            self.time.append(float(cost))
        else:
            self.routes[r].insert(k, c)
            self.time[r] += float(cost)


def insert_views(utility, obs, legs: TourLegs, batteries: int, accuracy_m: float, complete_fraction: float,
                 max_views: int | None = None, on_step=None, chunk: int = 16) -> TourSelection:
    """Greedy selection by gain per second of cheapest insertion (module docstring).

    Stops as :func:`~fisherview.planners.tour.select_views` does (views, batteries, no
    gain, complete); the first Fisher step ranks by ROI cells observed, as it does. The
    returned batteries are the routes in flight order; ``rows`` are in selection order,
    ``battery_s`` the flight time of the view's battery's route when it was inserted."""
    v = legs.vehicle
    cap, budget = v.capture_s, v.battery_s
    avail = legs.reachable & (obs.n_cells() > 0)
    refuse_unreachable(avail, legs.out_s + cap + legs.back_s, budget)
    R = _Routes(legs, cap, budget)
    sel = TourSelection()
    coverage = obs.n_cells().astype(np.float64)
    imap = utility.imap
    measure = completion_measure(utility)
    gains = GainCache(utility, obs, len(avail))
    n_sel = 0
    while True:
        if max_views is not None and n_sel >= max_views:
            sel.stop = "views"
            break
        g = gains.current()
        cost, where_r, where_k = R.insertions()
        if len(R.routes) < batteries:         # a new battery where no open one has room
            fresh = R.new_route_cost()
            use_new = ~np.isfinite(cost) & (fresh <= budget)
            cost = np.where(use_new, fresh, cost)
            where_r = np.where(use_new, len(R.routes), where_r)
            where_k = np.where(use_new, 0, where_k)
        if not (g[avail] > 0).any():
            if n_sel == 0 and imap.n_views == 0:
                g = coverage
            else:       # no single view gains (tracks of 3): best pairs, as select_views scores them
                rank = unfinished_area(measure, obs, accuracy_m) / np.maximum(cost, 1e-9)
                g = plateau_gains(utility, obs, avail & np.isfinite(cost), avail, np.where(np.isfinite(rank), rank, 0))
        ok = avail & (g > 0) & np.isfinite(cost)
        if not ok.any():
            sel.stop = "batteries" if (avail & (g > 0)).any() else "no gain"
            break
        rate = np.where(ok, g / np.maximum(cost, 1e-9), -np.inf)
        order = np.argsort(-rate, kind="stable")[:int(ok.sum())]
        best = -1
        for c in order:
            c = int(c)
            if where_r[c] == len(R.routes) or R.legs_safe(c, int(where_r[c]), int(where_k[c])):
                best = c
                break
        if best < 0:
            sel.stop = "batteries"
            break
        r, k = int(where_r[best]), int(where_k[best])
        R.insert(best, r, k, cost[best])
        avail[best] = False
        n_sel += 1
        gains.commit(best, avail)
        row = {"n_views": n_sel, "battery": r + 1, "candidate": best, "gain": float(g[best]),
               "cost_s": float(cost[best]), "gain_per_s": float(rate[best]), "battery_s": R.time[r]}
        if log_step(sel, row, measure, accuracy_m, complete_fraction, on_step):
            break
    sel.batteries = [list(r) for r in R.routes if r]
    return sel
