"""The detection message schema (companion.core.detections): round trip and typed decode errors."""

from __future__ import annotations

import struct
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core import detections as det
from companion.core.detections import DetectionDecodeError, DetectionMessage, ObjectDetection
from companion.core.frames import GridSpec

GRID = GridSpec((30, 40), 2.0, (-10.0, 5.0))


def message(**kw: Any) -> DetectionMessage:
    base: dict[str, Any] = dict(
        vehicle_id="uav1",
        camera_id="down0",
        seq=7,
        capture_time_s=12.5,
        pose_ned_m=(1.0, 2.0, -10.0),
        yaw_rad=0.3,
        altitude_m=10.0,
        grid=GRID,
        cells=np.array([[3, 4], [3, 5], [4, 4]]),
        z=np.array([0, 1, 0], dtype=np.uint8),
        error_rate=np.array([0.11, 0.01, 0.21]),
        objects=(ObjectDetection("person", 0.99, (-2.0, 15.0), ((0.3, 0.0), (0.0, 0.3))),),
    )
    base.update(kw)
    return DetectionMessage(**base)


def test_round_trip_is_exact() -> None:
    msg = message()
    back = det.decode(det.encode(msg))
    assert back == msg and back.schema_version == det.SCHEMA_VERSION
    assert back.error_rate.dtype == np.float64 and back.error_rate[1] == 0.01  # exact, not float32
    assert not back.cells.flags.writeable


def test_an_empty_footprint_still_round_trips() -> None:
    msg = message(
        cells=np.zeros((0, 2), dtype=np.int64), z=np.zeros(0, np.uint8), error_rate=np.zeros(0), objects=()
    )
    assert det.decode(det.encode(msg)) == msg


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.floats(-1e6, 1e6),
    st.lists(
        st.tuples(st.integers(0, 29), st.integers(0, 39), st.booleans(), st.floats(1e-6, 0.999)),
        max_size=80,
        unique_by=lambda t: (t[0], t[1]),
    ),
)
def test_round_trip_property(seq: int, t: float, cells: list[tuple[int, int, bool, float]]) -> None:
    arr = np.array([(i, j) for i, j, _, _ in cells], dtype=np.int64).reshape(-1, 2)
    msg = message(
        seq=seq,
        capture_time_s=t,
        cells=arr,
        z=np.array([int(b) for _, _, b, _ in cells], np.uint8),
        error_rate=np.array([u for *_, u in cells], dtype=np.float64),
        objects=(),
    )
    assert det.decode(det.encode(msg)) == msg


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"cells": np.array([[30, 0]])}, "cells"),
        ({"cells": np.array([[1, 1], [1, 1]])}, "cells"),
        ({"cells": np.array([[1.0, 2.0]])}, "cells"),
        ({"z": np.array([0, 2, 0])}, "z"),
        ({"z": np.array([0, 1])}, "z"),
        ({"error_rate": np.array([0.1, 0.0, 0.2])}, "error_rate"),
        ({"error_rate": np.array([0.1, np.nan, 0.2])}, "error_rate"),
        ({"vehicle_id": "uav 1"}, "vehicle_id"),
        ({"camera_id": ""}, "camera_id"),
        ({"seq": -1}, "seq"),
        ({"capture_time_s": float("inf")}, "capture_time_s"),
        ({"pose_ned_m": (1.0, 2.0)}, "pose_ned_m"),
        ({"schema_version": 2}, "version"),
    ],
)
def test_bad_messages_are_refused_naming_the_field(kw: dict[str, Any], field: str) -> None:
    if "cells" in kw and "z" not in kw:
        n = len(kw["cells"])
        kw = {**kw, "z": np.zeros(n, np.uint8), "error_rate": np.full(n, 0.1)}
    with pytest.raises(DetectionDecodeError) as err:
        message(**kw)
    assert err.value.field == field


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"score": 0.0}, "objects.score"),
        ({"cov_ne_m2": ((1.0, 0.5), (0.4, 1.0))}, "objects.cov_ne_m2"),
        ({"cov_ne_m2": ((-1.0, 0.0), (0.0, 1.0))}, "objects.cov_ne_m2"),
        ({"class_name": "two words"}, "objects.class_name"),
    ],
)
def test_bad_objects_are_refused(kw: dict[str, Any], field: str) -> None:
    good = ObjectDetection("person", 0.9, (0.0, 0.0), ((1.0, 0.0), (0.0, 1.0)))
    with pytest.raises(DetectionDecodeError) as err:
        replace(good, **kw)
    assert err.value.field == field


def _corrupt(data: bytes, offset: int, value: bytes) -> bytes:
    return data[:offset] + value + data[offset + len(value) :]


def test_decode_errors_name_the_field() -> None:
    data = det.encode(message())
    cases = {
        "magic": b"XXXX" + data[4:],
        "version": _corrupt(data, 4, struct.pack("<H", 9)),
        "length": data + b"\x00",
        "vehicle_id": _corrupt(data, 8, b"\x04\xff\xfe\xfd\xfc"),
    }
    for field, bad in cases.items():
        with pytest.raises(DetectionDecodeError) as err:
            det.decode(bad)
        assert err.value.field == field, field
    for cut in (3, 20, 60, len(data) - 1):
        with pytest.raises(DetectionDecodeError, match=r"truncated|length"):
            det.decode(data[:cut])
    header = 8 + 1 + 4 + 1 + 5  # magic+version+flags, "uav1", "down0"
    rows_at = header + 4 + 8 * 6
    with pytest.raises(DetectionDecodeError) as err:
        det.decode(_corrupt(data, rows_at, struct.pack("<I", 0)))
    assert err.value.field == "grid"
    n_at = rows_at + 8 + 24
    with pytest.raises(DetectionDecodeError) as err:
        det.decode(_corrupt(data, n_at, struct.pack("<I", 2**31)))
    assert err.value.field == "n_cells"


def test_the_key_expression_and_its_id_check() -> None:
    assert det.detections_key("uav1") == "uav/uav1/detections"
    with pytest.raises(DetectionDecodeError, match="vehicle_id"):
        det.detections_key("uav/*")
