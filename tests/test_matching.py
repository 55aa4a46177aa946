"""The matched-observation Fisher utility against its slow per-cell oracle."""

import itertools
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fisherview as fv
import reference as ref
from conftest import hills_terrain, random_views
from fisherview.matching import (MAX_SCALE_RATIO, MAX_VIEW_ANGLE_DEG, MatchedFisherUtility, match_probability,
                                 matched_information_reference)
from fisherview.nbv import greedy_select, nbv_candidates
from fisherview.utilities import make_utility


def _unit(deg):
    a = math.radians(deg)
    return np.array([math.sin(a), 0.0, math.cos(a)])


def test_match_probability_analytic_cases():
    z = _unit(0)
    assert match_probability(z, 100.0, z, 100.0) == 1.0
    assert match_probability(z, 100.0, _unit(MAX_VIEW_ANGLE_DEG), 100.0) == pytest.approx(0.0, abs=1e-12)
    assert match_probability(z, 100.0, _unit(MAX_VIEW_ANGLE_DEG / math.sqrt(2)), 100.0) == pytest.approx(0.5)
    assert match_probability(z, 100.0, z, 100.0 * MAX_SCALE_RATIO) == pytest.approx(0.0, abs=1e-12)
    assert match_probability(z, 100.0, z, 100.0 * math.sqrt(MAX_SCALE_RATIO)) == pytest.approx(0.75)
    assert match_probability(z, 100.0, _unit(90), 100.0) == 0.0


def _oracle_state(terrain, imap, obs, order, min_track=3):
    """(n_window_cells, 6) information from the slow per-cell oracle."""
    wny, wnx = imap.window[2:]
    F = imap.prior_information().reshape(-1, 6).copy()
    per_cell = {}
    for k in order:
        for e in range(obs.offsets[k], obs.offsets[k + 1]):
            per_cell.setdefault(int(obs.cells[e]), []).append((obs.dirs[e], obs.dists[e], obs.info6[e]))
    for c, lst in per_cell.items():
        F[c] = matched_information_reference(F[c], lst, min_track=min_track)
    return F


@pytest.mark.parametrize("min_track", [2, 3])
@pytest.mark.parametrize("prior", [None, 2.0])
def test_incremental_kernels_match_the_per_cell_oracle(small_camera, prior, min_track):
    terrain = hills_terrain(11)
    imap = fv.InformationMap(terrain, small_camera, sigma_max=10.0, prior_sigma_m=prior)
    views = random_views(terrain, 8, seed=110, tilt_deg=30)
    u = MatchedFisherUtility(imap, min_track=min_track, initial_pair=False)
    obs = u.observe(views)
    order = [3, 0, 6, 1, 7, 2]
    for step, k in enumerate(order):
        g = u.gains(obs)
        # a gain is the decrease of the matched uncertainty when the view is committed
        for j in (k, order[0]):
            assert g[j] == pytest.approx(u._set_gain(obs, [j]), rel=1e-9, abs=1e-13)
        u.commit(obs, [k])
        F = _oracle_state(terrain, imap, obs, order[:step + 1], min_track)
        np.testing.assert_allclose(u.F, F, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(F).max()))
    idx = [[0, 1, 2], [1, 3, 4], [2, 4, 5]]
    wny, wnx = imap.window[2:]
    roi = imap.roi_w.ravel()
    want = np.array([ref.bound(F[c][idx], "E", 10.0) for c in np.flatnonzero(roi)])
    np.testing.assert_allclose(u.b[roi], want, rtol=1e-9)
    assert u.counts.max() >= 3 and np.isfinite(u.cell_map()[terrain.roi_mask]).all()


def _look_at(pos, target=(0.0, 0.0, 0.0)):
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return fv.Viewpoint(pos, np.column_stack([x, np.cross(f, x), f]))


