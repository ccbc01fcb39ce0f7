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


@pytest.mark.parametrize(("name", "config", "core"), [("ours-lstm", "train_ppo_2h", "ff_lstm"),
                                                      ("ours-nolstm", "train_ppo_2h_ff", "ff")])
def test_shipped_policy_was_trained_from_scratch_in_one_stage_by_its_config(name: str, config: str,
                                                                           core: str) -> None:
    """Each shipped policy is the final checkpoint of `companion train CONFIG`: the run's config is
    the repo's but for the folder it ran in, from random weights (no warm start), and its manifest
    records how it was trained (trainer, git commit, env steps, wall time, cores).
    The run's config is read by today's code, so an option added since it ran counts at its default."""
    repo = TrainConfig.from_yaml(shipped_config(config)).to_dict()
    folder = Path(SHIPPED_POLICIES) / name
    ran = TrainConfig.from_yaml(folder / "training_config.yaml").to_dict()
    assert set(differing_keys(repo, ran)) <= {"run_dir"}
    assert ran["init_weights"] is None and ran["algo"] == "ppo" and ran["env"]["scenario"]["enabled"]
    manifest = read_manifest(folder)
    assert ran["network"]["core"] == core and manifest.core == core
    # the record's trainer, commit and cores: tests/policies/train/test_export.py
    training = manifest.training
    assert isinstance(training.config, dict)
    assert differing_keys(TrainConfig.from_dict(training.config).to_dict(), ran) == []
    assert isinstance(training.env_steps, int) and training.env_steps >= repo["total_env_steps"]
    assert isinstance(training.wall_time_s, float) and 0 < training.wall_time_s <= 7200  # the 2-hour bound


def test_a3c_chain_configs_link_their_warm_starts() -> None:
    """The A3C chain kept to rebuild the policies shipped before the one-stage runs (README,
    policies/SHIPPED.md): the second wide run starts from the first, which widens the long-horizon
    run's network, which starts from the semi-MDP run's, which starts from the energy-priced run's,
    which starts from the recurrent run's, which starts from the ff run's; the ff long-horizon run
    starts from the ff semi-MDP run's, which starts from the ff run's."""
    wide2 = TrainConfig.from_yaml(shipped_config("train_lstm_wide2")).to_dict()
    assert wide2["init_weights"] == "runs/train_lstm_wide/checkpoints/ckpt_000006836.pt"
    assert not wide2["init_widen"] and wide2["network"]["core_size"] == 256
    wide = TrainConfig.from_yaml(shipped_config("train_lstm_wide")).to_dict()
    assert wide["init_widen"]
    assert wide["init_weights"] == "runs/train_lstm_long/checkpoints/ckpt_000011719.pt"
    assert differing_keys(wide2, wide) == sorted([
        "init_weights", "init_widen", "name", "run_dir", "seed", "total_env_steps"])
    long = TrainConfig.from_yaml(shipped_config("train_lstm_long")).to_dict()
    assert differing_keys(long, wide) == sorted([
        "init_weights", "init_widen", "name", "run_dir", "seed", "workers", "total_env_steps", "network",
        "optim"])
    assert differing_keys(long["network"], wide["network"]) == ["action_hidden", "core_size"]
    assert long["init_weights"] == "runs/train_lstm_smdp/checkpoints/ckpt_000002000.pt"
    smdp = TrainConfig.from_yaml(shipped_config("train_lstm_smdp")).to_dict()
    assert long["loss"]["gamma"] == 0.95 and smdp["loss"]["gamma"] == 0.9
    assert differing_keys(long, smdp) == sorted([
        "init_weights", "name", "run_dir", "seed", "workers", "loss"])
    assert smdp["init_weights"] == "runs/train_lstm_energy/checkpoints/ckpt_000002000.pt"
    priced = TrainConfig.from_yaml(shipped_config("train_lstm_energy")).to_dict()
    assert priced["init_weights"] == "runs/train_lstm/checkpoints/latest.pt"
    assert priced["loss"]["discount_energy_j"] is None and smdp["loss"]["discount_energy_j"] == 730.0
    first = TrainConfig.from_yaml(shipped_config("train_lstm")).to_dict()
    assert first["init_weights"] == "runs/train_ff/checkpoints/latest.pt"
    assert set(differing_keys(priced, first)) >= {"init_weights", "env"}

    ff_long = TrainConfig.from_yaml(shipped_config("train_ff_long")).to_dict()
    assert ff_long["init_weights"] == "runs/train_ff_smdp/checkpoints/ckpt_000001250.pt"
    ff_smdp = TrainConfig.from_yaml(shipped_config("train_ff_smdp")).to_dict()
    assert ff_long["loss"]["gamma"] == 0.95 and ff_smdp["loss"]["gamma"] == 0.9
    assert ff_smdp["init_weights"] == "runs/train_ff/checkpoints/latest.pt"
    assert ff_smdp["loss"]["discount_energy_j"] == 730.0
    assert ff_smdp["env"]["reward"]["energy_weight_per_j"] > 0
    ff = TrainConfig.from_yaml(shipped_config("train_ff")).to_dict()
    assert ff["init_weights"] is None and ff["loss"]["discount_energy_j"] is None
