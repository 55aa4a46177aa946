"""``fisherview experiment survey-fair``: active against the strongest lawnmower, at the
accuracy the user asks for.

For every terrain (the built-in valley and slope, and the real Sertig and Hinwil DEMs
with their bundled ROIs, when the DEM folder is there) and every requirement ``a``
(metres of vertical error):

1. **Budget.** Every planner gets the same flight time: ``budget_factor`` x the
   estimated time of a lawnmower at the requirement's height, at least ``min_budget_s``
   (a high requirement height leaves few lanes, and 1.5x of a short plan is too short
   to measure a time to 95 %)
   (:func:`fisherview.requirement.requirement_settings`, side overlap 0.75).
2. **Tuning** (calibration runs, kept apart from the results: their own folder and
   seeds ``tune_seeds``, the choice being the best mean over them, so their starts
   (:func:`~fisherview.simulate.seed_start`: corner and place along its edge), judge
   noise and landmarks are not a result seed's; the judge's grid
   ``tune_eval_resolution`` when set, to save time): a small
   staged sweep of the lawnmower, all with the shortest lane order. Stage 1: height
   (factors of the requirement's height) x side overlap x lane direction (fastest, or
   along the contours, which on a slope keeps the height above ground that "fastest"
   gives away to shorter up-and-down lanes). Stage 2, at the best of stage 1:
   cross-hatch x images in turns x forward overlap (the stage-1 0.8 and, with
   ``trigger_interval_s``, the overlap at which the camera fires that often, when higher:
   :func:`fast_trigger_overlap`). The chosen
   configuration is the one with the earliest time to 95 % completeness at ``a``
   (ties: shorter flight) and is written to ``tuned.yaml``.
3. **Results** (seeds 0..n-1; the seed picks the start of every planner, corner and
   place along the edge, and the judge's noise): ``active`` (the Fisher planner, planning and judged for ``a``),
   ``tuned`` (the chosen lawnmower) and ``paper`` (the paper's lawnmower: 100 m above
   ground, boustrophedon along the long side). With ``trigger_interval_s`` (the camera's
   fastest trigger, the same for both) the active planner takes an image that often
   (``active.view_interval_s``) instead of every 2 s. Every flight starts at the seed's start
   and flies its whole budget; the fast judge evaluates every ``eval_every`` images and
   the first image count reaching 90 / 95 % is found to one image (bisection).

The table gives per planner the mean time to 95 % completeness at ``a`` (runs that never
reach it are counted at the budget and marked), the precision there, the flight distance
and images to 95 %, and the ratio of mean times coverage / active with a bootstrap 95 %
interval over seeds. COLMAP judging of one seed per cell is :mod:`fisherview.jobs.fair_colmap`.
"""

from __future__ import annotations

import json
import math
import os
from importlib import resources
from pathlib import Path

import numpy as np

from ..config import ExperimentConfig, SurveyConfig, merge
from ..errors import InputError
from ..io.runs import atomic_write_text, read_csv, write_config, write_csv
from ..simulate import seed_start
from ..stats import bootstrap_ratio, censored_mean, censored_values, ratio_text
from .fair_colmap import colmap_row, colmap_table_lines, colmap_tasks
from .survey_job import first_reaching, path_length

__all__ = ["run_fair", "fair_terrains", "FAIR_PLANNERS", "fair_table", "aggregate_fair"]

FAIR_PLANNERS = ("active", "tuned", "paper")
#: the real DEMs of the protocol: file in the DEM folder, bundled ROI
FAIR_DEMS = {"sertig": ("sertig.tif", "sertig.geojson"), "hinwil": ("hinwil.tif", "hinwil.geojson")}
#: preset keys that set fields of every task
_FIELDS = {"resolution": "scenario.resolution", "eval_resolution": "evaluation.resolution", "width": "camera.width",
           "height": "camera.height", "depth": "active.depth", "wind": "wind", "eval_every": "evaluation.every"}
#: the tuned lawnmower's fixed choices (the sweep varies the rest)
_TUNED_BASE = {"coverage.lane_order": "shortest", "coverage.lane_direction": "fastest", "coverage.fly_from_start": True}


