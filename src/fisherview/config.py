"""One typed configuration tree: frozen dataclasses, each field documented where it is declared.

Defaults are declared here and nowhere else: the command line derives its option
defaults from them (``cli_options.py``), the experiment presets and the demo merge their
values over them (:func:`merge`), and a run folder's ``config.yaml`` is the dump of a
stage's configuration (:meth:`SurveyConfig.to_dict`, the exact dictionary format of the
earlier versions, so existing run folders stay readable and a rerun of a finished run
is recognised as complete). :meth:`from_dict` reads such files back, filling keys that
older runs lack with the defaults.

Units are in the names or the docs: metres, seconds, degrees, pixels, m/s.

>>> cfg = merge(SurveyConfig(), {"planner": "coverage", "vehicle": {"airspeed_mps": 18.0}})
>>> cfg.vehicle.airspeed_mps, cfg.vehicle.min_turn_radius_m
(18.0, 60.0)
>>> SurveyConfig.from_dict(cfg.to_dict()) == cfg
True
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

from ._config_base import Config, check_bound_floor, default_of, merge, wind_vector
from ._config_jobs import EvaluateConfig, ExperimentConfig, TimingConfig, ValidateConfig
from ._config_planners import ActiveConfig, CoverageConfig
from .errors import InputError

__all__ = ["ScenarioConfig", "CameraConfig", "VehicleConfig", "SafetyConfig", "ActiveConfig", "CoverageConfig",
           "StartConfig", "CompleteConfig", "InformationConfig", "EvaluationConfig", "SurveyConfig", "NBVConfig",
           "EvaluateConfig", "ValidateConfig", "TimingConfig", "ExperimentConfig", "merge", "default_of",
           "config_from_dict", "G"]

#: standard gravity, m/s² (the coordinated-turn bank limit)
G = 9.80665
FEATURE_PRIORS = ("none", "scene")   #: ``information.feature_prior``'s choices


# ------------------------------------------------------------------ the parts
@dataclass(frozen=True)
class ScenarioConfig(Config):
    """Where the run happens and its random seed (flattened into the top of ``config.yaml``)."""

    terrain: str = "valley"
    """``valley`` | ``slope`` | ``flat`` (built in) or the path of a DEM GeoTIFF."""
    terrain_seed: int = 0
    """Relief of the built-in terrains."""
    roi: str | None = None
    """GeoJSON (WGS84) or KML polygon of the region of interest; None: the terrain's own."""
    origin: str | None = None
    """Georeference of a built-in terrain: ``CRS,X,Y`` of its south-west map corner (metres);
    None: EPSG:32632,562000,5183000 near Davos. Written to ``config.yaml`` only when set."""
    resolution: float = 5.0
    """Planning cell size, metres."""
    seed: int = 0
    """Random seed of the run (candidates, random utility, evaluator noise)."""

    def to_dict(self) -> dict:
        d = super().to_dict()
        if not d["origin"]:
            del d["origin"]
        return d


@dataclass(frozen=True)
class CameraConfig(Config):
    """The pinhole camera (:class:`~fisherview.camera.Camera`); the paper's by default."""

    width: int = 1440
    """Image width, pixels."""
    height: int = 1080
    """Image height, pixels."""
    hfov_deg: float = 90.0
    """Horizontal field of view, degrees."""
    sigma_px: float = 1.0
    """Bearing noise, pixels."""

    def validate(self):
        from .camera import Camera
        Camera(self.width, self.height, self.hfov_deg, self.sigma_px)  # its own clear messages

    def camera(self):
        """The :class:`~fisherview.camera.Camera` of this configuration."""
        from .camera import Camera
        return Camera(self.width, self.height, self.hfov_deg, self.sigma_px)


@dataclass(frozen=True)
class VehicleConfig(Config):
    """Dubins-airplane limits of the fixed-wing aircraft (the paper's by default);
    :class:`~fisherview.vehicle.FixedWing` adds the motion model to these fields."""

    airspeed_mps: float = 15.0
    """Constant airspeed, m/s (> 0)."""
    min_turn_radius_m: float = 60.0
    """Minimum turn radius, metres; at least ``v² / (g tan(max_bank))``."""
    climb_rates_mps: tuple[float, ...] = (-3.0, 0.0, 3.0)
    """Climb rates of the primitives, m/s, each below the airspeed in magnitude."""
    max_bank_deg: float = 35.0
    """Bank limit, degrees, in (0, 90)."""

    def validate(self):
        v, r, b = self.airspeed_mps, self.min_turn_radius_m, self.max_bank_deg
        if not (v > 0) or not math.isfinite(v):
            raise InputError(f"airspeed must be positive, got {v} m/s")
        if not (0 < b < 90):
            raise InputError(f"bank limit must be between 0 and 90 degrees, got {b}")
        if not (r > 0) or not math.isfinite(r):
            raise InputError(f"minimum turn radius must be positive, got {r} m")
        r_min = v * v / (G * math.tan(math.radians(b)))
        if r < r_min - 1e-9:
            raise InputError(f"a {r:g} m turn radius is below what {v:g} m/s and a {b:g}° bank limit allow "
                             f"(at least {r_min:.1f} m)")
        rates = self.climb_rates_mps
        if not rates or any(abs(c) >= v for c in rates):
            raise InputError(f"climb rates must be non-empty and below the airspeed in magnitude, got {rates}")


