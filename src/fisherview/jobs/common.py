"""Helpers shared by the jobs: progress bars, camera presets from options, evaluation."""

from __future__ import annotations

import json
import os
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import InputError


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


def orthophoto_path(cfg) -> str | None:
    """The run's orthophoto: ``ortho`` if given, else ``<dem>_color.tif`` beside a DEM when
    it exists; None for built-in terrains."""
    spec = str(cfg["terrain"])
    ortho_path = cfg.get("ortho")
    if ortho_path is None and spec.endswith(".tif"):
        cand = Path(spec).with_name(Path(spec).stem + "_color.tif")
        ortho_path = str(cand) if cand.is_file() else None
    return ortho_path


def ortho_for(cfg, truth):
    """The orthophoto as a :class:`~fisherview.evaluation.render.Orthophoto`: RGB uint8
    resampled to the truth grid (south-up rows, reprojected when it is in another CRS),
    the grid's bounds and the *source's* ground pixel size in the truth's CRS (metres),
    where the renderer's fine-detail layer starts; None for built-in terrains."""
    ortho_path = orthophoto_path(cfg)
    if ortho_path is None:
        return None
    import rasterio
    from rasterio.errors import RasterioIOError
    from rasterio.transform import from_origin
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    from ..evaluation.render import Orthophoto
    try:
        with rasterio.open(ortho_path) as src:
            if src.count < 3:
                raise InputError(f"orthophoto {ortho_path} needs 3 colour bands, it has {src.count}")
            if src.crs is None:
                raise InputError(f"orthophoto {ortho_path} has no CRS")
            native, _, _ = calculate_default_transform(src.crs, truth.crs, src.width, src.height, *src.bounds)
            pixel_m = float(np.sqrt(abs(native.a * native.e)))
            xmin, ymin, xmax, ymax = truth.bounds
            ny, nx = truth.shape
            dst_t = from_origin(xmin, ymax, truth.resolution, truth.resolution)
            out = np.zeros((3, ny, nx), dtype=np.uint8)
            for b in range(3):
                reproject(rasterio.band(src, b + 1), out[b], dst_transform=dst_t, dst_crs=truth.crs,
                          resampling=Resampling.bilinear)
    except RasterioIOError as exc:
        raise InputError(f"cannot read orthophoto {ortho_path}: {str(exc).splitlines()[0]}") from None
    img = np.ascontiguousarray(np.transpose(out, (1, 2, 0))[::-1])  # south-up rows for the texture
    return Orthophoto(img, truth.bounds, pixel_m)


