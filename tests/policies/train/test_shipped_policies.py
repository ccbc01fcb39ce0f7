"""The policies shipped in policies/ load, pass their golden check and fit the shipped lattices."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.core.frames import GridSpec
from companion.planners.learned import SHIPPED_POLICIES, load_policy
from companion.planners.policy_files import read_manifest
from policies.train.checkpoint import differing_keys
from policies.train.config import TrainConfig, shipped_config
from primitives.lattice import Lattice

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("name", ["ours-lstm", "ours-nolstm"])
def test_shipped_policy_loads_and_fits_both_lattices(name: str) -> None:
    folder = Path(SHIPPED_POLICIES) / name
    assert folder.is_dir(), f"{folder} is not shipped"
    policy = load_policy(folder)  # checksum, manifest, layout and golden input/output
    assert policy.recurrent == (name == "ours-lstm")
    paper = Lattice.load(ROOT / "primitives" / "data" / "paper.json")
    agile = Lattice.load(ROOT / "primitives" / "data" / "agile.json")
    assert policy.check_compatible(paper, GridSpec((30, 30), 1.0)) == pytest.approx(1.0)
    assert policy.check_compatible(agile, GridSpec((30, 30), 10.0 / 3.0)) == pytest.approx(10.0 / 3.0)


def test_shipped_recurrent_policy_was_trained_from_scratch_in_one_stage_by_its_config() -> None:
    """policies/ours-lstm is the final checkpoint of `companion train train_ppo_2h`: the run's
    config is the repo's but for the folder it ran in, from random weights (no warm start), and
    its manifest records how it was trained (trainer, git commit, env steps, wall time, cores).
    The run's config is read by today's code, so an option added since it ran counts at its default."""
    repo = TrainConfig.from_yaml(shipped_config("train_ppo_2h")).to_dict()
    folder = Path(SHIPPED_POLICIES) / "ours-lstm"
    ran = TrainConfig.from_yaml(folder / "training_config.yaml").to_dict()
    assert differing_keys(repo, ran) == ["run_dir"]
    assert ran["init_weights"] is None and ran["algo"] == "ppo"
    assert ran["network"]["core"] == "ff_lstm"
    # the record's trainer, commit and cores: tests/policies/train/test_export.py
    training = read_manifest(folder).training
    assert isinstance(training.config, dict)
    assert differing_keys(TrainConfig.from_dict(training.config).to_dict(), ran) == []
    assert isinstance(training.env_steps, int) and training.env_steps >= repo["total_env_steps"]
    assert isinstance(training.wall_time_s, float) and training.wall_time_s > 0


def test_shipped_ff_policy_was_trained_with_the_repo_config() -> None:
    """policies/configs/train_ff_long.yaml reproduces the shipped ff run: same config but the run's
    name and folder, and where the warm start's checkpoint lay (the ff long-horizon run starts from
    the ff semi-MDP run's, which starts from the ff run's: policies/SHIPPED.md).
    The run's config is read by today's code, so an option added since it ran counts at its default."""
    repo = TrainConfig.from_yaml(shipped_config("train_ff_long")).to_dict()
    ran = TrainConfig.from_yaml(Path(SHIPPED_POLICIES) / "ours-nolstm" / "training_config.yaml").to_dict()
    differ = differing_keys(repo, ran)
    assert differ == ["init_weights", "name", "run_dir"]
    assert ran["init_weights"]
    assert repo["init_weights"] == "runs/train_ff_smdp/checkpoints/ckpt_000001250.pt"
    smdp = TrainConfig.from_yaml(shipped_config("train_ff_smdp")).to_dict()
    assert repo["loss"]["gamma"] == 0.95 and smdp["loss"]["gamma"] == 0.9
    assert smdp["init_weights"] == "runs/train_ff/checkpoints/latest.pt"
    assert smdp["loss"]["discount_energy_j"] == 730.0 and smdp["env"]["reward"]["energy_weight_per_j"] > 0
    first = TrainConfig.from_yaml(shipped_config("train_ff")).to_dict()
    assert first["init_weights"] is None and first["loss"]["discount_energy_j"] is None