def dem_dir() -> Path:
    """The folder of the real DEMs: ``$FISHERVIEW_DEM_DIR`` or ``../shared/data/dem``."""
    return Path(os.environ.get("FISHERVIEW_DEM_DIR", "../shared/data/dem"))


def fair_terrains(names) -> tuple[list[tuple[str, str, str | None]], list[str]]:
    """([(name, terrain spec, ROI path or None)], names skipped because their DEM is missing)."""
    out, skipped = [], []
    for n in names:
        if n in FAIR_DEMS:
            tif, roi = FAIR_DEMS[n]
            p = dem_dir() / tif
            if not p.is_file():
                skipped.append(n)
                continue
            out.append((n, str(p.resolve()), str(resources.files("fisherview").joinpath("data/rois", roi))))
        else:
            out.append((n, n, None))
    return out, skipped


def _base_config(p: dict, spec: str, roi, seed: int, accuracy: float, duration: float) -> dict:
    o = _preset_fields(p)
    corner, along = seed_start(seed)
    o.update({"scenario.terrain": spec, "scenario.roi": roi, "scenario.seed": int(seed),
              "start.corner": corner, "start.along_edge": along,
              "complete.fraction": 2.0, "duration_s": float(duration),
              "accuracy_m": float(accuracy), "evaluation.refine": (0.9, 0.95)})
    return o


def task_config(p, spec, roi, seed, accuracy, duration, planner, coverage=None) -> SurveyConfig:
    """One run: ``planner`` active | tuned | paper with the requirement applied
    (:func:`~fisherview.requirement.resolve_requirement`; the lawnmowers' heights are
    set explicitly: the paper's 100 m, the tuned one's from the sweep)."""
    from ..requirement import resolve_requirement
    o = _base_config(p, spec, roi, seed, accuracy, duration)
    explicit = set()
    if planner == "active":
        o["planner"] = "active"
        if p.get("trigger_interval_s"):
            o["active.view_interval_s"] = float(p["trigger_interval_s"])
    else:
        o["planner"] = "coverage"
        o["coverage.fly_from_start"] = True
        if planner == "paper":
            o["coverage.agl_m"] = 100.0
        else:
            o.update(_TUNED_BASE)
            o.update(coverage or {})
        explicit.add("coverage.agl_m")
    return resolve_requirement(merge(SurveyConfig(), o), explicit)


def _preset_fields(p: dict) -> dict:
    """The dotted task fields the preset sets (resolution, camera, judge, ...)."""
    return {v: p[k] for k, v in _FIELDS.items() if k in p}


def cell_scenario(p, spec, roi):
    """(the configuration a cell's tasks start from, its planning terrain)."""
    from ..scenario import terrain_from_spec
    cfg = merge(SurveyConfig(), {**_preset_fields(p), "scenario.terrain": spec, "scenario.roi": roi})
    return cfg, terrain_from_spec(spec, cfg.scenario.resolution, roi)


def requirement_height(cfg: SurveyConfig, accuracy) -> float:
    """The lawnmower's height above ground for ``accuracy`` (:mod:`fisherview.requirement`), metres."""
    from ..requirement import requirement_settings
    h, _ = requirement_settings(cfg.camera.camera(), cfg.coverage.forward_overlap, cfg.safety.clearance_m,
                                cfg.safety.max_agl_m, accuracy)
    return h


def budget_s(p, cfg: SurveyConfig, terrain, h_req: float) -> float:
    """The flight time every planner gets (module docstring, step 1), seconds."""
    from ..plausibility import lawnmower_estimate
    est = lawnmower_estimate(terrain, cfg.camera.camera(), cfg.vehicle.airspeed_mps, cfg.vehicle.min_turn_radius_m,
                             h_req, 0.75)
    budget = 10 * math.ceil(p.get("budget_factor", 1.5) * est.flight_time_s / 10)
    return float(min(p.get("max_budget_s", 3600), max(p.get("min_budget_s", 0), budget)))


