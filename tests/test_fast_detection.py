"""The fast evaluator's detection: the measured feature density of a scene, COLMAP's cap
on features per image, and the scene texture's cache."""

import json
import math

import numpy as np
import pytest

import fisherview as fv
from fisherview.errors import InputError
from fisherview.evaluation import FastEvaluator, FastEvaluatorConfig
from fisherview.evaluation.render import Orthophoto, rendering_available
from fisherview.evaluation.fast import builtin_density
from fisherview.evaluation.texture import FeatureDensity, measure_feature_density

RICH = FeatureDensity((0.05, 0.1, 0.2, 0.4), (1000.0, 3000.0, 6000.0, 8000.0), "test")


def _nadir(t, heights):
    views = [fv.Viewpoint.nadir((0.0, 0.0, h), 0) for h in heights]
    return np.stack([v.position for v in views]), np.stack([v.world_from_camera for v in views])


def _slow_counts(ev, P, R):
    """The features per view the obvious way: every z-buffer pixel, np.interp in log-log."""
    depth = ev._render(P, R)
    scale = ev.config.depth_buffer_scale
    lfp = np.log(np.asarray(ev.texture.footprint_m))
    lk = np.log(np.asarray(ev.texture.features_per_mpx) * 1e-6)
    out = []
    for k in range(len(P)):
        d = depth[k].astype(float).ravel()
        d = d[np.isfinite(d) & (d > 0)]
        per_px = np.exp(np.interp(np.log(d / ev.camera.focal_px), lfp, lk))
        out.append(per_px.sum() / scale ** 2)
    return np.array(out)


def test_view_feature_counts_match_the_slow_reference():
    t = fv.Terrain.synthetic("valley", resolution=4.0)
    cam = fv.Camera(720, 540, 90.0)
    ev = FastEvaluator(t, cam, FastEvaluatorConfig(landmarks_per_cell=1), RICH)
    x0, y0, x1, y1 = t.roi_bounds
    views = [fv.Viewpoint.from_rpy((x, y, float(t.height_at(x, y)) + h), r, p, yaw)
             for x, y, h, r, p, yaw in [(x0 + 100, y0 + 100, 60, 0, 0, 0), ((x0 + x1) / 2, (y0 + y1) / 2, 150, 10, 20, 45),
                                        (x1 - 80, y1 - 80, 300, -25, 5, 200)]]
    P = np.stack([v.position for v in views])
    R = np.stack([v.world_from_camera for v in views])
    fast = ev.view_features(P, R)
    np.testing.assert_allclose(fast, _slow_counts(ev, P, R), rtol=1e-9)
    # a flat nadir view sees W x H pixels at one footprint: the measured rate times the pixels
    flat = fv.Terrain.flat((-400, -400, 400, 400), 2.0)
    e2 = FastEvaluator(flat, cam, FastEvaluatorConfig(landmarks_per_cell=1), RICH)
    P2, R2 = _nadir(flat, [36.0])   # footprint 36 / 360 = 0.1 m: 3000 per megapixel
    assert e2.view_features(P2, R2)[0] == pytest.approx(3000.0 * 720 * 540 / 1e6, rel=0.02)


def test_the_cap_on_features_per_image_thins_detection_proportionally():
    flat = fv.Terrain.flat((-250, -250, 250, 250), 1.0)
    cam = fv.Camera(720, 540, 90.0)
    base = dict(landmarks_per_cell=2, detection_factor=1.0, repeatability=1.0)
    P, R = _nadir(flat, [72.0, 72.0])
    P[1, 0] += 10.0
    free = FastEvaluator(flat, cam, FastEvaluatorConfig(max_features_per_image=1e12, **base), RICH)
    n_view = free.view_features(P, R)
    X_free = free.reconstruct(P, R)[0]
    capped = free.with_config(FastEvaluatorConfig(max_features_per_image=float(n_view.max()) / 4, **base))
    X_cap = capped.reconstruct(P, R)[0]
    a, b = np.isfinite(X_free[:, 0]).sum(), np.isfinite(X_cap[:, 0]).sum()
    assert a > 2000
    # a landmark needs both views: each keeps about a quarter, the same quarter (scale ranks)
    assert 0.18 * a < b < 0.32 * a
    # the features a capped view keeps are those of the larger scales: a subset
    assert np.all(np.isfinite(X_free[np.isfinite(X_cap[:, 0]), 0]))
    # a cap above what the views find changes nothing
    same = free.with_config(FastEvaluatorConfig(max_features_per_image=float(n_view.max()) * 1.01, **base))
    np.testing.assert_array_equal(same.reconstruct(P, R)[0], X_free)


