"""Helpers shared by the jobs: progress bars, camera presets from options, evaluation."""

from __future__ import annotations

import sys
from contextlib import contextmanager



@contextmanager
def progress(description: str, total: int, enabled: bool = True):
    """A rich progress bar on stderr (quiet when stderr is not a terminal and CI is set)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn
    from rich.console import Console
    console = Console(file=sys.stderr)
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TimeRemainingColumn(), console=console, disable=not enabled, transient=False) as prog:
        task = prog.add_task(description, total=total)

        def advance(n=1, **fields):
            prog.update(task, advance=n, **fields)
        yield advance


def evaluation_columns(e_max):
    cols = []
    for e in e_max:
        tag = f"{e:g}"
        cols += [f"precision@{tag}", f"completeness@{tag}", f"fscore@{tag}"]
    return cols


def make_fast_evaluator(cfg, camera, **overrides):
    """The fast evaluator of a run configuration: its truth (:func:`~fisherview.scenario.truth_terrain`,
    with the built-ins' relief), its seed and landmark density; the model's parameters
    from ``fast_evaluator_calibration.yaml`` unless given in ``overrides`` (fields of
    :class:`~fisherview.evaluation.FastEvaluatorConfig`)."""
    from ..evaluation import FastEvaluator, FastEvaluatorConfig
    from ..scenario import truth_terrain
    from ..config import EvaluationConfig, ScenarioConfig
    ev_cfg = EvaluationConfig.from_dict(cfg.get("evaluation"))   # older runs: the defaults
    fields = dict(seed=ScenarioConfig.from_dict(cfg).seed, landmarks_per_cell=ev_cfg.landmarks_per_cell)
    fields.update(overrides)
    return FastEvaluator(truth_terrain(cfg), camera, FastEvaluatorConfig(**fields))


def metrics_row(evaluator, P, R, n, e_max):
    mets, err, _ = evaluator.evaluate(P, R, n_views=n, e_max=e_max)
    row = {}
    for m in mets:
        tag = f"{m.e_max:g}"
        row[f"precision@{tag}"] = m.precision
        row[f"completeness@{tag}"] = m.completeness
        row[f"fscore@{tag}"] = m.fscore
    first = mets[0]
    row["precision"] = first.precision
    row["completeness"] = first.completeness
    return row, err


def announce_long_run(what: str, estimate_at, resolution: float, eval_resolution: float | None):
    """Estimate the run's wall time with ``estimate_at(resolution, eval_resolution)`` (a
    :class:`~fisherview.budget.TimeEstimate`; ``eval_resolution`` None = no evaluator)
    and, when it is long (:data:`~fisherview.budget.LONG_RUN_S`), print one ``note:``
    line on stderr with the settings that would make it shorter. Never refuses. Returns
    the estimate."""
    from .. import budget
    est = estimate_at(resolution, eval_resolution)
    if est.total_s <= budget.LONG_RUN_S:
        return est

    def coarser(r):
        return next((x for x in budget.RESOLUTION_LADDER if x >= 2 * r), 2 * r)
    alts = [(f"--resolution {coarser(resolution):g}", estimate_at(coarser(resolution), eval_resolution))]
    if eval_resolution is not None:
        alts.append((f"--eval-resolution {coarser(eval_resolution):g}",
                     estimate_at(resolution, coarser(eval_resolution))))
        alts.append(("--evaluator none", estimate_at(resolution, None)))
    note = budget.long_run_note(what, est, alts)
    if note:
        print(note, file=sys.stderr)
    return est
