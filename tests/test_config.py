"""The configuration tree: the config.yaml format of existing run folders, presets merged
over the defaults, the command line derived from it; the survey plausibility checks."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview import config as C
from fisherview.errors import InputError
from fisherview.vehicle import FixedWing

DATA = Path(__file__).parent / "data"


def legacy_survey_config(args) -> dict:
    """The dictionary the survey wrote to config.yaml before the configuration tree
    (jobs/survey_job.survey_config of earlier versions), kept as the format's oracle."""
    return {
        "command": "survey", "planner": args.planner, "terrain": args.terrain, "terrain_seed": int(args.terrain_seed),
        "roi": args.roi, **({"origin": args.origin} if getattr(args, "origin", None) else {}),
        "resolution": float(args.resolution), "seed": int(args.seed), "duration_s": float(args.duration),
        "wind": args.wind or "0", "metric": args.metric,
        "camera": {"width": int(args.width), "height": int(args.height), "hfov_deg": float(args.hfov),
                   "sigma_px": float(args.sigma_px)},
        "vehicle": {"airspeed_mps": float(args.airspeed), "min_turn_radius_m": float(args.turn_radius),
                    "climb_rates_mps": [-float(args.climb_rate), 0.0, float(args.climb_rate)],
                    "max_bank_deg": float(args.max_bank)},
        "safety": {"clearance_m": float(args.clearance), "max_agl_m": float(args.max_agl),
                   "geofence_margin_m": float(args.geofence_margin)},
        "active": {"segment_s": 10.0, "depth": int(args.depth), "view_interval_s": 2.0,
                   "maneuvers": str(args.maneuvers), "gimbal": bool(args.gimbal)},
        "coverage": {"agl_m": 100.0, "side_overlap": float(args.side_overlap),
                     "forward_overlap": float(args.forward_overlap), "grid_angle_deg": args.grid_angle},
        "start": {"agl_m": float(args.start_agl), "corner": args.start_corner},
        "complete": {"bound_m": float(args.complete_bound), "fraction": float(args.complete_fraction)},
        "information": {"criterion": args.criterion, "sigma_max": 1.0, "sigma_k_deg": 30.0,
                        "occlusion": not args.no_occlusion},
        "evaluation": {"evaluator": args.evaluator, "every": 10, "e_max": list(args.emax),
                       "resolution": float(args.eval_resolution), "landmarks_per_cell": 2},
    }


def legacy_nbv_config(args) -> dict:
    """The next-best-view config.yaml of earlier versions (jobs/nbv_job.nbv_config)."""
    return {
        "command": "nbv", "terrain": args.terrain, "terrain_seed": int(args.terrain_seed), "roi": args.roi,
        **({"origin": args.origin} if getattr(args, "origin", None) else {}),
        "resolution": float(args.resolution), "seed": int(args.seed), "metric": args.metric,
        "candidates": int(args.candidates), "select": int(args.select), "agl_m": [50.0, 150.0], "tilt_deg": 45.0,
        "camera": {"width": int(args.width), "height": int(args.height), "hfov_deg": float(args.hfov),
                   "sigma_px": float(args.sigma_px)},
        "information": {"criterion": args.criterion, "sigma_max": 1.0, "sigma_k_deg": 30.0,
                        "occlusion": not args.no_occlusion},
        "evaluation": {"evaluator": args.evaluator, "every": int(args.eval_every), "e_max": list(args.emax),
                       "resolution": float(args.eval_resolution), "landmarks_per_cell": 2},
    }


def parse(argv):
    from fisherview.cli import build_parser
    return build_parser().parse_args(argv)


def typed(args):
    from fisherview.cli_options import NBV, SCENARIO, SURVEY, config_from_args
    if args.command == "survey":
        return config_from_args(C.SurveyConfig, args, SCENARIO + SURVEY)
    return config_from_args(C.NBVConfig, args, SCENARIO + NBV)


# ------------------------------------------------------------ config.yaml format
@pytest.mark.parametrize("name,cls", [("run_config_survey.yaml", C.SurveyConfig), ("run_config_nbv.yaml", C.NBVConfig),
                                      ("run_config_demo_coverage.yaml", C.SurveyConfig)])
def test_existing_run_folders_config_yaml_loads_and_dumps_byte_identical(name, cls):
    text = (DATA / name).read_text()
    d = yaml.safe_load(text)
    cfg = C.config_from_dict(d)
    assert type(cfg) is cls
    assert cfg.to_dict() == d
    assert yaml.safe_dump(cfg.to_dict(), sort_keys=True) == text


