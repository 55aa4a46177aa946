"""The information map: fast kernels against the oracle, invariants, paper analytics."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fisherview as fv
import reference as ref
from conftest import hills_terrain, random_views

FAST = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


# ---------------------------------------------------------------- oracle agreement
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("criterion", ["E", "diag", "A", "D"])
def test_kernels_match_reference(seed, criterion, small_camera):
    terrain = hills_terrain(seed, nan_cells=4 if seed == 2 else 0)
    views = random_views(terrain, 7, seed=seed)
    imap = fv.InformationMap(terrain, small_camera, criterion=criterion)
    imap.add(views)
    F, counts = ref.information(terrain, small_camera, views)
    np.testing.assert_array_equal(imap.counts(), counts)
    roi = terrain.roi_mask
    np.testing.assert_allclose(imap.information()[roi], F[roi], rtol=1e-9, atol=1e-12 * np.abs(F).max())
    b_ref = ref.bounds(terrain, F, criterion)
    np.testing.assert_allclose(imap.bounds()[roi], b_ref[roi], rtol=1e-9)
    assert np.isnan(imap.bounds()[~roi]).all()
    assert imap.uncertainty() == pytest.approx(ref.uncertainty(terrain, b_ref), rel=1e-9)
    assert (counts >= 2).sum() > 10, "test geometry should give real overlap"


@pytest.mark.parametrize("occlusion", [True, False])
def test_visibility_matches_reference_with_range(occlusion, small_camera):
    terrain = hills_terrain(5)
    views = random_views(terrain, 6, seed=5, agl=(10, 60), tilt_deg=60)
    imap = fv.InformationMap(terrain, small_camera, occlusion=occlusion, max_range=90.0)
    mask = imap.observed_mask(views)
    for k, v in enumerate(views):
        for j, i in zip(*np.nonzero(terrain.roi_mask)):
            o = ref.observation(terrain, small_camera, v, j, i, occlusion=occlusion, max_range=90.0)
            assert mask[k, j, i] == (o is not None), (k, j, i)


def test_occlusion_matters_on_hills(small_camera):
    terrain = hills_terrain(3)
    views = random_views(terrain, 8, seed=3, agl=(5, 30), tilt_deg=70)
    on = fv.InformationMap(terrain, small_camera, occlusion=True).observed_mask(views).sum()
    off = fv.InformationMap(terrain, small_camera, occlusion=False).observed_mask(views).sum()
    assert on < off


def test_gains_single_and_sets_match_reference(small_camera):
    terrain = hills_terrain(4)
    base = random_views(terrain, 4, seed=40)
    cands = random_views(terrain, 6, seed=41)
    imap = fv.InformationMap(terrain, small_camera)
    imap.add(base)
    F0, _ = ref.information(terrain, small_camera, base)
    u0 = ref.uncertainty(terrain, ref.bounds(terrain, F0))
    sets = [[cands[0]], [cands[1], cands[2]], cands[3:6], [cands[4]]]
    got = imap.gains(sets)
    for s, g in zip(sets, got):
        F1, _ = ref.information(terrain, small_camera, base + list(s))
        want = u0 - ref.uncertainty(terrain, ref.bounds(terrain, F1))
        assert g == pytest.approx(want, rel=1e-9, abs=1e-13)
    single = imap.gains(cands)
    assert np.allclose(single, [imap.gain(c) for c in cands], rtol=1e-12, atol=0)


@pytest.mark.parametrize("acc", [1.5, 4.0])   # the small camera's bounds on these hills: 1-5 m
def test_completeness_objective_gains_match_reference(small_camera, acc):
    """With ``completeness_m`` the gains are decreases of the expected area fraction whose
    error exceeds the accuracy (erfc of a / (sqrt 2 bound)), from the reference bounds."""
    from scipy.special import erfc
    terrain = hills_terrain(5)
    base = random_views(terrain, 4, seed=50)
    cands = random_views(terrain, 6, seed=51)
    imap = fv.InformationMap(terrain, small_camera, sigma_max=10 * acc, completeness_m=acc)
    imap.add(base)
    a = np.where(terrain.roi_mask, terrain.area, 0.0)

    def objective(views):
        F, _ = ref.information(terrain, small_camera, views)
        b = ref.bounds(terrain, F, sigma_max=10 * acc)
        return float(np.nansum(np.where(terrain.roi_mask, erfc(acc / (math.sqrt(2) * b)), 0.0) * a) / a.sum())
    u0 = objective(base)
    assert imap.objective() == pytest.approx(u0, rel=1e-9)
    sets = [[cands[0]], [cands[1], cands[2]], cands[3:6]]
    got = imap.gains(sets)
    for s, g in zip(sets, got):
        assert g == pytest.approx(u0 - objective(base + list(s)), rel=1e-9, abs=1e-13)
    assert max(got) > 0
    # not the same ranking machinery by accident: the bound objective gives other numbers
    plain = fv.InformationMap(terrain, small_camera, sigma_max=10 * acc)
    plain.add(base)
    assert not np.allclose(plain.gains(sets), got)


# ---------------------------------------------------------------- properties
@FAST
@given(seed=st.integers(0, 10_000))
def test_information_is_symmetric_psd_and_monotone(seed):
    cam = fv.Camera(160, 120, 80.0)
    terrain = hills_terrain(seed % 7)
    views = random_views(terrain, 6, seed=seed)
    imap = fv.InformationMap(terrain, cam)
    prev = imap.bounds()
    for v in views:
        g = imap.gain(v)
        u_before = imap.uncertainty()
        imap.add(v)
        now = imap.bounds()
        assert np.all(now[terrain.roi_mask] <= prev[terrain.roi_mask] + 1e-12), "a bound rose"
        assert g >= 0
        assert g == pytest.approx(u_before - imap.uncertainty(), abs=1e-12)
        prev = now
    F = imap.information()[terrain.roi_mask]
    np.testing.assert_allclose(F, np.swapaxes(F, -1, -2), atol=0)
    ev = np.linalg.eigvalsh(F)
    assert np.all(ev >= -1e-9 * np.abs(ev).max(axis=-1, keepdims=True))
    assert np.all(np.isfinite(imap.bounds()[terrain.roi_mask]))


@FAST
@given(seed=st.integers(0, 10_000), dx=st.floats(-5e4, 5e4), dy=st.floats(-5e4, 5e4), dz=st.floats(-500, 3000))
def test_translation_invariance(seed, dx, dy, dz):
    cam = fv.Camera(160, 120, 90.0)
    t1 = hills_terrain(seed % 5)
    views = random_views(t1, 5, seed=seed)
    t2 = fv.Terrain(t1.elevation + dz, t1.resolution, t1.x0 + dx, t1.y0 + dy, t1.roi_mask)
    v2 = [fv.Viewpoint(v.position + [dx, dy, dz], v.world_from_camera) for v in views]
    m1, m2 = fv.InformationMap(t1, cam), fv.InformationMap(t2, cam)
    m1.add(views)
    m2.add(v2)
    np.testing.assert_allclose(m2.bounds(), m1.bounds(), rtol=1e-6, equal_nan=True)


@FAST
@given(seed=st.integers(0, 10_000), quarter_turns=st.integers(1, 3))
def test_rotation_about_vertical_invariance(seed, quarter_turns):
    cam = fv.Camera(160, 120, 90.0)
    t = hills_terrain(seed % 5)
    views = random_views(t, 5, seed=seed)
    m0 = fv.InformationMap(t, cam)
    m0.add(views)
    b0 = m0.bounds()
    E, roi, b = t.elevation, t.roi_mask, b0
    cx = (t.bounds[0] + t.bounds[2]) / 2
    cy = (t.bounds[1] + t.bounds[3]) / 2
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    for _ in range(quarter_turns):
        # rotate the grid 90° counter-clockwise about its centre: E'[i, ny-1-j] = E[j, i]
        E, roi, b = E.T[:, ::-1], roi.T[:, ::-1], b.T[:, ::-1]
        new_views = []
        for v in views:
            p = v.position - [cx, cy, 0]
            new_views.append(fv.Viewpoint(Rz @ p + [cx, cy, 0], Rz @ v.world_from_camera))
        views = new_views
    ny, nx = E.shape
    t2 = fv.Terrain(np.ascontiguousarray(E), t.resolution, cx - nx * t.resolution / 2, cy - ny * t.resolution / 2,
                    np.ascontiguousarray(roi))
    m2 = fv.InformationMap(t2, cam)
    m2.add(views)
    np.testing.assert_allclose(m2.bounds(), b, rtol=1e-7, equal_nan=True)


@FAST
@given(seed=st.integers(0, 10_000), half_w=st.integers(40, 400))
def test_halving_resolution_doubles_unclamped_bounds(seed, half_w):
    w, h = 2 * half_w, 2 * (3 * half_w // 4)
    cam, cam_half = fv.Camera(w, h, 90.0), fv.Camera(w // 2, h // 2, 90.0)
    assert cam_half.vfov_deg == pytest.approx(cam.vfov_deg, rel=1e-12)
    t = hills_terrain(seed % 5)
    views = random_views(t, 6, seed=seed)
    m1 = fv.InformationMap(t, cam, sigma_max=1e6)
    m2 = fv.InformationMap(t, cam_half, sigma_max=1e6)
    m1.add(views)
    m2.add(views)
    b1, b2 = m1.bounds(), m2.bounds()
    ok = t.roi_mask & (b2 < 1e6 / 2)
    np.testing.assert_allclose(b2[ok], 2 * b1[ok], rtol=1e-9)
    # with the default clamp every bound only grows, to at most sigma_max
    c1 = fv.InformationMap(t, cam)
    c2 = fv.InformationMap(t, cam_half)
    c1.add(views)
    c2.add(views)
    assert np.all(c2.bounds()[t.roi_mask] >= c1.bounds()[t.roi_mask] - 1e-12)


# ---------------------------------------------------------------- paper analytics
def flat_field():
    return fv.Terrain.flat((-150.5, -125.5, 150.5, 175.5), 1.0)


def test_single_view_gives_sigma_max_everywhere():
    imap = fv.InformationMap(flat_field(), fv.PAPER_CAMERA if hasattr(fv, "PAPER_CAMERA") else fv.Camera(1440, 1080))
    imap.add(fv.Viewpoint.nadir((0, 0, 100)))
    assert imap.counts().max() == 1
    assert np.all(imap.bounds() == 1.0)
    assert imap.uncertainty() == pytest.approx(1.0)


def test_two_nadir_views_fig3():
    """Paper Fig. 3: views at (0,0,100) and (0,50,100) over level ground."""
    cam = fv.Camera(1440, 1080, 90.0)
    t = flat_field()
    imap = fv.InformationMap(t, cam, sigma_max=1e9)
    imap.add([fv.Viewpoint.nadir((0, 0, 100)), fv.Viewpoint.nadir((0, 50, 100))])
    b = imap.bounds()
    overlap = imap.counts() >= 2
    assert overlap.sum() > 1000
    # symmetric about the midline y = 25 (rows mirror around the row of y = 25)
    ys = t.centers_y
    j_mid = int(np.argmin(np.abs(ys - 25)))
    k = min(j_mid, len(ys) - 1 - j_mid)
    upper, lower = b[j_mid:j_mid + k + 1], b[j_mid - k:j_mid + 1][::-1]
    both = np.isfinite(upper) & np.isfinite(lower) & overlap[j_mid:j_mid + k + 1] & overlap[j_mid - k:j_mid + 1][::-1]
    np.testing.assert_allclose(upper[both], lower[both], rtol=1e-9)
    # and about x = 0
    i0 = int(np.argmin(np.abs(t.centers_x)))
    assert abs(t.centers_x[i0]) < 1e-9
    k = min(i0, len(t.centers_x) - 1 - i0)
    east, west = b[:, i0:i0 + k + 1], b[:, i0 - k:i0 + 1][:, ::-1]
    both = overlap[:, i0:i0 + k + 1] & overlap[:, i0 - k:i0 + 1][:, ::-1]
    assert both.sum() > 1000
    np.testing.assert_allclose(east[both], west[both], rtol=1e-9)
    row = b[j_mid]
    np.testing.assert_allclose(row[i0 - 50:i0 + 51], row[i0 - 50:i0 + 51][::-1], rtol=1e-9)
    # the smallest bound lies between the two views
    jb, ib = np.unravel_index(np.nanargmin(np.where(overlap, b, np.nan)), b.shape)
    assert abs(t.centers_x[ib]) <= 1.0 and abs(t.centers_y[jb] - 25) <= 1.0
    # closed form at the midpoint: sigma d / (sqrt(2 w) sin(beta)), sin(beta) = 25 / d
    d = math.hypot(25, 100)
    alpha = math.atan2(25, 100)
    w = math.exp(-alpha ** 2 / (2 * math.radians(30) ** 2))
    want = cam.sigma_bearing_rad * d / (math.sqrt(2 * w) * (25 / d))
    assert imap.bound_at(0.0, 25.0) == pytest.approx(want, rel=1e-9)
    # bounds grow towards the overlap borders
    assert b[j_mid, i0 + 80] > b[j_mid, i0]


def test_cells_behind_or_below_and_sky_views_are_safe():
    t = hills_terrain(1)
    cam = fv.Camera(160, 120, 90)
    imap = fv.InformationMap(t, cam)
    x, y = t.centers_x[10], t.centers_y[10]
    z = t.elevation[10, 10]
    sky = fv.Viewpoint.from_rpy((x, y, z + 50), 0, 180, 0)      # looking straight up
    inside = fv.Viewpoint.nadir((x, y, z - 5))                     # under the terrain
    at = fv.Viewpoint.nadir((x, y, z))                             # at the surface
    g = imap.gains([sky, inside, at])
    assert np.all(np.isfinite(g)) and np.all(g >= 0)
    imap.add([sky, inside, at, at])
    assert np.all(np.isfinite(imap.bounds()[t.roi_mask]))
    assert imap.gain(sky) == 0.0


def test_bad_parameters_are_input_errors():
    t = hills_terrain(0)
    cam = fv.Camera(160, 120)
    for kw in ({"criterion": "X"}, {"sigma_max": 0}, {"sigma_max": float("nan")}, {"sigma_k_deg": -1},
               {"max_range": 0}):
        with pytest.raises(fv.InputError):
            fv.InformationMap(t, cam, **kw)
    imap = fv.InformationMap(t, cam)
    with pytest.raises(fv.InputError):
        imap.add((np.array([[np.nan, 0, 0]]), np.eye(3)[None]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_line_of_sight_kernels_match_reference_on_many_segments(seed):
    """Every skip (sector near horizon, ladder, max-mip walk, resumed walk) must give
    exactly the naive answer, on terrain with spires and thin walls."""
    from fisherview import kernels as K
    t0 = hills_terrain(seed, ny=40, nx=44, nan_cells=6)
    rng = np.random.default_rng(seed)
    spiky = t0.elevation.copy()
    spiky[rng.integers(0, 40, 60), rng.integers(0, 44, 60)] += rng.uniform(5, 40, 60)  # thin spires
    spiky[:, 7::9] += 12.0  # thin walls: blocking decided by one or two samples
    t = fv.Terrain(spiky, t0.resolution, t0.x0, t0.y0)
    sc = K.build_scene(t.elevation, t.normals, np.isfinite(t.elevation), t.area, t.resolution)
    prm = K.make_params(t.x0, t.y0, t.resolution, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, True, None, 1.0, "E")
    zmax = float(np.nanmax(t.elevation))
    n_blocked = n_far = 0
    for n in range(4000):
        j, i = rng.integers(0, t.shape[0]), rng.integers(0, t.shape[1])
        if not np.isfinite(t.elevation[j, i]):
            continue
        L = np.array([t.centers_x[i], t.centers_y[j], t.elevation[j, i]])
        reach = 250 if n % 2 else 60
        P = L + [rng.uniform(-reach, reach), rng.uniform(-reach, reach), rng.uniform(-20, 80)]
        if n % 7 == 0:  # exactly along an axis or a diagonal: sector boundaries
            d = rng.uniform(5, 120) * np.array([[1, 0], [0, 1], [1, 1], [-1, 1], [-1, -1]][n % 5])
            P = L + [d[0], d[1], rng.uniform(-5, 60)]
        want = ref.line_of_sight_clear(t, L, P)
        got = K.segment_clear(sc, prm, j, i, *P, zmax)
        assert got == want, (L, P)
        walk = K.line_of_sight_clear(K.Relief(sc.elev, sc.mip, sc.mip_off, sc.mip_shape, t.x0, t.y0, t.resolution),
                                     *L, *P, zmax)
        assert walk == want, (L, P)
        n_blocked += not want
        n_far += np.hypot(*(P - L)[:2]) > 8 * t.resolution
    assert 100 < n_blocked < 3500, "the sample should mix blocked and clear segments"
    assert n_far > 1000


@pytest.mark.parametrize("resolution", [2.0, 5.0])
def test_sector_horizons_bound_the_terrain_in_each_direction(resolution):
    """The near and far horizons of sector s really bound (h - h_cell) / s_c for every
    sample a ray of sector s takes (near: 1 to 4 cells; far: 4 cells to the far reach)."""
    from fisherview import kernels as K
    t0 = hills_terrain(4, ny=70, nx=70, nan_cells=3)
    t = fv.Terrain(t0.elevation, resolution, t0.x0, t0.y0)
    roi = np.ascontiguousarray(np.isfinite(t.elevation))
    win = np.array([0, 0, 70, 70], dtype=np.int64)
    mip, off, shp = K.build_occlusion_tables(t.elevation)
    hnear, hfar, far_m = K.horizon_tables(t.elevation, roi, win, mip, off, shp, t.resolution)
    assert hnear.dtype == np.uint16 and hnear.shape == (K.N_SECTORS, 70, 70)
    far_cells = far_m / t.resolution
    rng = np.random.default_rng(4)
    n_tight = [0, 0]
    for _ in range(1500):
        j, i = rng.integers(0, 70), rng.integers(0, 70)
        if not roi[j, i]:
            continue
        ang = rng.uniform(0, 2 * np.pi) if rng.uniform() < 0.8 else rng.integers(0, 8) * np.pi / 4
        dx, dy = np.cos(ang), np.sin(ang)
        sec = K.ray_sector(dx, dy)
        frac = (np.arctan2(dy, dx) % (2 * np.pi)) / (np.pi / 4)
        if abs(frac - round(frac)) > 1e-9:
            assert sec == int(frac) % 8
        for k in range(2, int(2 * far_cells) + 1):
            s = 0.5 * k
            h = ref.bilinear(t.elevation, i + dx * s, j + dy * s)
            if not np.isfinite(h):
                continue
            slope = (h - t.elevation[j, i]) / s
            table = hnear if s <= K.HORIZON_RADIUS else hfar
            if s == K.HORIZON_RADIUS:
                assert slope * K.HQ <= hfar[sec, j, i] * (1 + 1e-12) + 1e-9
            assert slope * K.HQ <= table[sec, j, i] * (1 + 1e-12) + 1e-9
            n_tight[int(s > K.HORIZON_RADIUS)] += slope * K.HQ > 0.5 * table[sec, j, i] > 0
    assert min(n_tight) > 50, "the bounds should not be trivially loose"


def test_cached_observations_give_the_same_gains_and_commits(small_camera):
    terrain = hills_terrain(6, nan_cells=3)
    base = random_views(terrain, 3, seed=60)
    cands = random_views(terrain, 9, seed=61)
    a = fv.InformationMap(terrain, small_camera)
    b = fv.InformationMap(terrain, small_camera)
    a.add(base)
    b.add(base)
    obs = b.observations(cands)
    assert np.array_equal(obs.n_cells(), a.observed_mask(cands).sum(axis=(1, 2)))
    np.testing.assert_allclose(b.gains_observed(obs), a.gains(cands), rtol=1e-12, atol=1e-15)
    a.add([cands[2], cands[5]])
    b.add_observed(obs, [2, 5])
    np.testing.assert_allclose(b.bounds(), a.bounds(), rtol=1e-12, equal_nan=True)
    np.testing.assert_array_equal(b.counts(), a.counts())


# ------------------------------------------------------------ libm-free arithmetic
def test_eigenvalue_polynomial_matches_the_trigonometric_formula():
    """cos(π/3 - acos(r)/3), the heart of the closed-form λ_min, is within 3e-15 of libm
    over [-1, 1] (ends included), and the literal polynomial is a fresh fit's."""
    import numba as nb

    from fisherview import kernels as K

    @nb.njit
    def run(x, out):
        for i in range(x.shape[0]):
            out[i] = K._g_of_r(x[i])

    rng = np.random.default_rng(0)
    x = np.concatenate([np.linspace(-1, 1, 200001), rng.uniform(-1, 1, 100000), 1 - np.logspace(-16, -1, 500),
                        -1 + np.logspace(-16, -1, 500), [-1.0, -0.5, 0.0, 0.5, 1.0]])
    out = np.empty_like(x)
    run(x, out)
    assert np.max(np.abs(out - np.cos(np.pi / 3 - np.arccos(x) / 3))) <= 3e-15
    # the literal coefficients are a fit of G: as a function they equal a fresh fit (the
    # coefficients themselves differ between NumPy versions' Chebyshev interpolation)
    from numpy.polynomial import Polynomial
    u = np.linspace(0.0, 1.0, 100001)
    np.testing.assert_allclose(Polynomial(K._G)(u), Polynomial(K._eig_series())(u), rtol=0, atol=1e-14)


