"""``companion benchmark``: a tiny run in a subprocess writes every output; bad input is refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from companion.cli import main
from companion.cli.benchmark import OUTPUT_FILES

ROOT = Path(__file__).resolve().parents[3]
SMALL_WORLDS = "rows: 16\ncols: 16\ntargets_min: 3\ntargets_max: 6\n"


@pytest.fixture
def worlds_yaml(tmp_path: Path) -> Path:
    path = tmp_path / "worlds.yaml"
    path.write_text(SMALL_WORLDS)
    return path


@pytest.mark.slow
@pytest.mark.integration
def test_tiny_benchmark_through_the_cli_writes_every_output(tmp_path: Path, worlds_yaml: Path) -> None:
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "companion", "benchmark", "--planners", "greedy,lawnmower,random",
           "--maps", "2", "--seed", "5", "--out", str(out), "--workers", "2",
           "--world-config", str(worlds_yaml), "--budget-j", "8000", "--trajectory-map", "6"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    for name in OUTPUT_FILES:
        assert (out / name).stat().st_size > 0, name
    assert "| Lawnmower |" in proc.stdout and "episode" in proc.stderr  # the table, the progress bar
    doc = json.loads((out / "results.json").read_text())
    assert doc["world_seeds"] == [5, 6] and doc["planners"] == ["greedy", "lawnmower", "random"]
    assert len(doc["results"]) == 6
    need = {"planner", "map_seed", "kl", "n_targets", "found", "coverage_pct", "entropy_reduction_pct",
            "search_efficiency_pct", "decisions", "plan_time_ms", "energy_used_j", "path_ne_m"}
    for r in doc["results"]:
        assert need <= set(r)
        assert len(r["path_ne_m"]) == r["decisions"] + 1
    header = (out / "table.csv").read_text().splitlines()[0]
    assert header.startswith("planner,n_maps,coverage_mean,coverage_std")


@pytest.mark.integration
def test_bad_planner_name_fails_in_a_subprocess_with_the_known_names(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "companion", "benchmark", "--planners", "greedy,astar",
           "--out", str(tmp_path)]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "unknown planner 'astar'; known planners: greedy, dp, cmaes" in proc.stderr


@pytest.mark.parametrize(("args", "message"), [
    (["--planners", "foo"], "--planners: unknown planner 'foo'; known planners: greedy"),
    (["--planners", ","], "--planners: no planner named"),
    (["--maps", "0"], "--maps must be >= 1, got 0"),
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--maps", "3", "--trajectory-map", "7"], "--trajectory-map 7 is not among the world seeds 0..2"),
    (["--budget-j", "-5"], "--budget-j: budget_j: must be > 0, got -5.0"),
    (["--config", "missing.yaml"], "--config missing.yaml: no such file"),
    (["--lattice", "missing.json"], "--lattice missing.json: no such file"),
    (["--planners", "learned"], "--planners learned needs --policy DIR"),
    (["--policy", "policies/ours-lstm"], "--policy is the 'learned' row's policy: add learned to --planners"),
    (["--planners", "learned", "--policy", "no-such-policy"],
     "--policy: no-such-policy: no such policy folder"),
])
def test_bad_flags_are_refused_with_a_clear_error(args: list[str], message: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["benchmark", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("companion benchmark: error: ") and message in err
    assert not (tmp_path / "o").exists()  # nothing written


def test_bad_config_keys_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "p.yaml"
    cfg.write_text("dp:\n  depht: 2\n")
    assert main(["benchmark", "--out", str(tmp_path / "o"), "--config", str(cfg)]) == 2
    assert "unknown key 'dp.depht'" in capsys.readouterr().err
    worlds = tmp_path / "w.yaml"
    worlds.write_text("rowz: 3\n")
    assert main(["benchmark", "--out", str(tmp_path / "o"), "--world-config", str(worlds)]) == 2
    assert "unknown key 'rowz'" in capsys.readouterr().err


def test_out_must_be_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["benchmark", "--out", str(f)]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err


def test_unknown_flags_and_missing_out_are_argparse_errors(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["benchmark", "--out", "x", "--mapz", "3"])
    assert info.value.code == 2 and "unrecognized arguments: --mapz" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["benchmark"])
    assert "the following arguments are required: --out" in capsys.readouterr().err


def test_learned_row_flies_an_exported_policy_folder(tmp_path: Path, worlds_yaml: Path) -> None:
    out = tmp_path / "out"
    args = ["benchmark", "--planners", "learned,random", "--policy", str(ROOT / "policies" / "ours-nolstm"),
            "--maps", "1", "--workers", "1", "--world-config", str(worlds_yaml), "--budget-j", "8000",
            "--out", str(out), "--no-progress"]
    assert main(args) == 0
    assert "| Learned |" in (out / "table.md").read_text()
    doc = json.loads((out / "results.json").read_text())
    assert [r["planner"] for r in doc["results"]].count("learned") == 1


def test_shipped_learned_rows_are_named_after_the_core_they_fly() -> None:
    from companion.cli.benchmark import learned_row_labels
    from companion.planners.policy_files import CORE_ROW_LABELS, PolicyManifest

    # policies/ours-lstm flies an ff_lstm core, policies/ours-nolstm a feed-forward one
    assert learned_row_labels(("ours-lstm", "ours-nolstm", "dp", "learned")) == {
        "ours-lstm": "ours-lstm", "ours-nolstm": "ours-nolstm"}
    labels = {core: PolicyManifest(Path("m.json"), {"variant": "recurrent", "core": core}).row_label
              for core in ("lstm", "gru", "ff_gru", "ff_lstm", "transformer")}
    assert labels == {"lstm": "ours-lstm", "gru": "ours-gru", "ff_gru": "ours-gru", "ff_lstm": "ours-lstm",
                      "transformer": None}
    assert CORE_ROW_LABELS["ff"] == "ours-nolstm"


def test_the_ours_lstm_planner_flies_and_its_row_says_lstm(tmp_path: Path, worlds_yaml: Path) -> None:
    out = tmp_path / "out"
    args = ["benchmark", "--planners", "ours-lstm,greedy", "--maps", "1", "--workers", "1",
            "--world-config", str(worlds_yaml), "--budget-j", "8000", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    table = (out / "table.md").read_text()
    assert "| Ours-LSTM |" in table and "Ours-GRU" not in table
    doc = json.loads((out / "results.json").read_text())
    assert doc["row_labels"] == {"ours-lstm": "ours-lstm", "greedy": "greedy"}
    assert {r["planner"] for r in doc["results"]} == {"ours-lstm", "greedy"}
    rows = (out / "table.csv").read_text().splitlines()
    assert rows[1].startswith("ours-lstm,") and rows[1].endswith(",ours-lstm")