@dataclass(frozen=True)
class SafetyConfig(Config):
    """Flight safety limits checked along every path (:mod:`fisherview.safety`)."""

    clearance_m: float = 30.0
    """Minimum terrain clearance, metres (>= 0)."""
    max_agl_m: float = 400.0
    """Maximum height above ground, metres (> clearance)."""
    geofence_margin_m: float = 400.0
    """The geofence is the ROI grown by this margin, metres (>= 0)."""

    def validate(self):
        if not (self.clearance_m >= 0) or not math.isfinite(self.clearance_m):
            raise InputError(f"terrain clearance must be >= 0 m, got {self.clearance_m}")
        if not (self.max_agl_m > self.clearance_m):
            raise InputError(f"maximum height above ground ({self.max_agl_m} m) must exceed the clearance "
                             f"({self.clearance_m} m)")
        if not (self.geofence_margin_m >= 0):
            raise InputError(f"geofence margin must be >= 0 m, got {self.geofence_margin_m}")


@dataclass(frozen=True)
class StartConfig(Config):
    """Where the survey starts."""

    agl_m: float = 100.0
    """Start height above ground, metres."""
    corner: str = "sw"
    """ROI corner: ``sw``, ``se``, ``ne`` or ``nw`` (heading counter-clockwise along the edge)."""
    along_edge: float = 0.0
    """Start this fraction of the way along that edge (counter-clockwise, in [0, 1)); 0: at the corner."""

    def to_dict(self) -> dict:   # only when set: older config.yaml files unchanged
        d = super().to_dict()
        if d["along_edge"] == 0.0:
            del d["along_edge"]
        return d

    def validate(self):
        if self.corner not in ("sw", "se", "ne", "nw"):
            raise InputError(f"unknown start corner {self.corner!r}; choose sw, se, ne or nw")
        if not (0.0 <= self.along_edge < 1.0):
            raise InputError(f"the start's fraction along the edge must be in [0, 1), got {self.along_edge}")


@dataclass(frozen=True)
class CompleteConfig(Config):
    """When a survey may stop early: ``fraction`` of the ROI has a bound below ``bound_m``."""

    bound_m: float = 0.5
    """Predicted Cramér-Rao bound that counts as complete, metres."""
    fraction: float = 0.98
    """Fraction of the ROI area (above 1: never stop early)."""


@dataclass(frozen=True)
class InformationConfig(Config):
    """The information map (:class:`~fisherview.information.InformationMap`)."""

    criterion: str = "E"
    """Bound criterion: ``E`` (the paper), ``diag``, ``A``, ``D``."""
    sigma_max: float = 1.0
    """Clamp of the bound, metres (cells seen by fewer than two views)."""
    sigma_k_deg: float = 30.0
    """Incidence weight width, degrees."""
    occlusion: bool = True
    """Terrain occlusion of the line of sight (the paper ignores it)."""
    completeness_m: float | None = None
    """None: gains are decreases of the mean bound (eq. 15). Metres: decreases of the
    expected area fraction whose error exceeds this (a Gaussian error with the bound as
    its standard deviation), which stops paying for cells already well inside it."""
    prior_sigma_m: float | None = None
    """None: no prior (the paper). Metres: the vertical accuracy (1 sigma) of the prior DEM;
    every cell starts with information along its normal, so one view already locates it
    (:class:`~fisherview.information.InformationMap`)."""
    prior_sigma_h_m: float = 0.0
    """The prior DEM's horizontal accuracy (1 sigma), metres; with ``prior_sigma_m``."""
    density_range_m: float | None = None
    """None: one landmark per cell (the paper). Metres: views farther than this give
    ``(d_ref / d)²`` of their information (fewer features per cell at a coarser GSD).
    A requirement (``--accuracy``/``--gsd``) sets it to its height; ``inf`` turns it off."""
    feature_prior: str = "none"
    """``none``: every cell alike (the paper); ``scene``: each cell's information times the features
    the scene should yield there (:func:`fisherview.jobs.common.feature_prior_weight`)."""

    def validate(self):
        if self.prior_sigma_m is not None and not (self.prior_sigma_m > 0 and math.isfinite(self.prior_sigma_m)):
            raise InputError(f"--prior-sigma must be positive metres, got {self.prior_sigma_m}")
        if not (self.prior_sigma_h_m >= 0 and math.isfinite(self.prior_sigma_h_m)):
            raise InputError(f"--prior-sigma-h must be zero or positive metres, got {self.prior_sigma_h_m}")
        if self.prior_sigma_h_m > 0 and self.prior_sigma_m is None:
            raise InputError("--prior-sigma-h needs --prior-sigma (the prior DEM's vertical accuracy)")
        if self.density_range_m is not None and not self.density_range_m > 0:
            raise InputError(f"--density-range must be positive metres (inf: off), got {self.density_range_m}")
        if self.feature_prior not in FEATURE_PRIORS:
            raise InputError(f"--feature-prior must be one of {', '.join(FEATURE_PRIORS)}, got {self.feature_prior!r}")

    def to_dict(self) -> dict:   # only when set: older config.yaml files unchanged
        d = super().to_dict()
        for key, default in (("completeness_m", None), ("prior_sigma_m", None), ("prior_sigma_h_m", 0.0),
                             ("density_range_m", None), ("feature_prior", "none")):
            if d[key] == default:
                del d[key]
        return d


