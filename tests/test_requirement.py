"""The user's requirement (``--accuracy`` / ``--gsd`` / ``--agl``): the stereo rule, the
settings it implies for both planners and the evaluation, and its bad inputs."""

import ast
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import fisherview as fv
from fisherview import config as C
from fisherview.camera import PAPER_CAMERA, Camera
from fisherview.errors import InputError
from fisherview.requirement import (COMPLETE_FACTOR, DENSITY_FACTOR, SIGMA_MAX_FACTOR, height_for_accuracy, height_for_gsd, requirement_settings,
                                    resolve_requirement, stereo_depth_error)

SRC = Path(__file__).resolve().parents[1] / "src" / "fisherview"
TINY = ["--resolution", "10", "--width", "360", "--height", "270", "--duration", "60", "--evaluator", "none"]


def parse(argv):
    from fisherview.cli import build_parser
    return build_parser().parse_args(argv)


def survey_cfg(*argv):
    from fisherview.cli_options import SCENARIO, SURVEY, survey_config_from_args
    return survey_config_from_args(parse(["survey", "--out", "x", *argv]), SCENARIO + SURVEY)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


# ------------------------------------------------------------------ the rule
def test_the_rule_against_a_worked_example():
    # The paper's camera: 1440 x 1080 px, hfov 90° -> f = 720 / tan(45°) = 720 px, sigma 1 px.
    # At h = 100 m, forward overlap 0.8: along-track footprint = 100 * 1080 / 720 = 150 m,
    # baseline b = 0.2 * 150 = 30 m, sigma_z = h² sigma / (f b) = 10000 / (720 * 30) = 0.46296 m;
    # GSD = 100 / 720 = 0.1389 m = 13.9 cm.
    cam = PAPER_CAMERA
    assert cam.focal_px == pytest.approx(720.0)
    assert stereo_depth_error(100.0, cam.focal_px, cam.height, cam.sigma_px, 0.8) == pytest.approx(10000 / 21600)
    assert cam.gsd_m(100.0) == pytest.approx(100 / 720)
    # Inverse: 0.5 m -> h = 0.5 * 0.2 * 1080 / 1 = 108 m; GSD 15 cm -> h = 0.15 * 720 = 108 m.
    assert height_for_accuracy(0.5, 1080, 1.0, 0.8) == pytest.approx(108.0)
    assert height_for_gsd(15.0, 720.0) == pytest.approx(108.0)
    # Twice the matching noise -> half the height; forward overlap 0.6 doubles the baseline.
    assert height_for_accuracy(0.5, 1080, 2.0, 0.8) == pytest.approx(54.0)
    assert height_for_accuracy(0.5, 1080, 1.0, 0.6) == pytest.approx(216.0)


def test_the_rule_is_the_generic_stereo_formula():
    cam = Camera(1000, 750, 70.0, 0.7)
    h, fo = 83.0, 0.65
    b = (1 - fo) * cam.footprint_m(h)[1]          # the lawnmower's trigger spacing
    assert stereo_depth_error(h, cam.focal_px, cam.height, cam.sigma_px, fo) == pytest.approx(
        h * h * cam.sigma_px / (cam.focal_px * b))
    acc = stereo_depth_error(h, cam.focal_px, cam.height, cam.sigma_px, fo)
    assert height_for_accuracy(acc, cam.height, cam.sigma_px, fo) == pytest.approx(h)


def test_higher_is_worse():
    cam = PAPER_CAMERA
    errs = [stereo_depth_error(h, cam.focal_px, cam.height, cam.sigma_px, 0.8) for h in (30, 50, 100, 200, 400)]
    assert all(a < b for a, b in zip(errs, errs[1:]))
    hs = [height_for_accuracy(a, cam.height, cam.sigma_px, 0.8) for a in (0.1, 0.25, 0.5, 1.0)]
    assert all(a < b for a, b in zip(hs, hs[1:]))


def test_requirement_module_is_pure():
    tree = ast.parse((SRC / "requirement.py").read_text(encoding="utf-8"))
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert mods <= {"__future__", "dataclasses", "math", "errors"}, mods
    assert len((SRC / "requirement.py").read_text().splitlines()) < 500


