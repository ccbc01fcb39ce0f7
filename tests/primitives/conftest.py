"""Tiny lattices built once per session (a fraction of a second each), for the runtime tests."""

from __future__ import annotations

from typing import Any

import pytest

from primitives.build import build_lattice
from primitives.config import LatticeConfig, config_from_dict
from primitives.lattice import Lattice


def tiny_config(**overrides: Any) -> LatticeConfig:
    """A 2-D, q = 3 lattice small enough to build in well under a second."""
    base: dict[str, Any] = dict(name="tiny", dims=2, q=3, half_tile_m=1.0, v_max_m_s=2.0, a_max_m_s2=2.0,
                                rho=100.0, n_vertices=6, n_dense=64, max_edges_per_vertex=30, seed=3)
    base.update(overrides)
    return config_from_dict(base)


@pytest.fixture(scope="session")
def tiny_lattice() -> Lattice:
    return build_lattice(tiny_config())


@pytest.fixture(scope="session", params=[(2, 2), (2, 3), (3, 2), (3, 3)], ids=lambda p: f"dims{p[0]}-q{p[1]}")
def any_lattice(request: pytest.FixtureRequest) -> Lattice:
    dims, q = request.param
    return build_lattice(tiny_config(dims=dims, q=q, n_vertices=4 if dims == 3 else 6))
