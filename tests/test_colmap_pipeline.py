"""The real photogrammetry path, CI-sized: render -> SIFT -> match -> triangulate."""

import subprocess
import sys

import numpy as np
import pytest

import fisherview as fv
from fisherview.evaluation.colmap import ColmapPipeline
from fisherview.evaluation.render import Orthophoto, TerrainRenderer, rendering_available


def test_rendering_is_available_on_this_machine():
    ok, why = rendering_available()
    assert ok, why  # make install provides Mesa EGL; a machine without it must say why


def test_render_projects_like_the_camera_model():
    """A bright disc painted on flat ground appears where the pinhole model puts it."""
    t = fv.Terrain.flat((0, 0, 400, 400), 2.0, elevation=100.0)
    cam = fv.Camera(200, 150, 90.0)
    r = TerrainRenderer(t, cam, crop_m=None)
    a = r.render((200, 200, 200), fv.Viewpoint.nadir((0, 0, 0)).world_from_camera)
    b = r.render((200, 200, 200), fv.Viewpoint.from_rpy((0, 0, 0), 0, 0, 90).world_from_camera)
    r.release()
    assert a.shape == (150, 200, 3) and a.std() > 10
    # yaw 90 turns the image by 90 degrees about its centre (square crop of the middle)
    ca = a[25:125, 50:150].astype(float)
    cb = b[25:125, 50:150].astype(float)
    rot = np.rot90(ca, k=1)
    assert np.corrcoef(rot.ravel(), cb.ravel())[0, 1] > 0.9 or np.corrcoef(np.rot90(ca, -1).ravel(), cb.ravel())[0, 1] > 0.9


def test_colmap_triangulates_rendered_views_with_small_error(tmp_path):
    truth = fv.Terrain.synthetic("valley", resolution=2.0)
    cam = fv.Camera(480, 360, 90.0)
    x0, y0, x1, y1 = truth.roi_bounds
    x, y = (x0 + x1) / 2, (y0 + y1) / 2
    z = float(truth.height_at(x, y)) + 100
    views = [fv.Viewpoint.nadir((x + dx, y + dy, z), 90) for dx, dy in [(-30, -40), (-30, 0), (30, -40), (30, 0)]]
    P = np.stack([v.position for v in views])
    R = np.stack([v.world_from_camera for v in views])
    pipe = ColmapPipeline(tmp_path / "colmap", truth, cam, poses="known")
    assert pipe.render(P, R) == 4 and pipe.render(P, R) == 0  # resumes: nothing rendered twice
    pipe.features_and_matches(P, R)
    mets, err, pts, st = pipe.evaluate(P, R, 4)
    assert st["registered_fraction"] == 1.0
    assert len(pts) > 300, len(pts)
    e = pts[:, 2] - truth.height_at(pts[:, 0], pts[:, 1])
    assert np.median(np.abs(e)) < 0.15 and np.percentile(np.abs(e), 90) < 0.6
    # four images see ~10 % of the ROI; with realistic texture, noise and a sparse model
    # about a third of it is reconstructed
    assert mets[0].precision > 0.9 and mets[0].completeness > 0.015
    # cached: the second evaluation reads the saved points
    again = pipe.triangulate(P, R, 4)
    np.testing.assert_array_equal(again, pts)


def _grid_views(truth, nx, ny, spacing, agl):
    x0, y0, x1, y1 = truth.roi_bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    views = []
    for a in range(ny):
        for b in range(nx):
            x, y = cx + (b - (nx - 1) / 2) * spacing, cy + (a - (ny - 1) / 2) * spacing
            views.append(fv.Viewpoint.nadir((x, y, float(truth.height_at(x, y)) + agl), 90))
    return np.stack([v.position for v in views]), np.stack([v.world_from_camera for v in views])


