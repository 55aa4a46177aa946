"""The fast reconstruction evaluator: triangulation statistics, z-buffer, metrics."""

import math

import numba
import numpy as np
import pytest

import fisherview as fv
from fisherview.evaluation import FastEvaluator, FastEvaluatorConfig, metrics_from_errors
from fisherview.evaluation.fast import observation_sigma, render_depth, triangulate
from fisherview.evaluation.texture import FeatureDensity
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


def _pixel_crb_cov(X, views, cam, sigmas):
    """Cramér-Rao covariance of a point from pixel observations of std ``sigmas``."""
    F = np.zeros((3, 3))
    f = cam.focal_px
    for v, s in zip(views, sigmas):
        c = v.to_camera(X)
        Jc = f / c[2] * np.array([[1, 0, -c[0] / c[2]], [0, 1, -c[1] / c[2]]])
        J = Jc @ v.world_from_camera.T
        F += J.T @ J / s ** 2
    return np.linalg.inv(F)


def _pixel_crb(X, views, cam, sigmas):
    return math.sqrt(np.linalg.eigvalsh(_pixel_crb_cov(X, views, cam, sigmas))[-1])


def _cos_incidence(X, views, normal=(0.0, 0.0, 1.0)):
    return np.array([np.dot(normal, v.position - X) / np.linalg.norm(v.position - X) for v in views])


def test_two_view_monte_carlo_spread_matches_cramer_rao():
    """The evaluator's noise model: sigma_px / cos(incidence)^noise_growth per view, and
    triangulation weighted by it. The Monte Carlo spread matches the bound computed with
    that noise (unequal for an oblique and a nadir view), the estimate is unbiased, and
    for a symmetric nadir pair the information map agrees given the same angular noise."""
    cam = fv.Camera(1440, 1080, 90.0, sigma_px=1.0)
    growth = FastEvaluatorConfig().noise_growth
    cases = [([fv.Viewpoint.nadir((0, 0, 100)), fv.Viewpoint.nadir((0, 50, 100))], np.array([0.0, 25.0, 0.0])),
             ([fv.Viewpoint.nadir((0, 0, 100)), fv.Viewpoint.from_rpy((-80, 0, 80), 0, 45, 0)],
              np.array([0.0, 10.0, 0.0]))]
    for views, X in cases:
        P = np.stack([v.position for v in views])
        R = np.stack([v.world_from_camera for v in views])
        sig = observation_sigma(cam.sigma_px, _cos_incidence(X, views), max(growth, 1.0))
        rng = np.random.default_rng(0)
        uv0 = np.stack([cam.project(v.to_camera(X)) for v in views])
        est = []
        for _ in range(3000):
            uv = uv0 + rng.normal(0, 1, uv0.shape) * sig[:, None]
            ok, x, y, z, n = triangulate(P, R, np.array([0, 1]), 2, uv, sig, cam.focal_px, 720.0, 540.0, 10, 1e9,
                                         1.0)
            assert ok
            est.append((x, y, z))
        est = np.array(est)
        spread = math.sqrt(np.linalg.eigvalsh(np.cov(est.T))[-1])
        crb = _pixel_crb(X, views, cam, sig)
        assert spread == pytest.approx(crb, rel=0.10)
        assert np.linalg.norm(est.mean(axis=0) - X) < 0.1 * crb  # (nearly) unbiased
    # the oblique case really has unequal noise: the equal-noise bound would be wrong
    assert sig[1] > 1.3 * sig[0]
    assert _pixel_crb(X, views, cam, [1.0, 1.0]) < 0.9 * crb
    # the information map's bearing model agrees when given the same angular noise (both
    # views of the nadir pair see the point at the same incidence: one pixel at the
    # image centre is 1/f rad; the paper's unit is hfov/width)
    views, X = cases[0]
    s0 = observation_sigma(cam.sigma_px, _cos_incidence(X, views), max(growth, 1.0))[0]
    t = fv.Terrain.flat((-50.5, -50.5, 50.5, 100.5), 1.0)
    sig_equiv = s0 * (1 / cam.focal_px) / cam.pixel_angle_rad
    imap = fv.InformationMap(t, fv.Camera(1440, 1080, 90.0, sigma_px=sig_equiv), sigma_max=1e9, sigma_k_deg=1e6)
    imap.add(views)
    assert imap.bound_at(0.0, 25.0) == pytest.approx(_pixel_crb(X, views, cam, [s0, s0]), rel=0.10)