def _heights(p, cfg: SurveyConfig, terrain, h_req: float):
    """The sweep's heights (factors of the requirement's height, within the clearance and
    the height limit), without those from which one image covers the whole ROI (no
    survey to fly: the survey refuses them)."""
    from ..plausibility import check_roi_larger_than_footprint
    lo, hi = cfg.safety.clearance_m + 5.0, cfg.safety.max_agl_m
    out = []
    for h in sorted({round(min(max(f * h_req, lo), hi), 1) for f in p["sweep"]["height_factor"]}):
        try:
            check_roi_larger_than_footprint(terrain, cfg.camera.camera(), h)
        except InputError:
            continue
        out.append(h)
    return out


def fast_trigger_overlap(cfg: SurveyConfig, agl_m: float, interval_s: float) -> float:
    """The forward overlap at which a lawnmower at ``agl_m`` over level ground takes an
    image every ``interval_s`` seconds at the airspeed (spacing = (1 - overlap) x the
    along-track footprint 2 h tan(vfov / 2)), rounded down to 0.001 (never slower);
    0 when the footprint is shorter than one interval's flight."""
    along = 2.0 * agl_m * cfg.camera.camera().tan_half_v
    fo = 1.0 - cfg.vehicle.airspeed_mps * interval_s / along
    return max(0.0, math.ceil(fo * 1000 - 1e-9) / 1000)


def _forward_overlaps(p, cfg: SurveyConfig, agl_m: float) -> list:
    """Stage 2's forward overlaps: None (the default) and, with ``trigger_interval_s``,
    :func:`fast_trigger_overlap` when it is higher."""
    out = [None]
    if p.get("trigger_interval_s"):
        fo = fast_trigger_overlap(cfg, agl_m, float(p["trigger_interval_s"]))
        if fo > cfg.coverage.forward_overlap and fo < 1.0:
            out.append(fo)
    return out


def _variant_slug(cov: dict) -> str:
    short = {"coverage.agl_m": "h", "coverage.side_overlap": "so", "coverage.lane_direction": "dir",
             "coverage.crosshatch": "x", "coverage.turn_images": "ti", "coverage.forward_overlap": "fo"}
    return "_".join(f"{short[k]}{v if not isinstance(v, bool) else int(v)}" for k, v in sorted(cov.items()))


def _score(d: Path, budget: float):
    """(mean time to 95 % over the tuning seeds' runs in ``d``, each run that never got
    there counted at the budget; mean flight distance; mean final completeness; whether
    every run got there; the runs' trajectory samples below the terrain clearance)."""
    ts, dist, comp, bad = [], [], [], 0
    for m in sorted(d.glob("s*/summary.json")):
        s = json.loads(m.read_text())
        ts.append(s.get("time_to_95_s"))
        dist.append(s.get("distance_m", math.inf))
        comp.append(s.get("final_completeness") or 0.0)
        bad += int(s.get("clearance_violations") or 0)
    if not ts:
        return None
    mean, _ = censored_mean(ts, [budget] * len(ts))
    return mean, float(np.mean(dist)), float(np.mean(comp)), all(t is not None for t in ts), bad


def _best(variants: list[tuple[dict, Path]], budget: float) -> tuple[dict, Path]:
    """The earliest to 95 % on average over the tuning seeds (runs that never get there at
    the budget; ties: shorter flight); when none reaches it on any seed, the most complete.
    A configuration whose flights went below the terrain clearance on any seed is never
    chosen; when every one did, that is an error."""
    scored, unsafe = [], []
    for cov, d in variants:
        sc = _score(d, budget)
        if sc is None:
            continue
        mean, dist, comp, _, bad = sc
        if bad:
            unsafe.append(d.name)
            continue
        reached = mean < budget
        scored.append(((0, mean, dist) if reached else (1, -comp, dist), cov, d))
    if not scored and unsafe:
        raise InputError(f"every tuning configuration flew below the terrain clearance ({', '.join(unsafe)})")
    if not scored:
        raise RuntimeError("no tuning run finished")   # pragma: no cover - run_tasks raises first
    scored.sort(key=lambda s: s[0])
    return scored[0][1], scored[0][2]


