"""Detection intake: each rejection counted by reason, leaving the belief unchanged; the sensing gate."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from companion.core.belief import BeliefMap
from companion.core.detections import encode
from companion.core.frames import GridSpec
from companion.core.sensor import log_odds_delta
from companion.mission.config.mission_config import DetectionsConfig
from companion.mission.core.detections_intake import DetectionIntake, Reject, read_record, write_record
from tests.companion.mission.mission_helpers import SMALL_GRID, frame, payload

NOW = 100.0


def _intake(records: list[bytes] | None = None) -> DetectionIntake:
    belief = BeliefMap(SMALL_GRID, np.full(SMALL_GRID.shape, 0.3))
    intake = DetectionIntake(
        belief,
        "uav1",
        DetectionsConfig(max_age_s=5.0, max_future_s=0.5),
        None if records is None else records.append,
    )
    intake.begin_segment(0, 90.0)
    return intake


BAD = [
    (b"garbage", Reject.MALFORMED, "magic"),
    (payload(t_s=NOW)[:-5], Reject.MALFORMED, "truncated"),
    (payload(vehicle_id="intruder", t_s=NOW), Reject.WRONG_VEHICLE, "intruder"),
    (encode(frame(GridSpec((12, 12), 3.0, (-5.0, -5.0)), t_s=NOW)), Reject.WRONG_GRID, "grid"),
    (payload(t_s=NOW - 30.0), Reject.STALE, "30.00 s ago"),
    (payload(t_s=NOW + 3.0), Reject.FUTURE, "in the future"),
    (payload(t_s=NOW, pose_ne_m=(-50.0, -50.0), cells=np.array([[0, 0]])), Reject.OUT_OF_AREA, "outside"),
]


@pytest.mark.parametrize(("data", "reason", "detail"), BAD)
def test_bad_frames_are_rejected_counted_and_change_nothing(data: bytes, reason: Reject, detail: str) -> None:
    records: list[bytes] = []
    intake = _intake(records)
    before = intake.belief.to_arrays()
    verdict = intake.handle(data, NOW)
    assert verdict.reject is reason and not verdict.fused and detail in verdict.detail
    assert intake.counters.rejected[reason.value] == 1 and intake.counters.fused == 0
    after = intake.belief.to_arrays()
    assert all(np.array_equal(before[k], after[k]) for k in before)
    assert records == [] and intake.found_at_s == {}


def test_good_frame_is_fused_recorded_and_finds_targets() -> None:
    records: list[bytes] = []
    intake = _intake(records)
    msg = frame(t_s=NOW, z=1, u=0.01)
    verdict = intake.handle(encode(msg), NOW + 0.2)
    assert verdict.fused and verdict.reject is None
    expected = np.full(SMALL_GRID.shape, np.log(0.3 / 0.7))
    expected[msg.cells[:, 0], msg.cells[:, 1]] += log_odds_delta(msg.z, msg.error_rate)
    assert np.allclose(intake.belief.log_odds, expected)
    assert int(intake.belief.coverage.sum()) == msg.n_cells
    assert records == [encode(msg)]
    # one reading of u = 0.01 takes 0.3 to ~0.98: every cell of the footprint is found, at this time
    assert verdict.newly_found.shape == (msg.n_cells, 2)
    cells, times = intake.found_arrays()
    assert cells.shape == (msg.n_cells, 2) and np.all(times == NOW + 0.2)


def test_one_frame_per_centre_cell_per_segment() -> None:
    intake = _intake()
    assert intake.handle(payload(t_s=NOW, pose_ne_m=(5.0, 5.0), z=0), NOW).fused
    gated = intake.handle(payload(t_s=NOW + 0.1, pose_ne_m=(5.5, 5.5), z=0, seq=1), NOW + 0.1)
    assert not gated.fused and gated.reject is None and "already sensed" in gated.detail
    assert intake.counters.gated == 1
    # another centre cell in the same segment is new
    assert intake.handle(payload(t_s=NOW + 0.2, pose_ne_m=(8.0, 5.0), z=0, seq=2), NOW + 0.2).fused
    # the same cell in the next segment is sensed again
    intake.begin_segment(1, NOW + 0.3)
    assert intake.handle(payload(t_s=NOW + 0.4, pose_ne_m=(5.0, 5.0), z=0, seq=3), NOW + 0.4).fused
    # a late frame captured during segment 0 still belongs to segment 0
    assert (
        intake.segment_of(NOW + 0.1) == 0
        and intake.segment_of(NOW + 0.5) == 1
        and intake.segment_of(1.0) == -1
    )
    assert not intake.handle(payload(t_s=NOW + 0.25, pose_ne_m=(8.0, 5.0), z=0, seq=4), NOW + 0.5).fused
    assert intake.counters.as_dict()["fused"] == 3


def test_segments_must_start_in_order_and_restore_found() -> None:
    intake = _intake()
    with pytest.raises(ValueError, match="before the previous"):
        intake.begin_segment(1, 10.0)
    intake.restore_found([[1, 2], [3, 4]], [5.0, 6.0])
    cells, times = intake.found_arrays()
    assert cells.tolist() == [[1, 2], [3, 4]] and times.tolist() == [5.0, 6.0]


def test_withdrawn_segments_no_longer_count() -> None:
    intake = _intake()  # segment 0 from 90 s
    intake.begin_segment(1, 95.0)
    intake.begin_segment(2, 99.0)  # queued, then dropped before it flew
    intake.withdraw_from(97.0)
    assert intake.segment_of(100.0) == 1
    intake.begin_segment(3, 97.0)  # the new plan starts now: no longer "before the previous one"
    assert intake.segment_of(98.0) == 3 and intake.segment_of(96.0) == 1
    with pytest.raises(ValueError, match="before the previous one"):
        intake.begin_segment(4, 96.5)


def test_detection_record_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "d.rec"
    with open(path, "wb") as fh:
        for k in range(3):
            write_record(fh, payload(seq=k))
        fh.write(b"\x10\x00")  # a torn last record
    assert read_record(path) == [payload(seq=k) for k in range(3)]


# --- issue 21 finding 2: sender ids and physical ranges ------------------------------------
def _forced(msg: object, **fields: object) -> bytes:
    """The wire bytes of msg with fields forced past the constructor's checks (a hostile sender)."""
    for name, value in fields.items():
        object.__setattr__(msg, name, value)
    return encode(msg)  # type: ignore[arg-type]


