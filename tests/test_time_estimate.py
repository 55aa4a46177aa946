"""Wall-time estimates before long work (issue 18): the model's calibration and
monotonicity, and the one ``note:`` line a long run prints (it never refuses)."""

import json

import pytest

import fisherview as fv
from fisherview import budget
from fisherview.cli import build_parser
from fisherview.cli_options import NBV, SCENARIO, SURVEY, config_from_args
from fisherview.config import NBVConfig, SurveyConfig

VALLEY_ROI_M2 = 155_800.0                       # the valley's ROI cells x 25 m²
FOOTPRINT = fv.PAPER_CAMERA.footprint_m(100.0)  # 200 x 150 m


def survey_cfg(*args):
    return config_from_args(SurveyConfig, build_parser().parse_args(["survey", "--out", "x", *args]),
                            SCENARIO + SURVEY)


def test_cycle_model_reproduces_its_calibration():
    """The measured cycles it is fitted to (paper tree, 7 maneuvers, depth 3): 42 ms at 5 m,
    922 ms at 1 m; and the measured growth with depth (13 / 42 / 188 ms at depth 2 / 3 / 4)."""
    c5 = budget.planning_cycle_s(VALLEY_ROI_M2, FOOTPRINT, 5.0, maneuvers=7, depth=3)
    c1 = budget.planning_cycle_s(VALLEY_ROI_M2, FOOTPRINT, 1.0, maneuvers=7, depth=3)
    assert c5 == pytest.approx(0.042, rel=0.1) and c1 == pytest.approx(0.922, rel=0.1)
    d2, d4 = (budget.planning_cycle_s(VALLEY_ROI_M2, FOOTPRINT, 5.0, 7, d) for d in (2, 4))
    assert d2 == pytest.approx(0.0134, rel=0.2) and d4 == pytest.approx(0.188, rel=0.2)
    ev, n = budget.evaluations_s(100, 100, VALLEY_ROI_M2, FOOTPRINT, 1.0)
    assert n == 1 and ev == pytest.approx(1.1, rel=0.05)


def test_survey_estimate_is_monotone():
    base = dict(roi_area_m2=VALLEY_ROI_M2, footprint_m=FOOTPRINT, duration_s=400.0, resolution=5.0,
                eval_resolution=1.0)

    def t(**kw):
        return budget.survey_time(**{**base, **kw}).total_s
    ref = t()
    assert ref > 0
    assert t(duration_s=800.0) > ref > t(duration_s=100.0)
    assert t(resolution=2.0) > ref > t(resolution=10.0)
    assert t(eval_resolution=0.5) > ref > t(eval_resolution=2.0) > t(eval_resolution=None)
    assert t(roi_area_m2=1e6) > ref > t(roi_area_m2=4e4)
    assert t(depth=4) > ref > t(depth=2)
    assert t(maneuvers=9) > t(maneuvers=7) > t(maneuvers=5)
    assert t(map_area_m2=4e6) > t(map_area_m2=1e6) > ref  # the truth's window
    assert t(planner="coverage") < ref                    # no planning cycles
    assert budget.survey_time(**base, planner="coverage").planning_s == 0.0
    e = budget.survey_time(**base)
    assert e.n_cycles == 40 and e.n_evaluations == 20     # 400 s / 10 s; 200 images, every 10
    r = budget.survey_time(**base, every=20, refine_levels=2)
    plain = budget.survey_time(**base, every=20)
    assert r.n_evaluations == plain.n_evaluations + 2 * 5   # each level's bisection: ceil(log2 20) = 5
    assert plain.evaluation_s < r.evaluation_s < plain.evaluation_s * r.n_evaluations / plain.n_evaluations
    assert budget.survey_time(**base, every=1, refine_levels=2).n_evaluations == 200   # nothing to bisect
    n = lambda **kw: budget.nbv_time(VALLEY_ROI_M2, FOOTPRINT, **{**dict(resolution=5.0, eval_resolution=1.0,
                                                                   candidates=100, select=30), **kw}).total_s
    assert n(candidates=400) > n() > n(candidates=50)
    assert n(select=60) > n() > n(select=10)
    assert n(resolution=1.0) > n() > n(eval_resolution=None)
    full = budget.nbv_time(VALLEY_ROI_M2, FOOTPRINT, 5.0, 1.0, 100, 30)
    # the set-up (interpreter, maps, the candidates' visibility) and the picture are counted
    assert full.setup_s > budget.SETUP_S and full.pictures_s == budget.PICTURES_S
    two = budget.nbv_time(VALLEY_ROI_M2, FOOTPRINT, 5.0, 1.0, 100, 30, maps=2)
    assert two.setup_s > full.setup_s and two.planning_s == full.planning_s
    more = budget.nbv_time(VALLEY_ROI_M2, FOOTPRINT, 5.0, 1.0, 400, 30)
    assert more.setup_s > full.setup_s                    # more candidates to cache
    # each evaluation counts its surface over every landmark of the ROI
    bare, _ = budget.evaluations_s(30, 5, VALLEY_ROI_M2, FOOTPRINT, 1.0, 2)
    assert full.evaluation_s > bare + 6 * budget.SURFACE_S_PER_POINT * 2 * VALLEY_ROI_M2 * 0.99


def test_note_only_when_long_and_names_shorter_settings():
    short = budget.TimeEstimate(planning_s=30.0, evaluation_s=20.0)
    assert budget.long_run_note("survey", short, []) is None
    est = budget.survey_time(1e6, FOOTPRINT, 3600.0, 1.0, 1.0)
    assert est.total_s > budget.LONG_RUN_S
    alts = [("--resolution 2", budget.survey_time(1e6, FOOTPRINT, 3600.0, 2.0, 1.0)),
            ("--evaluator none", budget.survey_time(1e6, FOOTPRINT, 3600.0, 1.0, None)),
            ("--same", est)]
    note = budget.long_run_note("survey", est, alts)
    assert note.startswith("note: this survey will take about ") and "\n" not in note
    assert "360 planning cycles" in note and "--resolution 2 (~" in note and "--evaluator none (~" in note
    assert "--same" not in note                           # not shorter: not offered


