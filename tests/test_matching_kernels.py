"""The fisher-matched gain kernels against their straightforward versions, bit for bit.

``_gains_loop`` and ``_pair_gains_loop`` are the single-loop kernels the pass-structured
ones in ``fisherview._matching_kernels`` replaced (issue 15): one cell at a time, the
scalar bound, the cell-major slot memory ``u.mem`` (n, SLOTS, 12). The fast kernels must give the same bits, whatever the number of
threads, on states that exercise every shortcut (slots the first view did not raise,
cosines below the limit, full slots, other criteria)."""

import math

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fisherview as fv
from conftest import hills_terrain, random_views
from fisherview import _matching_kernels as MK
from fisherview import kernels as K
from fisherview.matching import MatchedFisherUtility
from fisherview.nbv import nbv_candidates

_J = dict(cache=False, nogil=True, error_model="numpy")


@nb.njit(inline="always", **_J)
def _slot_terms_loop(e, c, dirs, dists, mem, nmem, Sx, dp, pmo, cos_max, th_max, ln_rmax, t3, dbl):
    for r in range(6):
        Sx[r] = 0.0
    q = 1.0
    w = 0.0
    for m in range(nmem[c]):
        pm = MK._p_match(dirs[e, 0], dirs[e, 1], dirs[e, 2], dists[e], mem[c, m, 0], mem[c, m, 1], mem[c, m, 2],
                         mem[c, m, 3], cos_max, th_max, ln_rmax)
        pmo[m] = pm
        dp[m] = 0.0
        if pm > 0.0:       # dbl: the initial pair, a match moves both ends to used
            w = w * (1.0 - pm) + (0.0 if dbl else q * pm)
            q *= 1.0 - pm
            rise = 1.0 - mem[c, m, 4] + mem[c, m, 11] if dbl else (mem[c, m, 11] if t3 else 1.0 - mem[c, m, 4])
            d = rise * pm
            dp[m] = d
            for r in range(6):
                Sx[r] += d * mem[c, m, 5 + r]
    return q, w


@nb.njit(**_J)
def _gains_loop(offsets, cells, dirs, dists, info6, F, b, area, total, mem, nmem, dec, S1, q1, w1, poff, pmc, crit,
                smax, cos_max, th_max, ln_rmax, t3, fl, dbl):
    n = offsets.shape[0] - 1
    out = np.zeros(n)
    Fn = np.empty(6)
    dp = np.empty(mem.shape[1])
    for k in range(n):
        g = 0.0
        for e in range(offsets[k], offsets[k + 1]):
            c = cells[e]
            q, w = _slot_terms_loop(e, c, dirs, dists, mem, nmem, S1[e], dp, pmc[poff[e]:poff[e] + nmem[c]], cos_max,
                                    th_max, ln_rmax, t3, dbl)
            q1[e] = q
            w1[e] = w
            pe = 1.0 - q - w if t3 else 1.0 - q
            for r in range(6):
                Fn[r] = F[c, r] + S1[e, r] + pe * info6[e, r]
            bn = max(K.bound_from_info(Fn[0], Fn[1], Fn[2], Fn[3], Fn[4], Fn[5], crit, smax), fl)
            bo = max(b[c], fl)
            dec[e] = (bo - bn) * area[c] if bn < bo else 0.0
            g += dec[e]
        out[k] = g / total
    return out


