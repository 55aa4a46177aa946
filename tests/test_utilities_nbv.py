"""Competing utilities against slow references, and the next-best-view study."""

import math
import subprocess
import sys

import numpy as np
import pytest

import fisherview as fv
from fisherview.nbv import greedy_select, nbv_candidates
from fisherview.utilities import hemisphere_directions, make_utility
from conftest import hills_terrain, random_views


@pytest.fixture
def scene(small_camera):
    t = hills_terrain(8)
    imap = fv.InformationMap(t, small_camera)
    views = random_views(t, 6, seed=80)
    return t, imap, views


def test_hemisphere_directions_are_unit_and_upper():
    S = hemisphere_directions(256)
    np.testing.assert_allclose(np.linalg.norm(S, axis=1), 1.0)
    assert S[:, 2].min() > 0 and abs(S[:, :2].mean(axis=0)).max() < 0.05


def test_spherical_matches_slow_reference(scene):
    t, imap, views = scene
    u = make_utility("spherical", imap)
    obs = u.observe(views)
    S = u.S
    covered = {}
    for k in range(len(views)):
        g = u.gains(obs)[k]
        # slow reference: loop cells and directions
        want = 0.0
        for e in range(obs.offsets[k], obs.offsets[k + 1]):
            c, d = obs.cells[e], obs.dists[e]
            theta = (math.pi / 8) * 2 ** (-max(d - 100.0, 0) / 30.0)
            jj, ii = divmod(c, u._wnx)
            n = t.normals[jj + imap.window[0], ii + imap.window[1]]
            for s in range(len(S)):
                if (c, s) in covered:
                    continue
                if math.acos(min(1, S[s] @ obs.dirs[e])) < theta:
                    want += (2 * math.pi / len(S)) * max(0.0, S[s] @ n)
        assert g == pytest.approx(want, rel=1e-9, abs=1e-12)
        u.commit(obs, [k])
        for e in range(obs.offsets[k], obs.offsets[k + 1]):
            c, d = obs.cells[e], obs.dists[e]
            theta = (math.pi / 8) * 2 ** (-max(d - 100.0, 0) / 30.0)
            for s in range(len(S)):
                if math.acos(min(1, S[s] @ obs.dirs[e])) < theta:
                    covered[(c, s)] = True
    assert u.cell_map()[t.roi_mask].max() <= math.pi + 0.05


def test_exploration_counts_cells_seen_by_fewer_than_two(scene):
    t, imap, views = scene
    u = make_utility("exploration", imap)
    obs = u.observe(views)
    n0 = obs.n_cells()
    np.testing.assert_array_equal(u.gains(obs), n0)
    u.commit(obs, [0])
    np.testing.assert_array_equal(u.gains(obs)[0], n0[0])  # seen once: still unobserved
    u.commit(obs, [0])
    assert u.gains(obs)[0] == 0


@pytest.mark.parametrize("name", ["fisher", "spherical", "exploration", "geometric"])
def test_set_gains_equal_sequential_commits(scene, name):
    t, imap, views = scene
    u = make_utility(name, imap)
    obs = u.observe(views)
    u.commit(obs, [0])
    offsets = np.array([1, 3, 6])
    got = u.gains_sets(obs, offsets)
    assert np.all(got >= -1e-12)
    # the same value by committing the set's views one after another on a fresh copy
    for s in range(2):
        v = make_utility(name, fv.InformationMap(t, imap.camera))
        o2 = v.observe(views)
        v.commit(o2, [0])
        total = 0.0
        for k in range(offsets[s], offsets[s + 1]):
            total += v.gains(o2)[k]
            v.commit(o2, [k])
        assert got[s] == pytest.approx(total, rel=1e-9, abs=1e-12)


