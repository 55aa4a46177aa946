"""``fisherview evaluate`` / ``render`` / ``validate``: judge a run folder's views."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from ..camera import matrix_from_quaternion
from ..config import EvaluateConfig, ValidateConfig
from ..errors import InputError
from ..io.runs import atomic_write_text, read_config, read_csv, run_information_map, save_npy, write_csv
from ..scenario import camera_from_config, truth_terrain
from .common import ortho_for, progress


def load_views(run_dir: Path):
    rows = read_csv(Path(run_dir) / "views.csv")
    if not rows:
        raise InputError(f"{run_dir}/views.csv holds no views")
    try:
        P = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
        R = np.stack([matrix_from_quaternion([float(r["qw"]), float(r["qx"]), float(r["qy"]), float(r["qz"])])
                      for r in rows])
    except (KeyError, ValueError) as exc:
        raise InputError(f"{run_dir}/views.csv is malformed: {exc}") from None
    if not np.all(np.isfinite(P)):
        raise InputError(f"{run_dir}/views.csv has non-finite positions")
    return P, R


def judged_config(run_dir) -> dict:
    """The run folder's configuration as the judges read it: survey and NBV configurations
    are flat; a tour's (``command: tour``) keeps terrain, ROI and seed in its ``scenario``
    part, so they are lifted to the top. A tour with a ``camera_preset`` flew the preset's
    camera: the judges take its size and field of view from the preset (folders written
    before session 15 recorded the default camera instead; a note on stderr says so)."""
    cfg = read_config(run_dir)
    if cfg.get("command") != "tour":
        return cfg
    if not isinstance(cfg.get("scenario"), dict) or not isinstance(cfg.get("camera"), dict):
        raise InputError(f"{run_dir}/config.yaml is not a complete tour configuration")
    cam = dict(cfg["camera"])
    if cfg.get("camera_preset"):
        from ..presets import camera_from_preset
        flown = camera_from_preset(str(cfg["camera_preset"]))
        want = {"width": flown.width, "height": flown.height, "hfov_deg": flown.hfov_deg}
        try:
            same = all(math.isclose(float(cam.get(k, "nan")), v, rel_tol=1e-9) for k, v in want.items())
        except (TypeError, ValueError):
            same = False
        if not same:
            print(f"note: {run_dir}/config.yaml records the camera {cam.get('width')} x {cam.get('height')} px, "
                  f"{cam.get('hfov_deg')} deg, but the tour flew preset {cfg['camera_preset']}'s "
                  f"({flown.width} x {flown.height} px, {flown.hfov_deg:.2f} deg): judging with the preset's",
                  file=sys.stderr)
        cam.update(want)
    return {**cfg["scenario"], "camera": cam, "command": "tour", "vehicle": cfg.get("vehicle", {})}


def view_velocities(run_dir: Path, P):
    """Ground velocity (n, 3) m/s of each image from the flight's image times (central
    differences; a survey's ``t`` column), or None for views without times (NBV)."""
    rows = read_csv(Path(run_dir) / "views.csv")
    if not rows or "t" not in rows[0] or len(P) < 2:
        return None
    cfg = read_config(run_dir)
    if cfg.get("command") == "tour" and cfg.get("planner", "fisher") == "fisher" and \
            cfg.get("vehicle", {}).get("capture") == "hover":   # a multirotor at rest (the grids fly through)
        return None
    t = np.array([float(r["t"]) for r in rows])[:len(P)]
    V = np.zeros_like(P)
    for k in range(len(P)):
        a, b = max(k - 1, 0), min(k + 1, len(P) - 1)
        if t[b] > t[a]:
            V[k] = (P[b] - P[a]) / (t[b] - t[a])
    # a jump between two segments' images is not a velocity: keep aircraft speeds only
    V[np.linalg.norm(V, axis=1) > 60.0] = 0.0
    return V


