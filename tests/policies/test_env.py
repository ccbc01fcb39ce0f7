"""The single environment: gymnasium contract, episodes, invalid actions, worlds, flight parity."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from companion.core.observation import observation_from_context
from companion.core.search import EdgeTable
from companion.core.simulate import DEFAULT_BUDGET_J, SearchConfig
from companion.planners.base import PlanningContext
from companion.worlds import WorldConfig, generate_world, save_world
from policies.env import ENV_ID, SearchEnv
from policies.env_config import EnvConfig


def random_valid(info: dict, rng: np.random.Generator) -> int:
    return int(rng.choice(np.flatnonzero(info["action_mask"])))


def test_gymnasium_env_checker_passes(short_config: EnvConfig) -> None:
    env = gymnasium.make(ENV_ID, config=short_config)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are failures here
        check_env(env.unwrapped)
    env.close()


def test_spaces_follow_the_lattice(table: EdgeTable, short_config: EnvConfig) -> None:
    env = SearchEnv(short_config, table=table)
    assert env.action_space == gymnasium.spaces.Discrete(table.lattice.max_edges_per_vertex)
    shapes = {k: s.shape for k, s in env.observation_space.spaces.items()}
    assert shapes == {"maps": (9, 16, 16), "position": (2,), "previous_action": (80,), "vertex": (20,),
                      "action_mask": (80,)}
    assert list(shapes) == [e.name for e in env.layout.entries]


def test_episode_runs_until_the_budget_is_spent(table: EdgeTable) -> None:
    env = SearchEnv(EnvConfig(), table=table)  # the paper's budget
    obs, info = env.reset(seed=3)
    assert info["steps"] == 0 and info["budget_left_j"] == DEFAULT_BUDGET_J and info["step_energy_j"] == 0
    assert obs["previous_action"].sum() == 0
    rng = np.random.default_rng(0)
    total, steps, terms = 0.0, 0, 0.0
    while True:
        action = random_valid(info, rng)
        used = info["energy_used_j"]
        obs, reward, terminated, truncated, info = env.step(action)
        step_j = info["step_energy_j"]
        assert step_j > 0 and step_j == pytest.approx(info["energy_used_j"] - used)
        total += float(reward)
        terms += sum(info[k] for k in ("reward_entropy", "reward_coverage", "reward_cost", "reward_target"))
        steps += 1
        assert env.observation_space.contains(obs)
        assert obs["previous_action"][action] == 1.0
        np.testing.assert_array_equal(obs["action_mask"], info["action_mask"])
        if terminated:
            break
        assert not truncated
    assert not info["action_mask"].any() and 25 < steps < 120
    assert info["budget_left_j"] < table.energy_j.max() and info["steps"] == steps
    assert info["energy_used_j"] == pytest.approx(DEFAULT_BUDGET_J - info["budget_left_j"])
    assert total == pytest.approx(terms)
    assert 0 <= info["found"] <= info["n_targets"]
    assert info["search_efficiency_pct"] == pytest.approx(100.0 * info["found"] / info["n_targets"])
    assert 0 < info["coverage_pct"] <= 100 and 0 < info["entropy_reduction_pct"] < 100
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_same_seed_same_episode_and_seeds_differ(table: EdgeTable, short_config: EnvConfig) -> None:
    def run(seed: int) -> tuple[list[float], int]:
        env = SearchEnv(short_config, table=table)
        _, info = env.reset(seed=seed)
        rng, rewards = np.random.default_rng(1), []
        for _ in range(5):
            _, r, *_, info = env.step(random_valid(info, rng))
            rewards.append(float(r))
        return rewards, int(info["world_seed"])

    assert run(7) == run(7)
    assert run(7)[1] != run(8)[1]


def test_invalid_action_noop_changes_nothing_but_the_step_count(table: EdgeTable,
                                                                short_config: EnvConfig) -> None:
    env = SearchEnv(short_config, table=table)
    obs, info = env.reset(seed=0)
    obs, *_, info = env.step(random_valid(info, np.random.default_rng(0)))
    bad = int(np.flatnonzero(~info["action_mask"])[0]) if not info["action_mask"].all() else None
    for action in [a for a in (bad, -1, 10_000) if a is not None]:
        state = env.rows.batch.log_odds.copy(), env.rows.batch.position_ne_m.copy()
        obs2, reward, terminated, truncated, info2 = env.step(action)
        assert info2["invalid_action"] and reward == 0.0 and not terminated and not truncated
        np.testing.assert_array_equal(state[0], env.rows.batch.log_odds)
        np.testing.assert_array_equal(state[1], env.rows.batch.position_ne_m)
        for key in obs:
            np.testing.assert_array_equal(obs[key], obs2[key])
        assert info2["budget_left_j"] == info["budget_left_j"] and info2["steps"] == info["steps"] + 1
        info = info2


def test_invalid_action_penalty_is_charged(table: EdgeTable, short_config: EnvConfig) -> None:
    cfg = EnvConfig(lattice=short_config.lattice, search=short_config.search,
                    reward=short_config.reward.__class__(invalid_action_penalty=1.0))
    env = SearchEnv(cfg, table=table)
    env.reset(seed=0)
    assert env.step(-1)[1] == -1.0


def test_invalid_action_raise_names_it_and_changes_nothing(table: EdgeTable, short_config: EnvConfig) -> None:
    cfg = EnvConfig(lattice=short_config.lattice, search=short_config.search, invalid_action="raise")
    env = SearchEnv(cfg, table=table)
    _, info = env.reset(seed=0)
    before = env.rows.batch.log_odds.copy()
    with pytest.raises(ValueError, match="action -1 is not valid in world 0"):
        env.step(-1)
    with pytest.raises(ValueError, match="one integer"):
        env.step([1, 2])
    with pytest.raises(ValueError, match="integers"):
        env.step(1.5)
    np.testing.assert_array_equal(before, env.rows.batch.log_odds)
    assert env.step(random_valid(info, np.random.default_rng(0)))[4]["steps"] == 1


def test_step_before_reset_is_an_error(table: EdgeTable) -> None:
    with pytest.raises(RuntimeError, match="reset"):
        SearchEnv(table=table).step(0)


def test_max_steps_truncates(table: EdgeTable) -> None:
    env = SearchEnv(EnvConfig(max_steps=3), table=table)
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    flags = [env.step(random_valid(info, rng))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_a_world_list_is_cycled_and_seeds_pick_the_world(table: EdgeTable, short_config: EnvConfig) -> None:
    worlds = [generate_world(s) for s in (21, 22, 23)]
    env = SearchEnv(short_config, table=table, worlds=worlds)
    seeds = [env.reset()[1]["world_seed"] for _ in range(4)]
    assert seeds == [21, 22, 23, 21]
    assert env.reset(seed=2)[1]["world_seed"] == 23 and env.reset()[1]["world_seed"] == 21
    strided = SearchEnv(short_config, table=table, worlds=worlds, world_offset=1, world_stride=2)
    assert [strided.reset()[1]["world_seed"] for _ in range(3)] == [22, 21, 23]
    forced = env.reset(options={"world": worlds[1]})[1]
    assert forced["world_seed"] == 22
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"map": worlds[0]})


def test_world_files_from_the_config(tmp_path, table: EdgeTable) -> None:  # type: ignore[no-untyped-def]
    for s in (31, 32):
        save_world(generate_world(s), tmp_path / "worlds" / f"w{s}.npz")
    (tmp_path / "env.yaml").write_text("world_files: [worlds/w31.npz, worlds/w32.npz]\n"
                                       "search: {budget_j: 5000.0}\n")
    cfg = EnvConfig.from_yaml(tmp_path / "env.yaml")
    env = SearchEnv(cfg, table=table)
    assert [env.reset(seed=s)[1]["world_seed"] for s in (0, 1)] == [31, 32]
    with pytest.raises(ValueError, match=r"worlds\[0\] must be a World"):
        SearchEnv(cfg, table=table, worlds=[3])  # type: ignore[list-item]


def test_generated_worlds_follow_the_world_config(table: EdgeTable) -> None:
    cfg = EnvConfig(world=WorldConfig(rows=20, cols=25, random_no_fly=2),
                    search=SearchConfig(budget_j=5000.0))
    env = SearchEnv(cfg, table=table)
    env.reset(seed=4)
    assert env.rows.batch.grid.shape == (20, 25) and env.rows.batch.blocked.any()


def test_an_unstartable_world_is_a_clear_error(table: EdgeTable) -> None:
    cfg = EnvConfig(search=SearchConfig(budget_j=10.0))
    with pytest.raises(ValueError, match=r"no valid primitive at its start cell .* budget of 10.0 J"):
        SearchEnv(cfg, table=table).reset(seed=0)


def test_observation_equals_the_flight_daemons(table: EdgeTable, short_config: EnvConfig) -> None:
    env = SearchEnv(short_config, table=table)
    obs, info = env.reset(seed=5)
    rng = np.random.default_rng(3)
    for _ in range(4):
        action = random_valid(info, rng)
        obs, *_, info = env.step(action)
        b = env.rows.batch
        ctx = PlanningContext(b.grid, b.prob[0], b.worlds[0].prior, b.coverage[0], b.blocked[0],
                              int(b.vertex[0]), b.position_ne_m[0], float(b.budget_left_j[0]),
                              info["action_mask"], table, env.rows.sensor, previous_action=action)
        flight = observation_from_context(ctx, short_config.observation)
        for key in obs:
            np.testing.assert_array_equal(obs[key], flight[key], err_msg=key)
