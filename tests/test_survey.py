"""Fixed-wing survey: vehicle, Dubins turns, safety invariants, planners, survey CLI."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview.errors import InputError
from fisherview.planners.active import ActivePlanner, ActivePlannerConfig
from fisherview.planners.coverage import dubins_path, plan_coverage
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.utilities import make_utility
from fisherview.vehicle import FixedWing, Maneuver, maneuver_set, propagate, sample_segment

SLOW = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def test_vehicle_validation_and_bank():
    v = FixedWing()
    assert v.max_turn_rate == pytest.approx(0.25)
    assert math.degrees(abs(v.bank_rad(v.max_turn_rate))) == pytest.approx(20.9, abs=0.1)
    with pytest.raises(InputError, match="below what"):
        FixedWing(min_turn_radius_m=20.0)
    with pytest.raises(InputError):
        FixedWing(airspeed_mps=0.0)
    with pytest.raises(InputError):
        FixedWing(climb_rates_mps=(-20.0, 0.0, 20.0))
    assert len(maneuver_set(v, "9")) == 9 and len(maneuver_set(v, "7")) == 7
    fifteen = maneuver_set(v, "15")      # the 9 set plus turns at twice the minimum radius
    assert len(fifteen) == 15 and {(m.omega, m.climb) for m in maneuver_set(v, "9")} <= {(m.omega, m.climb) for m in fifteen}
    assert sorted({round(abs(m.omega) / v.max_turn_rate, 9) for m in fifteen}) == [0.0, 0.5, 1.0]
    for kind in ("9", "15", "7", "5"):  # mirror-symmetric sets
        ms = {(round(m.omega, 9), m.climb) for m in maneuver_set(v, kind)}
        assert ms == {(round(-o, 9), c) for o, c in ms}


def test_primitives_are_dubins_airplane_arcs():
    v = FixedWing()
    s = propagate((0.0, 0.0, 100.0, 0.0), Maneuver(v.max_turn_rate, 3.0), v, [0.0, 2 * math.pi / 0.25])
    np.testing.assert_allclose(s[1, :2], [0, 0], atol=1e-9)          # a full circle closes
    assert s[1, 2] == pytest.approx(100 + 3 * 2 * math.pi / 0.25)
    path = sample_segment(0, 0, 0, 0.3, v.max_turn_rate, 0.0, 15.0, 0, 0, 10.0, 2.5)
    r = np.hypot(path[:, 0] - path[0, 0] + 60 * math.sin(0.3), path[:, 1] - path[0, 1] - 60 * math.cos(0.3))
    np.testing.assert_allclose(r, 60.0, atol=1e-9)                     # on the 60 m circle
    assert np.max(np.hypot(*np.diff(path[:, :2], axis=0).T)) <= 2.5 + 1e-9


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-300, 300), y=st.floats(-300, 300), a=st.floats(-math.pi, math.pi), b=st.floats(-math.pi, math.pi))
def test_dubins_paths_reach_the_goal_with_bounded_curvature(x, y, a, b):
    p = dubins_path((0.0, 0.0, a), (x, y, b), 60.0, 2.0)
    np.testing.assert_allclose(p[-1, :2], [x, y], atol=1e-5)
    assert abs(math.remainder(p[-1, 2] - b, 2 * math.pi)) < 1e-5
    steps = np.hypot(*np.diff(p[:, :2], axis=0).T)
    dth = np.abs(np.remainder(np.diff(p[:, 2]) + math.pi, 2 * math.pi) - math.pi)
    ok = steps > 1e-9
    # turning by dθ on a circle of radius >= R gives a chord of at least 2 R sin(dθ / 2)
    assert np.all(dth[ok] <= 2 * np.arcsin(np.minimum(steps[ok] / 120.0, 1)) + 1e-6)


def rough_terrain(seed, res=10.0, n=90):
    """Hills, a cliff and a narrow valley, with NaN-free elevations."""
    rng = np.random.default_rng(seed)
    y, x = (np.mgrid[0:n, 0:n] + 0.5) * res
    h = 1000 + 80 * np.sin(x / 170 + rng.uniform(0, 6)) * np.cos(y / 210 + rng.uniform(0, 6))
    h += np.where(x > rng.uniform(300, 600), rng.uniform(50, 150), 0.0)            # a cliff
    cx = rng.uniform(200, 700)
    h -= 120 * np.exp(-((x - cx) / 25) ** 2)                                        # a narrow valley
    h += rng.uniform(-3, 3, h.shape)
    roi = np.zeros((n, n), bool)
    roi[30:60, 30:60] = True
    return fv.Terrain(h, res, 0.0, 0.0, roi)


@SLOW
@given(seed=st.integers(0, 10_000), wind=st.floats(0, 5), wdir=st.floats(0, 360), corner=st.sampled_from(range(4)))
def test_active_flights_keep_clearance_and_geofence(seed, wind, wdir, corner):
    t = rough_terrain(seed)
    cam = fv.Camera(160, 120, 90.0)
    limits = SafetyLimits(clearance_m=30.0, max_agl_m=400.0, geofence_margin_m=250.0)
    safety = SafetyChecker(t, limits)
    imap = fv.InformationMap(t, cam)
    to = math.radians(wdir + 180)
    w = (wind * math.sin(to), wind * math.cos(to))
    planner = ActivePlanner(make_utility("fisher", imap), FixedWing(), safety,
                            ActivePlannerConfig(depth=2, maneuvers="9"), w)
    x0, y0, x1, y1 = t.roi_bounds
    cx, cy = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)][corner]
    state = np.array([cx, cy, float(t.height_at(cx, cy)) + 100.0, [0, 1.57, 3.14, -1.57][corner]])
    # the guarantee starts from a safe state (the survey refuses any other start)
    assume(planner.loiter_is_safe(state))
    for _ in range(8):
        plan = planner.plan(state)
        assert plan.maneuvers, "the planner must always return a segment"
        m = plan.maneuvers[0]
        path = sample_segment(*state, m.omega, m.climb, 15.0, w[0], w[1], 10.0, 1.0)
        clear = path[:, 2] - t.height_at(path[:, 0], path[:, 1])
        assert np.all(clear >= 30.0), (plan.mode, clear.min())
        j, i = t.cell_index(path[:, 0], path[:, 1])
        assert np.all(j >= 0) and np.all(safety.fence[j, i])
        assert plan.mode in ("plan", "previous", "loiter")
        from fisherview.vehicle import sample_poses
        P, R, _ = sample_poses(state, m, FixedWing(), planner.view_times, w)
        planner.commit(P, R)
        state = path[-1].copy()


def test_safety_checker_is_conservative():
    t = rough_terrain(3)
    s = SafetyChecker(t, SafetyLimits(30.0, 1000.0, 1000.0))
    rng = np.random.default_rng(0)
    for _ in range(300):
        x, y = rng.uniform(100, 800, 2)
        z = float(t.height_at(x, y)) + rng.uniform(20, 60)
        path = sample_segment(x, y, z, rng.uniform(-3, 3), rng.choice([-0.25, 0, 0.25]), rng.choice([-3, 0, 3]),
                              15.0, 0, 0, 10.0, s.step_m)
        ok, _ = s.path_ok(path[:, :3])
        if ok:
            # resample the same primitive 20x more densely: the true clearance holds everywhere
            m_om = np.median(np.diff(path[:, 3])) / (10.0 / (len(path) - 1))
            m_cl = (path[-1, 2] - path[0, 2]) / 10.0
            dense = sample_segment(x, y, z, path[0, 3], m_om, m_cl, 15.0, 0, 0, 10.0, s.step_m / 20)
            c = dense[:, 2] - t.height_at(dense[:, 0], dense[:, 1])
            assert c.min() >= 30.0


@pytest.mark.parametrize("completeness_m,weighted", [(None, False), (0.5, False), (0.5, True)])
def test_tree_gains_equal_naive_per_sequence_scoring(completeness_m, weighted):
    """Also with a feature weight per cell (the planner's feature prior)."""
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(360, 270, 90.0)
    fw = np.random.default_rng(3).uniform(0.05, 3.0, t.shape) if weighted else None
    imap = fv.InformationMap(t, cam, completeness_m=completeness_m, feature_weight=fw)
    pl = ActivePlanner(make_utility("fisher", imap), FixedWing(), SafetyChecker(t, SafetyLimits()),
                       ActivePlannerConfig(depth=3, maneuvers="5"))
    x0, y0, x1, y1 = t.roi_bounds
    st_ = np.array([x0 + 100, y0 + 100, float(t.height_at(x0 + 100, y0 + 100)) + 100, 0.5])
    imap.add([fv.Viewpoint.nadir((x0 + 150, y0 + 150, st_[2]))])
    SP, SR, feas, ends, worst, safe = pl.tree(st_)
    for _ in range(3):  # repeated calls reuse the working copies and stamps
        fast = pl.leaf_gains(SP, SR, feas)
    slow = pl.leaf_gains_naive(SP, SR, feas)
    ok = np.isfinite(slow)
    assert ok.sum() > 20
    np.testing.assert_array_equal(np.isfinite(fast), ok)
    np.testing.assert_allclose(fast[ok], slow[ok], rtol=1e-9, atol=1e-15)
    # the working copies are restored exactly
    work = pl.utility._work
    for t in range(work.F.shape[0]):
        np.testing.assert_array_equal(work.F[t], imap.state.info)
        np.testing.assert_array_equal(work.b[t], imap.state.bcache)


@pytest.mark.parametrize("depth", [1, 2, 3])
def test_tree_gains_do_not_depend_on_how_units_are_shared_out(depth):
    """Any assignment of (root, child) units to threads gives the same leaf gains, and
    the balancer gives every unit a valid thread."""
    from fisherview import kernels as K
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    imap = fv.InformationMap(t, fv.Camera(360, 270, 90.0))
    pl = ActivePlanner(make_utility("fisher", imap), FixedWing(), SafetyChecker(t, SafetyLimits()),
                       ActivePlannerConfig(depth=depth, maneuvers="5"))
    x0, y0, x1, y1 = t.roi_bounds
    st_ = np.array([x0 + 120, y0 + 90, float(t.height_at(x0 + 120, y0 + 90)) + 100, 0.3])
    imap.add([fv.Viewpoint.nadir((x0 + 150, y0 + 150, st_[2])), fv.Viewpoint.nadir((x0 + 190, y0 + 150, st_[2]))])
    SP, SR, feas, ends, worst, safe = pl.tree(st_)
    want = pl.leaf_gains(SP, SR, feas)
    boxes = K.segment_boxes(imap.scene, imap.params, SP, SR, feas)
    T = pl.utility._work.F.shape[0]
    units = K.balance_units(boxes, 5, depth, T)
    assert len(units) == (5 if depth == 1 else 25) and units.min() >= 0 and units.max() < T
    w = pl.utility._work
    for assign in (np.zeros_like(units) + (T - 1), (np.arange(len(units)) * 7) % T, units[::-1].copy()):
        got = K.tree_gains(imap.scene, imap.params, SP, SR, feas, 5, depth, w, assign)
        np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
        ok = np.isfinite(want)
        np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12, atol=1e-15)


