"""Numba's on-disk cache across the kernel modules.

Numba keys a cached kernel on its own source file only: a kernel of ``_map.py`` that
inlines a helper of ``_walk.py`` would keep its stale machine code after ``_walk.py``
changes. So the package keeps one hash of all its sources and drops every cached kernel
of the package when it changes (at import, before any kernel loads its cache).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

HERE = Path(__file__).resolve().parent


def sources_hash(root: Path = HERE) -> str:
    """SHA-256 of the ``.py`` sources in ``root``, in name order."""
    h = hashlib.sha256()
    for p in sorted(root.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def invalidate_stale_cache(root: Path = HERE) -> bool:
    """Remove the package's cached kernels when its sources changed since they were
    compiled; True when something was removed. Never fails the import (a read-only
    install simply keeps what it has)."""
    cache = root / "__pycache__"
    stamp = cache / "kernels-sources.sha256"
    try:
        want = sources_hash(root)
        if stamp.is_file() and stamp.read_text().strip() == want:
            return False
        removed = False
        for p in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            p.unlink(missing_ok=True)
            removed = True
        cache.mkdir(exist_ok=True)
        stamp.write_text(want + "\n")
        return removed
    except OSError:
        return False