def test_a_richer_texture_reconstructs_more():
    flat = fv.Terrain.flat((-250, -250, 250, 250), 1.0)
    cam = fv.Camera(720, 540, 90.0)
    P, R = _nadir(flat, [100.0, 100.0])
    P[1, 0] += 15.0
    poor = FeatureDensity(RICH.footprint_m, tuple(v / 4 for v in RICH.features_per_mpx), "poor")
    cfg = FastEvaluatorConfig(landmarks_per_cell=2, detection_factor=1.0, repeatability=1.0)
    n_rich = np.isfinite(FastEvaluator(flat, cam, cfg, RICH).reconstruct(P, R)[0][:, 0]).sum()
    n_poor = np.isfinite(FastEvaluator(flat, cam, cfg, poor).reconstruct(P, R)[0][:, 0]).sum()
    assert n_poor < 0.35 * n_rich


def test_feature_density_bad_input_is_an_input_error():
    for bad in (((0.1,), (100.0,)), ((0.2, 0.1), (1.0, 2.0)), ((0.1, 0.2), (1.0, -2.0)), ((0.1, math.nan), (1, 2))):
        with pytest.raises(InputError):
            FeatureDensity(bad[0], bad[1], "bad").validate()
    with pytest.raises(InputError):
        FeatureDensity.from_dict({"footprint_m": [0.1]}, "x")
    d = builtin_density()
    assert FeatureDensity.from_dict(d.to_dict()).features_per_mpx == pytest.approx(d.features_per_mpx, abs=0.1)
    # the built-in texture: more features per pixel at coarser footprints (the 1/f-like
    # texture's contrast grows with wavelength), far fewer per m² of ground
    k = np.asarray(d.features_per_mpx)
    fp = np.asarray(d.footprint_m)
    assert np.all(np.diff(k) > 0) and np.all(np.diff(k * 1e-6 / fp ** 2) < 0)


@pytest.mark.skipif(not rendering_available()[0], reason="needs the EGL renderer")
def test_a_dark_orthophoto_has_no_features_a_bright_one_and_the_builtin_texture_thousands():
    """The detail layer multiplies the orthophoto's colour: on a dark one its contrast is
    under SIFT's threshold (what makes the Sertig orthophoto poor in features)."""
    t = fv.Terrain.flat((-200, -200, 200, 200), 1.0)
    fps = (0.07, 0.28)

    def density(v):
        o = None if v is None else Orthophoto(np.full((400, 400, 3), v, np.uint8), t.bounds, 1.0)
        return np.asarray(measure_feature_density(t, o, n_positions=1, footprints_m=fps).features_per_mpx)
    assert density(15).max() < 50
    assert density(200).min() > 5000
    assert density(None).min() > 500


def test_a_dems_texture_is_measured_once_and_kept(tmp_path, monkeypatch):
    from fisherview.jobs import common
    from fisherview.evaluation import texture
    calls = []

    def fake(truth, ortho, **kw):
        calls.append(1)
        return FeatureDensity((0.1, 0.2), (123.0, 456.0), kw.get("source", "fake"))
    monkeypatch.setattr(texture, "measure_feature_density", fake)
    monkeypatch.setattr(common, "ortho_for", lambda cfg, truth: Orthophoto(np.zeros((4, 4, 3), np.uint8),
                                                                         truth.bounds, 1.0))
    monkeypatch.setattr("fisherview.evaluation.render.rendering_available", lambda: (True, ""))
    monkeypatch.setenv("FISHERVIEW_CACHE_DIR", str(tmp_path))
    t = fv.Terrain.flat((-50, -50, 50, 50), 5.0)
    cfg = {"terrain": "x.tif"}
    a = common.scene_texture(cfg, t)
    b = common.scene_texture(cfg, t)
    assert calls == [1] and a.features_per_mpx == b.features_per_mpx == (123.0, 456.0)
    kept = list((tmp_path / "texture").glob("*.json"))
    assert len(kept) == 1 and json.loads(kept[0].read_text())["features_per_mpx"] == [123.0, 456.0]
    # a damaged entry is measured again
    kept[0].write_text("{not json")
    common.scene_texture(cfg, t)
    assert calls == [1, 1]
    # built-in terrains: the stored built-in curve and the truth's shading map, nothing measured
    monkeypatch.setattr(common, "ortho_for", lambda cfg, truth: None)
    b = common.scene_texture({"terrain": "valley"}, t)
    assert b.features_per_mpx == builtin_density().features_per_mpx and calls == [1, 1]
    np.testing.assert_array_equal(b.fmap.weight, builtin_density(t).fmap.weight)


