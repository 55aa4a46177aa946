"""``fisherview nbv``: the next-best-view study on one terrain, one metric, one seed."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..camera import quaternion_from_matrix
from ..errors import InputError
from ..information import InformationMap
from ..io.runs import prepare_run_dir, read_csv, write_config, write_csv
from ..nbv import greedy_select, nbv_candidates
from ..scenario import camera_from_config, terrain_from_spec
from ..utilities import UTILITIES, make_utility
from .common import evaluation_columns, make_fast_evaluator, metrics_row, progress

VIEW_COLUMNS = ["order", "x", "y", "z", "qw", "qx", "qy", "qz", "agl", "utility", "candidate"]


def nbv_config(args) -> dict:
    return {
        "command": "nbv",
        "terrain": args.terrain,
        "terrain_seed": int(getattr(args, "terrain_seed", 0)),
        "roi": args.roi,
        **({"origin": args.origin} if getattr(args, "origin", None) else {}),
        "resolution": float(args.resolution),
        "seed": int(args.seed),
        "metric": args.metric,
        "candidates": int(args.candidates),
        "select": int(args.select),
        "agl_m": [50.0, 150.0],
        "tilt_deg": 45.0,
        "camera": {"width": int(args.width), "height": int(args.height), "hfov_deg": float(args.hfov),
                   "sigma_px": float(args.sigma_px)},
        "information": {"criterion": args.criterion, "sigma_max": 1.0, "sigma_k_deg": 30.0,
                        "occlusion": not args.no_occlusion},
        "evaluation": {"evaluator": args.evaluator, "every": int(args.eval_every), "e_max": list(args.emax),
                       "resolution": float(args.eval_resolution), "landmarks_per_cell": 2},
    }


def validate_nbv(cfg):
    if cfg["metric"] not in UTILITIES:
        raise InputError(f"unknown metric {cfg['metric']!r}; choose from {', '.join(UTILITIES)}")
    if cfg["candidates"] < 1:
        raise InputError("--candidates must be at least 1")
    if cfg["select"] < 1:
        raise InputError("--select must be at least 1")
    if cfg["select"] > cfg["candidates"]:
        raise InputError(f"--select {cfg['select']} is more than --candidates {cfg['candidates']}")
    if cfg["evaluation"]["every"] < 1:
        raise InputError("--eval-every must be at least 1")
    if any(not (e > 0) for e in cfg["evaluation"]["e_max"]):
        raise InputError("--emax values must be positive metres")


def run_nbv(cfg: dict, out: Path, overwrite: bool = False, show_progress: bool = True) -> dict:
    validate_nbv(cfg)
    camera = camera_from_config(cfg["camera"])
    terrain = terrain_from_spec(cfg["terrain"], cfg["resolution"], cfg["roi"], cfg["terrain_seed"], cfg.get("origin"))
    status = prepare_run_dir(out, cfg, overwrite)
    if status == "same" and (out / "progress.csv").is_file() and (out / "views.csv").is_file():
        rows = read_csv(out / "progress.csv")
        if len(rows) == cfg["select"]:
            return {"status": "complete", "rows": rows, "out": out}
    info = cfg["information"]
    mk = lambda: InformationMap(terrain, camera, info["criterion"], info["sigma_max"], info["sigma_k_deg"],
                                info["occlusion"])
    imap = mk()
    utility = make_utility(cfg["metric"], imap, cfg["seed"])
    report = imap if cfg["metric"] in ("fisher", "random") else mk()
    P, R, agl = nbv_candidates(terrain, cfg["candidates"], cfg["seed"], tuple(cfg["agl_m"]), cfg["tilt_deg"])
    obs = imap.observations((P, R))
    blind = np.flatnonzero(obs.n_cells() == 0)
    if len(blind):
        warnings.warn(f"{len(blind)} candidate(s) see no ROI cell and are skipped: {blind.tolist()[:10]}")
    ev_cfg = cfg["evaluation"]
    evaluator = make_fast_evaluator(cfg, camera) if ev_cfg["evaluator"] == "fast" else None
    e_max = tuple(ev_cfg["e_max"])

    def evaluate(order):
        row, _ = metrics_row(evaluator, P[order], R[order], len(order), e_max)
        return row

    with progress(f"nbv {cfg['metric']}", cfg["select"], show_progress) as advance:
        res = greedy_select(utility, report, obs, agl, cfg["select"], evaluate if evaluator else None,
                            ev_cfg["every"], on_step=lambda k, row: advance())
    write_csv(out / "candidates.csv", ["index", "x", "y", "z", "qw", "qx", "qy", "qz", "agl"],
              [[k, *P[k], *quaternion_from_matrix(R[k]), agl[k]] for k in range(len(P))])
    views = []
    for n, k in enumerate(res.order):
        views.append([n, *P[k], *quaternion_from_matrix(R[k]), agl[k], res.utility[n], k])
    write_csv(out / "views.csv", VIEW_COLUMNS, views)
    cols = ["n_views", "uncertainty", "observed", "mean_agl", "precision", "completeness", "utility", "candidate"]
    cols += evaluation_columns(e_max)
    write_csv(out / "progress.csv", cols, res.rows)
    write_config(out / "config.yaml", cfg)
    from ..viz import plot_nbv_progress
    plot_nbv_progress(res.rows, out / "progress.png", title=f"{cfg['terrain']} · {cfg['metric']} · seed {cfg['seed']}")
    return {"status": "done", "rows": res.rows, "out": out, "skipped": res.skipped}
