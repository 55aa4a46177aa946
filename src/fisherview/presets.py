"""Bundled camera presets (``data/cameras.yaml``)."""

from __future__ import annotations

import math
from importlib import resources

import yaml

from .camera import Camera
from .errors import InputError

__all__ = ["camera_presets", "camera_from_preset", "camera_gimbal"]


def camera_presets() -> dict:
    text = resources.files("fisherview").joinpath("data/cameras.yaml").read_text(encoding="utf-8")
    return yaml.safe_load(text)


def camera_from_preset(name: str, sigma_px: float = 1.0) -> Camera:
    presets = camera_presets()
    if name not in presets:
        raise InputError(f"unknown camera preset {name!r}; choose from {', '.join(presets)}")
    p = presets[name]
    if "hfov_deg" in p:
        hfov = float(p["hfov_deg"])
    else:
        hfov = math.degrees(2 * math.atan(float(p["sensor_width_mm"]) / (2 * float(p["focal_mm"]))))
    return Camera(int(p["width"]), int(p["height"]), hfov, sigma_px)


def camera_gimbal(name: str) -> dict | None:
    """A preset's gimbal: ``{"pitch_min_deg", "pitch_max_deg", "dji_wpml"}`` (degrees,
    -90 nadir, 0 horizon; ``dji_wpml`` the WPML aircraft or None), or None for a
    body-fixed camera."""
    presets = camera_presets()
    if name not in presets:
        raise InputError(f"unknown camera preset {name!r}; choose from {', '.join(presets)}")
    p = presets[name]
    if "gimbal_pitch_min_deg" not in p:
        return None
    return {"pitch_min_deg": float(p["gimbal_pitch_min_deg"]), "pitch_max_deg": float(p["gimbal_pitch_max_deg"]),
            "dji_wpml": p.get("dji_wpml")}
