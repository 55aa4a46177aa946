"""View utilities behind one protocol (paper Sec. IX and its baselines).

Every utility scores candidate views against its own per-cell state, commits views, and
reports a per-cell map. Visibility is shared: all of them see what the information
map's visibility model sees (footprint, incidence < 90°, terrain occlusion), through a
cached :class:`~fisherview.information.Observations` list per candidate set.

* ``fisher`` — eq. 15: decrease of the area-weighted mean Cramér-Rao bound (m).
* ``spherical`` — Roberts et al. 2017 as the authors implemented it (see
  ``shared/spec/reference-notes.md``): K = 256 upper-hemisphere directions on a
  golden-angle spiral; a view covers direction s of a cell when the angle between s and
  the cell→camera direction is below (π/8)·2^(-max(d - t0, 0)/t_half), t0 = 100 m,
  t_half = 30 m; cell score Σ (2π/K) max(0, s·n) over covered s (at most ≈ π); utility =
  summed score increase; scores start at 0 (the authors' code started at 1.0, a bug).
* ``exploration`` — number of cells in view not yet seen by two or more views (for a set
  of views: the increase of Σ min(views, 2) over cells).
* ``geometric`` — a hand-crafted reconstructability heuristic in the style of Smith et
  al. 2018 / Hoppe et al. 2012. For two views i, j of a cell with triangulation angle θ,
  distances d_i, d_j and incidence angles α_i, α_j the pair quality is
  ``q = σ(k (θ - θ0)) · (1 - min(θ / θ_max, 1)) · min(d_ref / max(d_i, d_j), 1) · cos α_i cos α_j``
  with σ the logistic function, k = 32 rad⁻¹, θ0 = 10°, θ_max = 60°, d_ref = 100 m;
  the cell score is ``1 - exp(-Σ_pairs q)`` (diminishing returns), utility = area-weighted
  score increase. Up to 24 views per cell are remembered.
* ``random`` — seeded uniform scores: the study picks a random unused candidate.
"""

from __future__ import annotations

import math
from typing import Protocol

import numba as nb
import numpy as np
from numba import prange

from .errors import InputError
from . import kernels as K
from .information import InformationMap, Observations

__all__ = ["Utility", "UTILITIES", "SURVEY_UTILITIES", "make_utility", "tree_gains_by_sequences", "FisherUtility", "SphericalUtility", "ExplorationUtility",
           "GeometricUtility", "RandomUtility"]

_JIT = dict(cache=True, nogil=True, error_model="numpy")


class Utility(Protocol):
    """What a planner needs of a view utility (NBV greedy selection and the active
    receding-horizon planner call only these; a new utility needs no planner edit).

    All gains are "more is better" numbers in the utility's own units.
    """

    name: str
    imap: InformationMap            #: visibility model (and, for fisher, the scored map)
    commits_to_map: bool            #: ``commit`` also commits to ``imap``

    def observe(self, views) -> Observations: ...
    def gains(self, obs: Observations) -> np.ndarray: ...
    def gains_sets(self, obs: Observations, offsets: np.ndarray) -> np.ndarray: ...
    def commit(self, obs: Observations, indices) -> None: ...
    def cell_map(self) -> np.ndarray: ...
    def commit_views(self, P: np.ndarray, R: np.ndarray) -> None: ...
    def sequence_gains(self, P: np.ndarray, R: np.ndarray, offsets: np.ndarray) -> np.ndarray: ...
    def tree_gains(self, SP: np.ndarray, SR: np.ndarray, feasible: np.ndarray, M: int, D: int) -> np.ndarray: ...


