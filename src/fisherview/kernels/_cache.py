"""Numba's on-disk cache across the package's kernel modules.

Numba keys a cached kernel on its own source file only, but compiles the kernels it calls
into it: a kernel of ``_map.py`` that calls a helper of ``_walk.py``, or one of
``planners/active.py`` that calls ``vehicle.sample_segment``, would keep stale machine code
after the helper's file changes. So the package keeps one hash of every source that
defines Numba kernels (a ``.py`` file under the package mentioning ``njit``, in any
sub-package) and drops every cached kernel of the package when it changes (at import of
:mod:`fisherview.kernels`, which every kernel module imports first, before any kernel
loads its cache). Files without kernels (the CLI, the jobs) can change freely.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent


def kernel_sources(root: Path = PACKAGE) -> list[Path]:
    """The ``.py`` files under ``root`` (recursively) that define Numba kernels, in path order."""
    return [p for p in sorted(root.rglob("*.py")) if "__pycache__" not in p.parts and b"njit" in p.read_bytes()]


def sources_hash(root: Path = PACKAGE) -> str:
    """SHA-256 of :func:`kernel_sources`, with their paths relative to ``root``."""
    h = hashlib.sha256()
    for p in kernel_sources(root):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def invalidate_stale_cache(root: Path = PACKAGE) -> bool:
    """Remove the cached kernels of every ``__pycache__`` under ``root`` when the kernel
    sources changed since they were compiled; True when something was removed. Never
    fails the import (a read-only install simply keeps what it has)."""
    cache = root / "__pycache__"
    stamp = cache / "kernels-sources.sha256"
    try:
        want = sources_hash(root)
        if stamp.is_file() and stamp.read_text().strip() == want:
            return False
        removed = False
        for d in root.rglob("__pycache__"):
            for p in list(d.glob("*.nbi")) + list(d.glob("*.nbc")):
                p.unlink(missing_ok=True)
                removed = True
        cache.mkdir(exist_ok=True)
        stamp.write_text(want + "\n")
        return removed
    except OSError:
        return False
