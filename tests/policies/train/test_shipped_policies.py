"""The policies shipped in policies/ load, pass their golden check and fit the shipped lattices."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.core.frames import GridSpec
from companion.planners.learned import SHIPPED_POLICIES, load_policy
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


@pytest.mark.parametrize(("name", "config"),
                         [("ours-lstm", "train_lstm_wide2"), ("ours-nolstm", "train_ff_long")])
def test_shipped_policy_was_trained_with_the_repo_config(name: str, config: str) -> None:
    """policies/configs/train_*.yaml reproduce the shipped runs: same config but the run's name and
    folder, and where the warm start's checkpoint lay (the second wide run starts from the first,
    which widens the long-horizon run's network, which starts from the semi-MDP run's, which
    starts from the energy-priced run's, which starts from the recurrent run's, which starts from
    the ff run's; the ff long-horizon run from the ff semi-MDP run's, which starts from the ff
    run's: policies/SHIPPED.md).
    The run's config is read by today's code, so an option added since it ran counts at its default."""
    repo = TrainConfig.from_yaml(shipped_config(config)).to_dict()
    ran = TrainConfig.from_yaml(Path(SHIPPED_POLICIES) / name / "training_config.yaml").to_dict()
    differ = differing_keys(repo, ran)
    if name == "ours-lstm":
        assert differ == ["init_weights", "name", "run_dir"]
        assert ran["init_weights"]
        assert repo["init_weights"] == "runs/train_lstm_wide/checkpoints/ckpt_000006836.pt"
        assert not repo["init_widen"] and repo["network"]["core_size"] == 256
        wide = TrainConfig.from_yaml(shipped_config("train_lstm_wide")).to_dict()
        assert wide["init_widen"]
        assert wide["init_weights"] == "runs/train_lstm_long/checkpoints/ckpt_000011719.pt"
        assert differing_keys(repo, wide) == sorted([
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
    else:
        assert differ == ["init_weights", "name", "run_dir"]
        assert ran["init_weights"]
        assert repo["init_weights"] == "runs/train_ff_smdp/checkpoints/ckpt_000001250.pt"
        smdp = TrainConfig.from_yaml(shipped_config("train_ff_smdp")).to_dict()
        assert repo["loss"]["gamma"] == 0.95 and smdp["loss"]["gamma"] == 0.9
        assert smdp["init_weights"] == "runs/train_ff/checkpoints/latest.pt"
        assert smdp["loss"]["discount_energy_j"] == 730.0 and smdp["env"]["reward"]["energy_weight_per_j"] > 0
        first = TrainConfig.from_yaml(shipped_config("train_ff")).to_dict()
        assert first["init_weights"] is None and first["loss"]["discount_energy_j"] is None
