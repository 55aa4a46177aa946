"""Next-best-view study (paper Sec. IX): greedy selection from a finite candidate set."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .camera import Viewpoint
from .errors import InputError
from .terrain import Terrain

__all__ = ["nbv_candidates", "GreedyResult", "greedy_select", "shortlist", "rotation_about_axis"]


def rotation_about_axis(axis, angle_rad: float) -> np.ndarray:
    """Rodrigues rotation matrix, shape (3, 3)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * K @ K


def nbv_candidates(terrain: Terrain, n: int = 100, seed: int = 0, agl_m=(50.0, 150.0), tilt_deg: float = 45.0):
    """The paper's candidate set: xy uniform over the ROI, z = terrain + U(agl_m), a nadir
    camera rotated by U(-tilt, tilt) about a uniformly random axis.

    Returns positions (n, 3), rotations (n, 3, 3) and heights above ground (n,)."""
    if n < 1:
        raise InputError(f"the candidate set needs at least one view, got {n}")
    rng = np.random.default_rng([int(seed), 0xCA4D])
    jj, ii = np.nonzero(terrain.roi_mask)
    pick = rng.integers(0, len(jj), n)
    res = terrain.resolution
    x = terrain.x0 + (ii[pick] + rng.uniform(0, 1, n)) * res
    y = terrain.y0 + (jj[pick] + rng.uniform(0, 1, n)) * res
    ground = terrain.height_at(x, y)
    ground = np.where(np.isfinite(ground), ground, terrain.elevation[jj[pick], ii[pick]])
    agl = rng.uniform(agl_m[0], agl_m[1], n)
    P = np.column_stack([x, y, ground + agl])
    R = np.empty((n, 3, 3))
    nadir = Viewpoint.nadir((0, 0, 0)).world_from_camera
    for k in range(n):
        axis = rng.normal(size=3)
        R[k] = rotation_about_axis(axis, math.radians(rng.uniform(-tilt_deg, tilt_deg))) @ nadir
    return P, R, agl


@dataclass
class GreedyResult:
    order: list = field(default_factory=list)      # candidate indices in selection order
    utility: list = field(default_factory=list)    # utility value when selected
    rows: list = field(default_factory=list)       # progress rows (dicts)
    skipped: list = field(default_factory=list)    # candidates that see no ROI cell


#: candidates a step without single gains scores by their best pair (:func:`greedy_select`)
PLATEAU_SHORTLIST = 8


def best_pair_gains(utility, obs, firsts, partners) -> np.ndarray:
    """Per first view, the gain of its best pair with one of the ``partners`` (bool
    mask; never itself) by ``utility.pair_gains``, -inf where there is no partner."""
    firsts = np.asarray(firsts, dtype=np.int64)
    pg = np.asarray(utility.pair_gains(obs, firsts), dtype=np.float64)
    pg[:, ~np.asarray(partners, dtype=bool)] = -np.inf
    pg[np.arange(len(firsts)), firsts] = -np.inf
    return pg.max(axis=1) if pg.shape[1] else np.full(len(firsts), -np.inf)


def shortlist(g: np.ndarray, potential: np.ndarray, available: np.ndarray, size: int) -> np.ndarray:
    """The lookahead's first views: the ``ceil(size/2)`` best by single gain ``g`` and the
    rest by ``potential`` (uncertainty in view), among the ``available`` candidates,
    without repeats; ties to the lower index."""
    idx = np.flatnonzero(available)
    by_gain = idx[np.lexsort((idx, -g[idx]))]
    by_pot = idx[np.lexsort((idx, -potential[idx]))]
    out = list(by_gain[:(size + 1) // 2])
    for c in by_pot:
        if len(out) >= min(size, len(idx)):
            break
        if c not in out:
            out.append(int(c))
    return np.array(out, dtype=np.int64)


def greedy_select(utility, report_map, obs, agl: np.ndarray, k: int, evaluate=None, eval_every: int = 5,
                  on_step=None, lookahead: int = 0) -> GreedyResult:
    """Select ``k`` views greedily by ``utility`` (eq. 16) from the candidates in ``obs``.

    ``report_map`` is the InformationMap whose uncertainty and coverage are reported
    (for the fisher utility, the utility's own map). ``evaluate(order)`` returns a dict
    of extra columns (precision, completeness, ...) every ``eval_every`` views. Exact
    ties (e.g. the first Fisher step, where no single view lowers any bound) go to the
    candidate that observes the most ROI cells, then to the lowest index, so the result
    is deterministic.

    ``lookahead`` = L > 0: a two-step lookahead. Each step scores the L shortlisted
    candidates (:func:`shortlist`: half by single gain, half by the area-weighted bound
    they see) by the gain of their best pair with any other available candidate and
    commits the best first view only (then selects again), so the first view of a good
    pair is worth what the pair is worth. ``utility.pair_gains`` scores the pairs.

    A *plateau* of a utility counting tracks of 3 (``fisher-matched``: a second view of a
    cell gains nothing; ``lookahead`` 0, after the first step, no single view gains) is
    scored the same way over the :data:`PLATEAU_SHORTLIST` candidates seeing the most
    bound, where the one-step greedy would pick by coverage alone (with COLMAP's initial
    pair, the matched utility's default, the second view gains, so a plateau comes later
    if at all). Other utilities keep the paper's greedy and its tie-break.
    """
    n = len(obs)
    if k > n:
        raise InputError(f"cannot select {k} views from {n} candidates")
    res = GreedyResult()
    seen = obs.n_cells() > 0
    res.skipped = [int(i) for i in np.flatnonzero(~seen)]
    available = seen.copy()
    if available.sum() < k:
        raise InputError(f"only {int(available.sum())} of {n} candidates see the region of interest; "
                         f"cannot select {k}")
    same = getattr(utility, "imap", None) is report_map and utility.commits_to_map
    coverage = obs.n_cells()
    for step in range(k):
        g = np.asarray(utility.gains(obs), dtype=np.float64)
        g = np.where(available, np.nan_to_num(g, nan=-np.inf), -np.inf)
        score = g
        plateau = (lookahead == 0 and step > 0 and getattr(utility, "min_track", 2) >= 3
                   and not (g[available] > 0).any())
        if (lookahead > 0 or plateau) and available.sum() > 1:
            pot = _potential(report_map, obs)
            firsts = (shortlist(g, pot, available, lookahead) if lookahead > 0
                      else shortlist(pot, pot, available, PLATEAU_SHORTLIST))
            score = np.full(n, -np.inf)
            score[firsts] = best_pair_gains(utility, obs, firsts, available)
        top = np.flatnonzero(score >= score.max() - 1e-12 * max(abs(score.max()), 1e-300))
        best = int(top[np.argmax(coverage[top])])
        available[best] = False
        utility.commit(obs, [best])
        if not same:
            report_map.add_observed(obs, [best])
        res.order.append(best)
        res.utility.append(float(g[best]))
        row = {"n_views": step + 1, "candidate": best, "utility": float(g[best]),
               "uncertainty": report_map.uncertainty(), "observed": report_map.fraction_observed(2),
               "mean_agl": float(np.mean(agl[res.order]))}
        if evaluate is not None and ((step + 1) % eval_every == 0 or step + 1 == k):
            row.update(evaluate(list(res.order)))
        res.rows.append(row)
        if on_step is not None:
            on_step(step + 1, row)
    return res


def _potential(imap, obs) -> np.ndarray:
    """Per candidate, the area-weighted current bound of the cells it sees (m³): what it
    could lower at most."""
    return obs.cell_sums(np.nan_to_num(imap.state.bcache, nan=0.0).ravel() * imap.area_w.ravel())
