"""Fit the fast evaluator's few parameters to COLMAP on a set of calibration flights.

    .venv/bin/python scripts/calibrate_fast_evaluator.py RUN [RUN ...] [--validate RUN ...]

Each RUN is a fisherview run folder (``config.yaml``, ``views.csv``) already judged by
COLMAP (``fisherview evaluate RUN --evaluator colmap``: ``eval_colmap.csv``). For every
image count COLMAP evaluated, the fast evaluator judges the same views (same truth, same
camera at the image scale COLMAP rendered, same e_max); the fit minimises the mean
absolute difference of the completeness and precision curves,

    J = mean over runs [ mean over evaluated steps (|c_fast - c_colmap| + |p_fast - p_colmap|) / 2 ],

over ``detection_factor`` (log scale), ``max_view_angle_deg``, ``max_scale_ratio`` (log
scale) and ``noise_growth`` (or the subset given by ``--fit``) with Nelder-Mead inside
bounds (points outside are clipped to them). Each fast evaluation takes seconds; the
fit costs ``--max-evals`` objective evaluations.

The fitted values and their provenance (which flights, when, the objective before and
after, per-run errors, the fisherview commit) go to
``src/fisherview/data/fast_evaluator_calibration.yaml`` (``--out`` to write elsewhere;
``--dry-run`` to only print), which ``FastEvaluatorConfig``'s defaults read.

Calibration and validation flights are kept apart: the fit sees only the RUN folders
given; ``--validate`` folders are scored with the fitted values (never fitted to) and
must not overlap the calibration set. Exit status 2 with an ``error:`` line on bad input.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "src" / "fisherview" / "data" / "fast_evaluator_calibration.yaml"

#: name -> (lower bound, upper bound, log scale?, initial simplex step in the fitted variable)
BOUNDS = {
    "detection_factor": (0.05, 20.0, True, math.log(1.6)),
    # at most 55°: a pair 60° apart matches nothing (the model's stated limit, tested)
    "max_view_angle_deg": (15.0, 55.0, False, 8.0),
    "max_scale_ratio": (1.5, 8.0, True, math.log(1.4)),
    "noise_growth": (0.0, 3.0, False, 0.4),
    "noise_scale": (0.1, 3.0, True, math.log(1.6)),
    "repeatability": (0.1, 1.0, False, -0.3),
    "pose_sigma_m": (0.0, 0.5, False, 0.05),
}


@dataclass
class Run:
    path: Path
    cfg: dict
    P: np.ndarray
    R: np.ndarray
    steps: np.ndarray          # image counts COLMAP evaluated
    completeness: np.ndarray   # COLMAP's, at e_max
    precision: np.ndarray
    image_scale: float
    poses: str
    evaluator: object = None


def _error(msg):
    from fisherview.errors import InputError
    return InputError(msg)


def _image_scale(run_dir: Path, given):
    if given is not None:
        return float(given)
    scales = sorted(p.name[5:] for p in (run_dir / "colmap").glob("scale*") if p.is_dir())
    if not scales:
        return 1.0
    if len(scales) > 1:
        raise _error(f"{run_dir} holds COLMAP work at several image scales ({', '.join(scales)}): "
                     f"give --image-scale")
    try:
        return float(scales[0])
    except ValueError:
        raise _error(f"{run_dir}/colmap/scale{scales[0]} does not name an image scale; give --image-scale") from None


#: evaluated steps where COLMAP registered fewer of the images are left out of the fit and
#: the scores: the fast judge models the reconstruction of registered images, not whether
#: they register (the fraction is reported with every COLMAP evaluation)
MIN_REGISTERED = 0.95


def load_run(run_dir, e_max: float, image_scale=None, min_registered: float = MIN_REGISTERED) -> Run:
    from fisherview.io.runs import read_csv
    from fisherview.jobs.evaluate_job import judged_config, load_views
    run_dir = Path(run_dir)
    cfg = judged_config(run_dir)     # a tour's terrain and seed are in its scenario part
    f = run_dir / "eval_colmap.csv"
    if not f.is_file():
        raise _error(f"{run_dir} has no eval_colmap.csv: run `fisherview evaluate {run_dir} --evaluator colmap` first")
    rows = read_csv(f)
    try:
        rows = [r for r in rows if abs(float(r["e_max"]) - e_max) < 1e-9]
        short = [r for r in rows if float(r.get("registered_fraction") or 1.0) < min_registered]
        if short and len(short) == len(rows):
            raise _error(f"{f}: COLMAP registered under {min_registered:.0%} of the images at every step")
        if short:
            print(f"note: {run_dir}: COLMAP registered under {min_registered:.0%} of the images at "
                  f"{', '.join(str(int(float(r['n_images']))) for r in short)} images; those steps are left out",
                  file=sys.stderr)
            rows = [r for r in rows if r not in short]
        rows.sort(key=lambda r: int(float(r["n_images"])))
        steps = np.array([int(float(r["n_images"])) for r in rows])
        comp = np.array([float(r["completeness"]) for r in rows])
        prec = np.array([float(r["precision"]) for r in rows])
    except (KeyError, ValueError) as exc:
        raise _error(f"{f} is malformed: {exc}") from None
    if not len(rows):
        raise _error(f"{f} has no rows at e_max {e_max:g}")
    if not (np.all(np.isfinite(comp)) and np.all(np.isfinite(prec))):
        raise _error(f"{f} has non-finite completeness or precision")
    poses = sorted({r.get("poses") or "estimated" for r in rows})
    P, R = load_views(run_dir)
    if steps.max() > len(P):
        raise _error(f"{f} evaluates {steps.max()} images but {run_dir}/views.csv has {len(P)}")
    return Run(run_dir, cfg, P, R, steps, comp, prec, _image_scale(run_dir, image_scale), ",".join(poses))


def build_evaluators(runs):
    from fisherview.jobs.common import make_fast_evaluator
    from fisherview.scenario import camera_from_config
    for r in runs:
        cam = camera_from_config(r.cfg["camera"])
        if r.image_scale != 1:
            cam = cam.scaled(r.image_scale)
        r.evaluator = make_fast_evaluator(r.cfg, cam)


def run_errors(run: Run, params: dict, e_max: float):
    """(mean |Δ completeness|, mean |Δ precision|, fast completeness, fast precision)."""
    ev = run.evaluator.with_config(replace(run.evaluator.config, **params))
    c, p = [], []
    for n in run.steps:
        m = ev.evaluate(run.P, run.R, n_views=int(n), e_max=(e_max,))[0][0]
        c.append(m.completeness)
        p.append(m.precision)
    c, p = np.array(c), np.array(p)
    return float(np.mean(np.abs(c - run.completeness))), float(np.mean(np.abs(p - run.precision))), c, p


def objective(runs, params, e_max):
    errs = [run_errors(r, params, e_max) for r in runs]
    return float(np.mean([(a + b) / 2 for a, b, _, _ in errs])), errs


def _to_vec(params, names):
    return np.array([math.log(params[k]) if BOUNDS[k][2] else params[k] for k in names])


def _from_vec(z, names):
    out = {}
    for k, v in zip(names, z):
        lo, hi, logs, _ = BOUNDS[k]
        v = math.exp(v) if logs else float(v)
        out[k] = float(min(max(v, lo), hi))
    return out


def fit(runs, start: dict, names, e_max: float, max_evals: int, log=print):
    from scipy.optimize import minimize
    cache = {}

    def f(z):
        par = _from_vec(z, names)
        key = tuple(round(par[k], 9) for k in names)
        if key not in cache:
            t0 = time.perf_counter()
            cache[key] = objective(runs, dict(start, **par), e_max)[0]
            log(f"  J = {cache[key]:.4f}  " + "  ".join(f"{k}={par[k]:.4g}" for k in names)
                + f"  ({time.perf_counter() - t0:.1f} s)")
        return cache[key]

    z0 = _to_vec(start, names)
    simplex = [z0] + [z0 + np.eye(len(names))[i] * BOUNDS[k][3] for i, k in enumerate(names)]
    res = minimize(f, z0, method="Nelder-Mead",
                   options={"initial_simplex": np.array(simplex), "maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-4})
    best = dict(start, **_from_vec(res.x, names))
    return best, float(res.fun)


def _git_commit():
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _describe(run: Run, errs, label):
    a, b, c, p = errs
    return {"run": str(run.path), "terrain": str(run.cfg.get("terrain")), "command": run.cfg.get("command"),
            "n_images": int(run.steps.max()), "steps": [int(s) for s in run.steps], "image_scale": run.image_scale,
            "colmap_poses": run.poses, f"mae_completeness_{label}": round(a, 4), f"mae_precision_{label}": round(b, 4)}


def measure_builtin(path: Path, log=print, curve: bool = True):
    """Measure the built-in terrains' texture and store it as ``texture_builtin`` in
    ``path``, keeping the parameters and provenance there: its SIFT features per megapixel
    against the footprint on the valley's truth (unless ``curve`` is False: then the stored
    curve is kept) and its response to sun shading and tilt on planes (``shading``,
    :func:`fisherview.evaluation.texture.measure_shading_response`, ~80 s)."""
    import yaml

    from fisherview.evaluation.texture import measure_feature_density, measure_shading_response
    from fisherview.io.runs import atomic_write_text
    from fisherview.scenario import truth_terrain
    old = yaml.safe_load(path.read_text()) if path.is_file() else {}
    old = old or {}
    stamp = {"date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"), "fisherview_commit": _git_commit()}
    t0 = time.perf_counter()
    if curve or not old.get("texture_builtin"):
        d = measure_feature_density(truth_terrain({"terrain": "valley", "resolution": 5.0}),
                                    source="built-in texture, measured on the valley's truth")
        log(f"built-in texture: {d.to_dict()} ({time.perf_counter() - t0:.0f} s)")
        old["texture_builtin"] = dict(d.to_dict(), **stamp)
    t0 = time.perf_counter()
    sh = measure_shading_response()
    log(f"built-in texture's shading response: {sh.to_dict()} ({time.perf_counter() - t0:.0f} s)")
    old["texture_builtin"]["shading"] = dict(sh.to_dict(), **stamp)
    body = yaml.safe_dump(old, sort_keys=False, allow_unicode=True)
    atomic_write_text(path, _HEAD + body)


_HEAD = ("# Parameters of the fast evaluator (fisherview.evaluation.fast) fitted to COLMAP, and the\n"
         "# built-in texture's measured feature density (texture_builtin).\n"
         "# Written by scripts/calibrate_fast_evaluator.py; FastEvaluatorConfig's defaults read it.\n")


def write_calibration(path: Path, params: dict, provenance: dict):
    import yaml

    from fisherview.io.runs import atomic_write_text
    keep = (yaml.safe_load(path.read_text()) or {}).get("texture_builtin") if path.is_file() else None
    d = {"parameters": {k: float(f"{v:.5g}") for k, v in params.items()}, "provenance": provenance}
    if keep:
        d["texture_builtin"] = keep
    atomic_write_text(path, _HEAD + yaml.safe_dump(d, sort_keys=False, allow_unicode=True))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("runs", nargs="*", type=Path, help="calibration run folders (with eval_colmap.csv)")
    ap.add_argument("--measure-builtin", action="store_true",
                    help="measure the built-in texture's feature density and shading response into --out, "
                         "then fit if RUNs are given")
    ap.add_argument("--measure-shading", action="store_true",
                    help="as --measure-builtin, but keep the stored density curve (measure the shading only)")
    ap.add_argument("--validate", nargs="*", type=Path, default=[], help="held-out run folders: scored, not fitted")
    ap.add_argument("--e-max", type=float, default=1.0, help="error threshold of the curves, metres (default 1)")
    ap.add_argument("--image-scale", type=float, default=None,
                    help="image scale COLMAP rendered at (default: from RUN/colmap/scale*)")
    ap.add_argument("--fit", default=",".join(BOUNDS), help=f"parameters to fit (default {','.join(BOUNDS)})")
    ap.add_argument("--max-evals", type=int, default=60, help="objective evaluations of the fit (default 60)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="calibration file to write")
    ap.add_argument("--dry-run", action="store_true", help="fit and print, write nothing")
    a = ap.parse_args(argv)
    from fisherview.errors import InputError
    try:
        if a.measure_builtin or a.measure_shading:
            measure_builtin(a.out, curve=a.measure_builtin)
            if not a.runs:
                return 0
        if not a.runs:
            raise InputError("give calibration run folders (or --measure-builtin / --measure-shading)")
        names = [s.strip() for s in a.fit.split(",") if s.strip()]
        bad = [s for s in names if s not in BOUNDS]
        if bad or not names:
            raise InputError(f"--fit takes names from {', '.join(BOUNDS)}; got {a.fit!r}")
        if a.max_evals < 1:
            raise InputError("--max-evals must be at least 1")
        cal_set = {p.resolve() for p in a.runs}
        if len(cal_set) != len(a.runs):
            raise InputError("a calibration run is listed twice")
        both = cal_set & {p.resolve() for p in a.validate}
        if both:
            raise InputError(f"calibration and validation flights must be apart; both lists hold "
                             f"{', '.join(sorted(str(p) for p in both))}")
        runs = [load_run(p, a.e_max, a.image_scale) for p in a.runs]
        held = [load_run(p, a.e_max, a.image_scale) for p in a.validate]
        build_evaluators(runs + held)
        from fisherview.evaluation.fast import CALIBRATED
        start = {k: float(getattr(runs[0].evaluator.config, k)) for k in CALIBRATED}
        for k in names:
            lo, hi, _, _ = BOUNDS[k]
            start[k] = min(max(start[k], lo), hi)
        j0, errs0 = objective(runs, start, a.e_max)
        print(f"start: J = {j0:.4f} with " + ", ".join(f"{k}={v:.4g}" for k, v in start.items()))
        best, j1 = fit(runs, start, names, a.e_max, a.max_evals)
        j1, errs1 = objective(runs, best, a.e_max)
        print(f"fitted: J = {j1:.4f} with " + ", ".join(f"{k}={v:.4g}" for k, v in best.items()))
        for r, e in zip(runs, errs1):
            print(f"  {r.path}: |Δc| {e[0]:.3f}  |Δp| {e[1]:.3f}")
        val = []
        for r in held:
            e = run_errors(r, best, a.e_max)
            val.append(_describe(r, e, "fitted"))
            print(f"  held out {r.path}: |Δc| {e[0]:.3f}  |Δp| {e[1]:.3f}")
        prov = {
            "fitted": True,
            "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "fisherview_commit": _git_commit(),
            "objective": "mean over runs of the mean over evaluated steps of (|dc| + |dp|) / 2 against COLMAP",
            "e_max_m": a.e_max,
            "fitted_parameters": names,
            "objective_start": round(j0, 5),
            "objective_fitted": round(j1, 5),
            "start": start,
            "calibration_runs": [dict(_describe(r, e0, "start"), **{k: v for k, v in _describe(r, e1, "fitted").items()
                                                                     if k.startswith("mae")})
                                 for r, e0, e1 in zip(runs, errs0, errs1)],
            "validation_runs": val,
            "command": "scripts/calibrate_fast_evaluator.py " + " ".join(sys.argv[1:] if argv is None else argv),
        }
        from fisherview.evaluation import FastEvaluatorConfig
        FastEvaluatorConfig(**{k: best[k] for k in CALIBRATED})   # what the defaults will be: valid
        if a.dry_run:
            print("dry run: nothing written")
        else:
            write_calibration(a.out, {k: best[k] for k in CALIBRATED}, prov)
            print(f"wrote {a.out}")
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