def test_estimated_poses_register_and_georegister_a_well_conditioned_block(tmp_path):
    """Incremental mapping from the images alone, aligned to GNSS priors: every image of
    an overlapping nadir block registers, the aligned cameras sit near the truth (the
    alignment averages the prior noise), and the surface is as precise as with known
    poses up to the alignment error."""
    truth = fv.Terrain.synthetic("valley", resolution=2.0)
    cam = fv.Camera(480, 360, 90.0)
    P, R = _grid_views(truth, 4, 2, 40.0, 100.0)
    pipe = ColmapPipeline(tmp_path / "colmap", truth, cam, poses="estimated", gnss_sigma_m=0.5, seed=3)
    pipe.render(P, R)
    pipe.features_and_matches(P, R)
    mets, err, pts, st = pipe.evaluate(P, R, len(P), e_max=(1.0,))
    assert st["n_registered"] == len(P) and st["registered_fraction"] == 1.0
    # the priors are 0.5 m off per axis: their residual to the aligned model shows it,
    # while the model's cameras are closer to the truth than the priors are
    assert 0.3 < st["align_rms_m"] < 2.0
    assert st["camera_rms_m"] < st["align_rms_m"]
    e = pts[:, 2] - truth.height_at(pts[:, 0], pts[:, 1])
    assert np.median(np.abs(e)) < 0.5
    assert mets[0].precision > 0.8 and mets[0].completeness > 0.05
    pri = np.loadtxt(tmp_path / "colmap" / "priors.csv", delimiter=",", skiprows=1, usecols=(1, 2, 3))
    np.testing.assert_allclose(pri, pipe.priors(P), atol=1e-3)
    assert 0.2 < np.std(pri - P) < 0.8  # the priors really carry the stated noise
    # cached per prefix and prior setting: a second evaluation reads the saved model
    again = pipe.evaluate(P, R, len(P), e_max=(1.0,))
    np.testing.assert_array_equal(again[2], pts)


def test_images_that_match_nothing_score_zero_not_crash(tmp_path):
    """Three views far apart over different parts of the map share no feature: nothing
    registers, and the evaluation records a zero score."""
    truth = fv.Terrain.synthetic("valley", resolution=4.0)
    cam = fv.Camera(320, 240, 60.0)
    P, R = _grid_views(truth, 3, 1, 150.0, 60.0)
    pipe = ColmapPipeline(tmp_path / "colmap", truth, cam, poses="estimated")
    pipe.render(P, R)
    pipe.features_and_matches(P, R)
    mets, err, pts, st = pipe.evaluate(P, R, len(P), e_max=(1.0,))
    assert st["n_registered"] == 0 and st["registered_fraction"] == 0.0 and st["align_rms_m"] is None
    assert len(pts) == 0 and mets[0].completeness == 0.0 and mets[0].precision == 0.0


def test_priors_do_not_depend_on_the_number_of_images(tmp_path):
    truth = fv.Terrain.synthetic("valley", resolution=10.0)
    pipe = ColmapPipeline(tmp_path / "c", truth, fv.Camera(64, 48, 60.0), gnss_sigma_m=2.0, seed=5)
    P = np.random.default_rng(0).uniform(0, 100, (12, 3))
    np.testing.assert_array_equal(pipe.priors(P)[:5], pipe.priors(P[:5]))
    assert not np.array_equal(pipe.priors(P), ColmapPipeline(tmp_path / "d", truth, fv.Camera(64, 48, 60.0),
                                                             gnss_sigma_m=2.0, seed=6).priors(P))
    with pytest.raises(fv.InputError, match="gnss"):
        ColmapPipeline(tmp_path / "e", truth, fv.Camera(64, 48, 60.0), gnss_sigma_m=-1.0)
    with pytest.raises(fv.InputError, match="poses"):
        ColmapPipeline(tmp_path / "e", truth, fv.Camera(64, 48, 60.0), poses="magic")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=900)


@pytest.fixture(scope="module")
def nbv_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("run") / "nbv"
    p = run_cli("nbv", "--terrain", "valley", "--resolution", "10", "--candidates", "30", "--select", "8",
                "--width", "360", "--height", "270", "--eval-resolution", "4", "--evaluator", "none", "--quiet",
                "--out", d)
    assert p.returncode == 0, p.stderr
    return d