@pytest.mark.parametrize("sigma_k_deg", [25.0, 30.0, 60.0, 1e6])
def test_weight_polynomial_matches_the_exact_weight(sigma_k_deg):
    from fisherview import kernels as K
    sk = math.radians(sigma_k_deg)
    coef = K.weight_series(sk)
    assert coef is not None
    c = np.random.default_rng(1).uniform(0, 1, 50000)
    want = np.exp(-np.arccos(c) ** 2 / (2 * sk * sk))
    np.testing.assert_allclose(K._estrin_np(coef, c), want, rtol=1e-12)


def test_narrow_incidence_kernel_falls_back_to_exact_weights_and_both_paths_agree(small_camera):
    """sigma_k = 10° has no accurate degree-16 polynomial: the exact acos/exp path runs,
    and it matches the oracle; at 30° the polynomial and exact paths agree to 1e-12."""
    from fisherview import kernels as K
    assert K.weight_series(math.radians(10.0)) is None
    terrain = hills_terrain(3)
    views = random_views(terrain, 6, seed=33)
    narrow = fv.InformationMap(terrain, small_camera, sigma_k_deg=10.0)
    assert not narrow.params.wpoly
    narrow.add(views)
    F, _ = ref.information(terrain, small_camera, views, sigma_k_deg=10.0)
    roi = terrain.roi_mask
    np.testing.assert_allclose(narrow.information()[roi], F[roi], rtol=1e-9, atol=1e-12 * np.abs(F).max())
    poly = fv.InformationMap(terrain, small_camera)
    exact = fv.InformationMap(terrain, small_camera)
    assert poly.params.wpoly
    exact._params = exact.params._replace(wpoly=False)
    poly.add(views[:3])
    exact.add(views[:3])
    np.testing.assert_allclose(poly.information()[roi], exact.information()[roi], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(poly.gains([[v] for v in views[3:]]), exact.gains([[v] for v in views[3:]]),
                               rtol=1e-12)


# ---------------------------------------------------------------- prior DEM information
@pytest.mark.parametrize("criterion", ["E", "A"])
@pytest.mark.parametrize("sigma_h", [0.0, 0.4])
def test_prior_information_and_bounds_match_reference(small_camera, criterion, sigma_h):
    terrain = hills_terrain(6)
    views = random_views(terrain, 5, seed=61)
    imap = fv.InformationMap(terrain, small_camera, criterion=criterion, sigma_max=20.0, prior_sigma_m=3.0,
                             prior_sigma_h_m=sigma_h)
    roi = terrain.roi_mask
    F0 = ref.prior_information(terrain, 3.0, sigma_h)
    np.testing.assert_allclose(imap.information()[roi], F0[roi], rtol=1e-12, atol=1e-15)
    assert np.all(imap.bounds()[roi] == 20.0), "the prior alone is rank one: the clamp"
    imap.add(views)
    F1, _ = ref.information(terrain, small_camera, views)
    want = ref.bounds(terrain, F0 + F1, criterion, sigma_max=20.0)
    np.testing.assert_allclose(imap.bounds()[roi], want[roi], rtol=1e-9)
    imap.reset()
    np.testing.assert_allclose(imap.information()[roi], F0[roi], rtol=1e-12, atol=1e-15)


def test_prior_makes_the_first_view_of_a_pair_worth_its_information(small_camera):
    """Two views over the hills: without a prior the first view's gain is zero (one view
    has no information along its bearing); with the prior DEM's it is positive and equals
    the oracle's, and the pair's gain is split between the two views."""
    terrain = hills_terrain(7)
    a, b = random_views(terrain, 2, seed=70, agl=(30, 40), tilt_deg=10)
    plain = fv.InformationMap(terrain, small_camera, sigma_max=5.0)
    assert plain.gain(a) == 0.0
    imap = fv.InformationMap(terrain, small_camera, sigma_max=5.0, prior_sigma_m=1.0)
    F0 = ref.prior_information(terrain, 1.0)
    Fa, _ = ref.information(terrain, small_camera, [a])
    Fb, _ = ref.information(terrain, small_camera, [b])
    u = lambda F: ref.uncertainty(terrain, ref.bounds(terrain, F, sigma_max=5.0))  # noqa: E731
    g1 = imap.gain(a)
    assert g1 > 0.1
    assert g1 == pytest.approx(u(F0) - u(F0 + Fa), rel=1e-9)
    imap.add(a)
    assert imap.gain(b) == pytest.approx(u(F0 + Fa) - u(F0 + Fa + Fb), rel=1e-9, abs=1e-13)
    # seen once, most cells' bounds are already below the clamp; unseen ones keep it
    seen = (imap.counts() == 1) & terrain.roi_mask
    assert seen.sum() > 20
    assert np.mean(imap.bounds()[seen] < 5.0) > 0.8
    assert np.all(imap.bounds()[(imap.counts() == 0) & terrain.roi_mask] == 5.0)


def test_no_prior_is_the_paper_model_exactly(small_camera):
    terrain = hills_terrain(8)
    views = random_views(terrain, 6, seed=80)
    a = fv.InformationMap(terrain, small_camera)
    assert a.prior_sigma_m is None and not a.prior_information().any()
    a.add(views)
    F, _ = ref.information(terrain, small_camera, views)
    roi = terrain.roi_mask
    np.testing.assert_allclose(a.information()[roi], F[roi], rtol=1e-9, atol=1e-12 * np.abs(F).max())


@pytest.mark.parametrize("bad", [dict(prior_sigma_m=0.0), dict(prior_sigma_m=-1.0), dict(prior_sigma_m=float("nan")),
                                 dict(prior_sigma_m=1.0, prior_sigma_h_m=-0.1)])
def test_bad_prior_is_an_input_error(small_camera, bad):
    with pytest.raises(fv.InputError):
        fv.InformationMap(hills_terrain(0), small_camera, **bad)


@pytest.mark.parametrize("prior", [None, 2.0])
@pytest.mark.parametrize("criterion", ["E", "D"])
def test_pair_gains_kernel_matches_the_gain_of_each_pair(small_camera, prior, criterion):
    terrain = hills_terrain(9)
    imap = fv.InformationMap(terrain, small_camera, criterion=criterion, sigma_max=10.0, prior_sigma_m=prior)
    cands = random_views(terrain, 9, seed=90)
    obs = imap.observations(cands)
    imap.add_observed(obs, [2])
    firsts = np.array([0, 5, 2])
    got = imap.pair_gains_observed(obs, firsts)
    for q, a in enumerate(firsts):
        for k in range(len(cands)):
            want = imap.gain(cands[a]) if k == a else imap.gain([cands[a], cands[k]])
            assert got[q, k] == pytest.approx(want, rel=1e-12, abs=1e-15), (a, k)
    assert got.max() > 0


def test_pair_gains_of_views_far_apart_are_the_sum_of_their_single_gains():
    """The kernel's shortcut for pairs whose cell boxes are disjoint, on a terrain large
    enough to have them: every pair still equals its gain computed from scratch."""
    from fisherview.nbv import nbv_candidates
    t = fv.Terrain.synthetic("valley", resolution=10.0)
    cam = fv.Camera(160, 120, 40.0)
    P, R, _ = nbv_candidates(t, 16, seed=5)
    imap = fv.InformationMap(t, cam)
    obs = imap.observations((P, R))
    imap.add_observed(obs, [0, 1, 2])
    firsts = np.array([3, 4])
    got = imap.pair_gains_observed(obs, firsts)
    box = fv.kernels.view_boxes(obs.offsets, obs.cells, imap.window[3])
    disjoint = [(q, k) for q, a in enumerate(firsts) for k in range(len(P)) if k != a and
                fv.kernels.boxes_disjoint(box, a, k)]
    assert len(disjoint) >= 3
    for q, a in enumerate(firsts):
        for k in range(len(P)):
            want = imap.gain((P[[a]], R[[a]])) if k == a else imap.gain((P[[a, k]], R[[a, k]]))
            assert got[q, k] == pytest.approx(want, rel=1e-12, abs=1e-15), (a, k)
