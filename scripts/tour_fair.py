"""Multirotor tours judged the fair way (issue 17): the Fisher tour against the DJI-style
nadir grid and five-direction oblique pattern, by the fast judge's own time to 80 / 90 /
95 % completeness at the requirement, over several seeds and terrains.

    PYTHONPATH=src .venv/bin/python scripts/tour_fair.py run --out DIR [--name NAME]
        [--terrains valley,slope,hinwil] [--seeds 0,1,2,3,4] [--planners fisher,nadir-grid,oblique]
        [--accuracy 0.5] [--set '{"batteries": 4}']
    PYTHONPATH=src .venv/bin/python scripts/tour_fair.py table --out DIR [--name NAME]

Each run is a ``fisherview tour`` run folder ``DIR/NAME/TERRAIN/PLANNER/sSEED`` (the seed
is the candidates' and the judge's; the baselines' views do not depend on it, so their
spread over seeds is the judge's alone). The judge (the fast evaluator of the scenario, at
the survey's 1 m evaluation grid, its error threshold the requirement) scores prefixes of
the flight in flight order: every ``len / 8`` images, then the first image reaching each
level by bisection (completeness is not strictly monotone; bisection finds a first
crossing between two evaluated prefixes). The time of image n is the cumulative flight
time of ``flight.csv`` (earlier batteries' flights plus its arrival; battery swaps not
counted). ``judge.csv`` per run holds every evaluated prefix; a finished run and its
judge are reused, so an interrupted sweep resumes. Real DEMs need ``FISHERVIEW_DEM_DIR``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

LEVELS = (0.8, 0.9, 0.95)


def terrains(names):
    from fisherview.jobs.fair_job import fair_terrains
    out, skipped = fair_terrains(names)
    if skipped:
        print(f"skipped (DEM missing): {', '.join(skipped)}", file=sys.stderr)
    return out


def tour_config(spec, roi, seed, planner, accuracy, extra):
    from fisherview._config_base import merge
    from fisherview._config_tour import TourConfig
    d = {"scenario": {"terrain": spec, "roi": roi, "seed": int(seed), "resolution": 5.0}, "planner": planner,
         "accuracy_m": float(accuracy), "camera_preset": "dji-mavic3e", "batteries": 4, "candidates": 2000}
    return merge(TourConfig.from_dict(d), extra or {})      # extra: dotted keys


def _n(r):
    return int(r.get("n_images", r.get("n")))      # sessions' judge.csv files name it either way


def judge_run(run, cfg, accuracy):
    """Evaluate prefixes of the flight (module docstring); rows sorted by image count."""
    out = run / "judge.csv"
    if out.is_file():
        with open(out, newline="") as fh:
            return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    from fisherview.jobs.common import make_fast_evaluator
    from fisherview.jobs.evaluate_job import load_views
    from fisherview.jobs.survey_job import refine_first
    from fisherview.jobs.tour_job import _camera
    P, R = load_views(run)
    with open(run / "flight.csv", newline="") as fh:
        t = np.array([float(r["t_s"]) for r in csv.DictReader(fh)])
    flat = {**cfg.scenario.to_dict(), "evaluation": {"resolution": 1.0}}
    ev = make_fast_evaluator(flat, _camera(cfg)[0])
    done = {}

    def at(n):
        if n not in done:
            m = ev.evaluate(P, R, n_views=n, e_max=(accuracy,))[0][0]
            done[n] = {"n_images": n, "t_s": float(t[n - 1]), "precision": m.precision,
                       "completeness": m.completeness}
        return done[n]

    N = len(P)
    for n in sorted({max(1, round(N * k / 8)) for k in range(1, 9)}):
        at(n)
    for level in LEVELS:
        refine_first([done[n] for n in sorted(done)], level, at)
    rows = [done[n] for n in sorted(done)]
    tmp = out.with_suffix(".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, ["n_images", "t_s", "precision", "completeness"])
        w.writeheader()
        w.writerows(rows)
    tmp.replace(out)
    return rows


def first(rows, level):
    """(images, time, precision) of the first evaluated prefix at or above ``level``."""
    for r in rows:
        if r["completeness"] >= level:
            return _n(r), r["t_s"], r["precision"]
    return None


def at_time(rows, t):
    """Completeness at flight time ``t``, linear between the evaluated prefixes (0 before
    the first image; the last one's after the flight)."""
    ts = [0.0] + [r["t_s"] for r in rows]
    cs = [0.0] + [r["completeness"] for r in rows]
    return float(np.interp(t, ts, cs))


def cmd_run(a):
    from fisherview.jobs.tour_job import run_tour
    extra = json.loads(a.set) if a.set else {}
    if a.label and "," in a.planners:
        raise SystemExit("error: --label names one planner's folder")
    root = Path(a.out) / a.name
    for name, spec, roi in terrains(a.terrains.split(",")):
        for planner in a.planners.split(","):
            for seed in [int(s) for s in a.seeds.split(",")]:
                run = root / name / (a.label or planner) / f"s{seed}"
                cfg = tour_config(spec, roi, seed, planner, a.accuracy, extra)
                run_tour(cfg, run)
                rows = judge_run(run, cfg, a.accuracy)
                s = json.loads((run / "summary.json").read_text())
                f95 = first(rows, 0.95)
                print(f"{name:7s} {planner:11s} s{seed}: {s['views']:5d} views, {s['total_flight_s']:7.0f} s, "
                      f"{s['batteries_used']} batteries, judge at the end {rows[-1]['completeness']:.3f} / "
                      f"{rows[-1]['precision']:.3f}; 95 %: {f95 if f95 else 'not reached'}", flush=True)
    meta = root / "meta.json"
    runs = json.loads(meta.read_text()) if meta.is_file() else {}
    for planner in a.planners.split(","):
        runs[a.label or planner] = {"planner": planner, "accuracy_m": a.accuracy, "set": extra}
    meta.write_text(json.dumps(runs, indent=1))


def _mean_sd(x):
    x = [v for v in x if v is not None and math.isfinite(v)]
    if not x:
        return "–"
    return f"{np.mean(x):.0f} ({np.std(x, ddof=1):.0f})" if len(x) > 1 else f"{x[0]:.0f}"


def cmd_table(a):
    from fisherview.stats import bootstrap_ratio, ratio_text
    root = Path(a.out) / a.name
    print("| terrain | planner | seeds | views | flight s | batteries | judge at the end C / P | "
          "time to 80 % | 90 % | 95 % (images) | precision at 95 % |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    ratios = []
    for tdir in sorted(p for p in root.iterdir() if p.is_dir()):
        per = {}
        for pdir in sorted(p for p in tdir.iterdir() if p.is_dir()):
            runs = sorted(r for r in pdir.glob("s*") if (r / "judge.csv").is_file())
            res = []
            for r in runs:
                with open(r / "judge.csv", newline="") as fh:
                    rows = [{k: float(v) for k, v in x.items()} for x in csv.DictReader(fh)]
                s = json.loads((r / "summary.json").read_text())
                res.append((r.name, s, rows))
            per[pdir.name] = res
            lv = {L: [first(rows, L) for _, _, rows in res] for L in LEVELS}
            reach = lambda L: f"{_mean_sd([x[1] if x else None for x in lv[L]])}" + (
                f" ({sum(x is None for x in lv[L])} miss)" if any(x is None for x in lv[L]) else "")
            imgs95 = _mean_sd([x[0] if x else None for x in lv[0.95]])
            p95 = [x[2] for x in lv[0.95] if x]
            print(f"| {tdir.name} | {pdir.name} | {len(res)} | {_mean_sd([s['views'] for _, s, _ in res])} | "
                  f"{_mean_sd([s['total_flight_s'] for _, s, _ in res])} | "
                  f"{np.mean([s['batteries_used'] for _, s, _ in res]):.1f} | "
                  f"{np.mean([r[-1]['completeness'] for _, _, r in res]):.3f} / "
                  f"{np.mean([r[-1]['precision'] for _, _, r in res]):.3f} | {reach(0.8)} | {reach(0.9)} | "
                  f"{reach(0.95)} ({imgs95}) | {f'{np.mean(p95):.3f}' if p95 else '–'} |")
        ref = a.base
        if ref in per:
            for base in [p for p in per if p != ref]:
                for L in LEVELS:
                    # unpaired: the flights are independent (a baseline's views do not depend on the seed)
                    f = [first(rows, L) for _, _, rows in per[ref]]
                    o = [first(rows, L) for _, _, rows in per[base]]
                    fr, orr = [x[1] for x in f if x], [x[1] for x in o if x]
                    if fr and orr:
                        r = ratio_text(*bootstrap_ratio(orr, fr), len(orr) < len(o), len(fr) < len(f))
                        ratios.append(f"{tdir.name}: {base} / {ref} time to {L:.0%}: {r} ({len(o)} / {len(f)} "
                                      f"flights; reached by {len(orr)} / {len(fr)})")
                    else:
                        ratios.append(f"{tdir.name}: {base} / {ref} time to {L:.0%}: reached by {len(orr)} of "
                                      f"{len(o)} / {len(fr)} of {len(f)} flights")
                # equal flight time: completeness at the reference's end
                eq = []
                for nm, s, rows in per[ref]:
                    other = [x for x in per[base] if x[0] == nm]
                    if other:
                        eq.append((rows[-1]["completeness"], at_time(other[0][2], rows[-1]["t_s"])))
                if eq:
                    d = np.array([f - b for f, b in eq])
                    ratios.append(f"{tdir.name}: at {ref}'s end time, {ref} - {base} completeness "
                                  f"{d.mean():+.3f} (min {d.min():+.3f}, max {d.max():+.3f})")
    print()
    for line in ratios:
        print(f"- {line}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    t = sub.add_parser("table")
    for q in (r, t):
        q.add_argument("--out", required=True)
        q.add_argument("--name", default="base")
    t.add_argument("--base", default="fisher", help="the label the others are compared with")
    r.add_argument("--terrains", default="valley,slope,hinwil")
    r.add_argument("--seeds", default="0,1,2,3,4")
    r.add_argument("--planners", default="fisher,nadir-grid,oblique")
    r.add_argument("--accuracy", type=float, default=0.5)
    r.add_argument("--set", default=None, help="JSON of extra tour settings (dotted keys)")
    r.add_argument("--label", default=None, help="folder name for the planner (one planner), e.g. nadir-grid-tuned")
    a = p.parse_args(argv)
    {"run": cmd_run, "table": cmd_table}[a.cmd](a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