class _Base:
    """Shared parts: an InformationMap for visibility (and, for fisher, for gains)."""

    name = "base"
    #: True when :meth:`commit` already commits the views to ``imap``
    commits_to_map = False

    def __init__(self, imap: InformationMap):
        self.imap = imap
        self._wnx = imap.window[3]

    @property
    def terrain(self):
        return self.imap.terrain

    def observe(self, views) -> Observations:
        """Visibility of candidate views, computed once."""
        return self.imap.observations(views)

    def gains(self, obs: Observations) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def commit(self, obs: Observations, indices) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def gains_sets(self, obs: Observations, offsets: np.ndarray) -> np.ndarray:
        """Gains of view sets (views ``offsets[s]:offsets[s+1]`` of ``obs`` together)."""
        out = np.empty(len(offsets) - 1)
        for s in range(len(out)):
            out[s] = self._set_gain(obs, np.arange(offsets[s], offsets[s + 1]))
        return out

    def pair_gains(self, obs: Observations, firsts) -> np.ndarray:
        """(len(firsts), len(obs)): gains of the view pairs {firsts[q], k} (column
        ``firsts[q]``: the single gain). Generic: one set gain per pair."""
        firsts = np.atleast_1d(np.asarray(firsts, dtype=np.int64))
        out = np.empty((len(firsts), len(obs)))
        for q, a in enumerate(firsts):
            for k in range(len(obs)):
                out[q, k] = self._set_gain(obs, np.array([a] if k == a else [a, k]))
        return out

    def _set_gain(self, obs, idx):  # generic: commit on a copy, measure
        raise NotImplementedError

    def cell_map(self) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def _full(self, w):
        return self.imap.to_grid(w)

    # ------------------------------------------------- what planners call
    def commit_views(self, P, R) -> None:
        """Commit executed views, given as positions (n, 3) and rotations (n, 3, 3), to the
        utility's state and to ``imap``."""
        obs = self.observe((P, R))
        self.commit(obs, np.arange(len(P)))
        if not self.commits_to_map:
            self.imap.add_observed(obs, np.arange(len(P)))

    def sequence_gains(self, P, R, offsets) -> np.ndarray:
        """Gains of view sets given as arrays: set s is views ``offsets[s]:offsets[s+1]``."""
        return self.gains_sets(self.observe((P, R)), offsets)

    def tree_gains(self, SP, SR, feasible, M, D) -> np.ndarray:
        """Gains of every leaf sequence of an M-ary depth-D planning tree (segment views
        ``SP`` (n_seg, V, 3), ``SR`` (n_seg, V, 3, 3); ``feasible[sid]`` False prunes;
        -inf for pruned leaves). Each leaf scored on its own (the reference)."""
        return tree_gains_by_sequences(self, SP, SR, feasible, M, D)


#: every leaf sequence scored on its own (the tree kernel's reference; lives with the kernel)
tree_gains_by_sequences = K.tree_gains_by_sequences


class FisherUtility(_Base):
    """The paper's Fisher-information utility (eq. 15), in metres of eq.-19 uncertainty."""

    name = "fisher"
    commits_to_map = True
    #: a view's gain depends only on the cells it observes (a commit changes the gains of
    #: the views sharing a cell with it, no others)
    local_gains = True

    def __init__(self, imap: InformationMap):
        super().__init__(imap)
        self._work = None       # TreeWork: per-thread working copies for tree_gains
        self._work_version = -1

    def gains(self, obs):
        return self.imap.gains_observed(obs)

    def gains_sets(self, obs, offsets):
        return self.imap.gains_arrays(obs.P, obs.R, offsets)

    def commit(self, obs, indices):
        self.imap.add_observed(obs, indices)

    def pair_gains(self, obs, firsts):
        """(len(firsts), len(obs)) gains of the pairs {firsts[q], k} (shared cells only)."""
        return self.imap.pair_gains_observed(obs, firsts)


    def commit_views(self, P, R):
        self.imap.add((P, R))

    def sequence_gains(self, P, R, offsets):
        return self.imap.gains_arrays(P, R, offsets)

    def cell_map(self):
        return self.imap.bounds()

    def tree_gains(self, SP, SR, feasible, M, D):
        """The tree kernel: each segment's views applied once, on per-thread working
        copies with undo logs (prefix sharing); equal to the reference to 1e-15."""
        imap = self.imap
        # per segment, the footprint boxes of its views: log capacity and cost estimate
        boxes = K.segment_boxes(imap.scene, imap.params, SP, SR, feasible)
        work = self._ensure_work(min(int(boxes.max(initial=0)), int(imap.roi_w.size)), D)
        units = K.balance_units(boxes, M, D, work.F.shape[0])
        return K.tree_gains(imap.scene, imap.params, SP, SR, feasible, M, D, work, units)

    def _ensure_work(self, cap, D):
        """Working copies equal to the map, with undo logs of at least ``cap`` cells per
        level for a depth-``D`` tree."""
        st = self.imap.state
        w = self._work
        T = max(1, nb.get_num_threads())
        if w is None or w.F.shape[0] != T:
            w = K.TreeWork(np.repeat(st.info[None], T, axis=0), np.repeat(st.bcache[None], T, axis=0),
                           np.full((T,) + st.bcache.shape, -1, dtype=np.int64), np.zeros((T, D, 0), np.int64),
                           np.zeros((T, D, 0, 6)), np.zeros((T, D, 0)), np.zeros(T, dtype=np.int64))
            self._work_version = self.imap.version
        elif self._work_version != self.imap.version:
            for t in range(T):
                w.F[t] = st.info
                w.b[t] = st.bcache
            self._work_version = self.imap.version
        if cap > w.log_cell.shape[2] or w.log_cell.shape[1] != D:
            c = max(w.log_cell.shape[2], int(cap * 1.25) + 16)
            w = w._replace(log_cell=np.zeros((T, D, c), dtype=np.int64), log_F=np.zeros((T, D, c, 6)),
                           log_b=np.zeros((T, D, c)))
        self._work = w
        return w


