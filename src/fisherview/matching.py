"""The Fisher utility of the observations feature matching can use (``fisher-matched``).

The paper's information map adds every view's bearing information to every cell it sees.
Photogrammetry uses an observation only once the feature is *matched* to another view,
and feature matching fails across large changes of viewing direction or of scale: SIFT's
repeatability falls steeply beyond 30-50° of viewpoint change and across more than a few
octaves of scale (Mikolajczyk et al., "A comparison of affine region detectors", IJCV
2005; Morel and Yu, "ASIFT", SIAM J. Imaging Sci. 2009). So a pair of views 90° apart,
the pair the E-criterion likes best, is worth little: it is rarely matched.

Model (planner side; its constants are set a priori from that literature, not fitted to
a judge). Two observations e, m of a cell match with probability

    p(e, m) = max(0, 1 - (Δθ / θ_max)²) · max(0, 1 - (ln r / ln r_max)²)

with Δθ the angle between their cell→camera directions and r = max(d_e, d_m) / min(d_e,
d_m) their distance ratio (the scale change for one camera); θ_max = 45°, r_max = 4. An
observation is used when it matches at least one other, with probability
p_e = 1 - Π_m (1 - p(e, m)) over the cell's other observations, and a cell's information
is the expected information of its used observations, F = F_prior + Σ_e p_e F_e (F_e the
paper's eq. 2 with the incidence weight). Bounds, clamp and gains are the paper's
(eq. 13-15, 19) on this F. Each cell remembers up to :data:`SLOTS` observations
(direction, distance, p_e, F_e); further ones still add their information but are not
remembered for later matches.

Oracle: :func:`matched_information_reference` (per cell, from all observations at once);
``tests/test_matching.py`` checks the incremental kernels against it.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import prange

from . import kernels as K
from .errors import InputError
from .information import InformationMap, Observations

__all__ = ["MatchedFisherUtility", "match_probability", "matched_information_reference", "SLOTS",
           "MAX_VIEW_ANGLE_DEG", "MAX_SCALE_RATIO"]

#: observations remembered per cell
SLOTS = 24
#: viewing-direction change at which matching fails, degrees (a priori, see module docstring)
MAX_VIEW_ANGLE_DEG = 45.0
#: distance (scale) ratio at which matching fails
MAX_SCALE_RATIO = 4.0

_JIT = dict(cache=True, nogil=True, error_model="numpy")


@nb.njit(inline="always", **_JIT)
def _p_match(ax, ay, az, da, bx, by, bz, db, cos_max, th_max, ln_rmax):
    c = ax * bx + ay * by + az * bz
    if c <= cos_max:
        return 0.0
    th = math.acos(min(1.0, c))
    lr = abs(math.log(da / db))
    if lr >= ln_rmax:
        return 0.0
    u = th / th_max
    v = lr / ln_rmax
    return (1.0 - u * u) * (1.0 - v * v)


def match_probability(dir_a, dist_a, dir_b, dist_b, max_view_angle_deg=MAX_VIEW_ANGLE_DEG,
                      max_scale_ratio=MAX_SCALE_RATIO) -> float:
    """p(e, m) of the module docstring for unit directions and distances (m)."""
    th = math.degrees(math.acos(min(1.0, max(-1.0, float(np.dot(dir_a, dir_b))))))
    lr = abs(math.log(dist_a / dist_b))
    return max(0.0, 1 - (th / max_view_angle_deg) ** 2) * max(0.0, 1 - (lr / math.log(max_scale_ratio)) ** 2)


@nb.njit(inline="always", **_JIT)
def _slot_terms(e, c, dirs, dists, mem, nmem, Sx, dp, pmo, cos_max, th_max, ln_rmax):
    """Observation e against cell c's remembered slots: ``Sx`` = Σ_m dp[m] F_m with
    ``dp[m]`` = (1 - p_m) p(e, m), the rise of slot m's use probability p_m, and
    ``pmo[m]`` = p(e, m); returns Π_m (1 - p(e, m)) (e's own use probability is 1 minus it)."""
    for r in range(6):
        Sx[r] = 0.0
    q = 1.0
    for m in range(nmem[c]):
        pm = _p_match(dirs[e, 0], dirs[e, 1], dirs[e, 2], dists[e], mem[c, m, 0], mem[c, m, 1], mem[c, m, 2],
                      mem[c, m, 3], cos_max, th_max, ln_rmax)
        pmo[m] = pm
        dp[m] = 0.0
        if pm > 0.0:
            q *= 1.0 - pm
            d = (1.0 - mem[c, m, 4]) * pm
            dp[m] = d
            for r in range(6):
                Sx[r] += d * mem[c, m, 5 + r]
    return q


@nb.njit(inline="always", **_JIT)
def _cell_update(e, c, dirs, dists, info6, F, mem, nmem, Fn, Sx, dp, pmo, cos_max, th_max, ln_rmax):
    """Fn = the cell's information with observation e added (``Sx``, ``dp``, ``pmo`` as
    :func:`_slot_terms` leaves them); returns e's own use probability."""
    pe = 1.0 - _slot_terms(e, c, dirs, dists, mem, nmem, Sx, dp, pmo, cos_max, th_max, ln_rmax)
    for r in range(6):
        Fn[r] = F[c, r] + Sx[r] + pe * info6[e, r]
    return pe


@nb.njit(inline="always", **_JIT)
def _cell_commit(e, c, dirs, dists, info6, F, b, mem, nmem, Fn, Sx, dp, pmo, crit, smax, cos_max, th_max, ln_rmax):
    """Commit observation e to cell c: its information, bound, the slots' use
    probabilities, and e remembered in a free slot (``Fn``, ``Sx``, ``dp``, ``pmo``: scratch)."""
    pe = _cell_update(e, c, dirs, dists, info6, F, mem, nmem, Fn, Sx, dp, pmo, cos_max, th_max, ln_rmax)
    for m in range(nmem[c]):
        mem[c, m, 4] += dp[m]
    for r in range(6):
        F[c, r] = Fn[r]
    b[c] = K.bound_from_info(Fn[0], Fn[1], Fn[2], Fn[3], Fn[4], Fn[5], crit, smax)
    if nmem[c] < mem.shape[1]:
        m = nmem[c]
        mem[c, m, 0] = dirs[e, 0]
        mem[c, m, 1] = dirs[e, 1]
        mem[c, m, 2] = dirs[e, 2]
        mem[c, m, 3] = dists[e]
        mem[c, m, 4] = pe
        for r in range(6):
            mem[c, m, 5 + r] = info6[e, r]
        nmem[c] += 1


@nb.njit(parallel=True, **_JIT)
def _matched_gains(offsets, cells, dirs, dists, info6, F, b, area, total, mem, nmem, dec, S1, q1, poff, pmc, crit,
                   smax, cos_max, th_max, ln_rmax):
    """Single-view gains. Per observation e it keeps what a pair needs again
    (:func:`_matched_pair_gains`): ``dec[e]``, its area-weighted decrease; ``S1[e]`` and
    ``q1[e]``, :func:`_slot_terms`' sum and product; ``pmc[poff[e]:poff[e] + nmem[c]]``,
    its match probabilities with the cell's slots."""
    n = offsets.shape[0] - 1
    out = np.zeros(n)
    for k in prange(n):
        Fn = np.empty(6)
        dp = np.empty(mem.shape[1])
        g = 0.0
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            q = _slot_terms(e, c, dirs, dists, mem, nmem, S1[e], dp, pmc[poff[e]:poff[e] + nmem[c]], cos_max, th_max,
                            ln_rmax)
            q1[e] = q
            pe = 1.0 - q
            for r in range(6):
                Fn[r] = F[c, r] + S1[e, r] + pe * info6[e, r]
            bn = K.bound_from_info(Fn[0], Fn[1], Fn[2], Fn[3], Fn[4], Fn[5], crit, smax)
            dec[e] = (b[c] - bn) * area[c] if bn < b[c] else 0.0
            g += dec[e]
        out[k] = g / total
    return out


@nb.njit(**_JIT)
def _matched_commit(offsets, cells, dirs, dists, info6, F, b, mem, nmem, counts, sel, crit, smax, cos_max, th_max,
                    ln_rmax):
    Fn = np.empty(6)
    Sx = np.empty(6)
    dp = np.empty(mem.shape[1])
    pmo = np.empty(mem.shape[1])
    for q in range(sel.shape[0]):
        k = sel[q]
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            _cell_commit(e, c, dirs, dists, info6, F, b, mem, nmem, Fn, Sx, dp, pmo, crit, smax, cos_max, th_max,
                         ln_rmax)
            counts[c] += 1


@nb.njit(parallel=True, **_JIT)
def _matched_pair_gains(offsets, cells, dirs, dists, info6, F, b, area, total, mem, nmem, firsts, dec, S1, q1, poff,
                        pmc, wnx, crit, smax, cos_max, th_max, ln_rmax):
    """out[q, k]: gain of the pair {firsts[q], k} (column firsts[q]: its single gain),
    from what :func:`_matched_gains` kept per observation: only the cells both views see
    are scored again, the second view e after the first ea. Against the slots as ea left
    them, e's slot sum is ``S1[e]`` less the rise ea gave each slot times p(e, m), and
    its product ``q1[e]`` times (1 - p(e, ea)) when ea is remembered; so no match
    probability but p(e, ea) is computed again."""
    n = offsets.shape[0] - 1
    S = mem.shape[1]
    ncell = F.shape[0]
    box = K.view_boxes(offsets, cells, wnx)
    gsum = np.zeros(n)
    for k in range(n):
        for e in range(offsets[k], offsets[k + 1]):
            gsum[k] += dec[e]
    out = np.zeros((firsts.shape[0], n))
    mark = np.full(ncell, -1, dtype=np.int64)
    Fa = np.zeros((ncell, 6))          # the cell's information with the first view applied
    dpa = np.zeros((ncell, S))         # rise of each slot's use probability by the first view
    pea = np.zeros(ncell)              # the first view's own use probability
    Fn = np.empty(6)
    for q in range(firsts.shape[0]):
        a = firsts[q]
        for e in range(offsets[a], offsets[a + 1]):
            c = cells[e]
            pe = 1.0 - q1[e]
            pea[c] = pe
            for r in range(6):
                Fa[c, r] = F[c, r] + S1[e, r] + pe * info6[e, r]
            o = poff[e]
            for m in range(nmem[c]):
                dpa[c, m] = (1.0 - mem[c, m, 4]) * pmc[o + m]
            mark[c] = e
        out[q, a] = gsum[a] / total
        for k in prange(n):
            if k == a:
                continue
            g = gsum[a] + gsum[k]
            if K.boxes_disjoint(box, a, k):
                out[q, k] = g / total
                continue
            Fk = np.empty(6)
            for e in range(offsets[k], offsets[k + 1]):
                c = cells[e]
                ea = mark[c]
                if ea < 0:
                    continue
                for r in range(6):
                    Fk[r] = Fa[c, r] + S1[e, r]
                o = poff[e]
                for m in range(nmem[c]):
                    d = dpa[c, m] * pmc[o + m]
                    if d > 0.0:
                        for r in range(6):
                            Fk[r] -= d * mem[c, m, 5 + r]
                qk = q1[e]
                if nmem[c] < S:           # the first view is remembered: a partner too
                    pm = _p_match(dirs[e, 0], dirs[e, 1], dirs[e, 2], dists[e], dirs[ea, 0], dirs[ea, 1],
                                  dirs[ea, 2], dists[ea], cos_max, th_max, ln_rmax)
                    if pm > 0.0:
                        qk *= 1.0 - pm
                        d = (1.0 - pea[c]) * pm
                        for r in range(6):
                            Fk[r] += d * info6[ea, r]
                pe = 1.0 - qk
                for r in range(6):
                    Fk[r] += pe * info6[e, r]
                bn = K.bound_from_info(Fk[0], Fk[1], Fk[2], Fk[3], Fk[4], Fk[5], crit, smax)
                g += ((b[c] - bn) * area[c] if bn < b[c] else 0.0) - dec[ea] - dec[e]
            out[q, k] = g / total
        for e in range(offsets[a], offsets[a + 1]):
            mark[cells[e]] = -1
    return out


@nb.njit(**_JIT)
def _matched_set_gains(offsets, cells, dirs, dists, info6, F, b, area, total, mem, nmem, set_offsets, crit, smax,
                       cos_max, th_max, ln_rmax):
    """Gains of view sets (views ``set_offsets[s]:set_offsets[s+1]`` of the observation
    lists, applied in order): each set is committed in place with an undo log of the
    cells it touches, measured, and undone, so the state is unchanged afterwards."""
    n_sets = set_offsets.shape[0] - 1
    S = mem.shape[1]
    ncell = F.shape[0]
    out = np.zeros(n_sets)
    stamp = np.full(ncell, -1, dtype=np.int64)
    logc = np.empty(ncell, dtype=np.int64)
    logF = np.empty((ncell, 6))
    logb = np.empty(ncell)
    logn = np.empty(ncell, dtype=np.int64)
    logp = np.empty((ncell, S))
    Fn = np.empty(6)
    Sx = np.empty(6)
    dp = np.empty(S)
    pmo = np.empty(S)
    for s in range(n_sets):
        nlog = 0
        for k in range(set_offsets[s], set_offsets[s + 1]):
            for e in range(offsets[k], offsets[k + 1]):
                c = cells[e]
                if stamp[c] != s:
                    stamp[c] = s
                    logc[nlog] = c
                    for r in range(6):
                        logF[nlog, r] = F[c, r]
                    logb[nlog] = b[c]
                    logn[nlog] = nmem[c]
                    for m in range(nmem[c]):
                        logp[nlog, m] = mem[c, m, 4]
                    nlog += 1
                _cell_commit(e, c, dirs, dists, info6, F, b, mem, nmem, Fn, Sx, dp, pmo, crit, smax, cos_max, th_max,
                             ln_rmax)
        g = 0.0
        for q in range(nlog):
            c = logc[q]
            if b[c] < logb[q]:
                g += (logb[q] - b[c]) * area[c]
            for r in range(6):
                F[c, r] = logF[q, r]
            b[c] = logb[q]
            for m in range(logn[q], nmem[c]):     # slots this set filled: empty again
                for r in range(11):
                    mem[c, m, r] = 0.0
            nmem[c] = logn[q]
            for m in range(logn[q]):
                mem[c, m, 4] = logp[q, m]
        out[s] = g / total
    return out


class MatchedFisherUtility:
    """Fisher utility (eq. 15) of the expected information of matched observations
    (module docstring). Same protocol as :class:`fisherview.utilities.FisherUtility`
    for next-best-view selection; the paper's ``imap`` provides visibility, prior,
    criterion and clamp and is also committed to (its bounds are the paper's)."""

    name = "fisher-matched"
    commits_to_map = False
    local_gains = True      # as the paper's utility's

    def __init__(self, imap: InformationMap, max_view_angle_deg: float = MAX_VIEW_ANGLE_DEG,
                 max_scale_ratio: float = MAX_SCALE_RATIO):
        if not (0 < max_view_angle_deg <= 180):
            raise InputError(f"the matching limit must be between 0 and 180 degrees, got {max_view_angle_deg}")
        if not (max_scale_ratio > 1):
            raise InputError(f"the scale ratio limit must be above 1, got {max_scale_ratio}")
        self.imap = imap
        self.th_max = math.radians(max_view_angle_deg)
        self.cos_max = math.cos(self.th_max)
        self.ln_rmax = math.log(max_scale_ratio)
        wny, wnx = imap.window[2:]
        n = wny * wnx
        self.area = imap.area_w.ravel().copy()
        self.total = imap.total_area
        self.crit, self.smax = imap.params.crit, imap.params.smax
        self.F = imap.prior_information().reshape(n, 6).copy()
        self.b = np.where(imap.roi_w.ravel(), imap.sigma_max, np.nan)
        self.mem = np.zeros((n, SLOTS, 11))
        self.nmem = np.zeros(n, dtype=np.int64)
        self.counts = np.zeros(n, dtype=np.int64)
        self._version = 0
        self._kept = None

    def _lim(self):
        return self.crit, self.smax, self.cos_max, self.th_max, self.ln_rmax

    def observe(self, views) -> Observations:
        return self.imap.observations(views)

    def gains(self, obs: Observations) -> np.ndarray:
        return self._gains_and_decreases(obs)[0].copy()

    def _gains_and_decreases(self, obs):
        """(gains, what a pair needs again per observation); kept until the next commit,
        so :meth:`pair_gains` after :meth:`gains` on the same ``obs`` reuses it."""
        c = self._kept
        if c is not None and c[0] is obs and c[1] == self._version:
            return c[2], c[3]
        ne = len(obs.cells)
        dec, S1, q1 = np.zeros(ne), np.zeros((ne, 6)), np.ones(ne)
        poff = np.zeros(ne + 1, dtype=np.int64)
        np.cumsum(self.nmem[obs.cells], out=poff[1:])
        pmc = np.zeros(poff[-1])
        g = _matched_gains(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, self.F, self.b, self.area,
                           self.total, self.mem, self.nmem, dec, S1, q1, poff, pmc, *self._lim())
        self._kept = (obs, self._version, g, (dec, S1, q1, poff, pmc))
        return g, self._kept[3]

    def commit(self, obs: Observations, indices) -> None:
        sel = np.atleast_1d(np.asarray(indices, dtype=np.int64))
        self._version += 1
        _matched_commit(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, self.F, self.b, self.mem, self.nmem,
                        self.counts, sel, *self._lim())

    def uncertainty(self) -> float:
        """Eq. 19 on the matched information, metres."""
        return float(np.nansum(self.b * self.area) / self.total)

    def _set_gain(self, obs, idx):
        saved = (self.F.copy(), self.b.copy(), self.mem.copy(), self.nmem.copy(), self.counts.copy(), self._version)
        before = self.uncertainty()
        self.commit(obs, idx)
        g = before - self.uncertainty()
        self.F, self.b, self.mem, self.nmem, self.counts, self._version = saved
        return g

    def gains_sets(self, obs, offsets) -> np.ndarray:
        """Gains of view sets (views ``offsets[s]:offsets[s+1]`` of ``obs`` together),
        by an in-place commit with an undo log per set."""
        return _matched_set_gains(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, self.F, self.b, self.area,
                                  self.total, self.mem, self.nmem, np.ascontiguousarray(offsets, dtype=np.int64),
                                  *self._lim())

    # ------------------------------------------- what the active planner calls
    def commit_views(self, P, R) -> None:
        """Commit executed views (positions (n, 3), rotations (n, 3, 3)) to this
        utility and to the paper's ``imap``."""
        obs = self.observe((P, R))
        self.commit(obs, np.arange(len(P)))
        self.imap.add_observed(obs, np.arange(len(P)))

    def sequence_gains(self, P, R, offsets) -> np.ndarray:
        return self.gains_sets(self.observe((P, R)), offsets)

    def tree_gains(self, SP, SR, feasible, M, D) -> np.ndarray:
        """Leaf gains of a planning tree, each leaf's views as one set (no shared prefixes)."""
        return K.tree_gains_by_sequences(self, SP, SR, feasible, M, D)

    def pair_gains(self, obs, firsts) -> np.ndarray:
        """(len(firsts), len(obs)) gains of the pairs {firsts[q], k}, the second view
        matched against the cell's remembered views and the first."""
        firsts = np.ascontiguousarray(np.atleast_1d(firsts), dtype=np.int64)
        kept = self._gains_and_decreases(obs)[1]
        return _matched_pair_gains(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, self.F, self.b, self.area,
                                   self.total, self.mem, self.nmem, firsts, *kept, self.imap.window[3], *self._lim())

    def pair_gains_reference(self, obs, firsts) -> np.ndarray:
        """:meth:`pair_gains` by committing each pair on a copy (the slow reference)."""
        firsts = np.atleast_1d(np.asarray(firsts, dtype=np.int64))
        return np.array([[self._set_gain(obs, np.array([a] if k == a else [a, k])) for k in range(len(obs))]
                         for a in firsts])

    def cell_map(self) -> np.ndarray:
        wny, wnx = self.imap.window[2:]
        return self.imap.to_grid(self.b.reshape(wny, wnx))


def matched_information_reference(prior6, obs_list, max_view_angle_deg=MAX_VIEW_ANGLE_DEG,
                                  max_scale_ratio=MAX_SCALE_RATIO, slots=SLOTS):
    """The slow oracle of one cell: its information (6,) after the observations
    ``obs_list`` = [(direction (3,), distance, info6 (6,)), ...] in commit order, each
    matched against the (at most ``slots``) remembered earlier ones."""
    F = np.array(prior6, float)
    mem = []      # [direction, distance, p, info6]
    for d, dist, f in obs_list:
        ps = [match_probability(d, dist, m[0], m[1], max_view_angle_deg, max_scale_ratio) for m in mem]
        for m, p in zip(mem, ps):
            dpm = (1 - m[2]) * p
            F += dpm * np.asarray(m[3])
            m[2] += dpm
        pe = 1 - float(np.prod([1 - p for p in ps])) if ps else 0.0
        F += pe * np.asarray(f)
        if len(mem) < slots:
            mem.append([np.asarray(d), dist, pe, f])
    return F
