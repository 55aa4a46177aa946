"""The survey-fair protocol's pieces: one-image refinement of the time to a level, the
censored means and bootstrap ratio of its table, and the table itself."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fisherview.jobs.fair_job import fair_table, task_config
from fisherview.jobs.survey_job import refine_first
from fisherview.stats import bootstrap_ratio, censored_mean, ratio_text


def _rows(curve, every, n_views=200):
    marks = list(range(every, n_views + 1, every))   # as the survey: every N images and the last
    marks += [] if marks[-1] == n_views else [n_views]
    return [{"n_images": n, "completeness": curve(n)} for n in marks]


@given(st.integers(2, 190), st.integers(2, 25))
@settings(max_examples=60, deadline=None)
def test_refine_first_finds_the_first_image_of_a_monotone_curve(first, every):
    curve = lambda n: 0.95 if n >= first else 0.5 + 0.4 * n / 200   # noqa: E731
    rows = _rows(curve, every)
    calls = []

    def evaluate(n):
        calls.append(n)
        return {"n_images": n, "completeness": curve(n)}
    new = refine_first(rows, 0.95, evaluate)
    found = sorted(rows + new, key=lambda r: r["n_images"])
    hit = next(r["n_images"] for r in found if r["completeness"] >= 0.95)
    if first <= every:   # the first mark already reaches it: nothing brackets it
        assert new == [] and hit == every
    else:
        assert hit == first
        assert len(calls) <= math.ceil(math.log2(every)) + 1


def test_refine_first_without_a_reaching_mark_evaluates_nothing():
    rows = _rows(lambda n: 0.5, 10)
    assert refine_first(rows, 0.95, lambda n: pytest.fail("evaluated")) == []


def test_censored_mean_counts_missing_runs_at_their_budget():
    assert censored_mean([100.0, None], [400.0, 400.0]) == (250.0, True)
    assert censored_mean([100.0, 300.0], [400.0, 400.0]) == (200.0, False)


def test_bootstrap_ratio_interval_contains_the_ratio_and_narrows_with_agreement():
    rng = np.random.default_rng(1)
    a, b = 300 + rng.normal(0, 30, 8), 100 + rng.normal(0, 10, 8)
    r, lo, hi = bootstrap_ratio(a, b)
    assert lo < r < hi and abs(r - a.mean() / b.mean()) < 1e-12
    r2, lo2, hi2 = bootstrap_ratio(300 + rng.normal(0, 3, 8), 100 + rng.normal(0, 1, 8))
    assert hi2 - lo2 < (hi - lo) / 3
    assert ratio_text(r, lo, hi, True, False).startswith("≥")
    assert ratio_text(math.nan, 0, 0, False, False) == "-"


def test_fair_table_ratio_and_never_reached():
    rows = []
    for s in range(3):
        rows.append({"terrain": "valley", "accuracy_m": 0.5, "planner": "active", "seed": s, "budget_s": 600.0,
                     "time_to_95_s": 100.0 + 10 * s, "precision_at_95": 0.9, "images_to_95": 50,
                     "distance_to_95_m": 1500.0, "clearance_violations": 0})
        rows.append({"terrain": "valley", "accuracy_m": 0.5, "planner": "tuned", "seed": s, "budget_s": 600.0,
                     "time_to_95_s": 330.0, "precision_at_95": 0.95, "images_to_95": 200,
                     "distance_to_95_m": 5000.0, "clearance_violations": 0})
        rows.append({"terrain": "valley", "accuracy_m": 0.5, "planner": "paper", "seed": s, "budget_s": 600.0,
                     "time_to_95_s": None if s else 500.0, "precision_at_95": None, "images_to_95": None,
                     "distance_to_95_m": None, "clearance_violations": 0})
    t = fair_table(rows)
    tuned = next(line for line in t.splitlines() if "| tuned |" in line)
    assert "3.00x" in tuned and "3/3" in tuned
    paper = next(line for line in t.splitlines() if "| paper |" in line)
    assert "1/3" in paper and "≥567" in paper and "≥5.15x" in paper   # (500 + 600 + 600) / 3 / 110


def test_task_configs_follow_the_requirement():
    a = task_config({}, "valley", None, 1, 0.5, 300.0, "active")
    assert a.planner == "active" and a.complete.bound_m == 0.125 and a.information.sigma_max == 1.0
    assert tuple(a.evaluation.e_max) == (0.5,) and a.start.corner == "se" and a.complete.fraction > 1
    p = task_config({}, "valley", None, 2, 0.25, 300.0, "paper")
    assert p.planner == "coverage" and p.coverage.agl_m == 100.0 and p.coverage.lane_order == "boustrophedon"
    assert tuple(p.evaluation.e_max) == (0.25,) and p.start.corner == "ne"
    t = task_config({}, "valley", None, 0, 0.5, 300.0, "tuned", {"coverage.agl_m": 81.0})
    assert t.coverage.agl_m == 81.0 and t.coverage.lane_order == "shortest" and t.coverage.fly_from_start


def test_trigger_interval_sets_the_active_rate_and_the_lawnmowers_fast_overlap():
    """With the camera's fastest trigger in the preset, active images that often and the
    lawnmower's stage-2 overlap fires the camera that often on level ground."""
    from fisherview.jobs.fair_job import _forward_overlaps, cell_scenario, fast_trigger_overlap
    from fisherview.planners.grid import grid_spacing
    p = {"trigger_interval_s": 1.0}
    a = task_config(p, "valley", None, 1, 0.5, 300.0, "active")
    assert a.active.view_interval_s == 1.0
    assert task_config({}, "valley", None, 1, 0.5, 300.0, "active").active.view_interval_s == 2.0
    t = task_config(p, "valley", None, 0, 0.5, 300.0, "tuned", {"coverage.agl_m": 64.8})
    assert t.coverage.forward_overlap == 0.8            # the tuned lawnmower only by the sweep's choice
    base, _ = cell_scenario(p, "valley", None)
    for h in (40.0, 64.8, 108.0, 200.0):
        fo = fast_trigger_overlap(base, h, 1.0)
        _, photo = grid_spacing(base.camera.camera(), h, 0.75, fo)
        dt = photo / base.vehicle.airspeed_mps
        assert dt <= 1.0 + 1e-9 and dt > 0.99          # fires every second, rounded towards faster
    fos = _forward_overlaps(p, base, 64.8)
    assert fos[0] is None and 0.8 < fos[1] < 0.9
    assert _forward_overlaps({}, base, 64.8) == [None]
    assert _forward_overlaps({"trigger_interval_s": 5.0}, base, 64.8) == [None]   # slower than 0.8: not tried


