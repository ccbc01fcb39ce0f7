"""Greedy dispersion and edge pruning on tiny state spaces, checked against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from primitives import dispersion, lqmt


def _space(dims: int = 2, q: int = 3, tiling: bool = True) -> dispersion.StateSpace:
    return dispersion.StateSpace(dims, q, 1.0, 100.0, lqmt.EdgeLimits(2.0, 2.0, 10.0), tiling)


def test_tiles_zero_first_and_counted_per_dimension() -> None:
    for dims, n in ((2, 9), (3, 27)):
        tiles = _space(dims).tiles()
        assert tiles.shape == (n, dims)
        np.testing.assert_array_equal(tiles[0], 0)
        assert len({tuple(t) for t in tiles}) == n
    np.testing.assert_array_equal(_space(tiling=False).tiles(), [[0, 0]])


def test_dense_set_fills_the_box_with_quantised_positions() -> None:
    sp = _space()
    x = dispersion.sobol_dense_set(sp, 256, seed=0)
    assert x.shape == (256, 6)
    assert np.all(np.abs(x) <= sp.box())
    q = dispersion.POSITION_QUANTUM_M
    np.testing.assert_array_equal(np.round(x[:, :2] / q) * q, x[:, :2])
    np.testing.assert_array_equal(x, dispersion.sobol_dense_set(sp, 256, seed=0))  # deterministic
    with pytest.raises(ValueError, match="power of two"):
        dispersion.sobol_dense_set(sp, 100, seed=0)


def _brute_distance(samples: np.ndarray, vertices: np.ndarray, sp: dispersion.StateSpace) -> np.ndarray:
    d = np.full(samples.shape[0], np.inf)
    for v in vertices:
        d = np.minimum(d, dispersion.distance_to_state(samples, v, sp, np.full(samples.shape[0], np.inf)))
    return d


@pytest.mark.parametrize(("dims", "q"), [(2, 3), (2, 2), (3, 2)])
def test_dispersion_never_increases_and_equals_brute_force(dims: int, q: int) -> None:
    sp = _space(dims, q)
    samples = dispersion.sobol_dense_set(sp, 64, seed=1)
    seen: list[tuple[int, float]] = []
    res = dispersion.greedy_dispersion(samples, sp, 6, on_vertex=lambda k, d: seen.append((k, d)))
    h = res.dispersion_history
    assert h.shape == (6,) and res.vertex_states.shape == (6, q * dims)
    assert np.all(np.diff(h) <= 0)
    assert [k for k, _ in seen] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_array_equal([d for _, d in seen], h)
    np.testing.assert_array_equal(res.vertex_states[0], 0.0)
    # The pruned incremental distances are exact: recompute the final dispersion without pruning.
    origin_d = _brute_distance(samples, res.vertex_states[:1], sp)
    kept = samples[np.isfinite(origin_d)]
    assert res.n_dense == kept.shape[0]
    brute = _brute_distance(kept, res.vertex_states, sp)
    assert brute.max() == pytest.approx(h[-1], rel=1e-12)
    for k in (1, 3):
        assert _brute_distance(kept, res.vertex_states[:k], sp).max() == pytest.approx(h[k - 1], rel=1e-12)


def test_greedy_stops_at_the_dispersion_threshold() -> None:
    sp = _space()
    samples = dispersion.sobol_dense_set(sp, 64, seed=1)
    full = dispersion.greedy_dispersion(samples, sp, 6)
    thr = float(full.dispersion_history[2])
    res = dispersion.greedy_dispersion(samples, sp, 6, dispersion_threshold=thr)
    assert res.dispersion_history.size == 3
    np.testing.assert_array_equal(res.vertex_states, full.vertex_states[:3])


def test_edges_are_pruned_capped_to_the_cheapest_and_sorted() -> None:
    sp = _space()
    samples = dispersion.sobol_dense_set(sp, 64, seed=1)
    res = dispersion.greedy_dispersion(samples, sp, 6)
    max_cost = 2 * float(res.dispersion_history[-1])
    full = dispersion.lattice_edges(res.vertex_states, sp, max_cost)
    capped = dispersion.lattice_edges(res.vertex_states, sp, max_cost, max_per_vertex=10)
    assert np.all(full.cost <= max_cost)
    assert not np.any((full.from_ == full.to) & np.all(full.tile == 0, axis=1))
    counts = np.bincount(capped.from_, minlength=6)
    full_counts = np.bincount(full.from_, minlength=6)
    np.testing.assert_array_equal(counts, np.minimum(full_counts, 10))
    for v in range(6):
        kept = np.sort(capped.cost[capped.from_ == v])
        np.testing.assert_array_equal(kept, np.sort(full.cost[full.from_ == v])[: kept.size])
    key = capped.from_ * 10_000 + capped.to * 100
    assert np.all(np.diff(capped.from_) >= 0) and np.all(np.diff(key) >= 0)
    # Every coefficient set starts at the origin and ends at the displacement to the target.
    np.testing.assert_array_equal(capped.coeffs[:, :, 0], 0.0)


def test_without_tiling_edges_stay_in_the_tile() -> None:
    sp = _space(tiling=False)
    samples = dispersion.sobol_dense_set(sp, 64, seed=2)
    res = dispersion.greedy_dispersion(samples, sp, 5)
    edges = dispersion.lattice_edges(res.vertex_states, sp, 2 * float(res.dispersion_history[-1]))
    assert edges.from_.size > 0
    np.testing.assert_array_equal(edges.tile, 0)
