"""The resume replay (pure parts): scanning a detection record, replaying frames after a checkpoint, a torn
last record, decisions after the checkpoint, and the energy carried across a crash."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from companion.core.belief import BeliefMap
from companion.core.sensor import log_odds_delta
from companion.mission.config.mission_config import DetectionsConfig
from companion.mission.core.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from companion.mission.core.detections_intake import DetectionIntake, write_record
from companion.mission.core.energy_monitor import resumed_spend_j
from companion.mission.core.resume import (
    cut_torn_tail,
    decisions_after,
    read_events,
    replay_frames,
    scan_record_file,
    scan_records,
)
from tests.companion.mission.mission_helpers import SMALL_GRID, payload


def _record(payloads: list[bytes]) -> bytes:
    buf = io.BytesIO()
    for p in payloads:
        write_record(buf, p)
    return buf.getvalue()


def _frames(n: int) -> list[bytes]:
    return [payload(seq=k, t_s=float(k), pose_ne_m=(2.0 + 2.5 * (k % 9), 5.0), z=1, u=0.1) for k in range(n)]


def _belief() -> BeliefMap:
    return BeliefMap(SMALL_GRID, np.full(SMALL_GRID.shape, 0.3))


def _intake(belief: BeliefMap) -> DetectionIntake:
    return DetectionIntake(belief, "uav1", DetectionsConfig())


def _fused(payloads: list[bytes]) -> BeliefMap:
    from companion.core.detections import decode

    b = _belief()
    for p in payloads:
        m = decode(p)
        b.update_log_odds(m.cells, log_odds_delta(m.z, m.error_rate))
    return b


def test_scan_finds_every_record_and_its_end() -> None:
    frames = _frames(5)
    scan = scan_records(_record(frames))
    assert scan.payloads == tuple(frames) and scan.problem is None
    assert scan.ends_bytes == tuple(np.cumsum([4 + len(p) for p in frames]).tolist())
    after, problem = scan.after(scan.ends_bytes[1])
    assert after == tuple(frames[2:]) and problem is None
    assert scan.after(0) == (tuple(frames), None)
    assert scan.after(scan.intact_bytes) == ((), None)


@pytest.mark.parametrize("cut", [1, 3, 4, 10])
def test_a_torn_last_record_is_dropped_with_one_line(cut: int) -> None:
    frames = _frames(4)
    data = _record(frames)
    torn = data + _record(_frames(5)[4:])[:cut]  # the kill landed mid-write of a fifth frame
    scan = scan_records(torn)
    assert scan.payloads == tuple(frames) and scan.intact_bytes == len(data)
    assert scan.problem is not None and "\n" not in scan.problem
    assert "torn" in scan.problem and f"{cut} trailing bytes dropped" in scan.problem
    assert "4 intact records kept" in scan.problem


def test_a_corrupt_length_prefix_stops_the_scan() -> None:
    frames = _frames(3)
    data = _record(frames) + (2**31).to_bytes(4, "little") + b"x" * 100
    scan = scan_records(data)
    assert scan.payloads == tuple(frames) and scan.problem is not None and "corrupt record" in scan.problem


def test_cut_torn_tail_makes_appends_readable_again(tmp_path: Path) -> None:
    path = tmp_path / "detections.rec"
    frames = _frames(6)
    path.write_bytes(_record(frames[:3]) + _record(frames[3:4])[:7])
    scan = scan_record_file(path)
    cut_torn_tail(path, scan)
    with open(path, "ab", buffering=0) as fh:  # what the resumed daemon appends
        for p in frames[4:]:
            write_record(fh, p)
    again = scan_record_file(path)
    assert again.problem is None and again.payloads == tuple(frames[:3] + frames[4:])
    assert scan_record_file(tmp_path / "missing.rec").payloads == ()


def test_an_offset_that_is_no_record_boundary_replays_nothing_and_says_so() -> None:
    frames = _frames(3)
    scan = scan_records(_record(frames))
    after, problem = scan.after(scan.ends_bytes[0] + 1)
    assert after == () and problem is not None and "no record boundary" in problem
    after, problem = scan.after(scan.intact_bytes + 50)  # a record shorter than the checkpoint says
    assert after == () and problem is not None and "fewer than the checkpoint" in problem


def test_checkpoint_plus_replay_equals_the_belief_of_every_frame() -> None:
    frames = _frames(12)
    data = _record(frames)
    scan = scan_records(data)
    at_ckpt = _fused(frames[:7])  # the belief the checkpoint holds: the first 7 frames
    after, problem = scan.after(scan.ends_bytes[6])
    found = {(int(c[0]), int(c[1])): 0.0 for c in at_ckpt.found_cells().tolist()}  # the checkpoint's
    intake = _intake(at_ckpt)
    intake.found_at_s.update(found)
    result = replay_frames(intake, after)
    found = intake.found_at_s
    assert problem is None and result.fused == 5 and result.skipped == 0
    every = _fused(frames)
    assert np.array_equal(at_ckpt.log_odds, every.log_odds)  # bit for bit, 0 frames lost
    assert np.array_equal(at_ckpt.coverage, every.coverage)
    assert set(found) == {tuple(c) for c in every.found_cells().tolist()}  # targets latched by the replay
    assert result.newly_found and all(t >= 7.0 for _, t in result.newly_found)  # at capture time


def test_replay_skips_and_names_a_frame_that_does_not_decode() -> None:
    frames = _frames(3)
    b = _belief()
    result = replay_frames(_intake(b), [frames[0], b"garbage", frames[1]])
    assert (result.fused, result.skipped) == (2, 1)
    assert len(result.problems) == 1 and "recorded frame 1" in result.problems[0]
    assert np.array_equal(b.log_odds, _fused(frames[:2]).log_odds)


def _log(tmp_path: Path, events: list[dict[str, object]], torn: str = "") -> Path:
    path = tmp_path / "mission.jsonl"
    path.write_text("".join(json.dumps(e) + "\n" for e in events) + torn)
    return path


def test_decisions_after_the_checkpoint_are_counted_from_the_last_run(tmp_path: Path) -> None:
    events: list[dict[str, object]] = [
        {"event": "startup"},
        *({"event": "decision", "number": k} for k in range(6)),  # an earlier run
        {"event": "startup"},
        *({"event": "decision", "number": k} for k in range(4, 9)),
        {"event": "checkpoint", "ok": True, "decisions": 9},
        {"event": "decision", "number": 9},
        {"event": "fallback", "brake_edge": 12},  # decision 10: a brake fallback, unnumbered
        {"event": "decision", "number": 11},
        {"event": "fallback", "brake_edge": 3},  # decision 12
        {"event": "fallback", "brake_edge": -1},  # a hold at hover: no primitive committed
    ]
    read, problem = read_events(_log(tmp_path, events, torn='{"event": "decis'))
    assert problem is not None and "line 20" in problem and "\n" not in problem
    later = decisions_after(read, 9)
    assert later.count == 4 and later.numbers == (9, 11)
    assert decisions_after(read[:-4], 9).count == 1
    # no planned decision after the checkpoint: the brakes after its log line count
    only_brakes = [*read[:14], {"event": "fallback", "brake_edge": 5}]
    assert decisions_after(only_brakes, 9).count == 1


def test_energy_across_a_crash_is_the_battery_counter_counted_once() -> None:
    # first run armed at 1000 J consumed; the checkpoint said 5000 J spent (incl. 600 J committed and
    # never flown); at the resume the battery has counted 7200 J since power-on
    assert resumed_spend_j(5000.0, 1000.0, 0.0, 7200.0) == pytest.approx(6200.0)
    # a second resume carries the first one's carry plus the battery since the resumed run armed
    assert resumed_spend_j(9000.0, 7200.0, 6200.0, 9500.0) == pytest.approx(8500.0)
    # the counter restarted (below its value at arming) or is unknown: the checkpoint's spend
    assert resumed_spend_j(5000.0, 1000.0, 0.0, 200.0) == 5000.0
    assert resumed_spend_j(5000.0, float("nan"), 0.0, 7200.0) == 5000.0


def test_checkpoint_keeps_where_its_belief_ends_in_the_record(tmp_path: Path) -> None:
    ck = Checkpoint(
        _belief(), "id", 10.0, 0, np.zeros(2), np.zeros((0, 2), np.int64), np.zeros(0), 3, 1.0,
        record_start_bytes=40, record_end_bytes=900, record_count=7,
    )
    save_checkpoint(tmp_path / "c.npz", ck)
    back = load_checkpoint(tmp_path / "c.npz")
    assert (back.record_start_bytes, back.record_end_bytes, back.record_count) == (40, 900, 7)
    old = {k: v for k, v in ck.to_arrays().items() if not k.startswith("record_")}
    np.savez(tmp_path / "old.npz", **old)  # a checkpoint written before these fields existed
    assert load_checkpoint(tmp_path / "old.npz").record_end_bytes == -1
