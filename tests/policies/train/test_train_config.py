"""Training config, the LR schedule and the shared Adam."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from policies.train.checkpoint import differing_keys
from policies.train.config import OptimConfig, TrainConfig, shipped_config, shipped_config_names
from policies.train.schedule import lr_at
from policies.train.session import current_lr, worker_seed
from policies.train.shared_adam import AdamState, adam_step


def test_linear_schedule_values() -> None:
    f = [lr_at("linear", 1e-3, 1e-4, 0, 1000, s) for s in (0, 500, 1000, 5000)]
    assert f == pytest.approx([1e-3, 5.5e-4, 1e-4, 1e-4])


def test_cosine_schedule_values() -> None:
    f = [lr_at("cosine", 1e-3, 1e-4, 0, 1000, s) for s in (0, 500, 1000)]
    assert f == pytest.approx([1e-3, 5.5e-4, 1e-4])
    want = 1e-4 + 9e-4 * (1 + math.cos(math.pi / 4)) / 2
    assert lr_at("cosine", 1e-3, 1e-4, 0, 1000, 250) == pytest.approx(want)


def test_warmup_then_decay_and_constant() -> None:
    assert lr_at("linear", 1e-3, 1e-4, 100, 1100, 0) == pytest.approx(1e-4)
    assert lr_at("linear", 1e-3, 1e-4, 100, 1100, 50) == pytest.approx(5.5e-4)
    assert lr_at("linear", 1e-3, 1e-4, 100, 1100, 100) == pytest.approx(1e-3)
    assert lr_at("linear", 1e-3, 1e-4, 100, 1100, 600) == pytest.approx(5.5e-4)
    assert lr_at("constant", 1e-3, 1e-4, 0, 1000, 999_999) == pytest.approx(1e-3)


def test_schedule_never_collapses() -> None:
    """The reference's schedule fell to ~2e-8 after one episode; ours stays in [lr_final, lr]."""
    for kind in ("linear", "cosine", "constant"):
        for s in range(0, 20_000, 137):
            assert 1e-5 - 1e-18 <= lr_at(kind, 1e-4, 1e-5, 500, 10_000, s) <= 1e-4 + 1e-18


def test_schedule_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="unknown lr schedule"):
        lr_at("step", 1e-3, 1e-4, 0, 10, 0)
    with pytest.raises(ValueError, match="warmup_env_steps"):
        lr_at("linear", 1e-3, 1e-4, 10, 10, 0)


def test_current_lr_follows_the_config() -> None:
    config = TrainConfig(total_env_steps=1000, optim=OptimConfig(lr=1e-3, lr_final=1e-4))
    assert current_lr(config, 0) == pytest.approx(1e-3)
    assert current_lr(config, 1000) == pytest.approx(1e-4)


def test_adam_step_matches_torch_adam() -> None:
    torch.manual_seed(0)
    ours = [torch.randn(4, 3), torch.randn(5)]
    ref = [torch.nn.Parameter(p.clone()) for p in ours]
    opt = torch.optim.Adam(ref, lr=1e-2, betas=(0.9, 0.99), eps=1e-8)
    state = AdamState.zeros_like(ours).share_memory()
    for k in range(5):
        grads = [torch.randn_like(p) * (k + 1) for p in ours]
        adam_step(ours, grads, state, 1e-2, (0.9, 0.99), 1e-8)
        for p, g in zip(ref, grads, strict=True):
            p.grad = g.clone()
        opt.step()
    for a, b in zip(ours, ref, strict=True):
        assert torch.allclose(a, b.detach(), atol=1e-6)
    assert int(state.step) == 5


def test_adam_state_round_trip_and_mismatch() -> None:
    params = [torch.zeros(3)]
    state = AdamState.zeros_like(params)
    adam_step(params, [torch.ones(3)], state, 0.1, (0.9, 0.99), 1e-8)
    copy = AdamState.zeros_like(params)
    copy.load_state_dict(state.state_dict())
    assert int(copy.step) == 1 and torch.equal(copy.exp_avg[0], state.exp_avg[0])
    other = AdamState.zeros_like([torch.zeros(4)])
    with pytest.raises(ValueError, match="does not match"):
        other.load_state_dict(state.state_dict())
    assert int(other.step) == 0


