"""The observation's optional budget input (``ObservationConfig.budget_scale_j``) through the
network, a warm start, the export and the flight loader: a network with it starts as the one
without it, learns it, and an exported policy is fed it in flight."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from companion.planners.learned import load_policy
from policies.env import SearchEnv
from policies.export import export_policy
from policies.networks import obs_to_tensors
from policies.train.checkpoint import (
    build_model,
    init_from_checkpoint,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from policies.train.config import TrainConfig
from tests.policies.train.conftest import assert_same_greedy_episode, train_in_process


def _with_budget(config: TrainConfig, scale_j: float, run_dir: Path) -> TrainConfig:
    obs = dataclasses.replace(config.env.observation, budget_scale_j=scale_j)
    env = dataclasses.replace(config.env, observation=obs)
    return dataclasses.replace(config, env=env, run_dir=str(run_dir))


def test_a_budget_network_warm_started_without_it_is_that_network_then_learns_it(
        ff_gru_checkpoint: Path, tmp_path: Path) -> None:
    base_ckpt = load_checkpoint(ff_gru_checkpoint)
    base = model_from_checkpoint(base_ckpt).eval()
    config = _with_budget(base_ckpt.config, base_ckpt.config.env.search.budget_j, tmp_path / "bud")
    torch.manual_seed(3)
    net = build_model(config).eval()
    copied, fresh = init_from_checkpoint(net, config, ff_gru_checkpoint)
    assert sorted(fresh) == [f"budget_path.{k}" for k in ("encoder.bias", "encoder.weight", "out.weight")]
    assert set(copied) == set(base_ckpt.model)
    visited = assert_same_greedy_episode(net, base, config.env, seed=2)
    assert all(obs["budget"].shape == (1,) for obs, _ in visited)
    budgets = [float(obs["budget"][0]) for obs, _ in visited]
    assert budgets[0] == 1.0 and budgets == sorted(budgets, reverse=True) and budgets[-1] < 0.5
    trained, _, _ = train_in_process(config, updates=2)
    assert float(trained.state_dict()["budget_path.out.weight"].abs().sum()) > 0, "its weights learn"
    x = obs_to_tensors({k: v[None] for k, v in visited[-1][0].items() if k != "budget"})
    with pytest.raises(ValueError, match="budget entry: it is missing"):
        net.forward_obs(x, net.initial_state(1))


def test_a_warm_start_refuses_a_budget_of_another_scale(ff_gru_checkpoint: Path, tmp_path: Path) -> None:
    ckpt = load_checkpoint(ff_gru_checkpoint)
    first = _with_budget(ckpt.config, 5000.0, tmp_path / "a")
    model, adam, counters = train_in_process(first, updates=1)
    path = save_checkpoint(first.run_dir, first, model, adam, counters, keep=1)
    other = _with_budget(ckpt.config, 6000.0, tmp_path / "b")
    net = build_model(other)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    with pytest.raises(ValueError, match=r"another environment \(env keys \['observation'\]"):
        init_from_checkpoint(net, other, path)
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())
    # and a network without the input cannot start from one that had it
    with pytest.raises(ValueError, match=r"another environment \(env keys \['observation'\]"):
        init_from_checkpoint(build_model(ckpt.config), ckpt.config, path)


def test_an_exported_budget_policy_is_fed_the_budget_by_the_flight_loader(ff_gru_checkpoint: Path,
                                                                          tmp_path: Path) -> None:
    ckpt = load_checkpoint(ff_gru_checkpoint)
    config = _with_budget(ckpt.config, ckpt.config.env.search.budget_j, tmp_path / "run")
    model, adam, counters = train_in_process(config, updates=3)
    with torch.no_grad():  # make the budget matter for sure
        model.budget_path.out.weight.normal_(0.0, 1.0)
    path = save_checkpoint(config.run_dir, config, model, adam, counters, keep=1)
    manifest = export_policy(path, tmp_path / "pol")
    names = [e["name"] for e in manifest["observation_layout"]["entries"]]
    assert names == ["maps", "position", "previous_action", "vertex", "budget", "action_mask"]
    policy = load_policy(tmp_path / "pol")  # the golden pair (with its budget) replays exactly
    assert policy.input_keys == ("maps", "position", "previous_action", "vertex", "budget")
    env = SearchEnv(config.env)
    obs, _ = env.reset(seed=7)
    net = model.eval()
    acts = set()
    for b in np.linspace(0.0, 1.0, 11):
        o = {**obs, "budget": np.array([b], dtype=np.float32)}
        action, _ = policy.act(o, policy.initial_state())
        x = obs_to_tensors({k: v[None] for k, v in o.items()})
        with torch.no_grad():
            logits = net.forward_obs(x, net.initial_state(1)).logits.masked_fill(x["action_mask"] < 0.5, -1e9)
        assert action == int(torch.argmax(logits))
        acts.add(action)
    assert len(acts) > 1, "the exported module reads the budget"