def run_evaluate(cfg_eval: EvaluateConfig, run_dir: Path, show_progress: bool = True, suffix: str = "") -> Path:
    """Judge the views of the run folder ``run_dir`` with ``cfg_eval.evaluator`` every
    ``cfg_eval.every`` images, both judges at ``cfg_eval.image_scale`` of the camera's
    resolution (COLMAP renders the images at it; the fast judge models that camera);
    writes ``eval_<evaluator><suffix>.csv`` (one row per image
    count and e_max), ``error_map_<evaluator><suffix>.png`` and ``error_<evaluator><suffix>.npy``
    (the final error map on the evaluation grid) into ``run_dir`` and returns it. The CSV and
    the error map are also kept under names with the settings (:func:`settings_tag`:
    ``eval_colmap_x0.5_estimated.csv``), which a judgement with other settings leaves alone."""
    run_dir = Path(run_dir)
    evaluator, every, max_images = cfg_eval.evaluator, cfg_eval.every, cfg_eval.max_images
    image_scale, e_max = cfg_eval.image_scale, tuple(cfg_eval.e_max)
    cfg = judged_config(run_dir)
    P, R = load_views(run_dir)
    if max_images is not None:
        P, R = P[:max_images], R[:max_images]
    camera = camera_from_config(cfg["camera"])
    truth = truth_terrain(cfg)
    marks = list(range(every, len(P) + 1, every))
    if not marks or marks[-1] != len(P):
        marks.append(len(P))
    rows = []
    if evaluator == "fast":
        from .common import make_fast_evaluator
        # the same resolution as COLMAP would render: --image-scale predicts that judge
        ev = make_fast_evaluator(cfg, camera.scaled(image_scale) if image_scale != 1 else camera)
        X, nobs, _ = ev.reconstruct(P, R)
        if nobs.max() == 0:
            raise InputError("the views see nothing of the region of interest")
        with progress("fast evaluation", len(marks), show_progress) as adv:
            for n in marks:
                mets, err, _ = ev.evaluate(P, R, n_views=n, e_max=e_max)
                rows += [_row(n, m) for m in mets]
                adv()
    elif evaluator == "colmap":
        from ..evaluation.colmap import ColmapPipeline
        from ..evaluation.render import rendering_available
        ok, why = rendering_available()
        if not ok:
            raise InputError(f"rendering unavailable: {why}")
        cam = camera.scaled(image_scale) if image_scale != 1 else camera
        pipe = ColmapPipeline(run_dir / "colmap" / f"scale{image_scale:g}", truth, cam, ortho_for(cfg, truth),
                              poses=cfg_eval.poses, gnss_sigma_m=cfg_eval.gnss_sigma_m,
                              seed=int(cfg.get("seed", 0)))
        with progress("rendering", len(P), show_progress) as adv:
            pipe.render(P, R, on_image=lambda k: adv(), velocities=view_velocities(run_dir, P))
        pipe.features_and_matches(P, R)
        stage = "COLMAP mapping + alignment" if cfg_eval.poses == "estimated" else "COLMAP triangulation"
        with progress(stage, len(marks), show_progress) as adv:
            for n in marks:
                mets, err, pts, st = pipe.evaluate(P, R, n, e_max)
                rows += [dict(_row(n, m), n_points=len(pts), poses=cfg_eval.poses,
                              registered_fraction=st["registered_fraction"], align_rms_m=st["align_rms_m"],
                              camera_rms_m=st["camera_rms_m"]) for m in mets]
                adv()
    else:
        raise InputError(f"unknown evaluator {evaluator!r}; choose fast or colmap")
    for r in rows:
        r["image_scale"] = image_scale
    cols = ["n_images", "e_max", "precision", "completeness", "fscore", "n_reconstructed", "n_roi", "image_scale"]
    if evaluator == "colmap":
        cols += ["n_points", "poses", "registered_fraction", "align_rms_m", "camera_rms_m"]
    from ..viz import plot_error_map
    judge = "fast evaluator" if evaluator == "fast" else f"COLMAP, {cfg_eval.poses} poses"
    # the latest judgement under the plain names (what report, validate and the experiments
    # read) and a copy named by its settings, so that judging again at another image scale
    # or with other poses does not lose this one
    for sfx in (suffix, suffix + settings_tag(cfg_eval)):
        write_csv(run_dir / f"eval_{evaluator}{sfx}.csv", cols, rows)
        _save_error(run_dir, evaluator, err, sfx)
    plot_error_map(truth, err, run_dir / f"error_map_{evaluator}{suffix}.png", e_max=max(e_max), judge=judge)
    return run_dir


def settings_tag(cfg_eval: EvaluateConfig) -> str:
    """The file-name tag of a judgement's settings: ``_x<image scale>`` and, for COLMAP,
    the poses and a GNSS noise other than the default (``_x0.5_estimated``, ``_x1_known``,
    ``_x0.5_estimated_gnss1``)."""
    tag = f"_x{cfg_eval.image_scale:g}"
    if cfg_eval.evaluator != "colmap":
        return tag
    tag += f"_{cfg_eval.poses}"
    return tag if cfg_eval.gnss_sigma_m == EvaluateConfig.gnss_sigma_m else tag + f"_gnss{cfg_eval.gnss_sigma_m:g}"


