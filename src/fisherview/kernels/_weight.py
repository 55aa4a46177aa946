"""The incidence weight exp(-α² / (2 σ_k²)) as a polynomial in cos α (paper eq. 10).

Fitted per map and used only when it is within 1e-12 of the exact weight (tests compare
it with acos/exp); otherwise the kernels keep acos/exp.
"""

from __future__ import annotations

import numpy as np

from ._types import W_DEG

def weight_series(sigma_k_rad: float, tol: float = 1e-12):
    """Power-basis coefficients a_0..a_W_DEG in c = cos α of a polynomial equal to the
    incidence weight w(c) = exp(-α² / (2 σ_k²)) on c in [0, 1] to ``tol`` (relative), as
    :func:`~fisherview.kernels.observe_row` evaluates it; None when no such polynomial of degree W_DEG exists.

    w is analytic in c on [0, 1] (α² is an even function of α, so a function of
    cos α, singular only at c = -1), so its Chebyshev interpolant converges fast and its
    power-basis coefficients stay small (their sum is about 1, so Estrin's scheme is
    stable); it replaces two libm calls per cell by arithmetic the compiler vectorises.
    Narrow σ_k (below about 24°, tiny weights at grazing angles) fail the check and
    keep acos/exp.
    """
    from numpy.polynomial import Chebyshev, Polynomial

    def exact(c):
        return np.exp(-np.arccos(np.clip(c, -1.0, 1.0)) ** 2 / (2.0 * sigma_k_rad ** 2))

    cheb = Chebyshev.interpolate(exact, W_DEG, domain=[0.0, 1.0])
    coef = cheb.convert(kind=Polynomial, domain=[0.0, 1.0], window=[0.0, 1.0]).coef
    coef = np.concatenate([coef, np.zeros(W_DEG + 1 - len(coef))])
    c = np.concatenate([np.linspace(0.0, 1.0, 20001), np.cos(np.linspace(0.0, np.pi / 2, 20001)), [1.0, 0.0]])
    want = exact(c)
    got = _estrin_np(coef, c)
    with np.errstate(all="ignore"):
        err = np.abs(got - want) / want
    if not np.all(np.isfinite(got)) or not (np.max(err) <= tol):
        return None
    return coef


def _estrin_np(a, c):
    """Degree-16 polynomial by Estrin's scheme, in :func:`~fisherview.kernels.observe_row`'s operation order."""
    c2 = c * c
    c4 = c2 * c2
    c8 = c4 * c4
    c16 = c8 * c8
    e = [a[2 * q] + a[2 * q + 1] * c for q in range(8)]
    f = [e[2 * q] + e[2 * q + 1] * c2 for q in range(4)]
    g = [f[0] + f[1] * c4, f[2] + f[3] * c4]
    return (g[0] + g[1] * c8) + a[16] * c16

