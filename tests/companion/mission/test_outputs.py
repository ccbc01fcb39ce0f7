"""Mission outputs: atomic checkpoints, the report (JSON + PNG), the JSONL log and the live status message."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from companion.core.belief import BeliefMap
from companion.mission.core.checkpoint import (
    Checkpoint,
    CheckpointError,
    check_fits,
    load_checkpoint,
    save_checkpoint,
)
from companion.mission.outputs.mission_log import MissionLog, read_log
from companion.mission.outputs.report import search_metrics, write_json_atomic, write_report
from companion.mission.outputs.status import MissionStatus, decode_status
from tests.companion.mission.mission_helpers import SMALL_GRID


def _belief() -> BeliefMap:
    b = BeliefMap(SMALL_GRID, np.full(SMALL_GRID.shape, 0.3))
    b.update([[2, 3], [4, 5]], [1, 1], [0.01, 0.01])
    return b


def _ckpt(belief: BeliefMap) -> Checkpoint:
    return Checkpoint(
        belief, "abc123", 1234.5, 3, np.array([1.5, -2.0]), np.array([[2, 3]]), np.array([7.0]), 9, 55.0
    )


def test_checkpoint_round_trip_is_atomic(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.npz"
    save_checkpoint(path, _ckpt(_belief()))
    save_checkpoint(path, _ckpt(_belief()))  # replaced in place
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.npz"]  # no temporary left behind
    back = load_checkpoint(path)
    assert np.array_equal(back.belief.log_odds, _belief().log_odds)
    assert np.array_equal(back.belief.coverage, _belief().coverage)
    assert (back.spent_j, back.vertex, back.decisions, back.t_vehicle_s, back.lattice_identity) == (
        1234.5,
        3,
        9,
        55.0,
        "abc123",
    )
    assert back.found_cells.tolist() == [[2, 3]] and back.node_ne_m.tolist() == [1.5, -2.0]
    check_fits(back, SMALL_GRID, "abc123", 20, path)


def test_checkpoint_errors_name_the_path_and_field(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.npz"
    with pytest.raises(CheckpointError, match="no such file"):
        load_checkpoint(path)
    path.write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match=r"checkpoint.npz: not a readable"):
        load_checkpoint(path)
    arrays = _ckpt(_belief()).to_arrays()
    del arrays["spent_j"]
    np.savez(path, **arrays)
    with pytest.raises(CheckpointError, match="'spent_j'"):
        load_checkpoint(path)
    save_checkpoint(path, _ckpt(_belief()))
    back = load_checkpoint(path)
    with pytest.raises(CheckpointError, match="primitive library"):
        check_fits(back, SMALL_GRID, "other", 20, path)
    with pytest.raises(CheckpointError, match="area"):
        check_fits(back, type(SMALL_GRID)((10, 10), 2.5, (-5.0, -5.0)), "abc123", 20, path)
    with pytest.raises(CheckpointError, match="'vertex'"):
        check_fits(back, SMALL_GRID, "abc123", 2, path)


def test_report_files(tmp_path: Path) -> None:
    belief = _belief()
    cells = np.array([[2, 3], [7, 7]])
    metrics = search_metrics(belief, belief.prior_prob, cells, np.array([3.0, 4.0]))
    assert metrics["found_ever"] == 2 and metrics["targets_found"] == 1  # (7, 7) never reached the threshold
    assert metrics["found"][0]["confirmed"] and not metrics["found"][1]["confirmed"]
    assert 0 < metrics["coverage_pct"] < 100 and metrics["entropy_reduction_pct"] > 0
    report = {"outcome": "completed", "search": metrics, "nan": float("nan"), "path": tmp_path}
    j, png = write_report(tmp_path, report, belief, np.array([[0.0, 0.0], [10.0, 5.0]]), cells)
    data = json.loads(j.read_text())
    assert data["nan"] is None and data["path"] == str(tmp_path) and data["search"]["targets_found"] == 1
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    write_json_atomic(tmp_path / "x.json", {"a": np.int64(3), "b": np.array([1.5])})
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": 3, "b": [1.5]}


def test_mission_log_lines(tmp_path: Path) -> None:
    log = MissionLog(tmp_path / "m.jsonl")
    log.event("decision", 12.5, edge=np.int64(4), node=np.array([1.0, 2.0]), margin=float("inf"))
    log.close()
    log.event("after close", 1.0)  # ignored
    (line,) = read_log(tmp_path / "m.jsonl")
    assert line["event"] == "decision" and line["t_vehicle_s"] == 12.5 and line["edge"] == 4
    assert line["node"] == [1.0, 2.0] and line["margin"] is None and "wall_utc" in line


def test_status_round_trip_and_errors() -> None:
    st = MissionStatus(
        "uav1",
        12.0,
        "searching",
        None,
        (1.0, 2.0, -10.0),
        88.0,
        "up",
        100.0,
        900.0,
        3,
        1,
        5.5,
        {"fused": 4, "gated": 1, "rejected": 0, "dropped": 0},
    )
    assert decode_status(st.encode()) == st
    with pytest.raises(ValueError, match="JSON"):
        decode_status(b"\xff")
    with pytest.raises(ValueError, match="schema"):
        decode_status(b'{"schema": "other"}')
    with pytest.raises(ValueError, match="fields"):
        decode_status(b'{"schema": "uav-active-search/mission-status", "version": 2, "vehicle_id": "x"}')
