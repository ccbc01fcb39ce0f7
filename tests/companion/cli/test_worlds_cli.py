"""``companion worlds``: generate a seeded suite, print the KL histogram, inspect files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from companion.cli import main
from companion.worlds import generate_world, load_world


def test_generate_writes_files_manifest_and_histogram(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "suite"
    assert main(["worlds", "generate", "--n", "6", "--seed", "4", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "(0.0, 0.3]" in text and "(1.2, 1.5]" in text and "KL mean" in text and "std" in text
    files = sorted(out.glob("world_*.npz"))
    assert [f.name for f in files] == [f"world_{s:06d}.npz" for s in range(4, 10)]
    manifest = json.loads((out / "suite.json").read_text())
    assert [r["seed"] for r in manifest["worlds"]] == list(range(4, 10))
    assert manifest["worlds"][0]["kl"] == pytest.approx(generate_world(4).kl)
    assert load_world(files[0]).seed == 4
    assert main(["worlds", "info", str(files[0])]) == 0
    assert "seed 4" in capsys.readouterr().out


def test_generate_reads_a_yaml_config(tmp_path: Path) -> None:
    cfg = tmp_path / "small.yaml"
    cfg.write_text("rows: 12\ncols: 14\ntargets_max: 12\nno_fly_rects: [[0, 0, 2, 2]]\n")
    assert main(["worlds", "generate", "--n", "2", "--out", str(tmp_path / "o"), "--config", str(cfg)]) == 0
    w = load_world(tmp_path / "o" / "world_000000.npz")
    assert w.grid.shape == (12, 14) and w.no_fly[:2, :2].all()


@pytest.mark.parametrize(
    ("args", "match"),
    [(["--n", "0"], "--n"), (["--seed", "-1"], "--seed"), (["--config", "missing.yaml"], "no such file"),
     (["--config", "BAD"], "'colz'")],
)
def test_generate_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str],
                               match: str) -> None:
    (tmp_path / "bad.yaml").write_text("colz: 3\n")
    args = [str(tmp_path / "bad.yaml") if a == "BAD" else a for a in args]
    assert main(["worlds", "generate", "--out", str(tmp_path / "o"), *args]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_info_on_a_bad_file_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x.npz"
    bad.write_text("hello")
    assert main(["worlds", "info", str(bad)]) == 2
    assert "not a world file" in capsys.readouterr().err


@pytest.mark.integration
def test_cli_entry_point_in_a_subprocess(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "companion", "worlds", "generate", "--n", "3", "--out",
                           str(tmp_path)], capture_output=True, text=True, check=True)
    assert "KL mean" in proc.stdout and len(list(tmp_path.glob("*.npz"))) == 3