def run_fair(cfg: ExperimentConfig, out: Path, preset: dict, show_progress=True) -> Path:
    """The protocol of the module docstring into ``out/survey-fair``; returns ``out``."""
    from .sweep import run_tasks
    p = preset
    names = list(cfg.terrains) if cfg.terrains else list(p["terrains"])
    terrains, skipped = fair_terrains(names)
    if skipped:
        import sys
        print(f"note: skipping {', '.join(skipped)}: no DEM in {dem_dir()} (set FISHERVIEW_DEM_DIR)", file=sys.stderr)
    if not terrains:
        raise InputError("survey-fair has no terrain to run (the DEMs are missing and no built-in was chosen)")
    n_seeds = int(cfg.seeds or p.get("seeds", 5))
    root = Path(out) / "survey-fair"
    cells = []
    for name, spec, roi in terrains:
        base, terrain = cell_scenario(p, spec, roi)
        for a in (cfg.requirements or p["requirements"]):
            h_req = requirement_height(base, a)
            cells.append({"terrain": name, "spec": spec, "roi": roi, "accuracy": float(a), "h_req": h_req,
                          "budget": budget_s(p, base, terrain, h_req), "heights": _heights(p, base, terrain, h_req),
                          "dir": root / name / f"a{a:g}", "base": base})
    tseeds = [int(x) for x in p.get("tune_seeds", [p.get("tune_seed", 100)])]

    def tune_tasks(c, cov, stage):
        out = []
        for ts in tseeds:
            tc = task_config(p, c["spec"], c["roi"], ts, c["accuracy"], c["budget"], "tuned", cov)
            if p.get("tune_eval_resolution"):   # a coarser judge grid for the sweep's choice (cost)
                tc = merge(tc, {"evaluation.resolution": float(p["tune_eval_resolution"])})
            out.append({"kind": "survey", "cfg": tc, "dir": str(c["dir"] / "tuning" / stage / _variant_slug(cov) /
                                                             f"s{ts}")})
        return out

    # stage 1: height x side overlap
    stage1 = {}
    for c in cells:
        stage1[id(c)] = [{"coverage.agl_m": h, "coverage.side_overlap": so, "coverage.lane_direction": direction,
                          "coverage.crosshatch": False, "coverage.turn_images": False}
                         for h in c["heights"]
                         for so in p["sweep"]["side_overlap"] for direction in p["sweep"]["lane_direction"]]
    tasks1 = [t for c in cells for cov in stage1[id(c)] for t in tune_tasks(c, cov, "1")]
    run_tasks(tasks1, cfg, "survey-fair tuning 1/2", show_progress)
    stage2 = {}
    for c in cells:
        best1, _ = _best([(cov, c["dir"] / "tuning" / "1" / _variant_slug(cov)) for cov in stage1[id(c)]], c["budget"])
        variants = [{**best1, "coverage.crosshatch": bool(x), "coverage.turn_images": bool(ti),
                     **({} if fo is None else {"coverage.forward_overlap": fo})}
                    for x in p["sweep"]["crosshatch"] for ti in p["sweep"]["turn_images"]
                    for fo in _forward_overlaps(p, c["base"], best1["coverage.agl_m"])]
        variants = [v for v in variants if v != best1]
        stage2[id(c)] = (best1, variants)
    tasks2 = [t for c in cells for cov in stage2[id(c)][1] for t in tune_tasks(c, cov, "2")]
    run_tasks(tasks2, cfg, "survey-fair tuning 2/2", show_progress)
    results = []
    for c in cells:
        best1, variants = stage2[id(c)]
        pool = [(best1, c["dir"] / "tuning" / "1" / _variant_slug(best1))]
        pool += [(cov, c["dir"] / "tuning" / "2" / _variant_slug(cov)) for cov in variants]
        chosen, d = _best(pool, c["budget"])
        c["tuned"] = chosen
        write_config(c["dir"] / "tuned.yaml", {"chosen": chosen, "from": str(d), "requirement_height_m": c["h_req"],
                                               "budget_s": c["budget"], "tune_seeds": tseeds})
        for planner in FAIR_PLANNERS:
            for s in range(n_seeds):
                tc = task_config(p, c["spec"], c["roi"], s, c["accuracy"], c["budget"], planner,
                                 chosen if planner == "tuned" else None)
                results.append({"kind": "survey", "cfg": tc, "dir": str(c["dir"] / planner / f"s{s}"),
                                "cell": (c["terrain"], c["accuracy"]), "planner": planner, "seed": s,
                                "budget": c["budget"]})
    run_tasks(results, cfg, "survey-fair results", show_progress)
    n_colmap = int(p.get("colmap_seeds", 0) if cfg.colmap_seeds is None else cfg.colmap_seeds)
    colmap = [c for t in results if t["seed"] < n_colmap for c in colmap_tasks(p, t)]
    if colmap:
        from ..evaluation.render import rendering_available
        ok, why = rendering_available()
        if not ok:
            raise InputError(f"survey-fair with COLMAP needs rendering: {why} (or pass --colmap-seeds 0)")
        run_tasks(colmap, cfg, "survey-fair COLMAP", show_progress)
    write_config(Path(out) / "experiment_survey-fair.yaml",
                 {"kind": "survey-fair", "preset": cfg.preset, "preset_values": p, "skipped": skipped,
                  "tasks": [t["dir"] for t in results],
                  "tuned": {f"{c['terrain']}/a{c['accuracy']:g}": c["tuned"] for c in cells}})
    aggregate_fair(results, Path(out), float(p.get("colmap_image_scale", 0.5)))
    return Path(out)