def test_evaluator_errors_follow_its_own_bound():
    """End to end: each reconstructed landmark's error, whitened by the Cramér-Rao
    covariance of its two views with the evaluator's incidence-dependent noise, is
    chi-square with 3 degrees of freedom (mean 3); the 1 px-everywhere bound is not."""
    t = fv.Terrain.flat((-60, -60, 60, 60), 1.0)
    cam = fv.Camera(720, 540, 60.0, sigma_px=1.0)
    views = [fv.Viewpoint.from_rpy((-55, 0, 70), 0, 38, 0), fv.Viewpoint.from_rpy((-45, 25, 75), 0, 32, -15)]
    cfg = FastEvaluatorConfig(landmarks_per_cell=1, max_reprojection_px=1e9, detection_factor=1e3,
                              max_features_per_image=1e12, noise_growth=1.0, noise_scale=1.0, repeatability=1.0,
                              pose_sigma_m=0.0)
    ev = FastEvaluator(t, cam, cfg)
    P = np.stack([v.position for v in views])
    R = np.stack([v.world_from_camera for v in views])
    X, nobs, ntrack = ev.reconstruct(P, R)
    ok = np.isfinite(X[:, 0])
    assert ok.sum() > 500
    m_own, m_flat = [], []
    for L, Xl in zip(ev.landmarks[ok][:800], X[ok][:800]):
        ci = _cos_incidence(L, views)
        e = Xl - L
        m_own.append(e @ np.linalg.solve(_pixel_crb_cov(L, views, cam, observation_sigma(1.0, ci, 1.0)), e))
        m_flat.append(e @ np.linalg.solve(_pixel_crb_cov(L, views, cam, [1.0, 1.0]), e))
    assert np.mean(m_own) == pytest.approx(3.0, rel=0.12)
    assert np.mean(m_flat) > 1.4 * np.mean(m_own)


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
    cam = fv.Camera(1440, 1080, 90.0)
    # the feature density pinned (not the calibration file's): the counts below follow it
    flat_2000 = FeatureDensity((0.01, 10.0), (2000.0, 2000.0), "test: 2000 per megapixel")
    ev = FastEvaluator(t, cam, FastEvaluatorConfig(landmarks_per_cell=1, detection_factor=1.0, noise_scale=1.0,
                                                   repeatability=1.0), flat_2000)
    views = [fv.Viewpoint.nadir((0, 0, 100)), fv.Viewpoint.nadir((0, 50, 100))]
    P = np.stack([v.position for v in views])
    R = np.stack([v.world_from_camera for v in views])
    mets, err, X = ev.evaluate(P, R, e_max=(1.0,))
    # nadir, yaw 0: the 90° image width spans y (±100 m), the height x (±75 m)
    xs, ys = np.abs(t.centers_x)[None, :], t.centers_y[:, None]
    overlap = (xs < 74) & (ys > -49) & (ys < 99)
    inner = (xs < 66) & (ys > -41) & (ys < 91)
    rec = np.isfinite(err)
    # a pixel is 0.14 m: about one detectable feature per 10 m² of ground, so the
    # surface (8 m edges) covers most of the overlap, nothing outside it
    n_points = np.isfinite(X[:, 0]).sum()
    assert 0.05 * overlap.sum() < n_points < 0.2 * overlap.sum()
    assert rec[inner].mean() > 0.8 and rec[overlap].mean() > 0.75
    assert rec[(xs > 77) | (ys < -51) | (ys > 101)].mean() == 0
    assert np.nanmedian(err) < 0.5 and mets[0].precision > 0.85
    assert mets[0].completeness == pytest.approx(rec.mean() * mets[0].precision, abs=0.01)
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
    # a prefix of the views gives what those views alone give (counter-based draws keyed
    # on landmark and view indices: detection, noise, matches)
    ev = FastEvaluator(t, cam)
    k = len(P) // 2
    np.testing.assert_array_equal(ev.reconstruct(P, R, n_views=k)[0], ev.reconstruct(P[:k], R[:k])[0])
    assert np.isfinite(a[:, 0]).sum() > 100
    # another evaluator of the same truth with other parameters shares the landmarks
    other = ev.with_config(FastEvaluatorConfig(detection_factor=ev.config.detection_factor * 4))
    assert other.landmarks is ev.landmarks
    assert np.isfinite(other.reconstruct(P, R)[0][:, 0]).sum() > np.isfinite(a[:, 0]).sum()