@dataclass(frozen=True)
class EvaluationConfig(Config):
    """The progress evaluator of a planning run."""

    evaluator: str = "fast"
    """``fast`` (simulated SfM) or ``none``."""
    every: int = 10
    """Evaluate every N images (next-best-view runs: every 5)."""
    e_max: tuple[float, ...] = (1.0,)
    """Error thresholds, metres (eq. 20-21)."""
    resolution: float = 1.0
    """Evaluation grid (the ground truth), metres."""
    landmarks_per_cell: int = 2
    """Landmarks per evaluation cell of the fast evaluator."""
    refine: tuple[float, ...] = ()
    """Completeness levels (fractions) whose first image count is then found to one
    image by bisection between the evaluated marks (surveys; the marks bracket it)."""

    def to_dict(self) -> dict:   # ``refine`` only when set: older config.yaml files unchanged
        d = super().to_dict()
        if not d["refine"]:
            del d["refine"]
        return d

    def validate(self):
        if self.every < 1:
            raise InputError("evaluate every N images: N must be at least 1")
        if any(not (0 < x <= 1) for x in self.refine):
            raise InputError("refined completeness levels must be fractions in (0, 1]")


# ------------------------------------------------------------------ the stages
def _flat(scenario: dict, rest: dict, head: tuple) -> dict:
    out = {k: rest[k] for k in head}
    out.update(scenario)
    out.update({k: v for k, v in rest.items() if k not in head})
    return out


_SCENARIO_KEYS = tuple(f.name for f in dataclasses.fields(ScenarioConfig))


class _StageConfig(Config):
    """A stage's configuration: ``to_dict`` adds ``command`` and flattens the scenario."""

    command: ClassVar[str] = ""
    _head: ClassVar[tuple] = ()     # keys written before the scenario's

    def to_dict(self) -> dict:
        d = super().to_dict()
        scen = d.pop("scenario")
        return {"command": self.command, **_flat(scen, d, self._head)}

    @classmethod
    def from_dict(cls, d: Mapping | None):
        d = dict(d or {})
        if d.get("command", cls.command) != cls.command:
            raise InputError(f"configuration of a {d.get('command')!r} run, not of a {cls.command!r} run")
        d["scenario"] = {k: d.pop(k) for k in _SCENARIO_KEYS if k in d}
        return super().from_dict(d)


