"""The coverage lawnmower's options (planners/coverage.py, planners/lanes.py): closed-form
Dubins lengths, lane orders (boustrophedon, alternate, shortest), lane directions
(long side, contour, fastest), crosshatch, images in the turns, entry from the
aircraft's start, and the terrain-following invariant under all of them."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview import config as C
from fisherview.errors import InputError
from fisherview.planners.coverage import CoverageConfig, dubins_path, plan_coverage, roi_polygon
from fisherview.planners.lanes import dubins_length, lane_grid, order_lanes
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.simulate import fly_coverage, start_state
from fisherview.vehicle import FixedWing

CAM = C.SurveyConfig().camera.camera()       # the survey's default camera
V = FixedWing()
R = V.min_turn_radius_m
SLOPE = 0.9 * 3.0 / 15.0                      # the plan's climb gradient (no wind)


def terrain(kind, res=10.0):
    return fv.Terrain.synthetic(kind, resolution=res)


def l_shaped():
    """The valley with the ROI's north-east quadrant cut away."""
    t = terrain("valley")
    jj, ii = np.nonzero(t.roi_mask)
    J, I = np.mgrid[0:t.shape[0], 0:t.shape[1]]
    return t.with_roi(t.roi_mask & ~((J > np.median(jj)) & (I > np.median(ii))))


def lane_runs(plan):
    """(first, last) sample index of each lane flown, in order."""
    on = plan.on_lane.astype(int)
    starts = np.flatnonzero(np.diff(np.r_[0, on]) == 1)
    ends = np.flatnonzero(np.diff(np.r_[on, 0]) == -1)
    return list(zip(starts, ends))


# ------------------------------------------------------------ Dubins lengths
@settings(max_examples=80, deadline=None)
@given(x=st.floats(-400, 400), y=st.floats(-400, 400), a=st.floats(-math.pi, math.pi), b=st.floats(-math.pi, math.pi),
       step=st.sampled_from([1.0, 2.5, 5.0]))
def test_closed_form_dubins_length_is_the_sampled_paths(x, y, a, b, step):
    p = dubins_path((0.0, 0.0, a), (x, y, b), R, step)
    sampled = float(np.hypot(*np.diff(p[:, :2], axis=0).T).sum())
    exact = float(dubins_length((0.0, 0.0, a), (x, y, b), R))
    assert float(dubins_length((0.0, 0.0, a), (x, y, b), R, step)) == pytest.approx(sampled, rel=1e-9, abs=1e-9)
    # chords of arc pieces of at most `step`: shorter by at most (step / R)² / 24 of the length
    assert sampled - 1e-9 <= exact <= sampled / (1 - (step / R) ** 2 / 24) + 1e-9


def test_dubins_length_known_cases_and_broadcasting():
    assert float(dubins_length((0, 0, 0), (250, 0, 0), R)) == pytest.approx(250.0)
    assert float(dubins_length((0, 0, 0), (0, 2 * R, math.pi), R)) == pytest.approx(math.pi * R)   # a U-turn
    assert float(dubins_length((0, 0, 0), (0, 0, math.pi / 2), R)) > 1.5 * math.pi * R              # turn on the spot
    starts = np.zeros((5, 1, 3))
    goals = np.stack([np.linspace(100, 500, 7), np.zeros(7), np.zeros(7)], axis=1)[None]
    np.testing.assert_allclose(dubins_length(starts, goals, R), np.broadcast_to(goals[..., 0], (5, 7)))


