"""The configurations of the jobs that work on finished runs or sweep many: ``evaluate``,
``validate``, the planning-cycle timing and ``experiment`` (re-exported by
:mod:`fisherview.config`, the one configuration tree)."""

from __future__ import annotations

from dataclasses import dataclass

from ._config_base import Config
from .errors import InputError

__all__ = ["EvaluateConfig", "ValidateConfig", "TimingConfig", "ExperimentConfig"]


@dataclass(frozen=True)
class EvaluateConfig(Config):
    """``fisherview evaluate``: judge a run folder's views."""

    evaluator: str = "fast"
    """``fast`` (simulated SfM) or ``colmap`` (rendered images)."""
    every: int = 10
    """Evaluate every N images."""
    max_images: int | None = None
    """Only the first N images; None: all."""
    image_scale: float = 1.0
    """Judge images at this fraction of the camera resolution, in (0, 1]: COLMAP renders
    them so, the fast judge models that camera (to compare the two at one resolution)."""
    e_max: tuple[float, ...] = (1.0,)
    """Error thresholds, metres."""
    poses: str = "estimated"
    """COLMAP: ``estimated`` (incremental mapping from the images, then georegistration
    to the GNSS position priors, as photogrammetrists run it) or ``known`` (triangulation
    with the true poses: an upper bound)."""
    gnss_sigma_m: float = 0.05
    """COLMAP: noise of the image position priors, metres per axis (1 σ). 0.05 m is the
    RTK/PPK GNSS of survey fixed-wings (eBee X, WingtraOne, Trinity F90+), which an
    accuracy requirement below a metre needs (or ground control points); a standard
    receiver is about 1 m, and then the georegistration alone costs about that much."""

    def validate(self):
        if self.poses not in ("estimated", "known"):
            raise InputError(f"unknown --poses {self.poses!r}; choose estimated or known")
        if not (self.gnss_sigma_m >= 0) or self.gnss_sigma_m != self.gnss_sigma_m or self.gnss_sigma_m > 1000:
            raise InputError(f"--gnss-sigma must be between 0 and 1000 m, got {self.gnss_sigma_m}")
        if self.max_images is not None and self.max_images < 1:
            raise InputError("--max-images must be at least 1")
        if self.every < 1:
            raise InputError("--every must be at least 1")
        if not (0 < self.image_scale <= 1):
            raise InputError("--image-scale must be in (0, 1]")
        if self.evaluator not in ("fast", "colmap"):
            raise InputError(f"unknown evaluator {self.evaluator!r}; choose fast or colmap")


@dataclass(frozen=True)
class ValidateConfig(Config):
    """``fisherview validate``: the predicted bound against the evaluator's error."""

    evaluator: str = "fast"
    """``fast`` or ``colmap``."""
    complete_bound: float = 0.5
    """Cells with a bound below this (metres) are called complete."""
    e_max: float = 1.0
    """... and count as reconstructed within this error, metres."""
    images: int | None = None
    """Bound and judge the first ... images only (a moment of the flight, when the planner
    decides); None: all of them."""
    image_scale: float = 1.0
    """COLMAP: render at this fraction of the camera's resolution (when the run folder
    has no judged error map for these images yet)."""

    def validate(self):
        if self.images is not None and self.images < 2:
            raise InputError(f"--images must be at least 2, got {self.images}")
        if not (0 < self.image_scale <= 1):
            raise InputError(f"--image-scale must be in (0, 1], got {self.image_scale}")


@dataclass(frozen=True)
class TimingConfig(Config):
    """One task of ``fisherview experiment timing``: the planning cycle on the valley."""

    resolution: float = 5.0
    """Cell size, metres."""
    repeats: int = 5
    """Timed cycles after one warm-up."""


@dataclass(frozen=True)
class ExperimentConfig(Config):
    """``fisherview experiment``: a sweep of independent run folders on Dask."""

    kind: str = "nbv"
    """nbv | resolution | survey | timing | survey-fair."""
    preset: str = "paper"
    """Named preset of ``data/presets.yaml``."""
    seeds: int | None = None
    """Override the preset's number of seeds."""
    terrains: tuple[str, ...] | None = None
    """Override the preset's terrains."""
    requirements: tuple[float, ...] | None = None
    """survey-fair: override the preset's accuracy requirements, metres."""
    colmap_seeds: int | None = None
    """survey-fair: also judge this many seeds per terrain, requirement and planner with
    COLMAP (default: the preset's ``colmap_seeds``)."""
    scheduler: str | None = None
    """Address of an existing Dask scheduler; None: a local cluster."""
    workers: int | None = None
    """Local worker processes; None: one per core."""

    def _coerce_fields(self):
        t, r = self.terrains, self.requirements
        super()._coerce_fields()
        object.__setattr__(self, "terrains", None if not t else tuple(str(x) for x in t))
        object.__setattr__(self, "requirements", None if not r else tuple(float(x) for x in r))