# ------------------------------------------------------------------------ aggregation
def _first_reaching(rows, level=0.95):
    """The first row whose completeness reaches ``level`` (None: none does)."""
    k = first_reaching(rows, level)
    return None if k is None else rows[k]


def aggregate_fair(results, out: Path, colmap_scale: float = 0.5) -> str:
    """The protocol's tables and plot of the finished ``results`` into ``out``; COLMAP's
    judgements at ``colmap_scale`` of the camera's resolution (:mod:`.fair_colmap`)."""
    rows, curves = [], []
    for t in results:
        d = Path(t["dir"])
        if not (d / "summary.json").is_file():
            continue
        s = json.loads((d / "summary.json").read_text())
        prog = read_csv(d / "progress.csv")
        first = _first_reaching(prog)
        terrain, acc = t["cell"]
        dist95 = None
        if first is not None:   # distance flown to the first image at 95 %
            tr = read_csv(d / "trajectory.csv")
            dist95 = path_length(np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in tr
                                           if float(r["t"]) <= float(first["time"]) + 1e-9]))
        rows.append({"terrain": terrain, "accuracy_m": acc, "planner": t["planner"], "seed": t["seed"],
                     "budget_s": t["budget"], "time_to_95_s": s.get("time_to_95_s"),
                     "precision_at_95": s.get("precision_at_95"), "images_to_95": first and int(first["n_images"]),
                     "distance_to_95_m": dist95, "time_to_90_s": s.get("time_to_90_s"), "n_images": s["n_images"],
                     "distance_m": s.get("distance_m"), "final_completeness": s.get("final_completeness"),
                     "final_precision": s.get("final_precision"), "min_clearance_m": s["min_clearance_m"],
                     "clearance_violations": s["clearance_violations"], **(colmap_row(d, colmap_scale) or {})})
        for r in prog:
            if r.get("completeness") not in (None, ""):
                curves.append({"terrain": terrain, "accuracy_m": acc, "planner": t["planner"], "seed": t["seed"],
                               "time": r["time"], "n_images": r["n_images"], "precision": r["precision"],
                               "completeness": r["completeness"]})
    cols = ["terrain", "accuracy_m", "planner", "seed", "budget_s", "time_to_95_s", "precision_at_95", "images_to_95",
            "distance_to_95_m", "time_to_90_s", "n_images", "distance_m", "final_completeness", "final_precision",
            "min_clearance_m", "clearance_violations", "colmap", "colmap_final_completeness", "colmap_final_precision",
            "colmap_registered_fraction", "colmap_image_scale"]
    write_csv(out / "survey_fair.csv", cols, rows)
    write_csv(out / "survey_fair_curves.csv", ["terrain", "accuracy_m", "planner", "seed", "time", "n_images",
                                               "precision", "completeness"], curves)
    table = fair_table(rows)
    atomic_write_text(out / "survey_fair_summary.md", table)
    from ..viz import plot_fair_curves
    plot_fair_curves(curves, out / "survey_fair.png")
    return table


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _mean_sd(v):
    v = [x for x in map(_num, v) if not math.isnan(x)]
    return "-" if not v else f"{np.mean(v):.0f} ({np.std(v):.0f})" if len(v) > 1 else f"{v[0]:.0f}"


