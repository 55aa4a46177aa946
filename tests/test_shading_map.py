"""The built-in texture's feature map: SIFT finds fewer features where the renderer's sun
shading darkens the texture, so the fast judge weights landmarks by the truth's own
slopes (:func:`fisherview.evaluation.texture.shading_map`)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import fisherview as fv
from fisherview.errors import InputError
from fisherview.evaluation import FastEvaluator, FastEvaluatorConfig
from fisherview.evaluation.fast import builtin_density, calibration
from fisherview.evaluation.render import AMBIENT, SUN, rendering_available, shade_factor
from fisherview.evaluation.texture import ShadingResponse, measure_shading_response, shading_map

RESP = ShadingResponse((0.35, 0.6, 1.0), (10.0, 1000.0, 8000.0), 1.0, "test")
SUN_U = np.asarray(SUN) / np.linalg.norm(SUN)


def _plane(nx, ny, res, gx, gy):
    X, Y = np.meshgrid(np.arange(nx) * res, np.arange(ny) * res)
    return fv.Terrain(gx * X + gy * Y, res)


def _slow_map(truth, resp, cell_m):
    """The obvious way: every truth cell's rate over level ground's, averaged per map cell."""
    xmin, ymin, xmax, ymax = truth.roi_bounds
    nx, ny = int(np.ceil((xmax - xmin) / cell_m)), int(np.ceil((ymax - ymin) / cell_m))
    sums, counts = np.zeros((ny, nx)), np.zeros((ny, nx))
    level = resp.rate(np.array([0.0, 0.0, 1.0]))
    for j in range(truth.shape[0]):
        for i in range(truth.shape[1]):
            x = truth.x0 + (i + 0.5) * truth.resolution
            y = truth.y0 + (j + 0.5) * truth.resolution
            if not (xmin <= x < xmax and ymin <= y < ymax):
                continue
            ci = min(int((x - xmin) // cell_m), nx - 1)
            cj = min(int((y - ymin) // cell_m), ny - 1)
            sums[cj, ci] += resp.rate(truth.normals[j, i]) / level
            counts[cj, ci] += 1
    return np.where(counts > 0, np.clip(sums / np.maximum(counts, 1), 0.02, 5.0), 1.0)


def test_shade_factor_is_the_renderers_light():
    assert shade_factor([0.0, 0.0, 1.0]) == pytest.approx(AMBIENT + (1 - AMBIENT) * SUN_U[2])
    assert shade_factor(SUN_U) == pytest.approx(1.0)
    assert shade_factor(-SUN_U) == pytest.approx(AMBIENT)


def test_shading_map_matches_the_slow_reference_on_the_valley(monkeypatch):
    from fisherview.evaluation import texture
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    fast = shading_map(t, RESP, cell_m=30.0)
    slow = _slow_map(t, RESP, 30.0)
    np.testing.assert_allclose(fast.weight, slow, rtol=1e-12)
    monkeypatch.setattr(texture, "_MAP_BLOCK_ROWS", 7)   # blocks that split map cells
    np.testing.assert_allclose(shading_map(t, RESP, cell_m=30.0).weight, slow, rtol=1e-12)
    # the valley has both sides: slopes turned from the sun get far fewer features
    assert fast.weight.min() < 0.5 < 1.5 < fast.weight.max()


def test_level_ground_has_weight_one_and_a_face_turned_from_the_sun_less():
    level = shading_map(_plane(60, 60, 2.0, 0.0, 0.0), RESP, 10.0)
    np.testing.assert_allclose(level.weight, 1.0)
    # the sun is in the south-west: a face falling to the south-west (z rising to the
    # north-east, its normal towards the sun) is sunlit, one falling to the north-east dark
    lit = shading_map(_plane(60, 60, 2.0, 0.4, 0.4), RESP, 10.0).weight
    dark = shading_map(_plane(60, 60, 2.0, -0.4, -0.4), RESP, 10.0).weight
    assert np.all(dark < 0.5) and np.all(lit > 1.5)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 1.2), st.floats(0.0, 2 * math.pi), st.floats(0.1, 2.0))
def test_rate_grows_with_the_light_and_falls_with_the_tilt(slope, azimuth, gamma):
    resp = RESP._replace(nz_exponent=gamma)
    n = np.array([slope * math.cos(azimuth), slope * math.sin(azimuth), 1.0])
    n /= np.linalg.norm(n)
    brighter = n + 0.05 * SUN_U
    brighter /= np.linalg.norm(brighter)
    r = float(resp.rate(n))
    assert r > 0
    # more light at the same tilt: not fewer features
    tilt_same = float(resp.rate(brighter)) * (abs(n[2]) / abs(brighter[2])) ** gamma
    assert tilt_same >= r * (1 - 1e-9)
    # the same light on steeper ground (texture stretched along the fall line): fewer
    assert resp.rate(n) <= resp._replace(nz_exponent=0.0).rate(n) + 1e-9


def test_response_round_trip_and_bad_input():
    d = calibration()["texture_builtin"]["shading"]
    r = ShadingResponse.from_dict(d)
    assert ShadingResponse.from_dict(r.to_dict()) == r
    for bad in ({"shade": [0.5], "per_mpx": [1.0], "nz_exponent": 1.0},
                {"shade": [0.6, 0.5], "per_mpx": [1.0, 2.0], "nz_exponent": 1.0},
                {"shade": [0.4, 0.5], "per_mpx": [1.0, -2.0], "nz_exponent": 1.0},
                {"shade": [0.4, 0.5], "per_mpx": [1.0, 2.0], "nz_exponent": "x"},
                {"shade": [0.4, 0.5], "per_mpx": [1.0, 2.0]}):
        with pytest.raises(InputError):
            ShadingResponse.from_dict(bad)


def test_the_fast_judge_detects_less_on_the_shaded_face():
    """Two faces of a ridge seen by the same symmetric pair of nadir views: the face turned
    from the sun reconstructs far fewer landmarks; without the map both faces are alike."""
    res = 1.0
    X, Y = np.meshgrid(np.arange(-150, 150, res), np.arange(-150, 150, res))
    # a ridge along the south-east / north-west diagonal: its south-west face (u < 0,
    # z rising towards the ridge line) turned to the sun, its north-east face away
    u = (X + Y) / math.sqrt(2)
    t = fv.Terrain(100.0 - 0.5 * np.abs(u), res, -150.0, -150.0)
    cam = fv.Camera(720, 540, 90.0)
    cfg = FastEvaluatorConfig(landmarks_per_cell=1, repeatability=1.0)
    P = np.array([[-10.0, 0.0, 200.0], [10.0, 0.0, 200.0]])
    R = np.stack([fv.Viewpoint.nadir(p, 0).world_from_camera for p in P])
    with_map = FastEvaluator(t, cam, cfg)
    assert with_map.texture.fmap is not None
    no_map = FastEvaluator(t, cam, cfg, builtin_density())
    ux = (with_map.landmarks[:, 0] + with_map.landmarks[:, 1]) / math.sqrt(2)
    near = np.abs(ux) < 40
    sunlit, shaded = near & (ux < -3), near & (ux > 3)   # the sun is in the south-west (u < 0)
    for ev, lo, hi in ((with_map, 0.0, 0.5), (no_map, 0.8, 1.25)):
        ok = np.isfinite(ev.reconstruct(P, R)[0][:, 0])
        ratio = ok[shaded].mean() / max(ok[sunlit].mean(), 1e-9)
        assert lo <= ratio <= hi, (ev.texture.fmap is not None, ratio)


@pytest.mark.skipif(not rendering_available()[0], reason="needs the EGL renderer")
def test_the_stored_response_matches_a_fresh_measurement():
    """The calibration file's response is what the renderer and SIFT give today: a
    shaded, a level and a sunlit plane measured again agree within 25 %."""
    stored = ShadingResponse.from_dict(calibration()["texture_builtin"]["shading"])
    fresh = measure_shading_response(tilts_deg=(0, 30), azimuths_deg=(0, 180), knots=(0.35, 0.7, 1.0))
    saz, t = math.atan2(SUN_U[1], SUN_U[0]), math.radians(30)
    for az, tilt in ((0.0, 0.0), (saz, t), (saz + math.pi, t)):   # the measured planes
        n = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
        assert float(fresh.rate(n)) == pytest.approx(float(stored.rate(n)), rel=0.25)
