"""Numba kernels of the fast evaluator (:mod:`.fast`): counter-based random numbers,
z-buffers, weighted triangulation, and the per-landmark observe / detect / match /
triangulate loop. The model they implement is documented in :mod:`.fast`."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import prange

_JIT = dict(cache=True, nogil=True, error_model="numpy")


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


@nb.njit(inline="always", **_JIT)
def _uniform(seed, a, b):
    """Uniform in (0, 1], a function of (seed, a, b) only."""
    h = _splitmix(np.uint64(seed) * np.uint64(0x100000001B3) ^ _splitmix(np.uint64(a) * np.uint64(0x9E3779B1)
                                                                          ^ np.uint64(b)))
    return ((h >> np.uint64(11)) + np.uint64(1)) * (1.0 / 9007199254740992.0)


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
def triangulate(P, R, idx, m, uv, sig, f, cx0, cy0, iters, max_reproj, min_tri_cos):
    """Triangulate one track: views ``idx[:m]`` with pixel observations ``uv[:m]`` of
    standard deviations ``sig[:m]`` (px): Gauss-Newton on the reprojection errors
    weighted by 1/sig² (the ML estimate). Observations whose residual exceeds
    ``max_reproj`` px are dropped (COLMAP's absolute threshold).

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
                wq = 1.0 / (sig[q] * sig[q])
                for r in range(3):
                    g[r] += wq * (ju[r] * ru + jv[r] * rv)
                    for c in range(3):
                        H[r, c] += wq * (ju[r] * ju[c] + jv[r] * jv[c])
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


# ---------------------------------------------------------------------- detection
#: salts of the counter-based streams (pixel noise uses the plain (seed, landmark, view))
_SALT_SCALE = 0x5CA1E
_SALT_MATCH = 0x3A7C4
_SALT_REP = 0x4E9E7


@nb.njit(parallel=True, **_JIT)
def landmark_log_threshold(seed, rho_landmarks):
    """log(u_l * rho_l) per landmark: landmark l (ground density ``rho_landmarks[l]``, per
    m²) is detected in a view while the view's detected-feature density rho(fp) (per m²)
    is at least u_l * rho_l, u_l uniform from (seed, l) -- its scale rank, the same in
    every view, so coarser views keep the larger-scale features of finer ones."""
    n = rho_landmarks.shape[0]
    out = np.empty(n)
    for l in prange(n):
        u = _uniform(np.uint64(seed) ^ np.uint64(_SALT_SCALE), l, 0)
        out[l] = math.log(u * rho_landmarks[l])
    return out


@nb.njit(inline="always", **_JIT)
def _interp(x, xs, ys):
    """Piecewise-linear interpolation of (xs, ys) at x, constant beyond the ends."""
    n = xs.shape[0]
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    i = 1
    while xs[i] < x:
        i += 1
    w = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
    return ys[i - 1] + w * (ys[i] - ys[i - 1])


@nb.njit(inline="always", **_JIT)
def _log_density(fp, lfp, lrho):
    """log ground density (per m²) of detected features at pixel footprint ``fp`` (m):
    the per-pixel rate interpolated in log-log, held constant beyond the measured
    footprints (so the ground density goes on as fp^-2)."""
    lf = math.log(fp)
    if lf <= lfp[0]:
        return lrho[0] - 2.0 * (lf - lfp[0])
    if lf >= lfp[-1]:
        return lrho[-1] - 2.0 * (lf - lfp[-1])
    return _interp(lf, lfp, lrho)


@nb.njit(parallel=True, **_JIT)
def view_feature_counts(depth, f, scale, lfp, lk):
    """Features the detector finds in each view (n,): over the z-buffer's ground pixels
    (each 1 / scale² image pixels), the per-pixel rate exp(lk) at footprint depth / f."""
    n, Hb, Wb = depth.shape
    out = np.zeros(n)
    w = 1.0 / (scale * scale)
    for k in prange(n):
        acc = 0.0
        for a in range(Hb):
            for b in range(Wb):
                d = depth[k, a, b]
                if d < np.inf and d > 0.0:
                    acc += math.exp(_interp(math.log(d / f), lfp, lk))
        out[k] = acc * w
    return out


@nb.njit(inline="always", **_JIT)
def _sv2(a, b, c, d):
    """Singular values (large, small) of the 2x2 matrix [[a, b], [c, d]]."""
    s = a * a + b * b + c * c + d * d
    det = abs(a * d - b * c)
    disc = math.sqrt(max(s * s - 4.0 * det * det, 0.0))
    big = math.sqrt(0.5 * (s + disc))
    small = det / big if big > 0.0 else 0.0
    return big, small


@nb.njit(inline="always", **_JIT)
def _match_prob(J, q, s, dirs, max_view_rad, log_max_scale):
    """Probability that observations q and s of a landmark match (see :mod:`.fast`)."""
    c = dirs[q, 0] * dirs[s, 0] + dirs[q, 1] * dirs[s, 1] + dirs[q, 2] * dirs[s, 2]
    ang = math.acos(min(max(c, -1.0), 1.0))
    if ang >= max_view_rad:
        return 0.0
    pv = 1.0 - (ang / max_view_rad) ** 2
    # local affine map between the two image patches: A = J_s J_q^-1
    a, b, cc, d = J[q, 0], J[q, 1], J[q, 2], J[q, 3]
    det = a * d - b * cc
    if abs(det) < 1e-300:
        return 0.0
    i00, i01, i10, i11 = d / det, -b / det, -cc / det, a / det
    e, f_, g, h = J[s, 0], J[s, 1], J[s, 2], J[s, 3]
    big, small = _sv2(e * i00 + f_ * i10, e * i01 + f_ * i11, g * i00 + h * i10, g * i01 + h * i11)
    if small <= 0.0:
        return 0.0
    lr = math.log(max(big, 1.0 / small))
    if lr >= log_max_scale:
        return 0.0
    return pv * (1.0 - (lr / log_max_scale) ** 2)


@nb.njit(inline="always", **_JIT)
def _matches(J, dirs, idx, q, s, l, seed, max_view_rad, log_max_scale):
    """Whether observations q < s of landmark l match: a draw against their probability."""
    p = _match_prob(J, q, s, dirs, max_view_rad, log_max_scale)
    if p <= 0.0:
        return False
    key = idx[q] * 4294967296 + idx[s]
    return _uniform(np.uint64(seed) ^ np.uint64(_SALT_MATCH), l, key) <= p


# ---------------------------------------------------------------------- the judge
@nb.njit(parallel=True, **_JIT)
def reconstruct_landmarks(LM, NRM, T1, T2, TLOG, lfp, lrho, logc, rep, P, R, n_views, depth, f, W, H, scale,
                          sigma_px, seed, cos_inc, fp_min, noise_growth, max_view_rad, log_max_scale, min_tri_cos,
                          max_reproj, tol_abs, tol_rel, n_chunks):
    """Observe, detect, match and triangulate every landmark with the first ``n_views``
    views (the model of :mod:`.fast`).

    Returns (X (N, 3) NaN where not reconstructed, n_obs (N,) visible observations,
    n_track (N,) observations in the landmark's track, pair (N, 2) the two views of a
    two-view track, -1 otherwise)."""
    N = LM.shape[0]
    out = np.full((N, 3), np.nan)
    nobs = np.zeros(N, dtype=np.int64)
    ntrack = np.zeros(N, dtype=np.int64)
    pair = np.full((N, 2), -1, dtype=np.int64)
    Hb, Wb = depth.shape[1], depth.shape[2]
    per = (N + n_chunks - 1) // n_chunks
    cx0 = W / 2.0
    cy0 = H / 2.0
    for t in prange(n_chunks):
        idx = np.empty(n_views, dtype=np.int64)
        uv = np.empty((n_views, 2))
        sig = np.empty(n_views)
        dirs = np.empty((n_views, 3))
        J = np.empty((n_views, 4))
        deg = np.empty(n_views, dtype=np.int64)
        tidx = np.empty(n_views, dtype=np.int64)
        tuv = np.empty((n_views, 2))
        tsig = np.empty(n_views)
        for l in range(t * per, min((t + 1) * per, N)):
            lx, ly, lz = LM[l, 0], LM[l, 1], LM[l, 2]
            m = 0
            nvis = 0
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
                nvis += 1
                # image Jacobian of the ground tangent plane (px per m): its smaller
                # singular value is one over the pixel's longer ground footprint
                ja = 0.0
                jb = 0.0
                jc = 0.0
                jd = 0.0
                for r in range(3):
                    ju = f / c2 * (R[k, r, 0] - c0 / c2 * R[k, r, 2])
                    jv = f / c2 * (R[k, r, 1] - c1 / c2 * R[k, r, 2])
                    ja += ju * T1[l, r]
                    jb += ju * T2[l, r]
                    jc += jv * T1[l, r]
                    jd += jv * T2[l, r]
                big, small = _sv2(ja, jb, jc, jd)
                lr = (_log_density(max(1.0 / small, fp_min), lfp, lrho) + logc[k] - math.log(rep)
                      if small > 0 else -1e300)
                if lr < TLOG[l] or (rep < 1.0 and _uniform(np.uint64(seed) ^ np.uint64(_SALT_REP), l, k) > rep):
                    continue  # not detected: finer than the view keeps, or not re-detected in it
                g1, g2 = _gauss_pair(seed, l, k)
                s = sigma_px * ci ** (-noise_growth)
                idx[m] = k
                uv[m, 0] = u + s * g1
                uv[m, 1] = v + s * g2
                sig[m] = s
                dirs[m, 0], dirs[m, 1], dirs[m, 2] = -dx / d, -dy / d, -dz / d
                J[m, 0], J[m, 1], J[m, 2], J[m, 3] = ja, jb, jc, jd
                m += 1
            nobs[l] = nvis
            if m < 2:
                continue
            # pairwise matches (a counter-based draw per landmark and view pair)
            for q in range(m):
                deg[q] = 0
            for q in range(m):
                for s2 in range(q + 1, m):
                    if _matches(J, dirs, idx, q, s2, l, seed, max_view_rad, log_max_scale):
                        deg[q] += 1
                        deg[s2] += 1
            # the track: the observation with the most matches (first on ties) and the
            # observations it matches -- no chaining through other observations
            best, best_n = -1, 0
            for q in range(m):
                if deg[q] > best_n:
                    best_n = deg[q]
                    best = q
            if best_n < 1:
                continue
            mt = 0
            for q in range(m):
                if q == best or _matches(J, dirs, idx, min(q, best), max(q, best), l, seed, max_view_rad,
                                         log_max_scale):
                    tidx[mt] = idx[q]
                    tuv[mt, 0] = uv[q, 0]
                    tuv[mt, 1] = uv[q, 1]
                    tsig[mt] = sig[q]
                    mt += 1
            ntrack[l] = mt
            if mt == 2:
                pair[l, 0], pair[l, 1] = tidx[0], tidx[1]
            ok, X, Y, Z, nu = triangulate(P, R, tidx, mt, tuv, tsig, f, cx0, cy0, 8, max_reproj, min_tri_cos)
            if ok:
                out[l, 0] = X
                out[l, 1] = Y
                out[l, 2] = Z
    return out, nobs, ntrack, pair
