"""`python -m primitives build|info|plot` end to end in a subprocess, on a tiny config."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TINY = """\
name: cli-tiny
dims: 2
q: 3
half_tile_m: 1.0
v_max_m_s: 2.0
a_max_m_s2: 2.0
rho: 100
n_vertices: 4
n_dense: 32
max_edges_per_vertex: 20
"""


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "primitives", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


@pytest.mark.integration
def test_build_info_plot(tmp_path: Path) -> None:
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = tmp_path / "sub" / "tiny.json"
    proc = _run("build", str(cfg), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stdout and out.exists()
    assert "vertex" in proc.stderr  # the tqdm progress bar
    info = _run("info", str(out), "--json")
    assert info.returncode == 0, info.stderr
    s = json.loads(info.stdout)
    assert s["n_vertices"] == 4 and s["edges_per_vertex"]["max"] <= 20
    text = _run("info", str(out))
    assert "vertices       4" in text.stdout and "dispersion" in text.stdout
    png = tmp_path / "tiny.png"
    plot = _run("plot", str(out), "-o", str(png), "--vertex", "1")
    assert plot.returncode == 0, plot.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.integration
def test_info_on_the_paper_library_reports_20_vertices_and_at_most_80_edges() -> None:
    proc = _run("info", "primitives/data/paper.json", "--json")
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["n_vertices"] == 20
    assert s["edges_per_vertex"]["max"] <= 80 and s["max_edges_per_vertex"] == 80


@pytest.mark.integration
def test_errors_are_reported_without_a_traceback(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(TINY + "colour: red\n")
    proc = _run("build", str(cfg), "-o", str(tmp_path / "x.json"))
    assert proc.returncode == 1
    assert "unknown key 'colour'" in proc.stderr and "Traceback" not in proc.stderr
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    proc = _run("info", str(bad))
    assert proc.returncode == 1 and "missing field" in proc.stderr
    proc = _run("frobnicate")
    assert proc.returncode == 2
