"""The command line's options, mapped onto the configuration tree (:mod:`fisherview.config`).

Each option names the (dotted) field it sets; its argparse default and the default in
its help text come from the dataclass default, so no default is written twice. A few
options convert on the way (``--climb-rate C`` is the climb set ``(-C, 0, C)``,
``--no-occlusion`` clears ``information.occlusion``). Options marked ``derived`` follow
the survey's requirement (``--accuracy`` / ``--gsd``, :mod:`fisherview.requirement`)
unless the user gives them: the parser records which ones were given
(:func:`explicit_paths`).
"""

from __future__ import annotations

import argparse
from typing import Callable, NamedTuple

from . import config as C

__all__ = ["Opt", "SCENARIO", "SURVEY", "NBV", "EVALUATE", "VALIDATE", "EXPERIMENT", "add_options",
           "config_from_args", "explicit_paths", "survey_config_from_args"]


class Opt(NamedTuple):
    flag: str
    path: str                                   # dotted field of the stage's configuration
    kw: dict                                    # argparse keywords (type, choices, help, ...)
    to_cfg: Callable | None = None              # option value -> field value
    from_cfg: Callable | None = None            # field default -> option default
    derived: str | None = None                  # follows the requirement: what it becomes then

    @property
    def dest(self) -> str:
        return self.kw.get("dest") or self.flag.lstrip("-").replace("-", "_")


def _store_true(help_text):
    return dict(action="store_true", help=help_text)


SCENARIO = [
    Opt("--terrain", "scenario.terrain", dict(help="valley | slope | flat | path to a DEM GeoTIFF")),
    Opt("--roi", "scenario.roi", dict(help="GeoJSON (WGS84) or KML polygon of the region of interest")),
    Opt("--resolution", "scenario.resolution", dict(type=float, help="planning cell size, metres")),
    Opt("--terrain-seed", "scenario.terrain_seed", dict(type=int, help="relief of the built-in terrains")),
    Opt("--origin", "scenario.origin",
        dict(help="georeference of a built-in terrain: CRS,X,Y of its south-west corner "
                  "(default EPSG:32632,562000,5183000 near Davos)")),
    Opt("--seed", "scenario.seed", dict(type=int, help="random seed")),
    Opt("--width", "camera.width", dict(type=int, help="image width, px")),
    Opt("--height", "camera.height", dict(type=int, help="image height, px")),
    Opt("--hfov", "camera.hfov_deg", dict(type=float, help="horizontal field of view, degrees")),
    Opt("--sigma-px", "camera.sigma_px", dict(type=float, help="bearing noise, pixels")),
    Opt("--criterion", "information.criterion", dict(choices=["E", "diag", "A", "D"], help="bound criterion")),
    Opt("--prior-sigma", "information.prior_sigma_m",
        dict(type=float, help="vertical accuracy (1 sigma, m) of the prior DEM: cells start with information along "
                              "their normal, so one view already locates them (default: no prior, the paper)")),
    Opt("--prior-sigma-h", "information.prior_sigma_h_m",
        dict(type=float, help="horizontal accuracy (1 sigma, m) of the prior DEM, with --prior-sigma")),
    Opt("--density-range", "information.density_range_m",
        dict(type=float, help="metres: views farther than this give (range / distance)^2 of their information, "
                              "as a cell yields fewer features at a coarser GSD (default: the requirement's height with "
                              "--accuracy/--gsd, else off as in the paper; inf: off)")),
    Opt("--feature-prior", "information.feature_prior",
        dict(choices=["none", "scene"], help="scene: weigh each cell's information by the features the scene is "
                                              "expected to yield there (the orthophoto's feature map, else the sun's "
                                              "shading of the DEM's slopes); none: every cell alike (the paper)")),
    Opt("--no-occlusion", "information.occlusion", _store_true("ignore terrain occlusion (the paper's model)"),
        to_cfg=lambda v: not v, from_cfg=lambda d: not d),
    Opt("--evaluator", "evaluation.evaluator", dict(choices=["fast", "none"], help="progress evaluator")),
    Opt("--emax", "evaluation.e_max", dict(type=float, nargs="+", help="error thresholds, metres"),
        from_cfg=list, derived="the survey's --accuracy"),
    Opt("--eval-resolution", "evaluation.resolution", dict(type=float, help="evaluation grid, metres")),
]

NBV = [
    Opt("--metric", "metric", dict(help="fisher | fisher-matched | fisher-matched-pairs | spherical | exploration | "
                                        "geometric | random")),
    Opt("--candidates", "candidates", dict(type=int, help="candidate views")),
    Opt("--select", "select", dict(type=int, help="views to select")),
    Opt("--eval-every", "evaluation.every", dict(type=int, help="evaluate every N views")),
    Opt("--lookahead", "lookahead", dict(type=int, help="0: greedy; L: two-step lookahead over L shortlisted views "
                                                        "(each scored by its best pair)")),
    Opt("--bound-floor", "bound_floor_m", dict(type=float, help="fisher-matched: a gain counts each cell's bound only "
                                                                "down to this, m (0: the paper's gain; default a "
                                                                "quarter of the smallest --emax)")),
]