def _enumerated_information(obs_list, min_track):
    """E[Σ_e 1{deg_e >= min_track - 1} F_e] by enumerating every outcome of the pairwise
    match draws (independent, of probability ``match_probability``); the matches of an
    observation flagged double (4th entry) with earlier ones count twice in both degrees."""
    n = len(obs_list)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    p = [match_probability(obs_list[a][0], obs_list[a][1], obs_list[b][0], obs_list[b][1]) for a, b in pairs]
    F = np.zeros(6)
    for bits in itertools.product((0, 1), repeat=len(pairs)):
        w = math.prod(pk if x else 1 - pk for pk, x in zip(p, bits))
        deg = [0] * n
        for (a, b), x in zip(pairs, bits):
            k = 2 if len(obs_list[b]) > 3 and obs_list[b][3] else 1
            deg[a] += k * x
            deg[b] += k * x
        F += w * sum(np.asarray(obs_list[e][2]) for e in range(n) if deg[e] >= min_track - 1)
    return F


@pytest.mark.parametrize("min_track", [2, 3])
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2 ** 31), n=st.integers(1, 5), double=st.booleans())
def test_the_oracle_is_the_expectation_over_every_match_outcome(seed, n, min_track, double):
    """The incremental degree distributions are exact for independent match draws: the
    oracle equals enumerating all 2^(n(n-1)/2) outcomes (a few observations within the
    matching limits, random information matrices)."""
    rng = np.random.default_rng(seed)
    obs_list = []
    for _ in range(n):
        d = _unit(rng.uniform(-30, 30))
        A = rng.normal(size=(3, 3))
        M = A @ A.T
        obs_list.append((d, float(rng.uniform(80, 200)), M[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]))
    if double and n >= 2:       # the second observation is the initial pair's (its match with the first counts twice)
        obs_list[1] = (*obs_list[1], True)
    got = matched_information_reference(np.zeros(6), obs_list, min_track=min_track)
    np.testing.assert_allclose(got, _enumerated_information(obs_list, min_track), rtol=1e-9, atol=1e-12)
    if n <= 2 and min_track == 3 and not (double and n == 2):
        np.testing.assert_allclose(got, 0.0, atol=1e-12)        # no track of three: nothing is used


def test_three_views_give_what_two_do_not():
    """Tracks of 3 (COLMAP's default): two matchable views of a cell leave its bound at
    the clamp, a third near them lowers it; tracks of 2 count the pair already."""
    t = fv.Terrain(np.full((30, 30), 0.0), 2.0, -30.0, -30.0, np.ones((30, 30), bool))
    cam = fv.Camera(640, 480, 60.0)
    views = [_look_at(60 * _unit(d)) for d in (-12, 12, 0)]
    j, i = t.cell_index(1.0, 1.0)

    def centre(min_track, k, ip=False):
        u = MatchedFisherUtility(fv.InformationMap(t, cam, sigma_max=5.0), min_track=min_track, initial_pair=ip)
        u.commit(u.observe(views[:k]), np.arange(k))
        return u.cell_map()[int(j), int(i)]
    assert centre(3, 2) == 5.0 and centre(2, 2) < 5.0
    assert centre(3, 3) < 5.0 and centre(2, 3) <= centre(3, 3)
    # COLMAP's initial pair (the default) is the exception: its two-view tracks count
    assert centre(3, 2, ip=True) == centre(2, 2)


def test_the_pairs_utility_is_the_matched_one_with_tracks_of_two(small_camera):
    imap = fv.InformationMap(hills_terrain(3), small_camera, sigma_max=10.0)
    u, v = make_utility("fisher-matched-pairs", imap), MatchedFisherUtility(imap, min_track=2)
    obs = u.observe(random_views(hills_terrain(3), 6, seed=31, tilt_deg=25))
    u.commit(obs, [0, 1])
    v.commit(obs, [0, 1])
    assert u.name == "fisher-matched-pairs" and u.min_track == 2
    np.testing.assert_array_equal(u.gains(obs), v.gains(obs))
    with pytest.raises(fv.InputError):
        MatchedFisherUtility(imap, min_track=4)


