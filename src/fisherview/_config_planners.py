"""The planners' configuration: the active planner's and the lawnmower's fields, part of
the one configuration tree (:mod:`fisherview.config` re-exports them)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from ._config_base import Config, default_of
from .errors import InputError

__all__ = ["ActiveConfig", "CoverageConfig"]


@dataclass(frozen=True)
class ActiveConfig(Config):
    """The receding-horizon active planner (:mod:`fisherview.planners.active`)."""

    segment_s: float = 10.0
    """Duration of one motion primitive, seconds."""
    depth: int = 3
    """Segments per candidate sequence (1-5)."""
    view_interval_s: float = 2.0
    """An image every ... seconds (5 per segment)."""
    maneuvers: str = "15"
    """Primitive set (vehicle.maneuver_set): ``15`` (turns at the minimum radius and at twice
    it; the default since session 25), ``9`` (minimum-radius turns only; the default before),
    ``7`` (the paper's count) or ``5``."""
    gimbal: bool = False
    """Keep the camera nadir (image top along the heading)."""
    max_agl_m: float | None = None
    """The planner's own ceiling above ground, metres (below the safety limit; a
    requirement sets it, :mod:`fisherview.requirement`); None: the safety limit."""
    vertical: str = "rate"
    """Primitives' climb: ``rate`` (the paper's constant rates) or ``agl`` (a change of height
    above the terrain, half a segment's climb up or down or 0: it follows the terrain)."""
    terminal_weight: float = 0.0
    """Weight of the terminal value added to every leaf's gain: the uncertainty left near
    the leaf's end (:func:`fisherview.planners.active.terminal_field`); 0: none (the paper)."""

    def to_dict(self) -> dict:   # only when set: older config.yaml files unchanged
        d = super().to_dict()
        for k, off in (("max_agl_m", None), ("vertical", "rate"), ("terminal_weight", 0.0)):
            if d[k] == off:
                del d[k]
        return d

    def validate(self):
        if self.max_agl_m is not None and not (self.max_agl_m > 0):
            raise InputError("the active planner's ceiling above ground must be positive")
        if not (self.segment_s > 0):
            raise InputError("segment duration must be positive")
        if self.vertical not in ("rate", "agl"):
            raise InputError(f"the primitives' vertical motion must be 'rate' or 'agl', got {self.vertical!r}")
        if not (self.terminal_weight >= 0 and math.isfinite(self.terminal_weight)):
            raise InputError(f"the terminal value's weight must be zero or positive, got {self.terminal_weight}")
        if not (1 <= self.depth <= 5):
            raise InputError("planning depth must be between 1 and 5")
        if not (0 < self.view_interval_s <= self.segment_s):
            raise InputError("the view interval must be positive and at most one segment")


@dataclass(frozen=True)
class CoverageConfig(Config):
    """The lawnmower baseline (:mod:`fisherview.planners.coverage`)."""

    agl_m: float = 100.0
    """Planned height above ground, metres."""
    side_overlap: float = 0.75
    """Overlap of neighbouring lanes' footprints, fraction in [0, 1)."""
    forward_overlap: float = 0.80
    """Overlap of consecutive images along a lane, fraction in [0, 1)."""
    grid_angle_deg: float | None = None
    """Lane direction, degrees counter-clockwise from east; None: by ``lane_direction``."""
    lane_order: str = "boustrophedon"
    """``boustrophedon``, ``alternate`` (every other lane, then back) or ``shortest`` (least flight)."""
    lane_direction: str = "long-side"
    """``long-side`` (of the ROI), ``contour`` (along the terrain's contours) or ``fastest`` (least flight time)."""
    turn_images: bool = False
    """Trigger images in the turns too (same spacing)."""
    crosshatch: bool = False
    """Fly a second grid at +90° after the first (same lane order rule)."""
    fly_from_start: bool = False
    """Fly from the survey's start (``start``) to the cheapest lane entry; False: start on the first lane."""
    CHOICES: ClassVar[dict] = {"lane_order": ("boustrophedon", "alternate", "shortest"),
                               "lane_direction": ("long-side", "contour", "fastest")}
    _NEW: ClassVar[tuple] = ("lane_order", "lane_direction", "turn_images", "crosshatch", "fly_from_start")

    def to_dict(self) -> dict:   # the newer options only when set: config.yaml of older runs unchanged
        d = super().to_dict()
        return {k: v for k, v in d.items() if k not in self._NEW or v != default_of(CoverageConfig, k)}

    def validate(self):
        if not (0 <= self.side_overlap < 1) or not (0 <= self.forward_overlap < 1):
            raise InputError("overlaps must be in [0, 1)")
        if not (self.agl_m > 0):
            raise InputError("coverage height above ground must be positive")
        for k, allowed in self.CHOICES.items():
            if (v := getattr(self, k)) not in allowed:
                raise InputError(f"unknown coverage {k.replace('_', ' ')} {v!r}; choose {', '.join(allowed)}")
