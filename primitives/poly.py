"""Batched polynomial helpers: evaluation, derivatives, roots via stacked companion matrices.

Coefficient arrays are in *ascending* powers along the last axis (``c[..., k]`` multiplies
``t**k``). Everything is vectorized over the leading axes so that thousands of edges are
handled by one ``np.linalg.eigvals`` call on an ``(M, d, d)`` stack instead of a Python loop
of ``np.roots``.
"""

from __future__ import annotations

from functools import cache
from math import comb

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

# A leading coefficient at most this fraction of the largest one counts as zero (the row's
# degree drops). Applied to polynomials in normalised time s = t / T in [0, 1], where all
# coefficients are comparable in size.
_DEGREE_TOL = 1e-12


def derivative(c: FloatArray, order: int = 1) -> FloatArray:
    """Coefficients (..., n) of the ``order``-th derivative, same length (zero-padded at the top)."""
    out = np.array(c, dtype=np.float64, copy=True)
    n = out.shape[-1]
    powers = np.arange(n, dtype=np.float64)
    for _ in range(order):
        out = np.concatenate([out[..., 1:] * powers[1:], np.zeros_like(out[..., :1])], axis=-1)
    return out


def polyval(c: FloatArray, t: FloatArray) -> FloatArray:
    """Evaluate polynomials c (..., n) at t (..., T) by Horner's rule -> (..., T).

    ``c[..., None, :]`` is broadcast against ``t``: leading axes of ``c`` and ``t`` must broadcast.
    """
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros(np.broadcast_shapes((*c.shape[:-1], 1), t.shape), dtype=np.float64)
    for k in range(c.shape[-1] - 1, -1, -1):
        out = out * t + c[..., k : k + 1]
    return out


def to_unit_time(c: FloatArray, T: FloatArray) -> FloatArray:
    """Coefficients in s = t / T: ``b_k = c_k T**k``. c (N, ..., n), T (N,) -> (N, ..., n)."""
    n = c.shape[-1]
    T_b = np.reshape(np.asarray(T, dtype=np.float64), (-1,) + (1,) * (c.ndim - 1))
    return c * T_b ** np.arange(n, dtype=np.float64)


def effective_degree(b: FloatArray, rel_tol: float = _DEGREE_TOL) -> npt.NDArray[np.int64]:
    """Degree (M,) of each row of b (M, n+1), ignoring leading coefficients below rel_tol * max|b|."""
    mag = np.abs(b)
    scale = mag.max(axis=1)
    nz = mag > (rel_tol * scale)[:, None]
    n = b.shape[1] - 1
    top = n - np.argmax(nz[:, ::-1], axis=1)
    return np.where(nz.any(axis=1), top, 0).astype(np.int64)


def _quadratic_real_parts(monic: FloatArray) -> FloatArray:
    """Real parts (M, 2) of the roots of s^2 + m1 s + m0 for monic = [m0, m1] (M, 2)."""
    m0, m1 = monic[:, 0], monic[:, 1]
    disc = m1 * m1 - 4.0 * m0
    half = 0.5 * np.sqrt(np.maximum(disc, 0.0))
    return np.stack([-0.5 * m1 - half, -0.5 * m1 + half], axis=1)


