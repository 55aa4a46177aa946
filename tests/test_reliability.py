"""Cross-cutting reliability: bad input everywhere, no NaN/inf leaks, determinism."""

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview.utilities import UTILITIES, make_utility
from conftest import dem, hills_terrain

SMALL = ["--terrain", "valley", "--resolution", "10", "--width", "360", "--height", "270", "--eval-resolution", "4",
         "--quiet", "--evaluator", "none"]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=900)


def one_error(p):
    lines = p.stderr.strip().splitlines()
    return p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in p.stderr


@pytest.mark.parametrize("cmd", ["nbv", "survey"])
def test_unwritable_or_impossible_output_folder(tmp_path, cmd):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    extra = ["--select", "3", "--candidates", "5"] if cmd == "nbv" else ["--duration", "20", "--depth", "1"]
    p = run_cli(cmd, *SMALL, *extra, "--out", blocker / "run")
    assert one_error(p), p.stderr
    p = run_cli(cmd, *SMALL, *extra, "--out", blocker)
    assert one_error(p) and "not a folder" in p.stderr, p.stderr


@pytest.mark.parametrize("args,words", [
    (["--resolution", "0"], "resolution"),
    (["--resolution", "-3"], "resolution"),
    (["--resolution", "5000"], "resolution"),
    (["--width", "0"], "pixel"),
    (["--hfov", "180"], "field of view"),
    (["--hfov", "0"], "field of view"),
    (["--sigma-px", "0"], "sigma_px"),
    (["--camera", "nope"], "unknown camera preset"),
    (["--terrain", "/nonexistent/dem.tif"], "not found"),
])
def test_bad_scenarios_for_every_planning_command(tmp_path, args, words):
    for cmd, extra in (("nbv", ["--select", "3", "--candidates", "5"]), ("survey", ["--duration", "20"])):
        p = run_cli(cmd, *SMALL, *extra, *args, "--out", tmp_path / cmd)
        assert one_error(p) and words in p.stderr, (cmd, p.stderr)
        assert not (tmp_path / cmd / "views.csv").exists()


def test_survey_on_a_real_dem_keeps_clearance(tmp_path):
    p = run_cli("survey", "--terrain", dem("sertig.tif"), "--resolution", "10", "--width", "360", "--height", "270",
                "--duration", "60", "--depth", "2", "--eval-resolution", "5", "--quiet", "--out", tmp_path / "s")
    assert p.returncode == 0, p.stderr
    import json
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert s["clearance_violations"] == 0 and s["min_clearance_m"] >= 30


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), dz=st.floats(-80, 400), tilt=st.floats(0, 180), yaw=st.floats(-180, 180),
       dx=st.floats(-300, 300))
def test_no_nan_or_inf_in_any_utility(seed, dz, tilt, yaw, dx):
    """Views in or under the terrain, looking at the sky, far outside the map, grazing."""
    t = hills_terrain(seed % 4, nan_cells=3)
    cam = fv.Camera(80, 60, 100.0)
    cx, cy = t.centers_x[t.shape[1] // 2] + dx, t.centers_y[t.shape[0] // 2]
    base = float(np.nanmax(t.elevation))
    views = [fv.Viewpoint.from_rpy((cx, cy, base + dz), 0.0, tilt - 90.0, yaw),
             fv.Viewpoint.from_rpy((cx + 3, cy - 2, base + dz), tilt, 0.0, yaw),
             fv.Viewpoint.nadir((cx, cy, base + dz)), fv.Viewpoint.nadir((cx, cy, base + dz))]
    for name in UTILITIES:
        imap = fv.InformationMap(t, cam)
        u = make_utility(name, imap, seed)
        obs = u.observe(views)
        g = u.gains(obs)
        assert np.all(np.isfinite(g)), name
        u.commit(obs, [0, 1, 2, 3])
        assert np.all(np.isfinite(u.gains(obs))), name
        assert np.all(np.isfinite(u.gains_sets(obs, np.array([0, 2, 4])))), name
        b = imap.bounds()[t.roi_mask]
        assert np.all(np.isfinite(b)) and np.all((b > 0) & (b <= 1.0)), name
        assert math.isfinite(imap.uncertainty())


def test_near_singular_information_gives_finite_bounds():
    from fisherview import kernels as K
    rng = np.random.default_rng(0)
    for _ in range(2000):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        v = u + rng.normal(size=3) * 10 ** rng.uniform(-12, -2)  # nearly parallel bearings
        v /= np.linalg.norm(v)
        F = 1e4 * (2 * np.eye(3) - np.outer(u, u) - np.outer(v, v))
        for crit in range(4):
            b = K.bound_from_info(F[0, 0], F[0, 1], F[0, 2], F[1, 1], F[1, 2], F[2, 2], crit, 1.0)
            assert math.isfinite(b) and 0 < b <= 1.0
        z = K.bound_from_info(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 1.0)
        assert z == 1.0
