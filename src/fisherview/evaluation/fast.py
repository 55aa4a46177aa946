"""Fast triangulation simulator: what a photogrammetry pipeline would reconstruct.

A judge, not a copy of the planner's model: its code shares nothing with
``fisherview.kernels``. It models a real camera and pipeline:

* **Landmarks** on the true surface (an evaluation grid, default 1 m), several per cell
  at seeded random positions.
* **Visibility**: the landmark projects inside the image, is in front, faces the camera
  within ``max_incidence_deg`` and is not hidden: each view renders a z-buffer of the
  terrain mesh (software rasteriser, 1/4 of the image resolution by default) and the
  landmark's depth must be within ``depth_tolerance`` of it.
* **Noise**: each pixel coordinate gets Gaussian noise of the camera's ``sigma_px``,
  from a counter-based generator keyed on (seed, landmark, view): the same for every
  thread count and every prefix of the views.
* **Matching**: two observations of a landmark match when their viewing directions differ
  by less than ``max_view_angle_deg`` (default 30°: SIFT-like descriptors survive about
  that much viewpoint change) and their distances by less than ``max_scale_ratio``
  (default 2: scale-space detectors match across about one octave). A track is the
  largest connected set of matching observations.
* **Triangulation**: tracks of >= 2 views; linear least squares on the bearings, then
  Gauss-Newton on the reprojection error (the ML estimate for pixel noise);
  observations over ``max_reprojection_px`` dropped (COLMAP's 4 px); rejected when the
  largest triangulation angle is below ``min_triangulation_deg`` (COLMAP's 1.5°).
* **Surface**: the Delaunay mesh of the reconstructed points (triangles longer than
  max(``max_edge_m``, 2.5 cells) dropped) rasterised at the evaluation cell centres; e = |z_rec - z_gt|,
  NaN where there is no surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, asdict

import numba as nb
import numpy as np
from numba import prange

from ..camera import Camera
from ..errors import InputError
from ..terrain import Terrain
from .metrics import metrics_from_errors
from .surface import rasterize_points

_JIT = dict(cache=True, nogil=True, error_model="numpy")


@dataclass(frozen=True)
class FastEvaluatorConfig:
    """Parameters of the fast evaluator (module docstring explains each)."""

    landmarks_per_cell: int = 2
    max_incidence_deg: float = 75.0
    max_view_angle_deg: float = 30.0
    max_scale_ratio: float = 2.0
    min_triangulation_deg: float = 1.5
    max_reprojection_px: float = 4.0
    depth_buffer_scale: float = 0.25
    depth_tolerance_m: float = 0.5
    depth_tolerance_rel: float = 0.01
    max_edge_m: float = 4.0
    seed: int = 0

    def __post_init__(self):
        if self.landmarks_per_cell < 1:
            raise InputError("landmarks_per_cell must be at least 1")
        if not (0 < self.max_incidence_deg <= 90):
            raise InputError("max_incidence_deg must be in (0, 90]")
        if not (0 < self.depth_buffer_scale <= 1):
            raise InputError("depth_buffer_scale must be in (0, 1]")
        if self.max_scale_ratio < 1:
            raise InputError("max_scale_ratio must be >= 1")

    def to_dict(self):
        return asdict(self)


# ---------------------------------------------------------------------- random numbers
@nb.njit(inline="always", **_JIT)
def _splitmix(x):
    x = (x + np.uint64(0x9E3779B97F4A7C15))
    z = x
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@nb.njit(inline="always", **_JIT)
def _gauss_pair(seed, a, b):
    h = _splitmix(np.uint64(seed) * np.uint64(0x100000001B3) ^ _splitmix(np.uint64(a) * np.uint64(0x9E3779B1)
                                                                           ^ np.uint64(b)))
    h2 = _splitmix(h)
    u1 = ((h >> np.uint64(11)) + np.uint64(1)) * (1.0 / 9007199254740993.0)
    u2 = (h2 >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


# ---------------------------------------------------------------------- z-buffers
@nb.njit(parallel=True, **_JIT)
def render_depth(elev, x0, y0, res, P, R, f, W, H, scale, zlo, zhi):
    """Depth (optical-axis distance, m) z-buffers, shape (n, Hb, Wb), float32, of the
    terrain mesh (two triangles per patch between cell centres) seen from each view."""
    n = P.shape[0]
    ny, nx = elev.shape
    Wb = int(math.ceil(W * scale))
    Hb = int(math.ceil(H * scale))
    fb = f * scale
    out = np.full((n, Hb, Wb), np.inf, dtype=np.float32)
    thx = W / 2.0 / f
    thy = H / 2.0 / f
    for k in prange(n):
        px, py, pz = P[k, 0], P[k, 1], P[k, 2]
        Rk = R[k]
        # xy box of the frustum between the lowest and highest terrain
        xmin, xmax, ymin, ymax = np.inf, -np.inf, np.inf, -np.inf
        whole = False
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                dx = Rk[0, 0] * sx * thx + Rk[0, 1] * sy * thy + Rk[0, 2]
                dy = Rk[1, 0] * sx * thx + Rk[1, 1] * sy * thy + Rk[1, 2]
                dz = Rk[2, 0] * sx * thx + Rk[2, 1] * sy * thy + Rk[2, 2]
                if dz > -1e-9:
                    whole = True
                    continue
                for zz in (zlo, min(zhi, pz)):
                    t = max((zz - pz) / dz, 0.0)
                    xmin = min(xmin, px + t * dx)
                    xmax = max(xmax, px + t * dx)
                    ymin = min(ymin, py + t * dy)
                    ymax = max(ymax, py + t * dy)
        if whole or pz < zlo:
            i0, i1, j0, j1 = 0, nx - 1, 0, ny - 1
        else:
            i0 = max(int(math.floor((xmin - x0) / res - 0.5)) - 1, 0)
            i1 = min(int(math.ceil((xmax - x0) / res - 0.5)) + 1, nx - 1)
            j0 = max(int(math.floor((ymin - y0) / res - 0.5)) - 1, 0)
            j1 = min(int(math.ceil((ymax - y0) / res - 0.5)) + 1, ny - 1)
        if i1 <= i0 or j1 <= j0:
            continue
        mj = j1 - j0 + 1
        mi = i1 - i0 + 1
        U = np.empty((mj, mi))
        V = np.empty((mj, mi))
        Zc = np.empty((mj, mi))
        for a in range(mj):
            for b in range(mi):
                X = x0 + (i0 + b + 0.5) * res - px
                Y = y0 + (j0 + a + 0.5) * res - py
                Z = elev[j0 + a, i0 + b] - pz
                cx = Rk[0, 0] * X + Rk[1, 0] * Y + Rk[2, 0] * Z
                cy = Rk[0, 1] * X + Rk[1, 1] * Y + Rk[2, 1] * Z
                cz = Rk[0, 2] * X + Rk[1, 2] * Y + Rk[2, 2] * Z
                Zc[a, b] = cz
                if cz > 0.1:
                    U[a, b] = fb * cx / cz + Wb / 2.0
                    V[a, b] = fb * cy / cz + Hb / 2.0
                else:
                    U[a, b] = np.nan
                    V[a, b] = np.nan
        buf = out[k]
        for a in range(mj - 1):
            for b in range(mi - 1):
                for tri in range(2):
                    if tri == 0:
                        a1, b1, a2, b2, a3, b3 = a, b, a, b + 1, a + 1, b + 1
                    else:
                        a1, b1, a2, b2, a3, b3 = a, b, a + 1, b + 1, a + 1, b
                    u1, v1, z1 = U[a1, b1], V[a1, b1], Zc[a1, b1]
                    u2, v2, z2 = U[a2, b2], V[a2, b2], Zc[a2, b2]
                    u3, v3, z3 = U[a3, b3], V[a3, b3], Zc[a3, b3]
                    if not (u1 == u1 and u2 == u2 and u3 == u3):
                        continue  # behind the camera, or NaN terrain
                    umin = max(int(math.floor(min(u1, min(u2, u3)))), 0)
                    umax = min(int(math.ceil(max(u1, max(u2, u3)))), Wb - 1)
                    vmin = max(int(math.floor(min(v1, min(v2, v3)))), 0)
                    vmax = min(int(math.ceil(max(v1, max(v2, v3)))), Hb - 1)
                    if umax < umin or vmax < vmin:
                        continue
                    area = (u2 - u1) * (v3 - v1) - (u3 - u1) * (v2 - v1)
                    if abs(area) < 1e-12:
                        continue
                    iz1, iz2, iz3 = 1.0 / z1, 1.0 / z2, 1.0 / z3
                    for vv in range(vmin, vmax + 1):
                        yc = vv + 0.5
                        for uu in range(umin, umax + 1):
                            xc = uu + 0.5
                            w1 = ((u2 - xc) * (v3 - yc) - (u3 - xc) * (v2 - yc)) / area
                            w2 = ((u3 - xc) * (v1 - yc) - (u1 - xc) * (v3 - yc)) / area
                            w3 = 1.0 - w1 - w2
                            if w1 < -1e-9 or w2 < -1e-9 or w3 < -1e-9:
                                continue
                            d = 1.0 / (w1 * iz1 + w2 * iz2 + w3 * iz3)
                            if d < buf[vv, uu]:
                                buf[vv, uu] = d
    return out


# ---------------------------------------------------------------------- triangulation
@nb.njit(inline="always", **_JIT)
def _solve3(A, b):
    """Solve a 3x3 system by Cramer's rule; (nan, ...) when singular."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if abs(det) < 1e-300:
        return np.nan, np.nan, np.nan
    inv = np.empty((3, 3))
    inv[0, 0] = c00
    inv[1, 0] = c01
    inv[2, 0] = c02
    inv[0, 1] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    inv[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    inv[2, 1] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    inv[0, 2] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    inv[1, 2] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    inv[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    x = (inv[0, 0] * b[0] + inv[0, 1] * b[1] + inv[0, 2] * b[2]) / det
    y = (inv[1, 0] * b[0] + inv[1, 1] * b[1] + inv[1, 2] * b[2]) / det
    z = (inv[2, 0] * b[0] + inv[2, 1] * b[1] + inv[2, 2] * b[2]) / det
    return x, y, z


@nb.njit(inline="always", **_JIT)
def _residual(P, R, k, X, Y, Z, f, cx0, cy0, u, v):
    """Camera coordinates of (X, Y, Z) in view k and its reprojection residual (px)."""
    dx, dy, dz = X - P[k, 0], Y - P[k, 1], Z - P[k, 2]
    c0 = R[k, 0, 0] * dx + R[k, 1, 0] * dy + R[k, 2, 0] * dz
    c1 = R[k, 0, 1] * dx + R[k, 1, 1] * dy + R[k, 2, 1] * dz
    c2 = R[k, 0, 2] * dx + R[k, 1, 2] * dy + R[k, 2, 2] * dz
    if c2 <= 1e-6:
        return c0, c1, c2, 0.0, 0.0
    return c0, c1, c2, f * c0 / c2 + cx0 - u, f * c1 / c2 + cy0 - v


@nb.njit(**_JIT)
def triangulate(P, R, idx, m, uv, f, cx0, cy0, iters, max_reproj, min_tri_cos):
    """Triangulate one track: views ``idx[:m]`` with pixel observations ``uv[:m]``.

    Returns (ok, X, Y, Z, n_used)."""
    A = np.zeros((3, 3))
    rhs = np.zeros(3)
    bw = np.empty((m, 3))
    for q in range(m):
        k = idx[q]
        bx = (uv[q, 0] - cx0) / f
        by = (uv[q, 1] - cy0) / f
        nrm = math.sqrt(bx * bx + by * by + 1.0)
        for r in range(3):
            bw[q, r] = (R[k, r, 0] * bx + R[k, r, 1] * by + R[k, r, 2]) / nrm
        for r in range(3):
            for c in range(3):
                v = (1.0 if r == c else 0.0) - bw[q, r] * bw[q, c]
                A[r, c] += v
                rhs[r] += v * P[k, c]
    # largest triangulation angle between rays
    cmin = 1.0
    for q in range(m):
        for s in range(q + 1, m):
            cmin = min(cmin, bw[q, 0] * bw[s, 0] + bw[q, 1] * bw[s, 1] + bw[q, 2] * bw[s, 2])
    if cmin > min_tri_cos:
        return False, 0.0, 0.0, 0.0, 0
    X, Y, Z = _solve3(A, rhs)
    if not (X == X):
        return False, 0.0, 0.0, 0.0, 0
    use = np.ones(m, dtype=np.bool_)
    for rnd in range(2):
        for _ in range(iters):
            H = np.zeros((3, 3))
            g = np.zeros(3)
            for q in range(m):
                if not use[q]:
                    continue
                k = idx[q]
                c0, c1, c2, ru, rv = _residual(P, R, k, X, Y, Z, f, cx0, cy0, uv[q, 0], uv[q, 1])
                if c2 <= 1e-6:
                    return False, 0.0, 0.0, 0.0, 0
                # d(u, v)/d(camera point) then through R^T
                ju = np.empty(3)
                jv = np.empty(3)
                for r in range(3):
                    ju[r] = f / c2 * (R[k, r, 0] - c0 / c2 * R[k, r, 2])
                    jv[r] = f / c2 * (R[k, r, 1] - c1 / c2 * R[k, r, 2])
                for r in range(3):
                    g[r] += ju[r] * ru + jv[r] * rv
                    for c in range(3):
                        H[r, c] += ju[r] * ju[c] + jv[r] * jv[c]
            sx, sy, sz = _solve3(H, g)
            if not (sx == sx):
                return False, 0.0, 0.0, 0.0, 0
            X -= sx
            Y -= sy
            Z -= sz
            if sx * sx + sy * sy + sz * sz < 1e-16:
                break
        # drop observations beyond the reprojection threshold, then refine once more
        n_used = 0
        dropped = False
        for q in range(m):
            if not use[q]:
                continue
            c0, c1, c2, ru, rv = _residual(P, R, idx[q], X, Y, Z, f, cx0, cy0, uv[q, 0], uv[q, 1])
            if c2 <= 1e-6:
                return False, 0.0, 0.0, 0.0, 0
            if ru * ru + rv * rv > max_reproj * max_reproj:
                use[q] = False
                dropped = True
            else:
                n_used += 1
        if n_used < 2:
            return False, 0.0, 0.0, 0.0, 0
        if not dropped:
            return True, X, Y, Z, n_used
    return True, X, Y, Z, n_used


@nb.njit(inline="always", **_JIT)
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@nb.njit(parallel=True, **_JIT)
def reconstruct_landmarks(LM, NRM, P, R, n_views, depth, f, W, H, scale, sigma_px, seed, cos_inc, cos_view,
                          max_scale, min_tri_cos, max_reproj, tol_abs, tol_rel, n_chunks):
    """Observe, match and triangulate every landmark with the first ``n_views`` views.

    Returns (X (N, 3) NaN where not reconstructed, n_obs (N,), n_track (N,))."""
    N = LM.shape[0]
    out = np.full((N, 3), np.nan)
    nobs = np.zeros(N, dtype=np.int64)
    ntrack = np.zeros(N, dtype=np.int64)
    Hb, Wb = depth.shape[1], depth.shape[2]
    per = (N + n_chunks - 1) // n_chunks
    cx0 = W / 2.0
    cy0 = H / 2.0
    for t in prange(n_chunks):
        idx = np.empty(n_views, dtype=np.int64)
        uv = np.empty((n_views, 2))
        dirs = np.empty((n_views, 3))
        dist = np.empty(n_views)
        parent = np.empty(n_views, dtype=np.int64)
        tidx = np.empty(n_views, dtype=np.int64)
        tuv = np.empty((n_views, 2))
        size = np.empty(n_views, dtype=np.int64)
        for l in range(t * per, min((t + 1) * per, N)):
            lx, ly, lz = LM[l, 0], LM[l, 1], LM[l, 2]
            m = 0
            for k in range(n_views):
                dx, dy, dz = lx - P[k, 0], ly - P[k, 1], lz - P[k, 2]
                c2 = R[k, 0, 2] * dx + R[k, 1, 2] * dy + R[k, 2, 2] * dz
                if c2 <= 0.0:
                    continue
                c0 = R[k, 0, 0] * dx + R[k, 1, 0] * dy + R[k, 2, 0] * dz
                u = f * c0 / c2 + cx0
                if u < 0.0 or u >= W:
                    continue
                c1 = R[k, 0, 1] * dx + R[k, 1, 1] * dy + R[k, 2, 1] * dz
                v = f * c1 / c2 + cy0
                if v < 0.0 or v >= H:
                    continue
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                ci = -(NRM[l, 0] * dx + NRM[l, 1] * dy + NRM[l, 2] * dz) / d
                if ci < cos_inc:
                    continue
                zb = depth[k, min(int(v * scale), Hb - 1), min(int(u * scale), Wb - 1)]
                if c2 > zb * (1.0 + tol_rel) + tol_abs:
                    continue
                g1, g2 = _gauss_pair(seed, l, k)
                idx[m] = k
                uv[m, 0] = u + sigma_px * g1
                uv[m, 1] = v + sigma_px * g2
                dirs[m, 0] = -dx / d
                dirs[m, 1] = -dy / d
                dirs[m, 2] = -dz / d
                dist[m] = d
                m += 1
            nobs[l] = m
            if m < 2:
                continue
            # matching graph: union-find over observation pairs that match
            for q in range(m):
                parent[q] = q
            for q in range(m):
                for s in range(q + 1, m):
                    c = dirs[q, 0] * dirs[s, 0] + dirs[q, 1] * dirs[s, 1] + dirs[q, 2] * dirs[s, 2]
                    if c < cos_view:
                        continue
                    ratio = dist[q] / dist[s]
                    if ratio > max_scale or ratio < 1.0 / max_scale:
                        continue
                    ra, rb = _find(parent, q), _find(parent, s)
                    if ra != rb:
                        parent[ra] = rb
            for q in range(m):
                size[q] = 0
            best, best_n = -1, 0
            for q in range(m):
                r = _find(parent, q)
                size[r] += 1
                if size[r] > best_n:
                    best_n = size[r]
                    best = r
            if best_n < 2:
                continue
            mt = 0
            for q in range(m):
                if _find(parent, q) == best:
                    tidx[mt] = idx[q]
                    tuv[mt, 0] = uv[q, 0]
                    tuv[mt, 1] = uv[q, 1]
                    mt += 1
            ntrack[l] = mt
            ok, X, Y, Z, nu = triangulate(P, R, tidx, mt, tuv, f, cx0, cy0, 8, max_reproj, min_tri_cos)
            if ok:
                out[l, 0] = X
                out[l, 1] = Y
                out[l, 2] = Z
    return out, nobs, ntrack


# ---------------------------------------------------------------------- the evaluator
class FastEvaluator:
    """Simulated photogrammetry on a ground-truth terrain.

    Parameters
    ----------
    truth : Terrain at the evaluation resolution (default use: 1 m), with its ROI
    camera : Camera (its ``sigma_px`` is the pixel noise)
    config : FastEvaluatorConfig
    """

    def __init__(self, truth: Terrain, camera: Camera, config: FastEvaluatorConfig | None = None):
        self.truth = truth
        self.camera = camera
        self.config = config or FastEvaluatorConfig()
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, 0xE7A1])
        jj, ii = np.nonzero(truth.roi_mask)
        k = cfg.landmarks_per_cell
        jj = np.repeat(jj, k)
        ii = np.repeat(ii, k)
        res = truth.resolution
        x = truth.x0 + (ii + rng.uniform(0, 1, ii.size)) * res
        y = truth.y0 + (jj + rng.uniform(0, 1, jj.size)) * res
        z = truth.height_at(x, y)
        keep = np.isfinite(z)
        self.landmarks = np.ascontiguousarray(np.column_stack([x, y, z])[keep])
        self.landmark_normals = np.ascontiguousarray(truth.normals[jj[keep], ii[keep]])
        self.landmark_cells = (jj[keep], ii[keep])
        self._depth = None
        self._depth_views = None

    def _render(self, P, R):
        key = (P.tobytes(), R.tobytes())
        if self._depth_views != key:
            t = self.truth
            cam = self.camera
            elev = np.ascontiguousarray(t.elevation)
            zlo, zhi = t.elevation_range
            self._depth = render_depth(elev, t.x0, t.y0, t.resolution, P, R, cam.focal_px, float(cam.width),
                                       float(cam.height), self.config.depth_buffer_scale, zlo, zhi)
            self._depth_views = key
        return self._depth

    def reconstruct(self, P: np.ndarray, R: np.ndarray, n_views: int | None = None):
        """Reconstructed landmark positions (N, 3) (NaN = not reconstructed) using the
        first ``n_views`` of the views (all by default)."""
        P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
        R = np.ascontiguousarray(R, dtype=np.float64).reshape(-1, 3, 3)
        n = len(P) if n_views is None else int(n_views)
        cfg = self.config
        cam = self.camera
        depth = self._render(P, R)
        X, nobs, ntrack = reconstruct_landmarks(
            self.landmarks, self.landmark_normals, P, R, n, depth, cam.focal_px, float(cam.width), float(cam.height),
            cfg.depth_buffer_scale, cam.sigma_px, cfg.seed, math.cos(math.radians(cfg.max_incidence_deg)),
            math.cos(math.radians(cfg.max_view_angle_deg)), cfg.max_scale_ratio,
            math.cos(math.radians(cfg.min_triangulation_deg)), cfg.max_reprojection_px, cfg.depth_tolerance_m,
            cfg.depth_tolerance_rel, max(1, nb.get_num_threads() * 8))
        return X, nobs, ntrack

    def error_map(self, X: np.ndarray) -> np.ndarray:
        """|z_surface - z_true| (m) at every ROI cell centre of the truth grid, where the
        surface is the Delaunay mesh of the reconstructed points (see
        :mod:`fisherview.evaluation.surface`); NaN where nothing was reconstructed."""
        t = self.truth
        # landmarks are ~resolution / sqrt(per cell) apart: keep the mesh closed at any grid
        max_edge = max(self.config.max_edge_m, 2.5 * t.resolution)
        z = rasterize_points(X, t.centers_x, t.centers_y, t.roi_mask, max_edge)
        return np.abs(z - t.elevation)

    def evaluate(self, P, R, n_views: int | None = None, e_max=(1.0,)):
        """Metrics at each ``e_max`` and the error map for the first ``n_views`` views."""
        X, nobs, ntrack = self.reconstruct(P, R, n_views)
        err = self.error_map(X)
        mets = [metrics_from_errors(err, self.truth.roi_mask, e) for e in e_max]
        return mets, err, X
