from __future__ import annotations

import numpy as np
import pytest

from companion.core.energy import PowerModel
from companion.core.frames import GridSpec, geodetic_to_ned, ned_to_geodetic


def test_cell_of_and_center_of_are_consistent() -> None:
    grid = GridSpec(shape=(30, 40), cell_m=2.0, origin_ne_m=(-10.0, 5.0))
    cells = np.array([[0, 0], [29, 39], [3, 7]])
    centers = grid.center_of(cells)
    np.testing.assert_array_equal(grid.cell_of(centers), cells)
    assert grid.contains_cells(cells).all()
    assert not grid.contains_cells(np.array([[30, 0], [0, -1]])).any()
    assert grid.size_m == (60.0, 80.0)


@pytest.mark.parametrize(
    "kwargs",
    [{"shape": (0, 3)}, {"shape": (3, 3), "cell_m": 0.0}, {"shape": (3, 3), "cell_m": float("nan")}],
)
def test_grid_rejects_bad_specs(kwargs: dict) -> None:
    with pytest.raises(ValueError, match="GridSpec"):
        GridSpec(**kwargs)


def test_geodetic_round_trip() -> None:
    lat, lon, alt = ned_to_geodetic(120.0, -45.0, -30.0, 47.39, 8.54, 488.0)
    n, e, d = geodetic_to_ned(lat, lon, alt, 47.39, 8.54, 488.0)
    assert (n, e, d) == pytest.approx((120.0, -45.0, -30.0), abs=1e-6)
    assert alt == pytest.approx(518.0)


def test_power_model_hover_and_energy() -> None:
    model = PowerModel(hover_w=100.0, accel_w_per_m_s2=10.0, drag_w_per_m3_s3=1.0)
    v = np.zeros((11, 2))
    a = np.zeros((11, 2))
    assert model.energy_j(v, a, dt_s=0.1) == pytest.approx(100.0)
    v[:, 0] = 2.0
    a[:, 1] = 3.0
    assert model.power_w(v, a)[0] == pytest.approx(100 + 30 + 8)
    with pytest.raises(ValueError, match="hover_w"):
        PowerModel(hover_w=-1.0)