@nb.njit(**_J)
def _pair_gains_loop(offsets, cells, dirs, dists, info6, F, b, area, total, mem, nmem, firsts, dec, S1, q1, w1, poff,
                     pmc, wnx, crit, smax, cos_max, th_max, ln_rmax, t3, fl, dbl):
    """Per shared cell: the slots' rises for the second view as the first left them (a
    slot's rise is P(no match) for tracks of 2, P(one match) for tracks of 3), the first
    view as a slot with its own rise, the second view's degree distribution."""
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
    Fa = np.zeros((ncell, 6))
    dpa = np.zeros((ncell, S))
    risea = np.zeros(ncell)
    Fk = np.empty(6)
    for q in range(firsts.shape[0]):
        a = firsts[q]
        for e in range(offsets[a], offsets[a + 1]):
            c = cells[e]
            pe = 1.0 - q1[e] - w1[e] if t3 else 1.0 - q1[e]
            risea[c] = w1[e] if t3 else q1[e]
            for r in range(6):
                Fa[c, r] = F[c, r] + S1[e, r] + pe * info6[e, r]
            o = poff[e]
            for m in range(nmem[c]):     # how much the first view lowered each slot's rise
                pa = pmc[o + m]
                q0m = 1.0 - mem[c, m, 4]
                dpa[c, m] = pa * (mem[c, m, 11] - q0m) if t3 else q0m * pa
            mark[c] = e
        out[q, a] = gsum[a] / total
        for k in range(n):
            if k == a:
                continue
            g = gsum[a] + gsum[k]
            if K.boxes_disjoint(box, a, k):
                out[q, k] = g / total
                continue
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
                    if d != 0.0:
                        for r in range(6):
                            Fk[r] -= d * mem[c, m, 5 + r]
                qk = q1[e]
                wk = w1[e]
                if nmem[c] < S:
                    pm = MK._p_match(dirs[e, 0], dirs[e, 1], dirs[e, 2], dists[e], dirs[ea, 0], dirs[ea, 1],
                                     dirs[ea, 2], dists[ea], cos_max, th_max, ln_rmax)
                    if pm > 0.0:      # dbl (nothing committed): the initial pair
                        wk = wk * (1.0 - pm) + (0.0 if dbl else qk * pm)
                        qk *= 1.0 - pm
                        d = (1.0 if dbl else risea[c]) * pm
                        for r in range(6):
                            Fk[r] += d * info6[ea, r]
                pe = 1.0 - qk - wk if t3 else 1.0 - qk
                for r in range(6):
                    Fk[r] += pe * info6[e, r]
                bn = max(K.bound_from_info(Fk[0], Fk[1], Fk[2], Fk[3], Fk[4], Fk[5], crit, smax), fl)
                bo = max(b[c], fl)
                g += ((bo - bn) * area[c] if bn < bo else 0.0) - dec[ea] - dec[e]
            out[q, k] = g / total
        for e in range(offsets[a], offsets[a + 1]):
            mark[cells[e]] = -1
    return out


def _loop_terms(u, obs):
    ne = len(obs.cells)
    dec, S1, q1, w1 = np.zeros(ne), np.zeros((ne, 6)), np.ones(ne), np.zeros(ne)
    poff = np.zeros(ne + 1, dtype=np.int64)
    np.cumsum(u.nmem[obs.cells], out=poff[1:])
    pmc = np.zeros(poff[-1])
    g = _gains_loop(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, u.F, u.b, u.area, u.total, u.mem, u.nmem,
                    dec, S1, q1, w1, poff, pmc, *u._lim(), u.initial_pair and u.n_views == 1)
    return g, (dec, S1, q1, w1, poff, pmc)


def _assert_kernels_equal_the_loops(u, obs, firsts):
    g_loop, kept_loop = _loop_terms(u, obs)
    pg_loop = _pair_gains_loop(obs.offsets, obs.cells, obs.dirs, obs.dists, obs.info6, u.F, u.b, u.area, u.total,
                               u.mem, u.nmem, np.asarray(firsts, dtype=np.int64), *kept_loop, u.imap.window[3],
                               *u._lim(), u.initial_pair and u.n_views == 0)
    u._kept = None
    g, kept = u._gains_and_decreases(obs)
    np.testing.assert_array_equal(g, g_loop)
    for a, b in zip(kept[:6], kept_loop):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(kept[7], K.view_boxes(obs.offsets, obs.cells, u.imap.window[3]))
    for T in (1, nb.get_num_threads()):      # the split over threads changes nothing
        old = nb.get_num_threads()
        nb.set_num_threads(T)
        try:
            np.testing.assert_array_equal(u.pair_gains(obs, firsts), pg_loop)
        finally:
            nb.set_num_threads(old)
    return kept, pg_loop


