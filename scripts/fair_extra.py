"""Two additions to ``fisherview experiment survey-fair`` runs (session 11), both through
the protocol's own :func:`fisherview.jobs.fair_job.task_config` (the same budgets, starts,
judge and folder layout):

``fixed``: a cell's result runs with a given tuned lawnmower instead of the sweep's choice
(to skip the sweep when time is short; the choice is written to ``tuned.yaml`` as not
swept, and a later full ``survey-fair`` run replaces it):

    .venv/bin/python scripts/fair_extra.py fixed OUT hinwil --planners active,tuned,paper \\
        --tuned '{"coverage.agl_m": 108, "coverage.side_overlap": 0.6, "coverage.turn_images": true}'

``hindsight``: the best distinct lane geometries (height, side overlap, direction) of a
cell's tuning sweep, each in its best stage-2 variant, ranked by the sweep's own score on
the calibration seeds, flown on the RESULT seeds. An upper bound for the baseline, never a
choice (that would tune on the result seeds). Prints each one's times and its ratio to
active with a bootstrap interval:

    .venv/bin/python scripts/fair_extra.py hindsight OUT valley slope --top 3 --hindsight-out OUT/hindsight

``active-sweep``: the active planner given the same chance as the lawnmower (session 12):
a small sweep of its two height settings on the CALIBRATION seeds (the ceiling
``active.max_agl_m`` and the density reference ``information.density_range_m``, each a
multiple of the requirement's height), the fastest to 95 % chosen by the protocol's own
rule (``fair_job._best``), then flown on the result seeds into ``CELL/active_tuned``. The
default active row stays in the table; this one is reported beside it:

    .venv/bin/python scripts/fair_extra.py active-sweep OUT valley --ceilings 1.0,1.25,1.5 --drefs 0.75,1.0

``variant``: the active planner with given settings (``--set`` JSON of dotted config
fields), on the calibration seeds (``--on tune``, into ``CELL/variant_tuning/NAME``) or on
the result seeds (``--on result``, into ``CELL/NAME``), reported beside the default active
row and the tuned lawnmower with bootstrap intervals (session 13: the feature prior):

    .venv/bin/python scripts/fair_extra.py variant OUT valley --name active_fprior \
        --set '{"information.feature_prior": "scene"}' --on tune

OUT is the ``--out`` of the survey-fair run; the requirement is ``--accuracy`` (0.5 m).
Real DEMs need ``FISHERVIEW_DEM_DIR``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import yaml

from fisherview.config import ExperimentConfig
from fisherview.io.runs import write_config
from fisherview.jobs import fair_job as fj
from fisherview.jobs.experiment_job import presets
from fisherview.jobs.sweep import run_tasks
from fisherview.stats import bootstrap_ratio, ratio_text

#: the sweep's fields beyond height and side overlap, at the values a saved config omits
_SWEPT_DEFAULTS = {"coverage.lane_direction": "fastest", "coverage.crosshatch": False, "coverage.turn_images": False}
_KEYS = ("coverage.agl_m", "coverage.side_overlap", *_SWEPT_DEFAULTS)


def _cell(out: Path, name: str, a: float) -> Path:
    return out / "survey-fair" / name / f"a{a:g}"


def fixed(args, p):
    tuned = {**_SWEPT_DEFAULTS, **json.loads(args.tuned)}
    tasks = []
    for name, spec, roi in fj.fair_terrains(args.terrains)[0]:
        base, terrain = fj.cell_scenario(p, spec, roi)
        h_req = fj.requirement_height(base, args.accuracy)
        budget = fj.budget_s(p, base, terrain, h_req)
        cell = _cell(args.out, name, args.accuracy)
        cell.mkdir(parents=True, exist_ok=True)
        write_config(cell / "tuned.yaml", {"chosen": tuned, "from": "given (fair_extra.py fixed; not swept)",
                                           "requirement_height_m": h_req, "budget_s": budget, "tune_seeds": []})
        for planner in args.planners.split(","):
            for s in range(args.seeds):
                tc = fj.task_config(p, spec, roi, s, args.accuracy, budget, planner,
                                    tuned if planner == "tuned" else None)
                tasks.append({"kind": "survey", "cfg": tc, "dir": str(cell / planner / f"s{s}")})
    run_tasks(tasks, ExperimentConfig(workers=args.workers), "fair_extra fixed", False)


def _times(d: Path, n: int):
    out = []
    for s in range(n):
        m = d / f"s{s}" / "summary.json"
        if not m.is_file():
            return None
        out.append(json.loads(m.read_text()).get("time_to_95_s"))
    return out


def hindsight(args, p):
    hs = Path(args.hindsight_out)
    tasks, cells = [], []
    for name, spec, roi in fj.fair_terrains(args.terrains)[0]:
        cell = _cell(args.out, name, args.accuracy)
        budget = float(yaml.safe_load((cell / "tuned.yaml").read_text())["budget_s"])
        pool = []
        for st in ("1", "2"):
            for v in sorted((cell / "tuning" / st).iterdir()):
                sc = fj._score(v, budget)
                runs = sorted(v.glob("s*/config.yaml"))
                if sc is None or not runs:
                    continue
                c = yaml.safe_load(runs[0].read_text())["coverage"]
                cov = {k: c.get(k.split(".")[1], _SWEPT_DEFAULTS.get(k)) for k in _KEYS}
                pool.append((sc[0], sc[1], cov))
        pool.sort(key=lambda r: (r[0], r[1]))
        geos, chosen = [], []
        for _, _, cov in pool:
            geo = (cov["coverage.agl_m"], cov["coverage.side_overlap"], cov["coverage.lane_direction"])
            if geo not in geos:
                geos.append(geo)
                chosen.append(cov)
            if len(chosen) == args.top:
                break
        cells.append((name, cell, budget, chosen))
        for cov in chosen:
            for s in range(args.seeds):
                tc = fj.task_config(p, spec, roi, s, args.accuracy, budget, "tuned", cov)
                tasks.append({"kind": "survey", "cfg": tc, "dir": str(hs / name / fj._variant_slug(cov) / f"s{s}")})
    run_tasks(tasks, ExperimentConfig(workers=args.workers), "fair_extra hindsight", False)
    for name, cell, budget, chosen in cells:
        act = _times(cell / "active", args.seeds)
        a = [budget if t is None else t for t in act]
        print(f"{name}: active {[None if t is None else round(t) for t in act]}, mean {sum(a) / len(a):.1f} s")
        for cov in chosen:
            ts = _times(hs / name / fj._variant_slug(cov), args.seeds)
            c = [budget if t is None else t for t in ts]
            print(f"  {fj._variant_slug(cov)}: {['never' if t is None else round(t, 1) for t in ts]}, mean "
                  f"{sum(c) / len(c):.1f} s, lawnmower / active {ratio_text(*bootstrap_ratio(c, a), None in ts, None in act)}")


def active_sweep(args, p):
    from fisherview.config import merge
    tseeds = [int(x) for x in p.get("tune_seeds", [100])]
    ceil_f = [float(v) for v in args.ceilings.split(",")]
    dref_f = [float(v) for v in args.drefs.split(",")]
    cells = []
    for name, spec, roi in fj.fair_terrains(args.terrains)[0]:
        base, terrain = fj.cell_scenario(p, spec, roi)
        h = fj.requirement_height(base, args.accuracy)
        cell = _cell(args.out, name, args.accuracy)
        budget = float(yaml.safe_load((cell / "tuned.yaml").read_text())["budget_s"])
        variants = []
        for cf in ceil_f:
            for df in dref_f:
                o = {"active.max_agl_m": round(min(cf * h, base.safety.max_agl_m), 3),
                     "information.density_range_m": round(df * h, 3)}
                variants.append(({"ceiling_factor": cf, "dref_factor": df, **o},
                                 cell / "active_tuning" / f"c{cf:g}_d{df:g}"))
        cells.append((name, spec, roi, cell, budget, variants))
    def cfg_of(spec, roi, seed, budget, v):
        tc = fj.task_config(p, spec, roi, seed, args.accuracy, budget, "active")
        return merge(tc, {k: val for k, val in v.items() if "." in k})
    tasks = [{"kind": "survey", "cfg": cfg_of(spec, roi, s, budget, v), "dir": str(d / f"s{s}")}
             for name, spec, roi, cell, budget, variants in cells for v, d in variants for s in tseeds]
    run_tasks(tasks, ExperimentConfig(workers=args.workers), "fair_extra active-sweep: tuning", False)
    tasks, chosen = [], []
    for name, spec, roi, cell, budget, variants in cells:
        for v, d in variants:
            sc = fj._score(d, budget)
            print(f"{name} {d.name}: mean t95 over seeds {tseeds} {sc[0]:.1f} s, final C {sc[2]:.3f}")
        v, d = fj._best(variants, budget)
        write_config(cell / "active_tuned.yaml", {"chosen": v, "from": str(d), "tune_seeds": tseeds,
                                                  "budget_s": budget})
        chosen.append((name, cell, budget, v))
        tasks += [{"kind": "survey", "cfg": cfg_of(spec, roi, s, budget, v), "dir": str(cell / "active_tuned" / f"s{s}")}
                  for s in range(args.seeds)]
    run_tasks(tasks, ExperimentConfig(workers=args.workers), "fair_extra active-sweep: result seeds", False)
    for name, cell, budget, v in chosen:
        rows = {k: _times(cell / k, args.seeds) for k in ("active", "active_tuned", "tuned")}
        at = rows["active_tuned"]
        a = [budget if t is None else t for t in at]
        print(f"{name}: active tuned on seeds {tseeds}: ceiling x{v['ceiling_factor']:g}, d_ref x{v['dref_factor']:g}: "
              f"{['never' if t is None else round(t, 1) for t in at]}, mean {sum(a) / len(a):.1f} s")
        for k in ("active", "tuned"):
            ts = rows[k]
            if ts is None:
                continue
            c = [budget if t is None else t for t in ts]
            print(f"  {k}: mean {sum(c) / len(c):.1f} s; {k} / active tuned "
                  f"{ratio_text(*bootstrap_ratio(c, a), None in ts, None in at)}")


def variant(args, p):
    from fisherview.config import merge
    over = json.loads(args.set)
    seeds = [int(x) for x in p.get("tune_seeds", [100])] if args.on == "tune" else list(range(args.seeds))
    tasks, cells = [], []
    for name, spec, roi in fj.fair_terrains(args.terrains)[0]:
        cell = _cell(args.out, name, args.accuracy)
        budget = float(yaml.safe_load((cell / "tuned.yaml").read_text())["budget_s"])
        d = cell / "variant_tuning" / args.name if args.on == "tune" else cell / args.name
        cells.append((name, cell, budget, d))
        for s in seeds:
            tc = merge(fj.task_config(p, spec, roi, s, args.accuracy, budget, "active"), over)
            tasks.append({"kind": "survey", "cfg": tc, "dir": str(d / f"s{s}")})
    run_tasks(tasks, ExperimentConfig(workers=args.workers), f"fair_extra variant {args.name}", False)
    for name, cell, budget, d in cells:
        if args.on == "tune":
            ref = cell / "active_tuning" / "c1.5_d1"   # the default: ceiling 1.5x, d_ref 1x the height
            for k, dd in (("variant", d), ("default active", ref)):
                sc = fj._score(dd, budget) if dd.is_dir() else None
                if sc is not None:
                    print(f"{name} {k}: mean t95 over seeds {seeds} {sc[0]:.1f} s, final C {sc[2]:.3f}")
            continue
        vt = _times(d, args.seeds)
        a = [budget if t is None else t for t in vt]
        print(f"{name} {args.name} {over}: {['never' if t is None else round(t, 1) for t in vt]}, "
              f"mean {sum(a) / len(a):.1f} s")
        for k in ("active", "tuned"):
            ts = _times(cell / k, args.seeds)
            if ts is None:
                continue
            c = [budget if t is None else t for t in ts]
            print(f"  {k}: mean {sum(c) / len(c):.1f} s; {k} / {args.name} "
                  f"{ratio_text(*bootstrap_ratio(c, a), None in ts, None in vt)}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=("fixed", "hindsight", "active-sweep", "variant"))
    ap.add_argument("out", type=Path, help="the survey-fair run's --out")
    ap.add_argument("terrains", nargs="+")
    ap.add_argument("--accuracy", type=float, default=0.5)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--workers", type=int, default=int(os.environ.get("WORKERS", os.cpu_count() or 1)))
    ap.add_argument("--planners", default="active,tuned,paper", help="fixed: the planners to run")
    ap.add_argument("--tuned", default="{}", help="fixed: the tuned lawnmower's coverage fields (JSON)")
    ap.add_argument("--top", type=int, default=3, help="hindsight: how many distinct geometries")
    ap.add_argument("--hindsight-out", help="hindsight: where its runs go (default OUT/hindsight)")
    ap.add_argument("--ceilings", default="1.0,1.25,1.5", help="active-sweep: ceilings, multiples of the height")
    ap.add_argument("--drefs", default="0.75,1.0", help="active-sweep: density references, multiples of the height")
    ap.add_argument("--name", default="active_variant", help="variant: the row's folder name")
    ap.add_argument("--set", default="{}", help="variant: the active planner's config fields (JSON, dotted keys)")
    ap.add_argument("--on", choices=("tune", "result"), default="tune", help="variant: calibration or result seeds")
    args = ap.parse_args()
    args.hindsight_out = args.hindsight_out or str(args.out / "hindsight")
    p = presets()[args.preset]["survey-fair"]
    {"fixed": fixed, "hindsight": hindsight, "active-sweep": active_sweep, "variant": variant}[args.mode](args, p)


if __name__ == "__main__":
    main()