def test_survey_job_estimate_matches_the_config():
    from fisherview.jobs.survey_job import survey_time_estimate
    from fisherview.scenario import terrain_from_spec
    cfg = survey_cfg("--terrain", "valley", "--resolution", "5", "--duration", "400", "--maneuvers", "7")
    t = terrain_from_spec("valley", 5.0)
    est = survey_time_estimate(cfg, t, cfg.camera.camera())
    assert budget.active_footprint_agl(100.0, 400.0) == 250.0
    fp = fv.PAPER_CAMERA.footprint_m(250.0)
    from fisherview.scenario import judged_images
    direct = budget.survey_time(t.roi_mask.sum() * 25.0, fp, 400.0, 5.0, 1.0, maneuvers=7,
                                map_area_m2=t.shape[0] * t.shape[1] * 25.0, eval_footprint_m=FOOTPRINT,
                                surface_points=judged_images(cfg.to_dict()).surface_points)
    assert est.total_s == pytest.approx(direct.total_s, rel=1e-3)
    assert est.setup_s > 0 and est.replay_s > 0 and est.pictures_s > 0


def test_survey_estimate_counts_setup_replay_and_pictures():
    """The parts besides planning and judging, fitted to the 400 s valley survey (process
    CPU time, median of 3): set-up 2.5 s, replay 0.2 s, pictures 2.6 s; the whole
    estimate then reproduces that survey's 52.6 s (median of 3, the machine to itself; the
    9 primitives, the default then)."""
    from fisherview.jobs.survey_job import survey_time_estimate
    from fisherview.scenario import terrain_from_spec
    cfg = survey_cfg("--terrain", "valley", "--duration", "400", "--maneuvers", "9")
    est = survey_time_estimate(cfg, terrain_from_spec("valley", 5.0), cfg.camera.camera())
    assert est.setup_s == pytest.approx(2.5, abs=0.2) and est.pictures_s == pytest.approx(2.6, abs=0.2)
    assert est.replay_s == pytest.approx(0.2, abs=0.05)
    assert est.total_s == pytest.approx(52.6, rel=0.1)
    d = est.to_dict()
    assert d["estimated_wall_time_s"] == pytest.approx(est.total_s, abs=0.05)
    assert {"estimated_setup_s", "estimated_replay_s", "estimated_pictures_s"} <= set(d)
    base = dict(roi_area_m2=VALLEY_ROI_M2, footprint_m=FOOTPRINT, duration_s=400.0, resolution=5.0)
    fine, coarse = (budget.survey_time(**base, eval_resolution=r) for r in (0.5, 2.0))
    assert fine.pictures_s > coarse.pictures_s > budget.survey_time(**base, eval_resolution=None).pictures_s
    pts = budget.survey_time(**base, eval_resolution=1.0, surface_points=lambda rho: 1e5)
    assert pts.evaluation_s > budget.survey_time(**base, eval_resolution=1.0).evaluation_s   # the surfaces


def test_long_survey_prints_one_note_and_records_the_estimate(tmp_path, monkeypatch, capsys):
    """A survey over the threshold (lowered here, so the run stays tiny) prints one note
    with shorter settings, is flown anyway, and its summary holds the estimate."""
    from fisherview.jobs.survey_job import run_survey
    cfg = survey_cfg("--terrain", "valley", "--resolution", "10", "--width", "360", "--height", "270",
                     "--eval-resolution", "4", "--duration", "30", "--depth", "1", "--quiet")
    monkeypatch.setattr(budget, "SETUP_S", 0.0)       # without the fixed parts the judging dominates this tiny run
    monkeypatch.setattr(budget, "PICTURES_S", 0.0)
    run_survey(cfg, tmp_path / "quiet", show_progress=False)
    assert "note: this survey" not in capsys.readouterr().err          # short: no note
    monkeypatch.setattr(budget, "LONG_RUN_S", 0.0)
    out = run_survey(cfg, tmp_path / "long", show_progress=False)
    notes = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("note: this survey")]
    assert len(notes) == 1
    assert "--eval-resolution 10 (~" in notes[0] and "--evaluator none (~" in notes[0]   # evaluation dominates here
    s = json.loads((out / "summary.json").read_text())
    assert s["estimated_wall_time_s"] > 0 and s["estimated_planning_cycles"] == 3
    assert s["n_images"] > 0                                             # not refused
    q = json.loads((tmp_path / "quiet" / "summary.json").read_text())
    assert {k: v for k, v in q.items()} == s                             # same run, same summary


def test_long_nbv_run_prints_one_note(tmp_path, monkeypatch, capsys):
    from fisherview.jobs.nbv_job import run_nbv
    args = ["nbv", "--out", "x", "--terrain", "valley", "--resolution", "10", "--width", "360", "--height", "270",
            "--evaluator", "none", "--select", "3", "--candidates", "5", "--quiet"]
    cfg = config_from_args(NBVConfig, build_parser().parse_args(args), SCENARIO + NBV)
    monkeypatch.setattr(budget, "LONG_RUN_S", 0.0)
    run_nbv(cfg, tmp_path / "n", show_progress=False)
    notes = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("note: this next-best-view run")]
    assert len(notes) == 1 and "3 greedy steps" in notes[0]
    assert (tmp_path / "n" / "progress.csv").is_file()
