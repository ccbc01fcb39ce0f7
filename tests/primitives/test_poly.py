"""Batched polynomial roots and exact interval maxima against numpy.polynomial and dense sampling."""

from __future__ import annotations

import numpy as np
import pytest

from primitives import poly


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5, 6])
def test_root_real_parts_match_np_roots(degree: int) -> None:
    rng = np.random.default_rng(degree)
    b = rng.normal(size=(300, degree + 1))
    got = np.sort(poly.root_real_parts(b), axis=1)
    want = np.sort(np.stack([np.roots(row[::-1]).real for row in b]), axis=1)
    np.testing.assert_allclose(got, want, atol=1e-7)


def test_root_real_parts_drop_vanishing_leading_coefficients() -> None:
    # (s - 0.25)(s - 0.5) written with a zero s^3 and s^4 term, and a constant polynomial.
    b = np.array([[0.125, -0.75, 1.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0, 0.0]])
    r = poly.root_real_parts(b)
    np.testing.assert_allclose(np.sort(r[0, :2]), [0.25, 0.5], atol=1e-14)
    np.testing.assert_array_equal(r[0, 2:], 0.0)
    np.testing.assert_array_equal(r[1], 0.0)


def test_cubic_closed_form_handles_repeated_and_complex_roots() -> None:
    monic = np.array([[-1.0, 3.0, -3.0],   # (s - 1)^3
                      [0.0, 0.0, 0.0],     # s^3
                      [-2.0, 1.0, -2.0]])  # (s - 2)(s^2 + 1): real part 0 for the pair
    r = np.sort(poly.root_real_parts(np.concatenate([monic, np.ones((3, 1))], axis=1)), axis=1)
    np.testing.assert_allclose(r[0], [1, 1, 1], atol=1e-5)
    np.testing.assert_allclose(r[1], [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r[2], [0, 0, 2], atol=1e-12)


def test_max_abs_on_unit_interval_is_exact_against_dense_sampling() -> None:
    rng = np.random.default_rng(7)
    b = rng.normal(size=(500, 6))
    s = np.linspace(0, 1, 20001)
    sampled = np.abs(poly.polyval(b, np.broadcast_to(s, (500, s.size)))).max(axis=1)
    exact = poly.max_abs_on_unit_interval(b)
    assert np.all(exact >= sampled - 1e-12)  # never below a value the polynomial takes
    np.testing.assert_allclose(exact, sampled, rtol=1e-6)  # and sampling converges to it


def test_exceeds_agrees_with_the_exact_maximum() -> None:
    rng = np.random.default_rng(11)
    b = rng.normal(size=(2000, 6))
    m = poly.max_abs_on_unit_interval(b)
    for bound in (0.5, 1.0, 2.0, np.median(m)):
        np.testing.assert_array_equal(poly.exceeds_on_unit_interval(b, bound), m > bound)


def test_derivative_and_unit_time() -> None:
    c = np.array([[1.0, 2.0, 3.0, 4.0]])  # 1 + 2t + 3t^2 + 4t^3
    np.testing.assert_array_equal(poly.derivative(c), [[2.0, 6.0, 12.0, 0.0]])
    np.testing.assert_array_equal(poly.derivative(c, 2), [[6.0, 24.0, 0.0, 0.0]])
    b = poly.to_unit_time(c, np.array([2.0]))
    np.testing.assert_allclose(poly.polyval(b, np.array([[0.5]])), poly.polyval(c, np.array([[1.0]])))