def test_a_wide_pair_is_worth_less_than_a_matchable_one():
    """Over flat ground, two views 80° apart have the paper's best geometry but almost
    never match; two views 25° apart match. The paper's utility prefers the first pair,
    the matched one (tracks of 2) the second."""
    t = fv.Terrain(np.full((30, 30), 0.0), 2.0, -30.0, -30.0, np.ones((30, 30), bool))
    cam = fv.Camera(640, 480, 60.0)
    a, wide, near = (_look_at(60 * _unit(d)) for d in (-35, 35, -10))

    def centre(views):     # the bound of the cell under the look-at point, both models
        paper = fv.InformationMap(t, cam, sigma_max=5.0)
        paper.add(views)
        u = MatchedFisherUtility(fv.InformationMap(t, cam, sigma_max=5.0), min_track=2)
        u.commit(u.observe(views), np.arange(len(views)))
        j, i = t.cell_index(1.0, 1.0)
        return paper.bound_at(1.0, 1.0), u.cell_map()[int(j), int(i)]
    paper_wide, matched_wide = centre([a, wide])
    paper_near, matched_near = centre([a, near])
    assert paper_wide < paper_near < 5.0      # the paper's bound prefers the 70° pair
    assert matched_wide == 5.0                # beyond the 45° limit: never matched, the clamp
    assert matched_near < 5.0 and matched_near > paper_near   # matched, at its probability


FAST = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@FAST
@given(seed=st.integers(0, 10_000))
def test_matched_information_never_exceeds_the_papers(seed):
    """p_e <= 1, so the matched information is below the paper's in the Loewner order and
    its bounds are never smaller."""
    cam = fv.Camera(160, 120, 80.0)
    terrain = hills_terrain(seed % 5)
    views = random_views(terrain, 6, seed=seed)
    imap = fv.InformationMap(terrain, cam, sigma_max=20.0)
    u = MatchedFisherUtility(imap)
    obs = u.observe(views)
    u.commit(obs, np.arange(len(views)))
    imap.add_observed(obs, np.arange(len(views)))
    idx = [[0, 1, 2], [1, 3, 4], [2, 4, 5]]
    Fp = imap.state.info.reshape(-1, 6)
    roi = imap.roi_w.ravel()
    for c in np.flatnonzero(roi):
        D = Fp[c][idx] - u.F[c][idx]
        assert np.linalg.eigvalsh(D)[0] >= -1e-9 * max(1.0, np.abs(Fp[c]).max())
    assert np.all(u.b[roi] >= imap.state.bcache.ravel()[roi] - 1e-9)


def test_greedy_with_the_matched_utility_runs_and_reports_the_papers_map():
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(360, 270, 90.0)
    P, R, agl = nbv_candidates(t, 25, seed=3)
    imap = fv.InformationMap(t, cam)
    report = fv.InformationMap(t, cam)
    u = make_utility("fisher-matched", imap)
    obs = u.observe((P, R))
    res = greedy_select(u, report, obs, agl, 6)
    assert len(set(res.order)) == 6
    assert report.n_views == 6 and report.uncertainty() < 1.0
    assert u.uncertainty() >= report.uncertainty() - 1e-12
    res2 = greedy_select(make_utility("fisher-matched", fv.InformationMap(t, cam)), fv.InformationMap(t, cam),
                         obs, agl, 6)
    assert res2.order == res.order


def test_bad_matching_limits_are_input_errors(small_camera):
    imap = fv.InformationMap(hills_terrain(0), small_camera)
    with pytest.raises(fv.InputError):
        MatchedFisherUtility(imap, max_view_angle_deg=0)
    with pytest.raises(fv.InputError):
        MatchedFisherUtility(imap, max_scale_ratio=1.0)


@pytest.mark.parametrize("min_track", [2, 3])
@pytest.mark.parametrize("prior", [None, 2.0])
def test_pair_gains_kernel_matches_committing_each_pair(small_camera, prior, min_track):
    terrain = hills_terrain(12)
    imap = fv.InformationMap(terrain, small_camera, sigma_max=10.0, prior_sigma_m=prior)
    views = random_views(terrain, 9, seed=120, tilt_deg=30)
    u = MatchedFisherUtility(imap, min_track=min_track)
    obs = u.observe(views)
    u.commit(obs, [4, 7])
    firsts = np.array([0, 3, 4])
    got = u.pair_gains(obs, firsts)
    np.testing.assert_allclose(got, u.pair_gains_reference(obs, firsts), rtol=1e-9, atol=1e-13)
    assert got.max() > 0


