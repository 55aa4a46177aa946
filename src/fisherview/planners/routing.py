"""Ordering a tour's views: the vehicle-routing problem of :func:`fisherview.planners.tour.order_batteries`.

The problem: views ``idx`` (candidate indices), the leg times between them ``T`` (s,
asymmetric: climbing and descending differ; inf where a leg is unsafe), the take-off and
return legs ``out_s`` / ``back_s`` per candidate, a capture time per view, one vehicle per
battery whose flight may last ``budget`` seconds, the take-off point as depot. All times go
to the solvers in centiseconds (integers). Measured (docs/tours.md, session 21): on three
tours PyVRP's 500 iterations found flights 0.2-6 % shorter than OR-Tools' cheapest arc +
greedy descent, but the tours it ordered reached 95 % later on the valley's result seeds
(a shorter flight may fly its most informative views later), so OR-Tools stays the
default (``auto``) and PyVRP is ``--solver pyvrp``:

* :func:`pyvrp_routes`: PyVRP's hybrid genetic search, ``PYVRP_ITERATIONS`` iterations from
  seed 0 (an iteration count, not a time limit, so the routes are the same on every
  machine);
* :func:`ortools_routes`: Google OR-Tools' routing solver (cheapest-arc start,
  greedy-descent local search, no time limit; a view may be dropped at a price no saving
  beats, so a route that drops one is rejected by the caller);
* :func:`two_opt`: an asymmetric 2-opt of one battery's route (the fallback without either).

Each returns the routes as lists of candidate indices, or None when its solver is not
installed or finds nothing.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PYVRP_ITERATIONS", "pyvrp_routes", "ortools_routes", "two_opt"]

#: PyVRP's search length (iterations of its genetic search; 500 measured: docs/tours.md)
PYVRP_ITERATIONS = 500
_SCALE = 100.0                        # centiseconds: integer arc costs


def _node_costs(idx, T, out_s, back_s, cap, budget):
    """Integer arc costs (m + 1, m + 1), node 0 the depot (the take-off point), node k the
    view idx[k - 1]; an arc into a view includes its capture time; unsafe arcs cost more
    than any battery may fly."""
    m = len(idx)
    big = int(budget * _SCALE) * 10 + 1
    node_t = np.zeros((m + 1, m + 1))
    node_t[0, 1:] = out_s[idx] + cap
    node_t[1:, 0] = back_s[idx]
    node_t[1:, 1:] = T + cap
    cost = np.where(np.isfinite(node_t), np.round(node_t * _SCALE), big).astype(np.int64)
    np.fill_diagonal(cost, 0)
    return cost, big


def pyvrp_routes(idx, T, out_s, back_s, cap, budget, vehicles, iterations: int = PYVRP_ITERATIONS):
    """PyVRP over views ``idx`` (module docstring), or None when PyVRP is missing or its
    best solution is infeasible."""
    try:
        from pyvrp import Model
        from pyvrp.stop import MaxIterations
    except ImportError:
        return None
    m = len(idx)
    if m == 0:
        return []
    cost, _ = _node_costs(idx, T, out_s, back_s, cap, budget)
    model = Model()
    locs = [model.add_location(x=0, y=0) for _ in range(m + 1)]
    model.add_depot(locs[0])
    for k in range(m):
        model.add_client(locs[k + 1])
    model.add_vehicle_type(num_available=int(vehicles), shift_duration=int(math.floor(budget * _SCALE)))
    for a in range(m + 1):
        for b in range(m + 1):
            if a != b:
                c = int(cost[a, b])
                model.add_edge(locs[a], locs[b], distance=c, duration=c)
    res = model.solve(stop=MaxIterations(int(iterations)), seed=0, display=False, collect_stats=False)
    if not res.best.is_feasible():
        return None
    return [[int(idx[act.idx]) for act in route if act.is_client()] for route in res.best.routes()
            if route.num_clients()]


def two_opt(route, T, out_s, back_s, pos) -> list:
    """Asymmetric 2-opt of one battery's route (candidate indices): reverse segments while
    the flight time (take-off leg, legs ``T[pos[a], pos[b]]``, return leg) decreases."""
    route = np.asarray(route, dtype=np.int64)
    if len(route) < 2:
        return [int(c) for c in route]
    k = np.array([pos[int(c)] for c in route])

    def cost(kk, rr):
        return out_s[rr[0]] + back_s[rr[-1]] + T[kk[:-1], kk[1:]].sum()
    best = cost(k, route)
    improved = True
    while improved:
        improved = False
        for i in range(len(route) - 1):
            for j in range(i + 1, len(route)):
                kk = np.concatenate([k[:i], k[i:j + 1][::-1], k[j + 1:]])
                rr = np.concatenate([route[:i], route[i:j + 1][::-1], route[j + 1:]])
                c = cost(kk, rr)
                if c < best - 1e-9:
                    k, route, best, improved = kk, rr, c, True
    return [int(c) for c in route]


def ortools_routes(idx, T, out_s, back_s, cap, budget, vehicles):
    """OR-Tools VRP over views ``idx`` (or None when OR-Tools is missing or finds nothing)."""
    try:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2
    except ImportError:
        return None
    m = len(idx)
    cost, big = _node_costs(idx, T, out_s, back_s, cap, budget)
    manager = pywrapcp.RoutingIndexManager(m + 1, vehicles, 0)
    routing = pywrapcp.RoutingModel(manager)
    cb = routing.RegisterTransitMatrix(cost.tolist())      # node-indexed, evaluated in C++
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    routing.AddDimension(cb, 0, int(math.floor(budget * _SCALE)), True, "time")
    for k in range(1, m + 1):      # a view may be dropped, at a price no route saving beats
        routing.AddDisjunction([manager.NodeToIndex(k)], big * (m + 1))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GREEDY_DESCENT
    sol = routing.SolveWithParameters(params)
    if sol is None:
        return None
    routes = []
    for v in range(vehicles):
        i, r = routing.Start(v), []
        while not routing.IsEnd(i):
            node = manager.IndexToNode(i)
            if node:
                r.append(int(idx[node - 1]))
            i = sol.Value(routing.NextVar(i))
        if r:
            routes.append(r)
    return routes
