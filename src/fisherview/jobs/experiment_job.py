"""``fisherview experiment``: the paper's studies as sweeps of independent tasks on Dask.

Each task is one run folder (``DIR/<kind>/<terrain>/<method>/<variant>/s<seed>``) whose
finishing file (``progress.csv`` for next-best-view runs, ``summary.json`` for surveys) is
written last and atomically, so a sweep that is killed and started again skips every
finished task, resumes an interrupted survey from its checkpoint, and neither loses nor
duplicates results. A local cluster is started by default (one single-threaded worker
process per core); ``--scheduler ADDRESS`` uses an existing Dask cluster whose workers
see the same output folder.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from ..config import ExperimentConfig, NBVConfig, SurveyConfig, TimingConfig, default_of, merge
from ..errors import InputError
from ..io.runs import atomic_write_text, read_csv, write_config, write_csv
from .sweep import _cfg_dict, run_task, run_tasks, task_done  # noqa: F401 (run_task, task_done: the API)

KINDS = ("nbv", "resolution", "survey", "timing", "survey-fair")


def presets() -> dict:
    return yaml.safe_load(resources.files("fisherview").joinpath("data/presets.yaml").read_text(encoding="utf-8"))


#: preset keys that set a field of a task's configuration (the other keys describe the
#: sweep: terrains, metrics, planners, seeds, widths, duration per terrain, ...)
PRESET_FIELDS = {"resolution": "scenario.resolution", "eval_resolution": "evaluation.resolution",
                 "width": "camera.width", "height": "camera.height", "candidates": "candidates",
                 "select": "select", "eval_every": "evaluation.every", "wind": "wind", "depth": "active.depth"}


def preset_overrides(p: dict, keys) -> dict:
    """The dotted configuration overrides of the preset ``p`` for ``keys``."""
    return {PRESET_FIELDS[k]: p[k] for k in keys if k in p}


def nbv_task_config(terrain, metric, seed, p, width=None) -> NBVConfig:
    """One next-best-view task: the preset merged over the defaults (the image height
    follows the width at 4:3)."""
    w = int(width or p.get("width", default_of(NBVConfig, "camera.width")))
    o = preset_overrides(p, ("resolution", "candidates", "select", "eval_every", "eval_resolution"))
    o.update({"scenario.terrain": terrain, "scenario.seed": seed, "metric": metric, "camera.width": w,
              "camera.height": int(round(w * 3 / 4))})
    return merge(NBVConfig(), o)


def nbv_variant_config(spec, roi, label, seed, p) -> NBVConfig:
    """A next-best-view task whose ``label`` is a metric or one of the preset's
    ``variants`` (a metric plus configuration overrides, e.g. a lookahead)."""
    v = dict((p.get("variants") or {}).get(label) or {"metric": label})
    cfg = nbv_task_config(spec, v.pop("metric"), seed, p)
    return merge(cfg, {"scenario.roi": roi, **v})


def survey_task_config(terrain, planner, seed, p) -> SurveyConfig:
    """One survey task: the preset merged over the defaults; the seed also picks the start
    (:func:`~fisherview.simulate.seed_start`), and the survey flies its whole budget (no
    early stop)."""
    from ..simulate import seed_start
    o = preset_overrides(p, ("resolution", "wind", "width", "height", "depth", "eval_resolution"))
    corner, along = seed_start(seed)
    o.update({"planner": planner, "scenario.terrain": terrain, "scenario.seed": seed,
              "duration_s": p["duration"][terrain], "start.corner": corner, "start.along_edge": along,
              "complete.fraction": 2.0})
    return merge(SurveyConfig(), o)


def build_tasks(kind: str, preset: dict, out: Path, seeds: int | None = None, terrains=None) -> list[dict]:
    """The sweep's tasks: ``{"kind", "cfg" (a stage configuration), "dir"}``."""
    p = preset[kind]
    n_seeds = int(seeds or p.get("seeds", 1))
    tlist = terrains or p.get("terrains", ["valley"])
    tasks = []
    if kind == "nbv":
        from .fair_job import fair_terrains
        found, skipped = fair_terrains(tlist)
        if skipped:
            import sys
            print(f"note: skipping {', '.join(skipped)}: no DEM (set FISHERVIEW_DEM_DIR)", file=sys.stderr)
        for name, spec, roi in found:
            for m in p["metrics"]:
                for s in range(n_seeds):
                    cfg = nbv_variant_config(spec, roi, m, s, p)
                    tasks.append({"kind": "nbv", "cfg": cfg, "dir": str(out / "nbv" / _slug(name) / m / f"s{s}"),
                                  "label": m, "terrain": _slug(name)})
    elif kind == "resolution":
        for t in tlist:
            for m in p["metrics"]:
                for w in p["widths"]:
                    for s in range(n_seeds):
                        cfg = nbv_task_config(t, m, s, p, width=w)
                        tasks.append({"kind": "nbv", "cfg": cfg,
                                      "dir": str(out / "resolution" / _slug(t) / m / f"w{w}" / f"s{s}")})
    elif kind == "survey":
        for t in tlist:
            if t not in p["duration"]:
                p["duration"][t] = 600
            for pl in p["planners"]:
                for s in range(n_seeds):
                    cfg = survey_task_config(t, pl, s, p)
                    tasks.append({"kind": "survey", "cfg": cfg, "dir": str(out / "survey" / _slug(t) / pl / f"s{s}")})
    elif kind == "timing":
        for r in p["resolutions"]:
            tasks.append({"kind": "timing", "cfg": TimingConfig(resolution=r, repeats=p["repeats"]),
                          "dir": str(out / "timing" / f"{r:g}m")})
    else:
        raise InputError(f"unknown experiment {kind!r}; choose from {', '.join(KINDS)}")
    return tasks