SURVEY = [
    Opt("--planner", "planner", dict(help="active | coverage")),
    Opt("--metric", "metric", dict(help="utility of the active planner")),
    Opt("--duration", "duration_s", dict(type=float, help="time budget, s")),
    Opt("--wind", "wind", dict(help="SPEED[,DIR_DEG]: m/s and where it blows from (deg from north)"),
        to_cfg=lambda v: v or "0"),
    Opt("--airspeed", "vehicle.airspeed_mps", dict(type=float, help="m/s")),
    Opt("--turn-radius", "vehicle.min_turn_radius_m", dict(type=float, help="minimum turn radius, m")),
    Opt("--climb-rate", "vehicle.climb_rates_mps", dict(type=float, help="m/s"),
        to_cfg=lambda c: (-float(c), 0.0, float(c)), from_cfg=max),
    Opt("--max-bank", "vehicle.max_bank_deg", dict(type=float, help="bank limit, degrees")),
    Opt("--clearance", "safety.clearance_m", dict(type=float, help="minimum terrain clearance, m")),
    Opt("--max-agl", "safety.max_agl_m", dict(type=float, help="maximum height above ground, m")),
    Opt("--geofence-margin", "safety.geofence_margin_m", dict(type=float, help="geofence = ROI + margin, m")),
    Opt("--depth", "active.depth", dict(type=int, help="planning depth, segments")),
    Opt("--view-interval", "active.view_interval_s",
        dict(type=float, help="active planner: an image every ... seconds (default 2, the paper; at most one "
                              "segment; set it to the camera's fastest trigger)")),
    Opt("--maneuvers", "active.maneuvers", dict(choices=["9", "15", "7", "5"], help="primitive set")),
    Opt("--active-ceiling", "active.max_agl_m", dict(type=float, help="active planner's own ceiling above ground, m "
                                                    "(its planned segments stay below; none: the --max-agl limit)"),
        derived="1.5x the requirement's height"),
    Opt("--vertical", "active.vertical", dict(choices=["rate", "agl"], help="the primitives' climb: a constant rate "
                                              "(the paper's) or a change of height above the terrain (follows it)")),
    Opt("--terminal-weight", "active.terminal_weight", dict(type=float, help="active planner: weight of the terminal "
                                                        "value, the uncertainty left near each leaf's end (0: none)")),
    Opt("--gimbal", "active.gimbal", _store_true("keep the camera nadir")),
    Opt("--side-overlap", "coverage.side_overlap", dict(type=float, help="coverage lanes' side overlap")),
    Opt("--forward-overlap", "coverage.forward_overlap", dict(type=float, help="coverage images' forward overlap")),
    Opt("--agl", "coverage.agl_m", dict(type=float, help="coverage height above ground, m"),
        derived="the highest meeting --accuracy / --gsd"),
    Opt("--accuracy", "accuracy_m", dict(type=float, help="vertical accuracy the survey needs, m: sets --agl, "
                                                          "--complete-bound, the bound's clamp (2x) and --emax")),
    Opt("--gsd", "gsd_cm", dict(type=float, help="ground sampling distance, cm per pixel (height = GSD x focal "
                                                 "length in px); with --accuracy it must not miss it")),
    Opt("--grid-angle", "coverage.grid_angle_deg", dict(type=float, help="coverage lane direction, degrees from east")),
    Opt("--lane-order", "coverage.lane_order", dict(help="coverage lanes' order: boustrophedon | alternate (every "
                                                         "other lane, then back) | shortest (least flight)")),
    Opt("--lane-direction", "coverage.lane_direction", dict(help="coverage lanes without --grid-angle: long-side | "
                                                                 "contour | fastest")),
    Opt("--turn-images", "coverage.turn_images", _store_true("coverage: trigger images in the turns too")),
    Opt("--crosshatch", "coverage.crosshatch", _store_true("coverage: fly a second grid at +90 degrees")),
    Opt("--fly-from-start", "coverage.fly_from_start",
        _store_true("coverage: fly from the --start-corner at --start-agl to the cheapest lane entry")),
    Opt("--start-agl", "start.agl_m", dict(type=float, help="start height above ground, m")),
    Opt("--start-corner", "start.corner", dict(choices=["sw", "se", "ne", "nw"], help="start corner of the ROI")),
    Opt("--start-along", "start.along_edge", dict(type=float, help="start this fraction of the way along the "
                                                   "corner's edge, counter-clockwise, in [0, 1)")),
    Opt("--complete-bound", "complete.bound_m", dict(type=float, help="stop when this bound (m) ..."),
        derived="the --accuracy"),
    Opt("--complete-fraction", "complete.fraction", dict(type=float, help="... covers this ROI fraction")),
]

