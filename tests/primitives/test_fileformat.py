"""Every malformed lattice file is rejected with a message naming the field and the edge."""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from primitives import Lattice
from primitives.fileformat import FORMAT_VERSION, LatticeFormatError


def _write(doc: Any, tmp_path: Path) -> Path:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    return path


def _rejects(doc: Any, tmp_path: Path, *needles: str) -> str:
    path = _write(doc, tmp_path)
    with pytest.raises(LatticeFormatError) as info:
        Lattice.load(path)
    msg = str(info.value)
    assert str(path) in msg
    for needle in needles:
        assert needle in msg, msg
    return msg


@pytest.fixture
def doc(tiny_lattice: Lattice) -> dict[str, Any]:
    return copy.deepcopy(tiny_lattice.to_document())


def test_the_untouched_document_loads(doc: dict[str, Any], tmp_path: Path, tiny_lattice: Lattice) -> None:
    assert Lattice.load(_write(doc, tmp_path)).identity == tiny_lattice.identity


@pytest.mark.parametrize("field", ["dims", "rho", "v_max_m_s", "tile_size_m", "vertex_states", "edges",
                                   "build"])
def test_missing_header_field(doc: dict[str, Any], tmp_path: Path, field: str) -> None:
    del doc[field]
    _rejects(doc, tmp_path, f"missing field '{field}'")


@pytest.mark.parametrize("field", ["from", "to", "tile", "duration_s", "cost", "coeffs"])
def test_missing_edge_field(doc: dict[str, Any], tmp_path: Path, field: str) -> None:
    del doc["edges"][5][field]
    _rejects(doc, tmp_path, "edge 5", f"missing field '{field}'")


def test_unknown_fields(doc: dict[str, Any], tmp_path: Path) -> None:
    doc["colour"] = "red"
    _rejects(doc, tmp_path, "unknown field 'colour'")
    del doc["colour"]
    doc["edges"][2]["speed"] = 1
    _rejects(doc, tmp_path, "edge 2", "unknown field 'speed'")


def test_unknown_version(doc: dict[str, Any], tmp_path: Path) -> None:
    doc["version"] = FORMAT_VERSION + 1
    _rejects(doc, tmp_path, "unknown lattice file version 2", "'version'")
    doc["version"] = "1"
    _rejects(doc, tmp_path, "unknown lattice file version '1'")


def test_wrong_format_name(doc: dict[str, Any], tmp_path: Path) -> None:
    doc["format"] = "something-else"
    _rejects(doc, tmp_path, "field 'format'")


def test_wrong_shapes(doc: dict[str, Any], tmp_path: Path) -> None:
    good = copy.deepcopy(doc)
    doc["vertex_states"] = [row[:-1] for row in doc["vertex_states"]]
    _rejects(doc, tmp_path, "field 'vertex_states'", "shape (n, 6)", "got (6, 5)")
    doc = copy.deepcopy(good)
    doc["edges"][3]["coeffs"] = doc["edges"][3]["coeffs"][:1]
    _rejects(doc, tmp_path, "edge 3", "field 'coeffs'", "shape (2, 6)", "got (1, 6)")
    doc = copy.deepcopy(good)
    doc["edges"][4]["coeffs"][0] = doc["edges"][4]["coeffs"][0][:5]
    _rejects(doc, tmp_path, "edge 4", "field 'coeffs'", "array of numbers")
    doc = copy.deepcopy(good)
    doc["edges"][1]["tile"] = [0, 0, 0]
    _rejects(doc, tmp_path, "edge 1", "field 'tile'", "shape (2)")
    doc = copy.deepcopy(good)
    doc["tile_size_m"] = [2.0]
    _rejects(doc, tmp_path, "field 'tile_size_m'")


def test_wrong_types(doc: dict[str, Any], tmp_path: Path) -> None:
    good = copy.deepcopy(doc)
    doc["edges"][7]["from"] = 1.5
    _rejects(doc, tmp_path, "edge 7", "field 'from' must be an integer")
    doc = copy.deepcopy(good)
    doc["edges"][7]["duration_s"] = "long"
    _rejects(doc, tmp_path, "edge 7", "field 'duration_s' must be a finite number")
    doc = copy.deepcopy(good)
    doc["edges"][7]["tile"] = [0.5, 0]
    _rejects(doc, tmp_path, "edge 7", "field 'tile' must contain integers")
    doc = copy.deepcopy(good)
    doc["rho"] = None
    _rejects(doc, tmp_path, "field 'rho'")
    doc = copy.deepcopy(good)
    doc["edges"] = {}
    _rejects(doc, tmp_path, "field 'edges' must be a list")
    _rejects([1, 2], tmp_path, "must be a JSON object")


def _edge_with(doc: dict[str, Any], pred: Callable[[dict[str, Any]], bool]) -> int:
    return next(i for i, e in enumerate(doc["edges"]) if pred(e))