def _shortcut_counts(u, obs, firsts, kept):
    """How often the pair kernel's shortcuts fire: (slots of a first view's cells it did
    not raise, shared cells whose cosine fails, shared cells with full slots, shared
    cells without slots whose cosine fails: the dropped ones)."""
    dec, S1, q1, w1, poff, pmc = kept[:6]
    cos_max, S = u.cos_max, u.mem.shape[1]
    t3 = u.min_track == 3
    unraised = cos_fail = full = dropped = 0
    for a in firsts:
        seen = {}
        for e in range(obs.offsets[a], obs.offsets[a + 1]):
            c = obs.cells[e]
            seen[c] = e
            unraised += sum(pmc[poff[e] + m] * ((u.mem[c, m, 11] if t3 else 0.0) - (1.0 - u.mem[c, m, 4])) == 0.0
                            for m in range(u.nmem[c]))
        for e in range(len(obs.cells)):
            ea = seen.get(obs.cells[e])
            if ea is None or ea == e:
                continue
            full += u.nmem[obs.cells[e]] >= S
            fails = float(obs.dirs[e] @ obs.dirs[ea]) <= cos_max
            cos_fail += fails
            dropped += fails and u.nmem[obs.cells[e]] == 0 and dec[e] == 0.0
    return unraised, cos_fail, full, dropped


@pytest.mark.parametrize("min_track", [2, 3])
@pytest.mark.parametrize("case", ["hills", "prior", "three-slots", "criterion-A", "valley", "floor", "initial-pair"])
def test_pass_kernels_equal_the_straightforward_loops_bit_for_bit(small_camera, case, min_track):
    if case == "valley":
        t = fv.Terrain.synthetic("valley", resolution=10.0)
        P, R, _ = nbv_candidates(t, 40, seed=2)
        imap = fv.InformationMap(t, fv.Camera(320, 240, 60.0))
        views, commits = (P, R), [[0, 1, 2, 3, 4], [7, 9], list(range(10, 25))]
    else:
        t = hills_terrain(21)
        imap = fv.InformationMap(t, small_camera, sigma_max=10.0, prior_sigma_m=2.0 if case == "prior" else None,
                                 criterion="A" if case == "criterion-A" else "E")
        views, commits = random_views(t, 14, seed=210, tilt_deg=35), [[0, 1], [2, 5, 6], [3]]
    u = MatchedFisherUtility(imap, min_track=min_track, floor_m=2.0 if case == "floor" else 0.0,
                             initial_pair=case == "initial-pair" and min_track == 3)
    if case == "three-slots":
        u.mem = u.mem[:, :3].copy()
    obs = u.observe(views)
    firsts = [8, 10, 4, 11] if case != "valley" else [5, 6, 30, 33]
    counts = np.zeros(4)
    best = []
    for sel in commits:
        u.commit(obs, sel)
        kept, pg = _assert_kernels_equal_the_loops(u, obs, firsts)
        counts += _shortcut_counts(u, obs, firsts, kept)
        best.append(pg.max())
    # tracks of 3: the valley's spread candidates give a pair no gain until cells hold views
    assert best[-1] > 0 and (min_track == 3 or min(best) > 0)
    assert counts[0] > 0 and counts[1] > 0 and counts[3] > 0       # the shortcuts were taken
    if case == "three-slots":
        assert counts[2] > 0


def _E(F6, smax):
    return K.bound_from_info(*F6, 0, smax)


@nb.njit(**_J)
def _select_many(X, smax):
    out = np.empty(X.shape[1])
    MK.bounds_of_columns(X, X.shape[1], 0, smax, out)
    return out


