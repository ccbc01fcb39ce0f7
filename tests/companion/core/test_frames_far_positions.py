"""GridSpec.cell_of on absurd positions (issue 21: a 1e308 pose raised a RuntimeWarning)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from companion.core.frames import GridSpec

GRID = GridSpec((30, 30), 10.0 / 3.0, (-10.0, -10.0))


@pytest.mark.parametrize("pos", [(1e308, 5.0), (-1e308, 5.0), (np.inf, 0.0), (np.nan, 0.0), (5.0, -np.inf)])
def test_far_or_non_finite_positions_are_far_outside_without_a_warning(pos: tuple[float, float]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cell = GRID.cell_of(pos)
        cells = GRID.cell_of(np.tile(pos, (20, 1)))  # the array path too
    assert cell.dtype == np.int64 and not bool(GRID.contains_cells(cell))
    assert np.array_equal(cells, np.tile(cell, (20, 1)))


def test_sane_positions_are_unchanged_and_tiny_cells_do_not_overflow() -> None:
    pts = np.random.default_rng(0).uniform(-50, 150, size=(500, 2))
    expected = np.floor((pts - np.asarray(GRID.origin_ne_m)) / GRID.cell_m).astype(np.int64)
    assert np.array_equal(GRID.cell_of(pts), expected)
    assert GRID.cell_of((5.0, 7.0)).tolist() == [4, 5]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert GridSpec((3, 3), 1e-300).cell_of((1.0, 2.0)).tolist() == [2**62, 2**62]