@pytest.mark.parametrize("name", shipped_config_names())
def test_shipped_configs_load(name: str) -> None:
    config = TrainConfig.from_yaml(shipped_config(name))
    assert config.name == name
    feed_forward = name.startswith("train_ff") or name in ("train_ppo_30min", "train_ppo_ray",
                                                           "train_ppo_2h_ff")  # PPO's: ff
    assert config.network.recurrent == (not feed_forward)
    assert TrainConfig.from_dict(config.to_dict()) == config


def test_an_unknown_shipped_name_lists_the_shipped_ones() -> None:
    """`companion train --help` promises it: a wrong name is refused with every name it could be."""
    refused = r"no shipped training config 'train_lstm_longer' \(shipped: \["
    with pytest.raises(ValueError, match=refused) as err:
        shipped_config("train_lstm_longer")
    names = shipped_config_names()
    assert "train_lstm_long" in names and "train_smoke" in names
    assert all(f"'{name}'" in str(err.value) for name in names)


def test_shipped_full_configs_fit_two_cores() -> None:
    for name in ("train_lstm", "train_ff"):
        c = TrainConfig.from_yaml(shipped_config(name))
        assert 1 <= c.workers <= 2 and 8 <= c.envs_per_worker <= 16 and 16 <= c.rollout_steps <= 32
        assert c.network.action_head == "edge"
        assert 1e-4 <= c.optim.lr <= 3e-4 and c.optim.lr_final < c.optim.lr
        assert c.ray_address is None and c.env.invalid_action == "raise"


def test_the_ray_ppo_example_is_the_30_minute_run_scaled_out() -> None:
    """policies/configs/train_ppo_ray.yaml (the README's scale-out example) stays train_ppo_30min
    but for its name, folder and its rollout over Ray actors."""
    ray = TrainConfig.from_yaml(shipped_config("train_ppo_ray"))
    one = TrainConfig.from_yaml(shipped_config("train_ppo_30min"))
    assert differing_keys(ray.to_dict(), one.to_dict()) == ["name", "ppo", "ray_address", "run_dir"]
    assert differing_keys(ray.ppo.to_dict(), one.ppo.to_dict()) == ["rollout_workers"]
    assert ray.ray_address == "auto" and ray.ppo.num_envs % ray.ppo.rollout_workers == 0
    assert ray.ppo.rollout_workers > 1 and one.ppo.rollout_workers == 1 and one.ray_address is None


def test_env_section_may_be_a_path(tmp_path: Path) -> None:
    (tmp_path / "env.yaml").write_text("lattice: paper\nsearch: {budget_j: 5000.0}\n")
    (tmp_path / "train.yaml").write_text("name: t\nenv: env.yaml\n")
    config = TrainConfig.from_yaml(tmp_path / "train.yaml")
    assert config.env.search.budget_j == 5000.0


@pytest.mark.parametrize(("text", "match"), [
    ("nmae: x\n", "nmae"),
    ("optim: {lr: 1.0e-4, lr_final: 1.0e-3}\n", "lr_final"),
    ("optim: {shedule: linear}\n", "shedule"),
    ("optim: {schedule: step}\n", "schedule"),
    ("network: {core: rnn}\n", "core"),
    ("env: {lattice: nosuch, budget: 3}\n", "budget"),
    ("env: missing.yaml\n", "no environment config"),
    ("workers: 0\n", "workers"),
    ("total_env_steps: 100\noptim: {warmup_env_steps: 100}\n", "warmup_env_steps"),
    ("max_episodes: 0\n", "max_episodes"),
    ("loss: {gamma: 2.0}\n", "gamma"),
    ("network: null\n", "network"),
    ("init_weights: ''\n", "init_weights"),
    ("init_weights: 3\n", "init_weights"),
])
def test_bad_configs_are_rejected_naming_the_key(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "train.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        TrainConfig.from_yaml(path)


def test_missing_config_file_and_unknown_shipped_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no training config"):
        TrainConfig.from_yaml(tmp_path / "nope.yaml")
    with pytest.raises(ValueError, match="shipped"):
        shipped_config("train_nope")


def test_worker_seeds_differ_by_worker_and_start() -> None:
    c = TrainConfig()
    seeds = {worker_seed(c, w, s) for w in range(3) for s in range(3)}
    assert len(seeds) == 9
    assert worker_seed(c, 1, 0) == worker_seed(TrainConfig(), 1, 0)