@nb.njit(**_J)
def _scalar_many(X, smax):
    out = np.empty(X.shape[1])
    for j in range(X.shape[1]):
        out[j] = K.bound_from_info(X[0, j], X[1, j], X[2, j], X[3, j], X[4, j], X[5, j], 0, smax)
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 31), scale=st.sampled_from([1e-6, 1e-2, 1.0, 1e2, 1e6]),
       smax=st.sampled_from([0.5, 1.0, 10.0]))
def test_the_branch_free_E_bound_has_the_bits_of_bound_from_info(seed, scale, smax):
    """Random symmetric matrices of every kind: full rank, rank 1 and 2 (clamped), equal
    eigenvalues (p2 = 0), indefinite, zeros of both signs, NaN and infinity."""
    rng = np.random.default_rng(seed)
    n = 512
    A = rng.normal(size=(n, 3, 3)) * scale
    M = np.einsum("nij,nkj->nik", A, A)
    M[: n // 8] = np.einsum("ni,nj->nij", A[: n // 8, 0], A[: n // 8, 0])          # rank 1
    M[n // 8: n // 4] -= 1.5 * np.einsum("ni,nj->nij", A[n // 8: n // 4, 0], A[n // 8: n // 4, 0])  # indefinite
    M[n // 4: n // 4 + 8] = np.eye(3) * scale                                        # p2 = 0
    M[n // 2: n // 2 + 16] = np.eye(3) * 4 / smax ** 2 + 0.1 * M[n // 2: n // 2 + 16] / (1e-300 + scale ** 2)
    X = np.stack([M[:, 0, 0], M[:, 0, 1], M[:, 0, 2], M[:, 1, 1], M[:, 1, 2], M[:, 2, 2]])
    X[:, n // 4 + 8: n // 4 + 12] = 0.0
    X[1:3, n // 4 + 12: n // 4 + 16] = -0.0
    X[rng.integers(0, 6, 4), n - 4 + np.arange(4)] = [np.nan, np.inf, -np.inf, 1e308]
    X = np.ascontiguousarray(X)
    want = _scalar_many(X, smax)
    np.testing.assert_array_equal(_select_many(X, smax), want)
    assert (want == smax).any() and (want < smax).any()      # clamped and not


@settings(max_examples=30, deadline=None)
@given(cost=st.lists(st.floats(0, 1e6), min_size=0, max_size=60), T=st.integers(1, 5))
def test_thread_bins_give_every_unit_once_costliest_first_to_the_least_loaded(cost, T):
    c = np.array(cost, dtype=float)
    order, off = MK.thread_bins(c, T)
    assert sorted(order.tolist()) == list(range(len(c))) and off[0] == 0 and off[-1] == len(c)
    loads = [c[order[off[t]:off[t + 1]]].sum() for t in range(T)]
    if len(c):
        assert max(loads) <= c.sum() / T + c.max() + 1e-9 * c.sum()


def test_the_initial_pair_kernels_equal_the_loops_bit_for_bit(small_camera):
    """The initial pair's double count in the single gains (one view committed) and in the
    pair kernel (none committed) equals the straightforward loops."""
    t = hills_terrain(21)
    imap = fv.InformationMap(t, small_camera, sigma_max=10.0)
    u = MatchedFisherUtility(imap, initial_pair=True)
    obs = u.observe(random_views(t, 14, seed=211, tilt_deg=35))
    firsts = [8, 10, 4, 11]
    _, pg = _assert_kernels_equal_the_loops(u, obs, firsts)       # nothing committed: the pair is the initial one
    plain = MatchedFisherUtility(imap, initial_pair=False)
    assert pg.max() > 0 and plain.pair_gains(obs, firsts).max() == 0.0    # tracks of 3 alone: no pair gains
    u.commit(obs, [firsts[int(np.argmax(pg.max(axis=1)))]])
    g_loop, _ = _loop_terms(u, obs)
    u._kept = None
    g = u.gains(obs)
    np.testing.assert_array_equal(g, g_loop)
    assert g.max() > 0
