"""Closed-form LQMT edges: boundary conditions, cost, optimal duration, exact limit checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from primitives import lqmt, poly

CASES = [(2, 2), (2, 3), (3, 2), (3, 3)]  # (q, dims)


def _pairs(q: int, dims: int, n: int, seed: int, scale: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-scale, scale, (n, q * dims))
    x1 = rng.uniform(-scale, scale, (n, q * dims))
    x1[:, :dims] += rng.integers(-1, 2, (n, dims)) * 2 * scale
    return x0, x1


def _states(coeffs: np.ndarray, t: np.ndarray, q: int) -> np.ndarray:
    """(N, q*dims) state of each edge at its time t (N,)."""
    return np.concatenate([poly.polyval(poly.derivative(coeffs, k), t[:, None, None])[..., 0]
                           for k in range(q)], axis=1)


@pytest.mark.parametrize(("q", "dims"), CASES)
def test_boundary_conditions_hold_to_1e_9(q: int, dims: int) -> None:
    x0, x1 = _pairs(q, dims, 500, seed=q * 10 + dims)
    T = np.random.default_rng(1).uniform(0.3, 8.0, 500)
    c = lqmt.boundary_coeffs(x0, x1, T, q, dims)
    np.testing.assert_allclose(_states(c, np.zeros(500), q), x0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(_states(c, T, q), x1, rtol=0, atol=1e-9)
    if q == 2:
        np.testing.assert_array_equal(c[..., 4:], 0.0)  # a cubic


@pytest.mark.parametrize(("q", "dims"), CASES)
def test_cost_matches_closed_form_and_numerical_quadrature(q: int, dims: int) -> None:
    rho = 300.0
    x0, x1 = _pairs(q, dims, 20, seed=5)
    T = np.linspace(0.7, 6.0, 20)
    c = lqmt.boundary_coeffs(x0, x1, T, q, dims)
    closed = lqmt.cost_closed_form(x0, x1, T, q, dims, rho)
    from_coeffs = rho * T + lqmt.control_effort(c, T, q)
    u = poly.derivative(c, q)
    for n in range(20):
        def u2(t: float, n: int = n) -> float:
            return float(np.sum(poly.polyval(u[n], np.array([t])) ** 2))

        effort, _ = quad(u2, 0.0, T[n], epsabs=0, epsrel=1e-12, limit=200)
        assert closed[n] == pytest.approx(rho * T[n] + effort, rel=1e-9)
        assert from_coeffs[n] == pytest.approx(rho * T[n] + effort, rel=1e-9)


@pytest.mark.parametrize(("q", "dims"), CASES)
def test_optimal_duration_minimises_cost_over_admissible_durations(q: int, dims: int) -> None:
    limits = lqmt.EdgeLimits(1.5, 1.5)
    rho = 10.0  # slow enough that many optima lie above the limits' lower bound T_lb
    x0, x1 = _pairs(q, dims, 300, seed=9)
    T = lqmt.optimal_duration(x0, x1, q, dims, rho, limits)
    t_lb = lqmt.min_feasible_duration(x0, x1, q, dims, limits)
    assert np.all(t_lb <= T)
    grid = np.geomspace(0.01, 50.0, 5000)
    J_grid = lqmt.cost_closed_form(x0, x1, np.broadcast_to(grid, (300, grid.size)), q, dims, rho)
    J_grid = np.where(grid[None, :] >= t_lb[:, None], J_grid, np.inf).min(axis=1)
    J_opt = lqmt.cost_closed_form(x0, x1, T, q, dims, rho)
    assert np.all(J_opt <= J_grid * (1 + 1e-12))
    # Interior optima are stationary points: the stationarity polynomial vanishes there.
    interior = t_lb * (1 + 1e-9) < T
    assert interior.any()
    s = lqmt.stationarity_poly(x0, x1, q, dims, rho)
    resid = poly.polyval(s, T[:, None])[:, 0] / (rho * T ** (s.shape[1] - 1))
    assert np.all(np.abs(resid[interior]) < 1e-8)


def test_identical_states_have_no_duration_and_no_edge() -> None:
    x = np.zeros((1, 6))
    assert np.isnan(lqmt.optimal_duration(x, x, 3, 2, 1000.0, lqmt.EdgeLimits(1.5, 1.5)))[0]
    e = lqmt.solve_edges(x, x, 3, 2, 1000.0, lqmt.EdgeLimits(1.5, 1.5))
    assert not e.feasible[0] and np.isinf(e.cost[0]) and np.isnan(e.duration_s[0])


@pytest.mark.parametrize(("q", "dims"), CASES)
def test_solved_edges_hold_limits_on_dense_sampling(q: int, dims: int) -> None:
    limits = lqmt.EdgeLimits(1.5, 1.5, t_max_s=10.0)
    x0, x1 = _pairs(q, dims, 400, seed=21)
    e = lqmt.solve_edges(x0, x1, q, dims, 1000.0, limits)
    f = e.feasible
    assert f.sum() > 100
    t = e.duration_s[f][:, None] * np.linspace(0, 1, 4001)
    c = e.coeffs[f]
    for order, bound in ((1, 1.5), (2, 1.5)):
        peak = np.abs(poly.polyval(poly.derivative(c, order), t[:, None, :])).max()
        assert peak <= bound * (1 + 1e-9)
    np.testing.assert_allclose(_states(c, e.duration_s[f], q), x1[f], atol=1e-9)
    assert np.all(e.duration_s[f] <= limits.t_max_s)
    effort = lqmt.control_effort(c, e.duration_s[f], q)
    np.testing.assert_allclose(e.cost[f], 1000.0 * e.duration_s[f] + effort)


def test_stretching_lengthens_only_edges_that_break_a_limit() -> None:
    limits = lqmt.EdgeLimits(1.5, 1.5, t_max_s=10.0)
    x0, x1 = _pairs(3, 2, 400, seed=4)
    T_opt = lqmt.optimal_duration(x0, x1, 3, 2, 1000.0, limits)
    e = lqmt.solve_edges(x0, x1, 3, 2, 1000.0, limits)
    at_opt = lqmt.within_limits(lqmt.boundary_coeffs(x0, x1, T_opt, 3, 2), T_opt, 1.5, 1.5)
    np.testing.assert_array_equal(e.duration_s[at_opt], T_opt[at_opt])
    stretched = e.feasible & ~at_opt
    assert stretched.any()
    ratio = np.log(e.duration_s[stretched] / T_opt[stretched]) / np.log(limits.stretch)
    np.testing.assert_allclose(ratio, np.round(ratio), atol=1e-9)  # T_opt * 1.1^k
    # One stretch step shorter is infeasible (the first feasible step was taken).
    shorter = e.duration_s[stretched] / limits.stretch
    c = lqmt.boundary_coeffs(x0[stretched], x1[stretched], shorter, 3, 2)
    assert not np.any(lqmt.within_limits(c, shorter, 1.5, 1.5))


def test_within_limits_is_exact_at_the_boundary() -> None:
    # p(t) = t^2 / 2 * a on [0, 1]: |v| peaks at a * 1 at t = T, |a| = a throughout.
    coeffs = np.zeros((1, 2, 6))
    coeffs[0, 0, 2] = 0.5
    T = np.array([1.0])
    assert lqmt.within_limits(coeffs, T, v_max=1.0, a_max=1.0)[0]
    assert not lqmt.within_limits(coeffs, T, v_max=0.999, a_max=1.0)[0]
    assert not lqmt.within_limits(coeffs, T, v_max=1.0, a_max=0.999)[0]
    # An interior velocity peak (v(t) = 1 - (2t - 1)^2 -> max 1 at t = 0.5), invisible at the ends.
    interior = np.zeros((1, 1, 6))
    interior[0, 0, 2], interior[0, 0, 3] = 2.0, -4.0 / 3.0
    assert not lqmt.within_limits(interior, T, v_max=0.99, a_max=10.0)[0]
    assert lqmt.within_limits(interior, T, v_max=1.0, a_max=10.0)[0]


def test_vectorized_solve_equals_one_pair_at_a_time() -> None:
    limits = lqmt.EdgeLimits(1.5, 1.5)
    x0, x1 = _pairs(3, 2, 40, seed=13)
    batch = lqmt.solve_edges(x0, x1, 3, 2, 1000.0, limits)
    for n in range(40):
        one = lqmt.solve_edges(x0[n : n + 1], x1[n : n + 1], 3, 2, 1000.0, limits)
        assert one.feasible[0] == batch.feasible[n]
        np.testing.assert_allclose(one.cost[0], batch.cost[n], rtol=1e-12)


@pytest.mark.parametrize(("field", "value"), [("v_max_m_s", 0.0), ("a_max_m_s2", -1.0), ("t_max_s", np.inf),
                                              ("stretch", 1.0)])
def test_edge_limits_reject_bad_values_naming_the_field(field: str, value: float) -> None:
    kwargs = {"v_max_m_s": 1.0, "a_max_m_s2": 1.0, field: value}
    with pytest.raises(ValueError, match=field):
        lqmt.EdgeLimits(**kwargs)


def test_states_of_the_wrong_width_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"shape \(N, 6\)"):
        lqmt.solve_edges(np.zeros((2, 4)), np.zeros((2, 4)), 3, 2, 1.0, lqmt.EdgeLimits(1.0, 1.0))
