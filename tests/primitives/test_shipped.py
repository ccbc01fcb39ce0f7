"""The shipped lattices: paper scale and agile, checked on load and against dense sampling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from primitives import Lattice
from primitives.config import load_config

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["paper", "agile"]


@pytest.fixture(scope="module", params=NAMES)
def shipped(request: pytest.FixtureRequest) -> tuple[str, Lattice]:
    return request.param, Lattice.load(ROOT / f"primitives/data/{request.param}.json")


def test_paper_lattice_has_the_papers_scale() -> None:
    L = Lattice.load(ROOT / "primitives/data/paper.json")
    s = L.summary()
    assert (L.dims, L.q, L.n_vertices, L.rho) == (2, 3, 20, 1000.0)
    assert (L.v_max_m_s, L.a_max_m_s2, L.tiling) == (1.5, 1.5, True)
    np.testing.assert_array_equal(L.tile_size_m, [3.0, 3.0])
    assert L.max_edges_per_vertex == 80 and s["edges_per_vertex"]["max"] <= 80
    assert 800 <= L.n_edges <= 1600  # the paper's has 1037
    assert s["strongly_connected"]


def test_agile_lattice_is_fast_and_sized_for_real_flight() -> None:
    L = Lattice.load(ROOT / "primitives/data/agile.json")
    assert L.v_max_m_s >= 5 and L.a_max_m_s2 >= 5
    assert L.max_edges_per_vertex <= 80 and L.strongly_connected()
    disp = np.linalg.norm(L.displacement_m(np.arange(L.n_edges)), axis=1)
    assert np.median(disp) > 3.0  # primitives cover several metres


def test_every_shipped_edge_is_within_its_limits_on_dense_sampling(shipped: tuple[str, Lattice]) -> None:
    _, L = shipped
    ids = np.arange(L.n_edges)
    ev = L.evaluate(ids, L.duration_s[:, None] * np.linspace(0.0, 1.0, 2001))
    assert np.abs(ev.v_m_s).max() <= L.v_max_m_s * (1 + 1e-9)
    assert np.abs(ev.a_m_s2).max() <= L.a_max_m_s2 * (1 + 1e-9)
    assert L.duration_s.max() <= L.t_max_s
    np.testing.assert_allclose(ev.p_m[:, -1], L.displacement_m(ids), atol=1e-9)


def test_shipped_file_records_the_config_that_rebuilds_it(shipped: tuple[str, Lattice]) -> None:
    name, L = shipped
    cfg = load_config(ROOT / f"primitives/configs/{name}.yaml")
    assert L.build_info["config"] == cfg.to_dict()
    assert np.all(np.diff(L.dispersion_history) <= 0)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_shipped_file_is_reproduced_by_its_config(name: str) -> None:
    from primitives.build import build_lattice

    rebuilt = build_lattice(load_config(ROOT / f"primitives/configs/{name}.yaml"))
    shipped = Lattice.load(ROOT / f"primitives/data/{name}.json")
    # Bit-identical on the machine that built it; elsewhere LAPACK may differ in the last bits.
    np.testing.assert_allclose(rebuilt.vertex_states, shipped.vertex_states, rtol=0, atol=1e-9)
    for key in ("edge_from", "edge_to", "edge_tile"):
        np.testing.assert_array_equal(getattr(rebuilt, key), getattr(shipped, key))
    np.testing.assert_allclose(rebuilt.duration_s, shipped.duration_s, rtol=1e-9)
    np.testing.assert_allclose(rebuilt.cost, shipped.cost, rtol=1e-9)
    np.testing.assert_allclose(rebuilt.dispersion_history, shipped.dispersion_history, rtol=1e-9)