def test_evaluate_and_validate_cli(nbv_run):
    p = run_cli("evaluate", nbv_run, "--evaluator", "fast", "--every", "4", "--emax", "0.5", "1.0", "--quiet")
    assert p.returncode == 0, p.stderr
    rows = (nbv_run / "eval_fast.csv").read_text().splitlines()
    assert rows[0].startswith("n_images,e_max,precision,completeness")
    assert len(rows) == 1 + 2 * 2
    assert (nbv_run / "error_map_fast.png").stat().st_size > 1000
    v = run_cli("validate", nbv_run, "--evaluator", "fast", "--quiet")
    assert v.returncode == 0, v.stderr
    assert "Spearman" in v.stdout and (nbv_run / "validate_fast.csv").is_file()


def test_the_fast_judge_takes_the_image_scale(nbv_run, tmp_path):
    """--image-scale makes the fast judge model the camera at that resolution (what COLMAP
    renders), recorded in the table; the default is the camera's own."""
    import csv
    import shutil

    from fisherview.jobs.common import make_fast_evaluator
    from fisherview.jobs.evaluate_job import judged_config, load_views
    from fisherview.scenario import camera_from_config
    d = tmp_path / "nbv"
    shutil.copytree(nbv_run, d)
    cfg, (P, R) = judged_config(d), load_views(d)
    expect = {}
    for scale in (1.0, 0.25):
        cam = camera_from_config(cfg["camera"])
        ev = make_fast_evaluator(cfg, cam.scaled(scale) if scale != 1 else cam)
        m = ev.evaluate(P, R, e_max=(1.0,))[0][0]
        expect[scale] = (m.completeness, m.n_reconstructed)
        p = run_cli("evaluate", d, "--evaluator", "fast", "--every", "100", "--emax", "1.0", "--image-scale",
                    str(scale), "--quiet")
        assert p.returncode == 0, p.stderr
        with open(d / "eval_fast.csv", newline="") as fh:
            (row,) = list(csv.DictReader(fh))
        assert float(row["image_scale"]) == scale
        assert float(row["completeness"]) == pytest.approx(expect[scale][0], abs=1e-12)
        assert int(row["n_reconstructed"]) == expect[scale][1]
    assert expect[0.25][1] < expect[1.0][1]          # a quarter of the pixels reconstructs less
    # the plain name holds the latest judgement; each scale's is kept under its own name
    for scale in (1.0, 0.25):
        with open(d / f"eval_fast_x{scale:g}.csv", newline="") as fh:
            (row,) = list(csv.DictReader(fh))
        assert float(row["image_scale"]) == scale and int(row["n_reconstructed"]) == expect[scale][1]
    e1, e4 = np.load(d / "error_fast_x1.npy"), np.load(d / "error_fast_x0.25.npy")
    assert np.isfinite(e4).sum() < np.isfinite(e1).sum()
    np.testing.assert_array_equal(np.load(d / "error_fast.npy"), e4)


def test_validate_a_prefix_of_the_flight(nbv_run):
    """--images N bounds and judges the first N images only, into files of their own:
    the whole flight's are untouched, and the prefix's judge equals evaluate --max-images N."""
    import json
    run_cli("validate", nbv_run, "--evaluator", "fast", "--quiet")
    whole = (nbv_run / "validate_fast.json").read_text()
    err_whole = np.load(nbv_run / "error_fast.npy")
    v = run_cli("validate", nbv_run, "--evaluator", "fast", "--images", "4", "--quiet")
    assert v.returncode == 0, v.stderr
    assert "first 4 images" in v.stdout
    r = json.loads((nbv_run / "validate_fast_n4.json").read_text())
    assert r["n_images"] == 4 and (nbv_run / "validate_fast_n4.csv").is_file()
    assert (nbv_run / "validate_fast.json").read_text() == whole
    np.testing.assert_array_equal(np.load(nbv_run / "error_fast.npy"), err_whole)
    err4 = np.load(nbv_run / "error_fast_n4.npy")
    assert np.isfinite(err4).sum() < np.isfinite(err_whole).sum()     # 4 of 8 views reconstruct less
    for bad, words in ((["--images", "1"], "at least 2"), (["--images", "99"], "only 8 images")):
        b = run_cli("validate", nbv_run, "--evaluator", "fast", *bad, "--quiet")
        assert b.returncode == 2 and b.stderr.startswith("error:") and words in b.stderr, b.stderr


