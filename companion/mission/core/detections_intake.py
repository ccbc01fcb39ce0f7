"""The detection intake: validate camera frames, gate them by the sensing rule, update the belief (pure).

Each payload (bytes from Zenoh) is decoded with the shared schema (``companion.core.detections``)
and checked, in this order; a rejected frame is counted under its reason and changes nothing:

* ``malformed``: the bytes do not decode (the schema names the field);
* ``out_of_range``: a physical value outside its stated range: the schema's bounds
  (``companion.core.detections``: time, pose, yaw, altitude, object positions), then the sensor
  model's: altitude in ``[min_altitude_m, max_altitude_m]``, every error rate in
  ``[min_error_rate, max_error_rate]``, so one frame moves a cell by at most
  ``log((1 - min_error_rate) / min_error_rate)``, which must not exceed the belief's log-odds
  limit (checked too);
* ``wrong_vehicle``: another vehicle's id;
* ``wrong_camera``: a camera id that is not among ``detections.camera_ids`` (the label in the
  payload; that only the camera's certificate may publish at all is Zenoh's mTLS + ACL);
* ``wrong_grid``: the frame's grid is not the mission's search area;
* ``stale`` / ``future``: captured more than ``max_age_s`` before, or ``max_future_s`` after,
  the vehicle time now;
* ``out_of_area``: the pose at capture is outside the search area.

Accepted frames then pass the sensing gate that ``companion.core.search`` defines for training:
one frame per newly entered centre cell per flown segment. The segment a frame belongs to
is found from its capture time (``begin_segment`` tells the intake when each one starts); a
second frame over the same centre cell in the same segment is ``gated`` (counted, not fused).
A fused frame adds ``+-log((1-u)/u)`` per footprint cell with the error rates it carries,
and the cells whose belief reaches the found threshold are latched as found targets.
"""

from __future__ import annotations

import bisect
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, NamedTuple

import numpy as np
import numpy.typing as npt

from companion.core.belief import BeliefMap
from companion.core.detections import DetectionDecodeError, DetectionMessage, DetectionRangeError, decode
from companion.core.sensor import SensorConfig, log_odds_delta
from companion.mission.config.mission_config import DetectionsConfig

IntArray = npt.NDArray[np.int64]
MAX_SEGMENTS_KEPT = 256


class Reject(enum.Enum):
    MALFORMED = "malformed"
    OUT_OF_RANGE = "out_of_range"
    WRONG_VEHICLE = "wrong_vehicle"
    WRONG_CAMERA = "wrong_camera"
    WRONG_GRID = "wrong_grid"
    STALE = "stale"
    FUTURE = "future"
    OUT_OF_AREA = "out_of_area"


class Verdict(NamedTuple):
    """What happened to one payload: fused, gated or rejected (with a readable detail)."""

    fused: bool
    reject: Reject | None
    detail: str
    newly_found: IntArray
    message: DetectionMessage | None


@dataclass
class IntakeCounters:
    received: int = 0
    fused: int = 0
    gated: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {r.value: 0 for r in Reject})

    def as_dict(self) -> dict[str, object]:
        return {
            "received": self.received,
            "fused": self.fused,
            "gated": self.gated,
            "rejected": dict(self.rejected),
            "rejected_total": sum(self.rejected.values()),
        }


