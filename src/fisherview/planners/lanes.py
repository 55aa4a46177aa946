"""Lanes of the coverage lawnmower (:mod:`fisherview.planners.coverage`): where they run
and in which order they are flown.

* :func:`dubins_length`: the closed-form length of the shortest Dubins path between
  poses, vectorised; with ``step``, the length of its samples as
  :func:`~fisherview.planners.coverage.dubins_path` draws them (each arc piece becomes
  its chord), so a plan's path length is the sum of the edge costs it was ordered by.
* :class:`LaneGrid`: parallel lanes over the ROI at one angle; lane ``k`` flown in
  direction ``d`` (0: the grid's angle, 1: against it) is the node ``2 k + d``, with its
  entry and exit poses ``(x, y, heading_rad)``.
* direction rules: :func:`long_side_angle` and :func:`contour_angle` (of :mod:`fisherview.terrain`).
* :func:`order_lanes`: ``boustrophedon`` (lane after lane, alternating directions),
  ``alternate`` (QGroundControl's "fly alternate transects": lanes 0, 2, 4, ..., then the
  others back, so turns are two lanes apart) or ``shortest``: the order and directions of
  least path length, an asymmetric TSP over the nodes (one of each lane's two) with the
  Dubins lengths between one lane's exit and the next's entry as edge costs. It is solved
  deterministically: nearest neighbour from every node, then 2-opt and or-opt descent
  from the best of them and from the boustrophedon and alternate orders (all their
  variants), then double-bridge kicks from a fixed seed on the best; the shortest of all
  is flown, so it is never longer than either lawnmower order. It met the Held-Karp
  optimum on most 5-15 lane grids of the built-in terrains (within 0.7 % on the others);
  40 lanes take ~0.25 s.

Poses are in world metres, headings in radians counter-clockwise from east.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely import affinity
from shapely.geometry import LineString

from ..errors import InputError
from ..terrain import contour_angle  # noqa: F401 - moved to the terrain (the survey checks use it); kept here

__all__ = ["dubins_length", "LaneGrid", "lane_grid", "long_side_angle", "contour_angle", "order_lanes",
           "tour_cost", "ORDERS"]

ORDERS = ("boustrophedon", "alternate", "shortest")
TWO_PI = 2 * math.pi
OR_MAX = 3
KICKS = 100


# ---------------------------------------------------------------------- Dubins lengths
def _words(a, b, d):
    """(t, p, q) of the six Dubins words LSL, RSR, LSR, RSL, RLR, LRL (the formulas of
    :func:`~fisherview.planners.coverage.dubins_path`, in its order), shape (6, 3, ...),
    NaN where a word does not exist."""
    m = np.mod
    sa, sb, ca, cb = np.sin(a), np.sin(b), np.cos(a), np.cos(b)
    cab = np.cos(a - b)
    out = []
    with np.errstate(invalid="ignore"):
        tmp = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
        th = np.arctan2(cb - ca, d + sa - sb)
        out.append((m(-a + th, TWO_PI), np.sqrt(np.where(tmp >= 0, tmp, np.nan)), m(b - th, TWO_PI)))
        tmp = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
        th = np.arctan2(ca - cb, d - sa + sb)
        out.append((m(a - th, TWO_PI), np.sqrt(np.where(tmp >= 0, tmp, np.nan)), m(-b + th, TWO_PI)))
        tmp = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
        p = np.sqrt(np.where(tmp >= 0, tmp, np.nan))
        th = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
        out.append((m(-a + th, TWO_PI), p, m(-m(b, TWO_PI) + th, TWO_PI)))
        tmp = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
        p = np.sqrt(np.where(tmp >= 0, tmp, np.nan))
        th = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
        out.append((m(a - th, TWO_PI), p, m(b - th, TWO_PI)))
        tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
        p = m(TWO_PI - np.arccos(np.where(np.abs(tmp) <= 1, tmp, np.nan)), TWO_PI)
        t = m(a - np.arctan2(ca - cb, d - sa + sb) + p / 2, TWO_PI)
        out.append((t, p, m(a - b - t + p, TWO_PI)))
        tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
        p = m(TWO_PI - np.arccos(np.where(np.abs(tmp) <= 1, tmp, np.nan)), TWO_PI)
        t = m(-a - np.arctan2(ca - cb, d + sa - sb) + p / 2, TWO_PI)
        out.append((t, p, m(m(b, TWO_PI) - a - t + p, TWO_PI)))
    return np.array([np.broadcast_arrays(*w) for w in out])


def _chords(angle, radius, step):
    """Length of an arc of ``angle`` (rad) drawn as dubins_path draws it: n equal pieces
    of at most ``step`` metres of arc, each replaced by its chord."""
    n = np.maximum(1.0, np.ceil(angle * radius / step))
    return n * 2 * radius * np.sin(angle / (2 * n))


def dubins_length(start, goal, radius: float, step: float | None = None) -> np.ndarray:
    """Length (m) of the shortest Dubins path of turn radius ``radius`` from ``start`` to
    ``goal`` poses ``(x, y, heading_rad)``, arrays broadcasting to shape (..., 3); the
    result has shape (...). With ``step``: the length of the samples of
    :func:`~fisherview.planners.coverage.dubins_path` ``(start, goal, radius, step)``
    (shorter by at most a fraction (step / radius)² / 24 of its arcs)."""
    s, g = np.broadcast_arrays(np.asarray(start, dtype=float), np.asarray(goal, dtype=float))
    dx, dy = g[..., 0] - s[..., 0], g[..., 1] - s[..., 1]
    d = np.hypot(dx, dy) / radius
    phi = np.arctan2(dy, dx)
    tpq = _words(np.mod(s[..., 2] - phi, TWO_PI), np.mod(g[..., 2] - phi, TWO_PI), d)
    total = tpq[:, 0] + tpq[:, 1] + tpq[:, 2]
    k = np.argmin(np.where(np.isnan(total), np.inf, total), axis=0)
    t, p, q = np.take_along_axis(tpq, k[None, None], axis=0)[0]
    if step is None:
        return radius * (t + p + q)
    mid = np.where(k < 4, radius * p, _chords(p, radius, step))
    return _chords(t, radius, step) + mid + _chords(q, radius, step)


# ---------------------------------------------------------------------- lane layout
@dataclass(frozen=True)
class LaneGrid:
    """Parallel lanes at ``angle_deg`` (counter-clockwise from east). Lane ``k`` runs from
    ``(x0, y)`` to ``(x1, y)`` of ``rows[k]`` in the frame rotated by ``-angle_deg`` about
    ``centre`` (the ROI polygon's centroid)."""

    angle_deg: float
    centre: tuple[float, float]
    rows: tuple

    @property
    def n_lanes(self) -> int:
        return len(self.rows)

    def to_world(self, x, y):
        """World coordinates of a point of the rotated frame."""
        ca, sa = math.cos(math.radians(self.angle_deg)), math.sin(math.radians(self.angle_deg))
        cx, cy = self.centre
        x, y = x - cx, y - cy
        return cx + ca * x - sa * y, cy + sa * x + ca * y

    def lane_samples(self, node: int, step: float) -> list[tuple[float, float, float]]:
        """Poses ``(x, y, heading)`` along lane ``node // 2`` in direction ``node % 2``, at
        most ``step`` metres apart, entry first."""
        k, d = divmod(int(node), 2)
        x0, x1, yl = self.rows[k]
        a, b = (x0, x1) if d == 0 else (x1, x0)
        head = math.radians(self.angle_deg) + (0.0 if d == 0 else math.pi)
        n = max(2, int(math.ceil(abs(b - a) / step)) + 1)
        return [(*self.to_world(a + (b - a) * i / (n - 1), yl), head) for i in range(n)]

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Entry and exit poses of every node, each (2 n_lanes, 3)."""
        entry, exit_ = [], []
        head = math.radians(self.angle_deg)
        for x0, x1, yl in self.rows:
            a, b = self.to_world(x0, yl), self.to_world(x1, yl)
            entry += [(*a, head), (*b, head + math.pi)]
            exit_ += [(*b, head), (*a, head + math.pi)]
        return np.array(entry), np.array(exit_)

    def lane_length_m(self) -> float:
        """Summed length of the lanes, metres."""
        return float(sum(abs(x1 - x0) for x0, x1, _ in self.rows))


def lane_grid(poly, angle_deg: float, spacing: float, lead_m: float = 0.0) -> LaneGrid:
    """Lanes ``spacing`` metres apart across the (multi)polygon ``poly`` at ``angle_deg``,
    the first half a spacing inside its rotated bounding box; each spans the polygon's
    extent along its line, extended by ``lead_m`` at both ends."""
    cen = poly.centroid
    rot = affinity.rotate(poly, -angle_deg, origin=cen)
    minx, miny, maxx, maxy = rot.bounds
    rows = []
    y = miny + spacing / 2
    while y < maxy:
        inter = rot.intersection(LineString([(minx - 10, y), (maxx + 10, y)]))
        if not inter.is_empty:
            xs = np.array(inter.bounds)[[0, 2]]
            rows.append((xs[0] - lead_m, xs[1] + lead_m, y))
        y += spacing
    if not rows:
        raise InputError("the region of interest is too small for one coverage lane")
    return LaneGrid(float(angle_deg), (cen.x, cen.y), tuple(rows))


def long_side_angle(poly) -> float:
    """Direction (degrees in [0, 180)) of the long side of the polygon's minimum rotated rectangle."""
    rect = poly.minimum_rotated_rectangle
    c = np.array(rect.exterior.coords)[:3]
    e1, e2 = c[1] - c[0], c[2] - c[1]
    long_edge = e1 if np.linalg.norm(e1) >= np.linalg.norm(e2) else e2
    return math.degrees(math.atan2(long_edge[1], long_edge[0])) % 180.0


# ---------------------------------------------------------------------- lane order
def tour_cost(tour, X) -> float:
    """Length of the turns of ``tour`` (nodes) under the extended cost matrix ``X`` (last
    row: from the start; last column: to the free end)."""
    S = X.shape[0] - 1
    t = np.asarray(tour)
    return float(X[S, t[0]] + X[t[:-1], t[1:]].sum())


def _lawnmowers(n_lanes: int, rule: str) -> list[list[int]]:
    """``rule``'s order as nodes, then its variants: mirrored lanes, flipped directions, both."""
    if rule == "alternate":
        lanes = list(range(0, n_lanes, 2)) + list(range(n_lanes - 1, -1, -1))[n_lanes % 2::2]
    else:
        lanes = list(range(n_lanes))
    base = [2 * k + (m % 2) for m, k in enumerate(lanes)]
    mirror = [2 * (n_lanes - 1 - (v // 2)) + v % 2 for v in base]
    return [base, mirror, [v ^ 1 for v in base], [v ^ 1 for v in mirror]]


def _nearest_neighbour(X, n_lanes: int) -> np.ndarray:
    """Nearest-neighbour tours (rows) starting at every node at once."""
    N = 2 * n_lanes
    C = X[:N, :N]
    tours = np.zeros((N, n_lanes), dtype=np.int64)
    tours[:, 0] = np.arange(N)
    visited = np.zeros((N, n_lanes), dtype=bool)
    visited[np.arange(N), np.arange(N) // 2] = True
    rows = np.arange(N)
    for m in range(1, n_lanes):
        cost = np.where(np.repeat(visited, 2, axis=1), np.inf, C[tours[:, m - 1]])
        nxt = np.argmin(cost, axis=1)
        tours[:, m] = nxt
        visited[rows, nxt // 2] = True
    return tours


def _best_move(t, X):
    """The best 2-opt (reverse a run, flipping its lanes) or or-opt (move a run of 1 to 3
    lanes elsewhere, either way round) move: (gain < 0 improves, new tour)."""
    S = X.shape[0] - 1
    n = len(t)
    prev, nxt, f = np.r_[S, t[:-1]], np.r_[t[1:], S], t ^ 1
    # 2-opt: reversing a run with its lanes flipped keeps its inner turns' lengths (a
    # Dubins path flown backwards), so only the two joins change
    D = X[prev[:, None], f[None, :]] + X[f[:, None], nxt[None, :]] - X[prev, t][:, None] - X[t, nxt][None, :]
    D[np.tril_indices(n, -1)] = np.inf
    k = int(np.argmin(D))
    best, move = D.flat[k], ("2opt",) + divmod(k, n)
    U, V = np.r_[S, t], np.r_[t, S]          # the join before position p: U[p] -> V[p]
    for m in range(1, min(OR_MAX, n - 1) + 1):
        i = np.arange(n - m + 1)
        first, last = t[i], t[i + m - 1]
        pv, nx = U[i], V[i + m]
        removed = X[pv, first] + X[last, nx] - X[pv, nx]
        p = np.arange(n + 1)
        blocked = (p[None, :] >= i[:, None]) & (p[None, :] <= (i + m)[:, None])
        for rev in (False, True):
            a, b = (last ^ 1, first ^ 1) if rev else (first, last)
            D = X[U[None, :], a[:, None]] + X[b[:, None], V[None, :]] - X[U, V][None, :] - removed[:, None]
            D[blocked] = np.inf
            k = int(np.argmin(D))
            if D.flat[k] < best:
                best, move = D.flat[k], ("or", int(i[k // (n + 1)]), m, k % (n + 1), rev)
    if move[0] == "2opt":
        _, i, j = move
        new = np.r_[t[:i], t[i:j + 1][::-1] ^ 1, t[j + 1:]]
    else:
        _, i, m, p, rev = move
        seg = t[i:i + m][::-1] ^ 1 if rev else t[i:i + m]
        rest = np.r_[t[:i], t[i + m:]]
        q = p if p < i else p - m
        new = np.r_[rest[:q], seg, rest[q:]]
    return best, new


def _improve(tour, X, max_moves: int) -> np.ndarray:
    """Best-improvement 2-opt / or-opt descent to a local optimum."""
    t = np.asarray(tour, dtype=np.int64)
    for _ in range(max_moves):
        gain, new = _best_move(t, X)
        if not gain < -1e-7:
            break
        t = new
    return t


def _kicked(tour, X, kicks: int, max_moves: int) -> np.ndarray:
    """Iterated local search: ``kicks`` double-bridge kicks (A B C D -> A C B D at cuts
    drawn from a fixed seed, so the result is deterministic), each followed by the
    descent and kept when shorter."""
    rng = np.random.default_rng(0)
    best, best_cost = tour, tour_cost(tour, X)
    n = len(tour)
    if n < 4:
        return best
    for _ in range(kicks):
        a, b, c = np.sort(rng.choice(np.arange(1, n), 3, replace=False))
        t = _improve(np.r_[best[:a], best[b:c], best[a:b], best[c:]], X, max_moves)
        cost = tour_cost(t, X)
        if cost < best_cost - 1e-7:
            best, best_cost = t, cost
    return best


def order_lanes(entry: np.ndarray, exit_: np.ndarray, rule: str, radius: float, step: float | None = None,
                start=None, n_improved: int = 4) -> tuple[list[int], float]:
    """The order of the nodes to fly (one per lane) and the summed length of its turns
    (and of the transit from ``start``), metres.

    ``entry``, ``exit_``: (2 n_lanes, 3) poses of :meth:`LaneGrid.poses`; ``start``: the
    aircraft's pose ``(x, y, heading_rad)`` or None (the first lane's entry costs
    nothing). Turns are Dubins paths of ``radius`` (their sampled length at ``step``, see
    :func:`dubins_length`). Without a start, ``boustrophedon`` and ``alternate`` return
    their plain order (lane 0 first, in the grid's direction); with one, the cheapest of
    their four variants (first lane at either end, either direction). ``shortest`` also
    improves the ``n_improved`` best nearest-neighbour tours.
    """
    if rule not in ORDERS:
        raise InputError(f"unknown coverage lane order {rule!r}; choose {', '.join(ORDERS)}")
    N = len(entry)
    n_lanes = N // 2
    X = np.zeros((N + 1, N + 1))
    X[:N, :N] = dubins_length(exit_[:, None, :], entry[None, :, :], radius, step)
    X[np.arange(N), np.arange(N) ^ 1] = np.inf          # a lane follows no part of itself
    X[np.arange(N), np.arange(N)] = np.inf
    if start is not None:
        X[N, :N] = dubins_length(np.asarray(start, dtype=float)[:3], entry, radius, step)
    candidates = _lawnmowers(n_lanes, rule if rule != "shortest" else "boustrophedon")
    if rule == "shortest":
        candidates += _lawnmowers(n_lanes, "alternate")
    elif start is None:
        return candidates[0], tour_cost(candidates[0], X)
    tours = [np.array(c) for c in candidates]
    if rule == "shortest" and n_lanes > 1:
        nn = _nearest_neighbour(X, n_lanes)
        nn_cost = X[N, nn[:, 0]] + X[nn[:, :-1], nn[:, 1:]].sum(axis=1)
        seeds = [nn[k] for k in np.argsort(nn_cost, kind="stable")[:n_improved]] + tours
        tours += [_improve(s, X, 20 * n_lanes) for s in seeds]
        tours.append(_kicked(min(tours, key=lambda t: tour_cost(t, X)), X, KICKS, 20 * n_lanes))
    costs = [tour_cost(t, X) for t in tours]
    best = 0
    for k, c in enumerate(costs):       # the earliest of (near) ties: the plain order first
        if c < costs[best] - 1e-9 * (1.0 + costs[best]):
            best = k
    return [int(v) for v in tours[best]], costs[best]
