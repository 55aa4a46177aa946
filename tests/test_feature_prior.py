"""The planner's feature prior: each cell's information times the features the scene is
expected to yield there (``InformationMap(feature_weight=...)``, ``--feature-prior scene``)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview.config import InformationConfig
from fisherview.evaluation.render import shade_factor
import reference as ref
from conftest import hills_terrain, random_views

FAST = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _weight(terrain, seed):
    return np.random.default_rng(seed).uniform(0.05, 3.0, terrain.shape)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("criterion", ["E", "A"])
def test_weighted_information_gains_and_bounds_match_reference(seed, criterion, small_camera):
    terrain = hills_terrain(seed)
    base = random_views(terrain, 5, seed=seed)
    cands = random_views(terrain, 4, seed=seed + 10)
    fw = _weight(terrain, seed)
    imap = fv.InformationMap(terrain, small_camera, criterion=criterion, feature_weight=fw, density_range_m=90.0)
    imap.add(base)
    ref.assert_map_matches(imap, terrain, small_camera, base, cands, criterion, feature_weight=fw, density_range=90.0)


@FAST
@given(seed=st.integers(0, 500), scale=st.floats(0.05, 20.0))
def test_unit_weight_is_the_paper_and_a_constant_scales_the_information(seed, scale, small_camera):
    terrain = hills_terrain(seed % 7)
    views = random_views(terrain, 4, seed=seed)
    paper = fv.InformationMap(terrain, small_camera)
    paper.add(views)
    ones = fv.InformationMap(terrain, small_camera, feature_weight=np.ones(terrain.shape))
    ones.add(views)
    np.testing.assert_array_equal(ones.information(), paper.information())    # bit for bit
    np.testing.assert_array_equal(ones.bounds(), paper.bounds())
    const = fv.InformationMap(terrain, small_camera, feature_weight=np.full(terrain.shape, scale))
    const.add(views)
    np.testing.assert_allclose(const.information(), scale * paper.information(), rtol=1e-12,
                               atol=1e-15 * scale * np.abs(paper.information()).max())
    roi = terrain.roi_mask
    # more features never raise a bound, fewer never lower it
    assert (np.all(const.bounds()[roi] <= paper.bounds()[roi] + 1e-12) if scale >= 1
            else np.all(const.bounds()[roi] >= paper.bounds()[roi] - 1e-12))


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_bad_feature_weight_is_an_input_error(bad, small_camera):
    t = hills_terrain(0)
    fw = np.ones(t.shape)
    fw[np.argwhere(t.roi_mask)[0][0], np.argwhere(t.roi_mask)[0][1]] = bad
    with pytest.raises(fv.InputError):
        fv.InformationMap(t, small_camera, feature_weight=fw)
    with pytest.raises(fv.InputError):
        fv.InformationMap(t, small_camera, feature_weight=np.ones((3, 3)))
    with pytest.raises(fv.InputError):
        InformationConfig(feature_prior="orthophoto").validate()


def test_scene_prior_follows_the_sun_on_the_planning_dem():
    """On a built-in terrain the prior is the built-in texture's shading response on the
    planning DEM's own slopes: lower on the slopes turned from the sun."""
    from fisherview.jobs.common import feature_prior_weight
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    assert feature_prior_weight({"terrain": "valley", "information": {}}, t) is None
    w = feature_prior_weight({"terrain": "valley", "information": {"feature_prior": "scene"}}, t)
    assert w.shape == t.shape
    roi = t.roi_mask
    assert np.all((w[roi] >= 0.02) & (w[roi] <= 5.0))
    s = shade_factor(t.normals[roi])
    dark, bright = s < np.quantile(s, 0.2), s > np.quantile(s, 0.8)
    assert np.median(w[roi][dark]) < 0.5 * np.median(w[roi][bright])
    assert np.corrcoef(s, np.log(w[roi]))[0, 1] > 0.8


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=900)


def test_survey_with_the_scene_prior_keeps_its_weight_and_reports_the_same_bound(tmp_path):
    small = ["--terrain", "valley", "--resolution", "10", "--width", "360", "--height", "270",
             "--eval-resolution", "4", "--quiet", "--duration", "60", "--depth", "2"]
    out = tmp_path / "a"
    p = _cli("survey", "--planner", "active", "--feature-prior", "scene", *small, "--out", out)
    assert p.returncode == 0, p.stderr
    w = np.load(out / "feature_weight.npy")
    cfg = (out / "config.yaml").read_text()
    assert "feature_prior: scene" in cfg
    s = json.loads((out / "summary.json").read_text())
    assert s["clearance_violations"] == 0
    # the run's map, rebuilt from its folder, is the planner's: the final uncertainty matches
    from fisherview.io.runs import read_config, run_information_map
    from fisherview.jobs.evaluate_job import load_views
    from fisherview.scenario import camera_from_config, terrain_from_spec
    c = read_config(out)
    t = terrain_from_spec(c["terrain"], c["resolution"], c.get("roi"), c.get("terrain_seed", 0), c.get("origin"))
    assert w.shape == t.shape
    imap = run_information_map(out, c, t, camera_from_config(c["camera"]))
    imap.add(load_views(out))
    assert imap.uncertainty() == pytest.approx(s["final_uncertainty_m"], rel=1e-12)
    # a bad prior name: one error line, exit 2, nothing written
    q = _cli("survey", "--planner", "active", "--feature-prior", "ortho", *small, "--out", tmp_path / "b")
    assert q.returncode == 2 and "error:" in q.stderr and not (tmp_path / "b" / "config.yaml").exists()