# ------------------------------------------------------------------ the settings
def test_settings_follow_the_requirement():
    cfg = resolve_requirement(C.merge(C.SurveyConfig(), {"accuracy_m": 0.25}))
    assert cfg.coverage.agl_m == pytest.approx(54.0)
    assert cfg.complete.bound_m == pytest.approx(COMPLETE_FACTOR * 0.25)
    assert cfg.information.sigma_max == pytest.approx(SIGMA_MAX_FACTOR * 0.25)
    assert cfg.active.max_agl_m == pytest.approx(1.5 * 54.0) and cfg.start.agl_m == pytest.approx(54.0)
    assert cfg.evaluation.e_max == (0.25,)
    assert cfg.information.density_range_m == pytest.approx(DENSITY_FACTOR * 54.0)
    # the user can turn the density factor off (inf) or set it
    off = resolve_requirement(C.merge(C.SurveyConfig(), {"accuracy_m": 0.25, "information.density_range_m": math.inf}),
                              {"information.density_range_m"})
    assert off.information.density_range_m == math.inf
    off.information.validate()
    t = fv.Terrain.synthetic("valley", resolution=20.0)
    assert fv.InformationMap.from_config(t, fv.PAPER_CAMERA, off.information).density_range_m is None
    assert fv.InformationMap.from_config(t, fv.PAPER_CAMERA, cfg.information).density_range_m == pytest.approx(54.0)
    # a GSD alone: its height, and the accuracy reached there
    g = resolve_requirement(C.merge(C.SurveyConfig(), {"gsd_cm": 10.0}))
    assert g.coverage.agl_m == pytest.approx(72.0)
    assert g.complete.bound_m == pytest.approx(COMPLETE_FACTOR * 72.0 / 216.0, abs=1e-6)
    # both, consistent: the GSD's (lower) height, the asked accuracy
    b = resolve_requirement(C.merge(C.SurveyConfig(), {"gsd_cm": 10.0, "accuracy_m": 0.5}))
    assert (b.coverage.agl_m, b.complete.bound_m) == (pytest.approx(72.0), COMPLETE_FACTOR * 0.5)
    # never above the maximum height above ground
    hi = resolve_requirement(C.merge(C.SurveyConfig(), {"accuracy_m": 5.0}))
    assert hi.coverage.agl_m == hi.safety.max_agl_m == 400.0


def test_without_a_requirement_nothing_changes():
    assert resolve_requirement(C.SurveyConfig()) == C.SurveyConfig()
    assert survey_cfg() == C.SurveyConfig()
    d = C.SurveyConfig().to_dict()
    assert "accuracy_m" not in d and "gsd_cm" not in d
    from fisherview.cli_options import NBV, SCENARIO, config_from_args
    assert config_from_args(C.NBVConfig, parse(["nbv", "--out", "x"]), SCENARIO + NBV) == C.NBVConfig()


def test_options_the_user_gives_win():
    cfg = survey_cfg("--accuracy", "0.25", "--complete-bound", "0.5", "--emax", "1", "0.25", "--agl", "80")
    assert cfg.complete.bound_m == 0.5 and cfg.evaluation.e_max == (1.0, 0.25) and cfg.coverage.agl_m == 80.0
    assert cfg.information.sigma_max == pytest.approx(0.5)      # no option: from the requirement
    assert cfg.active.max_agl_m == pytest.approx(1.5 * 54.0) and cfg.active.vertical == "rate"
    cfg = survey_cfg("--accuracy", "0.25", "--active-ceiling", "108", "--vertical", "agl")
    assert cfg.active.max_agl_m == 108.0 and cfg.active.vertical == "agl"
    # an option given at its default value still counts as given
    cfg = survey_cfg("--accuracy", "0.25", "--complete-bound", "0.5")
    assert cfg.complete.bound_m == 0.5
    # a preset or library caller names its explicit settings
    base = C.merge(C.SurveyConfig(), {"accuracy_m": 0.25, "information.sigma_max": 3.0})
    assert resolve_requirement(base, {"information.sigma_max"}).information.sigma_max == 3.0


def test_the_config_round_trips_with_a_requirement():
    cfg = survey_cfg("--accuracy", "0.3", "--gsd", "5")
    d = cfg.to_dict()
    assert d["accuracy_m"] == 0.3 and d["gsd_cm"] == 5.0
    assert C.SurveyConfig.from_dict(yaml.safe_load(yaml.safe_dump(d))) == cfg


