"""Export -> load -> golden check, and every way a policy folder is refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from companion.core.frames import GridSpec
from companion.planners.learned import PolicyError, load_policy, sha256_file
from companion.planners.policy_files import TrainingRecord, read_manifest, resolve_policy_path
from policies.env import SearchEnv
from policies.export import export_policy
from policies.losses import greedy_actions
from policies.networks import obs_to_tensors
from policies.train.checkpoint import Counters, load_checkpoint, model_from_checkpoint
from primitives.lattice import Lattice
from tests.policies.train.conftest import AGILE, PAPER


def _copy(policy: Path, tmp_path: Path) -> Path:
    out = tmp_path / "policy"
    shutil.copytree(policy, out)
    return out


def _edit_manifest(folder: Path, edit: object) -> None:
    path = folder / "manifest.json"
    data = json.loads(path.read_text())
    edit(data)  # type: ignore[operator]
    path.write_text(json.dumps(data))


def test_manifest_records_what_the_brief_asks(gru_policy: Path) -> None:
    m = json.loads((gru_policy / "manifest.json").read_text())
    assert m["variant"] == "recurrent" and m["state_size"] == 32
    assert m["n_actions"] == 80 and m["n_vertices"] == 20
    assert m["observation_layout"]["entries"][0]["name"] == "maps"
    assert m["lattice"]["identity"] == Lattice.load(PAPER).identity and m["cell_m"] == 1.0
    assert m["torch_version"] == str(torch.__version__)
    assert m["files"]["policy.pt"] == sha256_file(gru_policy / "policy.pt")
    assert m["files"]["golden.pt"] == sha256_file(gru_policy / "golden.pt")
    assert m["training"]["updates"] == 3


def test_a_checkpoint_without_provenance_exports_unknown_commit_and_cores(gru_policy: Path) -> None:
    t = load_policy(gru_policy).manifest.training  # the fixture's checkpoint was saved without one
    assert (t.git_commit, t.machine_cores) == ("unknown", "unknown")
    assert t.trainer == "a3c" and t.env_steps == load_checkpoint_counters(gru_policy).env_steps
    assert isinstance(t.config, dict) and t.config["network"]["core"] == "gru"


def load_checkpoint_counters(policy: Path) -> Counters:
    training = json.loads((policy / "manifest.json").read_text())["training"]
    return load_checkpoint(training["checkpoint"]).counters


@pytest.mark.parametrize("name", ["ours-lstm", "ours-nolstm"])
def test_shipped_manifests_record_how_they_were_trained(name: str) -> None:
    t = read_manifest(resolve_policy_path(name)).training
    # exported by `companion train train_ppo_2h[_ff] --export` / `companion export`: the whole record
    assert (t.trainer, t.machine_cores, len(t.git_commit)) == ("ppo", 2, 40)
    assert isinstance(t.config, dict) and t.config["name"] == {"ours-lstm": "train_ppo_2h",
                                                               "ours-nolstm": "train_ppo_2h_ff"}[name]
    assert isinstance(t.env_steps, int) and t.env_steps > 0 and isinstance(t.wall_time_s, float)


# the training record of the feed-forward policy shipped until stop 28, exported before the record grew
OLD_TRAINING = {"run": "ffg", "checkpoint": "/tmp/exp/ffg/checkpoints/ckpt_000003125.pt", "seed": 81,
                "env_steps": 1600000, "updates": 3125, "episodes": 26105, "wall_time_s": 3256.7,
                "network": {"core": "ff", "map_hidden": [256, 128, 64, 64], "aux_hidden": 32,
                            "core_size": 128, "action_head": "edge", "action_hidden": 64}}


@pytest.mark.parametrize("variant", ["ff", "gru"])
def test_older_manifests_are_readable(variant: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    """A manifest written before the training record grew (no trainer, commit, cores, config) or
    before ``core`` was recorded still loads, with those fields "unknown"."""
    folder = _copy(request.getfixturevalue(f"{variant}_policy"), tmp_path)
    _edit_manifest(folder, lambda d: d.update(training=dict(OLD_TRAINING)))
    t = read_manifest(folder).training
    assert (t.trainer, t.git_commit, t.machine_cores, t.config) == ("unknown",) * 4
    assert (t.env_steps, t.wall_time_s) == (1600000, 3256.7)
    load_policy(folder)  # and it flies: checksum, layout and golden check
    _edit_manifest(folder, lambda d: [d.pop("training"), d.pop("core")])
    manifest = read_manifest(folder)
    assert manifest.training == TrainingRecord()  # no training record at all: every field unknown
    assert manifest.core == ("ff" if variant == "ff" else "unknown")


@pytest.mark.parametrize("variant", ["gru", "ff", "ff_gru"])
def test_exported_module_flies_like_the_trained_network(variant: str, request: pytest.FixtureRequest) -> None:
    """The TorchScript module's action = argmax of the masked logits of the checkpoint's network,
    over a whole episode with the state carried."""
    folder: Path = request.getfixturevalue(f"{variant}_policy")
    ckpt = load_checkpoint(request.getfixturevalue(f"{variant}_checkpoint"))
    net = model_from_checkpoint(ckpt).eval()
    policy = load_policy(folder)
    env = SearchEnv(ckpt.config.env)
    obs, _ = env.reset(seed=11)
    s_net, s_pol = net.initial_state(1), policy.initial_state()
    done = False
    while not done:
        x = obs_to_tensors({k: v[None] for k, v in obs.items()})
        with torch.no_grad():
            out = net.forward_obs(x, s_net)
        want = int(greedy_actions(out.logits, x["action_mask"])[0])
        got, s_pol = policy.act(obs, s_pol)
        s_net = out.state
        assert got == want and env.action_masks()[got]
        assert torch.allclose(s_pol, s_net, atol=1e-5)
        obs, _, terminated, truncated, _ = env.step(got)
        done = terminated or truncated


def test_scaled_twin_lattice_is_accepted_on_scaled_cells(gru_policy: Path) -> None:
    policy = load_policy(gru_policy)
    assert policy.check_compatible(Lattice.load(PAPER), GridSpec((30, 30), 1.0)) == pytest.approx(1.0)
    scale = policy.check_compatible(Lattice.load(AGILE), GridSpec((40, 40), 10.0 / 3.0))
    assert scale == pytest.approx(10.0 / 3.0)


def test_wrong_cell_size_is_refused(gru_policy: Path) -> None:
    policy = load_policy(gru_policy)
    with pytest.raises(PolicyError, match=r"cells per tile: fly this lattice on cells of 3\.33333 m"):
        policy.check_compatible(Lattice.load(AGILE), GridSpec((30, 30), 1.0))


@pytest.mark.parametrize(("edit", "match"), [
    (lambda m: m["lattice"].update(graph_sha256="0" * 64), "vertices, edges or tiles differ"),
    (lambda m: m["lattice"]["vertex_states_per_tile"][3].__setitem__(0, 0.4), "vertex 3's state differs"),
    (lambda m: m["lattice"]["duration_s"].__setitem__(17, 9.0), "edge 17's duration differs"),
    (lambda m: m.update(n_vertices=21), "observation layout differs|21 vertices"),
])
def test_mismatched_lattice_is_refused(gru_policy: Path, tmp_path: Path, edit: object, match: str) -> None:
    folder = _copy(gru_policy, tmp_path)
    _edit_manifest(folder, lambda m: (m["lattice"].update(identity="x" * 64), edit(m)))  # type: ignore[operator]
    with pytest.raises(PolicyError, match=match):
        load_policy(folder).check_compatible(Lattice.load(PAPER), GridSpec((30, 30), 1.0))


def test_corrupt_module_is_refused(gru_policy: Path, tmp_path: Path) -> None:
    folder = _copy(gru_policy, tmp_path)
    data = bytearray((folder / "policy.pt").read_bytes())
    # Damage the archive's central directory (its last bytes): zeroing bytes in the middle can
    # land in a weight tensor that leaves the golden action unchanged, so the test would pass
    # or fail with the trained weights.
    data[-64:] = b"\0" * 64
    (folder / "policy.pt").write_bytes(bytes(data))
    with pytest.raises(PolicyError, match="SHA-256 differs"):
        load_policy(folder)
    _edit_manifest(folder, lambda m: m["files"].update({"policy.pt": sha256_file(folder / "policy.pt")}))
    with pytest.raises(PolicyError, match=r"not a loadable TorchScript module"):
        load_policy(folder)


def test_not_a_torchscript_file_is_refused(gru_policy: Path, tmp_path: Path) -> None:
    folder = _copy(gru_policy, tmp_path)
    (folder / "policy.pt").write_bytes(b"definitely not a zip archive")
    _edit_manifest(folder, lambda m: m["files"].update({"policy.pt": sha256_file(folder / "policy.pt")}))
    with pytest.raises(PolicyError, match="not a loadable TorchScript module"):
        load_policy(folder)


def test_golden_mismatch_is_refused(gru_policy: Path, tmp_path: Path) -> None:
    folder = _copy(gru_policy, tmp_path)
    golden = torch.load(folder / "golden.pt", weights_only=True)
    valid = np.flatnonzero(golden["mask"][0].numpy() > 0.5)
    golden["action"] = torch.tensor([int(next(a for a in valid if a != int(golden["action"][0])))])
    torch.save(golden, folder / "golden.pt")
    _edit_manifest(folder, lambda m: m["files"].update({"golden.pt": sha256_file(folder / "golden.pt")}))
    with pytest.raises(PolicyError, match="golden mismatch"):
        load_policy(folder)


def test_swapped_module_is_refused_by_the_golden_check(gru_policy: Path, ff_policy: Path,
                                                        tmp_path: Path) -> None:
    folder = _copy(gru_policy, tmp_path)
    shutil.copy(ff_policy / "policy.pt", folder / "policy.pt")
    _edit_manifest(folder, lambda m: m["files"].update({"policy.pt": sha256_file(folder / "policy.pt")}))
    with pytest.raises(PolicyError, match="golden"):
        load_policy(folder)


@pytest.mark.parametrize(("edit", "match"), [
    (lambda m: m.update(format="something/else"), "not a policy manifest"),
    (lambda m: m.update(version=2), "manifest version 2"),
    (lambda m: m.pop("cell_m"), r"lacks \['cell_m'\]"),
    (lambda m: m.update(variant="transformer"), "variant"),
    (lambda m: m["observation_layout"]["config"].update(window_cells=8), "observation layout differs"),
    (lambda m: m["observation_layout"].update(version=0), "observation layout differs"),
    (lambda m: m.update(training=[1]), "training must be a mapping, got list"),
    (lambda m: m["training"].update(trainer="sgd"), r"training.trainer must be one of \('a3c', 'ppo'\)"),
    (lambda m: m["training"].update(machine_cores=0), "training.machine_cores must be an integer >= 1"),
    (lambda m: m["training"].update(wall_time_s=-1.0), "training.wall_time_s must be seconds >= 0"),
    (lambda m: m["training"].update(config="train.yaml"), "training.config must be the training config"),
    (lambda m: m.update(core=3), "core must be a string"),
])
def test_bad_manifests_are_refused(gru_policy: Path, tmp_path: Path, edit: object, match: str) -> None:
    folder = _copy(gru_policy, tmp_path)
    _edit_manifest(folder, edit)
    with pytest.raises(PolicyError, match=match):
        load_policy(folder)


def test_missing_files_are_refused(gru_policy: Path, tmp_path: Path) -> None:
    with pytest.raises(PolicyError, match="no such policy folder"):
        load_policy(tmp_path / "nope")
    folder = _copy(gru_policy, tmp_path)
    (folder / "golden.pt").unlink()
    with pytest.raises(PolicyError, match=r"golden\.pt: missing"):
        load_policy(folder)
    (folder / "manifest.json").write_text("{not json")
    with pytest.raises(PolicyError, match="corrupt manifest"):
        load_policy(folder)
    (folder / "manifest.json").unlink()
    with pytest.raises(PolicyError, match=r"no manifest\.json"):
        load_policy(folder)


def test_export_refuses_to_overwrite_and_bad_checkpoints(gru_checkpoint: Path, gru_policy: Path,
                                                         tmp_path: Path) -> None:
    before = (gru_policy / "manifest.json").read_text()
    with pytest.raises(ValueError, match="already holds an exported policy"):
        export_policy(gru_checkpoint, gru_policy)
    assert (gru_policy / "manifest.json").read_text() == before
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        export_policy(bad, tmp_path / "out")
    torch.save({"format": "other"}, bad)
    with pytest.raises(ValueError, match="not an A3C checkpoint"):
        export_policy(bad, tmp_path / "out")
    assert not (tmp_path / "out").exists()
