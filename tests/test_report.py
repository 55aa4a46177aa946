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