def test_validate_bounds_the_images_the_error_map_judged(nbv_run, tmp_path):
    """After ``evaluate --max-images N`` the error map is of N images: validate compares it
    with the bound of those N (as ``--images N`` does), not with the whole flight's."""
    import json
    import shutil
    d = tmp_path / "nbv"
    shutil.copytree(nbv_run, d)
    p = run_cli("evaluate", d, "--evaluator", "fast", "--max-images", "4", "--every", "4", "--quiet")
    assert p.returncode == 0, p.stderr
    v = run_cli("validate", d, "--evaluator", "fast", "--quiet")
    assert v.returncode == 0, v.stderr
    assert "first 4 images" in v.stdout
    plain = json.loads((d / "validate_fast.json").read_text())
    run_cli("validate", d, "--evaluator", "fast", "--images", "4", "--quiet")
    prefix = json.loads((d / "validate_fast_n4.json").read_text())
    assert plain["n_images"] == prefix["n_images"] == 4
    for k in ("spearman", "n_cells", "calibration", "complete_fraction_reconstructed"):
        np.testing.assert_equal(plain[k], prefix[k])


def test_ideal_spearman_is_a_ceiling_that_grows_with_the_bounds_spread():
    from fisherview.jobs.evaluate_job import ideal_spearman
    rng = np.random.default_rng(1)
    wide, narrow = rng.uniform(0.05, 1.0, 4000), rng.uniform(0.45, 0.55, 4000)
    one, many = np.ones(4000, int), np.full(4000, 25)
    assert ideal_spearman(wide, many) > 0.9                      # 25 samples per cell pin its RMS down
    assert ideal_spearman(wide, one) < ideal_spearman(wide, many)  # one sample per cell: a half-normal draw
    flat = 0.3 + 1e-6 * rng.uniform(size=4000)
    assert abs(ideal_spearman(flat, many)) < 0.06                # a bound that hardly varies ranks nothing
    assert ideal_spearman(narrow, one) < 0.2
    assert ideal_spearman(wide, many, seed=3) == ideal_spearman(wide, many, seed=3)
    assert np.isnan(ideal_spearman(wide[:5], many[:5]))


def test_evaluate_colmap_cli_small(nbv_run):
    p = run_cli("evaluate", nbv_run, "--evaluator", "colmap", "--max-images", "6", "--every", "6",
                "--poses", "known", "--quiet")
    assert p.returncode == 0, p.stderr
    from fisherview.io.runs import read_csv
    rows = read_csv(nbv_run / "eval_colmap.csv")
    assert len(rows) == 1 and rows[0]["poses"] == "known" and float(rows[0]["registered_fraction"]) == 1.0
    assert int(rows[0]["n_points"]) > 50
    assert (nbv_run / "colmap" / "scale1" / "database.db").is_file()


@pytest.mark.parametrize("setup,words", [
    ("empty", "not a fisherview run"),
    ("noviews", "missing views.csv"),
    ("blind", "see nothing"),
])
def test_evaluate_bad_input(tmp_path, nbv_run, setup, words):
    d = tmp_path / "r"
    d.mkdir()
    if setup != "empty":
        (d / "config.yaml").write_text((nbv_run / "config.yaml").read_text())
    if setup == "blind":
        # one view looking at the sky
        (d / "views.csv").write_text("order,x,y,z,qw,qx,qy,qz\n0,562600,5183600,2500,1,0,0,0\n")
    p = run_cli("evaluate", d, "--quiet")
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().startswith("error:") and words in p.stderr


