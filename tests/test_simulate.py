"""The pure simulation core: a flight stepped, snapshotted and restored continues
exactly; the core modules do no I/O; the attitude <-> camera rotation pair."""

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview.camera import BODY_FROM_CAMERA, attitude_from_world_from_camera, world_from_body, \
    world_from_camera_from_attitude
from fisherview.planners.active import ActivePlanner, ActivePlannerConfig
from fisherview.planners.coverage import CoverageConfig, plan_coverage
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.simulate import ActiveFlight, fly_coverage, safe_start
from fisherview.utilities import make_utility
from fisherview.vehicle import FixedWing

SRC = Path(fv.__file__).parent


def _flight(terrain, camera, wind):
    imap = fv.InformationMap(terrain, camera)
    vehicle = FixedWing()
    planner = ActivePlanner(make_utility("fisher", imap), vehicle, SafetyChecker(terrain, SafetyLimits()),
                            ActivePlannerConfig(depth=1, maneuvers="5"), wind)
    start, moved = safe_start(planner.loiter_is_safe, terrain, "sw", 100.0, vehicle.min_turn_radius_m)
    return ActiveFlight(planner, imap, wind, 60.0, 0.5, 2.0, start)


@pytest.mark.parametrize("cut", [1, 3])
def test_active_flight_restored_from_a_snapshot_continues_exactly(cut):
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(160, 120, 90.0)
    wind = (1.5, -0.5)
    ref = _flight(t, cam, wind)
    while not ref.finished:
        ref.step()
    a = _flight(t, cam, wind)
    for _ in range(cut):
        a.step()
    snap = {k: np.array(v) for k, v in a.snapshot().items()}   # as saved and loaded
    b = _flight(t, cam, wind)                                   # a fresh planner and map
    b.restore(snap)
    assert b.cycle == cut and b.n_images == a.n_images
    while not b.finished:
        b.step()
    r, s = ref.result(), b.result()
    assert ref.cycle == b.cycle == 6
    np.testing.assert_array_equal(np.array(r.traj), np.array(s.traj))
    np.testing.assert_array_equal(r.P, s.P)
    np.testing.assert_array_equal(r.R, s.R)
    np.testing.assert_array_equal(r.t, s.t)
    assert r.modes == s.modes
    np.testing.assert_array_equal(ref.imap.bounds(), b.imap.bounds())


def test_coverage_flight_takes_images_on_the_lanes_and_reports_them():
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(160, 120, 90.0)
    vehicle = FixedWing()
    plan = plan_coverage(t, cam, vehicle)
    imap = fv.InformationMap(t, cam)
    seen = []
    f = fly_coverage(plan, vehicle, imap, (0.0, 0.0), 60.0, on_image=lambda tt, n: seen.append((tt, n)))
    assert len(f.P) == len(seen) > 3 and imap.counts().max() >= 2   # the images went into the map
    assert [n for _, n in seen] == list(range(1, len(f.P) + 1))
    assert f.traj[-1][0] <= 60.0 + 1e-9
    agl = f.P[:, 2] - t.height_at(f.P[:, 0], f.P[:, 1])   # terrain following, slope-limited, tracked with lag
    assert 85.0 < agl.min() and agl.max() < 140.0


@pytest.mark.parametrize("res", [5.0, 10.0])
def test_coverage_flight_keeps_the_clearance_on_a_steep_face_at_the_clearance(res):
    """Lanes up and down the slope's 27° face at a height above ground equal to the
    clearance: the plan keeps the safety check's clearance and the flown altitude tracks
    the climbing plan (the climb rate fed forward), so the flight never goes below it."""
    t = fv.Terrain.synthetic("slope", resolution=res)
    cam = fv.Camera(160, 120, 90.0)
    vehicle = FixedWing()
    clearance = SafetyLimits().clearance_m
    plan = plan_coverage(t, cam, vehicle, CoverageConfig(agl_m=clearance, clearance_m=clearance))
    assert np.ptp(plan.z[plan.on_lane]) > 150.0          # the lanes do climb the face
    f = fly_coverage(plan, vehicle, fv.InformationMap(t, cam), (0.0, 0.0), 400.0)
    T = np.array(f.traj)
    assert np.min(T[:, 3] - t.height_at(T[:, 1], T[:, 2])) >= clearance
    d = np.hypot(plan.xy[:, None, 0] - T[None, :, 1], plan.xy[:, None, 1] - T[None, :, 2])
    idx = np.argmin(d, axis=0)
    lane = plan.on_lane[idx] & (d[idx, np.arange(len(T))] < 5.0)     # on a lane, near its line
    climbing = lane & (np.abs(T[:, 5]) > math.radians(5.0))
    assert climbing.sum() > 50
    assert np.max(np.abs(T[lane, 3] - plan.z[idx[lane]])) < 1.0     # tracks the plan's altitude, no climb lag


