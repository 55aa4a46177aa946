"""Slow, obvious reference implementation of the information map: the oracle.

Written straight from the paper (eq. 2, 8-13) and the definitions in
``fisherview.kernels``' module docstrings (_walk, _los, _bound), one cell and one view at a time, with no
footprint pruning and no skipping in the line-of-sight test.
"""

from __future__ import annotations

import math

import numpy as np


def bilinear(elev, fx, fy):
    ny, nx = elev.shape
    pi, pj = math.floor(fx), math.floor(fy)
    if pi < 0 or pj < 0 or pi >= nx - 1 or pj >= ny - 1:
        return math.nan
    tx, ty = fx - pi, fy - pj
    return ((1 - tx) * (1 - ty) * elev[pj, pi] + tx * (1 - ty) * elev[pj, pi + 1]
            + (1 - tx) * ty * elev[pj + 1, pi] + tx * ty * elev[pj + 1, pi + 1])


def line_of_sight_clear(terrain, L, P):
    res = terrain.resolution
    dxh, dyh = P[0] - L[0], P[1] - L[1]
    dist = math.sqrt(dxh * dxh + dyh * dyh)
    if dist < 1e-9:
        return True
    step = 0.5 * res
    fx0 = (L[0] - terrain.x0) / res - 0.5
    fy0 = (L[1] - terrain.y0) / res - 0.5
    kz = (P[2] - L[2]) / dist       # rise per horizontal metre
    ax, ay = dxh / dist / res, dyh / dist / res
    k = 2
    while k * step < dist:
        s = k * step
        z = L[2] + kz * s
        h = bilinear(terrain.elevation, fx0 + ax * s, fy0 + ay * s)
        if z < h:
            return False
        k += 1
    return True


def observation(terrain, camera, view, j, i, sigma_k_deg=30.0, occlusion=True, max_range=None,
                density_range=None, feature_weight=None):
    """(w, F) of cell (j, i) in ``view``, or None when not observed. With ``density_range``
    (d_ref, m) w also carries the feature-density factor min(1, (d_ref / d)²); with
    ``feature_weight`` (an array of the terrain's shape) the cell's weight."""
    L = np.array([terrain.centers_x[i], terrain.centers_y[j], terrain.elevation[j, i]])
    P = view.position
    R = view.world_from_camera
    d = L - P
    c = R.T @ d
    if not c[2] > 0:
        return None
    if abs(c[0]) > c[2] * camera.tan_half_h or abs(c[1]) > c[2] * camera.tan_half_v:
        return None
    n = np.linalg.norm(d)
    if max_range is not None and n > max_range:
        return None
    normal = terrain.normals[j, i]
    cosa = -(normal @ d) / n
    if not cosa > 0:
        return None
    if occlusion and not line_of_sight_clear(terrain, L, P):
        return None
    alpha = math.acos(min(cosa, 1.0))
    w = math.exp(-alpha ** 2 / (2 * math.radians(sigma_k_deg) ** 2))
    if density_range is not None:
        w *= min(1.0, (density_range / n) ** 2)
    if feature_weight is not None:
        w *= feature_weight[j, i]
    J = np.eye(3) / n - np.outer(d, d) / n ** 3          # eq. 11
    Sigma_inv = np.eye(3) / camera.sigma_bearing_rad ** 2
    return w, J.T @ Sigma_inv @ J                        # eq. 2


def bound(F, criterion="E", sigma_max=1.0):
    try:
        if criterion == "E":
            lam = np.linalg.eigvalsh(F)[0]
            v = 1 / math.sqrt(lam) if lam > 0 else math.inf
        else:
            if not np.linalg.det(F) > 0:
                return sigma_max
            Finv = np.linalg.inv(F)
            if criterion == "diag":
                v = math.sqrt(np.max(np.diag(Finv)))
            elif criterion == "A":
                v = math.sqrt(np.trace(Finv))
            else:
                v = np.linalg.det(F) ** (-1 / 6)
    except (np.linalg.LinAlgError, ValueError):
        return sigma_max
    return min(v, sigma_max) if np.isfinite(v) else sigma_max


def information(terrain, camera, views, **kw):
    """Accumulated F (ny, nx, 3, 3) and counts (ny, nx) over ROI cells (eq. 12)."""
    ny, nx = terrain.shape
    F = np.zeros((ny, nx, 3, 3))
    counts = np.zeros((ny, nx), dtype=int)
    for v in views:
        for j in range(ny):
            for i in range(nx):
                if not terrain.roi_mask[j, i]:
                    continue
                o = observation(terrain, camera, v, j, i, **kw)
                if o is not None:
                    F[j, i] += o[0] * o[1]
                    counts[j, i] += 1
    return F, counts


def bounds(terrain, F, criterion="E", sigma_max=1.0):
    out = np.full(terrain.shape, np.nan)
    for j, i in zip(*np.nonzero(terrain.roi_mask)):
        out[j, i] = bound(F[j, i], criterion, sigma_max)
    return out


def uncertainty(terrain, b):
    a = np.where(terrain.roi_mask, terrain.area, 0.0)
    return float(np.nansum(b * a) / a.sum())


def prior_information(terrain, sigma_v, sigma_h=0.0):
    """(ny, nx, 3, 3) the prior DEM's information per ROI cell: n nᵀ / σ_n² along the unit
    normal n, σ_n² = (σ_v n_z)² + σ_h² (1 - n_z²); zero outside the ROI."""
    ny, nx = terrain.shape
    F = np.zeros((ny, nx, 3, 3))
    for j in range(ny):
        for i in range(nx):
            n = terrain.normals[j, i]
            if not terrain.roi_mask[j, i] or not np.linalg.norm(n) > 0.5:
                continue
            var = (sigma_v * n[2]) ** 2 + sigma_h ** 2 * (1 - n[2] ** 2)
            F[j, i] = np.outer(n, n) / var
    return F


def assert_map_matches(imap, terrain, camera, base, cands, criterion, **kw):
    """``imap`` (``base`` added) against this module's slow model with the same options
    ``kw`` (see :func:`observation`): counts, information and bounds over the ROI, the
    gain of each of ``cands``, and the cached-observation path's gains."""
    import pytest
    F, counts = information(terrain, camera, base, **kw)
    roi = terrain.roi_mask
    np.testing.assert_array_equal(imap.counts(), counts)
    np.testing.assert_allclose(imap.information()[roi], F[roi], rtol=1e-9, atol=1e-12 * np.abs(F).max())
    b0 = bounds(terrain, F, criterion)
    np.testing.assert_allclose(imap.bounds()[roi], b0[roi], rtol=1e-9)
    u0 = uncertainty(terrain, b0)
    for c, g in zip(cands, imap.gains(cands)):
        F1, _ = information(terrain, camera, base + [c], **kw)
        assert g == pytest.approx(u0 - uncertainty(terrain, bounds(terrain, F1, criterion)), rel=1e-9, abs=1e-13)
    # the cached-observation path (next-best-view, tours) uses the same information
    obs = imap.observations(cands)
    np.testing.assert_allclose(imap.gains_observed(obs), imap.gains(cands), rtol=1e-12, atol=1e-15)