def test_interrupted_colmap_evaluation_resumes_to_the_same_result(tmp_path, nbv_run):
    import shutil
    import signal
    import time
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        for f in ("config.yaml", "views.csv"):
            shutil.copy(nbv_run / f, d / f)
    args = ["evaluate", "--evaluator", "colmap", "--max-images", "6", "--every", "3", "--image-scale", "0.5", "--quiet"]
    ref = run_cli(args[0], a, *args[1:])
    assert ref.returncode == 0, ref.stderr
    proc = subprocess.Popen([sys.executable, "-m", "fisherview.cli", args[0], str(b), *args[1:]],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    images = b / "colmap" / "scale0.5" / "images"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if images.is_dir() and len(list(images.glob("img*.png"))) >= 2:
            break
        time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=300)
    assert not (b / "eval_colmap.csv").exists() or proc.returncode == 0
    # SIGTERM is an exception in Python: the image being written is removed, none is left half-written
    assert not list(images.glob(".tmp-*"))
    for p in images.glob("img*.png"):
        from PIL import Image
        Image.open(p).verify()  # every finished image is whole
    again = run_cli(args[0], b, *args[1:])
    assert again.returncode == 0, again.stderr
    assert (b / "eval_colmap.csv").read_text() == (a / "eval_colmap.csv").read_text()


def test_orthophoto_in_another_crs_is_reprojected_to_the_dem_grid(tmp_path):
    import rasterio
    from rasterio.transform import from_origin
    from fisherview.jobs.common import ortho_for as _ortho_for
    from pyproj import Transformer
    truth = fv.Terrain.flat((600000, 5200000, 601000, 5201000), 10.0, crs="EPSG:32632")
    tf = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)
    lon0, lat0 = tf.transform(599900, 5201100)
    lon1, lat1 = tf.transform(601100, 5199900)
    w, h = 200, 200
    rgb = np.zeros((3, h, w), dtype=np.uint8)
    rgb[0] = 200  # a red orthophoto
    p = tmp_path / "ortho.tif"
    with rasterio.open(p, "w", driver="GTiff", width=w, height=h, count=3, dtype="uint8", crs="EPSG:4326",
                       transform=from_origin(lon0, lat0, (lon1 - lon0) / w, (lat0 - lat1) / h)) as dst:
        dst.write(rgb)
    o = _ortho_for({"terrain": "x.tif", "ortho": str(p)}, truth)
    img = o.rgb
    assert img.shape == truth.shape + (3,) and o.bounds == truth.bounds
    assert np.all(img[..., 0] == 200) and np.all(img[..., 1] == 0)
    # the source's pixel (1200 m / 200 px = 6 m), not the 10 m grid it was resampled to
    assert 5.0 < o.pixel_m < 7.0
    bad = tmp_path / "gray.tif"
    with rasterio.open(bad, "w", driver="GTiff", width=4, height=4, count=1, dtype="uint8", crs="EPSG:4326",
                       transform=from_origin(lon0, lat0, 0.01, 0.01)) as dst:
        dst.write(np.zeros((1, 4, 4), np.uint8))
    with pytest.raises(fv.InputError, match="3 colour bands"):
        _ortho_for({"terrain": "x.tif", "ortho": str(bad)}, truth)


