import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview.camera import BODY_FROM_CAMERA, matrix_from_quaternion, quaternion_from_matrix
from fisherview.terrain import normals_from_elevation


def test_flat_cell_centres_and_normals():
    t = fv.Terrain.flat((10.0, 20.0, 60.0, 50.0), 5.0, elevation=3.0)
    assert t.shape == (6, 10)
    assert t.centers_x[0] == 12.5 and t.centers_y[0] == 22.5
    np.testing.assert_allclose(t.normals[..., 2], 1.0)
    np.testing.assert_allclose(t.area, 25.0)
    assert t.roi_area_m2 == 60 * 25.0
    assert t.height_at(33.0, 31.0) == 3.0


def test_normals_of_a_plane_and_area():
    res = 2.0
    y, x = np.mgrid[0:8, 0:9] * res
    h = 0.5 * x - 0.25 * y
    n = normals_from_elevation(h, res)
    want = np.array([-0.5, 0.25, 1.0]) / math.sqrt(1 + 0.25 + 0.0625)
    np.testing.assert_allclose(n.reshape(-1, 3), np.broadcast_to(want, (72, 3)), atol=1e-12)
    t = fv.Terrain(h, res)
    np.testing.assert_allclose(t.area, res * res * math.sqrt(1 + 0.25 + 0.0625))


def test_nan_cells_never_in_roi_and_normals_stay_finite_next_to_them():
    h = np.arange(30.0).reshape(5, 6)
    h[2, 3] = np.nan
    t = fv.Terrain(h, 1.0)
    assert not t.roi_mask[2, 3] and t.roi_mask.sum() == 29
    assert np.all(np.isfinite(t.normals[t.roi_mask]))


def test_height_at_is_bilinear_between_centres():
    h = np.array([[0.0, 10.0], [20.0, 30.0]])
    t = fv.Terrain(h, 2.0, 0.0, 0.0)
    assert t.height_at(1.0, 1.0) == 0.0  # a cell centre
    assert t.height_at(2.0, 1.0) == pytest.approx(5.0)
    assert t.height_at(2.0, 2.0) == pytest.approx(15.0)
    assert np.isnan(t.height_at(-1.0, 1.0))


@pytest.mark.parametrize("kind", ["valley", "slope"])
def test_synthetic_is_deterministic_and_sized_like_the_paper(kind):
    a = fv.Terrain.synthetic(kind, resolution=5.0, seed=3)
    b = fv.Terrain.synthetic(kind, resolution=5.0, seed=3)
    c = fv.Terrain.synthetic(kind, resolution=5.0, seed=4)
    np.testing.assert_array_equal(a.elevation, b.elevation)
    assert not np.array_equal(a.elevation, c.elevation)
    x0, y0, x1, y1 = a.roi_bounds
    want = {"valley": (382, 412), "slope": (400, 600)}[kind]
    assert abs((x1 - x0) - want[0]) <= 10 and abs((y1 - y0) - want[1]) <= 10
    # the map reaches well beyond the ROI for turning, and carries a CRS
    X0, Y0, X1, Y1 = a.bounds
    assert x0 - X0 >= 300 and X1 - x1 >= 300 and y0 - Y0 >= 300 and Y1 - y1 >= 300
    assert a.crs.startswith("EPSG:")
    # the same surface at every resolution
    f = fv.Terrain.synthetic(kind, resolution=1.0, seed=3)
    xs, ys = a.centers_x[40:45], a.centers_y[50:55]
    X, Y = np.meshgrid(xs, ys)
    np.testing.assert_allclose(f.height_at(X, Y), a.elevation[50:55, 40:45], atol=0.3)


@pytest.mark.parametrize("bad", [0, -1, float("nan"), 1e5])
def test_bad_resolution(bad):
    with pytest.raises(fv.InputError):
        fv.Terrain.synthetic("valley", resolution=bad)


def test_all_nan_terrain_is_an_input_error():
    with pytest.raises(fv.InputError, match="no valid elevation"):
        fv.Terrain(np.full((4, 4), np.nan), 1.0)


# ------------------------------------------------------------------- camera
def test_paper_camera():
    c = fv.Camera(1440, 1080, 90.0)
    assert c.focal_px == pytest.approx(720.0)
    assert c.vfov_deg == pytest.approx(73.74, abs=0.01)
    assert c.sigma_bearing_rad == pytest.approx(math.sin(math.pi / 2 / 1440), rel=1e-6)
    assert c.footprint_m(100) == pytest.approx((200.0, 150.0))


@pytest.mark.parametrize("kw", [dict(width=0, height=10), dict(width=10, height=-1), dict(width=10, height=10, hfov_deg=0),
                                dict(width=10, height=10, hfov_deg=180), dict(width=10, height=10, sigma_px=0),
                                dict(width=10.5, height=10)])
def test_impossible_cameras(kw):
    with pytest.raises(fv.InputError):
        fv.Camera(**kw)


def test_camera_frame_convention():
    """Nadir, yaw 0: optical axis down, image right = south, image bottom = west."""
    v = fv.Viewpoint.nadir((0, 0, 100), yaw_deg=0)
    R = v.world_from_camera
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [-1, 0, 0], atol=1e-12)
    # a point to the east (ahead of the nose) appears in the upper half of the image
    c = v.to_camera(np.array([10.0, 0, 0]))
    uv = fv.Camera(1440, 1080).project(c)
    assert uv[1] < 540 and uv[0] == pytest.approx(720)
    # heading north: image right = east
    vn = fv.Viewpoint.nadir((0, 0, 100), yaw_deg=90)
    np.testing.assert_allclose(vn.world_from_camera[:, 0], [1, 0, 0], atol=1e-12)
    # positive roll (right wing down) swings the belly camera to the left of track
    # (the outside of a right turn): flying east, left is north
    vr = fv.Viewpoint.from_rpy((0, 0, 100), 20, 0, 0)
    assert vr.optical_axis[1] == pytest.approx(math.sin(math.radians(20)))
    vp = fv.Viewpoint.from_rpy((0, 0, 100), 0, 20, 0)
    assert vp.optical_axis[0] == pytest.approx(math.sin(math.radians(20)))  # nose up: belly faces ahead
    assert np.linalg.det(BODY_FROM_CAMERA) == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(r=st.floats(-80, 80), p=st.floats(-80, 80), y=st.floats(-180, 180))
def test_rpy_and_quaternion_round_trips(r, p, y):
    v = fv.Viewpoint.from_rpy((1, 2, 3), r, p, y)
    q = v.quaternion
    assert q[0] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(matrix_from_quaternion(q), v.world_from_camera, atol=1e-12)
    np.testing.assert_allclose(quaternion_from_matrix(fv.Viewpoint.from_quaternion((1, 2, 3), q).world_from_camera), q,
                               atol=1e-12)
    r2, p2, y2 = v.rpy_deg()
    np.testing.assert_allclose([r2, p2], [r, p], atol=1e-7)
    assert math.isclose(math.remainder(y2 - y, 360), 0, abs_tol=1e-7)


def test_viewpoint_validation():
    with pytest.raises(fv.InputError):
        fv.Viewpoint((0, 0, np.nan), np.eye(3))
    with pytest.raises(fv.InputError):
        fv.Viewpoint((0, 0, 0), np.diag([1, 1, -1.0]))