def test_feature_map_lookup_and_round_trip():
    from fisherview.evaluation.texture import FeatureMap
    w = np.array([[0.5, 2.0, 1.0], [0.1, 1.0, 3.0]])
    m = FeatureMap(100.0, 200.0, 10.0, w)
    np.testing.assert_array_equal(m.at([105, 115, 125, 105, 125, 99, 135], [205, 205, 205, 215, 219, 205, 205]),
                                  [0.5, 2.0, 1.0, 0.1, 3.0, 1.0, 1.0])
    d = FeatureDensity(RICH.footprint_m, RICH.features_per_mpx, "with a map", m)
    back = FeatureDensity.from_dict(json.loads(json.dumps(d.to_dict())))
    np.testing.assert_array_equal(back.fmap.weight, w)
    bad = d.to_dict()
    bad["map"]["weight"] = [[1.0, -1.0]]
    with pytest.raises(InputError):
        FeatureDensity.from_dict(bad)


def test_the_map_thins_detection_where_the_scene_has_fewer_features():
    from fisherview.evaluation.texture import FeatureMap
    flat = fv.Terrain.flat((-250, -250, 250, 250), 1.0)
    cam = fv.Camera(720, 540, 90.0)
    P, R = _nadir(flat, [100.0, 100.0])
    P[1, 1] += 15.0
    w = np.where(np.arange(50)[None, :] < 25, 0.25, 1.75) * np.ones((50, 1))   # west / east of x = 0
    mapped = FeatureDensity(RICH.footprint_m, RICH.features_per_mpx, "mapped", FeatureMap(-250.0, -250.0, 10.0, w))
    ev = FastEvaluator(flat, cam, FastEvaluatorConfig(landmarks_per_cell=2, detection_factor=1.0, repeatability=1.0),
                       mapped)
    ok = np.isfinite(ev.reconstruct(P, R)[0][:, 0])
    x = ev.landmarks[:, 0]
    west, east = ok[(x < -5) & (x > -60)].mean(), ok[(x > 5) & (x < 60)].mean()
    # sparse regime: the chance of detection is proportional to the weight, the same
    # landmarks in both views (scale ranks)
    assert east > 0.01 and 0.08 < west / east < 0.22


@pytest.mark.skipif(not rendering_available()[0], reason="needs the EGL renderer")
def test_the_measured_map_finds_the_dark_half_of_an_orthophoto():
    from fisherview.evaluation.texture import measure_feature_map
    t = fv.Terrain.flat((-100, -80, 100, 80), 1.0)
    rgb = np.full((160, 200, 3), 200, np.uint8)
    rgb[:, :100] = 25                      # the west half dark (columns = x)
    m = measure_feature_map(t, Orthophoto(rgb, t.bounds, 1.0))
    cx = m.x0 + (np.arange(m.weight.shape[1]) + 0.5) * m.cell_m
    west, east = m.weight[:, cx < -20], m.weight[:, cx > 20]
    assert np.median(west) < 0.2 * np.median(east)
    assert 1.2 < np.median(east) < 2.5          # mean 1 over the ROI: the bright half about 2


def test_repeatability_keeps_features_per_view_and_shortens_tracks():
    """Each (landmark, view) is re-detected with probability r at a density 1 / r higher:
    a pair of views shares r as many landmarks; ten overlapping views make about 1 / r as
    many distinct points (each landmark needs two of its ten chances)."""
    flat = fv.Terrain.flat((-250, -250, 250, 250), 1.0)
    cam = fv.Camera(720, 540, 90.0)

    def points(n_views, r):
        P, R = _nadir(flat, [100.0] * n_views)
        P[:, 1] += np.linspace(0.0, 20.0, n_views)
        cfg = FastEvaluatorConfig(landmarks_per_cell=2, detection_factor=1.0, repeatability=r,
                                  max_features_per_image=1e12)
        X = FastEvaluator(flat, cam, cfg, RICH).reconstruct(P, R)[0]
        return np.isfinite(X[:, 0]).sum()
    assert 0.4 < points(2, 0.5) / points(2, 1.0) < 0.6
    assert 1.6 < points(10, 0.5) / points(10, 1.0) < 2.1
    with pytest.raises(InputError):
        FastEvaluatorConfig(repeatability=0.0)