def test_survey_cli_writes_the_derived_settings(tmp_path):
    # the tiny camera: 360 x 270 px, f = 180 px; forward overlap 0.6:
    # h = 0.5 * (1 - 0.6) * 270 / 1 = 54 m; bound 0.125 m, clamp 1.0 m, e_max [0.5]
    p = run_cli("survey", *TINY, "--planner", "coverage", "--forward-overlap", "0.6", "--accuracy", "0.5",
                "--quiet", "--out", tmp_path / "r")
    assert p.returncode == 0, p.stderr
    d = yaml.safe_load((tmp_path / "r" / "config.yaml").read_text())
    assert d["accuracy_m"] == 0.5 and "gsd_cm" not in d
    assert d["coverage"]["agl_m"] == pytest.approx(54.0)
    assert d["complete"]["bound_m"] == pytest.approx(COMPLETE_FACTOR * 0.5)
    assert d["information"]["sigma_max"] == pytest.approx(1.0)
    assert d["evaluation"]["e_max"] == [0.5]
    # the flight follows the height: the planned lawnmower is never below it
    import csv
    with open(tmp_path / "r" / "views.csv") as f:
        agl = [float(r["agl"]) for r in csv.DictReader(f)]
    assert agl and min(agl) > 54.0 - 10.0


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("args,words", [
    # tiny camera, forward overlap 0.8: 0.5 m needs 0.5 * 0.2 * 270 = 27 m < 30 m clearance;
    # at 30 m the error is 30 / 54 = 0.556 m
    (["--accuracy", "0.5"], ["--accuracy 0.5", "27.0 m", "clearance 30", "0.556 m"]),
    # GSD 25 cm -> h = 0.25 * 180 = 45 m -> error 45 / 54 = 0.833 m > 0.7 m; 0.7 m needs 37.8 m = 21 cm
    (["--accuracy", "0.7", "--gsd", "25"], ["--gsd 25", "--accuracy 0.7", "contradict", "0.833", "--gsd 21"]),
    (["--gsd", "10"], ["--gsd 10", "18.0 m", "clearance 30", "16.67 cm"]),
    (["--agl", "20"], ["--agl 20", "clearance 30"]),
    (["--agl", "50", "--clearance", "60"], ["--agl 50", "clearance 60"]),
    (["--accuracy", "0"], ["--accuracy", "positive"]),
    (["--accuracy", "-1"], ["--accuracy", "positive"]),
    (["--accuracy", "nan"], ["--accuracy", "positive"]),
    (["--accuracy", "inf"], ["--accuracy", "positive"]),
    (["--gsd", "-3"], ["--gsd", "positive"]),
    (["--gsd", "inf"], ["--gsd", "positive"]),
    (["--agl", "inf"], ["--agl", "positive"]),
    (["--agl", "nan"], ["positive"]),
    (["--agl", "0"], ["positive"]),
])
def test_bad_requirement_is_one_error_line_exit_2_nothing_written(tmp_path, args, words):
    out = tmp_path / "r"
    p = run_cli("survey", *TINY, "--out", out, *args)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), p.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists()


def test_the_suggested_values_are_feasible():
    cam = Camera(360, 270, 90.0)
    with pytest.raises(InputError, match="0.556"):
        requirement_settings(cam, 0.8, 30.0, 400.0, accuracy_m=0.5)
    h, acc = requirement_settings(cam, 0.8, 30.0, 400.0, accuracy_m=0.556)
    assert h >= 30.0 and acc == 0.556
    with pytest.raises(InputError, match="--gsd 21 "):
        requirement_settings(cam, 0.8, 30.0, 400.0, accuracy_m=0.7, gsd_cm=25.0)
    h, _ = requirement_settings(cam, 0.8, 30.0, 400.0, accuracy_m=0.7, gsd_cm=21.0)
    assert h == pytest.approx(37.8)
    with pytest.raises(InputError, match="16.67 cm"):
        requirement_settings(cam, 0.8, 30.0, 400.0, gsd_cm=10.0)
    assert requirement_settings(cam, 0.8, 30.0, 400.0, gsd_cm=16.67)[0] >= 30.0