def _slug(terrain: str) -> str:
    return Path(terrain).stem if terrain.endswith((".tif", ".tiff")) else terrain


def run_experiment(cfg: ExperimentConfig, out: Path, show_progress=True) -> Path:
    """Run the sweep ``cfg.kind`` of preset ``cfg.preset`` into ``out`` (finished tasks are
    skipped) and aggregate it; returns ``out``, which holds ``<kind>.csv``,
    ``<kind>_summary.md`` (the table the command prints), pictures and
    ``experiment_<kind>.yaml`` (the preset values and the task folders)."""
    kind, preset_name, seeds, terrains = cfg.kind, cfg.preset, cfg.seeds, cfg.terrains
    terrains = list(terrains) if terrains else None
    allp = presets()
    if preset_name not in allp:
        raise InputError(f"unknown preset {preset_name!r}; choose from {', '.join(allp)}")
    if kind not in KINDS:
        raise InputError(f"unknown experiment {kind!r}; choose from {', '.join(KINDS)}")
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create {out}: {exc.strerror or exc}") from None
    if kind == "survey-fair":
        from .fair_job import run_fair
        return run_fair(cfg, out, allp[preset_name][kind], show_progress)
    tasks = build_tasks(kind, allp[preset_name], out, seeds, terrains)
    write_config(out / f"experiment_{kind}.yaml", {"kind": kind, "preset": preset_name, "preset_values":
                                                   allp[preset_name][kind], "tasks": [t["dir"] for t in tasks]})
    run_tasks(tasks, cfg, f"experiment {kind}", show_progress)
    aggregate(kind, tasks, out)
    return out


# ------------------------------------------------------------------------ aggregation
def aggregate(kind, tasks, out: Path) -> dict:
    if kind in ("nbv", "resolution"):
        rows = []
        for t in tasks:
            d = Path(t["dir"])
            if not (d / "progress.csv").is_file():
                continue
            cfg = _cfg_dict(t["cfg"])
            for r in read_csv(d / "progress.csv"):
                rows.append({"terrain": t.get("terrain") or _slug(cfg["terrain"]), "metric": t.get("label") or
                             cfg["metric"], "width": cfg["camera"]["width"],
                             "seed": cfg["seed"], **{k: r.get(k, "") for k in ("n_views", "uncertainty", "observed",
                                                                              "mean_agl", "precision", "completeness")}})
        cols = ["terrain", "metric", "width", "seed", "n_views", "uncertainty", "observed", "mean_agl", "precision",
                "completeness"]
        write_csv(out / f"{kind}.csv", cols, rows)
        table = nbv_table(rows, kind)
        if kind == "nbv":
            table += "\n" + nbv_paired_table(rows)
        atomic_write_text(out / f"{kind}_summary.md", table)
        from ..viz import plot_experiment_nbv
        plot_experiment_nbv(rows, out / f"{kind}.png", kind)
        return {"rows": len(rows), "table": table}
    if kind == "survey":
        rows, curves = [], []
        for t in tasks:
            d = Path(t["dir"])
            if not (d / "summary.json").is_file():
                continue
            s = json.loads((d / "summary.json").read_text())
            cfg = _cfg_dict(t["cfg"])
            rows.append({"terrain": _slug(cfg["terrain"]), "planner": cfg["planner"], "seed": cfg["seed"],
                         "duration_s": cfg.get("duration_s"),
                         **{k: s.get(k) for k in ("n_images", "time_to_90_s", "precision_at_90", "time_to_95_s",
                                                  "precision_at_95", "final_precision", "final_completeness",
                                                  "min_clearance_m", "clearance_violations")}})
            for r in read_csv(d / "progress.csv"):
                curves.append({"terrain": _slug(cfg["terrain"]), "planner": cfg["planner"], "seed": cfg["seed"],
                               **{k: r.get(k, "") for k in ("time", "n_images", "uncertainty", "precision",
                                                            "completeness")}})
        write_csv(out / "survey.csv", list(rows[0].keys()) if rows else ["terrain"], rows)
        write_csv(out / "survey_curves.csv", ["terrain", "planner", "seed", "time", "n_images", "uncertainty",
                                              "precision", "completeness"], curves)
        table = survey_table(rows)
        atomic_write_text(out / "survey_summary.md", table)
        from ..viz import plot_experiment_survey
        plot_experiment_survey(curves, out / "survey.png")
        return {"rows": len(rows), "table": table}
    rows = [json.loads((Path(t["dir"]) / "timing.json").read_text()) for t in tasks
            if (Path(t["dir"]) / "timing.json").is_file()]
    write_csv(out / "timing.csv", list(rows[0].keys()) if rows else ["resolution_m"], rows)
    table = "| cell | cycle median (ms) | min | max | distinct views | paper (s) |\n|---|---|---|---|---|---|\n" + "".join(
        f"| {r['resolution_m']:g} m | {r['cycle_ms_median']:.0f} | {r['cycle_ms_min']:.0f} | {r['cycle_ms_max']:.0f} | "
        f"{r['distinct_views']} | {r['paper_s']} |\n" for r in rows)
    atomic_write_text(out / "timing_summary.md", table)
    return {"rows": len(rows), "table": table}