def hemisphere_directions(k: int = 256) -> np.ndarray:
    """K unit vectors on the upper hemisphere, golden-angle spiral, shape (K, 3)."""
    i = np.arange(k) + 0.5
    z = 1.0 - i / k              # uniform in z over (0, 1]: equal-area on the hemisphere
    r = np.sqrt(1.0 - z * z)
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


@nb.njit(inline="always", **_JIT)
def _cone(d, t0, th):
    return math.cos((math.pi / 8.0) * 2.0 ** (-max(d - t0, 0.0) / th))


@nb.njit(parallel=True, **_JIT)
def _spherical_gains(offsets, cells, dirs, dists, S, weight, covered, t0, th):
    n = offsets.shape[0] - 1
    K = S.shape[0]
    out = np.zeros(n)
    for k in prange(n):
        g = 0.0
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            cc = _cone(dists[e], t0, th)
            for s in range(K):
                if covered[c, s]:
                    continue
                if S[s, 0] * dirs[e, 0] + S[s, 1] * dirs[e, 1] + S[s, 2] * dirs[e, 2] > cc:
                    g += weight[c, s]
        out[k] = g
    return out


@nb.njit(**_JIT)
def _spherical_commit(offsets, cells, dirs, dists, S, covered, sel, t0, th):
    K = S.shape[0]
    for q in range(sel.shape[0]):
        k = sel[q]
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            cc = _cone(dists[e], t0, th)
            for s in range(K):
                if S[s, 0] * dirs[e, 0] + S[s, 1] * dirs[e, 1] + S[s, 2] * dirs[e, 2] > cc:
                    covered[c, s] = True


class SphericalUtility(_Base):
    """Roberts et al. 2017 spherical coverage (module docstring)."""

    name = "spherical"

    def __init__(self, imap, n_dirs=256, t0=100.0, t_half=30.0):
        super().__init__(imap)
        self.S = hemisphere_directions(n_dirs)
        wny, wnx = imap.window[2:]
        nrm = imap.normals_w.reshape(-1, 3)
        self.weight = np.ascontiguousarray((2 * math.pi / n_dirs) * np.maximum(0.0, nrm @ self.S.T))
        self.weight[~imap.roi_w.ravel()] = 0.0
        self.covered = np.zeros((wny * wnx, n_dirs), dtype=np.bool_)
        self.t0, self.t_half = float(t0), float(t_half)

    def gains(self, obs):
        return _spherical_gains(obs.offsets, obs.cells, obs.dirs, obs.dists, self.S, self.weight, self.covered,
                                self.t0, self.t_half)

    def commit(self, obs, indices):
        sel = np.atleast_1d(np.asarray(indices, dtype=np.int64))
        _spherical_commit(obs.offsets, obs.cells, obs.dirs, obs.dists, self.S, self.covered, sel, self.t0,
                          self.t_half)

    def _set_gain(self, obs, idx):
        saved = self.covered.copy()
        before = self.score_total()
        self.commit(obs, idx)
        g = self.score_total() - before
        self.covered = saved
        return g

    def score_total(self):
        return float((self.weight * self.covered).sum())

    def cell_map(self):
        wny, wnx = self.imap.window[2:]
        return self._full((self.weight * self.covered).sum(axis=1).reshape(wny, wnx))