def test_geometric_pair_quality_reference(scene):
    t, imap, views = scene
    u = make_utility("geometric", imap)
    obs = u.observe(views[:2])
    u.commit(obs, [0])
    g = u.gains(obs)[1]
    cells0 = {c: e for e, c in enumerate(obs.cells[obs.offsets[0]:obs.offsets[1]])}
    want = 0.0
    for e in range(obs.offsets[1], obs.offsets[2]):
        c = obs.cells[e]
        if c not in cells0:
            continue
        a = cells0[c]
        jj, ii = divmod(c, u._wnx)
        n = t.normals[jj + imap.window[0], ii + imap.window[1]]
        th = math.acos(min(1, obs.dirs[a] @ obs.dirs[e]))
        q = (1 / (1 + math.exp(-32 * (th - math.radians(10)))) * (1 - min(th / math.radians(60), 1))
             * min(100 / max(obs.dists[a], obs.dists[e]), 1) * (obs.dirs[a] @ n) * (obs.dirs[e] @ n))
        want += t.area[jj + imap.window[0], ii + imap.window[1]] * (1 - math.exp(-q))
    assert g == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_candidates_follow_the_paper_protocol():
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    P, R, agl = nbv_candidates(t, 400, seed=3)
    assert np.all((agl >= 50) & (agl <= 150))
    np.testing.assert_allclose(P[:, 2] - t.height_at(P[:, 0], P[:, 1]), agl, atol=1e-6)
    j, i = t.cell_index(P[:, 0], P[:, 1])
    assert t.roi_mask[j, i].all()
    tilt = np.degrees(np.arccos(-R[:, 2, 2]))  # optical axis vs straight down
    assert tilt.max() <= 45.0 + 1e-9 and tilt.max() > 35
    P2, R2, _ = nbv_candidates(t, 400, seed=3)
    np.testing.assert_array_equal(P, P2)


def test_greedy_is_deterministic_and_fisher_beats_random_early():
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(360, 270, 90.0)
    P, R, agl = nbv_candidates(t, 40, seed=1)
    out = {}
    for name in ("fisher", "random"):
        imap = fv.InformationMap(t, cam)
        u = make_utility(name, imap, seed=1)
        obs = imap.observations((P, R))
        res = greedy_select(u, imap, obs, agl, 10)
        out[name] = res
    assert len(set(out["fisher"].order)) == 10
    assert out["fisher"].rows[-1]["uncertainty"] < out["random"].rows[-1]["uncertainty"]
    imap = fv.InformationMap(t, cam)
    res2 = greedy_select(make_utility("fisher", imap), imap, imap.observations((P, R)), agl, 10)
    assert res2.order == out["fisher"].order


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


@pytest.mark.parametrize("args,words", [
    (["--select", "20", "--candidates", "10"], "more than"),
    (["--candidates", "0", "--select", "0"], "at least"),
    (["--metric", "nonsense"], "unknown metric"),
    (["--width", "0"], "at least 1 pixel"),
    (["--hfov", "180"], "field of view"),
    (["--terrain", "mars"], "not found"),
    (["--prior-sigma", "0"], "--prior-sigma must be positive"),
    (["--prior-sigma-h", "0.5"], "needs --prior-sigma"),
])
def test_nbv_bad_input(tmp_path, args, words):
    p = run_cli("nbv", "--out", tmp_path / "run", "--quiet", "--evaluator", "none", *args)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and words in lines[0]
    assert not (tmp_path / "run" / "views.csv").exists()