EVALUATE = [
    Opt("--evaluator", "evaluator", dict(choices=["fast", "colmap"], help="judge")),
    Opt("--every", "every", dict(type=int, help="evaluate every N images")),
    Opt("--max-images", "max_images", dict(type=int, help="only the first N images")),
    Opt("--image-scale", "image_scale", dict(type=float, help="judge images at this fraction of the camera's "
                                                               "resolution (COLMAP renders them so; the fast judge "
                                                               "models that camera)")),
    Opt("--emax", "e_max", dict(type=float, nargs="+", help="error thresholds, metres"), from_cfg=list),
    Opt("--poses", "poses", dict(choices=["estimated", "known"],
                                 help="COLMAP poses: estimated from the images + GNSS alignment, or the truth "
                                      "(an upper bound)")),
    Opt("--gnss-sigma", "gnss_sigma_m", dict(type=float, help="COLMAP: GNSS position prior noise, m per axis")),
]

VALIDATE = [
    Opt("--evaluator", "evaluator", dict(choices=["fast", "colmap"], help="judge")),
    Opt("--complete-bound", "complete_bound", dict(type=float, help="bound (m) that calls a cell complete")),
    Opt("--emax", "e_max", dict(type=float, help="error (m) that counts as reconstructed")),
    Opt("--images", "images", dict(type=int, help="bound and judge the first N images only (default: all)")),
    Opt("--image-scale", "image_scale", dict(type=float, help="COLMAP: render at this fraction of the resolution")),
]

EXPERIMENT = [
    Opt("--preset", "preset", dict(help="paper | quick (data/presets.yaml)")),
    Opt("--terrain", "terrains", dict(nargs="+", help="override the preset's terrains"),
        from_cfg=lambda d: None if d is None else list(d)),
    Opt("--requirements", "requirements", dict(nargs="+", type=float,
                                               help="survey-fair: override the preset's accuracy requirements (m)"),
        from_cfg=lambda d: None if d is None else list(d)),
    Opt("--seeds", "seeds", dict(type=int, help="override the number of seeds")),
    Opt("--colmap-seeds", "colmap_seeds", dict(type=int, help="survey-fair: seeds per cell also judged by COLMAP")),
    Opt("--scheduler", "scheduler", dict(help="address of an existing Dask scheduler")),
    Opt("--workers", "workers", dict(type=int, help="local worker processes (default: cores)")),
]


#: the parsed namespace's attribute holding the dests of the derived options given
GIVEN = "derived_options_given"


class _Given(argparse.Action):
    """``store``, and note the option's dest in the namespace's :data:`GIVEN` set."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        setattr(namespace, GIVEN, set(getattr(namespace, GIVEN, set())) | {self.dest})


def add_options(parser, cls, opts):
    """Add ``opts`` to an argparse parser with the defaults of configuration class ``cls``."""
    for o in opts:
        kw = dict(o.kw)
        d = C.default_of(cls, o.path)
        d = o.from_cfg(d) if o.from_cfg else d
        if o.derived:    # remember that the user gave it: the requirement must not replace it
            kw["action"] = _Given
            shown = "%(default)s" if d is not None else "none"
            kw["help"] = kw.get("help", "") + f" (default {shown}; with a requirement {o.derived})"
        if kw.get("action") != "store_true":
            kw["default"] = d
            if d is not None and "(default" not in kw.get("help", ""):
                kw["help"] = kw.get("help", "") + " (default %(default)s)"
        parser.add_argument(o.flag, **kw)


def config_from_args(cls, args, opts, base=None):
    """The configuration of a stage from parsed options (merged over ``base`` or the defaults)."""
    overrides = {}
    for o in opts:
        v = getattr(args, o.dest)
        overrides[o.path] = o.to_cfg(v) if o.to_cfg else v
    preset = getattr(args, "camera", None)
    if preset:  # a camera preset replaces the size and field of view
        from .presets import camera_from_preset
        cam = camera_from_preset(preset, args.sigma_px)
        overrides.update({"camera.width": cam.width, "camera.height": cam.height, "camera.hfov_deg": cam.hfov_deg})
    return C.merge(base if base is not None else cls(), overrides)


def explicit_paths(args, opts) -> set[str]:
    """The fields of the ``derived`` options the user gave on the command line."""
    given = getattr(args, GIVEN, set())
    return {o.path for o in opts if o.derived and o.dest in given}


def survey_config_from_args(args, opts):
    """``fisherview survey``'s configuration: the options, then the settings the
    requirement (``--accuracy`` / ``--gsd``) implies where the user set none
    (:func:`fisherview.requirement.resolve_requirement`)."""
    from .requirement import resolve_requirement
    return resolve_requirement(config_from_args(C.SurveyConfig, args, opts), explicit_paths(args, opts))
