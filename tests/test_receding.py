"""The receding-horizon tour (planners/receding.py, fisherview tour --receding /
--replan-every): it flies the one-shot tour's first battery, replans from the information
gathered, answers lost images with new views where they were lost, is deterministic,
and flies only safe legs within the batteries."""

import csv
import json

import numpy as np
import pytest

from fisherview.cli import main
from fisherview.information import InformationMap
from fisherview.jobs.tour_job import takeoff_point
from fisherview.multirotor import Multirotor
from fisherview.planners.receding import receding_tour
from fisherview.planners.tour import TourLegs, gimbal_candidates, order_batteries, select_views
from fisherview.presets import camera_from_preset, camera_gimbal
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.terrain import Terrain
from fisherview.utilities import make_utility

ACC = 0.2
BATTERIES = 3


@pytest.fixture(scope="module")
def case():
    terrain = Terrain.synthetic("valley", resolution=10.0)
    camera, g = camera_from_preset("dji-mavic3e"), camera_gimbal("dji-mavic3e")
    v = Multirotor(gimbal_pitch_min_deg=g["pitch_min_deg"], gimbal_pitch_max_deg=g["pitch_max_deg"], battery_s=200.0)
    checker = SafetyChecker(terrain, SafetyLimits(clearance_m=30.0, max_agl_m=120.0, geofence_margin_m=100.0))
    home = takeoff_point(terrain, v, checker)
    P, R, heading, _, _ = gimbal_candidates(terrain, v, 300, 0, (60.0, 100.0), 30.0)
    fresh = lambda: InformationMap(terrain, camera, "E", 2.0 * ACC, 30.0, True)   # noqa: E731
    obs = fresh().observations((P, R))
    return dict(terrain=terrain, checker=checker, legs=TourLegs(v, checker, home, P, heading), obs=obs, fresh=fresh)


def one_shot(case):
    imap = case["fresh"]()
    sel = select_views(make_utility("fisher", imap), case["obs"], case["legs"], BATTERIES, ACC, 0.95)
    routes, times, _ = order_batteries(case["legs"], sel.batteries, BATTERIES)
    return routes, times


def receding(case, **kw):
    imap = case["fresh"]()
    rt = receding_tour(lambda m: make_utility("fisher", m), imap, case["obs"], case["legs"], BATTERIES, ACC, 0.95,
                       **kw)
    return rt, imap


def flown_map(case, routes, captured=None):
    """The information gathered by ``routes`` (only the images ``captured`` keeps)."""
    imap = case["fresh"]()
    views = [c for r in routes for c in r if captured is None or captured([c])[0]]
    if views:
        imap.add_observed(case["obs"], views)
    return imap


def assert_safe_within_batteries(case, routes, times):
    """Every leg flown sampled half a cell apart through the safety checker, the take-off
    and return transits checked by the planner, each battery within its time."""
    legs, checker = case["legs"], case["checker"]
    assert routes and all(routes)
    for r, t in zip(routes, times):
        assert legs.reachable[r[0]] and legs.reachable[r[-1]]
        for a, b in zip(r[:-1], r[1:]):
            A, B = legs.P[a], legs.P[b]
            n = int(np.ceil(np.linalg.norm(B[:2] - A[:2]) / checker.step_m)) + 2
            ok, worst = checker.path_ok(A + np.linspace(0, 1, n)[:, None] * (B - A))
            assert ok and worst >= checker.limits.clearance_m, (a, b, worst)
        assert t <= legs.vehicle.battery_s + 1e-6
    assert len(routes) <= BATTERIES
    flat = [c for r in routes for c in r]
    assert len(flat) == len(set(flat))            # no candidate flown twice


def test_without_losses_it_flies_the_one_shot_first_battery_then_replans(case):
    routes, times = one_shot(case)
    assert len(routes) >= 2                       # the test needs a battery change
    rt, imap = receding(case)
    assert rt.first == routes and rt.routes[0] == routes[0]
    assert len(rt.replans) in (len(rt.routes), len(rt.routes) + 1)      # one plan per battery (and a last one)
    assert_safe_within_batteries(case, rt.routes, rt.times)
    assert imap.n_views == sum(map(len, rt.routes))
    again, _ = receding(case)                     # deterministic
    assert again.routes == rt.routes and again.times == rt.times and again.replans == rt.replans