@nb.njit(parallel=True, **_JIT)
def _exploration_gains(offsets, cells, count):
    n = offsets.shape[0] - 1
    out = np.zeros(n)
    for k in prange(n):
        g = 0.0
        for e in range(offsets[k], offsets[k + 1]):
            if count[cells[e]] < 2:
                g += 1.0
        out[k] = g
    return out


class ExplorationUtility(_Base):
    """Cells in view not yet seen by two or more views."""

    name = "exploration"

    def __init__(self, imap):
        super().__init__(imap)
        wny, wnx = imap.window[2:]
        self.count = np.zeros(wny * wnx, dtype=np.int64)

    def gains(self, obs):
        return _exploration_gains(obs.offsets, obs.cells, self.count)

    def commit(self, obs, indices):
        for k in np.atleast_1d(indices):
            np.add.at(self.count, obs.cells[obs.offsets[k]:obs.offsets[k + 1]], 1)

    def _set_gain(self, obs, idx):
        c = np.concatenate([obs.cells[obs.offsets[k]:obs.offsets[k + 1]] for k in idx]) if len(idx) else \
            np.zeros(0, np.int64)
        add = np.bincount(c, minlength=len(self.count))
        return float((np.minimum(self.count + add, 2) - np.minimum(self.count, 2)).sum())

    def cell_map(self):
        wny, wnx = self.imap.window[2:]
        return self._full(self.count.reshape(wny, wnx).astype(float))


GEO_SLOTS = 24


@nb.njit(inline="always", **_JIT)
def _pair_quality(ax, ay, az, da, ca, bx, by, bz, db, cb):
    cth = min(1.0, max(-1.0, ax * bx + ay * by + az * bz))
    th = math.acos(cth)
    tri = 1.0 / (1.0 + math.exp(-32.0 * (th - math.radians(10.0)))) * (1.0 - min(th / math.radians(60.0), 1.0))
    return tri * min(100.0 / max(da, db), 1.0) * ca * cb


@nb.njit(inline="always", **_JIT)
def _pair_sum(dirs, dists, cosinc, e, mem, n, c):
    """Σ pair quality of observation e with the n remembered views of cell c."""
    add = 0.0
    for m in range(n):
        add += _pair_quality(dirs[e, 0], dirs[e, 1], dirs[e, 2], dists[e], cosinc[e],
                             mem[c, m, 0], mem[c, m, 1], mem[c, m, 2], mem[c, m, 3], mem[c, m, 4])
    return add


@nb.njit(parallel=True, **_JIT)
def _geometric_gains(offsets, cells, dirs, dists, cosinc, area, mem, nmem, qsum):
    n = offsets.shape[0] - 1
    out = np.zeros(n)
    for k in prange(n):
        g = 0.0
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            add = _pair_sum(dirs, dists, cosinc, e, mem, nmem[c], c)
            g += area[c] * (math.exp(-qsum[c]) - math.exp(-(qsum[c] + add)))
        out[k] = g
    return out


@nb.njit(**_JIT)
def _geometric_commit(offsets, cells, dirs, dists, cosinc, mem, nmem, qsum, sel):
    for q in range(sel.shape[0]):
        k = sel[q]
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            qsum[c] += _pair_sum(dirs, dists, cosinc, e, mem, nmem[c], c)
            if nmem[c] < mem.shape[1]:
                m = nmem[c]
                mem[c, m, 0] = dirs[e, 0]
                mem[c, m, 1] = dirs[e, 1]
                mem[c, m, 2] = dirs[e, 2]
                mem[c, m, 3] = dists[e]
                mem[c, m, 4] = cosinc[e]
                nmem[c] += 1


