"""Building the :class:`~fisherview.kernels.Scene` bundle from a terrain's arrays."""

from __future__ import annotations

import numpy as np

from ._footprint import build_roi_elevation_blocks
from ._horizons import build_occlusion_tables, horizon_tables
from ._types import Scene


def roi_window(roi_mask: np.ndarray) -> tuple[int, int, int, int]:
    """(wj0, wi0, wny, wnx): the grid rows/columns of the ROI's bounding box."""
    jj, ii = np.nonzero(roi_mask)
    if len(jj) == 0:
        raise ValueError("the ROI mask is empty")
    return int(jj.min()), int(ii.min()), int(jj.max() + 1 - jj.min()), int(ii.max() + 1 - ii.min())


def build_scene(elevation: np.ndarray, normals: np.ndarray, roi_mask: np.ndarray, area: np.ndarray,
                resolution: float, feature_weight: np.ndarray | None = None) -> Scene:
    """All read-only tables of the kernels.

    ``elevation`` (ny, nx) m (NaN = no data), ``normals`` (ny, nx, 3) unit vectors,
    ``roi_mask`` (ny, nx) bool, ``area`` (ny, nx) surface area per cell, m²,
    ``resolution`` the cell size, m, ``feature_weight`` (ny, nx) positive or None (1).
    """
    elev = np.ascontiguousarray(elevation, dtype=np.float64)
    roi = np.ascontiguousarray(roi_mask, dtype=np.bool_)
    wj0, wi0, wny, wnx = roi_window(roi)
    roi_w = np.ascontiguousarray(roi[wj0:wj0 + wny, wi0:wi0 + wnx])
    area_w = np.ascontiguousarray(np.where(roi_w, area[wj0:wj0 + wny, wi0:wi0 + wnx], 0.0))
    if feature_weight is None:
        fw_w = np.ones((wny, wnx))
    else:
        fw_w = np.ascontiguousarray(np.where(roi_w, feature_weight[wj0:wj0 + wny, wi0:wi0 + wnx], 1.0),
                                    dtype=np.float64)
    # planar (3, ny, nx): the row pass reads one component of a row at a time (SIMD)
    nrm = np.ascontiguousarray(np.moveaxis(np.nan_to_num(normals, nan=0.0), -1, 0), dtype=np.float64)
    mip, mip_off, mip_shape = build_occlusion_tables(elev)
    win = np.array([wj0, wi0, wny, wnx], dtype=np.int64)
    hnear, hfar, far_m = horizon_tables(elev, roi, win, mip, mip_off, mip_shape, float(resolution))
    zblo, zbhi = build_roi_elevation_blocks(elev[wj0:wj0 + wny, wi0:wi0 + wnx], roi_w)
    return Scene(elev, nrm, roi_w, area_w, fw_w, zblo, zbhi, mip, mip_off, mip_shape, hnear, hfar, float(far_m),
                 wj0, wi0, wny, wnx, float(area_w.sum()))
