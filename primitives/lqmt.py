"""Closed-form linear-quadratic minimum-time (LQMT) edges between chain-of-integrator states.

Model (Liu et al. 2017): each axis is a chain of ``q`` integrators, ``q = 2`` (state p, v;
input acceleration) or ``q = 3`` (state p, v, a; input jerk). A state is a row
``[p_0..p_{D-1}, v_0..v_{D-1}(, a_0..a_{D-1})]`` (metres, m/s, m/s^2) for ``D = dims`` axes.
The edge cost is ``J = rho * T + integral_0^T |u(t)|^2 dt`` (rho in cost units per second).

For a fixed duration T the optimal trajectory is a cubic (q = 2) or quintic (q = 3) per axis;
the optimal T is the positive real root of the stationarity polynomial ``dJ/dT = 0`` with the
lowest cost, no shorter than the duration any feasible edge needs,
``T_lb = max_i max(|dp_i| / v_max, |dv_i| / a_max)`` (mean velocity and acceleration bounds).
An edge that breaks the box limits ``|v_i| <= v_max``, ``|a_i| <= a_max`` is stretched
(T *= stretch) until it holds; if that passes ``t_max_s`` first, it is infeasible. Limit checks
are exact: extrema from polynomial roots (see :mod:`primitives.poly`), never from sampling.

All functions are vectorized over N state pairs; coefficient arrays are ``(N, dims, 6)`` in
ascending powers of t (seconds), cubics padded with zeros.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from primitives import poly

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

N_COEFFS = 6
LIMIT_RTOL = 1e-9  # relative slack on limit checks (vertices may sit on a limit exactly)


@dataclass(frozen=True)
class EdgeLimits:
    """Box limits per axis and the longest admissible edge.

    Attributes:
        v_max_m_s: |v_i| bound on every axis, m/s (> 0).
        a_max_m_s2: |a_i| bound on every axis, m/s^2 (> 0).
        t_max_s: edges longer than this (after stretching) are infeasible, s (> 0).
        stretch: factor (> 1) by which T grows while an edge breaks a limit.
    """

    v_max_m_s: float
    a_max_m_s2: float
    t_max_s: float = 10.0
    stretch: float = 1.1

    def __post_init__(self) -> None:
        for name in ("v_max_m_s", "a_max_m_s2", "t_max_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"EdgeLimits.{name} must be a positive finite number, got {value!r}")
        if not (np.isfinite(self.stretch) and self.stretch > 1.0):
            raise ValueError(f"EdgeLimits.stretch must be a finite number > 1, got {self.stretch!r}")


class EdgeBatch(NamedTuple):
    """Solved edges, one row per state pair.

    duration_s (N,) s (NaN where infeasible); cost (N,) (inf where infeasible);
    coeffs (N, dims, 6) ascending powers of t, absolute positions (NaN where infeasible);
    feasible (N,) bool.
    """

    duration_s: FloatArray
    cost: FloatArray
    coeffs: FloatArray
    feasible: BoolArray


def split_state(x: FloatArray, q: int, dims: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(p, v, a), each (N, dims), from states x (N, q*dims); a is zero for q = 2."""
    if q not in (2, 3):
        raise ValueError(f"q must be 2 or 3, got {q!r}")
    if x.ndim != 2 or x.shape[1] != q * dims:
        raise ValueError(f"states must have shape (N, {q * dims}) for q={q}, dims={dims}, got {x.shape}")
    a = x[:, 2 * dims : 3 * dims] if q == 3 else np.zeros_like(x[:, :dims])
    return x[:, :dims], x[:, dims : 2 * dims], a


def _dot(u: FloatArray, w: FloatArray) -> FloatArray:
    return np.einsum("nd,nd->n", u, w)


def _q3_terms(x0: FloatArray, x1: FloatArray, dims: int) -> tuple[FloatArray, ...]:
    """The q = 3 cost terms (c, d, e, f, g), each (N,), of J(T) = rho T - c/T - d/2T^2 - ..."""
    p0, v0, a0 = split_state(x0, 3, dims)
    p1, v1, a1 = split_state(x1, 3, dims)
    dp = p1 - p0
    c = -9 * _dot(a0, a0) + 6 * _dot(a0, a1) - 9 * _dot(a1, a1)
    d = -144 * _dot(a0, v0) - 96 * _dot(a0, v1) + 96 * _dot(a1, v0) + 144 * _dot(a1, v1)
    e = 360 * _dot(a0 - a1, dp) - 576 * _dot(v0, v0) - 1008 * _dot(v0, v1) - 576 * _dot(v1, v1)
    f = 2880 * _dot(dp, v0 + v1)
    g = -3600 * _dot(dp, dp)
    return c, d, e, f, g


