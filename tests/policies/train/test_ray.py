"""The trainers with their workers as Ray actors (optional extra ``ray``): tiny runs on a local Ray
instance, A3C's workers and PPO's rollout workers."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import os
import signal
from pathlib import Path

import pytest
import torch

from policies.train.a3c import train
from policies.train.checkpoint import build_model, load_checkpoint
from policies.train.ppo import PPOTrainer, train_ppo
from tests.policies.train.conftest import smoke_config
from tests.policies.train.test_ppo_workers import ppo_smoke, with_ppo

HAS_RAY = importlib.util.find_spec("ray") is not None


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.skipif(not HAS_RAY, reason="ray is not installed (optional extra: pip install -e '.[ray]')")
def test_tiny_run_on_local_ray_actors(tmp_path: Path) -> None:
    config = smoke_config(tmp_path / "run", ray_address="local")
    result = train(config, progress=False)
    ckpt = load_checkpoint(result.checkpoint)
    assert ckpt.counters.env_steps >= config.total_env_steps
    assert ckpt.counters.updates == ckpt.counters.env_steps // config.env_steps_per_update
    assert int(ckpt.adam["step"]) == ckpt.counters.updates
    assert (tmp_path / "run" / "episodes.csv").read_text().count("\n") > 1
    resumed = train(dataclasses.replace(config, total_env_steps=2 * config.total_env_steps), resume=True,
                    progress=False)
    assert resumed.counters.starts == 2 and resumed.counters.updates > ckpt.counters.updates


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.skipif(not HAS_RAY, reason="ray is not installed (optional extra: pip install -e '.[ray]')")
def test_ppo_with_two_rollout_workers_on_local_ray(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two Ray actors of 2 worlds each: a start stopped by SIGTERM in its second update stops like
    Ctrl-C (KeyboardInterrupt, though ray.init sets a handler of its own) and leaves a checkpoint
    and no Ray session; the resumed start re-creates the actors from it and trains to the budget,
    counting both actors' steps and validating."""
    import ray

    run = tmp_path / "run"
    config = with_ppo(ppo_smoke(run, total_env_steps=64, ray_address="local"), num_envs=4, rollout_workers=2,
                      validation_every_updates=1)
    per_update = 4 * config.rollout_steps  # both actors' rows
    learn = PPOTrainer.learn

    def interrupted(self: PPOTrainer, rollout: object, lr: float) -> tuple[float, ...]:
        if self.session.counters.updates == 1:
            os.kill(os.getpid(), signal.SIGTERM)  # `kill PID` of the run
        return learn(self, rollout, lr)  # type: ignore[arg-type]

    handler = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(PPOTrainer, "learn", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train_ppo(config, progress=False)
    assert not ray.is_initialized(), "the run's Ray instance is shut down"
    assert signal.getsignal(signal.SIGTERM) is handler
    first = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert first.counters.updates == 1 and first.counters.env_steps == per_update
    monkeypatch.undo()

    config = dataclasses.replace(config, total_env_steps=3 * per_update)
    result = train_ppo(config, resume=True, progress=False)
    assert not ray.is_initialized()
    ckpt = load_checkpoint(result.checkpoint)
    c = ckpt.counters
    assert c.starts == 2 and c.updates == 3 and c.env_steps == 3 * per_update and c.episodes > 0
    assert int(ckpt.adam["step"]) == c.updates * config.ppo.epochs * config.ppo.minibatches
    torch.manual_seed(config.seed)
    fresh = build_model(config).state_dict()
    assert all(torch.isfinite(v).all() for v in ckpt.model.values())
    assert any(not torch.equal(v, fresh[k]) for k, v in ckpt.model.items()), "the learner's weights moved"
    with (run / "validation.csv").open(newline="") as f:
        curve = list(csv.DictReader(f))
    assert [int(r["env_steps"]) for r in curve] == [per_update, 2 * per_update, 3 * per_update]
    assert all(0.0 <= float(r["search_efficiency_pct"]) <= 100.0 for r in curve)
    assert (run / "episodes.csv").read_text().count("\n") > 1
    assert "in 2 Ray rollout workers" in (run / "curves.md").read_text()


@pytest.mark.skipif(HAS_RAY, reason="ray is installed: the missing-ray message cannot be shown")
def test_ray_address_without_ray_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"Ray is not installed: pip install -e '\.\[ray\]'"):
        train(smoke_config(tmp_path / "run", ray_address="local"), progress=False)
    assert not (tmp_path / "run").exists()
