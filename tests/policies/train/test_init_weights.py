"""Warm starts (``TrainConfig.init_weights``): a recurrent ff_gru network from a feed-forward
checkpoint computes exactly that network, and every refusal leaves the new network untouched."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from policies.train.checkpoint import (
    build_model,
    init_from_checkpoint,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from policies.train.config import TrainConfig
from policies.train.session import Session
from tests.policies.train.conftest import assert_same_greedy_episode, smoke_config, train_in_process


def _with_core(config: TrainConfig, core: str, **network: object) -> TrainConfig:
    return dataclasses.replace(config, network=dataclasses.replace(config.network, core=core, **network))


def _snapshot(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.state_dict().items()}


@pytest.mark.parametrize("core", ["ff_gru", "ff_lstm"])
def test_ff_memory_from_ff_weights_is_the_ff_network_over_an_episode(ff_checkpoint: Path, core: str) -> None:
    ckpt = load_checkpoint(ff_checkpoint)
    ff = model_from_checkpoint(ckpt).eval()
    config = _with_core(ckpt.config, core)
    torch.manual_seed(5)
    rec = build_model(config).eval()
    copied, fresh = init_from_checkpoint(rec, config, ff_checkpoint)
    assert sorted(fresh) == sorted(k for k in rec.state_dict() if k.startswith(("core.cell.", "core.proj.")))
    assert set(copied) == set(ckpt.model)
    visited = assert_same_greedy_episode(rec, ff, config.env, seed=3)
    assert len(visited) > 3
    assert all(float(st.abs().sum()) > 0 for _, st in visited), "the memory runs even while it adds nothing"


def test_seen_features_from_an_edge_network_are_that_network_over_an_episode(tmp_path: Path) -> None:
    """A network with the edge head's seen-cell features, warm-started from one without them,
    computes exactly its outputs (the new weights start at zero), and then learns them."""
    config = smoke_config(tmp_path / "edge")
    config = dataclasses.replace(config, network=dataclasses.replace(config.network, action_head="edge"))
    model, adam, counters = train_in_process(config, updates=2)
    path = save_checkpoint(config.run_dir, config, model, adam, counters, keep=1)
    seen = dataclasses.replace(config, network=dataclasses.replace(config.network, edge_seen_features=True),
                               run_dir=str(tmp_path / "seen"), init_weights=str(path))
    torch.manual_seed(9)
    net = build_model(seen).eval()
    _, fresh = init_from_checkpoint(net, seen, path)
    assert sorted(fresh) == ["edge_head.reach", "edge_head.seen_in.weight"]  # reach: a buffer of the lattice
    base = model_from_checkpoint(load_checkpoint(path)).eval()
    assert_same_greedy_episode(net, base, config.env, seed=4)
    trained, _, _ = train_in_process(dataclasses.replace(seen, init_weights=None), updates=2)
    assert float(trained.state_dict()["edge_head.seen_in.weight"].abs().sum()) > 0, "its weights learn"


def test_refusals_name_the_problem_and_leave_the_network_untouched(ff_checkpoint: Path,
                                                                   tmp_path: Path) -> None:
    config = _with_core(load_checkpoint(ff_checkpoint).config, "ff_gru")
    model = build_model(config)
    before = _snapshot(model)
    other_env = dataclasses.replace(config, env=dataclasses.replace(
        config.env, search=dataclasses.replace(config.env.search, budget_j=config.env.search.budget_j + 1.0)))
    with pytest.raises(ValueError, match=r"another environment \(env keys \['search'\]"):
        init_from_checkpoint(model, other_env, ff_checkpoint)
    # the reward changes no input or output of the network: a warm start may change it
    other_reward = dataclasses.replace(config, env=dataclasses.replace(
        config.env, reward=dataclasses.replace(config.env.reward, target_bonus_total=300.0)))
    assert init_from_checkpoint(build_model(other_reward), other_reward, ff_checkpoint)[0]
    wider = _with_core(config, "ff_gru", core_size=config.network.core_size * 2)
    wide_model = build_model(wider)
    wide_before = _snapshot(wide_model)
    with pytest.raises(ValueError, match=r"other shapes than this network's: \['fuse"):
        init_from_checkpoint(wide_model, wider, ff_checkpoint)
    with pytest.raises(ValueError, match=r"init_weights: no checkpoint at .*nope\.pt \(the run .* first"):
        init_from_checkpoint(model, config, tmp_path / "nope.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        init_from_checkpoint(model, config, tmp_path / "junk.pt")
    for got, want in ((model, before), (wide_model, wide_before)):
        assert all(torch.equal(v, want[k]) for k, v in got.state_dict().items())


def test_a_new_run_starts_from_init_weights_and_a_resumed_one_ignores_them(
        ff_checkpoint: Path, ff_gru_checkpoint: Path, tmp_path: Path) -> None:
    ff = load_checkpoint(ff_checkpoint)
    config = dataclasses.replace(_with_core(ff.config, "ff_gru"), run_dir=str(tmp_path / "warm"),
                                 init_weights=str(ff_checkpoint))
    session = Session(config, None, progress=False)
    own = session.model.state_dict()
    assert all(torch.equal(own[k], v) for k, v in ff.model.items())
    assert session.counters.env_steps == 0 and int(session.adam.step) == 0
    assert float(own["core.proj.weight"].abs().sum()) == 0.0

    trained = load_checkpoint(ff_gru_checkpoint)
    resumed_config = dataclasses.replace(trained.config, run_dir=str(tmp_path / "resumed"),
                                         init_weights=str(ff_checkpoint))
    resumed = Session(resumed_config, ff_gru_checkpoint, progress=False)
    assert all(torch.equal(resumed.model.state_dict()[k], v) for k, v in trained.model.items())
    assert resumed.counters.env_steps == trained.counters.env_steps > 0


def test_an_exported_policy_folder_starts_a_run_with_its_network(ff_gru_checkpoint: Path,
                                                                 ff_gru_policy: Path, tmp_path: Path) -> None:
    """A shipped policy can be fine-tuned without its run: the folder's network is copied whole."""
    ckpt = load_checkpoint(ff_gru_checkpoint)
    config = dataclasses.replace(ckpt.config, run_dir=str(tmp_path / "tune"), init_weights=str(ff_gru_policy),
                                 env=dataclasses.replace(ckpt.config.env, reward=dataclasses.replace(
                                     ckpt.config.env.reward, energy_weight_per_j=1e-3)))
    torch.manual_seed(11)
    model = build_model(config)
    copied, fresh = init_from_checkpoint(model, config, ff_gru_policy)
    assert fresh == [] and sorted(copied) == sorted(ckpt.model)
    assert all(torch.equal(v, ckpt.model[k]) for k, v in model.state_dict().items())
    session = Session(config, None, progress=False)
    assert all(torch.equal(session.model.state_dict()[k], v) for k, v in ckpt.model.items())


def test_a_policy_folder_of_another_environment_or_no_policy_is_refused(
        ff_gru_checkpoint: Path, ff_gru_policy: Path, tmp_path: Path) -> None:
    config = load_checkpoint(ff_gru_checkpoint).config
    other_env = dataclasses.replace(config, env=dataclasses.replace(
        config.env, search=dataclasses.replace(config.env.search, budget_j=config.env.search.budget_j + 1.0)))
    model = build_model(other_env)
    before = _snapshot(model)
    with pytest.raises(ValueError, match=r"another environment \(env keys \['search'\]"):
        init_from_checkpoint(model, other_env, ff_gru_policy)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"init_weights: .*empty is not a loadable policy folder .*manifest"):
        init_from_checkpoint(model, other_env, tmp_path / "empty")
    assert all(torch.equal(v, before[k]) for k, v in model.state_dict().items())