def _q2_terms(x0: FloatArray, x1: FloatArray, dims: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The q = 2 cost terms (|dp|^2, (v0+v1).dp, |v0|^2+v0.v1+|v1|^2), each (N,)."""
    p0, v0, _ = split_state(x0, 2, dims)
    p1, v1, _ = split_state(x1, 2, dims)
    dp = p1 - p0
    return _dot(dp, dp), _dot(v0 + v1, dp), _dot(v0, v0) + _dot(v0, v1) + _dot(v1, v1)


def stationarity_poly(x0: FloatArray, x1: FloatArray, q: int, dims: int, rho: float) -> FloatArray:
    """Ascending coefficients of T^k dJ/dT (N, 5) for q = 2 or (N, 7) for q = 3."""
    if q == 2:
        pp, vp, vv = _q2_terms(x0, x1, dims)
        zero, r = np.zeros_like(pp), np.full_like(pp, rho)
        return np.stack([-36 * pp, 24 * vp, -4 * vv, zero, r], axis=1)
    c, d, e, f, g = _q3_terms(x0, x1, dims)
    zero, r = np.zeros_like(c), np.full_like(c, rho)
    return np.stack([g, f, e, d, c, zero, r], axis=1)


def cost_closed_form(x0: FloatArray, x1: FloatArray, T: FloatArray, q: int, dims: int, rho: float,
                     ) -> FloatArray:
    """J(T) of the optimal fixed-T trajectory. T (N,) or (N, K) s -> same shape."""
    T = np.asarray(T, dtype=np.float64)
    expand = (slice(None),) + (None,) * (T.ndim - 1)
    if q == 2:
        pp, vp, vv = (term[expand] for term in _q2_terms(x0, x1, dims))
        return np.asarray(rho * T + 12 * pp / T**3 - 12 * vp / T**2 + 4 * vv / T, dtype=np.float64)
    c, d, e, f, g = (term[expand] for term in _q3_terms(x0, x1, dims))
    J = rho * T - c / T - d / (2 * T**2) - e / (3 * T**3) - f / (4 * T**4) - g / (5 * T**5)
    return np.asarray(J, dtype=np.float64)


def optimal_duration(x0: FloatArray, x1: FloatArray, q: int, dims: int, rho: float,
                     limits: EdgeLimits) -> FloatArray:
    """Cost-minimising duration (N,) s over T >= T_lb; NaN for identical states (no edge).

    T_lb is :func:`min_feasible_duration` (T_bar = max|dp_i| / v_max, and |dv_i| / a_max):
    no shorter edge can be feasible. Candidates are T_lb and the real parts of all
    stationarity roots at or above it: the minimiser over [T_lb, inf) is among them and any
    other candidate can only cost more, so the argmin is exact.
    """
    t_lb = min_feasible_duration(x0, x1, q, dims, limits)
    roots = poly.root_real_parts(stationarity_poly(x0, x1, q, dims, rho))
    cand = np.concatenate([t_lb[:, None], roots], axis=1)
    ok = (cand > 0) & (cand >= t_lb[:, None])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        J = np.where(ok, cost_closed_form(x0, x1, np.where(ok, cand, 1.0), q, dims, rho), np.inf)
    best = np.argmin(J, axis=1)
    T = cand[np.arange(cand.shape[0]), best]
    return np.where(np.isfinite(J.min(axis=1)), T, np.nan)


def min_feasible_duration(x0: FloatArray, x1: FloatArray, q: int, dims: int, limits: EdgeLimits,
                          ) -> FloatArray:
    """A lower bound (N,) s on any feasible duration: max_i |dp_i| / v_max and |dv_i| / a_max.

    The mean velocity and mean acceleration over an edge are dp / T and dv / T, and a mean
    never exceeds the bound of what it averages.
    """
    p0, v0, _ = split_state(x0, q, dims)
    p1, v1, _ = split_state(x1, q, dims)
    t_p = np.abs(p1 - p0).max(axis=1) / limits.v_max_m_s
    t_v = np.abs(v1 - v0).max(axis=1) / limits.a_max_m_s2
    return np.asarray(np.maximum(t_p, t_v), dtype=np.float64)


def boundary_coeffs(x0: FloatArray, x1: FloatArray, T: FloatArray, q: int, dims: int) -> FloatArray:
    """Coefficients (N, dims, 6) of the fixed-T optimal polynomial joining x0 to x1 in T (N,) s."""
    p0, v0, a0 = split_state(x0, q, dims)
    p1, v1, a1 = split_state(x1, q, dims)
    Tc = np.asarray(T, dtype=np.float64)[:, None]
    out = np.zeros((x0.shape[0], dims, N_COEFFS), dtype=np.float64)
    out[..., 0], out[..., 1], out[..., 2] = p0, v0, a0 / 2
    D = p1 - (p0 + v0 * Tc + a0 * Tc**2 / 2)
    dv = v1 - (v0 + a0 * Tc)
    if q == 2:
        out[..., 2] = (3 * D - dv * Tc) / Tc**2
        out[..., 3] = (dv * Tc - 2 * D) / Tc**3
        return out
    da = a1 - a0
    out[..., 3] = (10 * D - 4 * dv * Tc + da * Tc**2 / 2) / Tc**3
    out[..., 4] = (-15 * D + 7 * dv * Tc - da * Tc**2) / Tc**4
    out[..., 5] = (6 * D - 3 * dv * Tc + da * Tc**2 / 2) / Tc**5
    return out


def control_effort(coeffs: FloatArray, T: FloatArray, q: int) -> FloatArray:
    """Exact integral_0^T |d^q p / dt^q|^2 dt (N,) from coefficients (N, dims, 6) and T (N,) s."""
    u = poly.derivative(coeffs, q)[..., : N_COEFFS - q]
    k = np.arange(N_COEFFS - q, dtype=np.float64)
    expo = k[:, None] + k[None, :] + 1
    H = np.asarray(T, dtype=np.float64)[:, None, None] ** expo / expo
    return np.asarray(np.einsum("ndi,nik,ndk->n", u, H, u), dtype=np.float64)


def max_abs_derivative(coeffs: FloatArray, T: FloatArray, order: int) -> FloatArray:
    """Exact max over t in [0, T] of |d^order p_i / dt^order| per axis -> (N, dims).

    With b_k = c'_k T^k (c' the derivative's coefficients), b(s) = p^(order)(T s) on s in [0, 1].
    """
    n, dims, _ = coeffs.shape
    b = poly.to_unit_time(poly.derivative(coeffs, order), T)
    return poly.max_abs_on_unit_interval(b.reshape(n * dims, -1)).reshape(n, dims)


def within_limits(coeffs: FloatArray, T: FloatArray, v_max: float, a_max: float) -> BoolArray:
    """Whether each edge (N,) keeps |v_i| <= v_max and |a_i| <= a_max on all of [0, T] (exact)."""
    n, dims, _ = coeffs.shape
    ok = np.ones(n, dtype=np.bool_)
    for order, bound in ((1, v_max), (2, a_max)):
        rows = np.nonzero(ok)[0]
        b = poly.to_unit_time(poly.derivative(coeffs[rows], order), T[rows])
        b = b.reshape(rows.size * dims, N_COEFFS)
        bad = poly.exceeds_on_unit_interval(b, bound * (1 + LIMIT_RTOL)).reshape(rows.size, dims)
        ok[rows[bad.any(axis=1)]] = False
    return ok


def _try(x0: FloatArray, x1: FloatArray, T: FloatArray, q: int, dims: int, limits: EdgeLimits,
         ) -> tuple[BoolArray, FloatArray]:
    c = boundary_coeffs(x0, x1, T, q, dims)
    return within_limits(c, T, limits.v_max_m_s, limits.a_max_m_s2), c


def _stretch(x0: FloatArray, x1: FloatArray, T_lo: FloatArray, q: int, dims: int, limits: EdgeLimits,
             ) -> tuple[FloatArray, FloatArray]:
    """Stretch edges infeasible at T_lo (M,): T *= stretch until feasible or past t_max_s.

    Returns (T (M,), coeffs (M, dims, 6)), NaN for rows that never became feasible. Steps are
    geometric rather than a bisection because feasibility is not monotone in T: long edges
    between moving states overshoot, so a feasible window can lie between infeasible T.
    """
    m = T_lo.shape[0]
    T = T_lo.copy()
    coeffs = np.full((m, dims, N_COEFFS), np.nan)
    pending = np.arange(m)
    while pending.size:
        T[pending] *= limits.stretch
        pending = pending[T[pending] <= limits.t_max_s]
        ok, c = _try(x0[pending], x1[pending], T[pending], q, dims, limits)
        coeffs[pending[ok]] = c[ok]
        pending = pending[~ok]
    return np.where(np.isfinite(coeffs[:, 0, 0]), T, np.nan), coeffs


def solve_edges(x0: FloatArray, x1: FloatArray, q: int, dims: int, rho: float, limits: EdgeLimits,
                t_opt_s: FloatArray | None = None) -> EdgeBatch:
    """Minimum-cost feasible LQMT edges x0[n] -> x1[n], states (N, q*dims), rho > 0.

    t_opt_s (N,): the unconstrained optimal durations if already computed by
    :func:`optimal_duration` for these pairs (saves the root finding).
    """
    x0 = np.asarray(x0, dtype=np.float64)
    x1 = np.asarray(x1, dtype=np.float64)
    T = optimal_duration(x0, x1, q, dims, rho, limits) if t_opt_s is None else np.array(t_opt_s)
    rows = np.nonzero(np.isfinite(T) & (limits.t_max_s >= T))[0]
    coeffs = np.full((T.shape[0], dims, N_COEFFS), np.nan)
    ok, c = _try(x0[rows], x1[rows], T[rows], q, dims, limits)
    coeffs[rows[ok]] = c[ok]
    bad = rows[~ok]
    T[bad], coeffs[bad] = _stretch(x0[bad], x1[bad], T[bad], q, dims, limits)
    feasible = np.isfinite(coeffs[:, 0, 0])
    T = np.where(feasible, T, np.nan)
    cost = np.full(T.shape[0], np.inf)
    if feasible.any():
        cost[feasible] = rho * T[feasible] + control_effort(coeffs[feasible], T[feasible], q)
    return EdgeBatch(T, cost, coeffs, feasible)
