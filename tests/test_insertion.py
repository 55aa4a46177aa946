"""Selection by the cheapest insertion (fisherview.planners.insertion) against a brute force."""

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fisherview.cli import main
from fisherview.planners.insertion import _Routes, insert_views
from fisherview.planners.tour import _flight_s

from test_tour import TOUR, FixedGains, _Obs, flat_setup


def _brute_insertion(legs, routes, c, cap, budget):
    """The cheapest insertion of c by trying every position and timing the whole route."""
    best = (np.inf, -1, -1)
    for r, route in enumerate(routes):
        before = _flight_s(legs, route, cap)
        for k in range(len(route) + 1):
            after = _flight_s(legs, route[:k] + [c] + route[k:], cap)
            if after <= budget + 1e-9 and after - before < best[0] - 1e-9:
                best = (after - before, r, k)
    return best


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), sizes=st.lists(st.integers(1, 5), min_size=1, max_size=3))
def test_cheapest_insertion_matches_trying_every_position(seed, sizes):
    rng = np.random.default_rng(seed)
    n = 14
    P = np.column_stack([rng.uniform(600, 1400, n), rng.uniform(600, 1400, n), rng.uniform(560, 680, n)])
    v, legs = flat_setup(P, battery_s=600.0, heading=rng.uniform(0, 360, n))
    R = _Routes(legs, v.capture_s, v.battery_s)
    perm = list(rng.permutation(n))
    for m in sizes:
        route = [int(perm.pop()) for _ in range(m) if perm]
        if route:
            R.routes.append(route)
            R.time.append(_flight_s(legs, route, v.capture_s))
    cost, where_r, where_k = R.insertions()
    for c in perm:
        ref = _brute_insertion(legs, R.routes, c, v.capture_s, v.battery_s)
        if not np.isfinite(ref[0]):
            assert not np.isfinite(cost[c])
            continue
        assert cost[c] == pytest.approx(ref[0], abs=1e-6)
        # the position found is one of the cheapest (ties: any)
        route = R.routes[where_r[c]]
        k = where_k[c]
        grown = _flight_s(legs, route[:k] + [c] + route[k:], v.capture_s) - _flight_s(legs, route, v.capture_s)
        assert grown == pytest.approx(ref[0], abs=1e-6)


def test_a_view_on_the_way_is_inserted_before_the_far_one():
    # the big gain far east first (its rate is higher), then the small one on the way there is
    # inserted before it: the route's order is not the selection order
    P = [[1400, 1000, 600], [1200, 1000, 600]]
    v, legs = flat_setup(P, battery_s=2000.0)
    sel = insert_views(FixedGains([50.0, 5.0]), _Obs(2), legs, batteries=1, accuracy_m=0.1, complete_fraction=1.0)
    assert [r["candidate"] for r in sel.rows] == [0, 1] and sel.batteries == [[1, 0]]
    detour = legs.out_s[1] + float(legs.from_view(1)[0]) - legs.out_s[0] + v.capture_s
    assert sel.rows[1]["cost_s"] == pytest.approx(detour)
    assert sel.rows[1]["battery_s"] == pytest.approx(_flight_s(legs, [1, 0], v.capture_s))


@pytest.mark.parametrize("batteries, stop", [(1, "batteries"), (3, "complete")])
def test_full_batteries_open_the_next_or_stop(batteries, stop):
    P = [[1900, 1000, 600], [100, 1000, 600], [1000, 1900, 600]]
    v, legs = flat_setup(P, battery_s=400.0)
    sel = insert_views(FixedGains([1, 1, 1]), _Obs(3), legs, batteries=batteries, accuracy_m=0.1,
                       complete_fraction=1.0)
    assert sel.stop == stop and len(sel.batteries) <= batteries
    assert all(_flight_s(legs, b, v.capture_s) <= v.battery_s + 1e-9 for b in sel.batteries)
    if batteries == 3:
        assert sorted(c for b in sel.batteries for c in b) == [0, 1, 2]


def test_insertion_tour_from_the_command_line(tmp_path):
    out = tmp_path / "run"
    assert main([*TOUR, "--selection", "insertion", "--batteries", "2", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    cfg = (out / "config.yaml").read_text()
    assert "selection: insertion" in cfg and all(t <= 1500.0 + 1e-6 for t in s["flight_s"])
    # with tracks of three (the default metric) no single view gains after the first: the
    # insertion selection then scores pairs, as the nearest one does, instead of stopping
    assert s["views"] > 5      # it stopped after the first view before
