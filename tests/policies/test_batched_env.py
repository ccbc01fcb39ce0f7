"""The batched environment gives exactly the transitions of N single environments (same seeds)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from companion.core.search import EdgeTable
from companion.core.simulate import SearchConfig
from companion.worlds import WorldConfig, generate_world
from policies.batched_env import BatchedSearchEnv
from policies.env import ENV_ID, SearchEnv
from policies.env_config import EnvConfig
from policies.env_core import PER_WORLD_STATE


def assert_same(a: Any, b: Any, path: str = "") -> None:
    """Exact equality of nested dicts / object arrays of dicts / arrays (keys included)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (path, set(a) ^ set(b))
        for k in a:
            assert_same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and a.shape == b.shape, path
        for x, y in zip(a, b, strict=True):
            assert (x is None) == (y is None), path
            if x is not None:
                assert_same(x, y, path)
    else:
        np.testing.assert_array_equal(a, b, err_msg=path)
        assert np.asarray(a).dtype == np.asarray(b).dtype, path


def singles(n: int, config: EnvConfig, table: EdgeTable, worlds: Any = None) -> SyncVectorEnv:
    """N single environments, each row's twin, under gymnasium's own same-step autoreset."""
    return SyncVectorEnv([lambda i=i: SearchEnv(config, table=table, worlds=worlds, world_offset=i,
                                                world_stride=n) for i in range(n)],
                         autoreset_mode=AutoresetMode.SAME_STEP)


def run_side_by_side(batched: BatchedSearchEnv, ref: SyncVectorEnv, seed: int | None, steps: int) -> int:
    out_b, out_r = batched.reset(seed=seed), ref.reset(seed=seed)
    for x, y in zip(out_b, out_r, strict=True):
        assert_same(x, y)
    rng, finished = np.random.default_rng(seed), 0
    info = out_b[1]
    for _ in range(steps):
        mask = info["action_mask"]
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
        if rng.random() < 0.1:
            actions[0] = -1  # an invalid action (noop) now and then
        out_b, out_r = batched.step(actions), ref.step(actions)
        for x, y in zip(out_b, out_r, strict=True):
            assert_same(x, y)
        info = out_b[4]
        finished += int((out_b[2] | out_b[3]).sum())
    return finished


def test_generated_worlds_match_single_envs_across_auto_resets(table: EdgeTable,
                                                               short_config: EnvConfig) -> None:
    n = 4
    batched = BatchedSearchEnv(n, short_config, table=table)
    finished = run_side_by_side(batched, singles(n, short_config, table), seed=11, steps=30)
    assert finished >= 2 * n  # every row went through at least two auto-resets


def test_world_list_truncation_and_no_fly_match_single_envs(table: EdgeTable) -> None:
    cfg = EnvConfig(search=SearchConfig(budget_j=9000.0), max_steps=5,
                    world=WorldConfig(random_no_fly=3, targets_avoid_no_fly=True))
    worlds = [generate_world(s, cfg.world) for s in range(5)]
    n = 3
    finished = run_side_by_side(BatchedSearchEnv(n, cfg, table=table, worlds=worlds),
                                singles(n, cfg, table, worlds), seed=2, steps=14)
    assert finished >= n


def test_auto_reset_convention(table: EdgeTable, short_config: EnvConfig) -> None:
    env = BatchedSearchEnv(2, short_config, table=table)
    single = SearchEnv(short_config, table=table)
    obs, info = env.reset(seed=0)
    s_obs, s_info = single.reset(seed=0)
    rng = np.random.default_rng(0)
    while True:
        a = np.array([rng.choice(np.flatnonzero(m)) for m in info["action_mask"]])
        obs, reward, term, _, info = env.step(a)
        s_obs, s_reward, s_term, _, s_info = single.step(int(a[0]))
        assert reward[0] == s_reward and term[0] == s_term
        if term[0]:
            break
    for key in s_obs:  # the finished episode's last observation is in final_obs ...
        np.testing.assert_array_equal(info["final_obs"][0][key], s_obs[key])
    assert info["_final_info"][0] and info["final_info"]["steps"][0] == s_info["steps"]
    assert info["final_info"]["step_energy_j"][0] == s_info["step_energy_j"] > 0
    assert info["step_energy_j"][0] == 0.0  # the next episode has flown nothing yet
    s_obs, s_info = single.reset()  # ... and obs / info already belong to the next episode
    for key in s_obs:
        np.testing.assert_array_equal(obs[key][0], s_obs[key])
    assert info["steps"][0] == 0 and info["world_seed"][0] == s_info["world_seed"]


