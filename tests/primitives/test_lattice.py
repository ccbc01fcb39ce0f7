"""The runtime lattice API on tiny built lattices: actions, evaluation, exact application."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.polynomial import polynomial as npoly

from primitives import Lattice, load_lattice
from primitives.lattice import EdgeEval


def test_edges_from_and_action_table_agree(any_lattice: Lattice) -> None:
    L = any_lattice
    table = L.action_table
    assert table.shape == (L.n_vertices, L.max_edges_per_vertex)
    seen = []
    for v in range(L.n_vertices):
        ids = L.edges_from(v)
        assert ids.size >= 1
        np.testing.assert_array_equal(L.edge_from[ids], v)
        np.testing.assert_array_equal(table[v, : ids.size], ids)
        np.testing.assert_array_equal(table[v, ids.size :], -1)
        seen.extend(ids.tolist())
    assert sorted(seen) == list(range(L.n_edges))
    with pytest.raises(ValueError, match="vertex"):
        L.edges_from(L.n_vertices)


def test_evaluate_matches_numpy_polynomial_per_edge(any_lattice: Lattice) -> None:
    L = any_lattice
    ids = np.arange(L.n_edges)
    t = L.duration_s[:, None] * np.linspace(0, 1, 17)
    ev = L.evaluate(ids, t)
    assert isinstance(ev, EdgeEval)
    assert ev.p_m.shape == (L.n_edges, 17, L.dims)
    for e in ids[:: max(1, L.n_edges // 25)]:
        for axis in range(L.dims):
            c = L.coeffs[e, axis]
            for k, arr in enumerate(ev):
                want = npoly.polyval(t[e], npoly.polyder(c, k) if k else c)
                np.testing.assert_allclose(arr[e, :, axis], want, rtol=1e-12, atol=1e-12)


def test_edges_join_the_vertex_states_they_claim(any_lattice: Lattice) -> None:
    L = any_lattice
    ids = np.arange(L.n_edges)
    D, q = L.dims, L.q
    vs = L.vertex_states.reshape(L.n_vertices, q, D)
    start = L.evaluate(ids, np.zeros(1))
    end = L.evaluate(ids, L.duration_s[:, None])
    np.testing.assert_array_equal(start.p_m[:, 0], 0.0)
    np.testing.assert_allclose(end.p_m[:, 0], L.displacement_m(ids), atol=1e-9)
    np.testing.assert_allclose(start.v_m_s[:, 0], vs[L.edge_from, 1], atol=1e-9)
    np.testing.assert_allclose(end.v_m_s[:, 0], vs[L.edge_to, 1], atol=1e-9)
    if q == 3:
        np.testing.assert_allclose(start.a_m_s2[:, 0], vs[L.edge_from, 2], atol=1e-9)
        np.testing.assert_allclose(end.a_m_s2[:, 0], vs[L.edge_to, 2], atol=1e-9)
    want = (L.vertex_positions_m[L.edge_to] + L.edge_tile * L.tile_size_m) - L.vertex_positions_m[L.edge_from]
    np.testing.assert_array_equal(L.displacement_m(ids), want)


def test_times_outside_an_edge_are_an_error_unless_clipped(tiny_lattice: Lattice) -> None:
    L = tiny_lattice
    T = float(L.duration_s[0])
    with pytest.raises(ValueError, match="outside edge 0"):
        L.evaluate([0], [T + 0.01])
    with pytest.raises(ValueError, match="outside edge 0"):
        L.evaluate([0], [-0.01])
    clipped = L.evaluate([0], [-1.0, T + 1.0], clip=True)
    exact = L.evaluate([0], [0.0, T])
    np.testing.assert_array_equal(clipped.p_m, exact.p_m)
    with pytest.raises(ValueError, match="edge id"):
        L.evaluate([L.n_edges], [0.0])
    with pytest.raises(ValueError, match="t_s must have shape"):
        L.evaluate([0, 1], np.zeros((3, 2)))


def test_sample_positions_every_dt_and_at_the_end(tiny_lattice: Lattice) -> None:
    L = tiny_lattice
    for e in range(0, L.n_edges, 7):
        p = L.sample_positions(e, 0.1)
        T = L.duration_s[e]
        n = int(np.floor(T / 0.1 + 1e-9))
        assert p.shape[0] in (n + 1, n + 2)
        np.testing.assert_array_equal(p[0], 0.0)
        np.testing.assert_allclose(p[-1], L.displacement_m([e])[0], atol=1e-9)
        np.testing.assert_allclose(p[1], L.evaluate([e], [0.1]).p_m[0, 0])
    with pytest.raises(ValueError, match="dt_s"):
        L.sample_positions(0, 0.0)


def test_a_chain_of_applied_edges_lands_exactly_on_lattice_states(any_lattice: Lattice) -> None:
    L = any_lattice
    rng = np.random.default_rng(0)
    vertex, pos = 0, np.zeros(L.dims)
    for _ in range(500):
        e = int(rng.choice(L.edges_from(vertex)))
        pos = L.apply(e, pos)
        vertex = int(L.edge_to[e])
        k = (pos - L.vertex_positions_m[vertex]) / L.tile_size_m
        np.testing.assert_array_equal(k, np.round(k))  # bit-exact multiple of the period
    ids = np.arange(L.n_edges)
    np.testing.assert_array_equal(L.apply(ids, np.ones(L.dims)), 1.0 + L.displacement_m(ids))
    with pytest.raises(ValueError, match="start_pos_m"):
        L.apply(0, np.zeros(L.dims + 1))


def test_save_load_round_trip_is_exact(any_lattice: Lattice, tmp_path: Path) -> None:
    path = tmp_path / "lattice.json"
    any_lattice.save(path)
    back = load_lattice(path)
    for name in ("vertex_states", "edge_from", "edge_to", "edge_tile", "duration_s", "cost", "coeffs",
                 "dispersion_history", "tile_size_m", "action_table"):
        np.testing.assert_array_equal(getattr(back, name), getattr(any_lattice, name))
    for name in ("dims", "q", "rho", "v_max_m_s", "a_max_m_s2", "t_max_s", "tiling", "max_edges_per_vertex",
                 "n_vertices", "n_edges", "name"):
        assert getattr(back, name) == getattr(any_lattice, name)
    assert back.identity == any_lattice.identity
    assert back.build_info == any_lattice.build_info
    assert Lattice.load(path).identity == back.identity


def test_identity_tracks_content_not_provenance(tiny_lattice: Lattice, tmp_path: Path) -> None:
    import dataclasses

    renamed = Lattice(dataclasses.replace(tiny_lattice.data, name="other", build={}))
    assert renamed.identity == tiny_lattice.identity
    fewer = dataclasses.replace(tiny_lattice.data, max_edges_per_vertex=tiny_lattice.max_edges_per_vertex + 1)
    assert Lattice(fewer).identity != tiny_lattice.identity
    assert len(tiny_lattice.identity) == 64 and int(tiny_lattice.identity, 16) >= 0


def test_arrays_are_read_only(tiny_lattice: Lattice) -> None:
    with pytest.raises(ValueError):
        tiny_lattice.coeffs[0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        tiny_lattice.action_table[0, 0] = 1


def test_summary_reports_sizes_and_connectivity(tiny_lattice: Lattice) -> None:
    s = tiny_lattice.summary()
    assert s["n_vertices"] == tiny_lattice.n_vertices and s["n_edges"] == tiny_lattice.n_edges
    counts = np.bincount(tiny_lattice.edge_from, minlength=tiny_lattice.n_vertices)
    want = {"min": counts.min(), "median": float(np.median(counts)), "max": counts.max()}
    assert s["edges_per_vertex"] == want
    assert s["strongly_connected"] is True
    assert s["dispersion"]["final"] == tiny_lattice.dispersion_history[-1]
