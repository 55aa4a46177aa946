"""The DJI-style baselines (planners/grid.py): lane and photo spacing by hand, terrain
following, the five-direction oblique pattern, their battery split, and the command line."""

import csv
import json
import math

import numpy as np
import pytest

from fisherview.camera import Camera
from fisherview.cli import main
from fisherview.errors import InputError
from fisherview.multirotor import Multirotor
from fisherview.planners.grid import five_direction_grids, grid_spacing, nadir_grid
from fisherview.planners.tour import TourLegs, split_sequence
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.terrain import Terrain

CAM = Camera(400, 300, 90.0)          # tan(hfov / 2) = 1, tan(vfov / 2) = 0.75


def roi_terrain(slope=0.0):
    t = Terrain.flat((-300, -300, 700, 600), 10.0, 100.0, crs="EPSG:32632")
    X, Y = np.meshgrid(t.centers_x, t.centers_y)
    t = Terrain(100.0 + slope * X, 10.0, -300.0, -300.0, None, "EPSG:32632", "EPSG:32632", "ramp")
    return t.with_roi((X > 0) & (X < 400) & (Y > 0) & (Y < 300))


def test_spacing_by_hand():
    # at 50 m: footprint 100 m across (2 h tan 45), 75 m along; 70 % / 80 % overlap
    assert grid_spacing(CAM, 50.0, 0.7, 0.8) == pytest.approx((30.0, 15.0))
    with pytest.raises(InputError):
        grid_spacing(CAM, 50.0, 1.0, 0.8)


def test_nadir_grid_lanes_photos_and_terrain_following():
    t = roi_terrain(slope=0.1)
    P, heading, pitch = nadir_grid(t, CAM, 50.0, 0.7, 0.8)
    assert np.all(pitch == -90.0)
    np.testing.assert_allclose(P[:, 2], t.height_at(P[:, 0], P[:, 1]) + 50.0)      # terrain following
    # lanes along the long (x) side, 300 m / 30 m -> 11 lanes exactly 30 m apart, boustrophedon
    ys = np.unique(np.round(P[:, 1], 6))
    assert len(ys) == 11 and np.allclose(np.diff(ys), 30.0)
    for k, y in enumerate(ys):
        lane = P[np.isclose(P[:, 1], y)]
        h = heading[np.isclose(P[:, 1], y)]
        assert np.all(h == (90.0 if k % 2 == 0 else 270.0))
        dx = np.diff(lane[:, 0])
        assert np.all(np.abs(dx) <= 15.0 + 1e-9) and np.all(np.sign(dx) == (1 if k % 2 == 0 else -1))
    # photos cover the box 0..400 (within half a footprint of the ROI)
    assert P[:, 0].min() <= 0.0 + 1e-9 and P[:, 0].max() >= 400.0 - 1e-9


def test_five_directions_aim_at_the_roi():
    t = roi_terrain()
    P, heading, pitch, grid = five_direction_grids(t, CAM, 50.0, 0.7, 0.8, -45.0)
    n0 = int((grid == 0).sum())
    assert [int((grid == g).sum()) for g in range(5)] == [n0] * 5
    assert np.all(pitch[grid == 0] == -90.0) and np.all(pitch[grid > 0] == -45.0)
    nadir = P[grid == 0]
    for g, d in enumerate((0.0, 90.0, 180.0, 270.0), start=1):
        assert np.all(heading[grid == g] == d)
        u = np.array([math.sin(math.radians(d)), math.cos(math.radians(d))])
        aim = P[grid == g][:, :2] + 50.0 * u            # h / tan 45 ahead of the aircraft
        np.testing.assert_allclose(aim, nadir[:, :2], atol=1e-9)
    with pytest.raises(InputError, match="oblique gimbal pitch"):
        five_direction_grids(t, CAM, 50.0, oblique_pitch_deg=-90.0)


def test_split_sequence_keeps_the_order_and_every_battery_in_time():
    t = roi_terrain()
    checker = SafetyChecker(t, SafetyLimits(clearance_m=20.0, max_agl_m=120.0, geofence_margin_m=100.0))
    P, heading, _ = nadir_grid(t, CAM, 50.0, 0.7, 0.8)
    v = Multirotor(capture="fly-through", photo_s=0.5, battery_s=200.0)
    legs = TourLegs(v, checker, (0.0, 0.0, 100.0), P, heading)
    routes, times, skipped = split_sequence(legs, range(len(P)))
    assert skipped == 0 and [c for r in routes for c in r] == list(range(len(P)))
    assert len(routes) > 1 and all(x <= 200.0 + 1e-9 for x in times)
    with pytest.raises(InputError, match="too short"):
        split_sequence(TourLegs(Multirotor(battery_s=5.0), checker, (0.0, 0.0, 100.0), P, heading), range(len(P)))


BASE = ["tour", "--vehicle", "multirotor", "--terrain", "valley", "--resolution", "10", "--accuracy", "0.2",
        "--quiet", "--vertical-datum", "AMSL"]


@pytest.mark.parametrize("planner", ["nadir-grid", "oblique"])
def test_baseline_tours_from_the_command_line(tmp_path, planner):
    out = tmp_path / planner
    assert main([*BASE, "--planner", planner, "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["planner"] == planner and s["solver"] == "grid order"
    # the obliques' outer photos sit h / tan 45 behind their aim points: some are outside the
    # geofence (ROI + 100 m) and skipped (counted); the nadir grid's are all inside
    assert s["views_skipped"] == 0 if planner == "nadir-grid" else 0 < s["views_skipped"] < s["views"] / 5
    with open(out / "views.csv", newline="") as fh:
        pitch = np.array([float(r["gimbal_pitch_deg"]) for r in csv.DictReader(fh)])
    assert set(np.unique(pitch)) == ({-90.0} if planner == "nadir-grid" else {-90.0, -45.0})
    with open(out / "flight.csv", newline="") as fh:
        flight = list(csv.DictReader(fh))
    # flight.csv replays the paper's map in flight order against the completion bound (a quarter of the accuracy)
    assert s["complete_bound_m"] == pytest.approx(0.05)
    assert len(flight) == s["views"] and float(flight[-1]["complete"]) == pytest.approx(s["complete_at_bound"])
    assert s["complete_at_bound"] <= s["complete_at_accuracy"]
    assert np.all(np.diff([float(r["t_s"]) for r in flight]) > 0)
    assert all(x <= 1500.0 + 1e-6 for x in s["flight_s"])


def test_oblique_baseline_needs_a_gimbal(tmp_path, capsys):
    out = tmp_path / "run"
    assert main([*BASE, "--planner", "oblique", "--camera", "sony-rx1r-ii", "--max-tilt", "0", "--out", str(out)]) == 2
    assert "cannot reach" in capsys.readouterr().err and not out.exists()
