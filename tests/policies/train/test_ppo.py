"""The synchronous batched PPO trainer (policies.train.ppo): a tiny run end to end (checkpoint,
validation curve, resume through the CLI, export, flown by the learned planner), the recurrent
replay, the config."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from companion.cli import main
from companion.planners.learned import LearnedPlanner, load_policy
from policies.env_config import ScenarioConfig
from policies.losses import masked_logits
from policies.train.checkpoint import load_checkpoint
from policies.train.config import PPOConfig, TrainConfig, shipped_config
from policies.train.ppo import PPOTrainer, train_ppo, validate
from policies.train.session import Session
from tests.policies.train.conftest import PAPER, REPO
from tests.policies.train.test_learned_planner import _fly


def ppo_smoke(run_dir: Path, **changes: object) -> TrainConfig:
    config = TrainConfig.from_yaml(shipped_config("train_ppo_smoke"))
    return dataclasses.replace(config, run_dir=str(run_dir), **changes)  # type: ignore[arg-type]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow  # ~15 s on the loaded 2-core machine (first test of a process: imports, edge table, export)
def test_tiny_ppo_run_checkpoints_validates_exports_and_flies(tmp_path: Path) -> None:
    run = tmp_path / "run"
    config = ppo_smoke(run, total_env_steps=128)
    config = dataclasses.replace(config, ppo=dataclasses.replace(config.ppo, validation_every_updates=1))
    result = train_ppo(config, progress=False)
    ckpt = load_checkpoint(run / "checkpoints" / "latest.pt")
    per_update = config.ppo.num_envs * config.rollout_steps
    assert ckpt.counters.env_steps == 128 and ckpt.counters.updates == 128 // per_update
    assert ckpt.config.algo == "ppo" and result.counters == ckpt.counters
    assert int(ckpt.adam["step"]) == ckpt.counters.updates * config.ppo.epochs * config.ppo.minibatches
    assert all(torch.isfinite(v).all() for v in ckpt.model.values())
    assert (run / "episodes.csv").read_text().count("\n") > 1
    curve = _rows(run / "validation.csv")
    assert [int(r["env_steps"]) for r in curve] == [64, 128]  # every update of 64 steps
    assert all(0.0 <= float(r["search_efficiency_pct"]) <= 100.0 for r in curve)
    assert float(curve[-1]["wall_time_s"]) > float(curve[0]["wall_time_s"])

    assert main(["export", str(run), "-o", str(tmp_path / "policy")]) == 0
    policy = load_policy(tmp_path / "policy")
    assert policy.recurrent and policy.manifest.data["training"]["updates"] == ckpt.counters.updates
    # the manifest says how it was trained (policies.export; read back by policy_files.TrainingRecord)
    t = policy.manifest.training
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    assert t.trainer == "ppo" and t.env_steps == 128 and t.machine_cores == os.cpu_count()
    assert t.git_commit in (head, f"{head}+dirty") and ckpt.provenance.git_commit == t.git_commit
    assert t.wall_time_s == round(ckpt.counters.wall_time_s, 1) and ckpt.counters.wall_time_s > 0
    assert t.config == json.loads(json.dumps(config.to_dict()))  # the resolved config it ran with
    assert isinstance(t.config, dict) and TrainConfig.from_dict(t.config) == config
    actions = _fly(LearnedPlanner(policy), PAPER, 1.0, seed=4, budget_j=8000.0)
    assert len(actions) >= 3


@pytest.mark.slow  # two starts, the second through the CLI
def test_ppo_run_resumes_through_the_cli(tmp_path: Path) -> None:
    run = tmp_path / "run"
    config = ppo_smoke(run, total_env_steps=128)
    train_ppo(config, progress=False)
    assert main(["train", "train_ppo_smoke", "--run-dir", str(run), "--no-progress", "--resume",
                 "--total-env-steps", "192"]) == 0
    second = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert second.counters.starts == 2 and second.counters.env_steps == 192
    assert int(second.adam["step"]) == second.counters.updates * config.ppo.epochs * config.ppo.minibatches
    assert [int(r["env_steps"]) for r in _rows(run / "validation.csv")] == [128, 192]


def test_replay_from_the_stored_start_state_reproduces_the_rollout(tmp_path: Path) -> None:
    """Before any update the replayed log-probabilities and values equal those the rollout acted
    with, across episode ends inside the rollout (8 kJ episodes are ~8 decisions, rollouts 12)."""
    config = ppo_smoke(tmp_path / "run", rollout_steps=12)
    trainer = PPOTrainer(Session(config, None, progress=False))
    trainer.collect()  # a second rollout starts from a non-zero carried state
    r, episodes = trainer.collect()
    assert episodes, "episodes ended inside the rollout"
    assert float(r.state0.abs().sum()) > 0.0
    with torch.no_grad():
        logits, _, values = trainer.replay(r, torch.arange(config.ppo.num_envs))
    logp = torch.log_softmax(masked_logits(logits, r.obs["action_mask"]), dim=-1)
    logp = logp.gather(-1, r.actions.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(logp, r.logp, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(values, r.values, atol=1e-5, rtol=1e-5)
    # without the resets the replay would differ: the state must be zeroed at episode ends
    r.resets.zero_()
    with torch.no_grad():
        _, _, wrong = trainer.replay(r, torch.arange(config.ppo.num_envs))
    assert not torch.allclose(wrong, r.values, atol=1e-5)


def test_scenario_randomisation_rebuilds_the_batch_on_new_areas(tmp_path: Path) -> None:
    config = ppo_smoke(tmp_path / "run", total_env_steps=192)
    scen = ScenarioConfig(enabled=True, rows_min=20, rows_max=28, cols_min=20, cols_max=36, no_fly_max=2,
                          altitude_min_m=9.0, altitude_max_m=11.0, coverage_min=0.1, coverage_max=0.15)
    config = dataclasses.replace(config, env=dataclasses.replace(config.env, scenario=scen),
                                 ppo=dataclasses.replace(config.ppo, scenario_every_updates=1))
    trainer = PPOTrainer(Session(config, None, progress=False))
    shapes = {trainer.rollouts.env.rows.prior.shape}
    trainer.run()
    shapes.add(trainer.rollouts.env.rows.prior.shape)
    assert trainer.session.counters.env_steps == 192
    assert len(shapes) == 2, "a new scenario (another area) was drawn"


def test_validation_is_deterministic_and_counts_every_world(tmp_path: Path) -> None:
    config = ppo_smoke(tmp_path / "run")
    trainer = PPOTrainer(Session(config, None, progress=False))
    a = validate(trainer.model, config.env, 5, 900_000)
    assert a == validate(trainer.model, config.env, 5, 900_000) and a.worlds == 5


def test_ppo_config_round_trips_and_rejects_bad_values() -> None:
    config = TrainConfig.from_yaml(shipped_config("train_ppo_smoke"))
    assert config.algo == "ppo" and TrainConfig.from_dict(config.to_dict()) == config
    assert TrainConfig().algo == "a3c"
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="sac")
    with pytest.raises(ValueError, match="minibatches"):
        PPOConfig(num_envs=4, minibatches=8)
    with pytest.raises(ValueError, match="clip_eps"):
        PPOConfig(clip_eps=1.5)
    assert TrainConfig(algo="ppo", ray_address="local").ppo.rollout_workers == 1  # Ray actors: test_ray.py
    with pytest.raises(ValueError, match=r"env\.scenario\.enabled: only the PPO trainer"):
        TrainConfig.from_dict({"algo": "a3c", "env": {"scenario": {"enabled": True}}})
    assert TrainConfig.from_dict({"algo": "ppo", "env": {"scenario": {"enabled": True}}}).env.scenario.enabled
    with pytest.raises(ValueError, match=r"ppo\.num_envs: must be >= 1, got 0"):
        TrainConfig.from_dict({"algo": "ppo", "ppo": {"num_envs": 0}})


def test_feed_forward_replay_in_one_pass_equals_the_rollout(tmp_path: Path) -> None:
    config = ppo_smoke(tmp_path / "run")
    config = dataclasses.replace(config, network=dataclasses.replace(config.network, core="ff"))
    trainer = PPOTrainer(Session(config, None, progress=False))
    r, _ = trainer.collect()
    with torch.no_grad():
        logits, _, values = trainer.replay(r, torch.tensor([3, 0, 5]))
    logp = torch.log_softmax(masked_logits(logits, r.obs["action_mask"][:, [3, 0, 5]]), dim=-1)
    logp = logp.gather(-1, r.actions[:, [3, 0, 5]].unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(logp, r.logp[:, [3, 0, 5]], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(values, r.values[:, [3, 0, 5]], atol=1e-5, rtol=1e-5)


@pytest.mark.slow
@pytest.mark.integration
def test_sigterm_stops_a_ppo_run_with_a_checkpoint(tmp_path: Path) -> None:
    """`kill PID` of a PPO run: it stops like Ctrl-C, saves its state and exits non-zero."""
    run = tmp_path / "run"
    text = shipped_config("train_ppo_smoke").read_text()
    cfg = tmp_path / "no_periodic_checkpoints.yaml"  # so only the stop can write one
    cfg.write_text(text.replace("checkpoint_every_updates: 2", "checkpoint_every_updates: 1000000"))
    assert cfg.read_text() != text
    proc = subprocess.Popen([sys.executable, "-m", "companion", "train", str(cfg), "--run-dir",
                             str(run), "--no-progress", "--total-env-steps", "100000000"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        curve = run / "validation.csv"
        while time.monotonic() < deadline and proc.poll() is None:
            if curve.exists() and curve.read_text().count("\n") >= 2:
                break
            time.sleep(0.5)
        assert proc.poll() is None, "the run should be training"
        assert not (run / "checkpoints" / "latest.pt").exists()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0, "an interrupted run does not claim success"
    ckpt = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert ckpt.counters.env_steps >= int(_rows(run / "validation.csv")[0]["env_steps"]), err