def test_defaults_of_the_command_line_give_the_old_dictionaries_in_the_old_order():
    for argv, legacy in ((["survey", "--out", "x"], legacy_survey_config), (["nbv", "--out", "x"], legacy_nbv_config)):
        args = parse(argv)
        d = typed(args).to_dict()
        assert d == legacy(args)
        assert list(d) == list(legacy(args))          # same keys in the same order
        for k, v in d.items():
            if isinstance(v, dict):
                assert list(v) == list(legacy(args)[k])


SURVEY_OPTIONS = st.fixed_dictionaries({}, optional={
    "--planner": st.sampled_from(["active", "coverage"]),
    "--resolution": st.sampled_from(["2", "7.5", "10"]),
    "--seed": st.integers(0, 99).map(str),
    "--terrain-seed": st.integers(0, 5).map(str),
    "--origin": st.just("EPSG:2056,2783000,1186000"),
    "--width": st.integers(100, 3000).map(str),
    "--hfov": st.sampled_from(["60", "90.5"]),
    "--duration": st.sampled_from(["30", "400"]),
    "--wind": st.sampled_from(["5", "3,270", ""]),
    "--airspeed": st.sampled_from(["14", "16.5"]),
    "--climb-rate": st.sampled_from(["1", "2.5"]),
    "--clearance": st.sampled_from(["0", "45"]),
    "--depth": st.sampled_from(["1", "4"]),
    "--maneuvers": st.sampled_from(["9", "15", "7", "5"]),
    "--grid-angle": st.sampled_from(["0", "33.3"]),
    "--start-corner": st.sampled_from(["sw", "ne"]),
    "--complete-fraction": st.sampled_from(["0.5", "2"]),
    "--criterion": st.sampled_from(["E", "D"]),
    "--evaluator": st.sampled_from(["fast", "none"]),
})
FLAGS = st.sets(st.sampled_from(["--gimbal", "--no-occlusion"]))


@settings(max_examples=60, deadline=None)
@given(opts=SURVEY_OPTIONS, flags=FLAGS, emax=st.lists(st.sampled_from(["0.5", "1", "2"]), min_size=1, max_size=3))
def test_any_survey_options_give_the_old_dictionary_and_round_trip(opts, flags, emax):
    argv = ["survey", "--out", "x", *sum(opts.items(), ()), *flags, "--emax", *emax]
    args = parse(argv)
    cfg = typed(args)
    assert cfg.to_dict() == legacy_survey_config(args)
    assert C.SurveyConfig.from_dict(cfg.to_dict()) == cfg
    assert C.SurveyConfig.from_dict(yaml.safe_load(yaml.safe_dump(cfg.to_dict()))) == cfg


@settings(max_examples=30, deadline=None)
@given(cand=st.integers(5, 200), sel=st.integers(1, 5), every=st.integers(1, 9),
       metric=st.sampled_from(["fisher", "random"]), roi=st.sampled_from([None, "a.geojson"]))
def test_any_nbv_options_give_the_old_dictionary_and_round_trip(cand, sel, every, metric, roi):
    argv = ["nbv", "--out", "x", "--candidates", str(cand), "--select", str(sel), "--eval-every", str(every),
            "--metric", metric] + (["--roi", roi] if roi else [])
    args = parse(argv)
    cfg = typed(args)
    assert cfg.to_dict() == legacy_nbv_config(args)
    assert C.NBVConfig.from_dict(cfg.to_dict()) == cfg


def test_older_runs_without_some_keys_load_with_the_defaults():
    d = yaml.safe_load((DATA / "run_config_nbv.yaml").read_text())
    for k in ("information", "terrain_seed", "agl_m"):
        d.pop(k)
    del d["evaluation"]["every"], d["camera"]["sigma_px"]
    cfg = C.NBVConfig.from_dict(d)
    assert cfg.information == C.InformationConfig() and cfg.scenario.terrain_seed == 0
    assert cfg.evaluation.every == 5                     # the next-best-view default, not the survey's 10
    assert cfg.camera.sigma_px == 1.0 and cfg.agl_m == (50.0, 150.0)
    with pytest.raises(InputError, match="not of a 'survey' run"):
        C.SurveyConfig.from_dict(d)