def test_unit_balancer_evens_out_loads():
    from fisherview import kernels as K
    rng = np.random.default_rng(0)
    M, D, T = 7, 3, 2
    cost = rng.integers(0, 1000, sum(M ** (l + 1) for l in range(D)))
    units = K.balance_units(cost, M, D, T)
    off1, off2 = M, M + M * M
    load = np.zeros(T)
    for t in range(T):
        mine = np.flatnonzero(units == t)
        load[t] += sum(cost[r] for r in set(mine // M))
        load[t] += cost[off1 + mine].sum() + sum(cost[off2 + u * M: off2 + (u + 1) * M].sum() for u in mine)
    assert load.max() / load.mean() < 1.05


def test_coverage_plan_spacing_and_height():
    t = fv.Terrain.synthetic("valley", resolution=5.0)
    plan = plan_coverage(t, fv.PAPER_CAMERA, FixedWing())
    assert plan.lane_spacing_m == pytest.approx(50.0) and plan.trigger_spacing_m == pytest.approx(30.0)
    agl = plan.z - t.height_at(plan.xy[:, 0], plan.xy[:, 1])
    assert agl.min() >= 100.0 - 1e-6
    slope = np.abs(np.diff(plan.z)) / np.maximum(np.diff(plan.s), 1e-9)
    assert slope.max() <= 3.0 / 15.0 + 1e-9
    assert plan.n_lanes == math.ceil(382 / 50) or plan.n_lanes == math.ceil(412 / 50)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=900)


SMALL = ["--terrain", "valley", "--resolution", "10", "--width", "360", "--height", "270", "--eval-resolution", "4",
         "--quiet"]


@pytest.mark.parametrize("planner", ["active", "coverage"])
def test_survey_cli_outputs_and_determinism(tmp_path, planner):
    args = ["survey", "--planner", planner, "--duration", "60", "--depth", "2", *SMALL]
    a = run_cli(*args, "--out", tmp_path / "a")
    assert a.returncode == 0, a.stderr
    b = run_cli(*args, "--out", tmp_path / "b")
    assert b.returncode == 0, b.stderr
    for f in ("views.csv", "trajectory.csv", "progress.csv", "config.yaml", "summary.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    head = (tmp_path / "a" / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert head == ["t", "x", "y", "z", "roll", "pitch", "yaw", "agl"]
    vh = (tmp_path / "a" / "views.csv").read_text().splitlines()[0].split(",")
    assert vh[:9] == ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "agl"]
    ph = (tmp_path / "a" / "progress.csv").read_text().splitlines()[0].split(",")
    for c in ("time", "n_images", "uncertainty", "observed", "precision", "completeness"):
        assert c in ph
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["clearance_violations"] == 0 and s["min_clearance_m"] >= 30
    for png in ("map.png", "progress.png"):
        assert (tmp_path / "a" / png).stat().st_size > 1000


@pytest.mark.parametrize("args,words", [
    (["--turn-radius", "20"], "below what"),
    (["--airspeed", "0"], "airspeed"),
    (["--planner", "zigzag"], "unknown planner"),
    (["--wind", "fast"], "--wind"),
    (["--clearance", "-5"], "clearance"),
    (["--duration", "0"], "duration"),
])
def test_survey_bad_input(tmp_path, args, words):
    p = run_cli("survey", *SMALL, "--out", tmp_path / "r", *args)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and words in lines[0], p.stderr
    assert not (tmp_path / "r" / "views.csv").exists()


def test_sigterm_then_rerun_resumes_to_the_same_result(tmp_path):
    import signal
    import time
    args = ["survey", "--planner", "active", "--duration", "120", "--depth", "2", *SMALL, "--complete-fraction", "2"]
    ref_run = run_cli(*args, "--out", tmp_path / "ref")
    assert ref_run.returncode == 0, ref_run.stderr
    out = tmp_path / "int"
    proc = subprocess.Popen([sys.executable, "-m", "fisherview.cli", *args, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ck = out / "checkpoint.npz"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if ck.is_file():
            import numpy as _np
            try:
                if int(_np.load(ck)["cyc"]) >= 4:
                    break
            except Exception:
                pass
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be interrupted"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and err.strip().startswith("error: interrupted"), (proc.returncode, err[-2000:])
    assert not (out / "views.csv").exists() and ck.is_file()
    leftovers = [p.name for p in out.iterdir() if p.name.startswith(".tmp-")]
    assert not leftovers
    again = run_cli(*args, "--out", out)
    assert again.returncode == 0, again.stderr
    assert "resuming the interrupted flight at cycle" in again.stderr
    for f in ("views.csv", "trajectory.csv", "progress.csv", "summary.json"):
        assert (out / f).read_bytes() == (tmp_path / "ref" / f).read_bytes(), f
    assert not ck.exists()


def test_survey_warns_on_stderr_when_the_flight_broke_the_clearance(tmp_path, monkeypatch, capsys):
    """The summary's violations are not left to be noticed in a number: one warning line."""
    import fisherview.jobs.survey_job as sj
    from fisherview.cli import main

    def fake_run(cfg, out, overwrite=False, show_progress=True):
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(
            {"n_images": 3, "flight_time_s": 60.0, "min_clearance_m": 27.5, "clearance_violations": 4}))
        return out
    monkeypatch.setattr(sj, "run_survey", fake_run)
    assert main(["survey", "--planner", "coverage", *SMALL, "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning:") and "below the terrain clearance 30 m" in err[0]
    assert "4 trajectory samples, lowest 27.5 m" in err[0]
    fake_ok = {"n_images": 3, "flight_time_s": 60.0, "min_clearance_m": 35.0, "clearance_violations": 0}
    monkeypatch.setattr(sj, "run_survey", lambda cfg, out, *a, **k: (out.mkdir(parents=True, exist_ok=True),
                                                                     (out / "summary.json").write_text(json.dumps(fake_ok)),
                                                                     out)[2])
    assert main(["survey", "--planner", "coverage", *SMALL, "--out", str(tmp_path / "q")]) == 0
    assert "warning" not in capsys.readouterr().err