def test_colmap_is_shown_beside_the_fast_judge_at_its_own_image_scale(tmp_path):
    """The protocol's COLMAP judging (fair_colmap): COLMAP's numbers are read at the
    protocol's image scale and printed with the fast judge's at that scale; a judgement at
    another scale neither counts as done nor reaches the table."""
    from fisherview.config import EvaluateConfig
    from fisherview.io.runs import write_csv
    from fisherview.jobs.fair_colmap import colmap_row, colmap_table_lines, colmap_tasks
    from fisherview.jobs.sweep import task_done

    d = tmp_path / "run"
    d.mkdir()
    write_csv(d / "views.csv", ["t"], [{"t": 2.0 * k} for k in range(1, 11)])
    (d / "summary.json").write_text('{"n_images": 10}')
    cols = ["n_images", "e_max", "precision", "completeness", "image_scale", "poses", "registered_fraction"]

    def judged(name, scale, c):
        write_csv(d / name, cols, [{"n_images": n, "e_max": 0.5, "precision": 0.9, "completeness": c * n / 10,
                                    "image_scale": scale, "poses": "estimated", "registered_fraction": 1.0}
                                   for n in (5, 10)])
    t = {"dir": str(d), "cell": ("valley", 0.5)}
    tasks = colmap_tasks({"colmap_marks": 2, "colmap_image_scale": 0.5}, t)
    assert [(x["cfg"].evaluator, x["cfg"].image_scale, x["cfg"].every) for x in tasks] == \
        [("colmap", 0.5, 5), ("fast", 0.5, 5)]
    assert not any(task_done(x) for x in tasks)
    judged("eval_colmap.csv", 1.0, 0.9)            # a full-resolution judgement, under the plain name only
    assert colmap_row(d, 0.5) is None and not task_done(tasks[0])
    assert task_done({"kind": "evaluate", "dir": str(d), "cfg": EvaluateConfig(evaluator="colmap")})
    judged("eval_colmap_x0.5_estimated.csv", 0.5, 0.6)
    judged("eval_fast_x0.5.csv", 0.5, 0.7)
    assert all(task_done(x) for x in tasks)
    r = colmap_row(d, 0.5)
    assert r["colmap"] == "10 s: C 0.300 P 0.900 (fast C 0.350 P 0.900); 20 s: C 0.600 P 0.900 (fast C 0.700 P 0.900)"
    assert r["colmap_final_completeness"] == 0.6 and r["colmap_image_scale"] == 0.5
    row = {"terrain": "valley", "accuracy_m": 0.5, "planner": "active", "seed": 0, "final_completeness": 0.95, **r}
    lines = colmap_table_lines([row], ["active", "tuned", "paper"])
    assert "0.5 of the camera's resolution" in lines[1] and r["colmap"] in lines[-1]
    assert colmap_table_lines([{"colmap": ""}], ["active"]) == []
    # a table from before the scale was recorded: COLMAP's scale is that of its one work folder
    old = tmp_path / "old"
    old.mkdir()
    (old / "views.csv").write_text((d / "views.csv").read_text())
    write_csv(old / "eval_colmap.csv", ["n_images", "e_max", "precision", "completeness"],
              [{"n_images": 10, "e_max": 0.5, "precision": 0.9, "completeness": 0.5}])
    assert colmap_row(old, 0.5) is None                       # unknown: no work folder
    (old / "colmap" / "scale0.5").mkdir(parents=True)
    assert colmap_row(old, 0.5)["colmap"] == "20 s: C 0.500 P 0.900" and colmap_row(old, 1.0) is None


def test_the_sweep_never_chooses_a_configuration_that_broke_the_clearance(tmp_path):
    import json

    from fisherview.errors import InputError
    from fisherview.jobs.fair_job import _best

    def variant(name, t95s, violations):
        d = tmp_path / name
        for k, (t, v) in enumerate(zip(t95s, violations)):
            (d / f"s{100 + k}").mkdir(parents=True)
            (d / f"s{100 + k}" / "summary.json").write_text(json.dumps(
                {"time_to_95_s": t, "distance_m": 1000.0, "final_completeness": 0.97, "clearance_violations": v}))
        return ({"agl_m": name}, d)
    fast_unsafe = variant("low", [100.0, 110.0], [0, 3])     # fastest, but one seed went below the clearance
    slow_safe = variant("high", [200.0, 210.0], [0, 0])
    assert _best([fast_unsafe, slow_safe], 600.0)[1] == slow_safe[1]
    assert _best([variant("low2", [100.0, 110.0], [0, 0]), slow_safe], 600.0)[1].name == "low2"
    with pytest.raises(InputError, match="below the terrain clearance"):
        _best([fast_unsafe], 600.0)