def test_nbv_cli_writes_run_and_is_byte_identical(tmp_path):
    args = ["nbv", "--terrain", "valley", "--resolution", "10", "--metric", "fisher", "--candidates", "30",
            "--select", "10", "--width", "360", "--height", "270", "--eval-resolution", "4", "--quiet"]
    a = run_cli(*args, "--out", tmp_path / "a")
    b = run_cli(*args, "--out", tmp_path / "b")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    for f in ("views.csv", "progress.csv", "config.yaml", "candidates.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    rows = (tmp_path / "a" / "progress.csv").read_text().splitlines()
    header = rows[0].split(",")
    for col in ("n_views", "uncertainty", "observed", "mean_agl", "precision", "completeness"):
        assert col in header
    assert len(rows) == 11 and (tmp_path / "a" / "progress.png").exists()
    # same configuration again: recognised as complete, nothing rewritten
    c = run_cli(*args, "--out", tmp_path / "a")
    assert c.returncode == 0 and "complete" in c.stdout
    # a different configuration in the same folder needs --overwrite
    d = run_cli(*args[:-1], "--seed", "5", "--quiet", "--out", tmp_path / "a")
    assert d.returncode == 2 and "--overwrite" in d.stderr


def test_first_fisher_step_breaks_the_zero_gain_tie_by_coverage():
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(360, 270, 90.0)
    P, R, agl = nbv_candidates(t, 30, seed=2)
    imap = fv.InformationMap(t, cam)
    obs = imap.observations((P, R))
    assert np.all(imap.gains_observed(obs) == 0)  # one view never lowers an E-bound
    res = greedy_select(make_utility("fisher", imap), imap, obs, agl, 1)
    assert res.order[0] == int(np.argmax(obs.n_cells()))


# ---------------------------------------------------------------- two-step lookahead
@pytest.mark.parametrize("name", ["fisher", "exploration", "geometric"])
def test_pair_gains_equal_the_gain_of_each_pair(scene, name):
    t, imap, views = scene
    u = make_utility(name, imap)
    obs = u.observe(views)
    u.commit(obs, [1])
    got = u.pair_gains(obs, [0, 4])
    for q, a in enumerate((0, 4)):
        for k in range(len(views)):
            v = make_utility(name, fv.InformationMap(t, imap.camera))
            o2 = v.observe(views)
            v.commit(o2, [1])
            want = v.gains(o2)[a]
            if k != a:
                v.commit(o2, [a])
                want += v.gains(o2)[k]
            assert got[q, k] == pytest.approx(want, rel=1e-9, abs=1e-12), (name, a, k)


def test_shortlist_takes_half_by_gain_and_half_by_potential():
    from fisherview.nbv import shortlist
    g = np.array([0.0, 5.0, 1.0, 4.0, 0.0, 3.0])
    pot = np.array([9.0, 0.0, 8.0, 0.0, 7.0, 0.0])
    avail = np.array([True, True, True, False, True, True])
    assert shortlist(g, pot, avail, 4).tolist() == [1, 5, 0, 2]
    assert shortlist(g, pot, avail, 1).tolist() == [1]
    assert sorted(shortlist(g, pot, avail, 50).tolist()) == [0, 1, 2, 4, 5]


def test_lookahead_over_every_candidate_opens_the_best_pair():
    """With every candidate shortlisted the first view is one of the best pair's: where
    the one-step greedy can only break the zero-gain tie by coverage."""
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(360, 270, 90.0)
    P, R, agl = nbv_candidates(t, 20, seed=4)
    imap = fv.InformationMap(t, cam)
    obs = imap.observations((P, R))
    n = len(P)
    pair = np.array([[imap.gain(((P[[a, b]]), R[[a, b]])) if a != b else -np.inf for b in range(n)] for a in range(n)])
    res = greedy_select(make_utility("fisher", imap), imap, obs, agl, 2, lookahead=n)
    first = res.order[0]
    assert pair[first].max() == pytest.approx(pair.max(), rel=1e-12)
    greedy_first = int(np.argmax(obs.n_cells()))
    assert pair[greedy_first].max() < pair.max()   # the case where looking ahead matters
    # deterministic, and lookahead 0 is the one-step greedy
    imap.reset()
    again = greedy_select(make_utility("fisher", imap), imap, obs, agl, 2, lookahead=n)
    assert again.order == res.order
    imap.reset()
    assert greedy_select(make_utility("fisher", imap), imap, obs, agl, 1).order == [greedy_first]


def test_nbv_bad_lookahead(tmp_path):
    p = run_cli("nbv", "--out", tmp_path / "run", "--quiet", "--evaluator", "none", "--lookahead", "-1")
    assert p.returncode == 2 and p.stderr.startswith("error:") and "--lookahead" in p.stderr, p.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("extra, message", [
    (["--bound-floor", "-0.1"], "the bound floor must be at least 0 m"),
    (["--bound-floor", "1.0"], "below the clamp (1 m)"),
    (["--bound-floor", "0.2", "--metric", "geometric"], "a bound floor needs --metric fisher-matched"),
])
def test_nbv_bad_bound_floor(tmp_path, extra, message):
    p = run_cli("nbv", "--out", tmp_path / "run", "--quiet", "--evaluator", "none", "--metric", "fisher-matched",
                *extra)
    assert p.returncode == 2 and p.stderr.startswith("error:") and message in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()