class GeometricUtility(_Base):
    """Hand-crafted reconstructability heuristic (module docstring gives the formula)."""

    name = "geometric"

    def __init__(self, imap):
        super().__init__(imap)
        wny, wnx = imap.window[2:]
        n = wny * wnx
        self.area = imap.area_w.ravel().copy()
        self.mem = np.zeros((n, GEO_SLOTS, 5))
        self.nmem = np.zeros(n, dtype=np.int64)
        self.qsum = np.zeros(n)
        self._nrm = np.ascontiguousarray(imap.normals_w.reshape(-1, 3))

    def _cosinc(self, obs):
        return np.einsum("ij,ij->i", obs.dirs, self._nrm[obs.cells])

    def gains(self, obs):
        return _geometric_gains(obs.offsets, obs.cells, obs.dirs, obs.dists, self._cosinc(obs), self.area, self.mem,
                                self.nmem, self.qsum)

    def commit(self, obs, indices):
        sel = np.atleast_1d(np.asarray(indices, dtype=np.int64))
        _geometric_commit(obs.offsets, obs.cells, obs.dirs, obs.dists, self._cosinc(obs), self.mem, self.nmem,
                          self.qsum, sel)

    def _set_gain(self, obs, idx):
        saved = (self.mem.copy(), self.nmem.copy(), self.qsum.copy())
        before = self.score_total()
        self.commit(obs, idx)
        g = self.score_total() - before
        self.mem, self.nmem, self.qsum = saved
        return g

    def score_total(self):
        return float((self.area * (1.0 - np.exp(-self.qsum))).sum())

    def cell_map(self):
        wny, wnx = self.imap.window[2:]
        return self._full((1.0 - np.exp(-self.qsum)).reshape(wny, wnx))


class RandomUtility(_Base):
    """Seeded uniform scores; commits change nothing but the information map."""

    name = "random"
    commits_to_map = True

    def __init__(self, imap, seed=0):
        super().__init__(imap)
        self.rng = np.random.default_rng([int(seed), 0xA4D])

    def gains(self, obs):
        return self.rng.uniform(0.0, 1.0, len(obs))

    def gains_sets(self, obs, offsets):
        return self.rng.uniform(0.0, 1.0, len(offsets) - 1)

    def commit(self, obs, indices):
        self.imap.add_observed(obs, indices)

    def cell_map(self):
        return self.imap.bounds()


from .matching import MatchedFisherUtility, MatchedPairsFisherUtility  # noqa: E402  (they build on InformationMap only)
from ._config_base import MATCHED_METRICS  # noqa: E402

UTILITIES = {"fisher": FisherUtility, "spherical": SphericalUtility, "exploration": ExplorationUtility,
             "geometric": GeometricUtility, "random": RandomUtility, "fisher-matched": MatchedFisherUtility,
             "fisher-matched-pairs": MatchedPairsFisherUtility}
#: utilities the active (receding-horizon) planner can score planning trees with
SURVEY_UTILITIES = ("fisher", "spherical", "exploration", "geometric", "random", "fisher-matched",
                    "fisher-matched-pairs")


def make_utility(name: str, imap: InformationMap, seed: int = 0, floor_m: float = 0.0, initial_pair=None):
    """A utility by name over the visibility model of ``imap``; ``floor_m`` > 0: the bound
    floor of the matched utilities (:class:`~fisherview.matching.MatchedFisherUtility`),
    ``initial_pair`` (``fisher-matched``; None: its default) whether its first two views are
    COLMAP's initial pair."""
    if name not in UTILITIES:
        raise InputError(f"unknown metric {name!r}; choose from {', '.join(UTILITIES)}")
    if floor_m and name not in MATCHED_METRICS:
        raise InputError(f"a bound floor needs a matched utility (fisher-matched, fisher-matched-pairs), not {name!r}")
    if name == "fisher-matched":
        return MatchedFisherUtility(imap, floor_m=floor_m, initial_pair=initial_pair)
    if floor_m:
        return UTILITIES[name](imap, floor_m=floor_m)
    if name == "random":
        return RandomUtility(imap, seed)
    return UTILITIES[name](imap)
