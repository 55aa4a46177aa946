"""The primitives' vertical motion (``active.vertical``): ``rate`` flies each primitive's
own climb rate (the paper's); ``agl`` chooses the rate at each segment's start so that
the segment ends at the start's height above the terrain plus the primitive's change,
clipped to the climb limits. The plan returns the rates the tree checked and flew."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview.planners.active import ActivePlanner, ActivePlannerConfig, segment_climb
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview import config as C
from fisherview.errors import InputError
from fisherview.simulate import ActiveFlight, safe_start, start_state
from fisherview.utilities import make_utility
from fisherview.vehicle import FixedWing, maneuver_set, sample_segment


def _incline(slope, res=10.0):
    """A plane rising ``slope`` (m per m) to the east."""
    n = 140
    x = (np.arange(n) + 0.5) * res
    h = np.tile(slope * x, (n, 1))
    return fv.Terrain(h, res, 0.0, 0.0, None)


def _planner(terrain, vertical, depth=2, ceiling=None, maneuvers="9"):
    imap = fv.InformationMap(terrain, fv.Camera(160, 120, 90.0))
    return ActivePlanner(make_utility("fisher", imap), FixedWing(), SafetyChecker(terrain, SafetyLimits()),
                         ActivePlannerConfig(depth=depth, maneuvers=maneuvers, max_agl_m=ceiling, vertical=vertical))


def test_rate_mode_flies_the_primitives_own_climbs():
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    pl = _planner(t, "rate")
    x0, y0, x1, y1 = t.roi_bounds
    st_ = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1), float(t.height_at(0.5 * (x0 + x1), 0.5 * (y0 + y1))) + 100, 0.3])
    SP, SR, feas, ends, worst, safe = pl.tree(st_)
    M = len(pl.maneuvers)
    climbs = np.concatenate([np.tile(pl._cl, M ** l) for l in range(pl.config.depth)])
    np.testing.assert_array_equal(ends[feas, 4], climbs[feas])
    plan = pl.plan(st_)
    assert all(m.climb in (-3.0, 0.0, 3.0) for m in plan.maneuvers)


@settings(max_examples=30, deadline=None)
@given(slope=st.floats(-0.18, 0.18), psi=st.floats(-math.pi, math.pi), agl=st.floats(40.0, 150.0))
def test_agl_mode_follows_the_terrain_within_the_climb_limits(slope, psi, agl):
    t = _incline(slope)
    v = FixedWing()
    up = SafetyChecker(t, SafetyLimits()).upper
    x = y = 700.0
    z = float(t.height_at(x, y)) + agl
    lo, hi = min(v.climb_rates_mps), max(v.climb_rates_mps)
    for delta in (-15.0, 0.0, 15.0):
        c = segment_climb(x, y, z, psi, 0.0, delta, True, v.airspeed_mps, 0.0, 0.0, 10.0, up, t.x0, t.y0,
                          t.resolution, lo, hi)
        assert lo <= c <= hi
        # the terrain's own rise along the heading, over a level segment of 150 m
        rise = slope * 150.0 * math.cos(psi)
        want = (rise + delta) / 10.0
        # on a plane the envelope is the plane shifted by its rise over two cells: the
        # rate is the wanted one, to the envelope's cell steps, or the limit it is clipped to
        assert abs(c - min(max(want, lo), hi)) <= abs(slope) * 2 * t.resolution / 10.0 + 1e-9
        # the rate mode ignores the terrain
        assert segment_climb(x, y, z, psi, 0.0, delta / 5, False, v.airspeed_mps, 0.0, 0.0, 10.0, up, t.x0, t.y0,
                             t.resolution, lo, hi) == delta / 5


def test_agl_mode_holds_the_height_above_an_incline_that_rate_mode_cannot():
    # 6 % up the heading: the level primitive gains 9 m of terrain per segment, the
    # climbing one loses 21 m of height; the terrain-following one keeps its height
    t = _incline(0.06)
    pl = _planner(t, "agl", depth=1)
    v = pl.vehicle
    z0 = float(t.height_at(300.0, 700.0)) + 80.0
    SP, SR, feas, ends, worst, safe = pl.tree(np.array([300.0, 700.0, z0, 0.0]))
    follow = [k for k, m in enumerate(pl.maneuvers) if m.omega == 0.0 and m.climb == 0.0][0]
    ex, ey, ez = ends[follow, :3]
    assert abs((ez - float(t.height_at(ex, ey))) - 80.0) < 2.0
    assert 0.0 < ends[follow, 4] < max(v.climb_rates_mps)


@pytest.mark.parametrize("vertical", ["rate", "agl"])
def test_flights_keep_clearance_and_ceiling_in_both_modes(vertical):
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    pl = _planner(t, vertical, depth=2, ceiling=120.0, maneuvers="9")
    imap = pl.imap
    start, _ = safe_start(pl.loiter_is_safe, t, "sw", 70.0, pl.vehicle.min_turn_radius_m)
    flight = ActiveFlight(pl, imap, (0.0, 0.0), 150.0, 0.5, 2.0, start)
    while not flight.finished:
        plan = flight.step()
        assert min(pl.vehicle.climb_rates_mps) <= plan.maneuvers[0].climb <= max(pl.vehicle.climb_rates_mps)
    r = flight.result()
    T = np.array(r.traj)
    agl = T[:, 3] - t.height_at(T[:, 1], T[:, 2])
    assert agl.min() >= SafetyLimits().clearance_m
    assert agl.max() <= 120.0 + 1e-6
    assert set(r.modes) == {"plan"}


def test_agl_mode_leaves_more_of_a_narrow_band_feasible():
    # the requirement 0.25 m: 30 m clearance, a 81 m ceiling, a 15 m/s aircraft climbing
    # 3 m/s on the valley's walls; the terrain-following primitives keep far more of the
    # tree inside the band (measured along a flight in session 23: 18 % against 2 %)
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    x0, y0, x1, y1 = t.roi_bounds
    share = {}
    for vertical in ("rate", "agl"):
        pl = _planner(t, vertical, depth=3, ceiling=81.0)
        rng = np.random.default_rng(0)
        s = []
        for _ in range(12):
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            st_ = np.array([x, y, float(pl.safety.upper[t.cell_index(x, y)]) + 54.0, rng.uniform(-np.pi, np.pi)])
            s.append(pl.tree(st_)[5].mean())
        share[vertical] = float(np.mean(s))
    assert share["agl"] > 2.0 * share["rate"], share


def test_checkpointed_agl_flight_continues_exactly():
    t = fv.Terrain.synthetic("valley", resolution=10.0)

    def flight():
        pl = _planner(t, "agl", depth=1, maneuvers="9")
        start, _ = safe_start(pl.loiter_is_safe, t, "sw", 90.0, pl.vehicle.min_turn_radius_m)
        return ActiveFlight(pl, pl.imap, (0.0, 0.0), 60.0, 0.5, 2.0, start)
    ref = flight()
    while not ref.finished:
        ref.step()
    a = flight()
    for _ in range(2):
        a.step()
    b = flight()
    b.restore({k: np.array(v) for k, v in a.snapshot().items()})
    while not b.finished:
        b.step()
    np.testing.assert_array_equal(np.array(ref.result().traj), np.array(b.result().traj))


def test_vertical_mode_is_validated():
    with pytest.raises(fv.InputError, match="vertical"):
        ActivePlannerConfig(vertical="up")


def test_sample_segment_of_the_chosen_climb_is_what_the_tree_checked():
    t = _incline(0.05)
    pl = _planner(t, "agl", depth=2)
    st_ = np.array([400.0, 700.0, float(t.height_at(400.0, 700.0)) + 70.0, 0.2])
    plan = pl.plan(st_)
    m = plan.maneuvers[0]
    path = sample_segment(*st_, m.omega, m.climb, 15.0, 0.0, 0.0, 10.0, pl.safety.step_m)
    assert pl.safety.path_ok(path[:, :3])[0]
    assert m.climb not in [p.climb for p in maneuver_set(pl.vehicle, "9")]   # the terrain's rate, not a primitive's


# ------------------------------------------------------------ the terminal value (issue 14)
def _direct_field(imap, length_m):
    """Straightforward reference: every coarse cell's sum over every coarse cell."""
    t = imap.terrain
    need = np.nan_to_num(imap.to_grid(imap.area_w * imap.state.bcache, fill=0.0))
    k = max(1, int(length_m / (4.0 * t.resolution)))
    ny, nx = -(-need.shape[0] // k), -(-need.shape[1] // k)
    coarse = np.zeros((ny, nx))
    for j in range(need.shape[0]):
        for i in range(need.shape[1]):
            coarse[j // k, i // k] += need[j, i] / imap.total_area
    cell = k * t.resolution
    out = np.zeros_like(coarse)
    for j in range(ny):
        for i in range(nx):
            for jj in range(ny):
                for ii in range(nx):
                    out[j, i] += coarse[jj, ii] * np.exp(-((j - jj) ** 2 + (i - ii) ** 2) * cell ** 2 / (2 * length_m ** 2))
    return out, cell


def test_terminal_field_is_the_uncertainty_left_nearby():
    from fisherview.planners.active import terminal_field
    t = fv.Terrain.synthetic("valley", resolution=20.0)
    imap = fv.InformationMap(t, fv.Camera(1440, 1080, 90.0), sigma_max=0.5)
    jj, ii = np.nonzero(t.roi_mask)
    cx, cy = t.x0 + t.resolution * (np.percentile(ii, 15) + 0.5), t.y0 + t.resolution * (np.median(jj) + 0.5)
    far_x = t.x0 + t.resolution * (np.percentile(ii, 95) + 0.5)
    P = np.array([[cx + dx, cy + dy, t.height_at(cx, cy) + 120.0] for dx in (-40, 0, 40) for dy in (-40, 40)])
    before, _ = terminal_field(imap, 240.0)
    imap.add((P, np.repeat(np.diag([1.0, -1.0, -1.0])[None], len(P), axis=0)))   # nadir views over one side
    field, cell = terminal_field(imap, 240.0)
    ref, rcell = _direct_field(imap, 240.0)
    assert cell == rcell and field.shape == ref.shape
    np.testing.assert_allclose(field, ref, rtol=0.03, atol=1e-4 * ref.max())
    # the views took most off near where they looked, least on the ROI's far side
    j = int((cy - t.y0) // cell)
    i_seen = int((cx - t.x0) // cell)
    i_far = int((far_x - t.x0) // cell)
    drop = before - field
    assert np.all(drop >= -1e-12) and drop[j, i_seen] > 2 * drop[j, i_far] > 0


def test_terminal_weight_adds_the_field_at_each_leaf_end():
    t = fv.Terrain.synthetic("valley", resolution=20.0)
    cam = fv.Camera(160, 120, 90.0)
    v = FixedWing()
    state = start_state(t, "sw", 120.0)
    out = {}
    for w in (0.0, 0.5):
        imap = fv.InformationMap(t, cam, sigma_max=0.5)
        planner = ActivePlanner(make_utility("fisher", imap, 0), v, SafetyChecker(t, SafetyLimits()),
                                C.ActiveConfig(depth=2, terminal_weight=w))
        out[w] = (planner.plan(state), planner)
    base, planner = out[0.0][0], out[0.5][1]
    SP, SR, feas, ends, worst, safe = planner.tree(state)
    expect = base.leaf_gains + 0.5 * planner.terminal_values(ends)
    np.testing.assert_array_equal(out[0.5][0].leaf_gains, expect)
    assert np.isfinite(expect).any() and np.ptp(planner.terminal_values(ends)[np.isfinite(expect)]) > 0
    with pytest.raises(InputError, match="terminal value"):
        C.ActiveConfig(terminal_weight=-1.0)
    assert "terminal_weight" not in C.ActiveConfig().to_dict() and C.ActiveConfig(terminal_weight=0.2).to_dict()["terminal_weight"] == 0.2
