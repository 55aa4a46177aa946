"""The machinery of the configuration tree (:mod:`fisherview.config`): typed frozen
dataclasses that coerce and validate their fields on construction, dump to and load from
plain dictionaries, and merge nested overrides."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

from .errors import InputError

__all__ = ["Config", "merge", "default_of", "wind_vector", "check_bound_floor", "MATCHED_METRICS"]


def _coerce(name: str, value, ann: str):
    """``value`` as the declared type ``ann`` (an annotation string); InputError if it cannot be."""
    optional = "None" in ann
    if value is None:
        if optional:
            return None
        raise InputError(f"configuration value {name} must not be empty")
    base = ann.replace("| None", "").strip()
    try:
        if base == "float":
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if base == "int":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise TypeError
            return int(value)
        if base == "bool":
            if not isinstance(value, bool):
                raise TypeError
            return value
        if base == "str":
            return str(value)
        if base.startswith("tuple[float"):
            if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
                raise TypeError
            return tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"configuration value {name} must be {base}, got {value!r}") from None
    return value


class Config:
    """Shared behaviour of the configuration dataclasses (frozen, validated on construction)."""

    def _coerce_fields(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if dataclasses.is_dataclass(v):
                continue
            object.__setattr__(self, f.name, _coerce(f.name, v, str(f.type)))

    def __post_init__(self):
        self._coerce_fields()
        self.validate()

    def validate(self):
        """Raise :class:`~fisherview.errors.InputError` for impossible values."""

    def to_dict(self) -> dict:
        """The plain dictionary written to ``config.yaml`` (tuples as lists)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.to_dict() if isinstance(v, Config) else (list(v) if isinstance(v, tuple) else v)
        return out

    @classmethod
    def from_dict(cls, d: Mapping | None):
        """Inverse of :meth:`to_dict`; keys that are missing take their defaults, unknown
        keys (of newer or hand-edited runs) are ignored."""
        return _from_dict(cls(), d)


def _from_dict(base, d):
    d = dict(d or {})
    kw = {}
    for f in dataclasses.fields(base):
        if f.name not in d:
            continue
        v, cur = d[f.name], getattr(base, f.name)
        kw[f.name] = _from_dict(cur, v) if isinstance(cur, Config) and isinstance(v, Mapping) else v
    return dataclasses.replace(base, **kw)


def merge(cfg, overrides: Mapping):
    """A copy of ``cfg`` with ``overrides`` applied, nested: a key is a field name whose
    value is a plain value or (for a nested configuration) a mapping merged into it;
    dotted keys (``"vehicle.airspeed_mps"``) address nested fields directly. Unknown keys
    are an InputError, so a misspelt preset cannot pass unnoticed.

    >>> from fisherview.config import SurveyConfig
    >>> merge(SurveyConfig(), {"vehicle.airspeed_mps": 20.0}).vehicle.airspeed_mps
    20.0
    """
    names = {f.name for f in dataclasses.fields(cfg)}
    grouped: dict = {}
    for key, value in overrides.items():   # all changes of one nested part are applied at once
        head, _, rest = str(key).partition(".")
        if head not in names:
            raise InputError(f"unknown configuration key {key!r} for {type(cfg).__name__}; "
                             f"choose from {', '.join(sorted(names))}")
        nested = isinstance(getattr(cfg, head), Config)
        if rest or (nested and isinstance(value, Mapping)):
            if not nested:
                raise InputError(f"configuration key {head!r} of {type(cfg).__name__} has no fields")
            grouped.setdefault(head, {}).update({rest: value} if rest else value)
        else:
            if nested:
                raise InputError(f"configuration key {head!r} takes a mapping of its fields, got {value!r}")
            grouped[head] = value
    changes = {h: merge(getattr(cfg, h), v) if isinstance(getattr(cfg, h), Config) else v
               for h, v in grouped.items()}
    return dataclasses.replace(cfg, **changes)


def default_of(cls, path: str):
    """The declared default of a (dotted) field of a configuration class.

    >>> from fisherview.config import SurveyConfig
    >>> default_of(SurveyConfig, "vehicle.airspeed_mps")
    15.0
    """
    obj = cls()
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def wind_vector(text: str | None) -> tuple[float, float]:
    """'SPEED[,DIR_DEG]': m/s, and the direction the wind comes FROM, degrees clockwise
    from north (meteorological; default 90 = from the east). Returns (wx, wy) m/s.

    >>> [round(v, 9) + 0.0 for v in wind_vector("5")]   # from the east: blowing west
    [-5.0, 0.0]
    """
    if not text:
        return 0.0, 0.0
    parts = str(text).split(",")
    try:
        speed = float(parts[0])
        direction = float(parts[1]) if len(parts) > 1 else 90.0
    except ValueError:
        raise InputError(f"--wind takes SPEED[,DIR_DEG], got {text!r}") from None
    if not (0 <= speed < 100) or not math.isfinite(direction):
        raise InputError(f"wind speed must be between 0 and 100 m/s, got {speed}")
    to = math.radians(direction + 180.0)  # blowing towards
    return speed * math.sin(to), speed * math.cos(to)


#: the metrics whose gains take a bound floor (:class:`fisherview.matching.MatchedFisherUtility`)
MATCHED_METRICS = ("fisher-matched", "fisher-matched-pairs")


def check_bound_floor(floor_m: float | None, clamp_m: float, metric: str) -> None:
    """A run's bound floor: None or 0 <= floor < the bound's clamp, and above 0 only for a
    matched metric; an ``error:`` line otherwise."""
    if floor_m is None:
        return
    if not (0 <= floor_m < clamp_m):
        raise InputError(f"the bound floor must be at least 0 m and below the clamp ({clamp_m:g} m), got {floor_m}")
    if floor_m and metric not in MATCHED_METRICS:
        raise InputError(f"a bound floor needs --metric fisher-matched or fisher-matched-pairs, not {metric}")