def test_metrics_formula():
    roi = np.ones((2, 5), bool)
    roi[1, 4] = False
    err = np.array([[0.1, 0.5, 2.0, np.nan, 0.9], [np.nan, 1.5, 0.2, 0.3, 0.0]])
    m = metrics_from_errors(err, roi, 1.0)
    # reconstructed in ROI: 0.1 .5 2 .9 1.5 .2 .3 -> 7 cells, 5 below 1 m; ROI 9 cells
    assert m.n_reconstructed == 7 and m.n_roi == 9
    assert m.precision == pytest.approx(5 / 7) and m.completeness == pytest.approx(5 / 9)
    assert m.fscore == pytest.approx(2 * (5 / 7) * (5 / 9) / (5 / 7 + 5 / 9))


# ---------------------------------------------------------------- the matching model
def _pair(views):
    return np.stack([v.position for v in views]), np.stack([v.world_from_camera for v in views])


def _looking_at(target, azimuth_deg, off_nadir_deg, distance):
    """A camera ``distance`` from ``target``, ``off_nadir_deg`` from the vertical towards
    ``azimuth_deg`` (counter-clockwise from east), its optical axis on the target."""
    a, b = math.radians(azimuth_deg), math.radians(off_nadir_deg)
    pos = np.asarray(target, float) + distance * np.array([math.cos(a) * math.sin(b), math.sin(a) * math.sin(b),
                                                           math.cos(b)])
    z = (np.asarray(target, float) - pos) / distance
    x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return fv.Viewpoint(pos, np.column_stack([x, np.cross(z, x), z]))


_FLAT = fv.Terrain.flat((-200, -200, 200, 200), 1.0)
_CAM = fv.Camera(720, 540, 40.0)


def _n_reconstructed(views, terrain=_FLAT, cam=_CAM, **cfg):
    ev = FastEvaluator(terrain, cam, FastEvaluatorConfig(landmarks_per_cell=1, **cfg))
    X, nobs, _ = ev.reconstruct(*_pair(views))
    return int(np.isfinite(X[:, 0]).sum()), int((nobs >= 2).sum())


def test_a_well_conditioned_pair_is_reconstructed():
    views = [_looking_at((0, 0, 0), 0, 8, 120), _looking_at((0, 0, 0), 180, 8, 120)]
    n, both = _n_reconstructed(views)
    # a pixel is 0.12 m on the ground: about one detectable feature per 7 m² (the
    # landmarks are 1 per m²), of which the share both views re-detect (the
    # repeatability) nearly all matched
    assert both > 4000 and n > 0.08 * FastEvaluatorConfig().repeatability * both
    ev = FastEvaluator(_FLAT, _CAM, FastEvaluatorConfig(landmarks_per_cell=1))
    mets, err, _ = ev.evaluate(*_pair(views))
    # the sparser shared points still make a surface over most of the overlap
    assert mets[0].precision > 0.95 and np.isfinite(err).sum() > 0.45 * both


def test_nothing_from_views_60_degrees_apart_nor_from_grazing_views():
    # the overlap is seen from directions 58-60° apart (narrow field of view)
    apart = [_looking_at((0, 0, 0), 0, 30, 300), _looking_at((0, 0, 0), 180, 30, 300)]
    for limit in (FastEvaluatorConfig().max_view_angle_deg, 55.0):
        n, both = _n_reconstructed(apart, cam=fv.Camera(720, 540, 8.0), max_view_angle_deg=limit)
        assert both > 1000 and n == 0
    # the same pair 20° apart is reconstructed
    assert _n_reconstructed([_looking_at((0, 0, 0), 0, 10, 300), _looking_at((0, 0, 0), 180, 10, 300)],
                            cam=fv.Camera(720, 540, 8.0))[0] > 100
    # two grazing views (incidence 76-84° over the footprint), 6° apart
    narrow = fv.Camera(720, 540, 8.0)
    grazing = [_looking_at((0, 0, 0), 0, 80, 300), _looking_at((0, 0, 0), 6, 80, 300)]
    assert _n_reconstructed(grazing, cam=narrow) == (0, 0)
    # and detection thins out towards grazing incidence before the hard limit: the
    # fraction of the landmarks both views see that is reconstructed
    frac = {}
    for a in (15, 65):
        n, both = _n_reconstructed([_looking_at((0, 0, 0), 0, a, 150), _looking_at((0, 0, 0), 6, a, 150)])
        frac[a] = n / both
    assert frac[65] < 0.6 * frac[15]


