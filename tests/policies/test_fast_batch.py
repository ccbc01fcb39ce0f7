"""The environments' FastSearchBatch makes exactly SearchBatch's transitions (same seeds -> same
results, bit for bit), and the world pool keeps episodes reproducible from their seeds."""

from __future__ import annotations

import numpy as np
import pytest

from companion.core.search import (
    EdgeTable,
    _samples,
    clear_actions,
    drop_repeats,
    sample_cells,
    valid_actions,
)
from companion.core.sensor import SensorConfig, SensorModel
from companion.core.simulate import SearchBatch, SearchConfig
from companion.worlds import WorldConfig, WorldPool, generate_world
from policies.batched_env import BatchedSearchEnv
from policies.env import SearchEnv
from policies.env_config import EnvConfig
from policies.env_core import ClearMemo, FastSearchBatch, SearchRows, WorldSource, replace_worlds


def _worlds(seeds: range, no_fly_every: int = 0) -> list:
    plain, blocked = WorldConfig(), WorldConfig(random_no_fly=3)
    return [generate_world(s, blocked if no_fly_every and k % no_fly_every == 0 else plain)
            for k, s in enumerate(seeds)]


def _assert_same_state(fast: FastSearchBatch, ref: SearchBatch) -> None:
    for name in ("log_odds", "coverage", "found", "vertex", "position_ne_m", "budget_left_j",
                 "energy_used_j"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(fast.prob, ref.prob)
    np.testing.assert_array_equal(fast.entropy_bits(), ref.entropy_bits())
    np.testing.assert_array_equal(fast.valid_mask(), ref.valid_mask())


@pytest.mark.parametrize("sensors", ["same", "mismatch"])
def test_fast_batch_steps_exactly_like_search_batch(table: EdgeTable, sensors: str) -> None:
    worlds = _worlds(range(40, 46), no_fly_every=2)  # rows with and without no-fly zones
    sensor = SensorModel(SensorConfig())
    true_sensor = SensorModel(SensorConfig(centre_error=0.05)) if sensors == "mismatch" else None
    cfg = SearchConfig(budget_j=12_000.0)
    fast = FastSearchBatch(worlds, table, sensor, [np.random.default_rng(s) for s in range(6)], cfg,
                           true_sensor)
    ref = SearchBatch(worlds, table, sensor, [np.random.default_rng(s) for s in range(6)], cfg, true_sensor)
    rng = np.random.default_rng(0)
    _assert_same_state(fast, ref)
    for step in range(40):
        mask = ref.valid_mask()
        if not mask.any(axis=1).all():
            break
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
        if step % 7 == 3:
            actions[1] = -1  # a row that stays
        a, b = fast.step(actions), ref.step(actions)
        for name, x, y in zip(a._fields, a, b, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {step}: {name}")
        _assert_same_state(fast, ref)
    assert step > 5
    assert int(ref.n_found().sum()) > 0  # readings did change beliefs enough to find targets


def test_replaced_rows_continue_like_a_fresh_batch(table: EdgeTable) -> None:
    worlds = _worlds(range(6))
    sensor = SensorModel(SensorConfig())
    fast = FastSearchBatch(worlds[:3], table, sensor, [np.random.default_rng(s) for s in range(3)])
    rng = np.random.default_rng(1)
    for _ in range(3):
        fast.step([rng.choice(np.flatnonzero(m)) for m in fast.valid_mask()])
    rows = np.array([0, 2])
    new = [worlds[4], worlds[5]]
    replace_worlds(fast, rows, new, [np.random.default_rng(7), np.random.default_rng(8)])
    fresh_mask = valid_actions(table, fast.grid, [0, 0], fast.position_ne_m[rows], fast.budget_left_j[rows],
                               fast.blocked[rows])
    fast.rows_replaced(rows, fresh_mask)
    ref = SearchBatch(new, table, sensor, [np.random.default_rng(7), np.random.default_rng(8)])
    for _ in range(4):
        mask = fast.valid_mask()
        np.testing.assert_array_equal(mask[rows], ref.valid_mask())
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
        a, b = fast.step(actions), ref.step(actions[rows])
        np.testing.assert_array_equal(a.entropy_after_bits[rows], b.entropy_after_bits)
        np.testing.assert_array_equal(a.footprint_prior_mass[rows], b.footprint_prior_mass)
        np.testing.assert_array_equal(fast.prob[rows], ref.prob)


def test_clear_memo_matches_clear_actions(table: EdgeTable) -> None:
    world = generate_world(3)
    memo = ClearMemo(table, world.grid, max_entries=10)
    rng = np.random.default_rng(2)
    vertex = rng.integers(0, table.lattice.n_vertices, size=12)
    pos = world.grid.center_of(rng.integers(0, 30, size=(12, 2)))
    free = np.zeros(world.grid.shape, dtype=bool)
    want = clear_actions(table, world.grid, vertex, pos, free)
    assert want.any() and not want.all()
    np.testing.assert_array_equal(memo.clear_rows(vertex[:8], pos[:8]), want[:8])
    assert len(memo) == 8
    np.testing.assert_array_equal(memo.clear_rows(vertex[:4], pos[:4]), want[:4])  # from the memo
    assert len(memo) == 8
    np.testing.assert_array_equal(memo.clear_rows(vertex[6:], pos[6:]), want[6:])  # over the limit
    assert len(memo) == 4  # started again with the 4 new nodes


def test_world_pool_picks_by_seed_and_rejects_bad_input() -> None:
    pool = WorldPool.generate(3, seed=10)
    assert [w.seed for w in pool.worlds] == [10, 11, 12]
    assert pool.pick(4) is pool.worlds[1]
    np.testing.assert_array_equal(pool.worlds[2].prior, generate_world(12).prior)
    with pytest.raises(ValueError, match="pool size"):
        WorldPool.generate(0)
    with pytest.raises(ValueError, match="pool seed"):
        WorldPool.generate(2, seed=-1)
    with pytest.raises(ValueError, match="another world config"):
        WorldSource(WorldConfig(rows=20), pool=pool)
    with pytest.raises(ValueError, match="world_pool must be"):
        SearchEnv(EnvConfig(), world_pool=[generate_world(0)])  # type: ignore[arg-type]


def test_pooled_batch_matches_pooled_single_envs(table: EdgeTable, short_config: EnvConfig) -> None:
    pool = WorldPool.generate(5, seed=100, config=short_config.world)
    n = 3
    batched = BatchedSearchEnv(n, short_config, table=table, world_pool=pool)
    singles = [SearchEnv(short_config, table=table, world_pool=pool) for _ in range(n)]
    _, info = batched.reset(seed=5)
    single_infos = [env.reset(seed=5 + i)[1] for i, env in enumerate(singles)]
    rng = np.random.default_rng(3)
    ends = 0
    for _ in range(25):
        assert [i["world_seed"] for i in single_infos] == info["world_seed"].tolist()
        assert set(info["world_seed"].tolist()) <= {100, 101, 102, 103, 104}
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in info["action_mask"]])
        obs, reward, term, trunc, info = batched.step(actions)
        for i, env in enumerate(singles):
            o, r, te, tr, single_infos[i] = env.step(actions[i])
            assert r == reward[i] and te == term[i] and tr == trunc[i]
            if te or tr:
                ends += 1
                for k, v in o.items():
                    np.testing.assert_array_equal(v, info["final_obs"][i][k])
                o, single_infos[i] = env.reset()
            for k, v in o.items():
                np.testing.assert_array_equal(v, obs[k][i], err_msg=k)
    assert ends >= n


