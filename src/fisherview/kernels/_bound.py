"""Cramér-Rao bounds from the 6 unique entries of a cell's 3 x 3 information matrix
(paper eq. 13-14).

Criterion 0 "E" = 1/sqrt(λ_min) (the paper), 1 "diag" = sqrt(max diag F⁻¹) (the authors'
code), 2 "A" = sqrt(trace F⁻¹), 3 "D" = det(F)^(-1/6); clamped to ``sigma_max``
(non-positive or non-finite values count as ``sigma_max``). Oracle: NumPy's eigenvalues
and inverse in ``tests/reference.py:bound``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ._types import JIT as _JIT

# λ_min of a symmetric 3x3 matrix by the trigonometric formula needs cos(π/3 - acos(r)/3);
# as G(sqrt((1 - r)/2)) with G(u) = cos(π/3 - (2/3) asin u), which is analytic on [0, 1],
# it is one square root and a degree-18 polynomial (no libm call, short dependency chain),
# within 3e-15 of the libm composition (tests compare them).
def _eig_series(deg=18):
    """Power-basis coefficients in u of G(u) = cos(π/3 - (2/3) asin u) on [0, 1]."""
    from numpy.polynomial import Chebyshev, Polynomial
    g = lambda u: np.cos(np.pi / 3 - (2.0 / 3.0) * np.arcsin(np.clip(u, 0.0, 1.0)))  # noqa: E731
    ch = Chebyshev.interpolate(g, deg, domain=[0.0, 1.0])
    return tuple(float(c) for c in ch.convert(kind=Polynomial, domain=[0.0, 1.0], window=[0.0, 1.0]).coef)


#: _eig_series() as fitted once (literal, so results do not depend on the NumPy version)
_G = (0.5000000000000014, 0.5773502691890748, -0.11111111106537531,
      0.053458356625799536, -0.03292177828684379, 0.022867890383604622,
      -0.017067072212667924, 0.013348561564366954, -0.010740179635353054,
      0.008676163978969652, -0.006744197079617727, 0.004702834283785993,
      -0.0026305551199536583, 0.0009229752774301335, 4.410978994871417e-05,
      -0.00028998287100540944, 0.00018175024735300152, -5.5062143426192414e-05,
      7.027073910361842e-06)


@nb.njit(inline="always", **_JIT)
def _g_of_r(r):
    """cos(π/3 - acos(r)/3) for r in [-1, 1], as G(sqrt((1 - r)/2)) (acos r = 2 asin u)."""
    g0, g1, g2, g3, g4, g5, g6, g7, g8, g9, g10, g11, g12, g13, g14, g15, g16, g17, g18 = _G
    u = math.sqrt(0.5 * (1.0 - r))
    u2 = u * u
    u4 = u2 * u2
    u8 = u4 * u4
    u16 = u8 * u8
    e0 = (g0 + g1 * u) + (g2 + g3 * u) * u2
    e1 = (g4 + g5 * u) + (g6 + g7 * u) * u2
    e2 = (g8 + g9 * u) + (g10 + g11 * u) * u2
    e3 = (g12 + g13 * u) + (g14 + g15 * u) * u2
    return ((e0 + e1 * u4) + (e2 + e3 * u4) * u8) + ((g16 + g17 * u) + g18 * u2) * u16


@nb.njit(inline="always", **_JIT)
def bound_from_info(a, b, c, d, e, f, crit, smax):
    """Cramér-Rao bound (metres) of the symmetric matrix [[a b c][b d e][c e f]]."""
    if crit == 0:
        # λ_min <= 3 det / (sum of principal 2x2 minors): when that is below 1/smax²
        # the bound is clamped and no eigenvalue is needed
        c00 = d * f - e * e
        c11 = a * f - c * c
        c22 = a * d - b * b
        det = a * c00 + b * (c * e - b * f) + c * (b * e - c * d)
        if not (3.0 * det * smax * smax >= c00 + c11 + c22):
            return smax
        q = (a + d + f) / 3.0
        p1 = b * b + c * c + e * e
        aq = a - q
        dq = d - q
        fq = f - q
        p2 = aq * aq + dq * dq + fq * fq + 2.0 * p1
        if p2 <= 0.0:
            lam = q
        else:
            p = math.sqrt(p2 / 6.0)
            ip = 1.0 / p
            # det((A - qI)/p) / 2
            r = 0.5 * ip * ip * ip * (aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c))
            # λ_min = q + 2 p cos(acos(r)/3 + 2π/3) = q - 2 p cos(π/3 - acos(r)/3)
            lam = q - 2.0 * p * _g_of_r(min(max(r, -1.0), 1.0))
        if not (lam > 0.0):
            return smax
        val = 1.0 / math.sqrt(lam)
    else:
        c00 = d * f - e * e
        c11 = a * f - c * c
        c22 = a * d - b * b
        det = a * c00 + b * (c * e - b * f) + c * (b * e - c * d)
        if not (det > 0.0):
            return smax
        if crit == 1:
            val = math.sqrt(max(c00, max(c11, c22)) / det)
        elif crit == 2:
            val = math.sqrt((c00 + c11 + c22) / det)
        else:
            val = det ** (-1.0 / 6.0)
    if not (val < smax):
        return smax
    return val


@nb.njit(inline="always", **_JIT)
def bound_e_select(a, b, c, d, e, f, smax):
    """:func:`bound_from_info` ``(a, ..., f, 0, smax)`` (the E bound) with every branch turned
    into a select: the same operations in the same order, so the same bits (tested),
    and a loop over it vectorises. A clamped or singular matrix computes the eigenvalue
    anyway and discards it. Kept beside its twin: a change to one is a change to both."""
    c00 = d * f - e * e
    c11 = a * f - c * c
    c22 = a * d - b * b
    det = a * c00 + b * (c * e - b * f) + c * (b * e - c * d)
    q = (a + d + f) / 3.0
    p1 = b * b + c * c + e * e
    aq = a - q
    dq = d - q
    fq = f - q
    p2 = aq * aq + dq * dq + fq * fq + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    ip = 1.0 / p
    r = 0.5 * ip * ip * ip * (aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c))
    lam = q - 2.0 * p * _g_of_r(min(max(r, -1.0), 1.0))
    lam = q if p2 <= 0.0 else lam
    val = 1.0 / math.sqrt(lam)
    ok = (3.0 * det * smax * smax >= c00 + c11 + c22) and (lam > 0.0) and (val < smax)
    return val if ok else smax
