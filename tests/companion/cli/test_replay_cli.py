"""``companion replay``: bad input is one line, exit 2, and nothing in the log folder changes; a torn record
is replayed up to its last intact frame (the full round trip against a flown mission is in
tests/companion/mission/test_status_truth.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from companion.cli import main
from tests.companion.mission.mission_helpers import write_mission


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], what: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and what in err[0], err


def test_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_error(capsys, ["replay", str(tmp_path / "nope")], "report.json: no such file")
    (tmp_path / "report.json").write_text("{not json")
    _one_line_error(capsys, ["replay", str(tmp_path)], "no mission source")
    mission = write_mission(tmp_path)
    argv = ["replay", str(tmp_path), "--config", str(mission)]
    _one_line_error(capsys, argv, "detections.rec: no such file")
    assert not (tmp_path / "replay.json").exists()


def test_torn_record_replays_the_intact_frames(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = write_mission(tmp_path)
    (tmp_path / "report.json").write_text(json.dumps({"mission": {"source": str(mission)}}))
    (tmp_path / "detections.rec").write_bytes((500).to_bytes(4, "little") + b"\x00" * 10)
    assert main(["replay", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "torn record" in out and "replayed 0 frames" in out
    summary = json.loads((tmp_path / "replay.json").read_text())
    assert summary["frames_fused"] == 0 and summary["search"]["targets_found"] == 0
    assert (tmp_path / "replay.png").stat().st_size > 0