def judgement(run_dir: Path, cfg_eval: EvaluateConfig):
    """The rows of the run's table judged with ``cfg_eval``'s evaluator, image scale and
    poses (the copy named by the settings, or the plain table when its rows have those
    settings: folders judged before the copies were kept); None when there is none."""
    run_dir = Path(run_dir)
    f = run_dir / f"eval_{cfg_eval.evaluator}{settings_tag(cfg_eval)}.csv"
    if f.is_file():
        return read_csv(f)
    f = run_dir / f"eval_{cfg_eval.evaluator}.csv"
    if not f.is_file():
        return None
    rows = read_csv(f)
    # tables from before session 21 have no image_scale: the fast judge then always modelled
    # the full camera; COLMAP's scale is that of its one work folder colmap/scale<S>
    unknown = 1.0
    if cfg_eval.evaluator == "colmap":
        folders = sorted((run_dir / "colmap").glob("scale*"))
        unknown = float(folders[0].name[5:]) if len(folders) == 1 else math.nan
    same = all(float(r.get("image_scale") or unknown) == cfg_eval.image_scale and
               (cfg_eval.evaluator != "colmap" or (r.get("poses") or "estimated") == cfg_eval.poses) for r in rows)
    return rows if rows and same else None


def _save_error(run_dir, evaluator, err, suffix=""):
    save_npy(Path(run_dir) / f"error_{evaluator}{suffix}.npy", err)


def _row(n, m):
    return {"n_images": n, "e_max": m.e_max, "precision": m.precision, "completeness": m.completeness,
            "fscore": m.fscore, "n_reconstructed": m.n_reconstructed, "n_roi": m.n_roi}


def run_render(run_dir: Path, image_scale: float = 1.0, max_images=None, show_progress=True) -> int:
    from ..evaluation.colmap import ColmapPipeline
    from ..evaluation.render import rendering_available
    cfg = judged_config(run_dir)
    P, R = load_views(run_dir)
    if max_images:
        P, R = P[:max_images], R[:max_images]
    ok, why = rendering_available()
    if not ok:
        raise InputError(f"rendering unavailable: {why}")
    camera = camera_from_config(cfg["camera"])
    cam = camera.scaled(image_scale) if image_scale != 1 else camera
    truth = truth_terrain(cfg)
    pipe = ColmapPipeline(Path(run_dir) / "colmap" / f"scale{image_scale:g}", truth, cam, ortho_for(cfg, truth))
    with progress("rendering", len(P), show_progress) as adv:
        n = pipe.render(P, R, on_image=lambda k: adv(), velocities=view_velocities(run_dir, P))
    return n