def _cubic_real_parts(monic: FloatArray) -> FloatArray:
    """Real parts (M, 3) of the roots of s^3 + m2 s^2 + m1 s + m0, monic = [m0, m1, m2] (M, 3).

    Depressed cubic y^3 + p y + r = 0 (s = y - m2/3): three real roots by the trigonometric
    form when the discriminant is <= 0, otherwise one real root by the cancellation-free
    Cardano form and the complex pair's common real part.
    """
    m0, m1, m2 = monic[:, 0], monic[:, 1], monic[:, 2]
    shift = m2 / 3.0
    p = m1 - m2 * shift
    r = m0 - m1 * shift + 2.0 * shift**3
    disc = (0.5 * r) ** 2 + (p / 3.0) ** 3
    out = np.empty((monic.shape[0], 3), dtype=np.float64)
    one = disc > 0
    big = np.cbrt(-0.5 * r[one] - np.copysign(np.sqrt(disc[one]), r[one]))
    safe = np.where(big == 0.0, 1.0, big)
    y1 = np.where(big == 0.0, 0.0, big - p[one] / (3.0 * safe))
    out[one] = np.stack([y1, -0.5 * y1, -0.5 * y1], axis=1)
    three = ~one
    pt = np.minimum(p[three], 0.0)
    amp = 2.0 * np.sqrt(-pt / 3.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        arg = np.where(amp > 0, 3.0 * r[three] / (pt * np.where(amp > 0, amp, 1.0)), 0.0)
    phi = np.arccos(np.clip(arg, -1.0, 1.0)) / 3.0
    k = np.arange(3) * (2.0 * np.pi / 3.0)
    out[three] = amp[:, None] * np.cos(phi[:, None] - k[None, :])
    return out - shift[:, None]


def root_real_parts(b: FloatArray) -> FloatArray:
    """Real parts (M, max(n, 1)) of all complex roots of each row of b (M, n+1), ascending powers.

    Rows of lower effective degree d have their d roots in the first d columns and zeros after.
    Rows are grouped by degree; each group's roots are the eigenvalues of its stacked companion
    matrices. Constant rows have no roots (all zeros returned).
    """
    M, n1 = b.shape
    n = n1 - 1
    out = np.zeros((M, max(n, 1)), dtype=np.float64)
    deg = effective_degree(b)
    for d in range(1, n + 1):
        rows = np.nonzero(deg == d)[0]
        if rows.size == 0:
            continue
        monic = b[rows, :d] / b[rows, d : d + 1]  # a_0 .. a_{d-1} of the monic polynomial
        if d == 1:
            out[rows, 0] = -monic[:, 0]
            continue
        if d == 2:
            out[rows, :2] = _quadratic_real_parts(monic)
            continue
        if d == 3:
            out[rows, :3] = _cubic_real_parts(monic)
            continue
        comp = np.zeros((rows.size, d, d), dtype=np.float64)
        comp[:, 0, :] = -monic[:, ::-1]
        comp[:, np.arange(1, d), np.arange(d - 1)] = 1.0
        out[rows, :d] = np.linalg.eigvals(comp).real
    return out


def max_abs_on_unit_interval(b: FloatArray) -> FloatArray:
    """Exact max over s in [0, 1] of |sum_k b[m, k] s^k| for each row of b (M, n) -> (M,).

    The maximum of a polynomial's magnitude on a closed interval is attained at an end point or
    at a real root of its derivative. Every root's real part, clipped into [0, 1], is a point of
    the interval, so evaluating there never overestimates; the true critical points are among
    them, so the result is the exact maximum (up to floating-point rounding).
    """
    b = np.asarray(b, dtype=np.float64)
    crit = np.clip(root_real_parts(derivative(b)), 0.0, 1.0)
    pts = np.concatenate([np.zeros((b.shape[0], 1)), np.ones((b.shape[0], 1)), crit], axis=1)
    return np.asarray(np.abs(polyval(b, pts)).max(axis=1), dtype=np.float64)


@cache
def _bernstein_matrix(n_coeffs: int) -> FloatArray:
    """M (n, n) with Bernstein coefficients = b @ M.T for monomial b (..., n) on [0, 1]."""
    n = n_coeffs - 1
    M = np.zeros((n_coeffs, n_coeffs))
    for i in range(n_coeffs):
        for k in range(i + 1):
            M[i, k] = comb(i, k) / comb(n, k)
    M.setflags(write=False)
    return M


_PROBE_S = np.linspace(0.0, 1.0, 9)


def exceeds_on_unit_interval(b: FloatArray, bound: float) -> BoolArray:
    """Whether max over s in [0, 1] of |b(s)| > bound, for each row of b (M, n) -> (M,) bool.

    Exact, decided per row by the cheapest proof: a probed value above the bound proves True;
    all Bernstein coefficients within the bound prove False (convex-hull property); only the
    rows left undecided pay for the exact root-based maximum.
    """
    b = np.asarray(b, dtype=np.float64)
    out = np.abs(polyval(b, np.broadcast_to(_PROBE_S, (b.shape[0], _PROBE_S.size)))).max(axis=1) > bound
    rest = np.nonzero(~out)[0]
    bern = b[rest] @ _bernstein_matrix(b.shape[1]).T
    rest = rest[np.abs(bern).max(axis=1) > bound]
    if rest.size:
        out[rest] = max_abs_on_unit_interval(b[rest]) > bound
    return out
