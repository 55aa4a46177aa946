"""Run every bad-input case of the command line and print the README's "Bad input" table.

    .venv/bin/python scripts/bad_input_table.py > table.md

Each case runs in a fresh temporary folder holding its inputs (tiny generated rasters and
ROIs), with paths relative to it, and checks the contract: exit code 2, one line on stderr
starting with ``error:``, no traceback, and nothing written (the folder's files, sizes
and modification times are the same before and after). A case that does not give an
``error:`` line (e.g. a check not implemented yet) is left out of the table and reported
on stderr. Not run by the tests (it takes a minute or two).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

#: a quick survey / NBV on the built-in valley (coarse cells, small camera, no evaluator)
QUICK = ["--terrain", "valley", "--resolution", "10", "--width", "360", "--height", "270", "--quiet",
         "--evaluator", "none"]
SURVEY = ["survey", *QUICK, "--duration", "20", "--depth", "1"]
NBV = ["nbv", *QUICK, "--select", "3", "--candidates", "5"]
#: a quick multirotor tour on the built-in valley
TOUR = ["tour", "--vehicle", "multirotor", "--terrain", "valley", "--resolution", "10", "--accuracy", "0.2",
        "--candidates", "60", "--quiet"]


def write_tif(path, data, crs="EPSG:2056", x0=2780000.0, y0=1190000.0, res=10.0, nodata=None, rotated=False):
    import rasterio
    from rasterio.transform import Affine, from_origin
    t = from_origin(x0, y0, res, res)
    if rotated:
        t = Affine(res, 0.5, x0, 0.5, -res, y0)
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
                       dtype="float32", crs=crs, transform=t, nodata=nodata) as dst:
        dst.write(np.asarray(data, dtype=np.float32), 1)
    return path


def polygon(path, ring):
    Path(path).write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    return path


_CACHE: dict[str, Path] = {}


def nadir_tour() -> Path:
    """A small tour of a body-fixed camera (no gimbal), planned once per script run."""
    if "tour" not in _CACHE:
        d = Path(tempfile.mkdtemp(prefix="fv-bad-tour-"))
        subprocess.run([sys.executable, "-m", "fisherview.cli", *TOUR, "--camera", "sony-rx1r-ii", "--max-tilt", "0",
                        "--max-views", "3", "--out", str(d / "nadir_tour")], check=True, capture_output=True)
        _CACHE["tour"] = d / "nadir_tour"
    return _CACHE["tour"]


def prepare(d: Path) -> None:
    """The inputs every case may use, in folder ``d``."""
    import shutil
    shutil.copytree(nadir_tour(), d / "nadir_tour")
    rng = np.random.default_rng(0)
    good = write_tif(d / "dem.tif", 500 + 20 * rng.random((40, 50)))
    (d / "empty.tif").write_bytes(b"")
    (d / "truncated.tif").write_bytes(good.read_bytes()[:300])
    (d / "notes.tif").write_text("this is not a raster\n")
    (d / "folder.tif").mkdir()
    write_tif(d / "nodata.tif", np.full((20, 20), -9999.0), nodata=-9999.0)
    write_tif(d / "nan.tif", np.full((20, 20), np.nan))
    write_tif(d / "cm.tif", 150000 + 1000 * rng.random((20, 20)))
    feet = 8000 + 25000 * rng.random((20, 20))
    write_tif(d / "feet.tif", feet)
    und = 1200 + rng.random((20, 20))
    und[:3, :3] = -9999.0
    write_tif(d / "undeclared.tif", und)
    write_tif(d / "nocrs.tif", 500 + rng.random((20, 20)), crs=None)
    write_tif(d / "rotated.tif", 500 + rng.random((20, 20)), rotated=True)
    write_tif(d / "polar.tif", 500 + rng.random((20, 20)), crs="EPSG:4326", x0=10.0, y0=89.0, res=0.01)
    polygon(d / "far.geojson", [[0, 0], [0.01, 0], [0.01, 0.01], [0, 0]])
    polygon(d / "bowtie.geojson", [[9, 46], [9.1, 46.1], [9.1, 46], [9, 46.1], [9, 46]])
    (d / "empty.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    (d / "point.kml").write_text('<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Point>'
                                 '<coordinates>9,46</coordinates></Point></Placemark></kml>')
    # a ROI wholly inside the nodata corner of a partly-nodata DEM
    part = 500 + rng.random((60, 60))
    part[:20, :20] = -9999.0
    write_tif(d / "part.tif", part, nodata=-9999.0)
    from pyproj import Transformer
    tf = Transformer.from_crs("EPSG:2056", "EPSG:4326", always_xy=True)
    x, y = 2780000.0, 1190000.0
    polygon(d / "nodata_roi.geojson", [list(tf.transform(x + a, y - b)) for a, b in
                                       ((30, 30), (120, 30), (120, 120), (30, 120), (30, 30))])
    # a ROI on the valley much smaller than one image footprint (3 x 3 m), and a large one
    tf = Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)
    cx, cy = 562000.0 + 400 + 191, 5183000.0 + 400 + 206
    polygon(d / "tiny.geojson", [list(tf.transform(cx + a, cy + b)) for a, b in
                                 ((1, 1), (4, 1), (4, 4), (1, 4), (1, 1))])
    polygon(d / "small.geojson", [list(tf.transform(cx + a, cy + b)) for a, b in
                                  ((0, 0), (40, 0), (40, 40), (0, 40), (0, 0))])
    polygon(d / "large.geojson", [list(tf.transform(cx + a, cy + b)) for a, b in
                                  ((-190, -200), (190, -200), (190, 200), (-190, 200), (-190, -200))])
    (d / "blocker").write_text("a file where a folder should be\n")
    (d / "occupied").mkdir()
    (d / "occupied" / "config.yaml").write_text("command: nbv\nmetric: random\n")


#: (what, arguments); paths are relative to the case's folder
CASES = [
    ("DEM file missing", ["info", "nope.tif"]),
    ("DEM file empty", ["info", "empty.tif"]),
    ("DEM file corrupt (truncated)", ["info", "truncated.tif"]),
    ("not a raster (text file)", ["info", "notes.tif"]),
    ("DEM path is a folder", ["info", "folder.tif"]),
    ("all-nodata DEM", ["info", "nodata.tif"]),
    ("NaN terrain (every cell NaN)", ["info", "nan.tif"]),
    ("DEM in centimetres", ["info", "cm.tif"]),
    ("DEM in feet", ["info", "feet.tif"]),
    ("undeclared nodata (-9999)", ["info", "undeclared.tif"]),
    ("DEM without a CRS", ["info", "nocrs.tif"]),
    ("rotated geotransform", ["info", "rotated.tif"]),
    ("DEM in degrees beyond UTM (latitude > 84°)", ["info", "polar.tif"]),
    ("ROI outside the map", ["info", "dem.tif", "--roi", "far.geojson"]),
    ("ROI on nodata only", ["info", "part.tif", "--roi", "nodata_roi.geojson"]),
    ("ROI self-intersecting", ["info", "dem.tif", "--roi", "bowtie.geojson"]),
    ("ROI file without geometry", ["info", "dem.tif", "--roi", "empty.geojson"]),
    ("KML without a polygon", ["info", "dem.tif", "--roi", "point.kml"]),
    ("ROI file missing", ["info", "dem.tif", "--roi", "none.geojson"]),
    ("resolution zero", ["info", "dem.tif", "--resolution", "0"]),
    ("resolution negative", ["survey", *QUICK, "--duration", "20", "--resolution", "-3", "--out", "run"]),
    ("resolution too coarse", ["info", "dem.tif", "--resolution", "1e6"]),
    ("resolution not a number", ["info", "dem.tif", "--resolution", "abc"]),
    ("resolution too fine for memory", ["survey", *QUICK, "--duration", "20", "--resolution", "0.01", "--out", "run"]),
    ("evaluation grid too fine for memory", ["survey", "--terrain", "valley", "--quiet", "--duration", "20",
                                             "--eval-resolution", "0.01", "--out", "run"]),
    ("camera: zero pixels", [*NBV, "--width", "0", "--out", "run"]),
    ("camera: field of view 180°", [*NBV, "--hfov", "180", "--out", "run"]),
    ("camera: zero bearing noise", [*NBV, "--sigma-px", "0", "--out", "run"]),
    ("camera: unknown preset", [*NBV, "--camera", "nope", "--out", "run"]),
    ("vehicle: zero airspeed", [*SURVEY, "--airspeed", "0", "--out", "run"]),
    ("vehicle: turn radius below the bank limit", [*SURVEY, "--turn-radius", "5", "--out", "run"]),
    ("vehicle: climb rate above airspeed", [*SURVEY, "--climb-rate", "20", "--out", "run"]),
    ("wind at or above the airspeed", [*SURVEY, "--wind", "30", "--out", "run"]),
    ("ROI smaller than a grid cell", [*SURVEY, "--roi", "tiny.geojson", "--out", "run"]),
    ("ROI smaller than one image footprint", [*SURVEY, "--roi", "small.geojson", "--out", "run"]),
    ("ROI too large for the time budget", ["survey", *QUICK, "--depth", "1", "--planner", "coverage", "--roi",
                                           "large.geojson", "--duration", "2", "--out", "run"]),
    ("tour: obliques asked of a camera without a gimbal", [*TOUR, "--camera", "sony-rx1r-ii", "--out", "run"]),
    ("tour: battery too short for one view and back", [*TOUR, "--battery-time", "20", "--out", "run"]),
    ("tour: take-off point outside the DEM", [*TOUR, "--takeoff", "10,10", "--out", "run"]),
    ("tour: take-off point in the terrain", [*TOUR, "--takeoff", "46.8013,9.8178,1500", "--out", "run"]),
    ("tour: replanning every 0 views", [*TOUR, "--receding", "--replan-every", "0", "--out", "run"]),
    ("tour: candidates' heights below the clearance", [*TOUR, "--agl-range", "20,80", "--out", "run"]),
    ("tour: candidates' heights above the ceiling", [*TOUR, "--agl-range", "60,130", "--out", "run"]),
    ("tour: insertion selection with a receding horizon", [*TOUR, "--selection", "insertion", "--receding",
                                                            "--out", "run"]),
    ("export: DJI WPML for a camera no DJI aircraft carries", ["export", "nadir_tour", "--format", "dji-wpml",
                                                               "--out", "x"]),
    ("output under a file", [*NBV, "--out", "blocker/run"]),
    ("output is a file", [*NBV, "--out", "blocker"]),
    ("output holds another run", [*NBV, "--out", "occupied"]),
    ("no command", []),
    ("unknown command", ["fly"]),
]


def snapshot(d: Path) -> dict:
    out = {}
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            p = Path(root) / name
            st = p.stat()
            out[str(p.relative_to(d))] = (p.is_dir(), st.st_size if not p.is_dir() else 0, st.st_mtime_ns)
    return out


def run_case(args: list[str]) -> tuple[subprocess.CompletedProcess, bool]:
    with tempfile.TemporaryDirectory(prefix="fv-bad-") as tmp:
        d = Path(tmp)
        prepare(d)
        before = snapshot(d)
        p = subprocess.run([sys.executable, "-m", "fisherview.cli", *args], cwd=d, capture_output=True, text=True,
                           timeout=900)
        return p, snapshot(d) == before


def command_text(args: list[str]) -> str:
    short = []
    i = 0
    while i < len(args):
        a = args[i]
        for part in (QUICK, TOUR[1:]):
            if args[i:i + len(part)] == part:
                short.append("…")
                i += len(part)
                break
        else:
            short.append(a)
            i += 1
    return "fisherview " + " ".join(short) if short else "fisherview"


def main() -> int:
    rows, left = [], []
    for what, args in CASES:
        p, clean = run_case(args)
        lines = p.stderr.strip().splitlines()
        ok = p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in p.stderr
        print(f"{'ok ' if ok and clean else 'NO '} {what}: exit {p.returncode}, {lines[-1] if lines else ''}",
              file=sys.stderr)
        if not ok:
            left.append(what)
            continue
        msg = lines[0].replace("|", "\\|")
        rows.append(f"| {what} | `{command_text(args)}` | `{msg}` | {p.returncode} | "
                    f"{'yes' if clean else '**no**'} |")
    print("| bad input | command | stderr (one line) | exit | nothing written |")
    print("|---|---|---|---|---|")
    print("\n".join(rows))
    print(f"\n`…` = `{' '.join(QUICK)}` (after `tour`: `{' '.join(TOUR[1:])}`). "
          "Generated by `scripts/bad_input_table.py`.")
    if left:
        print(f"left out (no error: line): {', '.join(left)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