def _censored(rs, key):
    """(the runs' times ``key``, those that never got there at their budget; whether any did not)."""
    t, cens = censored_values([None if r.get(key) in (None, "") else _num(r[key]) for r in rs],
                              [float(r["budget_s"]) for r in rs])
    return t.tolist(), cens


def fair_table(rows) -> str:
    """The markdown table of the protocol (module docstring)."""
    groups = {}
    for r in rows:
        groups.setdefault((r["terrain"], float(r["accuracy_m"])), {}).setdefault(r["planner"], []).append(r)
    lines = ["| terrain | accuracy (m) | planner | reached 95 % | t95 (s), mean (sd) | precision at 95 % | "
             "distance to 95 % (m) | images to 95 % | coverage / active [95 % CI] | t90 (s) | "
             "t90 coverage / active |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (terrain, acc), by in sorted(groups.items()):
        act = by.get("active", [])
        for planner in [p for p in FAIR_PLANNERS if p in by]:
            rs = sorted(by[planner], key=lambda r: int(r["seed"]))
            t = [_num(r["time_to_95_s"]) for r in rs if r["time_to_95_s"] not in (None, "")]
            t95, c95 = _censored(rs, "time_to_95_s")
            t90, c90 = _censored(rs, "time_to_90_s")
            tt = f"{'≥' if c95 else ''}{np.mean(t95):.0f}" + (f" ({np.std(t):.0f})" if len(t) > 1 else "")
            prec = [_num(r["precision_at_95"]) for r in rs if r["precision_at_95"] not in (None, "")]
            ratio = ratio90 = ""
            if planner != "active" and act:
                (a95, ac95), (a90, ac90) = _censored(act, "time_to_95_s"), _censored(act, "time_to_90_s")
                ratio = ratio_text(*bootstrap_ratio(t95, a95), c95, ac95)
                ratio90 = ratio_text(*bootstrap_ratio(t90, a90), c90, ac90)
            lines.append(f"| {terrain} | {acc:g} | {planner} | {len(t)}/{len(rs)} | {tt} | "
                         f"{'-' if not prec else f'{np.mean(prec):.3f}'} | "
                         f"{_mean_sd([r['distance_to_95_m'] for r in rs])} | {_mean_sd([r['images_to_95'] for r in rs])}"
                         f" | {ratio} | {'≥' if c90 else ''}{np.mean(t90):.0f} | {ratio90} |")
    lines += colmap_table_lines(rows, list(FAIR_PLANNERS))
    lines.append("\nRuns that never reach 95 % count at the budget (≥: the ratio is at least this; ≤: at most). "
                 "Violations of the terrain clearance: "
                 f"{sum(int(r['clearance_violations']) for r in rows)} in {len(rows)} runs.")
    return "\n".join(lines) + "\n"


def summarize_fair(root: Path) -> str:
    """The table of the finished runs under ``root/survey-fair`` (each run's config and
    the folder layout ``<terrain>/a<accuracy>/<planner>/s<seed>``)."""
    import yaml
    results = []
    for m in sorted(Path(root, "survey-fair").glob("*/a*/*/s*/summary.json")):
        d = m.parent
        cfg = yaml.safe_load((d / "config.yaml").read_text())
        results.append({"dir": str(d), "cell": (d.parents[2].name, float(d.parents[1].name[1:])),
                        "planner": d.parent.name, "seed": int(cfg["seed"]), "budget": float(cfg["duration_s"])})
    exp = Path(root, "experiment_survey-fair.yaml")
    pv = yaml.safe_load(exp.read_text()).get("preset_values", {}) if exp.is_file() else {}
    return aggregate_fair(results, Path(root), float(pv.get("colmap_image_scale", 0.5)))
