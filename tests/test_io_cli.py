"""GeoTIFF / ROI reading and the command line's bad-input contract."""

import json
import subprocess
import sys

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

import fisherview as fv
from conftest import dem

PY = sys.executable


def run_cli(*args, cwd=None):
    return subprocess.run([PY, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def write_tif(path, data, crs="EPSG:21781", x0=700000.0, y0=200000.0, res=10.0, nodata=None):
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
                       dtype="float32", crs=crs, transform=from_origin(x0, y0, res, res), nodata=nodata) as dst:
        dst.write(data.astype(np.float32), 1)
    return path


def assert_one_error_line(proc):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "Traceback" not in proc.stderr


def test_read_real_dem_and_known_centre():
    p = dem("davosdorf.tif")
    t = fv.read_terrain(p)
    assert t.crs == "EPSG:21781" and t.resolution == 10.0 and t.shape == (495, 559)
    with rasterio.open(p) as src:
        top = src.read(1)[0, 0]
    assert t.elevation[-1, 0] == pytest.approx(top)  # south-up: file row 0 is our last row
    t5 = fv.read_terrain(p, resolution=5.0)
    assert t5.resolution == 5.0 and abs(t5.shape[0] - 990) <= 1
    from pyproj import Transformer
    cx, cy = (t.bounds[0] + t.bounds[2]) / 2, (t.bounds[1] + t.bounds[3]) / 2
    lon, lat = Transformer.from_crs(t.crs, "EPSG:4326", always_xy=True).transform(cx, cy)
    assert lon == pytest.approx(9.82778, abs=1e-4) and lat == pytest.approx(46.81822, abs=1e-4)


def test_nodata_becomes_nan_and_is_outside_roi():
    t = fv.read_terrain(dem("sertig.tif"))
    assert np.isnan(t.elevation).any() or t.roi_mask.all()
    assert not t.roi_mask[np.isnan(t.elevation)].any()


def test_geojson_roi_in_wgs84(tmp_path):
    p = dem("davosdorf.tif")
    t = fv.read_terrain(p)
    from pyproj import Transformer
    tf = Transformer.from_crs(t.crs, "EPSG:4326", always_xy=True)
    x0, y0, x1, y1 = t.bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    ring = [tf.transform(cx + dx, cy + dy) for dx, dy in [(-500, -500), (500, -500), (500, 500), (-500, 500), (-500, -500)]]
    gj = tmp_path / "roi.geojson"
    gj.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    r = fv.read_terrain(p, roi=gj)
    assert r.roi_area_m2 == pytest.approx(1e6, rel=0.03)
    kml = tmp_path / "roi.kml"
    coords = " ".join(f"{lon},{lat},0" for lon, lat in ring)
    kml.write_text(f'<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Polygon>'
                   f'<outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs>'
                   f'</Polygon></Placemark></kml>')
    k = fv.read_terrain(p, roi=kml)
    np.testing.assert_array_equal(k.roi_mask, r.roi_mask)
    out = run_cli("info", p, "--roi", gj)
    assert out.returncode == 0, out.stderr
    assert "EPSG:21781" in out.stdout and "ROI area:       100." in out.stdout or "ROI area:" in out.stdout


def test_dem_in_degrees_is_reprojected_to_utm(tmp_path):
    y, x = np.mgrid[0:60, 0:80]
    p = write_tif(tmp_path / "deg.tif", 1000 + 2.0 * x + y, crs="EPSG:4326", x0=9.8, y0=46.82, res=0.0002)
    t = fv.read_terrain(p)
    assert t.crs == "EPSG:32632" and t.source_crs == "EPSG:4326"
    assert 10 < t.resolution < 25
    out = run_cli("info", p)
    assert out.returncode == 0 and "EPSG:32632" in out.stdout and "EPSG:4326" in out.stdout


def _bad_inputs(tmp_path):
    good = write_tif(tmp_path / "good.tif", 500 + np.random.default_rng(0).random((40, 50)))
    empty = tmp_path / "empty.tif"
    empty.write_bytes(b"")
    trunc = tmp_path / "trunc.tif"
    trunc.write_bytes(good.read_bytes()[:300])
    text = tmp_path / "notes.tif"
    text.write_text("this is not a raster\n")
    nan = write_tif(tmp_path / "nan.tif", np.full((20, 20), -9999.0), nodata=-9999.0)
    far = tmp_path / "far.geojson"
    far.write_text(json.dumps({"type": "Polygon", "coordinates": [[[0, 0], [0.01, 0], [0.01, 0.01], [0, 0]]]}))
    bowtie = tmp_path / "bowtie.geojson"
    bowtie.write_text(json.dumps({"type": "Polygon", "coordinates": [[[9, 46], [9.1, 46.1], [9.1, 46], [9, 46.1], [9, 46]]]}))
    emptyroi = tmp_path / "emptyroi.geojson"
    emptyroi.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    nopoly = tmp_path / "nopoly.kml"
    nopoly.write_text('<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Point><coordinates>9,46</coordinates>'
                      '</Point></Placemark></kml>')
    return [
        ("missing", ["info", tmp_path / "nope.tif"], "not found"),
        ("empty", ["info", empty], "empty"),
        ("truncated", ["info", trunc], "DEM"),
        ("non-raster", ["info", text], "not a readable raster"),
        ("folder", ["info", tmp_path], "folder"),
        ("all-nan", ["info", nan], "no valid elevation"),
        ("roi-outside", ["info", good, "--roi", far], "does not overlap"),
        ("roi-self-intersecting", ["info", good, "--roi", bowtie], "not a valid polygon"),
        ("roi-empty", ["info", good, "--roi", emptyroi], "no geometry"),
        ("kml-no-polygon", ["info", good, "--roi", nopoly], "no polygon"),
        ("roi-missing", ["info", good, "--roi", tmp_path / "none.geojson"], "not found"),
        ("resolution-zero", ["info", good, "--resolution", "0"], "resolution"),
        ("resolution-negative", ["info", good, "--resolution", "-5"], "resolution"),
        ("resolution-huge", ["info", good, "--resolution", "1e6"], "resolution"),
        ("resolution-text", ["info", good, "--resolution", "abc"], "invalid float"),
        ("no-command", [], "required"),
        ("unknown-command", ["fly"], "invalid choice"),
    ]


def test_bad_input_table(tmp_path):
    for name, args, words in _bad_inputs(tmp_path):
        proc = run_cli(*args)
        assert_one_error_line(proc)
        assert words.lower() in proc.stderr.lower(), (name, proc.stderr)


def test_partly_nan_dem_works(tmp_path):
    data = 500 + np.random.default_rng(1).random((30, 30))
    data[:10, :10] = -9999.0
    p = write_tif(tmp_path / "part.tif", data, nodata=-9999.0)
    t = fv.read_terrain(p)
    assert np.isnan(t.elevation).sum() == 100 and t.roi_mask.sum() == 800


def test_library_deprecation_notices_are_not_shown_to_users(tmp_path):
    """rasterio's PendingDeprecationWarning (Affine products) is for developers: a run on a
    real DEM prints no ``warning:`` line for it (our own warnings still are printed)."""
    out = tmp_path / "run"
    proc = run_cli("nbv", "--terrain", dem("sertig.tif"), "--roi", _sertig_roi(), "--candidates", 5, "--select", 2,
                   "--evaluator", "none", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "matmul" not in proc.stderr and "Deprecat" not in proc.stderr, proc.stderr


def _sertig_roi():
    from importlib.resources import files
    return files("fisherview") / "data" / "rois" / "sertig.geojson"
