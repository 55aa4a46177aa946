"""The receding-horizon tour: replan after each battery, or after every N views, from the
information gathered so far (for use with a live link).

World frame and headings as in :mod:`fisherview.planners.tour`. No I/O.

The first plan is the one-shot tour (greedy selection by gain per second, then the
ordering). Then, repeatedly:

1. **Fly** the next part of the plan: the rest of the current battery's route, or its
   next ``replan_every`` views. What those views gathered is committed into the map of
   the information gathered (``captured`` says which images were taken; the simulation,
   without a link, takes them all, so the gathered map is the predicted one).
2. **Replan** from that map: the candidates not flown yet are selected again
   (:func:`~fisherview.planners.tour.select_views`, continuing the battery in flight from
   where it is with the time it has left, then the remaining batteries) on a copy of the
   map, and ordered again: the rest of the battery in flight by a 2-opt that keeps its
   start at the aircraft's position (the first leg safety-checked), the later batteries
   by :func:`~fisherview.planners.tour.order_batteries` (PyVRP, OR-Tools or 2-opt).

A utility with its own map (``fisher-matched``) gathers into that map too, and it is the
completion test's. It stops when the gathered map reaches the completion fraction, at
``max_views`` views flown, when the batteries are used, or when a replanning finds nothing
worth flying.
Every leg flown is one the planner checked: the greedy steps take only safe legs from
the current position, the 2-opt and the ordering forbid unsafe ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .tour import TourLegs, _flight_s, order_batteries, select_views, two_opt

__all__ = ["RecedingTour", "receding_tour"]


@dataclass
class RecedingTour:
    routes: list = field(default_factory=list)       # candidates flown per battery, in flight order
    times: list = field(default_factory=list)        # flight time per battery, s
    captured: list = field(default_factory=list)     # per battery: bool per view, the image was taken
    replans: list = field(default_factory=list)      # one row per plan (the first one included)
    first: list = field(default_factory=list)        # the first plan's routes (the one-shot tour)
    rows: list = field(default_factory=list)         # the first plan's selection rows (TourSelection.rows)
    solver: str = ""                                 # the ordering of the first plan
    stop: str = ""


def _continue_order(legs: TourLegs, cur: int, route) -> list:
    """The rest of a battery in flight, from candidate ``cur``: 2-opt over the legs with
    the first one from ``cur`` (inf where unsafe); the greedy order when it is not longer."""
    route = [int(c) for c in route]
    if len(route) < 2:
        return route
    idx = np.asarray(route, dtype=np.int64)
    ok, _ = legs.safe(np.repeat(legs.P[cur][None], len(idx), axis=0), legs.P[idx])
    first = np.full(len(legs.P), np.inf)
    first[idx[ok]] = legs.from_view(cur)[idx[ok]]
    pos = {c: k for k, c in enumerate(route)}
    return two_opt(route, legs.between(idx), first, legs.back_s, pos)


def receding_tour(make_utility, imap, obs, legs: TourLegs, batteries: int, accuracy_m: float,
                  complete_fraction: float, max_views: int | None = None, replan_every: int | None = None,
                  solver: str = "auto", captured=None, on_step=None, own=None) -> RecedingTour:
    """Fly and replan (module docstring). ``make_utility(map)`` gives the utility over a
    map; ``imap`` is the (empty) map of the information gathered, updated in place;
    ``obs`` the candidates' observations; ``captured(candidates) -> bool array`` which
    images of a flown part were taken (None: all). ``on_step`` sees the first plan's steps.

    ``own``: a utility keeping its own map (``fisher-matched``, its state empty), instead of
    ``make_utility``: the images taken are committed to it as well, each replanning selects
    on a copy of it (``own.copy(plan_map)``) and its map is the completion test's."""
    v = legs.vehicle
    measure = imap if own is None else own
    cap, budget = v.capture_s, v.battery_s
    flown = np.zeros(len(legs.P), dtype=bool)
    out = RecedingTour()
    t, cur = 0.0, None                 # the battery in flight: time since take-off, where it is
    while True:
        n_flown = int(flown.sum())
        left = batteries - len(out.routes) + (cur is not None)
        if left < 1:
            out.stop = "batteries"
            break
        plan_map = imap.copy()
        utility = make_utility(plan_map) if own is None else own.copy(plan_map)
        sel = select_views(utility, obs, legs, left, accuracy_m, complete_fraction,
                           None if max_views is None else max_views - n_flown, on_step if not out.replans else None,
                           None if cur is None else (t, cur), flown if out.replans else None)
        if cur is None:
            later, now = sel.batteries, []
        else:
            later, now = sel.batteries[1:], _continue_order(legs, cur, sel.batteries[0] if sel.batteries else [])
        routes, _, used = order_batteries(legs, later, max(1, left - (cur is not None)), solver) if later \
            else ([], [], "")
        if not out.replans:
            out.first, out.solver, out.rows = [list(r) for r in routes], used, sel.rows
        out.replans.append({"replan": len(out.replans), "views_flown": n_flown,
                            "battery": len(out.routes) + (cur is None), "battery_s_used": t,
                            "complete": measure.fraction_below(accuracy_m), "uncertainty": measure.uncertainty(),
                            "planned_views": len(now) + sum(map(len, routes)),
                            "planned_batteries": len(routes) + bool(now), "stop": sel.stop})
        if cur is not None and not now:      # nothing more on this battery: it flies home
            out.times.append(t + float(legs.back_s[cur]))
            t, cur = 0.0, None
            if not routes:
                out.stop = sel.stop or "no gain"
                break
        if cur is None:
            if not routes:
                out.stop = sel.stop or "no gain"
                break
            now = routes[0]
            out.routes.append([])
            out.captured.append([])
        part = now if replan_every is None else now[:replan_every]
        for c in part:
            t += float(legs.out_s[c] if cur is None else legs.from_view(cur)[c]) + cap
            cur = int(c)
            out.routes[-1].append(cur)
        took = np.ones(len(part), bool) if captured is None else np.asarray(captured(list(part)), dtype=bool)
        out.captured[-1].extend(bool(x) for x in took)
        flown[part] = True
        if took.any():
            ids = [c for c, k in zip(part, took) if k]
            imap.add_observed(obs, ids)
            if own is not None:
                own.commit(obs, ids)
        if len(part) == len(now):            # the battery's plan is flown: home
            out.times.append(t + float(legs.back_s[cur]))
            t, cur = 0.0, None
        if measure.fraction_below(accuracy_m) >= complete_fraction:
            out.stop = "complete"
            break
        if max_views is not None and int(flown.sum()) >= max_views:
            out.stop = "views"
            break
    if cur is not None:
        out.times.append(t + float(legs.back_s[cur]))
    assert all(abs(ft - _flight_s(legs, r, cap)) < 1e-6 for r, ft in zip(out.routes, out.times)), "flight times"
    assert all(ft <= budget + 1e-6 for ft in out.times), "a battery's flight exceeds its time"
    return out
