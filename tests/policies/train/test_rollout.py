"""A worker's rollouts: gradients, episode boundaries (state reset, bootstrap values), seeding."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from policies.batched_env import BatchedSearchEnv
from policies.env_config import EnvConfig
from policies.train.checkpoint import build_model
from policies.train.config import TrainConfig
from policies.train.rollout import RolloutRunner
from tests.policies.train.conftest import smoke_config


def _runner(config: TrainConfig, seed: int = 0, steps: int | None = None) -> RolloutRunner:
    torch.manual_seed(0)
    model = build_model(config)
    env = BatchedSearchEnv(config.envs_per_worker, config.env)
    clip = config.optim.grad_clip_norm
    return RolloutRunner(env, model, config.loss, steps or config.rollout_steps, seed, clip)


def _with_env(config: TrainConfig, **env_changes: object) -> TrainConfig:
    return dataclasses.replace(config, env=dataclasses.replace(config.env, **env_changes))  # type: ignore[arg-type]


def test_gradients_cover_every_parameter_and_report_episodes(tmp_path: Path) -> None:
    runner = _runner(smoke_config(tmp_path))
    episodes = []
    for _ in range(3):
        grads, stats = runner.gradients()
        assert stats.env_steps == 8 * 4
        assert len(grads) == len(list(runner.model.parameters()))
        assert all(torch.isfinite(g).all() for g in grads)
        assert stats.grad_norm > 0
        episodes += stats.episodes
    assert episodes, "8 kJ episodes (~8 primitives) must end within 24 decisions"
    for ep in episodes:
        assert 0 <= ep.search_efficiency_pct <= 100 and ep.steps >= 1 and ep.n_targets >= 1


def test_truncation_bootstraps_from_the_final_observation_and_resets_the_state(tmp_path: Path) -> None:
    config = _with_env(smoke_config(tmp_path), max_steps=2)
    runner = _runner(config, steps=4)
    rollout, episodes = runner._collect()
    assert rollout.ends[:, 0].tolist() == [False, True, False, True]
    assert len(episodes) == 2 * config.envs_per_worker
    assert bool((rollout.next_values[1] != 0).all()), "V(final obs) after a truncation, not 0"
    assert not torch.equal(rollout.next_values[0], torch.zeros(4))
    assert not runner.state.any(), "every episode ended at the rollout's last step: the state is reset"


def test_terminated_episodes_bootstrap_from_zero(tmp_path: Path) -> None:
    search = dataclasses.replace(EnvConfig().search, budget_j=2500.0)
    config = _with_env(smoke_config(tmp_path), search=search)
    runner = _runner(config, steps=6)
    rollout, episodes = runner._collect()
    assert episodes
    ended = rollout.ends
    assert bool(ended.any())
    assert bool((rollout.next_values[ended] == 0).all())


def test_same_seed_same_gradients_other_seed_others(tmp_path: Path) -> None:
    config = smoke_config(tmp_path)
    g1, s1 = _runner(config, seed=5).gradients()
    g2, s2 = _runner(config, seed=5).gradients()
    g3, _ = _runner(config, seed=6).gradients()
    assert all(torch.equal(a, b) for a, b in zip(g1, g2, strict=True)) and s1 == s2
    assert not all(torch.equal(a, b) for a, b in zip(g1, g3, strict=True))


def test_rollout_carries_each_steps_energy_across_episode_ends(tmp_path: Path) -> None:
    search = dataclasses.replace(EnvConfig().search, budget_j=2500.0)
    config = _with_env(smoke_config(tmp_path), search=search)
    runner = _runner(config, steps=6)
    spent = torch.zeros(config.envs_per_worker, dtype=torch.float64)
    rollout, episodes = runner._collect()
    assert episodes and bool(rollout.ends.any())
    # every step flew a primitive (the last one of an episode too, from its final info) ...
    assert bool((rollout.energy_j > 0).all())
    # ... and an episode's steps add up to no more than its budget
    for t in range(rollout.energy_j.shape[0]):
        spent += rollout.energy_j[t].double()
        assert bool((spent <= 2500.0 + 1e-6).all())
        spent[rollout.ends[t]] = 0.0
    loss = dataclasses.replace(config.loss, discount_energy_j=900.0)
    energy_config = dataclasses.replace(config, loss=loss)
    grads, _ = _runner(energy_config, steps=6).gradients()
    assert all(torch.isfinite(g).all() for g in grads)
