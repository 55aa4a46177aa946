"""Run folders: the resolved configuration, views and progress tables, written atomically.

A run folder holds ``config.yaml`` (everything needed to rerun it exactly), ``views.csv``,
``progress.csv`` and pictures. Every file is written to a temporary name and renamed, so
an interrupted run never leaves a half-written file.
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import yaml

from ..errors import InputError

__all__ = ["atomic_write_text", "write_csv", "read_csv", "write_config", "read_config", "prepare_run_dir",
           "format_value"]


def publish(tmp, path) -> Path:
    """Give a finished temporary file the usual permissions (umask) and rename it."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    os.replace(tmp, path)
    return Path(path)


def atomic_write_text(path, text: str) -> Path:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        publish(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def format_value(v) -> str:
    """Deterministic text for CSV cells: repr-exact floats, empty for None/NaN."""
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(float(v)):
            return "" if math.isnan(float(v)) else str(float(v))
        return repr(float(v))
    if isinstance(v, (np.integer,)):
        return str(int(v))
    return str(v)


def write_csv(path, columns, rows) -> Path:
    """Write rows (dicts or sequences) under ``columns``, atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        vals = [r.get(c) for c in columns] if isinstance(r, dict) else list(r)
        w.writerow([format_value(v) for v in vals])
    return atomic_write_text(path, buf.getvalue())


def read_csv(path) -> list[dict]:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"missing {p.name} in {p.parent}")
    with open(p, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_config(path, cfg: dict) -> Path:
    return atomic_write_text(path, yaml.safe_dump(cfg, sort_keys=True))


def read_config(run_dir) -> dict:
    p = Path(run_dir) / "config.yaml"
    if not p.is_file():
        raise InputError(f"{run_dir} is not a fisherview run folder (no config.yaml)")
    try:
        cfg = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise InputError(f"{p} is not valid YAML: {exc}") from None
    if not isinstance(cfg, dict):
        raise InputError(f"{p} does not hold a configuration mapping")
    return cfg


def prepare_run_dir(out, cfg: dict, overwrite: bool = False) -> str:
    """Make ``out`` ready for a run of ``cfg``.

    Returns ``"new"`` (empty or created), ``"same"`` (an existing run of the same
    configuration: resume or reuse it). An existing folder of another run is refused
    unless ``overwrite``; an unwritable place is an InputError.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"output path {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        cfg_path = out / "config.yaml"
        if cfg_path.is_file():
            try:
                old = yaml.safe_load(cfg_path.read_text(encoding="utf-8"))
            except yaml.YAMLError:
                old = None
            if old == cfg:
                return "same"
        if not overwrite:
            raise InputError(f"output folder {out} already holds another run; use --overwrite or another --out")
        for child in out.iterdir():
            if child.is_file():
                child.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise InputError(f"cannot write to output folder {out}: {exc.strerror or exc}") from None
    return "new"