def test_coverage_flight_flies_a_loop_that_comes_back_to_its_start():
    """A transit that loops back through its own start (as an entry behind the aircraft
    does) is flown round, not skipped to where the path passes the start again."""
    from fisherview.planners.coverage import CoveragePlan
    vehicle = FixedWing()
    R = 1.2 * vehicle.min_turn_radius_m
    th = np.linspace(0.0, 2 * np.pi, int(2 * np.pi * R / 2.5) + 1)    # samples 2.5 m apart, as plans have
    loop = np.c_[R * np.sin(th), R - R * np.cos(th)]
    line = np.c_[np.arange(1, 400) * 1.5, np.zeros(399)]         # passes the start again, samples 1.5 m apart
    xy = np.r_[loop, line]
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    heading = np.r_[th, np.zeros(len(line))]
    on_lane = np.r_[np.zeros(len(loop), bool), np.ones(len(line), bool)]
    plan = CoveragePlan(xy, np.full(len(xy), 100.0), heading, on_lane, s, 50.0, 20.0, 0.0, 1)
    t = fv.Terrain.flat((-400, -400, 800, 400), 10.0)
    f = fly_coverage(plan, vehicle, fv.InformationMap(t, fv.Camera(160, 120, 90.0)), (0.0, 0.0), 60.0)
    T = np.array(f.traj)
    assert T[:, 2].max() > 1.8 * R                     # it went round the loop
    assert f.t.min() > 0.9 * 2 * np.pi * R / vehicle.airspeed_mps   # the lane's images come after it


CORE = ["config.py", "_config_base.py", "plausibility.py", "simulate.py", "camera.py", "vehicle.py", "safety.py"]


@pytest.mark.parametrize("name", CORE)
def test_core_modules_do_no_io(name):
    """No printing, no files, no io/jobs/cli imports in the pure core."""
    tree = ast.parse((SRC / name).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id not in ("print", "open", "input"), (name, node.func.id, node.lineno)
        if isinstance(node, ast.Attribute):
            assert node.attr not in ("write_text", "savefig", "savez", "write_bytes", "mkdir"), (name, node.attr)
        if isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            assert not mod.startswith(("io", "jobs", "cli", "viz", "report")), (name, mod)
            assert mod not in ("sys", "os", "tempfile", "shutil")
        if isinstance(node, ast.Import):
            assert not {a.name for a in node.names} & {"sys", "os", "tempfile", "shutil"}, name


@settings(max_examples=200, deadline=None)
@given(roll=st.floats(-3.1, 3.1), pitch=st.floats(-1.5, 1.5), yaw=st.floats(-3.1, 3.1))
def test_attitude_and_camera_rotation_are_inverse(roll, pitch, yaw):
    R = world_from_camera_from_attitude(roll, pitch, yaw)
    np.testing.assert_array_equal(R, world_from_body(roll, pitch, yaw) @ BODY_FROM_CAMERA)  # the one definition
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    back = attitude_from_world_from_camera(R)
    np.testing.assert_allclose(back, (roll, pitch, yaw), atol=1e-9)
    v = fv.Viewpoint.from_rpy((0, 0, 0), math.degrees(roll), math.degrees(pitch), math.degrees(yaw))
    np.testing.assert_allclose(v.rpy_deg(), np.degrees([roll, pitch, yaw]), atol=1e-7)


def test_every_seed_starts_from_its_own_place():
    """Seeds 0-3 start at the four corners (the rule before along-edge starts, so earlier
    tables reproduce); seed 4 no longer repeats seed 0, nor calibration seeds 100-104 the
    result seeds 0-4; the start lies on the ROI's edge, heading along it."""
    from fisherview.simulate import seed_start, start_state
    assert [seed_start(s) for s in range(4)] == [("sw", 0.0), ("se", 0.0), ("ne", 0.0), ("nw", 0.0)]
    starts = {seed_start(s) for s in list(range(5)) + list(range(100, 105))}
    assert len(starts) == 10
    assert all(0.0 <= f < 1.0 for _, f in starts)
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    x0, y0, x1, y1 = t.roi_bounds
    for corner, (ex, ey, psi) in {"sw": ((x0 + x1) / 2, y0, 0.0), "se": (x1, (y0 + y1) / 2, np.pi / 2),
                                  "ne": ((x0 + x1) / 2, y1, np.pi), "nw": (x0, (y0 + y1) / 2, -np.pi / 2)}.items():
        s = start_state(t, corner, 80.0, 0.5)
        assert np.allclose(s[[0, 1, 3]], (ex, ey, psi), atol=1e-9)
        assert abs(s[2] - (float(t.height_at(ex, ey)) + 80.0)) < 1e-9
    assert np.allclose(start_state(t, "sw", 80.0, 0.0), start_state(t, "sw", 80.0))
    with pytest.raises(fv.InputError, match="along the edge"):
        start_state(t, "sw", 80.0, 1.0)


def test_fair_protocol_seeds_fly_different_starts():
    from fisherview.jobs.experiment_job import presets
    from fisherview.jobs.fair_job import task_config
    p = presets()["quick"]["survey-fair"]
    a = task_config(p, "valley", None, 0, 0.5, 100.0, "active")
    b = task_config(p, "valley", None, 4, 0.5, 100.0, "active")
    c = task_config(p, "valley", None, 100, 0.5, 100.0, "active")
    assert (a.start.corner, a.start.along_edge) == ("sw", 0.0)
    assert b.start.corner == "sw" and b.start.along_edge > 0.0
    assert (c.start.corner, c.start.along_edge) not in {(a.start.corner, a.start.along_edge),
                                                          (b.start.corner, b.start.along_edge)}