def test_a_pair_at_5x_scale_ratio_gives_under_a_tenth():
    near = [_looking_at((0, 0, 0), 0, 10, 100), _looking_at((0, 0, 0), 180, 10, 100)]
    far = [near[0], _looking_at((0, 0, 0), 180, 10, 500)]
    one, _ = _n_reconstructed(near)
    five, both = _n_reconstructed(far)
    assert one > 150 and both > 3000
    assert five < 0.1 * one
    # also with a generous scale limit: detection in the coarse view alone thins it
    five_wide, _ = _n_reconstructed(far, max_scale_ratio=8.0)
    assert five_wide < 0.1 * one


def test_two_view_tracks_make_points_only_in_the_initial_pair():
    """COLMAP's default (``ignore_two_view_tracks``): ground seen in exactly two images makes
    no point, except in the initial pair. Three nadir views in a row, no ground in all
    three: the closer pair (1, 2) holds more two-view tracks and is the initial pair; the
    overlap of 0 and 1 then stays empty, and is reconstructed when the rule is off."""
    views = [fv.Viewpoint.nadir((0, 0, 100)), fv.Viewpoint.nadir((50, 0, 100)), fv.Viewpoint.nadir((85, 0, 100))]
    P, R = _pair(views)
    cfg = dict(landmarks_per_cell=1, detection_factor=3.0, repeatability=1.0)
    on = FastEvaluator(_FLAT, _CAM, FastEvaluatorConfig(**cfg))
    off = on.with_config(FastEvaluatorConfig(ignore_two_view_tracks=False, **cfg))
    X_on, nobs, _ = on.reconstruct(P, R)
    X_off = off.reconstruct(P, R)[0]
    x = on.landmarks[:, 0]
    assert nobs.max() == 2                                     # no ground in all three views
    first, second = (x > 16) & (x < 34), (x > 51) & (x < 84)   # inside the overlaps of 0-1 and 1-2
    ok_on, ok_off = np.isfinite(X_on[:, 0]), np.isfinite(X_off[:, 0])
    assert ok_off[first].sum() > 200 and ok_off[second].sum() > 200
    assert ok_on[first].sum() == 0
    np.testing.assert_array_equal(X_on[second], X_off[second])
    # the rule only removes points: what it keeps is what the judge without it finds
    assert not (ok_on & ~ok_off).any()
    np.testing.assert_array_equal(X_on[ok_on], X_off[ok_on])
    # a third view over the first overlap makes tracks of three there
    P4, R4 = _pair(views + [fv.Viewpoint.nadir((25, 0, 100))])
    assert np.isfinite(on.reconstruct(P4, R4)[0][first, 0]).mean() > 0.5 * ok_off[first].mean()


def test_pose_error_is_a_smooth_field_that_tilts_into_vertical_error_on_slopes():
    """The block's error (``pose_sigma_m``): rms sigma per axis over the area, smooth over
    ``pose_length_m``, seeded; on a plane of slope theta the surface of exact points moved
    by it is off by dz - tan(theta) dx, rms sigma sqrt(1 + tan^2 theta)."""
    sigma, L = 0.1, 50.0
    big = fv.Terrain.flat((0, 0, 2000, 2000), 10.0)
    ev = FastEvaluator(big, _CAM, FastEvaluatorConfig(pose_sigma_m=sigma, pose_length_m=L))
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(0, 2000, (20000, 2)), np.zeros(20000)])
    d = ev.pose_displacement(X)
    assert np.sqrt((d ** 2).mean(axis=0)) == pytest.approx([sigma] * 3, rel=0.15)
    near = ev.pose_displacement(X + [0.5, 0.0, 0.0])
    assert np.abs(near - d).max() < 12 * sigma * 0.5 / L
    np.testing.assert_array_equal(d, ev.pose_displacement(X))
    other = FastEvaluator(big, _CAM, FastEvaluatorConfig(pose_sigma_m=sigma, seed=1)).pose_displacement(X)
    assert not np.allclose(other, d)
    for slope_deg in (0.0, 40.0):
        k = math.tan(math.radians(slope_deg))
        x = np.arange(0.0, 1200.0, 2.0)
        plane = fv.Terrain(np.tile(k * (x + 1.0), (600, 1)), 2.0, 0.0, 0.0)
        e = FastEvaluator(plane, _CAM, FastEvaluatorConfig(landmarks_per_cell=1, pose_sigma_m=sigma))
        err = e.error_map(e.landmarks + e.pose_displacement(e.landmarks))
        inner = np.zeros_like(err, bool)
        inner[50:-50, 50:-50] = True
        rms = np.sqrt(np.nanmean(err[inner] ** 2))
        assert rms == pytest.approx(sigma * math.sqrt(1 + k * k), rel=0.2)
        assert np.nanmax(e.error_map(e.landmarks)[inner]) < 1e-6


