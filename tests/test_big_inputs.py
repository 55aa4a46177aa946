"""Real-size inputs on tiny rasters: window reads, streaming info, memory estimates,
elevation plausibility (issue 18)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin
from shapely.geometry import box

import fisherview as fv
from fisherview import budget
from fisherview.errors import InputError
from fisherview.io.geotiff import dem_info

PY = sys.executable


def run_cli(*args, env=None):
    return subprocess.run([PY, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True, timeout=600,
                          env={**os.environ, **(env or {})})


def one_error(p):
    lines = p.stderr.strip().splitlines()
    return p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in p.stderr


def write_tif(path, data, crs="EPSG:2056", x0=2780000.0, y0=1190000.0, res=10.0, nodata=None, tiled=False,
              overviews=()):
    extra = dict(tiled=True, blockxsize=32, blockysize=32, compress="deflate") if tiled else {}
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
                       dtype="float32", crs=crs, transform=from_origin(x0, y0, res, res), nodata=nodata,
                       **extra) as dst:
        dst.write(data.astype(np.float32), 1)
        if overviews:
            dst.build_overviews(list(overviews), rasterio.enums.Resampling.average)
    return path


def hills(ny, nx, seed=0):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:ny, 0:nx]
    return 1500 + 40 * np.sin(x / 9.0) * np.cos(y / 13.0) + 0.2 * x + rng.uniform(0, 1, (ny, nx))


@pytest.fixture
def big(tmp_path):
    """120 x 160 cells at 10 m (1.6 x 1.2 km), a few nodata cells."""
    data = hills(120, 160)
    data[5:9, 100:104] = -9999.0
    return write_tif(tmp_path / "dem.tif", data, nodata=-9999.0, tiled=True)


def _subgrid(full, w):
    j0 = int(round((w.y0 - full.y0) / full.resolution))
    i0 = int(round((w.x0 - full.x0) / full.resolution))
    assert abs(w.x0 - (full.x0 + i0 * full.resolution)) < 1e-6 and abs(w.y0 - (full.y0 + j0 * full.resolution)) < 1e-6
    return full.elevation[j0:j0 + w.shape[0], i0:i0 + w.shape[1]]


@pytest.mark.parametrize("res", [None, 5.0, 25.0])
def test_window_read_is_the_subgrid_of_the_whole_file_read(big, res):
    full = fv.read_terrain(big, resolution=res)
    assert full.source_window.whole_file
    cx, cy = 2780000.0 + 800, 1190000.0 - 600
    roi = box(cx - 100, cy - 80, cx + 120, cy + 100)
    w = fv.read_terrain(big, resolution=res, roi=roi, geofence_margin_m=150, sight_margin_m=50)
    np.testing.assert_array_equal(_subgrid(full, w), w.elevation)  # same cells, same values (NaN included)
    x0, y0, x1, y1 = w.bounds
    rx0, ry0, rx1, ry1 = roi.bounds
    # the window covers the ROI's box + both margins, by less than a cell more
    r = w.resolution
    for got, want in ((rx0 - x0, 200), (x1 - rx1, 200), (ry0 - y0, 200), (y1 - ry1, 200)):
        assert want - 1e-6 <= got < want + r + 1e-6
    sw = w.source_window
    assert not sw.whole_file and (sw.file_width, sw.file_height) == (160, 120)
    assert sw.width < 160 and sw.height < 120
    d = sw.to_dict()
    assert json.loads(json.dumps(d)) == d and d["crs"] == "EPSG:2056"
    # the window is where the pixels came from: its bounds contain the terrain's
    bx0, by0, bx1, by1 = sw.bounds
    assert bx0 <= x0 + 1e-6 and by0 <= y0 + 1e-6 and bx1 >= x1 - 1e-6 and by1 >= y1 - 1e-6
    # the truth at another resolution covers the same ground
    assert w.with_roi(w.roi_mask).source_window == sw


def test_window_is_clipped_at_the_file_edge(big):
    roi = box(2780000.0 + 10, 1190000.0 - 90, 2780000.0 + 100, 1190000.0 - 10)  # NW corner
    w = fv.read_terrain(big, roi=roi)
    sw = w.source_window
    assert (sw.col_off, sw.row_off) == (0, 0) and 0 < sw.width < 160 and 0 < sw.height < 120
    assert w.roi_area_m2 == pytest.approx(90 * 80, rel=0.2)


def test_degrees_dem_window_is_reprojected_like_the_whole_file(tmp_path):
    y, x = np.mgrid[0:150, 0:200]
    p = write_tif(tmp_path / "deg.tif", 1000 + 2.0 * x + y + 5 * np.sin(x / 7.0), crs="EPSG:4326", x0=9.8,
                  y0=46.82, res=0.0002)
    full = fv.read_terrain(p)
    assert full.crs == "EPSG:32632" and full.source_crs == "EPSG:4326"
    x0, y0, x1, y1 = full.bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    w = fv.read_terrain(p, roi=box(cx - 100, cy - 100, cx + 100, cy + 100), geofence_margin_m=200,
                        sight_margin_m=0)
    assert w.crs == full.crs and w.resolution == full.resolution and w.shape[0] < full.shape[0]
    # the same cells; values agree to GDAL's approximate transformer (1/8 pixel, here at
    # most 2.7 m of height per pixel), which is fitted over the area reprojected
    diff = np.abs(_subgrid(full, w) - w.elevation)
    assert diff.max() < 0.125 * 2.8 and np.median(diff) < 0.05
    assert np.isfinite(w.elevation).all()
    assert not w.source_window.whole_file and w.source_window.crs == "EPSG:4326"


def test_coarse_cells_read_from_an_overview(tmp_path):
    data = hills(256, 256)
    p = write_tif(tmp_path / "ov.tif", data, res=2.0, tiled=True, overviews=(2, 4, 8))
    full = fv.read_terrain(p, resolution=8.0)
    assert full.source_window.overview == 4  # the coarsest overview no coarser than the cells
    nov = write_tif(tmp_path / "nov.tif", data, res=2.0, tiled=True)
    ref = fv.read_terrain(nov, resolution=8.0)
    assert ref.source_window.overview == 1
    assert full.shape == ref.shape
    np.testing.assert_allclose(full.elevation, ref.elevation, atol=0.5)  # an average of averages
    fine = fv.read_terrain(p, resolution=3.0)  # not much coarser: the full-resolution pixels
    assert fine.source_window.overview == 1


def test_dem_info_streams_and_agrees_with_the_terrain(big):
    t = fv.read_terrain(big)
    for strip in (1, 700, 1 << 22):  # strips of one block row, several, the whole file
        d = dem_info(big, strip_cells=strip)
        assert d["size"] == (160, 120) and d["cells"] == 160 * 120
        assert d["valid_cells"] == int(np.isfinite(t.elevation).sum()) == 160 * 120 - 16
        assert d["elevation"] == pytest.approx(t.elevation_range)
        assert "window" not in d
    d5 = dem_info(big, resolution=5.0, strip_cells=1000)
    t5 = fv.read_terrain(big, resolution=5.0)
    assert d5["size"] == (t5.shape[1], t5.shape[0])
    assert d5["valid_cells"] == int(np.isfinite(t5.elevation).sum())
    assert d5["elevation"] == pytest.approx(t5.elevation_range)


def test_info_with_roi_says_which_window(big, tmp_path):
    from pyproj import Transformer
    tf = Transformer.from_crs("EPSG:2056", "EPSG:4326", always_xy=True)
    cx, cy = 2780000.0 + 800, 1190000.0 - 600
    ring = [tf.transform(cx + dx, cy + dy) for dx, dy in [(-50, -50), (50, -50), (50, 50), (-50, 50), (-50, -50)]]
    gj = tmp_path / "roi.geojson"
    gj.write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    p = run_cli("info", big, "--roi", gj)
    assert p.returncode == 0, p.stderr
    lines = {ln.split(":")[0]: ln for ln in p.stdout.splitlines()}
    assert "size:           160 x 120 cells" in p.stdout and "valid cells:    19184 of 19200" in p.stdout
    assert "window" in lines and "ROI + 560 m" in lines["window"] and "of 160 x 120 px" in lines["window"]
    assert "ROI area:       1.00 ha" in p.stdout
    # the run folder says which window the run read: the same one info reports
    out = tmp_path / "run"
    p = run_cli("nbv", "--terrain", big, "--roi", gj, "--select", "2", "--candidates", "5", "--width", "120",
                "--height", "90", "--evaluator", "none", "--quiet", "--out", out)
    assert p.returncode == 0, p.stderr
    doc = json.loads((out / "terrain.json").read_text())
    w = doc["source_window"]
    assert doc["window"].startswith(f"cols {w['col_off']}..{w['col_off'] + w['width']}, rows ")
    assert (w["file_width"], w["file_height"], w["overview"]) == (160, 120, 1) and w["crs"] == "EPSG:2056"
    # it holds the ROI + 560 m that info reports (clipped to the file), and not the whole file
    lo, hi = cx - 50 - 560, cx + 50 + 560
    assert w["bounds"][0] <= lo and w["bounds"][2] >= hi and w["bounds"][3] == 1190000.0
    # the planning grid lies inside the window read
    gx1 = doc["x0"] + doc["resolution_m"] * doc["grid_shape"][1]
    assert w["width"] < 160 and w["bounds"][0] <= doc["x0"] and gx1 <= w["bounds"][2] and doc["roi_cells"] > 0
    p = run_cli("info", big)
    assert p.returncode == 0 and "window:" not in p.stdout


def test_centimetre_dem_is_named_not_called_nodata(tmp_path):
    p = write_tif(tmp_path / "cm.tif", 150000 + 1000 * np.random.default_rng(0).random((30, 30)))
    with pytest.raises(InputError, match=r"DEM elevations 15\d{4}\.\.15\d{4} are outside -500\.\.9000 m: "
                                         r"are they in centimetres or feet\?"):
        fv.read_terrain(p)
    proc = run_cli("info", p)
    assert one_error(proc) and "centimetres or feet" in proc.stderr, proc.stderr
    feet = write_tif(tmp_path / "ft.tif", np.full((10, 10), 30000.0))
    with pytest.raises(InputError, match="centimetres or feet"):
        fv.read_terrain(feet)
    # an undeclared -9999 is named as such
    d = np.full((10, 10), 1200.0)
    d[0, 0] = -9999.0
    with pytest.raises(InputError, match="-9999 may be an undeclared nodata value"):
        fv.read_terrain(write_tif(tmp_path / "undeclared.tif", d))
    # float32 -3.4e38 without a declared nodata is still nodata
    d[0, 0] = np.finfo(np.float32).min
    t = fv.read_terrain(write_tif(tmp_path / "f32min.tif", d))
    assert np.isnan(t.elevation).sum() == 1


def test_budget_model_and_ladder():
    e = budget.GridExtent((1000.0, 1000.0), (400.0, 400.0))
    assert e.cells(10.0) == (10_000, 1_600)
    grids = lambda r: budget.planning_bytes(e, r) - budget.RUNTIME_BYTES  # noqa: E731
    assert grids(1.0) == pytest.approx(100 * grids(10.0), rel=1e-9)  # bytes per cell
    assert budget.truth_bytes(e, 1.0) < budget.planning_bytes(e, 1.0)
    need = budget.planning_bytes(e, 0.01)
    with pytest.raises(InputError) as ei:
        budget.check_fits(lambda r: budget.planning_bytes(e, r), 0.01, limit=2 * budget.GIB)
    msg = str(ei.value)
    assert msg.startswith(f"resolution 0.01 m needs {budget.format_bytes(need)} for this ROI window")
    # the nearest feasible round value: the finest ladder step that fits
    fit = [r for r in budget.RESOLUTION_LADDER if budget.planning_bytes(e, r) <= 2 * budget.GIB][0]
    assert f"; {fit:g} m needs {budget.format_bytes(budget.planning_bytes(e, fit))}" in msg
    coarser = budget.RESOLUTION_LADDER[budget.RESOLUTION_LADDER.index(fit) - 1]
    assert budget.planning_bytes(e, coarser) > 2 * budget.GIB
    assert budget.check_fits(lambda r: budget.planning_bytes(e, r), 5.0, limit=2 * budget.GIB) > 0
    with pytest.raises(InputError, match="even 1000 m does not fit"):
        budget.check_fits(lambda r: 10 ** 12, 5.0, limit=1)
    assert budget.format_bytes(107 * budget.GIB) == "~107 GiB"
    assert budget.format_bytes(1.4 * 1024 * budget.GIB) == "~1.4 TiB"
    assert budget.format_bytes(0.31 * budget.GIB) == "~0.31 GiB"


def test_judge_memory_is_the_largest_of_its_phases_and_the_images_bound_the_surface():
    """budget.truth_bytes: building the truth, building the landmarks, one evaluation (the
    Delaunay surface of the reconstructed landmarks) and the error-map picture; a short
    flight cannot reconstruct every landmark of a large ROI, a long one can."""
    e = budget.GridExtent((3120.0, 3120.0), (2000.0, 2000.0))      # the 4 km² benchmark window
    n, w = e.cells(1.0)
    marks = 2 * w
    detected = lambda h: 2.0 * min(1.0, (31.0 / h) ** 1.75)  # noqa: E731 - per m², saturated below 31 m
    def images(n_img, path):
        return budget.JudgedImages(n_img, 1440 * 1080, (2.0, 1.5), (30.0, 400.0), detected, path)
    short, long_ = images(61, 1800.0), images(2801, 84_000.0)
    assert 0 < short.surface_points(2.0) < 0.05 * marks            # a 60 m strip 1.8 km long, at most
    assert long_.surface_points(2.0) >= marks                       # every landmark
    # a hand check: the strip at the saturation height holds 2 landmarks per m²
    assert short.surface_points(2.0) == pytest.approx(2.0 * (1800.0 * 2 * 31.0 + 3 * 31.0 ** 2), rel=0.05)
    worst = budget.truth_bytes(e, 1.0)                              # no bound: every landmark reconstructed
    assert worst >= (n * budget.TRUTH_KEPT_BYTES_PER_CELL + marks * (budget.LANDMARK_BYTES
                     + budget.EVAL_BYTES_PER_LANDMARK + budget.SURFACE_BYTES_PER_POINT))
    assert budget.truth_bytes(e, 1.0, short) < worst < budget.truth_bytes(e, 1.0, long_)   # + the z-buffers
    pictures = n * (budget.TRUTH_KEPT_BYTES_PER_CELL + 8 + budget.PICTURE_BYTES_PER_CELL) + marks * budget.LANDMARK_BYTES
    assert budget.truth_bytes(e, 1.0, images(0, 0.0)) == pictures  # no image: the picture is the peak
    # a small ROI in a large window: the picture of the whole window, more than building it
    small = budget.GridExtent((1520.0, 1520.0), (400.0, 400.0), 1.0)
    ns, ws = small.cells(1.0)
    assert budget.truth_bytes(small, 1.0, images(0, 0.0)) == (ns * (budget.TRUTH_KEPT_BYTES_PER_CELL + 8 +
                                                                   budget.PICTURE_BYTES_PER_CELL)
                                                             + 2 * ws * budget.LANDMARK_BYTES)
    assert budget.truth_bytes(small, 1.0, images(0, 0.0)) > ns * budget.TERRAIN_BYTES_PER_CELL


def test_survey_images_bound_the_judge_from_the_configuration():
    from fisherview.config import SurveyConfig
    from fisherview.scenario import check_budget, judged_images
    d = SurveyConfig().to_dict()                                    # valley, 400 s, 15 m/s, images every 2 s
    im = judged_images(d)
    assert im.n_images == 201 and im.path_m == pytest.approx(6000.0) and im.heights_m == (30.0, 400.0)
    assert im.footprint_per_m == pytest.approx((2.0, 1.5))
    assert im.detected_per_m2(100.0) < im.detected_per_m2(30.0)     # finer pixels, more features
    assert judged_images({**d, "wind": "5"}).path_m == pytest.approx(8000.0)
    assert judged_images({k: v for k, v in d.items() if k != "command"}) is None
    short = {**d, "duration_s": 20.0}
    assert check_budget(short) < check_budget(d)                    # fewer z-buffers, fewer landmarks


@pytest.mark.parametrize("key,value", [("eval", 0.1), ("resolution", 0.5)])
def test_refusals_name_a_setting_that_fits(monkeypatch, key, value):
    """The nearest setting a refusal names is one the same check accepts (the judge's
    phases and the images' bound included), with the memory the message says."""
    import re
    from fisherview.config import SurveyConfig
    from fisherview.scenario import check_budget
    monkeypatch.setenv("FISHERVIEW_MEMORY_GIB", "1.0")
    d = SurveyConfig().to_dict()
    def at(r):
        if key == "eval":
            return {**d, "evaluation": {**d["evaluation"], "resolution": r}}
        return {**d, "resolution": r}
    with pytest.raises(InputError) as ei:
        check_budget(at(value))
    msg = str(ei.value)
    m = re.search(r"; ([0-9.]+) m needs (~[0-9.]+ GiB)$", msg)
    assert m and msg.startswith(("evaluation resolution" if key == "eval" else "resolution") + f" {value:g} m needs"), msg
    r = float(m.group(1))
    need = check_budget(at(r))                                      # accepted
    assert need <= budget.GIB and budget.format_bytes(need) == m.group(2)


def test_memory_limit_from_the_machine_or_the_environment(monkeypatch):
    monkeypatch.delenv("FISHERVIEW_MEMORY_GIB", raising=False)
    total = budget.machine_memory_bytes()
    assert total > 0 and budget.memory_limit_bytes() == int(budget.SAFETY_FRACTION * total)
    monkeypatch.setenv("FISHERVIEW_MEMORY_GIB", "0.5")
    assert budget.memory_limit_bytes() == budget.GIB // 2
    monkeypatch.setenv("FISHERVIEW_MEMORY_GIB", "lots")
    with pytest.raises(InputError, match="FISHERVIEW_MEMORY_GIB"):
        budget.memory_limit_bytes()


def test_dem_too_fine_for_memory_is_refused_before_reading(big, monkeypatch):
    monkeypatch.setenv("FISHERVIEW_MEMORY_GIB", "0.5")
    from fisherview.scenario import terrain_from_spec
    with pytest.raises(InputError, match=r"^resolution 1 m needs ~1.\d GiB for this ROI window, more than the "
                                         r"~0.5 GiB this machine allows; 5 m needs ~0.4\d GiB$"):
        terrain_from_spec(str(big), 1.0)
    assert terrain_from_spec(str(big), 5.0).shape == (240, 320)


@pytest.mark.parametrize("cmd,extra", [("nbv", ["--select", "3", "--candidates", "5"]),
                                       ("survey", ["--duration", "20"])])
def test_impossible_resolution_is_refused_with_the_nearest_feasible(tmp_path, cmd, extra):
    out = tmp_path / "run"
    p = run_cli(cmd, "--terrain", "valley", "--resolution", "0.01", "--quiet", "--evaluator", "none", *extra,
                "--out", out)
    assert one_error(p), p.stderr
    assert "error: resolution 0.01 m needs ~" in p.stderr and "for this ROI window" in p.stderr
    assert " m needs ~" in p.stderr.split(";")[1]
    assert not out.exists() or not any(out.iterdir())


def test_impossible_evaluation_resolution_is_refused():
    from fisherview.scenario import truth_terrain
    with pytest.raises(InputError, match=r"evaluation resolution 0.01 m needs .*; \d+(\.\d+)? m needs"):
        truth_terrain({"terrain": "valley", "resolution": 5.0, "evaluation": {"resolution": 0.01}})
    with pytest.raises(InputError, match=r"^resolution 0.001 m needs"):
        from fisherview.scenario import terrain_from_spec
        terrain_from_spec("flat", 0.001)


def test_truth_covers_the_planning_window(big):
    from fisherview.scenario import terrain_from_config, truth_terrain
    roi = box(2780000.0 + 700, 1190000.0 - 700, 2780000.0 + 900, 1190000.0 - 500)
    cfg = {"terrain": str(big), "resolution": 10.0, "roi": roi, "safety": {"geofence_margin_m": 100.0},
           "evaluation": {"resolution": 5.0}}
    plan = terrain_from_config(cfg)
    truth = truth_terrain(cfg)
    assert truth.resolution == 5.0 and plan.resolution == 10.0
    assert truth.source_window.width <= plan.source_window.width + 4
    for a, b in zip(plan.bounds, truth.bounds):
        assert abs(a - b) <= 10.0
    assert plan.bounds[2] - plan.bounds[0] == pytest.approx(200 + 2 * (100 + 160), abs=10)


def test_check_budget_refuses_before_any_work(big):
    from fisherview.scenario import check_budget
    ok = {"terrain": "valley", "resolution": 5.0, "evaluation": {"resolution": 1.0, "evaluator": "fast"}}
    assert 0 < check_budget(ok) < 2 * budget.GIB
    with pytest.raises(InputError, match="^evaluation resolution 0.01 m needs"):
        check_budget({**ok, "evaluation": {"resolution": 0.01}})
    assert check_budget({**ok, "evaluation": {"resolution": 0.01, "evaluator": "none"}}) > 0
    roi = box(2780000.0 + 700, 1190000.0 - 700, 2780000.0 + 900, 1190000.0 - 500)
    dem = {"terrain": str(big), "resolution": 10.0, "roi": roi, "evaluation": {"resolution": 1.0}}
    from fisherview.io.geotiff import window_extent
    ext, res = window_extent(big, 10.0, roi)
    assert res == 10.0 and ext.map_m[0] == pytest.approx(200 + 2 * 560, abs=10)
    assert check_budget(dem) == budget.planning_bytes(ext, 10.0) + budget.truth_bytes(window_extent(big, 1.0, roi)[0], 1.0)
    with pytest.raises(InputError, match="^resolution 0.001 m needs"):
        check_budget({**dem, "resolution": 0.001})


def test_core_does_not_import_io():
    """terrain and budget are pure: no import of fisherview.io, rasterio or file access."""
    import ast
    from pathlib import Path
    src = Path(fv.__file__).parent
    for name in ("terrain.py", "budget.py"):
        tree = ast.parse((src / name).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                mod = ("." * node.level) + (node.module or "")
                assert not mod.lstrip(".").startswith(("io", "rasterio")), (name, mod)
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith(("rasterio", "fisherview.io")) for a in node.names), name
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id != "open", name
    assert not hasattr(fv.Terrain, "from_geotiff")


def test_truncated_dem_and_roi_smaller_than_a_cell(tmp_path):
    good = write_tif(tmp_path / "good.tif", hills(40, 50))
    trunc = tmp_path / "trunc.tif"
    trunc.write_bytes(good.read_bytes()[:300])
    with pytest.raises(InputError, match="damaged or truncated"):
        fv.read_terrain(trunc)
    from fisherview.scenario import terrain_from_spec
    x, y = 562000.0 + 591, 5183000.0 + 606
    with pytest.raises(InputError, match=r"holds no cell centre of the 10 m grid"):
        terrain_from_spec("valley", 10.0, box(x + 1, y + 1, x + 4, y + 4))