def _f(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def nbv_table(rows, kind="nbv"):
    """Mean (std) over seeds of completeness at 10/20/30 views, precision at the first
    evaluation, mean AGL of the first 20 views."""
    groups = {}
    for r in rows:
        groups.setdefault((r["terrain"], r["metric"], r["width"]), []).append(r)
    lines = ["| terrain | metric | width | seeds | C@5 | C@10 | C@20 | C@30 | P first eval | P@30 | mean AGL first 20 (m) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (terrain, metric, width), rs in sorted(groups.items()):
        seeds = sorted({r["seed"] for r in rs})

        def at(n, key):
            v = [_f(r[key]) for r in rs if int(r["n_views"]) == n]
            v = [x for x in v if not math.isnan(x)]
            return (np.mean(v), np.std(v)) if v else (math.nan, math.nan)

        first = []
        for s in seeds:
            ev = [r for r in rs if r["seed"] == s and r["precision"] not in ("", None)]
            if ev:
                first.append(_f(min(ev, key=lambda r: int(r["n_views"]))["precision"]))
        n_max = max(int(r["n_views"]) for r in rs)
        agl = [_f(r["mean_agl"]) for r in rs if int(r["n_views"]) == min(20, n_max)]
        c5, c10, c20, c30 = (at(n, "completeness") for n in (5, 10, 20, 30))
        p30 = at(30, "precision")
        ms = lambda v: "-" if math.isnan(v[0]) else f"{v[0]:.3f} ({v[1]:.3f})"
        m1 = lambda v: "-" if not v or all(math.isnan(x) for x in v) else f"{np.nanmean(v):.3f}"
        lines.append(f"| {terrain} | {metric} | {width} | {len(seeds)} | {ms(c5)} | {ms(c10)} | {ms(c20)} | {ms(c30)} | "
                     f"{m1(first)} | {'-' if math.isnan(p30[0]) else f'{p30[0]:.3f}'} | "
                     f"{'-' if not agl else f'{np.mean(agl):.1f}'} |")
    return "\n".join(lines) + "\n"


#: the baselines the Fisher utilities are compared with, paired by seed (same candidates)
PAIRED_BASELINES = ("geometric", "exploration")


def nbv_paired_table(rows, counts=(5, 10, 20, 30)):
    """Per terrain, each Fisher utility (metric or variant label starting with
    ``fisher``) minus each of :data:`PAIRED_BASELINES`: the mean over seeds of the paired
    completeness difference at ``counts`` images, with its 95 % bootstrap interval (an
    interval above 0 means ahead beyond the seed noise)."""
    from ..stats import bootstrap_mean
    val = {}
    for r in rows:
        if r["completeness"] not in ("", None):
            val[(r["terrain"], r["metric"], r["seed"], int(r["n_views"]))] = _f(r["completeness"])
    keys = sorted({(r["terrain"], r["metric"]) for r in rows})
    head = " | ".join(f"ΔC@{n}" for n in counts)
    lines = [f"| terrain | Fisher utility | minus | seeds | {head} |", "|---|---|---|---|" + "---|" * len(counts)]
    for terrain, ours in keys:
        if not str(ours).startswith("fisher"):
            continue
        for base in PAIRED_BASELINES:
            if (terrain, base) not in keys:
                continue
            seeds = sorted({r["seed"] for r in rows if r["terrain"] == terrain and r["metric"] == ours} &
                           {r["seed"] for r in rows if r["terrain"] == terrain and r["metric"] == base})
            cells = []
            for n in counts:
                d = [val[(terrain, ours, s, n)] - val[(terrain, base, s, n)] for s in seeds
                     if (terrain, ours, s, n) in val and (terrain, base, s, n) in val]
                m, lo, hi = bootstrap_mean(d)
                cells.append("-" if math.isnan(m) else
                             f"{'**' if lo > 0 else ''}{m:+.3f} [{lo:+.3f}, {hi:+.3f}]{'**' if lo > 0 else ''}")
            lines.append(f"| {terrain} | {ours} | {base} | {len(seeds)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def survey_table(rows):
    from ..stats import bootstrap_ratio, censored_values, ratio_text
    groups = {}
    for r in rows:
        groups.setdefault((r["terrain"], r["planner"]), []).append(r)
    lines = ["| terrain | planner | seeds | t95 (s), mean (std) | precision at 95 % | t90 (s) | final completeness | "
             "violations | min clearance (m) |", "|---|---|---|---|---|---|---|---|---|"]
    ratio = {}
    for (terrain, planner), rs in sorted(groups.items()):
        t95 = [_f(r["time_to_95_s"]) for r in rs]
        t90 = [_f(r["time_to_90_s"]) for r in rs]
        p95 = [_f(r["precision_at_95"]) for r in rs]
        ok = [x for x in t95 if not math.isnan(x)]
        # a run that never reached 95 % counts at its flight budget: the mean is then a lower bound
        ratio.setdefault(terrain, {})[planner] = censored_values(t95, [_f(r.get("duration_s")) for r in rs])
        mean = lambda v: "-" if all(math.isnan(x) for x in v) else f"{np.nanmean(v):.0f}"  # noqa: E731
        t95_text = (f"never ({len(rs)} of {len(rs)})" if not ok else
                    f"{np.mean(ok):.0f} ({np.std(ok):.0f})" + ("" if len(ok) == len(t95) else
                                                                f" [{len(t95) - len(ok)} never]"))
        p95_ok = [x for x in p95 if not math.isnan(x)]
        lines.append(f"| {terrain} | {planner} | {len(rs)} | {t95_text} | "
                     f"{f'{np.mean(p95_ok):.3f}' if p95_ok else '-'} | "
                     f"{mean(t90)} | {np.mean([_f(r['final_completeness']) for r in rs]):.3f} | "
                     f"{sum(int(r['clearance_violations']) for r in rs)} | "
                     f"{min(_f(r['min_clearance_m']) for r in rs):.1f} |")
    for terrain, d in ratio.items():
        if "active" in d and "coverage" in d:
            (cov, cov_cens), (act, act_cens) = d["coverage"], d["active"]
            lines.append(f"\n{terrain}: coverage / active time to 95 % completeness [95 % CI] = "
                         f"{ratio_text(*bootstrap_ratio(cov, act), cov_cens, act_cens)}"
                         f"{' (never-reached runs at their budget)' if cov_cens or act_cens else ''} "
                         "(paper, valley: 3.2x)")
    return "\n".join(lines) + "\n"


def discover(kind: str, root: Path) -> list[dict]:
    """Tasks (kind, cfg, dir) of the finished runs found under ``root/kind`` (each run's
    own config.yaml), so any folder of runs can be summarised."""
    marker = {"nbv": "progress.csv", "resolution": "progress.csv", "survey": "summary.json",
              "timing": "timing.json"}[kind]
    tasks = []
    for m in sorted(Path(root, kind).rglob(marker)):
        cfg = yaml.safe_load((m.parent / "config.yaml").read_text())
        task = {"kind": "nbv" if kind == "resolution" else kind, "cfg": cfg, "dir": str(m.parent)}
        if kind == "nbv":   # nbv/<terrain>/<metric or variant>/s<seed>
            task.update(label=m.parent.parent.name, terrain=m.parent.parent.parent.name)
        tasks.append(task)
    return tasks


def summarize(kind: str, root: Path) -> dict:
    return aggregate(kind, discover(kind, Path(root)), Path(root))
