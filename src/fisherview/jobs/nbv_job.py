"""``fisherview nbv``: the next-best-view study on one terrain, one metric, one seed."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..camera import quaternion_from_matrix
from ..config import NBVConfig
from ..errors import InputError
from ..information import InformationMap
from ..io.runs import FEATURE_WEIGHT_FILE, prepare_run_dir, read_csv, run_is_complete, save_npy, write_config, \
    write_csv, write_terrain_source
from ..nbv import greedy_select, nbv_candidates
from ..scenario import check_budget, terrain_from_spec
from ..utilities import UTILITIES, make_utility
from .common import announce_long_run, evaluation_columns, feature_prior_weight, make_fast_evaluator, metrics_row, \
    progress

VIEW_COLUMNS = ["order", "x", "y", "z", "qw", "qx", "qy", "qz", "agl", "utility", "candidate"]


def nbv_is_complete(cfg: NBVConfig, out: Path) -> bool:
    """Does ``out`` hold a finished next-best-view run of exactly this configuration?"""
    if not run_is_complete(out, cfg.to_dict(), ["progress.csv", "views.csv"]):
        return False
    return len(read_csv(Path(out) / "progress.csv")) == cfg.select


def nbv_time_estimate(cfg: NBVConfig, terrain, camera):
    """The run's estimated wall time (:func:`fisherview.budget.nbv_time`: set-up, greedy
    steps, evaluations, picture) and its ``note:`` line when long."""
    from .. import budget
    roi_area = float(np.count_nonzero(terrain.roi_mask)) * terrain.resolution ** 2
    map_area = float(terrain.shape[0] * terrain.shape[1]) * terrain.resolution ** 2
    fp = camera.footprint_m(float(np.mean(cfg.agl_m)))
    ev = cfg.evaluation

    def at(res, ev_res):
        return budget.nbv_time(roi_area, fp, res, ev_res, cfg.candidates, cfg.select, ev.every,
                               ev.landmarks_per_cell, map_area, 1 if cfg.metric in ("fisher", "random") else 2)
    ev_res = (ev.resolution or terrain.resolution) if ev.evaluator == "fast" else None
    return announce_long_run("next-best-view run", at, terrain.resolution, ev_res)


def run_nbv(cfg: NBVConfig, out: Path, overwrite: bool = False, show_progress: bool = True) -> Path:
    """Select ``cfg.select`` of ``cfg.candidates`` random views greedily into the run
    folder ``out`` and return it: ``candidates.csv``, ``views.csv`` (in selection order),
    ``progress.csv`` (one row per selected view), ``progress.png`` and ``config.yaml``
    (``cfg.to_dict()``). A finished run of the same configuration is left as it is.
    Candidates that see no ROI cell are skipped with a warning (``warnings.warn``)."""
    out = Path(out)
    if cfg.metric not in UTILITIES:
        raise InputError(f"unknown metric {cfg.metric!r}; choose from {', '.join(UTILITIES)}")
    d = cfg.to_dict()
    camera = cfg.camera.camera()
    sc = cfg.scenario
    check_budget(d)   # memory of the planning grid and the truth, from the DEM's metadata only
    terrain = terrain_from_spec(sc.terrain, sc.resolution, sc.roi, sc.terrain_seed, sc.origin)
    fweight = feature_prior_weight(d, terrain)   # before the run folder: its errors leave nothing
    status = prepare_run_dir(out, d, overwrite)
    if status == "same" and nbv_is_complete(cfg, out):
        return out
    nbv_time_estimate(cfg, terrain, camera)
    info = cfg.information
    if fweight is not None:
        save_npy(out / FEATURE_WEIGHT_FILE, fweight)
    mk = lambda: InformationMap.from_config(terrain, camera, info, fweight)
    imap = mk()
    utility = make_utility(cfg.metric, imap, sc.seed, cfg.bound_floor())
    report = imap if cfg.metric in ("fisher", "random") else mk()
    P, R, agl = nbv_candidates(terrain, cfg.candidates, sc.seed, tuple(cfg.agl_m), cfg.tilt_deg)
    obs = imap.observations((P, R))
    blind = np.flatnonzero(obs.n_cells() == 0)
    if len(blind):
        warnings.warn(f"{len(blind)} candidate(s) see no ROI cell and are skipped: {blind.tolist()[:10]}")
    ev_cfg = cfg.evaluation
    evaluator = make_fast_evaluator(d, camera) if ev_cfg.evaluator == "fast" else None
    e_max = tuple(ev_cfg.e_max)

    def evaluate(order):
        row, _ = metrics_row(evaluator, P[order], R[order], len(order), e_max)
        return row

    with progress(f"nbv {cfg.metric}", cfg.select, show_progress) as advance:
        res = greedy_select(utility, report, obs, agl, cfg.select, evaluate if evaluator else None,
                            ev_cfg.every, on_step=lambda k, row: advance(), lookahead=cfg.lookahead)
    write_csv(out / "candidates.csv", ["index", "x", "y", "z", "qw", "qx", "qy", "qz", "agl"],
              [[k, *P[k], *quaternion_from_matrix(R[k]), agl[k]] for k in range(len(P))])
    views = []
    for n, k in enumerate(res.order):
        views.append([n, *P[k], *quaternion_from_matrix(R[k]), agl[k], res.utility[n], k])
    write_csv(out / "views.csv", VIEW_COLUMNS, views)
    cols = ["n_views", "uncertainty", "observed", "mean_agl", "precision", "completeness", "utility", "candidate"]
    cols += evaluation_columns(e_max)
    write_csv(out / "progress.csv", cols, res.rows)
    write_terrain_source(out, terrain)
    from ..viz import plot_nbv_progress
    plot_nbv_progress(res.rows, out / "progress.png", title=f"{sc.terrain} · {cfg.metric} · seed {sc.seed}")
    write_config(out / "config.yaml", d)        # last: with progress.csv, what marks the run finished
    return out