def test_invalid_actions_under_raise_change_nothing(table: EdgeTable, short_config: EnvConfig) -> None:
    cfg = EnvConfig(lattice=short_config.lattice, search=short_config.search, invalid_action="raise")
    env = BatchedSearchEnv(3, cfg, table=table)
    _, info = env.reset(seed=1)
    before = {name: getattr(env.rows.batch, name).copy() for name in PER_WORLD_STATE}
    actions = np.array([np.flatnonzero(m)[0] for m in info["action_mask"]])
    actions[2] = -1
    with pytest.raises(ValueError, match="action -1 is not valid in world 2"):
        env.step(actions)
    for name, value in before.items():
        np.testing.assert_array_equal(value, getattr(env.rows.batch, name), err_msg=name)
    with pytest.raises(ValueError, match="3 integers"):
        env.step(np.zeros(2, dtype=np.int64))
    with pytest.raises(ValueError, match="3 integers"):
        env.step(np.zeros(3))


def test_bad_construction_and_seeds(table: EdgeTable, short_config: EnvConfig) -> None:
    with pytest.raises(ValueError, match="num_envs"):
        BatchedSearchEnv(0, short_config, table=table)
    mixed = [generate_world(0), generate_world(1, WorldConfig(rows=20))]
    with pytest.raises(ValueError, match="share a grid"):
        BatchedSearchEnv(2, short_config, table=table, worlds=mixed)
    env = BatchedSearchEnv(2, short_config, table=table)
    with pytest.raises(ValueError, match="list of 2 seeds"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match=r"seed\[1\]"):
        env.reset(seed=[1, -2])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.int64))
    obs, info = env.reset(seed=[5, None])
    assert env.observation_space.contains(obs) and info["_steps"].all()


def test_gymnasium_make_vec_gives_the_batched_env(short_config: EnvConfig) -> None:
    env = gymnasium.make_vec(ENV_ID, 3, vectorization_mode="vector_entry_point", config=short_config)
    assert isinstance(env.unwrapped, BatchedSearchEnv) and env.num_envs == 3
    obs, _ = env.reset(seed=0)
    assert obs["maps"].shape == (3, 9, 16, 16) and env.single_action_space.n == 80
    env.close()


def _comb_config() -> EnvConfig:
    """30 x 30 worlds whose rows 0-10 are no-fly but for 15 single free cells (row 5, odd columns),
    each walled in: a start drawn there offers no valid first primitive; rows 11-29 are free."""
    rects = [(0, 0, 5, 30), (6, 0, 11, 30)] + [(5, c, 6, c + 1) for c in range(0, 30, 2)]
    world = WorldConfig(no_fly_rects=tuple(rects))
    return EnvConfig(invalid_action="raise", world=world, search=SearchConfig(budget_j=3000.0))


def test_generated_worlds_with_a_walled_in_start_are_drawn_again(table: EdgeTable) -> None:
    import dataclasses

    from policies.env_core import WorldSource, offers_a_start

    config = _comb_config()
    world = generate_world(0, config.world)
    assert not offers_a_start(table, dataclasses.replace(world, start_cell=(5, 7)), config)  # the premise
    source = WorldSource(config.world)
    rng_seed = next(s for s in range(2000)  # a stream whose first world starts in a walled-in cell
                    if source.draw(np.random.default_rng(s), 0)[0].start_cell[0] == 5)
    redrawn, _ = source.draw(np.random.default_rng(rng_seed), 0, lambda w: offers_a_start(table, w, config))
    assert redrawn.start_cell[0] > 10
    env = BatchedSearchEnv(16, config)  # ~3 primitives per episode: hundreds of draws, none refused
    _, info = env.reset(seed=rng_seed)
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(150):
        mask = info["action_mask"]
        assert mask.any(axis=1).all()
        _, _, terminated, truncated, info = env.step((rng.random(mask.shape) * mask).argmax(axis=1))
        episodes += int((terminated | truncated).sum())
    assert episodes > 300
    given = dataclasses.replace(world, start_cell=(5, 7))  # a world given by the user is never replaced
    with pytest.raises(ValueError, match=r"offers no valid primitive at its start cell \(5, 7\)"):
        BatchedSearchEnv(1, config, worlds=[given]).reset(seed=0)