def test_search_rows_share_one_memo_across_episodes(table: EdgeTable, short_config: EnvConfig) -> None:
    env = SearchEnv(short_config, table=table)
    env.reset(seed=0)
    memo = env.rows.batch.memo
    env.reset()
    assert env.rows.batch.memo is memo
    rows = SearchRows(short_config, table, WorldSource(short_config.world), [generate_world(1)],
                      [np.random.default_rng(0)], memo)
    assert rows.batch.memo is memo


def _drop_repeats_by_pairs(flat: np.ndarray) -> np.ndarray:
    """The all-pairs rule drop_repeats replaced: an entry equal to any earlier one is a repeat."""
    same = flat[..., :, None] == flat[..., None, :]
    earlier = np.tril(np.ones((flat.shape[-1], flat.shape[-1]), dtype=bool), k=-1)
    return np.where(np.any(same & earlier, axis=-1), -1, flat).astype(np.int64)


def test_drop_repeats_equals_the_all_pairs_rule(table: EdgeTable) -> None:
    rng = np.random.default_rng(5)
    for shape in [(64, 97), (3, 5, 40), (7, 2), (4, 1), (0, 9), (12,)]:
        flat = rng.integers(-1, 12, size=shape)
        np.testing.assert_array_equal(drop_repeats(flat), _drop_repeats_by_pairs(flat), err_msg=str(shape))
    world = generate_world(0)
    edges = rng.integers(0, table.lattice.n_edges, size=200)
    starts = world.grid.center_of(rng.integers(5, 25, size=(200, 2)))
    flat, _ = _samples(table, world.grid, edges, starts)
    centres, _ = sample_cells(table, world.grid, edges, starts)
    assert (flat >= 0).sum() > (centres >= 0).sum() > 0  # real edges do repeat cells
    np.testing.assert_array_equal(centres, _drop_repeats_by_pairs(flat))