class DetectionIntake:
    """Validation + sensing gate + belief update (see the module docstring).

    Args:
        belief: the mission's belief map (updated in place).
        vehicle_id: our vehicle's id.
        config: staleness limits and the camera ids fused.
        on_fused: called with the raw payload of every fused frame (the daemon records them, so
            the belief can be replayed and audited).
        sensor: the camera model whose altitude and error-rate ranges frames must respect
            (default: the built-in one). ValueError if its smallest error rate could move a
            cell beyond the belief's log-odds limit in one frame.
    """

    def __init__(
        self,
        belief: BeliefMap,
        vehicle_id: str,
        config: DetectionsConfig,
        on_fused: Callable[[bytes], None] | None = None,
        sensor: SensorConfig | None = None,
    ) -> None:
        self.belief = belief
        self.vehicle_id = vehicle_id
        self.config = config
        self.sensor = SensorConfig() if sensor is None else sensor
        self.camera_ids = frozenset(config.camera_ids)
        self.max_frame_log_odds = _logit(1.0 - self.sensor.min_error_rate)
        if self.max_frame_log_odds > belief.log_odds_limit:
            raise ValueError(
                f"sensor min_error_rate {self.sensor.min_error_rate!r} moves a cell by "
                f"{self.max_frame_log_odds:.1f} in one frame, beyond the log-odds limit "
                f"{belief.log_odds_limit}"
            )
        self.counters = IntakeCounters()
        self.found_at_s: dict[tuple[int, int], float] = {}
        self._on_fused = on_fused
        self._seg_starts: list[float] = []
        self._seg_ids: list[int] = []
        self._seen: dict[int, set[tuple[int, int]]] = {}

    def begin_segment(self, segment_id: int, start_s: float) -> None:
        """Segment segment_id starts at vehicle time start_s (ids and times increasing)."""
        if self._seg_starts and start_s < self._seg_starts[-1]:
            raise ValueError(f"segment {segment_id} starts at {start_s} s, before the previous one")
        self._seg_starts.append(float(start_s))
        self._seg_ids.append(int(segment_id))
        if len(self._seg_starts) > MAX_SEGMENTS_KEPT:
            old = self._seg_ids[0]
            del self._seg_starts[0], self._seg_ids[0]
            self._seen.pop(old, None)

    def withdraw_from(self, start_s: float) -> None:
        """Forget the segments due to start at or after vehicle time start_s: the stream dropped
        them before they flew (control was taken back and a new plan starts now)."""
        k = bisect.bisect_left(self._seg_starts, float(start_s))
        for seg in self._seg_ids[k:]:
            self._seen.pop(seg, None)
        del self._seg_starts[k:], self._seg_ids[k:]

    def segment_of(self, t_s: float) -> int:
        """The segment flown at vehicle time t_s (-1 before the first)."""
        k = bisect.bisect_right(self._seg_starts, t_s) - 1
        return self._seg_ids[k] if k >= 0 else -1

    def handle(self, payload: bytes, now_s: float) -> Verdict:
        """Process one payload at vehicle time now_s (see the module docstring)."""
        self.counters.received += 1
        if not isinstance(payload, bytes | bytearray | memoryview):
            return self._reject(Reject.MALFORMED, f"payload is a {type(payload).__name__}, not bytes", None)
        try:
            msg = decode(payload)
        except DetectionRangeError as exc:
            return self._reject(Reject.OUT_OF_RANGE, str(exc), None)
        except DetectionDecodeError as exc:
            return self._reject(Reject.MALFORMED, str(exc), None)
        problem = self._check(msg, now_s)
        if problem is not None:
            return self._reject(problem[0], problem[1], msg)
        grid = self.belief.grid
        centre = tuple(int(c) for c in grid.cell_of(msg.pose_ned_m[:2]))
        seen = self._seen.setdefault(self.segment_of(msg.capture_time_s), set())
        if centre in seen:
            self.counters.gated += 1
            return Verdict(False, None, f"centre cell {centre} already sensed in this segment", _NONE, msg)
        newly_found = self.fuse(msg, now_s)
        seen.add((centre[0], centre[1]))
        self.counters.fused += 1
        if self._on_fused is not None:
            self._on_fused(bytes(payload))
        return Verdict(True, None, "", newly_found, msg)

    def fuse(self, msg: DetectionMessage, found_at_s: float) -> IntArray:
        """The one fusion rule (live frames and the resume replay alike): the frame's sensor log-odds
        into the belief, then latch the cells it lifted to the found threshold at found_at_s.
        Returns the newly found cells (K, 2)."""
        self.belief.update_log_odds(msg.cells, log_odds_delta(msg.z, msg.error_rate))
        return self._latch(msg, found_at_s)

    def sensor_range_problem(self, msg: DetectionMessage) -> str | None:
        """Why msg is outside the sensor model's ranges (None: within them)."""
        return self._check_sensor_ranges(msg)

    def _check(self, msg: DetectionMessage, now_s: float) -> tuple[Reject, str] | None:
        grid = self.belief.grid
        if msg.vehicle_id != self.vehicle_id:
            return Reject.WRONG_VEHICLE, f"vehicle_id {msg.vehicle_id!r} is not {self.vehicle_id!r}"
        if msg.camera_id not in self.camera_ids:
            return Reject.WRONG_CAMERA, f"camera_id {msg.camera_id!r} is not one of {sorted(self.camera_ids)}"
        if msg.grid != grid:
            return Reject.WRONG_GRID, f"grid {msg.grid} is not the mission's {grid}"
        out_of_range = self._check_sensor_ranges(msg)
        if out_of_range is not None:
            return Reject.OUT_OF_RANGE, out_of_range
        age = now_s - msg.capture_time_s
        if age > self.config.max_age_s:
            return Reject.STALE, f"captured {age:.2f} s ago (limit {self.config.max_age_s} s)"
        if -age > self.config.max_future_s:
            return Reject.FUTURE, f"captured {-age:.2f} s in the future (limit {self.config.max_future_s} s)"
        if not bool(grid.contains_cells(grid.cell_of(msg.pose_ned_m[:2]))):
            return Reject.OUT_OF_AREA, f"pose {msg.pose_ned_m[:2]} is outside the search area"
        return None

    def _check_sensor_ranges(self, msg: DetectionMessage) -> str | None:
        """Altitude and error rates within the sensor model's ranges, or what is not."""
        s = self.sensor
        if not s.min_altitude_m <= msg.altitude_m <= s.max_altitude_m:
            return (
                f"altitude_m {msg.altitude_m!r} is out of the sensor model's range "
                f"[{s.min_altitude_m:g}, {s.max_altitude_m:g}] m"
            )
        u = msg.error_rate
        bad = (u < s.min_error_rate) | (u > s.max_error_rate)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            return (
                f"error_rate[{k}] = {float(u[k])!r} is out of the sensor model's range "
                f"[{s.min_error_rate:g}, {s.max_error_rate:g}]"
            )
        return None

    def _reject(self, reason: Reject, detail: str, msg: DetectionMessage | None) -> Verdict:
        self.counters.rejected[reason.value] += 1
        return Verdict(False, reason, detail, _NONE, msg)

    def _latch(self, msg: DetectionMessage, now_s: float) -> IntArray:
        if msg.cells.shape[0] == 0:
            return _NONE
        lo = self.belief.log_odds[msg.cells[:, 0], msg.cells[:, 1]]
        hit = msg.cells[lo >= _logit(self.belief.found_threshold)]
        new = [c for c in map(tuple, hit.tolist()) if c not in self.found_at_s]
        for c in new:
            self.found_at_s[(int(c[0]), int(c[1]))] = float(now_s)
        return np.asarray(new, dtype=np.int64).reshape(-1, 2)

    def restore_found(self, cells: npt.ArrayLike, times_s: npt.ArrayLike) -> None:
        """Latched targets from a checkpoint: cells (K, 2), times (K,) s."""
        for c, t in zip(
            np.asarray(cells, dtype=np.int64).reshape(-1, 2).tolist(),
            np.asarray(times_s, dtype=np.float64).reshape(-1).tolist(),
            strict=True,
        ):
            self.found_at_s[(int(c[0]), int(c[1]))] = float(t)

    def found_arrays(self) -> tuple[IntArray, npt.NDArray[np.float64]]:
        """Found cells (K, 2) and their first-found vehicle times (K,), in order found."""
        items = sorted(self.found_at_s.items(), key=lambda kv: kv[1])
        cells = np.asarray([c for c, _ in items], dtype=np.int64).reshape(-1, 2)
        return cells, np.asarray([t for _, t in items], dtype=np.float64)


_NONE = np.zeros((0, 2), dtype=np.int64)


def _logit(p: float) -> float:
    return math.log(p) - math.log1p(-p)


def write_record(fh: BinaryIO, payload: bytes) -> None:
    """Append one fused payload to a detection record (u32 little-endian length + bytes)."""
    fh.write(len(payload).to_bytes(4, "little") + payload)


def read_record(path: Path | str) -> list[bytes]:
    """The payloads of a detection record file, in order (a truncated last record is dropped)."""
    data = Path(path).read_bytes()
    out, pos = [], 0
    while pos + 4 <= len(data):
        n = int.from_bytes(data[pos : pos + 4], "little")
        if pos + 4 + n > len(data):
            break
        out.append(data[pos + 4 : pos + 4 + n])
        pos += 4 + n
    return out