def test_pair_gains_after_gains_reuse_the_kept_terms_until_a_commit(small_camera):
    """The greedy step calls gains, then pair_gains on the same observations: the pair
    kernel reuses the single pass's terms, and a commit in between discards them."""
    terrain = hills_terrain(14)
    imap = fv.InformationMap(terrain, small_camera, sigma_max=10.0)
    views = random_views(terrain, 9, seed=140, tilt_deg=30)
    u = MatchedFisherUtility(imap)
    obs = u.observe(views)
    u.commit(obs, [2])
    g = u.gains(obs)
    g[:] = -1.0                              # the caller's copy: the kept gains are not changed
    kept = u._kept
    np.testing.assert_allclose(u.pair_gains(obs, [0, 5]), u.pair_gains_reference(obs, [0, 5]), rtol=1e-9, atol=1e-13)
    assert u._kept is kept and (u.gains(obs) >= 0).all()
    u.commit(obs, [5])                       # stale terms would give the pairs of the old state
    np.testing.assert_allclose(u.pair_gains(obs, [0, 6]), u.pair_gains_reference(obs, [0, 6]), rtol=1e-9, atol=1e-13)
    assert u._kept is not kept
    fresh = MatchedFisherUtility(imap)
    fresh.commit(obs, [2, 5])
    np.testing.assert_allclose(u.gains(obs), fresh.gains(obs), rtol=1e-12, atol=0)


def test_pair_gains_with_full_slots_do_not_match_the_unremembered_first_view(small_camera):
    """Once a cell remembers SLOTS views, a new view still adds information but is not a
    partner for later ones: the pair kernel follows the commits exactly."""
    terrain = hills_terrain(13)
    imap = fv.InformationMap(terrain, small_camera, sigma_max=10.0)
    views = random_views(terrain, 8, seed=130, tilt_deg=20)
    u = MatchedFisherUtility(imap)
    u.mem = u.mem[:, :3].copy()          # three slots: fills after three commits
    obs = u.observe(views)
    u.commit(obs, [0, 1, 2])
    assert u.nmem.max() == 3
    got = u.pair_gains(obs, [3, 5])
    np.testing.assert_allclose(got, u.pair_gains_reference(obs, [3, 5]), rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize("min_track", [2, 3])
def test_set_gains_equal_committing_each_set_and_leave_the_state_unchanged(small_camera, min_track):
    terrain = hills_terrain(14)
    imap = fv.InformationMap(terrain, small_camera, sigma_max=10.0)
    views = random_views(terrain, 10, seed=140, tilt_deg=30)
    u = MatchedFisherUtility(imap, min_track=min_track)
    obs = u.observe(views)
    u.commit(obs, [0, 1])
    before = [a.copy() for a in (u.F, u.b, u.mem, u.nmem)]
    offsets = np.array([2, 3, 6, 10])          # sets {2}, {3, 4, 5}, {6, ..., 9}
    got = u.gains_sets(obs, offsets)
    for a, b in zip(before, (u.F, u.b, u.mem, u.nmem)):
        np.testing.assert_array_equal(a, b)
    want = [u._set_gain(obs, np.arange(offsets[s], offsets[s + 1])) for s in range(3)]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-13)
    assert got[1] > 0


def test_the_active_planner_plans_with_the_matched_utility():
    """Leaf gains by sequences (the matched utility has no prefix-sharing tree kernel),
    commits reach the paper's map too."""
    from fisherview.planners.cycle import make_planner
    pl, state, imap = make_planner(10.0)
    u = MatchedFisherUtility(imap)
    pl.utility = u
    SP, SR, feas, *_ = pl.tree(state)
    g = pl.leaf_gains(SP, SR, feas)
    assert np.isfinite(g).sum() > 10 and np.nanmax(g[np.isfinite(g)]) >= 0
    n0 = imap.n_views
    u.commit_views(SP[0], SR[0])
    assert imap.n_views == n0 + SP.shape[1] and u.counts.sum() > 0


def test_pair_gains_of_views_far_apart_match_committing_each_pair():
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(160, 120, 40.0)
    P, R, _ = nbv_candidates(t, 16, seed=5)
    u = MatchedFisherUtility(fv.InformationMap(t, cam))
    obs = u.observe((P, R))
    u.commit(obs, [0, 1, 2, 6])
    np.testing.assert_allclose(u.pair_gains(obs, [3, 4]), u.pair_gains_reference(obs, [3, 4]), rtol=1e-9, atol=1e-13)


