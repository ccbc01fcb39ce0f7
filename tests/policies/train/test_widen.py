"""Widened warm starts (``TrainConfig.init_widen``): a wider network started from a trained
narrower one computes that network's outputs over a whole episode, then learns to use its new
units; sources that do not fit are refused by name with the new network untouched."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from companion.configs import replace_config
from policies.env import SearchEnv
from policies.networks import obs_to_tensors
from policies.train.checkpoint import (
    build_model,
    init_from_checkpoint,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from policies.train.config import TrainConfig
from policies.train.widen import embed
from tests.policies.train.conftest import smoke_config, train_in_process


def _trained(tmp_path: Path, core: str) -> tuple[TrainConfig, Path]:
    config = smoke_config(tmp_path / f"narrow_{core}")
    config = dataclasses.replace(config, network=dataclasses.replace(
        config.network, core=core, action_head="edge", action_hidden=8))
    model, adam, counters = train_in_process(config, updates=2)
    return config, save_checkpoint(config.run_dir, config, model, adam, counters, keep=1)


def _wider(config: TrainConfig, path: Path, tmp_path: Path, core_size: int = 48,
           action_hidden: int = 12) -> TrainConfig:
    network = dataclasses.replace(config.network, core_size=core_size, action_hidden=action_hidden)
    return dataclasses.replace(config, run_dir=str(tmp_path / "wide"), init_weights=str(path),
                               init_widen=True, network=network)


@pytest.mark.parametrize("core", ["ff_gru", "lstm"])
def test_a_widened_network_flies_the_narrow_ones_episode(core: str, tmp_path: Path) -> None:
    config, path = _trained(tmp_path, core)
    narrow = model_from_checkpoint(load_checkpoint(path)).eval()
    wide_config = _wider(config, path, tmp_path)
    torch.manual_seed(3)
    wide = build_model(wide_config).eval()
    copied, fresh = init_from_checkpoint(wide, wide_config, path)
    assert fresh == [] and set(copied) == set(narrow.state_dict())
    env = SearchEnv(config.env)
    obs, _ = env.reset(seed=5)
    s_wide, s_narrow, done, steps = wide.initial_state(1), narrow.initial_state(1), False, 0
    while not done:
        x = obs_to_tensors({k: v[None] for k, v in obs.items()})
        with torch.no_grad():
            got, want = wide.forward_obs(x, s_wide), narrow.forward_obs(x, s_narrow)
        for a, b in ((got.logits, want.logits), (got.valid_logits, want.valid_logits),
                     (got.value, want.value)):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
        s_wide, s_narrow = got.state, want.state
        action = int(torch.argmax(want.logits.masked_fill(x["action_mask"] < 0.5, -1e9)))
        obs, _, terminated, truncated, _ = env.step(action)
        done, steps = terminated or truncated, steps + 1
    assert steps > 3
    h_old, h_new = s_narrow.shape[1] // (2 if core == "lstm" else 1), 48
    torch.testing.assert_close(s_wide[:, :h_old], s_narrow[:, :h_old], rtol=1e-5, atol=1e-5)
    assert float(s_wide[:, h_old:h_new].abs().sum()) > 0, "the new units run while they add nothing"


def test_the_new_units_learn(tmp_path: Path) -> None:
    config, path = _trained(tmp_path, "ff_gru")
    wide_config = _wider(config, path, tmp_path)
    torch.manual_seed(4)
    start = build_model(wide_config)
    init_from_checkpoint(start, wide_config, path)
    new_cols = start.state_dict()["value_head.weight"][:, 32:]
    assert float(new_cols.abs().sum()) == 0.0
    trained, _, _ = train_in_process(wide_config, updates=2)
    assert float(trained.state_dict()["value_head.weight"][:, 32:].abs().sum()) > 0


def test_refusals_name_the_problem_and_leave_the_network_untouched(tmp_path: Path) -> None:
    config, path = _trained(tmp_path, "ff_gru")
    narrower = _wider(config, path, tmp_path, core_size=16, action_hidden=8)
    net = build_model(narrower)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    too_big = r"other shapes than this network's: \['fuse.*\(larger than this network's\)"
    with pytest.raises(ValueError, match=too_big):
        init_from_checkpoint(net, narrower, path)
    wider_no_flag = dataclasses.replace(_wider(config, path, tmp_path), init_widen=False)
    with pytest.raises(ValueError, match="init_widen: true embeds a narrower network"):
        init_from_checkpoint(build_model(wider_no_flag), wider_no_flag, path)
    assert all(torch.equal(before[k], v) for k, v in net.state_dict().items())
    with pytest.raises(ValueError, match="init_widen needs init_weights"):
        dataclasses.replace(config, init_widen=True)
    with pytest.raises(ValueError, match="init_widen: must be true or false, got 'yes'"):
        replace_config(config, init_weights=str(path), init_widen="yes")


def test_embed_keeps_each_gate_block_apart() -> None:
    old = torch.arange(6.0).reshape(6, 1) + 1.0   # 3 gates x 2 units, 1 input
    fresh = torch.full((9, 2), 7.0)                # 3 gates x 3 units, 2 inputs
    out = embed("core.cell.weight_ih", old, fresh, cell_gates=3)
    for g in range(3):
        torch.testing.assert_close(out[3 * g:3 * g + 2, :1], old[2 * g:2 * g + 2])
        assert torch.equal(out[3 * g:3 * g + 2, 1:], torch.zeros(2, 1))   # old units ignore new inputs
        assert torch.equal(out[3 * g + 2], torch.full((2,), 7.0))          # new unit: fresh
    with pytest.raises(ValueError, match="does not fit inside"):
        embed("fuse.0.weight", torch.zeros(3, 3), torch.zeros(2, 3))