def test_end_state_not_matching_the_target_vertex(doc: dict[str, Any], tmp_path: Path) -> None:
    good = copy.deepcopy(doc)
    i = 9
    e = doc["edges"][i]
    e["to"] = (e["to"] + 1) % len(doc["vertex_states"])
    if e["to"] == e["from"] and not any(e["tile"]):
        e["to"] = (e["to"] + 1) % len(doc["vertex_states"])
    _rejects(doc, tmp_path, f"edge {i} ({e['from']} -> {e['to']}", "end state does not match vertex")
    doc = copy.deepcopy(good)
    e = doc["edges"][i]
    e["tile"] = [e["tile"][0], -e["tile"][1] if e["tile"][1] else 1]
    _rejects(doc, tmp_path, f"edge {i}", "end state does not match vertex", "position off by")
    doc = copy.deepcopy(good)
    v = doc["edges"][i]["to"]
    doc["vertex_states"][v][3] *= 0.5  # a velocity of the target vertex: several edges break
    msg = _rejects(doc, tmp_path, "state does not match vertex", "velocity off by")
    assert "edge" in msg


def test_start_state_not_at_the_origin(doc: dict[str, Any], tmp_path: Path) -> None:
    doc["edges"][6]["coeffs"][1][0] = 0.25
    _rejects(doc, tmp_path, "edge 6", "start state does not match vertex", "position off by 0.25")


def test_edge_exceeding_a_limit(doc: dict[str, Any], tmp_path: Path, tiny_lattice: Lattice) -> None:
    from primitives import lqmt

    peaks = lqmt.max_abs_derivative(tiny_lattice.coeffs, tiny_lattice.duration_s, 1).max(axis=1)
    vertex_v = np.abs(tiny_lattice.vertex_states[:, 2:4]).max()
    assert peaks.max() > vertex_v  # some edge speeds up beyond every vertex's speed
    doc["v_max_m_s"] = float((peaks.max() + vertex_v) / 2)
    worst = int(np.argmax(peaks > doc["v_max_m_s"]))
    _rejects(doc, tmp_path, f"edge {worst}", "exceeds 'v_max_m_s'")


def test_vertex_outside_limits(doc: dict[str, Any], tmp_path: Path) -> None:
    doc["a_max_m_s2"] = 1e-3
    _rejects(doc, tmp_path, "field 'vertex_states'", "outside the velocity/acceleration limits")


def test_cost_not_matching_the_coefficients(doc: dict[str, Any], tmp_path: Path) -> None:
    doc["edges"][11]["cost"] *= 1.01
    _rejects(doc, tmp_path, "edge 11", "field 'cost' does not match")


def test_bad_durations(doc: dict[str, Any], tmp_path: Path) -> None:
    good = copy.deepcopy(doc)
    doc["edges"][2]["duration_s"] = -1.0
    _rejects(doc, tmp_path, "edge 2", "field 'duration_s' must be > 0")
    doc = copy.deepcopy(good)
    doc["t_max_s"] = 0.5
    _rejects(doc, tmp_path, "field 'duration_s' exceeds 't_max_s'")


def test_topology_errors(doc: dict[str, Any], tmp_path: Path) -> None:
    good = copy.deepcopy(doc)
    doc["edges"][3]["to"] = 99
    _rejects(doc, tmp_path, "edge 3", "field 'to' is not a vertex id")
    doc = copy.deepcopy(good)
    doc["edges"][0], doc["edges"][-1] = doc["edges"][-1], doc["edges"][0]
    _rejects(doc, tmp_path, "field 'from' is out of order")
    doc = copy.deepcopy(good)
    doc["max_edges_per_vertex"] = 3
    _rejects(doc, tmp_path, "more than field 'max_edges_per_vertex' = 3")
    doc = copy.deepcopy(good)
    i = _edge_with(doc, lambda e: any(e["tile"]))
    doc["edges"][i]["tile"] = [2 * t for t in doc["edges"][i]["tile"]]
    _rejects(doc, tmp_path, f"edge {i}", "'tile' entries must be -1, 0 or 1")
    doc = copy.deepcopy(good)
    doc["tiling"] = False
    _rejects(doc, tmp_path, "field 'tile' must be zero when 'tiling' is false")


def test_dispersion_history_must_not_increase(doc: dict[str, Any], tmp_path: Path) -> None:
    doc["dispersion_history"][-1] = doc["dispersion_history"][0] * 2
    _rejects(doc, tmp_path, "field 'dispersion_history'", "non-increasing")


def test_unreadable_and_non_json_files(tmp_path: Path) -> None:
    with pytest.raises(LatticeFormatError, match="cannot read lattice file"):
        Lattice.load(tmp_path / "absent.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(LatticeFormatError, match="not valid JSON"):
        Lattice.load(bad)