def test_command_line_defaults_come_from_the_dataclasses():
    args = parse(["survey", "--out", "x"])
    assert args.airspeed == C.default_of(C.SurveyConfig, "vehicle.airspeed_mps")
    assert args.climb_rate == max(C.VehicleConfig().climb_rates_mps)
    assert args.depth == C.ActiveConfig().depth and args.complete_fraction == C.CompleteConfig().fraction
    assert parse(["nbv", "--out", "x"]).eval_every == C.NBVConfig().evaluation.every == 5
    assert FixedWing() == FixedWing(**dataclasses.asdict(C.VehicleConfig()))
    from fisherview.safety import SafetyLimits
    assert SafetyLimits().to_dict() == C.SafetyConfig().to_dict()


# ------------------------------------------------------------ merging and validation
def test_merge_is_nested_and_leaves_the_rest_alone():
    base = C.SurveyConfig()
    m = C.merge(base, {"planner": "coverage", "vehicle": {"airspeed_mps": 18}, "scenario.resolution": 10,
                       "camera.width": 720, "camera.height": 540})
    assert m.planner == "coverage" and m.vehicle.airspeed_mps == 18.0 and isinstance(m.vehicle.airspeed_mps, float)
    assert m.scenario.resolution == 10.0 and (m.camera.width, m.camera.height) == (720, 540)
    assert m.vehicle.min_turn_radius_m == base.vehicle.min_turn_radius_m and m.safety == base.safety
    assert base.planner == "active"                           # frozen: the base is unchanged
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.planner = "active"
    # the parts of one nested configuration are applied together: no invalid intermediate
    ok = C.merge(base, {"safety.max_agl_m": 20.0, "safety.clearance_m": 10.0})
    assert (ok.safety.max_agl_m, ok.safety.clearance_m) == (20.0, 10.0)


@pytest.mark.parametrize("overrides,words", [
    ({"planer": "active"}, "unknown configuration key 'planer'"),
    ({"vehicle.speed": 3}, "unknown configuration key 'speed'"),
    ({"vehicle": 3}, "takes a mapping"),
    ({"duration_s.x": 3}, "has no fields"),
    ({"vehicle.airspeed_mps": "fast"}, "must be float"),
    ({"vehicle.min_turn_radius_m": 20}, "below what"),
    ({"safety.clearance_m": -1}, "clearance"),
    ({"camera.width": 0}, "at least 1 pixel"),
    ({"camera.hfov_deg": 180}, "field of view"),
    ({"coverage.side_overlap": 1.0}, "overlaps"),
    ({"active.depth": 9}, "depth"),
    ({"start.corner": "up"}, "start corner"),
    ({"planner": "zigzag"}, "unknown planner"),
    ({"duration_s": 0}, "--duration"),
    ({"wind": "fast"}, "--wind"),
    ({"active.gimbal": "yes"}, "must be bool"),
])
def test_impossible_values_are_refused_at_construction(overrides, words):
    with pytest.raises(InputError, match=words):
        C.merge(C.SurveyConfig(), overrides)


def test_presets_merge_over_the_defaults():
    from fisherview.jobs.experiment_job import build_tasks, presets
    quick = presets()["quick"]
    tasks = build_tasks("survey", quick, Path("/x"))
    cfg = tasks[0]["cfg"]
    assert isinstance(cfg, C.SurveyConfig)
    assert cfg.active.depth == quick["survey"]["depth"] and cfg.scenario.resolution == quick["survey"]["resolution"]
    assert cfg.camera.width == quick["survey"]["width"] and cfg.complete.fraction == 2.0
    assert cfg.vehicle == C.VehicleConfig() and cfg.safety == C.SafetyConfig()   # everything else: the defaults
    nbv = build_tasks("resolution", quick, Path("/x"))
    assert {(t["cfg"].camera.width, t["cfg"].camera.height) for t in nbv} == {(720, 540), (360, 270)}
    assert all(t["cfg"].evaluation.every == quick["resolution"]["eval_every"] for t in nbv)


def test_demo_configuration_is_the_one_its_run_folders_hold():
    from fisherview.demo import demo_config
    assert demo_config("coverage", quick=True).to_dict() == yaml.safe_load((DATA / "run_config_demo_coverage.yaml")
                                                                            .read_text())


# ------------------------------------------------------------ plausibility
def test_wind_at_or_above_airspeed_is_named():
    from fisherview.plausibility import check_wind
    check_wind((10.0, 0.0), 15.0)
    with pytest.raises(InputError, match="wind 15 m/s is at or above the airspeed 15 m/s"):
        check_wind((0.0, -15.0), 15.0)