RANGE_CASES = [
    ({"altitude_m": 1e308}, "altitude_m"),
    ({"altitude_m": 100.0}, "sensor model's range [2, 60] m"),
    ({"altitude_m": 1.0}, "sensor model's range"),
    ({"yaw_rad": 1e308}, "yaw_rad"),
    ({"yaw_rad": 7.0}, "yaw_rad"),
    ({"pose_ned_m": (1e308, 5.0, -10.0)}, "pose_ned_m"),
    ({"pose_ned_m": (5.0, -1e308, -10.0)}, "pose_ned_m"),
    ({"pose_ned_m": (5.0, 5.0, 1e308)}, "pose_ned_m"),
    ({"capture_time_s": 1e308}, "capture_time_s"),
    ({"error_rate": np.full(9, 1e-9)}, "error_rate[0] = 1e-09 is out of the sensor model's range"),
    ({"error_rate": np.full(9, 0.49)}, "error_rate[0] = 0.49"),
]


@pytest.mark.parametrize(("fields", "detail"), RANGE_CASES)
def test_absurd_but_finite_values_are_out_of_range_and_change_nothing(
    fields: dict[str, object], detail: str
) -> None:
    intake = _intake()
    before = intake.belief.to_arrays()
    data = _forced(frame(t_s=NOW), **fields)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # finding 2: a 1e308 pose raised a RuntimeWarning in frames.py
        verdict = intake.handle(data, NOW)
    assert verdict.reject is Reject.OUT_OF_RANGE and detail in verdict.detail, verdict.detail
    assert intake.counters.rejected["out_of_range"] == 1 and intake.counters.fused == 0
    after = intake.belief.to_arrays()
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_only_the_configured_camera_ids_are_fused() -> None:
    belief = BeliefMap(SMALL_GRID, np.full(SMALL_GRID.shape, 0.3))
    intake = DetectionIntake(belief, "uav1", DetectionsConfig(camera_ids=("down0", "down1")))
    intake.begin_segment(0, 90.0)
    evil = _forced(frame(t_s=NOW), camera_id="evil")
    verdict = intake.handle(evil, NOW)
    assert verdict.reject is Reject.WRONG_CAMERA and "'evil'" in verdict.detail
    assert intake.handle(_forced(frame(t_s=NOW), camera_id="down1"), NOW).fused
    assert intake.counters.as_dict()["rejected"]["wrong_camera"] == 1  # type: ignore[index]


def test_one_frame_moves_a_cell_by_at_most_the_sensor_bound_below_the_limit() -> None:
    intake = _intake()
    lo_before = np.array(intake.belief.log_odds)
    sensor = intake.sensor
    # the most confident frame the sensor model allows: every cell at min_error_rate, z = 1
    assert intake.handle(payload(t_s=NOW, z=1, u=sensor.min_error_rate), NOW).fused
    moved = np.abs(np.array(intake.belief.log_odds) - lo_before).max()
    bound = np.log((1 - sensor.min_error_rate) / sensor.min_error_rate)
    assert moved == pytest.approx(bound) and bound < intake.belief.log_odds_limit
    # u = 1e-9 would move a cell by 20.7 > 16: rejected (see RANGE_CASES); a sensor model that
    # allows it is refused up front, by the intake and by the mission file
    from companion.core.sensor import SensorConfig

    with pytest.raises(ValueError, match="beyond the log-odds limit"):
        DetectionIntake(intake.belief, "uav1", DetectionsConfig(), sensor=SensorConfig(min_error_rate=1e-9))


def test_camera_ids_are_validated() -> None:
    with pytest.raises(ValueError, match="at least one camera"):
        DetectionsConfig(camera_ids=())
    with pytest.raises(ValueError, match="camera_ids"):
        DetectionsConfig(camera_ids=("bad id",))
