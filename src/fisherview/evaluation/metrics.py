"""Precision and completeness (paper eq. 20-21) on a 2.5D grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ReconstructionMetrics:
    """Scores at one error threshold ``e_max`` (metres)."""

    e_max: float
    precision: float      # #(e < e_max) / #(cells reconstructed)
    completeness: float   # #(e < e_max) / #(ROI cells)
    fscore: float
    n_reconstructed: int
    n_roi: int


def metrics_from_errors(errors: np.ndarray, roi: np.ndarray, e_max: float = 1.0) -> ReconstructionMetrics:
    """``errors``: (ny, nx) |z_rec - z_gt| in metres, NaN where nothing was reconstructed."""
    roi = np.asarray(roi, dtype=bool)
    e = np.where(roi, errors, np.nan)
    rec = np.isfinite(e)
    good = rec & (e < e_max)
    n_rec, n_roi, n_good = int(rec.sum()), int(roi.sum()), int(good.sum())
    p = n_good / n_rec if n_rec else 0.0
    c = n_good / n_roi if n_roi else 0.0
    f = 2 * p * c / (p + c) if p + c > 0 else 0.0
    return ReconstructionMetrics(float(e_max), p, c, f, n_rec, n_roi)
