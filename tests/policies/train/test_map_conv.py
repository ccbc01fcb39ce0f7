"""The network's optional convolutional map path (``NetworkConfig.map_conv``): its config is
checked, a network with it warm-started from one without it computes that network exactly, its
weights then learn, and an exported policy with it flies in the flight loader as trained."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from companion.configs import load_config
from companion.planners.learned import load_policy
from policies.env import SearchEnv
from policies.export import export_policy
from policies.networks import MapConvPath, NetworkConfig, obs_to_tensors
from policies.train.checkpoint import (
    build_model,
    init_from_checkpoint,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from policies.train.config import TrainConfig
from tests.policies.train.conftest import assert_same_greedy_episode, train_in_process


def _with_conv(config: TrainConfig, widths: list[int], run_dir: Path) -> TrainConfig:
    network = dataclasses.replace(config.network, map_conv=tuple(widths))
    return dataclasses.replace(config, network=network, run_dir=str(run_dir))


@pytest.mark.parametrize("bad", [[0], [8, -1], "16", [1.5], None])
def test_a_bad_map_conv_is_refused_naming_the_key(bad: object) -> None:
    with pytest.raises(ValueError, match=r"^map_conv(\[\d\])?: must be (a list|an integer|> 0), got"):
        load_config(NetworkConfig, {"map_conv": bad})


def test_map_conv_round_trips_and_defaults_to_none() -> None:
    assert NetworkConfig().map_conv == ()
    config = NetworkConfig.from_dict({"map_conv": [16, 32]})
    assert config.map_conv == (16, 32) and config.to_dict()["map_conv"] == [16, 32]
    assert NetworkConfig.from_dict(config.to_dict()) == config
    # a config written before the option existed reads as the network without the path
    old = NetworkConfig().to_dict()
    old.pop("map_conv")
    assert NetworkConfig.from_dict(old) == NetworkConfig()


def test_the_path_shrinks_the_window_by_two_per_strided_layer() -> None:
    path = MapConvPath((9, 16, 16), (8, 12, 4), 32)
    assert path.out.in_features == 4 * 4 * 4
    x = torch.rand(3, 9, 16, 16)
    assert path(x, torch.zeros(3, 32)).shape == (3, 32)
    odd = MapConvPath((9, 15, 15), (8, 12), 32)
    assert odd.out.in_features == 12 * 8 * 8
    assert odd(torch.rand(2, 9, 15, 15), torch.zeros(2, 32)).shape == (2, 32)


def test_a_conv_network_warm_started_without_it_is_that_network_then_learns_it(
        ff_gru_checkpoint: Path, tmp_path: Path) -> None:
    base_ckpt = load_checkpoint(ff_gru_checkpoint)
    base = model_from_checkpoint(base_ckpt).eval()
    config = _with_conv(base_ckpt.config, [8, 8], tmp_path / "conv")
    torch.manual_seed(5)
    net = build_model(config).eval()
    copied, fresh = init_from_checkpoint(net, config, ff_gru_checkpoint)
    assert sorted(fresh) == ["conv_path.conv.0.bias", "conv_path.conv.0.weight", "conv_path.conv.2.bias",
                             "conv_path.conv.2.weight", "conv_path.out.weight"]
    assert set(copied) == set(base_ckpt.model)
    assert float(net.state_dict()["conv_path.out.weight"].abs().sum()) == 0.0
    assert_same_greedy_episode(net, base, config.env, seed=4)
    trained, _, _ = train_in_process(config, updates=2)
    assert float(trained.state_dict()["conv_path.out.weight"].abs().sum()) > 0, "its weights learn"


def test_an_exported_conv_policy_flies_as_trained(ff_gru_checkpoint: Path, tmp_path: Path) -> None:
    ckpt = load_checkpoint(ff_gru_checkpoint)
    config = _with_conv(ckpt.config, [8, 8], tmp_path / "run")
    model, adam, counters = train_in_process(config, updates=2)
    with torch.no_grad():  # make the path matter for sure
        model.conv_path.out.weight.normal_(0.0, 0.5)
    path = save_checkpoint(config.run_dir, config, model, adam, counters, keep=1)
    export_policy(path, tmp_path / "pol")
    policy = load_policy(tmp_path / "pol")  # the golden pair replays exactly
    env = SearchEnv(config.env)
    obs, _ = env.reset(seed=9)
    net = model.eval()
    state, net_state, done, steps = policy.initial_state(), net.initial_state(1), False, 0
    while not done and steps < 12:
        action, state = policy.act(obs, state)
        x = obs_to_tensors({k: v[None] for k, v in obs.items()})
        with torch.no_grad():
            out = net.forward_obs(x, net_state)
        net_state = out.state
        assert action == int(torch.argmax(out.logits.masked_fill(x["action_mask"] < 0.5, -1e9)))
        obs, _, terminated, truncated, _ = env.step(action)
        done, steps = terminated or truncated, steps + 1
