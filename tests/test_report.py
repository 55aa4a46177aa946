"""The HTML report renders in a real headless browser with no console errors."""

import shutil
import subprocess
import sys


SMALL = ["--terrain", "valley", "--resolution", "10", "--width", "360", "--height", "270", "--eval-resolution", "4",
         "--quiet"]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=900)


def test_report_renders_in_headless_chromium(tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    assert chromium, "Debian's chromium is missing: make install (scripts/system-deps.sh) provides it"
    exp = tmp_path / "exp"
    for planner in ("active", "coverage"):
        p = run_cli("survey", "--planner", planner, "--duration", "40", "--depth", "2", *SMALL, "--out",
                    exp / planner)
        assert p.returncode == 0, p.stderr
    r = run_cli("report", exp)
    assert r.returncode == 0, r.stderr
    page = exp / "report.html"
    text = page.read_text()
    assert "<script" in text and "plotly" in text
    assert '<script src="http' not in text and "<link" not in text  # self-contained: nothing fetched
    shot = tmp_path / "shot.png"
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0", "--window-size=1300,1800",
           "--virtual-time-budget=20000"]
    s = subprocess.run(cmd + [f"--screenshot={shot}", page.as_uri()], capture_output=True, text=True, timeout=300)
    console = [l for l in s.stderr.splitlines() if "CONSOLE" in l]
    errors = [l for l in console if "Uncaught" in l or "Error" in l and "GL Driver" not in l]
    assert not errors, errors
    assert shot.stat().st_size > 50_000
    dom = subprocess.run(cmd + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=300).stdout
    assert dom.count('class="main-svg"') >= 3, "plotly did not draw the figures"
    assert "valley · active" in dom and "valley · coverage" in dom


def test_tour_report_shows_one_trace_per_battery(tmp_path):
    import json
    import re

    from fisherview.cli import main
    from fisherview.report import tour_figure
    run = tmp_path / "tour"
    assert main(["tour", "--vehicle", "multirotor", "--terrain", "valley", "--resolution", "10", "--accuracy", "0.2",
                 "--candidates", "150", "--batteries", "3", "--battery-time", "200", "--vertical-datum", "AMSL",
                 "--quiet", "--out", str(run)]) == 0
    s = json.loads((run / "summary.json").read_text())
    n = s["batteries_used"]
    assert n >= 2
    r = run_cli("report", run)
    assert r.returncode == 0, r.stderr
    text = (run / "report.html").read_text()
    names = re.findall(r'"name":\s*"(battery \d+)"', text)
    assert sorted(names) == sorted(f"battery {b}" for b in range(1, n + 1))      # one trace per battery
    fig = tour_figure(run)
    batteries = [t for t in fig.data if (t.name or "").startswith("battery ")]
    assert [t.name for t in batteries] == [f"battery {b}" for b in range(1, n + 1)]
    assert len({t.line.color for t in batteries}) == n                            # a colour each
    assert sum(t.type == "surface" for t in fig.data) == 1                         # the terrain
    views = [ln.split(",") for ln in (run / "views.csv").read_text().splitlines()[1:]]
    for b, t in enumerate(batteries, start=1):                                     # a marker per view
        assert sum(sz > 0 for sz in t.marker.size) == sum(int(v[1]) == b for v in views)
    # the gimbal directions: one segment per view after the path, from the view downwards
    ends = [t.z[k] for t in batteries for k, tx in enumerate(t.text) if tx == "gimbal direction" and t.z[k] is not None]
    assert len(ends) == 2 * s["views"] and all(a > b for a, b in zip(ends[::2], ends[1::2]))