def test_the_greedy_scores_a_step_without_single_gains_by_pairs():
    """Tracks of 3: after the first view no second one gains alone, so the one-step
    greedy takes the shortlisted view with the best pair (it would otherwise pick by
    coverage alone); the paper's utility has gains there and is unchanged."""
    from fisherview.nbv import PLATEAU_SHORTLIST, _potential, best_pair_gains, shortlist
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(1440, 1080, 60.0)      # fine enough that a cell's first matched triple lowers its bound
    P, R, agl = nbv_candidates(t, 25, seed=3)
    res = greedy_select(MatchedFisherUtility(fv.InformationMap(t, cam), initial_pair=False),
                        fv.InformationMap(t, cam), fv.InformationMap(t, cam).observations((P, R)), agl, 4)
    u, report = MatchedFisherUtility(fv.InformationMap(t, cam), initial_pair=False), fv.InformationMap(t, cam)
    obs = u.observe((P, R))
    u.commit(obs, [res.order[0]])
    report.add_observed(obs, [res.order[0]])
    assert not (u.gains(obs) > 0).any()
    avail = obs.n_cells() > 0
    avail[res.order[0]] = False
    pot = _potential(report, obs)
    firsts = shortlist(pot, pot, avail, PLATEAU_SHORTLIST)
    best = best_pair_gains(u, obs, firsts, avail)
    assert best.max() > 0 and res.order[1] == firsts[np.argmax(best)]
    # with COLMAP's initial pair (the default) there is no plateau: the first view by the
    # paper's tie-break (most ROI cells), then the partner whose two-view tracks gain most
    u = make_utility("fisher-matched", fv.InformationMap(t, cam))
    res_ip = greedy_select(u, fv.InformationMap(t, cam), obs, agl, 3)
    u = make_utility("fisher-matched", fv.InformationMap(t, cam))
    assert not (u.gains(obs) > 0).any() and res_ip.order[0] == int(np.argmax(obs.n_cells()))
    u.commit(obs, [res_ip.order[0]])
    g = u.gains(obs)
    g[res_ip.order[0]] = -1
    assert g.max() > 0 and res_ip.order[1] == int(np.argmax(g))
    # tracks of 2 on the same plateau: the paper's tie-break (most ROI cells seen), no pairs
    pairs = make_utility("fisher-matched-pairs", fv.InformationMap(t, cam))
    pairs.pair_gains = None         # would raise if called
    res2 = greedy_select(pairs, fv.InformationMap(t, cam), obs, agl, 2)
    assert len(res2.order) == 2


@pytest.mark.parametrize("min_track", [2, 3])
def test_a_bound_floor_counts_bounds_only_down_to_it(small_camera, min_track):
    """With floor_m every gain (single, pair, set) is the decrease of Σ a max(σ, floor),
    measured by committing on a copy; the state (the exact bounds) is the floor-free one,
    and a view over cells already at the floor gains nothing."""
    terrain = hills_terrain(15)
    imap = fv.InformationMap(terrain, small_camera, sigma_max=10.0)
    views = random_views(terrain, 10, seed=150, tilt_deg=30)
    u0 = MatchedFisherUtility(imap, min_track=min_track)
    obs = u0.observe(views)
    u0.commit(obs, [0, 1, 2])
    floor = float(np.nanquantile(u0.b[u0.b < 10.0], 0.5))     # half the seen cells are below it
    u = MatchedFisherUtility(imap, min_track=min_track, floor_m=floor)
    u.commit(obs, [0, 1, 2])
    np.testing.assert_array_equal(u.b, u0.b)                  # the floor changes no state
    g, g0 = u.gains(obs), u0.gains(obs)
    want = [u._set_gain(obs, [k]) for k in range(len(views))]
    np.testing.assert_allclose(g, want, rtol=1e-9, atol=1e-13)
    assert (g <= g0 + 1e-15).all() and (g < g0 - 1e-9).any()
    np.testing.assert_allclose(u.pair_gains(obs, [3, 6]), u.pair_gains_reference(obs, [3, 6]), rtol=1e-9, atol=1e-13)
    offsets = np.array([3, 4, 7, 10])
    np.testing.assert_allclose(u.gains_sets(obs, offsets),
                               [u._set_gain(obs, np.arange(offsets[s], offsets[s + 1])) for s in range(3)],
                               rtol=1e-9, atol=1e-13)
    # a cell below the floor adds nothing: the gains equal those where its bound is the floor
    u2 = MatchedFisherUtility(imap, min_track=min_track, floor_m=floor)
    u2.commit(obs, [0, 1, 2])
    u2.b = np.where(u2.b < floor, floor, u2.b)
    u._kept = None
    np.testing.assert_allclose(u.gains(obs), u2.gains(obs), rtol=1e-12, atol=1e-15)


