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
d_m) their distance ratio (the scale change for one camera); θ_max = 45°, r_max = 4. The
matches are independent draws, so an observation's number of matches (its degree) is a
sum of independent Bernoulli draws, and P(deg = 0) = Π_m (1 - p(e, m)) and P(deg = 1)
follow exactly, one match at a time. An observation is *used* when it belongs to a track
photogrammetry triangulates:

* ``min_track=3`` (the default): it matches at least two others, u_e = P(deg_e >= 2).
  COLMAP does not triangulate two-view tracks (``ignore_two_view_tracks``, its default;
  our COLMAP route keeps it), so a feature seen and matched in two images only makes no
  point. Its lower bound on the star tracks of the fast judge: the two ends of a chain
  a - b - c that do not match each other count only through b.
* ``min_track=2`` (``fisher-matched-pairs``, the model before session 18): it matches at
  least one other, u_e = P(deg_e >= 1).

A cell's information is the expected information of its used observations,
F = F_prior + Σ_e u_e F_e (F_e the paper's eq. 2 with the incidence weight). Bounds,
clamp and gains are the paper's (eq. 13-15, 19) on this F, except that with a *floor*
``floor_m`` > 0 a gain counts a cell's bound only down to the floor,
Σ_c a_c (max(σ_c, f) - max(σ_c', f)): a cell already as precise as the requirement asks
gains nothing more, so views go where the requirement is not met yet (the tours use the
completion bound; ``floor_m=0``, the default, is the paper's gain).

*Initial pair* (``initial_pair``, by default on with tracks of 3): COLMAP's mapper starts from one image
pair and triangulates its two-view matches, the only two-view tracks it keeps. The first
two views committed are taken as that pair: a match between them counts twice in both
ends' degrees, so each is used once they match (P0' = P0 (1 - p), P1' = P1 (1 - p); the
oracle takes a flag per observation). Each cell remembers up to
:data:`SLOTS` observations (direction, distance, P(deg >= 1), F_e, P(deg = 1)); further
ones still add their information but are not remembered for later matches.

Oracle: :func:`matched_information_reference` (per cell, from all observations at once);
``tests/test_matching.py`` checks the incremental kernels (:mod:`fisherview._matching_kernels`)
against it, and ``tests/test_matching.py`` the oracle against enumerating every draw of
the matches of a few observations.
"""

from __future__ import annotations

import copy
import math

import numba as nb
import numpy as np

from . import kernels as K
from ._matching_kernels import matched_commit, matched_gains, matched_pair_gains, matched_set_gains
from .errors import InputError
from .information import InformationMap, Observations

__all__ = ["MatchedFisherUtility", "match_probability", "matched_information_reference", "SLOTS",
           "MAX_VIEW_ANGLE_DEG", "MAX_SCALE_RATIO", "MIN_TRACK", "MatchedPairsFisherUtility"]

#: observations remembered per cell
SLOTS = 24
#: viewing-direction change at which matching fails, degrees (a priori, see module docstring)
MAX_VIEW_ANGLE_DEG = 45.0
#: distance (scale) ratio at which matching fails
MAX_SCALE_RATIO = 4.0
#: observations a track needs to be triangulated (COLMAP's default: no two-view tracks)
MIN_TRACK = 3
#: values remembered per observation: direction (3), distance, P(deg >= 1), F_e (6), P(deg = 1)
SLOT_VALUES = 12

def match_probability(dir_a, dist_a, dir_b, dist_b, max_view_angle_deg=MAX_VIEW_ANGLE_DEG,
                      max_scale_ratio=MAX_SCALE_RATIO) -> float:
    """p(e, m) of the module docstring for unit directions and distances (m)."""
    th = math.degrees(math.acos(min(1.0, max(-1.0, float(np.dot(dir_a, dir_b))))))
    lr = abs(math.log(dist_a / dist_b))
    return max(0.0, 1 - (th / max_view_angle_deg) ** 2) * max(0.0, 1 - (lr / math.log(max_scale_ratio)) ** 2)


class MatchedFisherUtility:
    """Fisher utility (eq. 15) of the expected information of matched observations
    (module docstring). Same protocol as :class:`fisherview.utilities.FisherUtility`
    for next-best-view selection; the paper's ``imap`` provides visibility, prior,
    criterion and clamp and is also committed to (its bounds are the paper's)."""

    name = "fisher-matched"
    commits_to_map = False
    local_gains = True      # as the paper's utility's

    def __init__(self, imap: InformationMap, max_view_angle_deg: float = MAX_VIEW_ANGLE_DEG,
                 max_scale_ratio: float = MAX_SCALE_RATIO, min_track: int = MIN_TRACK, floor_m: float = 0.0,
                 initial_pair: bool | None = None):
        if not (0 < max_view_angle_deg <= 180):
            raise InputError(f"the matching limit must be between 0 and 180 degrees, got {max_view_angle_deg}")
        if not (max_scale_ratio > 1):
            raise InputError(f"the scale ratio limit must be above 1, got {max_scale_ratio}")
        if min_track not in (2, 3):
            raise InputError(f"a track needs 2 or 3 observations (min_track), got {min_track!r}")
        if not (0 <= floor_m < imap.sigma_max):
            raise InputError(f"the bound floor must be at least 0 and below the clamp ({imap.sigma_max:g} m), "
                             f"got {floor_m}")
        initial_pair = min_track == 3 if initial_pair is None else initial_pair
        if initial_pair and min_track != 3:
            raise InputError("the initial pair counts two-view tracks: it needs tracks of three (min_track=3)")
        self.min_track = int(min_track)
        self.floor_m = float(floor_m)
        self.initial_pair = bool(initial_pair)
        self.n_views = 0        # views committed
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
        self.slots = np.zeros((SLOTS, n, SLOT_VALUES))
        self.nmem = np.zeros(n, dtype=np.int64)
        self.counts = np.zeros(n, dtype=np.int64)
        self._version = 0
        self._kept = None
        self._scratch = {}

    @property
    def mem(self) -> np.ndarray:
        """The remembered observations per cell, (n cells, slots, 12): direction (3),
        distance, P(deg >= 1), F_e (6), P(deg = 1); a view of :attr:`slots`, which is
        stored slot by slot, (slots, n cells, 12), so neighbouring cells' slots are neighbours in
        memory (the kernels walk a view's cells row by row)."""
        return self.slots.swapaxes(0, 1)

    @mem.setter
    def mem(self, value) -> None:
        self.slots = np.ascontiguousarray(np.swapaxes(np.asarray(value, dtype=np.float64), 0, 1))

    def _buffer(self, name, shape, dtype=np.float64):
        """A scratch array of ``shape`` (uninitialised), reusing the last one of that name
        when it is large enough (fresh pages cost more than the kernel filling them)."""
        a = self._scratch.get(name)
        if a is None or a.shape[0] < shape[0] or a.shape[1:] != tuple(shape[1:]):
            a = self._scratch[name] = np.empty((max(shape[0], 1),) + tuple(shape[1:]), dtype=dtype)
        return a[:shape[0]]

    def _lim(self):
        return self.crit, self.smax, self.cos_max, self.th_max, self.ln_rmax, self.min_track == 3, self.floor_m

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
        ne, n = len(obs.cells), len(obs.offsets) - 1
        # every entry is written by the kernel; the buffers are reused until a commit or
        # another obs needs them (the terms are kept only for the last call)
        dec, S1, q1 = self._buffer("dec", (ne,)), self._buffer("S1", (ne, 6)), self._buffer("q1", (ne,))
        w1 = self._buffer("w1", (ne,))
        poff = self._buffer("poff", (ne + 1,), np.int64)
        poff[0] = 0
        np.cumsum(self.nmem[obs.cells], out=poff[1:])
        pmc = self._buffer("pmc", (int(poff[-1]),))
        gsum, box = self._buffer("gsum", (n,)), self._buffer("box", (n, 4), np.int64)
        g = matched_gains(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, self.F, self.b, self.area,
                          self.total, self.slots, self.nmem, dec, S1, q1, w1, poff, pmc, gsum, box, self.imap.window[3],
                          nb.get_num_threads(), *self._lim(), self.initial_pair and self.n_views == 1)
        self._kept = (obs, self._version, g, (dec, S1, q1, w1, poff, pmc, gsum, box))
        return g, self._kept[3]

    def commit(self, obs: Observations, indices) -> None:
        sel = np.atleast_1d(np.asarray(indices, dtype=np.int64))
        self._version += 1
        matched_commit(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, self.F, self.b, self.slots, self.nmem,
                       self.counts, sel, *self._lim(), self.n_views, self.initial_pair)
        self.n_views += len(sel)

    def copy(self, imap: InformationMap | None = None) -> "MatchedFisherUtility":
        """An independent copy of the matched state (commits to it leave this one as it
        is), over ``imap`` (default this one's paper map, shared)."""
        c = copy.copy(self)
        c.imap = self.imap if imap is None else imap
        c.F, c.b, c.slots, c.nmem, c.counts = (a.copy() for a in (self.F, self.b, self.slots, self.nmem, self.counts))
        c._kept, c._scratch = None, {}
        return c

    def uncertainty(self) -> float:
        """Eq. 19 on the matched information, metres."""
        return float(np.nansum(self.b * self.area) / self.total)

    def _floored_total(self) -> float:
        """Eq. 19 with every bound raised to the floor (what the gains measure)."""
        return float(np.nansum(np.maximum(self.b, self.floor_m) * self.area) / self.total)

    def fraction_below(self, threshold: float) -> float:
        """Area fraction of the ROI whose matched bound is below ``threshold`` metres."""
        with np.errstate(invalid="ignore"):
            good = self.b < threshold        # NaN (outside the ROI) compares False
        return float((self.area * good).sum() / self.total)

    def _set_gain(self, obs, idx):
        saved = (self.F.copy(), self.b.copy(), self.slots.copy(), self.nmem.copy(), self.counts.copy(), self._version,
                 self.n_views)
        before = self._floored_total()
        self.commit(obs, idx)
        g = before - self._floored_total()
        self.F, self.b, self.slots, self.nmem, self.counts, self._version, self.n_views = saved
        return g

    def gains_sets(self, obs, offsets) -> np.ndarray:
        """Gains of view sets (views ``offsets[s]:offsets[s+1]`` of ``obs`` together),
        by an in-place commit with an undo log per set."""
        return matched_set_gains(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, self.F, self.b, self.area,
                                 self.total, self.slots, self.nmem, np.ascontiguousarray(offsets, dtype=np.int64),
                                 *self._lim(), self.n_views, self.initial_pair)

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
        if self.initial_pair and self.n_views == 1:     # the first view of a pair is the initial pair's second
            return self._pair_gains_by_sets(obs, firsts)
        kept = self._gains_and_decreases(obs)[1]
        return matched_pair_gains(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, self.F, self.b, self.area,
                                  self.total, self.slots, self.nmem, firsts, *kept, nb.get_num_threads(),
                                  *self._lim(), self.initial_pair and self.n_views == 0)

    def _pair_gains_by_sets(self, obs, firsts) -> np.ndarray:
        """:meth:`pair_gains` as set gains of the pairs in order (exact for any state)."""
        n = len(obs)
        single = self.gains(obs)
        out = np.empty((len(firsts), n))
        offsets = np.arange(0, 2 * n + 1, 2, dtype=np.int64)
        for q, a in enumerate(firsts):
            idx = np.column_stack([np.full(n, a), np.arange(n)]).ravel()
            out[q] = self.gains_sets(obs.subset(idx), offsets)
            out[q, a] = single[a]
        return out

    def pair_gains_reference(self, obs, firsts) -> np.ndarray:
        """:meth:`pair_gains` by committing each pair on a copy (the slow reference)."""
        firsts = np.atleast_1d(np.asarray(firsts, dtype=np.int64))
        return np.array([[self._set_gain(obs, np.array([a] if k == a else [a, k])) for k in range(len(obs))]
                         for a in firsts])

    def cell_map(self) -> np.ndarray:
        wny, wnx = self.imap.window[2:]
        return self.imap.to_grid(self.b.reshape(wny, wnx))


class MatchedPairsFisherUtility(MatchedFisherUtility):
    """``fisher-matched-pairs``: the matched utility with tracks of two counted
    (``min_track=2``, the model before session 18)."""

    name = "fisher-matched-pairs"

    def __init__(self, imap: InformationMap, max_view_angle_deg: float = MAX_VIEW_ANGLE_DEG,
                 max_scale_ratio: float = MAX_SCALE_RATIO, floor_m: float = 0.0):
        super().__init__(imap, max_view_angle_deg, max_scale_ratio, min_track=2, floor_m=floor_m)


def matched_information_reference(prior6, obs_list, max_view_angle_deg=MAX_VIEW_ANGLE_DEG,
                                  max_scale_ratio=MAX_SCALE_RATIO, slots=SLOTS, min_track=MIN_TRACK):
    """The slow oracle of one cell: its information (6,) after the observations
    ``obs_list`` = [(direction (3,), distance, info6 (6,)[, double]), ...] in commit order,
    each matched against the (at most ``slots``) remembered earlier ones. Each remembered
    observation keeps its degree distribution P(deg = 0), P(deg = 1); a new match of
    probability p moves it: P0' = P0 (1 - p), P1' = P1 (1 - p) + P0 p. An observation
    flagged ``double`` (the initial pair's second view) has its matches count twice:
    P0' = P0 (1 - p), P1' = P1 (1 - p), on both ends."""
    F = np.array(prior6, float)
    mem = []      # [direction, distance, P(deg = 0), P(deg = 1), info6]

    def used(p0, p1):
        return 1 - p0 - p1 if min_track == 3 else 1 - p0
    for ob in obs_list:
        d, dist, f = ob[:3]
        dbl = len(ob) > 3 and bool(ob[3])
        ps = [match_probability(d, dist, m[0], m[1], max_view_angle_deg, max_scale_ratio) for m in mem]
        p0, p1 = 1.0, 0.0
        for m, p in zip(mem, ps):
            before = used(m[2], m[3])
            m[2], m[3] = m[2] * (1 - p), m[3] * (1 - p) + (0.0 if dbl else m[2] * p)
            F += (used(m[2], m[3]) - before) * np.asarray(m[4])
            p0, p1 = p0 * (1 - p), p1 * (1 - p) + (0.0 if dbl else p0 * p)
        F += used(p0, p1) * np.asarray(f)
        if len(mem) < slots:
            mem.append([np.asarray(d), dist, p0, p1, f])
    return F