def test_initial_pair_is_the_most_frequent_two_view_pair():
    from fisherview.evaluation.fast import initial_pair
    assert initial_pair(np.zeros((0, 2), int)) == (-1, -1)
    assert initial_pair([[3, 7], [1, 2], [7, 3], [1, 2], [3, 7]]) == (3, 7)
    assert initial_pair([[4, 5], [0, 9]]) == (0, 9)            # a tie: the lowest pair


def test_bad_parameters_are_input_errors():
    for bad in (dict(detection_factor=0), dict(max_view_angle_deg=-1), dict(max_scale_ratio=1.0),
                dict(noise_growth=-0.5), dict(max_edge_m=float("nan")), dict(landmarks_per_cell=0),
                dict(detection_factor="many"), dict(noise_scale=0), dict(max_features_per_image=-1),
                dict(repeatability=1.5), dict(ignore_two_view_tracks="no"), dict(pose_sigma_m=-0.1),
                dict(pose_length_m=0)):
        with pytest.raises(fv.InputError):
            FastEvaluatorConfig(**bad)


def test_defaults_come_from_the_calibration_file():
    from fisherview.evaluation.fast import CALIBRATED, calibration
    cal = calibration()
    c = FastEvaluatorConfig()
    for k in CALIBRATED:
        assert getattr(c, k) == cal["parameters"][k]
    assert "fitted" in cal["provenance"]


def test_truth_has_relief_the_planning_prior_has_not():
    from fisherview.scenario import terrain_from_spec, truth_terrain
    cfg = {"terrain": "valley", "resolution": 5.0, "evaluation": {"resolution": 2.0}}
    truth = truth_terrain(cfg)
    prior = terrain_from_spec("valley", 2.0)
    d = truth.elevation - prior.elevation
    assert 0.8 < d[truth.roi_mask].std() < 1.5          # the undulation: about a metre
    assert d.max() > 3.0                                  # boulders on crests
    np.testing.assert_array_equal(truth_terrain(cfg).elevation, truth.elevation)  # deterministic
    other = truth_terrain(dict(cfg, terrain_seed=1))
    assert not np.array_equal(other.elevation, truth.elevation)
    # the same ground at another evaluation resolution (up to sampling of the boulders)
    fine = truth_terrain(dict(cfg, evaluation={"resolution": 1.0}))
    X, Y = np.meshgrid(truth.centers_x, truth.centers_y)
    assert np.median(np.abs(fine.height_at(X, Y) - truth.elevation)) < 0.05


