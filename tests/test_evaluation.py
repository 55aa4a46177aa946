"""The fast reconstruction evaluator: triangulation statistics, z-buffer, metrics."""

import math

import numba
import numpy as np
import pytest

import fisherview as fv
from fisherview.evaluation import FastEvaluator, FastEvaluatorConfig, metrics_from_errors
from fisherview.evaluation.fast import render_depth, triangulate
from conftest import hills_terrain


def _pixel_crb(X, views, cam, sigma_px):
    F = np.zeros((3, 3))
    f = cam.focal_px
    for v in views:
        c = v.to_camera(X)
        Jc = f / c[2] * np.array([[1, 0, -c[0] / c[2]], [0, 1, -c[1] / c[2]]])
        J = Jc @ v.world_from_camera.T
        F += J.T @ J / sigma_px ** 2
    return math.sqrt(np.linalg.eigvalsh(np.linalg.inv(F))[-1])


def test_two_view_monte_carlo_spread_matches_cramer_rao():
    cam = fv.Camera(1440, 1080, 90.0, sigma_px=1.0)
    views = [fv.Viewpoint.nadir((0, 0, 100)), fv.Viewpoint.nadir((0, 50, 100))]
    X = np.array([0.0, 25.0, 0.0])
    P = np.stack([v.position for v in views])
    R = np.stack([v.world_from_camera for v in views])
    rng = np.random.default_rng(0)
    uv0 = np.stack([cam.project(v.to_camera(X)) for v in views])
    est = []
    for _ in range(3000):
        uv = uv0 + rng.normal(0, cam.sigma_px, uv0.shape)
        ok, x, y, z, n = triangulate(P, R, np.array([0, 1]), 2, uv, cam.focal_px, 720.0, 540.0, 10, 1e9, 1.0)
        assert ok
        est.append((x, y, z))
    est = np.array(est)
    spread = math.sqrt(np.linalg.eigvalsh(np.cov(est.T))[-1])
    crb = _pixel_crb(X, views, cam, cam.sigma_px)
    assert spread == pytest.approx(crb, rel=0.10)
    assert np.linalg.norm(est.mean(axis=0) - X) < 0.1 * crb  # (nearly) unbiased
    # the information map's bearing model agrees when given the same angular noise
    # (one pixel at the image centre is 1/f rad; the paper's unit is hfov/width)
    t = fv.Terrain.flat((-50.5, -50.5, 50.5, 100.5), 1.0)
    sig_equiv = (1 / cam.focal_px) / cam.pixel_angle_rad
    imap = fv.InformationMap(t, fv.Camera(1440, 1080, 90.0, sigma_px=sig_equiv), sigma_max=1e9, sigma_k_deg=1e6)
    imap.add(views)
    assert imap.bound_at(0.0, 25.0) == pytest.approx(spread, rel=0.10)


def _ray_cast_depth(t, view, cam, u, v, scale):
    """Slow reference: nearest hit of the pixel ray with every terrain triangle."""
    fb = cam.focal_px * scale
    Wb, Hb = math.ceil(cam.width * scale), math.ceil(cam.height * scale)
    d_cam = np.array([(u + 0.5 - Wb / 2) / fb, (v + 0.5 - Hb / 2) / fb, 1.0])
    d = view.world_from_camera @ d_cam
    o = view.position
    best = math.inf
    ny, nx = t.shape
    node = lambda j, i: np.array([t.centers_x[i], t.centers_y[j], t.elevation[j, i]])
    for j in range(ny - 1):
        for i in range(nx - 1):
            for tri in ((node(j, i), node(j, i + 1), node(j + 1, i + 1)), (node(j, i), node(j + 1, i + 1), node(j + 1, i))):
                e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
                p = np.cross(d, e2)
                det = e1 @ p
                if abs(det) < 1e-12:
                    continue
                s = o - tri[0]
                a = (s @ p) / det
                q = np.cross(s, e1)
                b = (d @ q) / det
                if a < -1e-9 or b < -1e-9 or a + b > 1 + 1e-9:
                    continue
                tt = (e2 @ q) / det
                if tt > 0:
                    best = min(best, tt)  # depth along the optical axis = tt (d_cam z = 1)
    return best


def test_depth_buffer_matches_ray_casting():
    t = hills_terrain(2, ny=16, nx=18)
    cam = fv.Camera(64, 48, 60.0)
    top = float(np.nanmax(t.elevation))
    view = fv.Viewpoint.from_rpy((t.centers_x[9], t.centers_y[8], top + 25.0), 15, -10, 40)
    scale = 0.5
    buf = render_depth(np.ascontiguousarray(t.elevation), t.x0, t.y0, t.resolution, view.position[None],
                       view.world_from_camera[None], cam.focal_px, 64.0, 48.0, scale, *t.elevation_range)[0]
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(40):
        v, u = rng.integers(0, buf.shape[0]), rng.integers(0, buf.shape[1])
        want = _ray_cast_depth(t, view, cam, u, v, scale)
        if math.isinf(want):
            assert math.isinf(buf[v, u])
        else:
            hits += 1
            assert buf[v, u] == pytest.approx(want, rel=1e-5)
    assert hits > 25