def _cache_dir() -> Path:
    """Where measured scene textures are kept: ``$FISHERVIEW_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/fisherview``, else ``~/.cache/fisherview``."""
    if os.environ.get("FISHERVIEW_CACHE_DIR"):
        return Path(os.environ["FISHERVIEW_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fisherview"


def scene_texture(cfg, truth, ortho=None):
    """The fast judge's feature density for this run's scene
    (:class:`~fisherview.evaluation.texture.FeatureDensity`): the built-in texture's for
    the built-in terrains and DEMs without an orthophoto (the renderer draws the built-in
    texture there); for a DEM with its orthophoto, measured on rendered views of it
    (:func:`~fisherview.evaluation.texture.measure_feature_density` and its
    :func:`~fisherview.evaluation.texture.measure_feature_map`, 1-2 min) and kept in
    :func:`_cache_dir` under a digest of the scene. Without a renderer: the built-in one,
    with a warning on stderr. The built-in texture's map is the truth's shading map
    (:func:`~fisherview.evaluation.fast.builtin_density`)."""
    from ..evaluation.fast import builtin_density
    from ..evaluation.texture import FeatureDensity, measure_feature_density, measure_feature_map, texture_key
    from ..io.runs import atomic_write_text
    ortho = ortho_for(cfg, truth) if ortho is None else ortho
    if ortho is None:
        return builtin_density(truth)
    key = texture_key(truth, ortho)
    path = _cache_dir() / "texture" / f"{key}.json"
    if path.is_file():
        try:
            return FeatureDensity.from_dict(json.loads(path.read_text()))
        except (InputError, ValueError):
            pass   # a damaged cache entry is measured again
    from ..evaluation.render import rendering_available
    ok, why = rendering_available()
    if not ok:
        print(f"warning: cannot measure the orthophoto's texture ({why}); the fast judge uses the built-in "
              f"texture's feature density", file=sys.stderr)
        return builtin_density(truth)
    print("measuring the orthophoto's feature density and map for the fast judge (once per scene, 1-2 min)",
          file=sys.stderr)
    d = measure_feature_density(truth, ortho, source=f"measured on {Path(str(cfg['terrain'])).name} with its "
                                                     f"orthophoto ({key})")
    d = d._replace(fmap=measure_feature_map(truth, ortho))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(d.to_dict(), indent=1) + "\n")
    except OSError as exc:
        print(f"warning: cannot keep the measured texture in {path}: {exc}", file=sys.stderr)
    return d


def feature_prior_weight(cfg, terrain, prior: str | None = None):
    """The planner's per-cell feature weight (an array of ``terrain``'s shape for
    :class:`~fisherview.information.InformationMap`'s ``feature_weight``), or None, from
    ``information.feature_prior`` (``prior`` overrides it):

    * ``none``: None (every cell alike, the paper);
    * ``scene``: what the scene is expected to yield, from inputs a user has before the
      flight and from the *planning* DEM (not the judge's truth): for a DEM with its
      orthophoto, the orthophoto's measured feature map (:func:`scene_texture`'s, cached);
      otherwise the built-in texture's measured response to the sun's shading and the
      tilt of the planning DEM's own slopes
      (:func:`~fisherview.evaluation.texture.shading_map`, 10 m cells).
    """
    if prior is None:
        prior = (cfg.get("information") or {}).get("feature_prior", "none")
    if prior == "none":
        return None
    if prior != "scene":
        raise InputError(f"unknown feature prior {prior!r}; choose none or scene")
    from ..evaluation.fast import calibration
    from ..evaluation.texture import ShadingResponse, shading_map
    fmap = None
    if orthophoto_path(cfg) is not None:
        from ..scenario import truth_terrain
        fmap = scene_texture(cfg, truth_terrain(cfg)).fmap
    if fmap is None:
        d = (calibration().get("texture_builtin") or {}).get("shading")
        if not d:
            raise InputError("fast_evaluator_calibration.yaml has no texture_builtin.shading for --feature-prior "
                             "scene: run scripts/calibrate_fast_evaluator.py --measure-shading")
        fmap = shading_map(terrain, ShadingResponse.from_dict(d))
    x, y = np.meshgrid(terrain.centers_x, terrain.centers_y)
    return fmap.at(x, y)


def make_fast_evaluator(cfg, camera, texture=None, **overrides):
    """The fast evaluator of a run configuration: its truth (:func:`~fisherview.scenario.truth_terrain`,
    with the built-ins' relief), its seed and landmark density, its scene's feature
    density (:func:`scene_texture` unless ``texture`` is given); the model's parameters
    from ``fast_evaluator_calibration.yaml`` unless given in ``overrides`` (fields of
    :class:`~fisherview.evaluation.FastEvaluatorConfig`)."""
    from ..evaluation import FastEvaluator, FastEvaluatorConfig
    from ..scenario import truth_terrain
    from ..config import EvaluationConfig, ScenarioConfig
    ev_cfg = EvaluationConfig.from_dict(cfg.get("evaluation"))   # older runs: the defaults
    fields = dict(seed=ScenarioConfig.from_dict(cfg).seed, landmarks_per_cell=ev_cfg.landmarks_per_cell)
    fields.update(overrides)
    truth = truth_terrain(cfg)
    tex = texture if texture is not None else scene_texture(cfg, truth)
    return FastEvaluator(truth, camera, FastEvaluatorConfig(**fields), tex)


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