def test_the_floor_must_lie_below_the_clamp(small_camera):
    imap = fv.InformationMap(hills_terrain(11), small_camera, sigma_max=1.0)
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(fv.InputError):
            MatchedFisherUtility(imap, floor_m=bad)


def test_make_utility_gives_the_floor_to_the_matched_utilities_only(small_camera):
    from fisherview.utilities import make_utility
    imap = fv.InformationMap(hills_terrain(11), small_camera, sigma_max=1.0)
    assert make_utility("fisher-matched", imap, floor_m=0.25).floor_m == 0.25
    assert make_utility("fisher-matched-pairs", imap, floor_m=0.25).min_track == 2
    assert make_utility("fisher-matched", imap).floor_m == 0.0
    with pytest.raises(fv.InputError, match="needs a matched utility"):
        make_utility("geometric", imap, floor_m=0.25)



def test_the_initial_pair_counts_its_two_view_tracks(small_camera):
    """initial_pair: the second view committed makes two-view tracks with the first (the
    oracle with that view's observations flagged), later views are tracks of three; gains
    equal committing on a copy, pairs and sets too; the default is the model without it."""
    terrain = hills_terrain(11)
    imap = fv.InformationMap(terrain, small_camera, sigma_max=10.0)
    views = random_views(terrain, 8, seed=111, tilt_deg=30)
    u = MatchedFisherUtility(imap, initial_pair=True)
    assert MatchedFisherUtility(imap).initial_pair and not MatchedFisherUtility(imap, min_track=2).initial_pair
    obs = u.observe(views)
    pg = u.pair_gains(obs, [3, 0])
    np.testing.assert_allclose(pg, u.pair_gains_reference(obs, [3, 0]), rtol=1e-9, atol=1e-13)
    second = int(np.argmax(pg[0]))
    assert pg[0, second] > 0
    order = [3, second] + [v for v in (6, 1, 7, 0, 2) if v != second][:3]
    for step, k in enumerate(order):
        g = u.gains(obs)
        for j in (k, 5):
            assert g[j] == pytest.approx(u._set_gain(obs, [j]), rel=1e-9, abs=1e-13)
        if step == 1:
            assert g[k] > 0        # the second view gains: the pair's two-view tracks count
            np.testing.assert_allclose(u.pair_gains(obs, [0, 6]), u.pair_gains_reference(obs, [0, 6]), rtol=1e-9,
                                       atol=1e-13)
            offsets = np.array([0, 1, 4, 8])
            np.testing.assert_allclose(u.gains_sets(obs, offsets),
                                       [u._set_gain(obs, np.arange(offsets[s], offsets[s + 1])) for s in range(3)],
                                       rtol=1e-9, atol=1e-13)
        u.commit(obs, [k])
        F = imap.prior_information().reshape(-1, 6).copy()
        per_cell = {}
        for i, v in enumerate(order[:step + 1]):
            for e in range(obs.offsets[v], obs.offsets[v + 1]):
                per_cell.setdefault(int(obs.cells[e]), []).append((obs.dirs[e], obs.dists[e], obs.info6[e], i == 1))
        for c, lst in per_cell.items():
            F[c] = matched_information_reference(F[c], lst)
        np.testing.assert_allclose(u.F, F, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(F).max()))
    with pytest.raises(fv.InputError, match="tracks of three"):
        MatchedFisherUtility(imap, min_track=2, initial_pair=True)
