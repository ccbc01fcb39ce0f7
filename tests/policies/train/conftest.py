"""Shared fixtures: a tiny training config, a briefly trained checkpoint and its exported policy."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from policies.batched_env import BatchedSearchEnv
from policies.env import SearchEnv
from policies.env_config import EnvConfig
from policies.networks import PolicyNet, obs_to_tensors
from policies.train.checkpoint import Counters, build_model, save_checkpoint
from policies.train.config import TrainConfig, shipped_config
from policies.train.rollout import RolloutRunner
from policies.train.shared_adam import AdamState, adam_step

REPO = Path(__file__).resolve().parents[3]
PAPER = REPO / "primitives" / "data" / "paper.json"
AGILE = REPO / "primitives" / "data" / "agile.json"


def smoke_config(run_dir: Path, **changes: object) -> TrainConfig:
    """The shipped smoke config (short episodes, small network) writing to run_dir."""
    config = TrainConfig.from_yaml(shipped_config("train_smoke"))
    return dataclasses.replace(config, run_dir=str(run_dir), **changes)  # type: ignore[arg-type]


def train_in_process(config: TrainConfig, updates: int) -> tuple[torch.nn.Module, AdamState, Counters]:
    """A few A3C updates with one in-process worker (what a worker process does, without processes)."""
    torch.manual_seed(config.seed)
    model = build_model(config)
    adam = AdamState.zeros_like(list(model.parameters()))
    local = build_model(config)
    env = BatchedSearchEnv(config.envs_per_worker, config.env)
    o = config.optim
    runner = RolloutRunner(env, local, config.loss, config.rollout_steps, config.seed, o.grad_clip_norm)
    counters = Counters(starts=1)
    for _ in range(updates):
        local.load_state_dict(model.state_dict())
        grads, stats = runner.gradients()
        adam_step(list(model.parameters()), grads, adam, o.lr, o.betas, o.eps)
        counters.env_steps += stats.env_steps
        counters.updates += 1
        counters.episodes += len(stats.episodes)
    return model, adam, counters


def _checkpoint(tmp: Path, core: str) -> Path:
    config = smoke_config(tmp / f"run_{core}")
    config = dataclasses.replace(config, network=dataclasses.replace(config.network, core=core))
    model, adam, counters = train_in_process(config, updates=3)
    return save_checkpoint(config.run_dir, config, model, adam, counters, keep=2)  # type: ignore[arg-type]


@pytest.fixture(scope="session")
def gru_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _checkpoint(tmp_path_factory.mktemp("ckpt"), "gru")


@pytest.fixture(scope="session")
def ff_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _checkpoint(tmp_path_factory.mktemp("ckpt"), "ff")


@pytest.fixture(scope="session")
def ff_gru_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _checkpoint(tmp_path_factory.mktemp("ckpt"), "ff_gru")


@pytest.fixture(scope="session")
def ff_gru_policy(ff_gru_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from policies.export import export_policy

    out = tmp_path_factory.mktemp("policy") / "ff_gru"
    export_policy(ff_gru_checkpoint, out)
    return out


@pytest.fixture(scope="session")
def gru_policy(gru_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from policies.export import export_policy

    out = tmp_path_factory.mktemp("policy") / "gru"
    export_policy(gru_checkpoint, out)
    return out


@pytest.fixture(scope="session")
def ff_policy(ff_checkpoint: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from policies.export import export_policy

    out = tmp_path_factory.mktemp("policy") / "ff"
    export_policy(ff_checkpoint, out)
    return out


def assert_same_greedy_episode(net: PolicyNet, base: PolicyNet, env_config: EnvConfig,
                               seed: int) -> list[tuple[dict[str, np.ndarray], torch.Tensor]]:
    """Fly one greedy episode of ``net``, asserting at every decision that its logits, valid
    logits and value equal ``base``'s (each network carrying its own state); returns each
    decision's observation and ``net``'s state after it."""
    env = SearchEnv(env_config)
    obs, _ = env.reset(seed=seed)
    state, base_state, done = net.initial_state(1), base.initial_state(1), False
    visited = []
    while not done:
        x = obs_to_tensors({k: v[None] for k, v in obs.items()})
        with torch.no_grad():
            got, want = net.forward_obs(x, state), base.forward_obs(x, base_state)
        assert torch.equal(got.logits, want.logits) and torch.equal(got.value, want.value)
        assert torch.equal(got.valid_logits, want.valid_logits)
        state, base_state = got.state, want.state
        visited.append((obs, state))
        action = int(torch.argmax(got.logits.masked_fill(x["action_mask"] < 0.5, -1e9)))
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    return visited