@dataclass(frozen=True)
class SurveyConfig(_StageConfig):
    """``fisherview survey``: a closed-loop simulated survey flight (paper Sec. X)."""

    command: ClassVar[str] = "survey"
    _head: ClassVar[tuple] = ("planner",)

    planner: str = "active"
    """``active`` (receding horizon) or ``coverage`` (lawnmower)."""
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    """Terrain, ROI, resolution and seed."""
    duration_s: float = 400.0
    """Time budget, seconds."""
    wind: str = "0"
    """``SPEED[,DIR_DEG]``: m/s and where it blows from, degrees clockwise from north (default 90)."""
    metric: str = "fisher"
    """Utility of the active planner."""
    camera: CameraConfig = field(default_factory=CameraConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    active: ActiveConfig = field(default_factory=ActiveConfig)
    coverage: CoverageConfig = field(default_factory=CoverageConfig)
    start: StartConfig = field(default_factory=StartConfig)
    complete: CompleteConfig = field(default_factory=CompleteConfig)
    information: InformationConfig = field(default_factory=InformationConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    accuracy_m: float | None = None
    """The vertical accuracy the user needs, metres (``--accuracy``); None: no requirement.
    :func:`fisherview.requirement.resolve_requirement` derives the coverage height, the
    completion bound, the bound's clamp and the evaluation thresholds from it. Written to
    ``config.yaml`` only when set."""
    gsd_cm: float | None = None
    """The ground sampling distance the user asks for, cm per pixel (``--gsd``); None: none.
    Written to ``config.yaml`` only when set."""

    def to_dict(self) -> dict:
        d = super().to_dict()
        for k in ("accuracy_m", "gsd_cm"):
            if d[k] is None:
                del d[k]
        return d

    def validate(self):
        for name, v in (("--accuracy", self.accuracy_m), ("--gsd", self.gsd_cm)):
            if v is not None and (not (v > 0) or not math.isfinite(v)):
                raise InputError(f"{name} must be a positive finite number, got {v:g}")
        if self.planner not in ("active", "coverage"):
            raise InputError(f"unknown planner {self.planner!r}; choose active or coverage")
        if not (self.duration_s > 0):
            raise InputError("--duration must be positive seconds")
        wind_vector(self.wind)

    @property
    def wind_mps(self) -> tuple[float, float]:
        """The wind as (east, north) velocity, m/s."""
        return wind_vector(self.wind)


@dataclass(frozen=True)
class NBVConfig(_StageConfig):
    """``fisherview nbv``: greedy next-best-view selection from random candidates (paper Sec. IX)."""

    command: ClassVar[str] = "nbv"

    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    """Terrain, ROI, resolution and seed."""
    metric: str = "fisher"
    """Utility: fisher | fisher-matched (tracks of 3) | fisher-matched-pairs (tracks of 2) | spherical |
    exploration | geometric | random."""
    candidates: int = 100
    """Random candidate views."""
    select: int = 50
    """Views to select (at most ``candidates``)."""
    agl_m: tuple[float, ...] = (50.0, 150.0)
    """Range of the candidates' heights above ground, metres."""
    tilt_deg: float = 45.0
    """Largest tilt of a candidate from nadir, degrees."""
    camera: CameraConfig = field(default_factory=CameraConfig)
    information: InformationConfig = field(default_factory=InformationConfig)
    evaluation: EvaluationConfig = field(default_factory=lambda: EvaluationConfig(every=5))
    """Progress evaluation, every 5 views by default."""
    lookahead: int = 0
    """0: one-step greedy (the paper). L > 0: two-step lookahead over L shortlisted first
    views, each scored by its best pair (:func:`fisherview.nbv.greedy_select`)."""
    bound_floor_m: float | None = None
    """Matched metrics: a gain counts each cell's bound only down to this, metres (0: the
    paper's gain); None: for ``fisher-matched`` :data:`~fisherview.requirement.COMPLETE_FACTOR`
    (a quarter) of the smallest ``e_max``, the survey's completion rule, else 0."""

    def bound_floor(self) -> float:
        """The matched utility's bound floor (0 for the other metrics), metres."""
        if self.bound_floor_m is not None:
            return self.bound_floor_m
        if self.metric != "fisher-matched":      # -pairs: session 17's model, unchanged
            return 0.0
        from .requirement import COMPLETE_FACTOR
        return COMPLETE_FACTOR * min(min(self.evaluation.e_max), self.information.sigma_max)

    def to_dict(self) -> dict:   # only when set: older config.yaml files unchanged
        d = super().to_dict()
        for k, off in (("lookahead", 0), ("bound_floor_m", None)):
            if d[k] == off:
                del d[k]
        return d

    def validate(self):
        if self.lookahead < 0:
            raise InputError(f"--lookahead must be 0 (greedy) or a positive shortlist size, got {self.lookahead}")
        check_bound_floor(self.bound_floor_m, self.information.sigma_max, self.metric)
        if self.candidates < 1:
            raise InputError("--candidates must be at least 1")
        if self.select < 1:
            raise InputError("--select must be at least 1")
        if self.select > self.candidates:
            raise InputError(f"--select {self.select} is more than --candidates {self.candidates}")
        if self.evaluation.every < 1:
            raise InputError("--eval-every must be at least 1")
        if any(not (e > 0) for e in self.evaluation.e_max):
            raise InputError("--emax values must be positive metres")


_STAGES = {"survey": SurveyConfig, "nbv": NBVConfig}


def config_from_dict(d: Mapping):
    """The typed configuration of a run folder's ``config.yaml`` (by its ``command``)."""
    cls = _STAGES.get(dict(d).get("command"))
    if cls is None:
        raise InputError(f"unknown run configuration (command {dict(d).get('command')!r})")
    return cls.from_dict(d)