# ------------------------------------------------------------ lane orders
def held_karp(entry, exit_, step):
    """Least turn length over all orders and directions (exact, small grids only)."""
    N = len(entry)
    L = N // 2
    C_ = dubins_length(exit_[:, None], entry[None], R, step)
    D = np.full((1 << L, N), np.inf)
    D[1 << (np.arange(N) // 2), np.arange(N)] = 0.0
    lane = np.arange(N) // 2
    for mask in range(1, 1 << L):
        free = ((mask >> lane) & 1) == 0
        if not free.any() or not np.isfinite(D[mask]).any():
            continue
        best = np.min(D[mask][:, None] + C_, axis=0)
        for v in np.flatnonzero(free):
            m2 = mask | (1 << lane[v])
            D[m2, v] = min(D[m2, v], best[v])
    return D[-1].min()


@pytest.mark.parametrize("kind,agl,angle", [("valley", 100.0, 90.0), ("valley", 150.0, 37.0), ("slope", 100.0, 0.8),
                                            ("slope", 70.0, 90.0)])
def test_shortest_order_is_optimal_on_small_grids(kind, agl, angle):
    poly = roi_polygon(terrain(kind))
    g = lane_grid(poly, angle, CAM.footprint_m(agl)[0] * 0.25)
    entry, exit_ = g.poses()
    assert 5 <= g.n_lanes <= 12
    tour, cost = order_lanes(entry, exit_, "shortest", R, 5.0)
    assert sorted(v // 2 for v in tour) == list(range(g.n_lanes))
    opt = held_karp(entry, exit_, 5.0)
    assert opt - 1e-6 <= cost <= opt * 1.005
    assert cost < order_lanes(entry, exit_, "boustrophedon", R, 5.0)[1] * 0.95


def test_each_improving_move_changes_the_tour_length_by_its_predicted_gain():
    from fisherview.planners.lanes import _best_move, tour_cost
    poly = roi_polygon(terrain("slope"))
    rng = np.random.default_rng(0)
    for trial in range(40):
        entry, exit_ = lane_grid(poly, rng.uniform(0, 180), rng.uniform(25, 90)).poses()
        N = len(entry)
        X = np.zeros((N + 1, N + 1))
        X[:N, :N] = dubins_length(exit_[:, None], entry[None], R, 5.0)
        X[np.arange(N), np.arange(N) ^ 1] = X[np.arange(N), np.arange(N)] = np.inf
        if trial % 2:
            X[N, :N] = dubins_length(np.array([*entry[0, :2] - 300.0, 0.3]), entry, R, 5.0)
        tour = np.array([2 * k + rng.integers(2) for k in rng.permutation(N // 2)])
        gain, new = _best_move(tour, X)
        assert sorted(new // 2) == list(range(N // 2))
        assert tour_cost(new, X) - tour_cost(tour, X) == pytest.approx(gain, abs=1e-7)


@pytest.mark.parametrize("make", [lambda: terrain("valley"), lambda: terrain("slope"), l_shaped],
                         ids=["valley", "slope", "L-shaped"])
@pytest.mark.parametrize("corner", [None, "ne"])
def test_shortest_is_never_longer_than_boustrophedon_or_alternate(make, corner):
    t = make()
    kw = {}
    if corner:
        s = start_state(t, corner, 100.0)
        kw = dict(start=s[[0, 1, 3]], start_z=s[2])
    length = {o: plan_coverage(t, CAM, V, CoverageConfig(lane_order=o), **kw).s[-1]
              for o in ("boustrophedon", "alternate", "shortest")}
    assert length["shortest"] <= min(length["boustrophedon"], length["alternate"]) + 1e-6
    assert length["shortest"] < 0.95 * length["boustrophedon"]


def test_plan_length_is_the_lanes_plus_the_ordered_turns():
    t = terrain("valley")
    plan = plan_coverage(t, CAM, V, CoverageConfig(lane_order="shortest"))
    g = lane_grid(roi_polygon(t), plan.grid_angle_deg, plan.lane_spacing_m)
    cost = order_lanes(*g.poses(), "shortest", R, 0.5 * t.resolution)[1]
    assert plan.s[-1] == pytest.approx(g.lane_length_m() + cost, rel=1e-9)


def test_alternate_turns_need_no_omega_loop():
    t = terrain("valley")
    cfg = CoverageConfig(lane_order="alternate", side_overlap=0.6)      # 2 x spacing >= 2 R
    plan = plan_coverage(t, CAM, V, cfg)
    d = 2 * plan.lane_spacing_m
    assert d >= 2 * R
    n = plan.n_lanes
    assert [k for _, k, _ in plan.lanes] == list(range(0, n, 2)) + list(range(n - 1, -1, -1))[n % 2::2]
    runs = lane_runs(plan)
    u = np.array([math.cos(math.radians(plan.grid_angle_deg)), math.sin(math.radians(plan.grid_angle_deg))])

    def excess(p, runs):
        """Per turn between lanes two apart: its length minus pi R + (d - 2R) + the along-track offset."""
        out = []
        for (a0, a1), (b0, b1), (_, ka, _), (_, kb, _) in zip(runs, runs[1:], p.lanes, p.lanes[1:]):
            offset = abs(float(np.dot(p.xy[b0] - p.xy[a1], u)))
            sep = abs(kb - ka) * p.lane_spacing_m
            out.append((abs(kb - ka), p.s[b0] - p.s[a1] - (math.pi * R + (sep - 2 * R) + offset)))
        return out
    two_apart = [e for k, e in excess(plan, runs) if k == 2]
    assert len(two_apart) == n - 2 and max(two_apart) <= 1e-6
    # adjacent lanes 0.67 R apart cannot be joined so: the boustrophedon's turns loop
    bou = plan_coverage(t, CAM, V, CoverageConfig(side_overlap=0.6))
    assert min(e for _, e in excess(bou, lane_runs(bou))) > 100.0


# ------------------------------------------------------------ lane directions
def test_contour_lanes_follow_the_slope_contours():
    t = terrain("slope", 5.0)
    gy, gx = np.gradient(t.elevation, t.resolution)
    g = np.array([gx[t.roi_mask].mean(), gy[t.roi_mask].mean()])
    contour = (math.degrees(math.atan2(g[1], g[0])) + 90.0) % 180.0
    plan = plan_coverage(t, CAM, V, CoverageConfig(lane_direction="contour"))
    long_side = plan_coverage(t, CAM, V)
    assert abs(math.remainder(plan.grid_angle_deg - contour, 180.0)) <= 10.0
    assert abs(math.remainder(long_side.grid_angle_deg - contour, 180.0)) > 45.0

    def ranges(p):
        return np.array([np.ptp(p.z[a:b + 1]) for a, b in lane_runs(p)])
    assert np.median(ranges(plan)) < 0.2 * np.median(ranges(long_side))
    agl = plan.z - t.height_at(plan.xy[:, 0], plan.xy[:, 1])
    agl_long = long_side.z - t.height_at(long_side.xy[:, 0], long_side.xy[:, 1])
    assert np.median(agl) < 0.6 * np.median(agl_long)


def test_fastest_direction_is_the_least_flight_time_of_its_candidates():
    t = terrain("valley")
    fast = plan_coverage(t, CAM, V, CoverageConfig(lane_direction="fastest"))
    others = [plan_coverage(t, CAM, V, CoverageConfig(grid_angle_deg=a)).s[-1] for a in range(0, 180, 10)]
    others += [plan_coverage(t, CAM, V, CoverageConfig(lane_direction=d)).s[-1] for d in ("long-side", "contour")]
    assert fast.s[-1] <= min(others) * 1.01 + 1e-6
    assert plan_coverage(t, CAM, V, CoverageConfig(lane_direction="fastest", grid_angle_deg=33.0)).grid_angle_deg == 33.0


def test_crosshatch_flies_lanes_at_both_angles():
    t = terrain("valley")
    for order in ("boustrophedon", "shortest"):
        one = plan_coverage(t, CAM, V, CoverageConfig(lane_order=order))
        plan = plan_coverage(t, CAM, V, CoverageConfig(lane_order=order, crosshatch=True))
        grids = [g for g, _, _ in plan.lanes]
        assert grids == sorted(grids) and grids[0] == 0 and grids[-1] == 1
        assert grids.count(0) == one.n_lanes and plan.n_lanes == len(plan.lanes)
        head = np.degrees(plan.heading[plan.on_lane]) % 180.0
        first = abs(np.remainder(head - plan.grid_angle_deg + 90.0, 180.0) - 90.0) < 1e-6
        second = abs(np.remainder(head - plan.grid_angle_deg, 180.0) - 90.0) < 1e-6
        assert np.all(first | second) and first.sum() > 100 and second.sum() > 100


# ------------------------------------------------------------ images in turns
def _distance_to_lanes(P, plan):
    d = np.full(len(P), np.inf)
    for a, b in lane_runs(plan):
        p0, p1 = plan.xy[a], plan.xy[b]
        e = p1 - p0
        w = np.clip(((P[:, :2] - p0) @ e) / (e @ e), 0, 1)
        d = np.minimum(d, np.hypot(*(P[:, :2] - p0 - w[:, None] * e).T))
    return d


def test_turn_images_trigger_in_the_turns_at_the_same_spacing():
    t = terrain("valley")
    cam = fv.Camera(160, 120, 90.0)
    shots = {}
    for turn_images in (False, True):
        plan = plan_coverage(t, cam, V, CoverageConfig(turn_images=turn_images))
        f = fly_coverage(plan, V, fv.InformationMap(t, cam), (0.0, 0.0), 150.0)
        shots[turn_images] = (f.P, _distance_to_lanes(f.P, plan), plan.trigger_spacing_m)
    P, d, trig = shots[False]
    assert d.max() < 15.0                                  # on the lanes only
    P, d, trig = shots[True]
    assert (d > 30.0).sum() >= 3 and len(P) > len(shots[False][0])
    gaps = np.hypot(*np.diff(P[:, :2], axis=0).T)
    assert gaps.max() < trig + 3.0                         # no gap: the turns are photographed at the spacing


# ------------------------------------------------------------ entry from the start
@pytest.mark.parametrize("kind", ["valley", "slope"])
@pytest.mark.parametrize("order", ["boustrophedon", "alternate", "shortest"])
def test_plan_from_a_start_begins_there_and_enters_the_nearest_lane_end(kind, order):
    t = terrain(kind)
    for corner in ("sw", "se", "ne", "nw"):
        s = start_state(t, corner, 100.0)
        plan = plan_coverage(t, CAM, V, CoverageConfig(lane_order=order), start=s[[0, 1, 3]], start_z=s[2])
        np.testing.assert_array_equal(plan.xy[0], s[:2])
        assert plan.heading[0] == s[3] and plan.z0 == s[2] and plan.z[0] >= s[2] - 1e-9
        runs = lane_runs(plan)
        first = runs[0][0]
        assert first > 0 and not plan.trigger[:first].any()
        ends = np.array([plan.xy[i] for r in runs for i in r])
        if order != "shortest":    # the corner's lane end; shortest may enter elsewhere for a shorter whole
            assert np.hypot(*(plan.xy[first] - s[:2])) == pytest.approx(np.hypot(*(ends - s[:2]).T).min())
        else:
            others = [plan_coverage(t, CAM, V, CoverageConfig(lane_order=o), start=s[[0, 1, 3]], start_z=s[2])
                      for o in ("boustrophedon", "alternate")]
            assert plan.s[-1] <= min(p.s[-1] for p in others) + 1e-6


def test_a_start_below_the_plan_climbs_in_circles_and_keeps_the_clearance():
    t = terrain("slope")
    s = start_state(t, "sw", 100.0)        # the foot of the slope; the lanes climb it
    plan = plan_coverage(t, CAM, V, start=s[[0, 1, 3]], start_z=s[2])
    assert plan.loiters >= 1 and plan.z[0] == pytest.approx(s[2])
    f = fly_coverage(plan, V, fv.InformationMap(t, fv.Camera(160, 120, 90.0)), (0.0, 0.0), 200.0)
    T = np.array(f.traj)
    assert T[0, 1:4] == pytest.approx(s[:3])
    assert np.min(T[:, 3] - t.height_at(T[:, 1], T[:, 2])) >= 30.0


@settings(max_examples=14, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["valley", "slope"]), order=st.sampled_from(["boustrophedon", "alternate", "shortest"]),
       direction=st.sampled_from(["long-side", "contour", "fastest"]), turn_images=st.booleans(),
       crosshatch=st.booleans(), corner=st.sampled_from([None, "sw", "se", "ne", "nw"]), agl=st.floats(30, 160),
       start_agl=st.floats(40, 250), angle=st.one_of(st.none(), st.floats(0, 180)), wind=st.floats(0, 5))
def test_planned_height_never_below_agl_nor_the_clearance(kind, order, direction, turn_images, crosshatch, corner,
                                                           agl, start_agl, angle, wind):
    t = terrain(kind)
    cfg = CoverageConfig(agl_m=agl, lane_order=order, lane_direction=direction, turn_images=turn_images,
                         crosshatch=crosshatch, grid_angle_deg=angle, clearance_m=SafetyLimits().clearance_m)
    kw = {}
    if corner:
        s = start_state(t, corner, start_agl)
        kw = dict(start=s[[0, 1, 3]], start_z=s[2])
    plan = plan_coverage(t, CAM, V, cfg, wind_speed=wind, **kw)
    ground = t.height_at(plan.xy[:, 0], plan.xy[:, 1])
    assert np.all(plan.z - ground >= agl - 1e-6)
    upper = SafetyChecker(t, SafetyLimits()).upper      # the terrain's maximum within a cell of each sample
    j, i = t.cell_index(plan.xy[:, 0], plan.xy[:, 1])
    assert np.all(plan.z - upper[j, i] >= SafetyLimits().clearance_m - 1e-6)
    assert np.all(np.abs(np.diff(plan.z)) <= 0.9 * 3.0 / (15.0 + wind) * np.diff(plan.s) + 1e-7)   # climb limit
    if corner:
        assert plan.z[0] >= kw["start_z"] - 1e-9 and plan.xy[0] == pytest.approx(kw["start"][:2])


# ------------------------------------------------------------ configuration and command line
def test_options_are_validated_and_written_only_when_set():
    d = C.CoverageConfig().to_dict()
    assert list(d) == ["agl_m", "side_overlap", "forward_overlap", "grid_angle_deg"]   # older config.yaml unchanged
    cfg = C.CoverageConfig(lane_order="shortest", crosshatch=True)
    assert cfg.to_dict()["lane_order"] == "shortest" and cfg.to_dict()["crosshatch"] is True
    assert "turn_images" not in cfg.to_dict()
    assert C.CoverageConfig.from_dict(yaml.safe_load(yaml.safe_dump(cfg.to_dict()))) == cfg
    with pytest.raises(InputError, match="boustrophedon, alternate, shortest"):
        C.CoverageConfig(lane_order="zigzag")
    with pytest.raises(InputError, match="long-side, contour, fastest"):
        C.CoverageConfig(lane_direction="diagonal")
    with pytest.raises(InputError, match="bool"):
        C.CoverageConfig(crosshatch="yes")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


SMALL = ["--terrain", "valley", "--resolution", "10", "--width", "160", "--height", "120", "--quiet",
         "--evaluator", "none", "--planner", "coverage", "--duration", "60"]


def test_a_bad_lane_order_is_one_error_line(tmp_path):
    p = run_cli("survey", *SMALL, "--lane-order", "zigzag", "--out", tmp_path / "r")
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "boustrophedon, alternate, shortest" in lines[0]
    assert "Traceback" not in p.stderr and not (tmp_path / "r" / "views.csv").exists()


def test_survey_flies_the_coverage_from_its_start_corner(tmp_path):
    out = tmp_path / "r"
    p = run_cli("survey", *SMALL, "--fly-from-start", "--start-corner", "ne", "--lane-order", "shortest",
                "--out", out)
    assert p.returncode == 0, p.stderr
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    s = start_state(t, "ne", 100.0)
    first = [float(v) for v in (out / "trajectory.csv").read_text().splitlines()[1].split(",")]
    assert first[1:4] == pytest.approx(s[:3]) and first[6] == pytest.approx(s[3])
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["coverage"]["fly_from_start"] is True and cfg["coverage"]["lane_order"] == "shortest"
    assert json.loads((out / "summary.json").read_text())["clearance_violations"] == 0