def test_flat_two_views_reconstruct_the_overlap_only():
    t = fv.Terrain.flat((-150, -150, 150, 200), 1.0)
    cam = fv.Camera(720, 540, 90.0)
    ev = FastEvaluator(t, cam, FastEvaluatorConfig(landmarks_per_cell=1))
    views = [fv.Viewpoint.nadir((0, 0, 100)), fv.Viewpoint.nadir((0, 50, 100))]
    P = np.stack([v.position for v in views])
    R = np.stack([v.world_from_camera for v in views])
    mets, err, X = ev.evaluate(P, R, e_max=(1.0,))
    # nadir, yaw 0: the 90° image width spans y (±100 m), the height x (±75 m)
    xs, ys = np.abs(t.centers_x)[None, :], t.centers_y[:, None]
    overlap = (xs < 74) & (ys > -49) & (ys < 99)
    rec = np.isfinite(err)
    assert rec[overlap].mean() > 0.97
    assert rec[(xs > 77) | (ys < -51) | (ys > 101)].mean() == 0
    # 720 px at 100-140 m: one pixel is 0.3-0.4 m, so the overlap borders are noisy
    assert np.nanmedian(err) < 0.5 and mets[0].precision > 0.85
    assert mets[0].completeness == pytest.approx(overlap.mean() * mets[0].precision, abs=0.03)
    # one view reconstructs nothing
    m1, e1, _ = ev.evaluate(P, R, n_views=1)
    assert m1[0].completeness == 0 and np.isnan(e1).all()


def test_occluded_landmarks_are_not_reconstructed():
    # a 60 m wall between two cameras and the ground behind it
    h = np.zeros((80, 120))
    h[:, 58:62] = 60.0
    t = fv.Terrain(h, 1.0, 0.0, 0.0)
    cam = fv.Camera(720, 540, 90.0)
    ev = FastEvaluator(t, cam, FastEvaluatorConfig(landmarks_per_cell=1))
    # both cameras west of the wall, low, looking east
    views = [fv.Viewpoint.from_rpy((20, 35, 30), 0, 55, 0), fv.Viewpoint.from_rpy((20, 45, 30), 0, 55, 0)]
    P = np.stack([v.position for v in views])
    R = np.stack([v.world_from_camera for v in views])
    X, nobs, _ = ev.reconstruct(P, R)
    east = ev.landmarks[:, 0] > 63
    west = (ev.landmarks[:, 0] < 55) & (ev.landmarks[:, 0] > 25)
    assert nobs[east].max() == 0
    assert (nobs[west] == 2).mean() > 0.3


def test_same_seed_same_result_any_thread_count():
    t = fv.Terrain.synthetic("valley", resolution=4.0)
    cam = fv.Camera(360, 270, 90.0)
    x0, y0, x1, y1 = t.roi_bounds
    views = [fv.Viewpoint.nadir((x, y, float(t.height_at(x, y)) + 100), 90) for x in (x0 + 100, x1 - 100)
             for y in np.arange(y0, y1, 40.0)]
    P = np.stack([v.position for v in views])
    R = np.stack([v.world_from_camera for v in views])
    a = FastEvaluator(t, cam).reconstruct(P, R)[0]
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        b = FastEvaluator(t, cam).reconstruct(P, R)[0]
    finally:
        numba.set_num_threads(old)
    np.testing.assert_array_equal(a, b)
    c = FastEvaluator(t, cam, FastEvaluatorConfig(seed=1)).reconstruct(P, R)[0]
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(c))


def test_metrics_formula():
    roi = np.ones((2, 5), bool)
    roi[1, 4] = False
    err = np.array([[0.1, 0.5, 2.0, np.nan, 0.9], [np.nan, 1.5, 0.2, 0.3, 0.0]])
    m = metrics_from_errors(err, roi, 1.0)
    # reconstructed in ROI: 0.1 .5 2 .9 1.5 .2 .3 -> 7 cells, 5 below 1 m; ROI 9 cells
    assert m.n_reconstructed == 7 and m.n_roi == 9
    assert m.precision == pytest.approx(5 / 7) and m.completeness == pytest.approx(5 / 9)
    assert m.fscore == pytest.approx(2 * (5 / 7) * (5 / 9) / (5 / 7 + 5 / 9))
