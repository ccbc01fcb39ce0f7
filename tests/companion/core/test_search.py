"""The search core: sensing rule, validity rule, and the batched simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.core.energy import PowerModel
from companion.core.frames import GridSpec
from companion.core.search import EdgeTable, build_edge_table, clear_actions, sample_cells, valid_actions
from companion.core.sensor import SensorConfig, SensorModel
from companion.core.simulate import SearchBatch, SearchConfig
from companion.worlds import WorldConfig, generate_world
from primitives.lattice import Lattice

PAPER = Path(__file__).resolve().parents[3] / "primitives" / "data" / "paper.json"


@pytest.fixture(scope="module")
def table() -> EdgeTable:
    return build_edge_table(Lattice.load(PAPER))


def test_sample_cells_follow_the_edge_and_drop_repeats(table: EdgeTable) -> None:
    grid = GridSpec((30, 30))
    lat = table.lattice
    start = np.array([15.2, 14.7])
    for e in range(0, lat.n_edges, 97):
        flat, inside = sample_cells(table, grid, np.array([e]), start[None, :])
        t = np.minimum(np.arange(1, table.n_samples[e] + 1) * table.sample_dt_s, lat.duration_s[e])
        pos = start + lat.evaluate(np.array([e]), t[None, :]).p_m[0]
        cells = grid.cell_of(pos)
        expected: list[int] = []
        for i, j in cells:
            if 0 <= i < 30 and 0 <= j < 30 and i * 30 + j not in expected:
                expected.append(int(i * 30 + j))
        got = [int(c) for c in flat[0] if c >= 0]
        assert got == expected
        assert bool(inside[0]) == bool(grid.contains_cells(cells).all())


def test_edge_energy_matches_fine_quadrature(table: EdgeTable) -> None:
    lat = table.lattice
    power = PowerModel()
    for e in (0, lat.n_edges // 2, lat.n_edges - 1):
        t = np.linspace(0.0, lat.duration_s[e], 20001)
        ev = lat.evaluate(np.array([e]), t[None, :])
        exact = np.trapezoid(power.power_w(ev.v_m_s[0], ev.a_m_s2[0]), t)
        assert table.energy_j[e] == pytest.approx(exact, rel=1e-4)
        assert table.energy_j[e] >= power.hover_w * lat.duration_s[e]


def test_valid_actions_respect_area_no_fly_and_budget(table: EdgeTable) -> None:
    grid = GridSpec((30, 30))
    free = np.zeros(grid.shape, dtype=bool)
    centre = np.array([[15.5, 15.5]])
    mask = valid_actions(table, grid, [0], centre, [1e9], free)[0]
    edges = table.action_table[0]
    assert mask.sum() == (edges >= 0).sum()  # hover in the middle: everything goes
    corner = valid_actions(table, grid, [0], np.array([[0.5, 0.5]]), [1e9], free)[0]
    assert 0 < corner.sum() < mask.sum()
    for a in np.flatnonzero(corner):  # every valid edge from the corner stays in the area
        _, inside = sample_cells(table, grid, edges[a : a + 1], np.array([[0.5, 0.5]]))
        assert inside[0]
    blocked = free.copy()
    blocked[15:18, 15:18] = True
    near = valid_actions(table, grid, [0], centre, [1e9], blocked)[0]
    assert near.sum() < mask.sum()
    median_j = float(np.median(table.energy_j[edges[edges >= 0]]))
    cheap = valid_actions(table, grid, [0], centre, [median_j], free)[0]
    assert 0 < cheap.sum() < mask.sum()
    assert not valid_actions(table, grid, [0], centre, [0.0], free).any()
    extra = np.full((1, table.n_actions), 1e9)
    assert not valid_actions(table, grid, [0], centre, [1e9], free, extra).any()


def _clear_by_every_sample(table: EdgeTable, grid: GridSpec, vertex: int, pos: np.ndarray,
                           blocked: np.ndarray) -> np.ndarray:
    """clear_actions for one node the slow way: every sample of every edge and of its brakes."""
    def clear(edge: int, start: np.ndarray) -> bool:
        flat, inside = sample_cells(table, grid, np.array([edge]), start[None, :])
        return bool(inside[0]) and not blocked.ravel()[flat[0][flat[0] >= 0]].any()
    out = np.zeros(table.n_actions, dtype=bool)
    for a, e in enumerate(table.action_table[vertex]):
        if e < 0 or not clear(int(e), pos):
            continue
        end = pos + table.displacement_m[e]
        brakes = table.brake_table[int(table.lattice.edge_to[e])]
        out[a] = any(clear(int(b), end) for b in brakes if b >= 0)
    return out


def test_clear_actions_among_no_fly_zones_match_every_sample(table: EdgeTable) -> None:
    # the bounding-box prune (a summed-area table of blocked cells) must decide exactly as looking
    # at every sample does: near, beside and far from no-fly zones, worlds with and without any
    rng = np.random.default_rng(5)
    grid = GridSpec((40, 25))
    n = 12
    blocked = np.zeros((n, *grid.shape), dtype=bool)
    for k in range(n - 2):  # the last two worlds have no blocked cells
        for _ in range(rng.integers(1, 5)):
            r, c = rng.integers(0, 36), rng.integers(0, 21)
            blocked[k, r:r + rng.integers(1, 6), c:c + rng.integers(1, 6)] = True
    vertex = rng.integers(0, table.lattice.n_vertices, n)
    pos = np.empty((n, 2))
    for k in range(n):  # a free cell within a few metres of a blocked one (anywhere without any)
        near = np.argwhere(blocked[k]) if blocked[k].any() else rng.uniform([0, 0], [40, 25], (1, 2))
        while True:
            pos[k] = np.clip(near[rng.integers(len(near))] + rng.uniform(-4.0, 5.0, 2), 0.5, [39.5, 24.5])
            if not blocked[k][tuple(grid.cell_of(pos[k]))]:
                break
    got = clear_actions(table, grid, vertex, pos, blocked)
    for k in range(n):
        want = _clear_by_every_sample(table, grid, int(vertex[k]), pos[k], blocked[k])
        assert np.array_equal(got[k], want), k
    refused_by_zones = clear_actions(table, grid, vertex, pos, np.zeros_like(blocked)) & ~got
    assert refused_by_zones[: n - 2].any(axis=1).sum() >= (n - 2) // 2  # the zones were in the way


def _random_search(worlds: list, table: EdgeTable, seed: int) -> tuple[SearchBatch, int]:
    sb = SearchBatch(worlds, table, SensorModel(), [np.random.default_rng(w.seed) for w in worlds])
    pick = np.random.default_rng(seed)
    steps = 0
    while True:
        m = sb.valid_mask()
        live = m.any(axis=1)
        if not live.any():
            return sb, steps
        a = np.array([pick.choice(np.flatnonzero(r)) if r.any() else -1 for r in m])
        sb.step(a)
        steps += 1


def test_random_searches_end_only_when_the_budget_is_spent(table: EdgeTable) -> None:
    worlds = [generate_world(s) for s in range(6)]
    sb, steps = _random_search(worlds, table, seed=1)
    # the braking rule means no vehicle is ever trapped at the boundary: every search ends
    # because no edge fits the energy left
    cheapest = table.energy_j.min()
    most = table.energy_j.max()
    assert np.all(sb.budget_left_j < most) and np.all(sb.budget_left_j >= 0)
    assert np.all(sb.steps >= SearchConfig().budget_j / most - 1)
    assert cheapest > 0 and steps > 40
    grid = worlds[0].grid
    assert grid.contains_ne(sb.position_ne_m).all()


def test_batch_reproduces_single_runs(table: EdgeTable) -> None:
    worlds = [generate_world(s) for s in range(3)]
    batch = SearchBatch(worlds, table, SensorModel(), [np.random.default_rng(100 + k) for k in range(3)])
    singles = [SearchBatch([w], table, SensorModel(), [np.random.default_rng(100 + k)])
               for k, w in enumerate(worlds)]
    pick = np.random.default_rng(7)
    for _ in range(25):
        m = batch.valid_mask()
        a = np.array([pick.choice(np.flatnonzero(r)) for r in m])
        res = batch.step(a)
        for k, single in enumerate(singles):
            np.testing.assert_array_equal(single.valid_mask()[0], m[k])
            r1 = single.step(a[k : k + 1])
            for field in res._fields:
                np.testing.assert_array_equal(getattr(r1, field)[0], getattr(res, field)[k], err_msg=field)
            np.testing.assert_array_equal(single.log_odds[0], batch.log_odds[k])
            np.testing.assert_array_equal(single.coverage[0], batch.coverage[k])


def test_invalid_action_is_rejected_and_changes_nothing(table: EdgeTable) -> None:
    world = generate_world(3)
    sb = SearchBatch([world], table, SensorModel(), [np.random.default_rng(0)])
    sb.budget_left_j[:] = table.energy_j.min() / 2  # nothing fits
    before = (sb.log_odds.copy(), sb.coverage.copy(), sb.vertex.copy(), sb.position_ne_m.copy())
    with pytest.raises(ValueError, match="action 0 is not valid in world 0"):
        sb.step([0])
    with pytest.raises(ValueError, match="one action per world"):
        sb.step([0, 1])
    for old, new in zip(before, (sb.log_odds, sb.coverage, sb.vertex, sb.position_ne_m), strict=True):
        np.testing.assert_array_equal(old, new)
    res = sb.step([-1])  # staying put is allowed and does nothing
    assert res.energy_j[0] == 0 and res.n_frames[0] == 0 and bool(res.done[0])


def test_found_targets_are_latched_and_counted(table: EdgeTable) -> None:
    cfg = WorldConfig(targets_min=25, targets_max=29)
    world = generate_world(5, cfg)
    # a perfect sensor: every reading is right, so flying over a target finds it in a few frames
    perfect = SensorModel(SensorConfig(centre_error=0.001, error_per_m_from_centre=0.0, min_error_rate=0.001))
    sb = SearchBatch([world], table, perfect, [np.random.default_rng(1)])
    pick = np.random.default_rng(2)
    total_new = 0
    while sb.valid_mask().any():
        res = sb.step([pick.choice(np.flatnonzero(sb.valid_mask()[0]))])
        total_new += int(res.newly_found[0])
        assert res.entropy_after_bits[0] <= res.entropy_before_bits[0] + 1e-6 or res.n_frames[0] > 0
    assert total_new == int(sb.n_found()[0]) > 0
    assert not (sb.found & ~world.target_mask).any()


def test_model_mismatch_true_camera_decides_what_is_seen(table: EdgeTable) -> None:
    world = generate_world(2)
    wide = SensorModel(SensorConfig(ref_half_width_m=4.5))
    a = SearchBatch([world], table, SensorModel(), [np.random.default_rng(0)])
    b = SearchBatch([world], table, SensorModel(), [np.random.default_rng(0)], true_sensor=wide)
    action = int(np.flatnonzero(a.valid_mask()[0])[0])
    a.step([action])
    b.step([action])
    assert (b.coverage > 0).sum() > (a.coverage > 0).sum()


def test_search_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="budget_j"):
        SearchConfig(budget_j=-1.0)
    with pytest.raises(ValueError, match="found_threshold"):
        SearchConfig(found_threshold=1.5)