def test_lost_images_are_flown_again_where_they_were_lost(case):
    routes, _ = one_shot(case)
    lost = set(routes[0][1:])                     # the first battery's images but one are lost

    def captured(cs):
        return [c not in lost for c in cs]
    rt, imap = receding(case, captured=captured)
    assert rt.routes[0] == routes[0] and rt.captured[0] == [True] + [False] * (len(routes[0]) - 1)
    assert rt.routes[1:] != routes[1:]            # the replanned batteries differ from the one-shot's
    assert_safe_within_batteries(case, rt.routes, rt.times)
    # the one-shot tour, flown with the same losses, gathers less where the images were lost
    obs = case["obs"]
    lost_cells = np.unique(np.concatenate([obs.cells[obs.offsets[c]:obs.offsets[c + 1]] for c in lost]))
    one = flown_map(case, routes, captured)

    def below(m):            # the fraction of the lost views' ROI cells with a bound below the accuracy
        j0, i0, wny, wnx = m.window
        b = m.bounds()[j0:j0 + wny, i0:i0 + wnx].reshape(-1)[lost_cells]
        return float(np.mean(b[np.isfinite(b)] < ACC))
    # where they were lost the replanned tour gathers more; over the whole map it need not
    # (it spends its batteries there: with PyVRP's ordering of this case 0.437 against the
    # one-shot's 0.444 overall, 0.82 against 0.36 at the lost views' cells)
    assert below(imap) > below(one) + 0.2
    assert sum(map(len, rt.routes[1:])) >= sum(map(len, routes[1:]))   # and flies no fewer images after
    # and the gathered map is what the captured images give
    assert np.allclose(flown_map(case, rt.routes, captured).uncertainty(), imap.uncertainty())


def test_replanning_every_n_views_is_deterministic_and_safe(case):
    rt, imap = receding(case, replan_every=4)
    assert len(rt.replans) > len(rt.routes)       # replans within batteries, not only between them
    assert_safe_within_batteries(case, rt.routes, rt.times)
    assert rt.routes[0][:4] == one_shot(case)[0][0][:4]
    assert rt.routes != one_shot(case)[0]         # the rest follows the map, not the first plan
    again, _ = receding(case, replan_every=4)
    assert again.routes == rt.routes and again.times == rt.times


TOUR = ["tour", "--vehicle", "multirotor", "--terrain", "valley", "--resolution", "10", "--accuracy", "0.2",
        "--candidates", "120", "--batteries", "2", "--battery-time", "240", "--vertical-datum", "AMSL", "--quiet"]


