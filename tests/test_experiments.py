"""Experiment sweeps on Dask: tidy outputs, and a sweep killed midway loses nothing."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def run_cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "fisherview.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=1200, **kw)


def finished(out):
    """The runs a rerun must not touch: the sweep's own rule (``sweep.task_done``), its
    marker file and the config, which a run writes last. (Seen in session 17's CI on a
    loaded machine: counting progress.csv alone, a run killed after it and before its
    config was counted finished, and rightly run again.)"""
    return sorted(p.parent for p in Path(out).glob("nbv/*/*/*/progress.csv") if (p.parent / "config.yaml").is_file())


def _refuse_odd(task):
    """A worker's task runner for the test below: refuses the odd tasks' input."""
    from fisherview.errors import InputError
    d = Path(task["dir"])
    if int(d.name) % 2:
        raise InputError(f"task {d.name} is odd")
    d.mkdir(parents=True, exist_ok=True)
    (d / "timing.json").write_text("{}")
    return str(d)


def test_a_refused_task_does_not_stop_the_sweep(tmp_path):
    import pytest
    from fisherview.config import ExperimentConfig
    from fisherview.errors import InputError
    from fisherview.jobs.sweep import run_tasks
    tasks = [{"kind": "timing", "cfg": None, "dir": str(tmp_path / str(k))} for k in range(6)]
    before = os.environ.get("NUMBA_NUM_THREADS")
    with pytest.raises(InputError, match=r"3 of 6 tasks were refused .* first, .*/1: task 1 is odd"):
        run_tasks(tasks, ExperimentConfig(workers=2), "test sweep", show_progress=False, runner=_refuse_odd)
    assert sorted(p.parent.name for p in tmp_path.glob("*/timing.json")) == ["0", "2", "4"]
    # the workers' single thread is not left in this process's environment (Numba here keeps its own)
    assert os.environ.get("NUMBA_NUM_THREADS") == before


def test_a_slow_cluster_shutdown_is_a_note_not_a_failure(capsys):
    """Seen in session 17: all 75 tasks of `experiment nbv` done, then a worker slow to
    stop on a loaded machine made Dask raise TimeoutError from cluster.close(), a
    traceback and no summary table. The shutdown now says so in one note and returns."""
    import logging
    from fisherview.jobs.sweep import shutdown

    class Closing:
        def __init__(self, exc=None):
            self.exc, self.closed = exc, False

        def close(self):
            self.closed = True
            logging.getLogger("distributed.nanny").warning("Worker process still alive, killing")
            if self.exc:
                raise self.exc

    before = logging.getLogger("distributed").level
    client, cluster = Closing(), Closing(TimeoutError())
    shutdown(client, cluster)
    err = capsys.readouterr().err
    assert client.closed and cluster.closed
    assert err.count("\n") == 1 and err.startswith("note: the Dask local cluster did not shut down cleanly")
    assert "Traceback" not in err and "still alive" not in err
    assert logging.getLogger("distributed").level == before             # put back
    shutdown(Closing(), None)                                           # an external scheduler: no cluster
    assert capsys.readouterr().err == ""
    with pytest.raises(ZeroDivisionError):                              # a real error still surfaces
        shutdown(Closing(ZeroDivisionError()), None)


def test_killed_sweep_resumes_without_losing_or_duplicating(tmp_path):
    out = tmp_path / "exp"
    proc = subprocess.Popen([sys.executable, "-m", "fisherview.cli", "experiment", "nbv", "--preset", "quick",
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and not finished(out):
        time.sleep(0.2)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)  # the worst case: no chance to clean up
    proc.wait(timeout=60)
    done_before = {p: (p / "progress.csv").stat().st_mtime_ns for p in finished(out)}
    assert 1 <= len(done_before) < 6
    # a SIGKILL may leave temporaries (.tmp-*), but every output under its own name is whole
    for p in Path(out).rglob("*"):
        if p.is_file() and not p.name.startswith(".tmp-"):
            assert p.stat().st_size > 0, p
    for d in done_before:
        rows = list(csv.DictReader(open(d / "progress.csv")))
        assert len(rows) == 15 and all(r["uncertainty"] not in ("", None) for r in rows), d
        assert len((d / "views.csv").read_text().splitlines()) == 1 + 15, d
    again = run_cli("experiment", "nbv", "--preset", "quick", "--out", out, "--quiet")
    assert again.returncode == 0, again.stderr
    after = finished(out)
    assert len(after) == 6
    for p, mtime in done_before.items():  # finished tasks were not run again
        assert (p / "progress.csv").stat().st_mtime_ns == mtime
    rows = list(csv.DictReader(open(out / "nbv.csv")))
    keys = [(r["metric"], r["seed"], r["n_views"]) for r in rows]
    assert len(keys) == len(set(keys)) == 6 * 15
    summary = (out / "nbv_summary.md").read_text()
    assert (out / "nbv.png").stat().st_size > 1000 and "| valley | fisher |" in summary
    assert "| valley | fisher-matched | exploration | 2 |" in summary and "ΔC@5" in summary  # paired differences


def test_nbv_variants_and_real_dems_make_labelled_tasks(tmp_path, monkeypatch):
    from fisherview.jobs.experiment_job import build_tasks
    monkeypatch.setenv("FISHERVIEW_DEM_DIR", str(tmp_path / "none"))
    preset = {"nbv": {"terrains": ["valley", "sertig"], "metrics": ["fisher", "la"], "seeds": 2, "candidates": 20,
                      "select": 5, "variants": {"la": {"metric": "fisher", "lookahead": 4}}}}
    tasks = build_tasks("nbv", preset, tmp_path)
    assert [(t["terrain"], t["label"]) for t in tasks[::2]] == [("valley", "fisher"), ("valley", "la")]
    assert tasks[2]["cfg"].lookahead == 4 and tasks[0]["cfg"].lookahead == 0
    assert tasks[2]["cfg"].metric == "fisher" and tasks[3]["dir"].endswith("nbv/valley/la/s1")


def test_experiment_bad_input(tmp_path):
    p = run_cli("experiment", "nbv", "--preset", "nonsense", "--out", tmp_path / "x")
    assert p.returncode == 2 and p.stderr.startswith("error:") and "preset" in p.stderr
    p = run_cli("experiment", "dance", "--out", tmp_path / "x")
    assert p.returncode == 2 and "unknown experiment" in p.stderr


def test_survey_fair_quick_protocol_end_to_end(tmp_path):
    """The quick survey-fair preset (valley, 1 m, 1 seed): tuning runs apart from the
    results, the chosen lawnmower recorded, one table row per planner, the curves, and a
    rerun that runs nothing again."""
    import yaml
    out = tmp_path / "fair"
    p = run_cli("experiment", "survey-fair", "--preset", "quick", "--seeds", "1", "--out", out, "--quiet")
    assert p.returncode == 0, p.stderr
    root = out / "survey-fair" / "valley" / "a1"
    tuned = yaml.safe_load((root / "tuned.yaml").read_text())
    assert "/tuning/" in tuned["from"] and tuned["tune_seeds"] == [100]
    assert tuned["chosen"]["coverage.agl_m"] in (108.0, 135.0)   # 1.0 / 1.25 x the height for 1 m at 540 px
    for planner in ("active", "tuned", "paper"):
        cfg = yaml.safe_load((root / planner / "s0" / "config.yaml").read_text())
        assert cfg["seed"] == 0 and cfg["evaluation"]["e_max"] == [1.0] and cfg["duration_s"] == tuned["budget_s"]
        if planner == "active":     # the preset's camera trigger (1 s), not the paper's 2 s interval
            assert cfg["active"]["view_interval_s"] == 1.0
    table = (out / "survey_fair_summary.md").read_text()
    assert all(f"| valley | 1 | {pl} | " in table for pl in ("active", "tuned", "paper")), table
    assert table in p.stdout
    rows = list(csv.DictReader(open(out / "survey_fair.csv")))
    assert sorted(r["planner"] for r in rows) == ["active", "paper", "tuned"]
    assert (out / "survey_fair.png").stat().st_size > 1000
    stamp = {d: (d / "summary.json").stat().st_mtime_ns for d in root.glob("*/s0")}
    again = run_cli("experiment", "survey-fair", "--preset", "quick", "--seeds", "1", "--out", out, "--quiet")
    assert again.returncode == 0, again.stderr
    assert {d: (d / "summary.json").stat().st_mtime_ns for d in root.glob("*/s0")} == stamp


def test_survey_table_counts_a_never_reached_run_at_its_budget():
    """A lawnmower that never reaches 95 % gives a lower bound on the ratio, not NaN."""
    from fisherview.jobs.experiment_job import survey_table

    def row(planner, seed, t95, duration=600.0):
        return {"terrain": "slope", "planner": planner, "seed": seed, "duration_s": duration,
                "time_to_95_s": t95, "precision_at_95": None if t95 is None else 0.99, "time_to_90_s": None,
                "final_completeness": 0.9, "min_clearance_m": 40.0, "clearance_violations": 0}
    rows = [row("active", 0, 200.0), row("active", 1, 300.0), row("coverage", 0, None), row("coverage", 1, None)]
    t = survey_table(rows)
    assert "nan" not in t
    assert "| slope | coverage | 2 | never (2 of 2) | - | - |" in t
    assert "= ≥2.40x [2.00, 3.00] (never-reached runs at their budget)" in t   # 600 / 250; 600 / 300, 600 / 200
    rows[2]["time_to_95_s"], rows[3]["time_to_95_s"] = 500.0, 500.0
    assert "= 2.00x [1.67, 2.50] (paper" in survey_table(rows)
    rows[0]["time_to_95_s"] = None                                       # both censored: no direction
    assert "= ?" not in survey_table(rows) and "= ≤" in survey_table(rows)