def run_validate(cfg_val: ValidateConfig, run_dir: Path, show_progress: bool = True) -> Path:
    """Cell by cell: the predicted Cramér-Rao bound against the evaluator's error.

    The evaluator's error map (evaluation grid) is aggregated to the planning cells (RMS
    of the evaluation cells inside); reports the Spearman rank correlation of bound and
    RMS error over cells with an unclamped bound, a calibration table (bound bins ->
    observed RMS error), and the fraction of cells the bound calls complete
    (bound < ``complete_bound``) that the evaluator reconstructs within ``e_max``.

    With ``images`` N, the bound and the judge see the first N images only (a moment of
    the flight); the files then end in ``_n<N>``.

    Writes ``validate_<evaluator>.csv`` (the calibration table), ``.png`` and ``.json``
    (``spearman``, ``complete_fraction_reconstructed``, ``n_cells``, ``n_images``,
    ``calibration``) into ``run_dir`` (evaluating it first when its error map is
    missing) and returns it.
    """
    evaluator, complete_bound, e_max = cfg_val.evaluator, cfg_val.complete_bound, cfg_val.e_max
    suffix = validate_suffix(cfg_val)
    from scipy.stats import spearmanr

    from ..scenario import terrain_from_spec
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    if cfg.get("command") == "tour":
        raise InputError("validate compares a survey's or NBV run's bound map with the judge; for a tour use "
                         "'fisherview evaluate' (its bound is in flight.csv)")
    P, R = load_views(run_dir)
    if cfg_val.images is not None:
        if cfg_val.images > len(P):
            raise InputError(f"--images {cfg_val.images}: the run has only {len(P)} images")
        P, R = P[:cfg_val.images], R[:cfg_val.images]
    err_file = run_dir / f"error_{evaluator}{suffix}.npy"
    if not err_file.is_file():
        run_evaluate(EvaluateConfig(evaluator=evaluator, every=10 ** 9, max_images=cfg_val.images,
                                    image_scale=cfg_val.image_scale), run_dir, show_progress=show_progress,
                     suffix=suffix)
    err = np.load(err_file)
    judged = run_dir / f"eval_{evaluator}{suffix}.csv"
    if cfg_val.images is None and judged.is_file():
        # the error map is the judgement of the table's last row (``evaluate --max-images``
        # may have judged fewer than all the images): the bound of the same images
        n_judged = max((int(r["n_images"]) for r in read_csv(judged)), default=len(P))
        P, R = P[:n_judged], R[:n_judged]
    camera = camera_from_config(cfg["camera"])
    terrain = terrain_from_spec(cfg["terrain"], cfg["resolution"], cfg.get("roi"), cfg.get("terrain_seed", 0),
                          cfg.get("origin"))
    imap = run_information_map(run_dir, cfg, terrain, camera)
    imap.add((P, R))
    bound = imap.bounds()
    truth = truth_terrain(cfg)
    X, Y = np.meshgrid(truth.centers_x, truth.centers_y)
    j, i = terrain.cell_index(X, Y)
    inside = (j >= 0) & truth.roi_mask
    flat = np.where(inside, j * terrain.shape[1] + i, -1).ravel()
    e = err.ravel()
    ok = (flat >= 0) & np.isfinite(e)
    n_cells = terrain.shape[0] * terrain.shape[1]
    sq = np.bincount(flat[ok], weights=e[ok] ** 2, minlength=n_cells)
    cnt = np.bincount(flat[ok], minlength=n_cells)
    tot = np.bincount(flat[flat >= 0], minlength=n_cells)
    good = np.bincount(flat[ok], weights=(e[ok] < e_max).astype(float), minlength=n_cells)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(sq / cnt).reshape(terrain.shape)
        recon = (good / tot).reshape(terrain.shape)
    b = bound
    sel = terrain.roi_mask & np.isfinite(rms) & (b < imap.sigma_max)
    rho = float(spearmanr(b[sel], rms[sel]).statistic) if sel.sum() > 10 else float("nan")
    rho_ideal = ideal_spearman(b[sel], cnt.reshape(terrain.shape)[sel])
    called = terrain.roi_mask & (b < complete_bound)
    frac = float(np.nanmean(np.where(np.isfinite(recon[called]), recon[called], 0.0))) if called.any() else float("nan")
    edges = np.quantile(b[sel], np.linspace(0, 1, 11)) if sel.sum() > 10 else np.array([])
    calib = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = sel & (b >= lo) & (b <= hi)
        if m.any():
            calib.append({"bound_lo": float(lo), "bound_hi": float(hi), "bound_mean": float(b[m].mean()),
                          "rms_error": float(np.sqrt(np.mean(rms[m] ** 2))), "cells": int(m.sum())})
    write_csv(run_dir / f"validate_{evaluator}{suffix}.csv", ["bound_lo", "bound_hi", "bound_mean", "rms_error",
                                                               "cells"], calib)
    from ..viz import plot_calibration
    plot_calibration(calib, run_dir / f"validate_{evaluator}{suffix}.png", rho, frac, evaluator)
    summary = {"spearman": rho, "spearman_ideal": rho_ideal, "complete_fraction_reconstructed": frac,
               "n_cells": int(sel.sum()),
               "n_images": len(P), "calibration": calib}
    atomic_write_text(run_dir / f"validate_{evaluator}{suffix}.json", json.dumps(summary, indent=2))
    return run_dir


def ideal_spearman(bound, count, seed: int = 0) -> float:
    """What the Spearman of :func:`run_validate` would be if every evaluation cell's
    error were exactly as the bound says: N(0, bound²), independent, ``count`` of them per
    planning cell (their RMS), drawn with ``seed``. A ceiling for the bound's ranking
    (neighbouring errors of one sparse surface are correlated, which lowers it further):
    a bound that varies little between cells cannot rank their errors, however right it is."""
    from scipy.stats import spearmanr
    bound, count = np.asarray(bound, float), np.asarray(count, np.int64)
    if bound.size <= 10:
        return float("nan")
    rng = np.random.default_rng(seed)
    rms = bound * np.sqrt(rng.chisquare(np.maximum(count, 1)) / np.maximum(count, 1))
    return float(spearmanr(bound, rms).statistic)


def validate_suffix(cfg_val: ValidateConfig) -> str:
    """The ending of validate's (and its judge's) files: ``_n<N>`` for the first N images."""
    return "" if cfg_val.images is None else f"_n{cfg_val.images}"