def test_rendering_unavailable_names_the_missing_package(monkeypatch):
    import builtins
    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "moderngl":
            raise ImportError("no moderngl")
        return real(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", fake)
    ok, why = rendering_available()
    assert not ok and "moderngl" in why and "make install" in why


def test_rendering_is_band_limited_noisy_and_blurred_as_stated():
    """A view from 300 m sees less fine detail than one from 100 m (no aliasing: the
    texture's octaves below 2 pixels fade out); sensor noise is seeded; motion blur
    follows ground speed x exposure over the pixel footprint."""
    from fisherview.evaluation.render import EXPOSURE_S
    t = fv.Terrain.flat((0, 0, 1200, 1200), 2.0, elevation=100.0)
    cam = fv.Camera(320, 240, 60.0)
    r = TerrainRenderer(t, cam, crop_m=None)
    R = fv.Viewpoint.nadir((0, 0, 0), 90).world_from_camera

    def fine_energy(agl):
        img = r.render((600, 600, 100 + agl), R).astype(float).mean(axis=2)
        # high-pass at the scale of 2 pixels of the 100 m view, on a 30 m patch in the middle
        gsd = agl / cam.focal_px
        c = int(round(15.0 / gsd))
        patch = img[120 - c:120 + c, 160 - c:160 + c]
        from scipy.ndimage import zoom
        p = zoom(patch, 60.0 / patch.shape[0], order=1)  # same ground sampling for both
        return float(np.var(p - __import__("scipy.ndimage", fromlist=["uniform_filter"]).uniform_filter(p, 3)))
    assert fine_energy(300) < 0.5 * fine_energy(100)
    a = r.render((600, 600, 200), R, noise_seed=[1, 2])
    b = r.render((600, 600, 200), R, noise_seed=[1, 2])
    c = r.render((600, 600, 200), R, noise_seed=[1, 3])
    clean = r.render((600, 600, 200), R)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0.5 < np.std(a.astype(float) - clean) < 5.0
    dx, dy = r.blur_length_px((600, 600, 200), R, np.array([0.0, 15.0, 0.0]))
    assert abs(np.hypot(dx, dy) - 15.0 * EXPOSURE_S * cam.focal_px / 100.0) < 1e-9
    blurred = r.render((600, 600, 200), R, velocity=np.array([0.0, 2000.0, 0.0]))  # a streak of ~11 px
    g = blurred.astype(float).mean(axis=2)
    g0 = clean.astype(float).mean(axis=2)
    gy, gx = np.abs(np.diff(g, axis=0)).mean(), np.abs(np.diff(g, axis=1)).mean()
    gy0, gx0 = np.abs(np.diff(g0, axis=0)).mean(), np.abs(np.diff(g0, axis=1)).mean()
    # image top is north for yaw 90: motion along y smears the image along its columns
    assert abs(gy0 - gx0) < 0.1 * gx0  # the texture itself is isotropic
    assert gy < 0.8 * gx and gy < 0.6 * gy0
    r.release()


def test_detail_layer_starts_at_the_source_orthophotos_pixel_not_the_grids():
    """A 5 m orthophoto resampled to a 1 m grid carries nothing between 1 m and 10 m: the
    fine-detail layer must supply those wavelengths (it did not when it started at the
    grid's 1 m), and nothing changes where the source is as fine as the grid."""
    from scipy.ndimage import gaussian_filter
    t = fv.Terrain.flat((0, 0, 600, 600), 1.0, elevation=100.0)
    cam = fv.Camera(320, 240, 60.0)
    flat = np.full(t.shape + (3,), 120, dtype=np.uint8)  # a uniform photo: all detail is the layer's
    R = fv.Viewpoint.nadir((0, 0, 0), 90).world_from_camera
    agl = 150.0  # ~0.55 m pixels: octaves from ~2 m up are resolved

    def band_energy(pixel_m):
        r = TerrainRenderer(t, cam, Orthophoto(flat, t.bounds, pixel_m), crop_m=None)
        g = r.render((300, 300, 100 + agl), R).astype(float).mean(axis=2)
        r.release()
        gsd = agl / cam.focal_px
        # wavelengths of ~2.5-10 m: difference of Gaussians at 1 m and 4 m on the ground
        return float(np.var(gaussian_filter(g, 1.0 / gsd) - gaussian_filter(g, 4.0 / gsd)))
    assert band_energy(5.0) > 3.0 * band_energy(1.0)
    with pytest.raises(fv.InputError, match="pixel size"):
        TerrainRenderer(t, cam, Orthophoto(flat, t.bounds, float("nan")), crop_m=None)
