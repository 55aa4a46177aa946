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

import numba as nb
import numpy as np
from numba import prange

from .errors import InputError
from .information import InformationMap, Observations

__all__ = ["UTILITIES", "make_utility", "FisherUtility", "SphericalUtility", "ExplorationUtility",
           "GeometricUtility", "RandomUtility"]

_JIT = dict(cache=True, nogil=True, error_model="numpy")


class _Base:
    """Shared parts: an InformationMap for visibility (and, for fisher, for gains)."""

    name = "base"

    def __init__(self, imap: InformationMap):
        self.imap = imap
        self._wnx = int(imap._win[3])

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

    def _set_gain(self, obs, idx):  # generic: commit on a copy, measure
        raise NotImplementedError

    def cell_map(self) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def _full(self, w):
        return self.imap._full(w)


class FisherUtility(_Base):
    """The paper's Fisher-information utility (eq. 15), in metres of eq.-19 uncertainty."""

    name = "fisher"

    def gains(self, obs):
        return self.imap.gains_observed(obs)

    def gains_sets(self, obs, offsets):
        return self.imap.gains_arrays(obs.P, obs.R, offsets)

    def commit(self, obs, indices):
        self.imap.add_observed(obs, indices)

    def cell_map(self):
        return self.imap.bounds()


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
        wny, wnx = (int(v) for v in imap._win[2:])
        nrm = np.moveaxis(imap._normals[:, imap._win[0]:imap._win[0] + wny, imap._win[1]:imap._win[1] + wnx], 0, -1).reshape(-1, 3)
        self.weight = np.ascontiguousarray((2 * math.pi / n_dirs) * np.maximum(0.0, nrm @ self.S.T))
        self.weight[~imap._roi_w.ravel()] = 0.0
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
        wny, wnx = (int(v) for v in self.imap._win[2:])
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
        wny, wnx = (int(v) for v in imap._win[2:])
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
        wny, wnx = (int(v) for v in self.imap._win[2:])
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
        wny, wnx = (int(v) for v in imap._win[2:])
        n = wny * wnx
        self.area = imap._area_w.ravel().copy()
        self.mem = np.zeros((n, GEO_SLOTS, 5))
        self.nmem = np.zeros(n, dtype=np.int64)
        self.qsum = np.zeros(n)
        nrm = np.moveaxis(imap._normals[:, imap._win[0]:imap._win[0] + wny, imap._win[1]:imap._win[1] + wnx], 0, -1).reshape(-1, 3)
        self._nrm = np.ascontiguousarray(nrm)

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
        wny, wnx = (int(v) for v in self.imap._win[2:])
        return self._full((1.0 - np.exp(-self.qsum)).reshape(wny, wnx))


class RandomUtility(_Base):
    """Seeded uniform scores; commits change nothing but the information map."""

    name = "random"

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


UTILITIES = {"fisher": FisherUtility, "spherical": SphericalUtility, "exploration": ExplorationUtility,
             "geometric": GeometricUtility, "random": RandomUtility}


def make_utility(name: str, imap: InformationMap, seed: int = 0):
    """A utility by name over the visibility model of ``imap``."""
    if name not in UTILITIES:
        raise InputError(f"unknown metric {name!r}; choose from {', '.join(UTILITIES)}")
    if name == "random":
        return RandomUtility(imap, seed)
    return UTILITIES[name](imap)