def _plan_images(plan) -> int:
    """The images the coverage flight triggers along the plan (simulate.fly_coverage's
    rule: every trigger spacing, each triggered stretch starting with one)."""
    n, last = 0, None
    for s, on in zip(plan.s, plan.trigger if plan.trigger is not None else plan.on_lane):
        if on and (last is None or s - last >= plan.trigger_spacing_m):
            n, last = n + 1, s
        elif not on:
            last = None
    return n


def _l_shaped(t):
    """The valley with an L-shaped ROI (its north-east quarter cut away)."""
    import numpy as np
    m = np.array(t.roi_mask)
    jj, ii = np.nonzero(m)
    m[(jj.min() + jj.max()) // 2:, (ii.min() + ii.max()) // 2:] = False
    return t.with_roi(m)


@pytest.mark.parametrize("terrain,options", [
    ("valley", {}),
    ("valley", {"lane_order": "alternate", "lane_direction": "contour"}),
    ("valley", {"lane_order": "shortest", "agl_m": 60.0}),
    ("slope", {"lane_direction": "contour", "crosshatch": True}),
    ("slope", {"lane_order": "alternate", "lane_direction": "fastest", "turn_images": True}),
    ("L-shaped", {"lane_order": "shortest", "turn_images": True}),
    ("L-shaped", {"crosshatch": True, "agl_m": 150.0}),
])
def test_lawnmower_estimate_matches_the_planned_lawnmower(terrain, options):
    """plausibility.lawnmower_estimate takes the lawnmower's options (order, direction,
    crosshatch, images in the turns) and is within 10 % of the planned path (measured:
    within 4 %), its image count within 10 % of the images the plan triggers."""
    from fisherview.planners.coverage import CoverageConfig, plan_coverage
    from fisherview.plausibility import lawnmower_estimate
    t = fv.Terrain.synthetic("valley" if terrain == "L-shaped" else terrain, resolution=5.0)
    if terrain == "L-shaped":
        t = _l_shaped(t)
    cfg = CoverageConfig(**options)
    plan = plan_coverage(t, fv.PAPER_CAMERA, FixedWing(), cfg)
    est = lawnmower_estimate(t, fv.PAPER_CAMERA, 15.0, 60.0, cfg.agl_m, cfg.side_overlap, cfg.grid_angle_deg,
                             cfg.lane_order, cfg.lane_direction, cfg.crosshatch, cfg.turn_images, cfg.forward_overlap)
    assert est.n_lanes == plan.n_lanes and est.lane_spacing_m == pytest.approx(plan.lane_spacing_m)
    assert est.grid_angle_deg == pytest.approx(plan.grid_angle_deg, abs=1e-6)
    assert est.length_m == pytest.approx(plan.s[-1], rel=0.10)
    assert est.flight_time_s == pytest.approx(plan.s[-1] / 15.0, rel=0.10)
    assert est.n_images == pytest.approx(_plan_images(plan), rel=0.10)


def test_lawnmower_estimate_follows_the_options():
    from fisherview.plausibility import lawnmower_estimate, uturn_length
    t = fv.Terrain.synthetic("valley", resolution=5.0)
    def est(**kw):
        return lawnmower_estimate(t, fv.PAPER_CAMERA, 15.0, 60.0, 100.0, 0.75, **kw)
    base = est()
    assert est(lane_order="alternate").length_m < base.length_m      # 50 m lanes, 120 m turns: skip a lane
    assert est(lane_order="shortest").length_m <= est(lane_order="alternate").length_m
    assert est(crosshatch=True).n_lanes > base.n_lanes and est(crosshatch=True).length_m > 1.8 * base.length_m
    assert est(turn_images=True).length_m == base.length_m and est(turn_images=True).n_images > base.n_images
    assert est(lane_direction="fastest").length_m <= min(est(grid_angle_deg=a).length_m for a in (0.0, 90.0)) + 1e-6
    assert uturn_length(120.0, 60.0) == pytest.approx(60.0 * 3.141592653589793)   # two quarter circles
    with pytest.raises(InputError, match="unknown coverage lane order"):
        est(lane_order="spiral")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


SMALL = ["--terrain", "valley", "--resolution", "10", "--width", "360", "--height", "270", "--quiet",
         "--evaluator", "none"]


@pytest.mark.parametrize("args,words", [
    (["--wind", "30", "--duration", "60"], "wind 30 m/s is at or above the airspeed 15 m/s: the aircraft cannot make "
                                           "headway"),
    (["--wind", "15,180", "--duration", "60", "--planner", "coverage"], "at or above the airspeed"),
    (["--hfov", "170", "--duration", "60"], "fits inside one image footprint"),
    (["--duration", "5"], "too large for the time budget: a lawnmower over it needs about 394 s (8 lanes"),
])
def test_implausible_surveys_are_refused_before_anything_is_written(tmp_path, args, words):
    out = tmp_path / "run"
    p = run_cli("survey", *SMALL, *args, "--out", out)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:"), p.stderr
    assert words in lines[0], lines[0]
    assert not out.exists()


def test_bench_json_writes_only_json_to_stdout(tmp_path):
    import runpy
    mod = runpy.run_path(str(Path(__file__).parents[1] / "benchmarks" / "run.py"))
    import contextlib
    import io
    import json
    calls = []
    fake = {"numba_threads": 1, "cycle_ms_5m": 1.0}
    out, err = io.StringIO(), io.StringIO()
    g = mod["main"].__globals__
    real = g["run_all"]
    g["run_all"] = lambda a, o: (calls.append(a), print("human line"), fake)[2]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            mod["main"](["--json", "--out", str(tmp_path)])
    finally:
        g["run_all"] = real
    assert json.loads(out.getvalue()) == fake and "human line" in err.getvalue() and calls


@pytest.mark.parametrize("module", ["fisherview.config", "fisherview._config_base", "fisherview.plausibility"])
def test_docstring_examples_run(module):
    import doctest
    import importlib
    res = doctest.testmod(importlib.import_module(module))
    assert res.failed == 0 and res.attempted > 0


def test_a_run_folder_of_the_earlier_version_is_recognised_as_complete(tmp_path):
    """tests/data holds config.yaml and summary.json of a survey run by the version before
    the configuration tree; the same command on that folder reports it complete."""
    import shutil
    run = tmp_path / "old"
    run.mkdir()
    shutil.copy(DATA / "run_config_survey.yaml", run / "config.yaml")
    shutil.copy(DATA / "run_summary_survey.json", run / "summary.json")
    args = ["survey", "--planner", "active", "--terrain", "valley", "--resolution", "10", "--duration", "60",
            "--width", "360", "--height", "270", "--depth", "2", "--eval-resolution", "4", "--quiet"]
    p = run_cli(*args, "--out", run)           # the default primitive set changed since: another run
    assert p.returncode == 2 and "already holds another run" in p.stderr, p.stderr
    args += ["--maneuvers", "9"]               # that version's default, spelled out
    p = run_cli(*args, "--out", run)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("complete: active survey, 30 images in 60 s"), p.stdout
    assert sorted(x.name for x in run.iterdir()) == ["config.yaml", "summary.json"]   # nothing was flown
    q = run_cli(*args, "--seed", "1", "--out", run)                                     # another configuration
    assert q.returncode == 2 and "--overwrite" in q.stderr


@pytest.mark.parametrize("corner,options", [("sw", {}), ("ne", {"lane_order": "shortest"}),
                                            ("se", {"lane_order": "alternate", "agl_m": 150.0})])
def test_lawnmower_estimate_counts_the_transit_from_the_start(corner, options):
    """With the aircraft's start (``fly_from_start``) the estimate adds the transit to the
    nearest lane entry; it stays within 10 % of the planned path flown from that start."""
    from fisherview.planners.coverage import CoverageConfig, plan_coverage
    from fisherview.plausibility import lawnmower_estimate
    from fisherview.simulate import start_state
    t = fv.Terrain.synthetic("valley", resolution=5.0)
    cfg = CoverageConfig(fly_from_start=True, **options)
    start = start_state(t, corner, 100.0)
    plan = plan_coverage(t, fv.PAPER_CAMERA, FixedWing(), cfg, start=start[[0, 1, 3]])
    args = (t, fv.PAPER_CAMERA, 15.0, 60.0, cfg.agl_m, cfg.side_overlap, cfg.grid_angle_deg, cfg.lane_order,
            cfg.lane_direction, cfg.crosshatch, cfg.turn_images, cfg.forward_overlap)
    without, with_start = lawnmower_estimate(*args), lawnmower_estimate(*args, start_xy=start[:2])
    assert with_start.length_m > without.length_m
    assert with_start.length_m == pytest.approx(plan.s[-1], rel=0.10)
    x0, y0 = t.roi_bounds[:2]
    far = lawnmower_estimate(*args, start_xy=(x0 - 1000.0, y0 - 1000.0))
    assert far.length_m - without.length_m > 1414.0          # at least the straight line to the ROI