def test_cli_writes_the_replans(tmp_path):
    out = tmp_path / "run"
    assert main([*TOUR, "--replan-every", "6", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["receding"] is True and s["replan_every"] == 6 and s["replans"] >= 1
    with open(out / "replans.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == s["replans"] + 1 and [int(r["replan"]) for r in rows] == list(range(len(rows)))
    assert all(t <= 240 + 1e-6 for t in s["flight_s"]) and s["min_clearance_m"] >= 30.0
    with open(out / "views.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == s["views"]
    assert "replan_every: 6" in (out / "config.yaml").read_text()


@pytest.mark.parametrize("extra, message", [
    (["--replan-every", "0"], "--replan-every"),
    (["--receding", "--planner", "nadir-grid"], "receding horizon"),
    (["--replan-every", "3", "--planner", "oblique"], "receding horizon"),
])
def test_bad_replanning_options(tmp_path, capsys, extra, message):
    out = tmp_path / "run"
    assert main([*TOUR, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and message in err[0]
    assert not out.exists()


def test_the_matched_utility_replans_from_its_own_gathered_map(case):
    """fisher-matched: the first plan is the one-shot matched tour, every image taken is
    committed to the matched map (which the completion test reads), each replan selects on
    a copy of it; lost images are flown again."""
    from fisherview.matching import MatchedFisherUtility
    obs, legs = case["obs"], case["legs"]
    imap = case["fresh"]()
    sel = select_views(MatchedFisherUtility(imap), obs, legs, BATTERIES, ACC, 0.95)
    routes, _, _ = order_batteries(legs, sel.batteries, BATTERIES)
    assert len(routes) >= 2
    imap = case["fresh"]()
    own = MatchedFisherUtility(imap)
    rt = receding_tour(None, imap, obs, legs, BATTERIES, ACC, 0.95, own=own)
    assert rt.first == routes and rt.routes[0] == routes[0]
    assert_safe_within_batteries(case, rt.routes, rt.times)
    replay = MatchedFisherUtility(case["fresh"]())
    replay.commit(obs, [c for r in rt.routes for c in r])
    assert own.uncertainty() == pytest.approx(replay.uncertainty(), rel=1e-12)
    assert rt.replans[-1]["complete"] <= own.fraction_below(ACC) + 1e-12
    assert imap.n_views == sum(map(len, rt.routes))        # the paper's map gathers too
    lost = set(routes[0][1:])
    lossy = receding_tour(None, case["fresh"](), obs, legs, BATTERIES, ACC, 0.95,
                          captured=lambda cs: [c not in lost for c in cs], own=MatchedFisherUtility(case["fresh"]()))
    assert lossy.routes[0] == routes[0] and lossy.routes[1:] != rt.routes[1:]


def test_a_matched_copy_is_independent(case):
    from fisherview.matching import MatchedFisherUtility
    obs = case["obs"]
    u = MatchedFisherUtility(case["fresh"]())
    u.commit(obs, [0, 5])
    before = (u.uncertainty(), u.gains(obs))
    c = u.copy()
    c.commit(obs, [9, 11, 40])
    assert u.uncertainty() == before[0] and np.array_equal(u.gains(obs), before[1])
    fresh = MatchedFisherUtility(case["fresh"]())
    fresh.commit(obs, [0, 5, 9, 11, 40])
    assert c.uncertainty() == pytest.approx(fresh.uncertainty(), rel=1e-12)
    assert np.allclose(c.gains(obs), fresh.gains(obs), rtol=1e-9, atol=1e-15)


def test_cli_replans_a_matched_tour(tmp_path):
    out = tmp_path / "run"
    assert main([*TOUR, "--metric", "fisher-matched", "--receding", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["receding"] is True and s["replans"] >= 1 and all(t <= 240 + 1e-6 for t in s["flight_s"])


@pytest.mark.parametrize("metric", ["tracks-of-3", "fisher-matched", "fisher-matched-pairs"])
def test_a_step_without_single_gains_is_scored_by_pairs(case, metric):
    """Tracks of 3 without COLMAP's initial pair: after the first view no single view
    gains (a cell seen twice makes no point), so the second is the first view of the best
    pair among the shortlist; the tour goes on instead of stopping for no gain. With the
    initial pair (fisher-matched's default) and with tracks of 2 the second view gains."""
    from fisherview.matching import MatchedFisherUtility

    def make(m):
        return (MatchedFisherUtility(m, initial_pair=False) if metric == "tracks-of-3" else make_utility(metric, m))
    obs, legs = case["obs"], case["legs"]
    sel = select_views(make(case["fresh"]()), obs, legs, BATTERIES, ACC, 0.95)
    first, second = sel.rows[0]["candidate"], sel.rows[1]["candidate"]
    u = make(case["fresh"]())
    u.commit(obs, [first])
    g = u.gains(obs)
    assert len(sel.rows) > 4 and sel.stop != "no gain"
    if metric == "tracks-of-3":
        assert not (g > 0).any()
        pg = u.pair_gains(obs, [second])[0]
        pg[[first, second]] = 0.0
        assert sel.rows[1]["gain"] == pytest.approx(pg.max(), rel=1e-12) and pg.max() > 0
    else:
        assert g[second] == sel.rows[1]["gain"] > 0