# ---------------------------------------------------------------- calibration script
def _calibration_script():
    import importlib.util
    from pathlib import Path
    p = Path(__file__).resolve().parents[1] / "scripts" / "calibrate_fast_evaluator.py"
    spec = importlib.util.spec_from_file_location("calibrate_fast_evaluator", p)
    mod = importlib.util.module_from_spec(spec)
    import sys
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _fake_colmap_run(folder, detection_factor):
    """A run folder whose eval_colmap.csv is what a fast evaluator with other parameters
    says (a stand-in for COLMAP with a known answer)."""
    from fisherview.io.runs import write_config, write_csv
    from fisherview.jobs.common import make_fast_evaluator
    from fisherview.scenario import camera_from_config
    folder.mkdir()
    cfg = {"command": "nbv", "terrain": "flat", "resolution": 20.0, "seed": 0,
           "camera": {"width": 1440, "height": 1080, "hfov_deg": 90.0, "sigma_px": 1.0},
           "evaluation": {"resolution": 2.0}}
    write_config(folder / "config.yaml", cfg)
    ox, oy = fv.terrain.DEFAULT_SYNTHETIC_ORIGIN[1:]
    views = [fv.Viewpoint.nadir((ox + 600 + dx, oy + 600 + dy, 1600.0), 90) for dy in (-40, 0, 40) for dx in (-30, 30)]
    write_csv(folder / "views.csv", ["x", "y", "z", "qw", "qx", "qy", "qz"],
              [dict(zip("xyz", v.position), **dict(zip(["qw", "qx", "qy", "qz"], v.quaternion))) for v in views])
    ev = make_fast_evaluator(cfg, camera_from_config(cfg["camera"]), detection_factor=detection_factor)
    P, R = _pair(views)
    rows = []
    for n in (2, 4, 6):
        m = ev.evaluate(P, R, n_views=n)[0][0]
        rows.append({"n_images": n, "e_max": 1.0, "precision": m.precision, "completeness": m.completeness,
                     "fscore": m.fscore, "n_reconstructed": m.n_reconstructed, "n_roi": m.n_roi,
                     "poses": "estimated"})
    write_csv(folder / "eval_colmap.csv", list(rows[0]), rows)
    return folder


def test_calibration_script_fits_and_records_its_flights(tmp_path, capsys):
    import yaml
    cal = _calibration_script()
    k0 = FastEvaluatorConfig().detection_factor
    a = _fake_colmap_run(tmp_path / "cal_a", 3 * k0)
    b = _fake_colmap_run(tmp_path / "val_b", 3 * k0)
    out = tmp_path / "calibration.yaml"
    assert cal.main([str(a), "--validate", str(b), "--fit", "detection_factor", "--max-evals", "10",
                     "--out", str(out)]) == 0
    d = yaml.safe_load(out.read_text())
    prov = d["provenance"]
    assert prov["fitted"] is True and prov["date_utc"].endswith("Z")
    assert [r["run"] for r in prov["calibration_runs"]] == [str(a)]
    assert [r["run"] for r in prov["validation_runs"]] == [str(b)]
    assert prov["objective_fitted"] < prov["objective_start"]
    assert d["parameters"]["detection_factor"] > 1.5 * k0
    assert set(d["parameters"]) == {"detection_factor", "max_view_angle_deg", "max_scale_ratio", "noise_growth",
                                    "noise_scale", "repeatability", "pose_sigma_m"}
    # the defaults can be built from what it wrote
    FastEvaluatorConfig(**d["parameters"])
    # calibration and validation flights apart; a folder without COLMAP results refused
    assert cal.main([str(a), "--validate", str(a), "--out", str(out)]) == 2
    # a tour's folder (terrain and seed in its scenario part) is read as the judges read it
    import shutil
    from fisherview.io.runs import read_config, write_config
    tour = tmp_path / "tour"
    tour.mkdir()
    flat = read_config(a)
    write_config(tour / "config.yaml", {"command": "tour", "camera": flat["camera"],
                                        "scenario": {k: flat[k] for k in ("terrain", "resolution", "seed")}})
    for f in ("views.csv", "eval_colmap.csv"):
        shutil.copy(a / f, tour / f)
    run = cal.load_run(tour, 1.0)
    assert run.cfg["terrain"] == "flat" and len(run.P) == 6 and list(run.steps) == [2, 4, 6]
    # a step where COLMAP registered few of the images is left out (the judge does not model it)
    from fisherview.io.runs import read_csv, write_csv
    rows = read_csv(tour / "eval_colmap.csv")
    for r, frac in zip(rows, (1.0, 0.5, 0.96)):
        r["registered_fraction"] = frac
    write_csv(tour / "eval_colmap.csv", list(rows[0]), rows)
    assert list(cal.load_run(tour, 1.0).steps) == [2, 6]
    assert "left out" in capsys.readouterr().err
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / "config.yaml").write_text((a / "config.yaml").read_text())
    assert cal.main([str(tmp_path / "bare"), "--out", str(out)]) == 2
    assert "error:" in capsys.readouterr().err
