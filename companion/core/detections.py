"""The detection message: one processed downward-camera frame, shared by the SITL camera and
the companion daemon. Defined once here, versioned, encoded as compact little-endian binary.

What a belief update needs is all in it: the footprint that was observed (so that "seen,
nothing detected" lowers the belief too), one reading ``z`` in {0, 1} per footprint cell and
the sensor's error rate for that cell (the receiver's log-odds update is then exact:
``+-log((1-u)/u)``), plus the pose at capture and optional sparse object detections.

Wire format, version 1 (all little-endian; ``str`` = u8 length + UTF-8 bytes)::

    magic      4s   b"UADM"
    version    u16  SCHEMA_VERSION
    flags      u16  0 (reserved)
    vehicle_id str  camera_id str
    seq        u32  frame counter per camera (gaps = lost frames)
    capture_t  f64  vehicle time at mid-exposure, s (simulated time in the SITL)
    pose       4 x f64  north, east, down (m, local NED from home), yaw (rad)
    altitude   f64  height above ground at capture, m
    grid       u32 rows, u32 cols, f64 cell_m, f64 origin_n_m, f64 origin_e_m
    n_cells    u32  then i[n] i32, j[n] i32 (row north, col east), z[n] u8, u[n] f64
    n_objects  u16  then per object: class str, score f64, north f64, east f64,
                    cov_nn f64, cov_ne f64, cov_ee f64 (m^2)

Decoding validates everything and raises :class:`DetectionDecodeError` naming the field.
Physical values must also lie in these ranges, whatever the mission (a value outside raises
:class:`DetectionRangeError`, a DetectionDecodeError that says "out of range"):

* ``capture_t``: ``|t| <= MAX_ABS_TIME_S`` (about 300 years);
* ``pose`` north, east, down and object positions: ``|x| <= MAX_ABS_POSITION_M`` (10,000 km);
* ``yaw``: ``|yaw| <= 2 pi`` (both (-pi, pi] and [0, 2 pi) conventions);
* ``altitude``: ``MIN_ALTITUDE_M <= h <= MAX_ALTITUDE_M``;
* object covariances: entries ``<= MAX_COVARIANCE_M2``.

The receiver narrows these to its sensor model (``companion.mission.core.detections_intake``).
The Zenoh key expression is ``uav/<vehicle_id>/detections`` (:func:`detections_key`).
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.core.frames import GridSpec

SCHEMA_VERSION = 1
MAGIC = b"UADM"
_ID_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")
_HEAD = struct.Struct("<4sHH")
_BODY = struct.Struct("<Id4ddIIddd")
_OBJ = struct.Struct("<6d")
MAX_CELLS = 1 << 20
MAX_ABS_TIME_S = 1e10
MAX_ABS_POSITION_M = 1e7
MAX_ABS_YAW_RAD = 2 * math.pi
MIN_ALTITUDE_M, MAX_ALTITUDE_M = -1e4, 1e5
MAX_COVARIANCE_M2 = 1e14

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
UInt8Array = npt.NDArray[np.uint8]


class DetectionDecodeError(ValueError):
    """A detection message that is malformed; ``field`` names the offending field."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"detection message field {field}: {reason}")
        self.field = field
        self.reason = reason


class DetectionRangeError(DetectionDecodeError):
    """A finite physical value outside its stated range (see the module docstring)."""


def detections_key(vehicle_id: str) -> str:
    """Zenoh key expression of one vehicle's detections."""
    _check_id("vehicle_id", vehicle_id)
    return f"uav/{vehicle_id}/detections"


def _check_id(name: str, value: str) -> None:
    if not isinstance(value, str) or not _ID_RE.match(value):
        raise DetectionDecodeError(name, f"{value!r} must be 1-64 characters of A-Z a-z 0-9 _ -")


def _check_finite(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value)):
        raise DetectionDecodeError(name, f"{value!r} is not a finite number")


def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    _check_finite(name, value)
    if not lo <= value <= hi:
        raise DetectionRangeError(name, f"{value!r} is out of range [{lo:g}, {hi:g}]")


@dataclass(frozen=True)
class ObjectDetection:
    """One detected object (e.g. a person) on the ground.

    Attributes:
        class_name: what it is ("person", ...; same charset as ids).
        score: detector confidence in (0, 1].
        position_ne_m: (north, east) on the ground, local NED metres.
        cov_ne_m2: position covariance ((nn, ne), (ne, ee)), m^2, symmetric positive semi-definite.
    """

    class_name: str
    score: float
    position_ne_m: tuple[float, float]
    cov_ne_m2: tuple[tuple[float, float], tuple[float, float]]

    def __post_init__(self) -> None:
        _check_id("objects.class_name", self.class_name)
        _check_finite("objects.score", self.score)
        if not 0 < self.score <= 1:
            raise DetectionDecodeError("objects.score", f"{self.score!r} is not in (0, 1]")
        for v in self.position_ne_m:
            _check_range("objects.position_ne_m", v, -MAX_ABS_POSITION_M, MAX_ABS_POSITION_M)
        (nn, ne), (en, ee) = self.cov_ne_m2
        for v in (nn, ne, en, ee):
            _check_range("objects.cov_ne_m2", v, -MAX_COVARIANCE_M2, MAX_COVARIANCE_M2)
        if ne != en or nn < 0 or ee < 0 or nn * ee - ne * ne < -1e-12:
            raise DetectionDecodeError("objects.cov_ne_m2", f"{self.cov_ne_m2!r} is not symmetric PSD")


@dataclass(frozen=True, eq=False)
class DetectionMessage:
    """One camera frame's readings (see the module docstring for every field's meaning).

    Attributes:
        vehicle_id / camera_id: who saw it. seq: frame counter (u32).
        capture_time_s: vehicle time at capture, s. pose_ned_m: (north, east, down), m.
        yaw_rad: heading at capture. altitude_m: height above ground at capture, m.
        grid: the grid the cells index. cells: (K, 2) int64 [i_north, j_east], inside the grid,
            distinct. z: (K,) uint8 readings in {0, 1}. error_rate: (K,) float64 in (0, 1).
        objects: sparse object detections.
        schema_version: the version this message follows.
    """

    vehicle_id: str
    camera_id: str
    seq: int
    capture_time_s: float
    pose_ned_m: tuple[float, float, float]
    yaw_rad: float
    altitude_m: float
    grid: GridSpec
    cells: IntArray
    z: UInt8Array
    error_rate: FloatArray
    objects: tuple[ObjectDetection, ...] = ()
    schema_version: int = field(default=SCHEMA_VERSION)

    def __post_init__(self) -> None:
        if self.schema_version != SCHEMA_VERSION:
            raise DetectionDecodeError("version", f"{self.schema_version!r} is not {SCHEMA_VERSION}")
        _check_id("vehicle_id", self.vehicle_id)
        _check_id("camera_id", self.camera_id)
        if not (isinstance(self.seq, int) and 0 <= self.seq < 2**32):
            raise DetectionDecodeError("seq", f"{self.seq!r} is not a uint32")
        _check_range("capture_time_s", self.capture_time_s, -MAX_ABS_TIME_S, MAX_ABS_TIME_S)
        _check_range("yaw_rad", self.yaw_rad, -MAX_ABS_YAW_RAD, MAX_ABS_YAW_RAD)
        _check_range("altitude_m", self.altitude_m, MIN_ALTITUDE_M, MAX_ALTITUDE_M)
        if len(self.pose_ned_m) != 3:
            raise DetectionDecodeError("pose_ned_m", f"{self.pose_ned_m!r} is not (north, east, down)")
        for v in self.pose_ned_m:
            _check_range("pose_ned_m", v, -MAX_ABS_POSITION_M, MAX_ABS_POSITION_M)
        object.__setattr__(self, "cells", self._checked_cells())
        object.__setattr__(self, "z", self._checked_z())
        object.__setattr__(self, "error_rate", self._checked_error_rate())
        for arr in (self.cells, self.z, self.error_rate):
            arr.flags.writeable = False
        object.__setattr__(self, "objects", tuple(self.objects))

    def _checked_cells(self) -> IntArray:
        cells = np.asarray(self.cells)
        if cells.ndim != 2 or cells.shape[1] != 2 or not np.issubdtype(cells.dtype, np.integer):
            raise DetectionDecodeError(
                "cells", f"must be (K, 2) integers, got shape {cells.shape} {cells.dtype}"
            )
        if cells.shape[0] > MAX_CELLS:
            raise DetectionDecodeError("cells", f"{cells.shape[0]} cells exceed {MAX_CELLS}")
        cells = cells.astype(np.int64)
        inside = self.grid.contains_cells(cells)
        if not inside.all():
            k = int(np.flatnonzero(~inside)[0])
            raise DetectionDecodeError(
                "cells", f"cells[{k}] = {cells[k].tolist()} is outside the grid {self.grid.shape}"
            )
        flat = cells[:, 0] * self.grid.shape[1] + cells[:, 1]
        if np.unique(flat).size != flat.size:
            raise DetectionDecodeError("cells", "contains duplicate cells")
        return cells

    def _checked_z(self) -> UInt8Array:
        z = np.asarray(self.z)
        k = self.cells.shape[0]
        if z.shape != (k,):
            raise DetectionDecodeError("z", f"must have shape ({k},) like cells, got {z.shape}")
        if z.size and not ((z == 0) | (z == 1)).all():
            raise DetectionDecodeError("z", "readings must be 0 or 1")
        return z.astype(np.uint8)

    def _checked_error_rate(self) -> FloatArray:
        u = np.asarray(self.error_rate, dtype=np.float64)
        k = self.cells.shape[0]
        if u.shape != (k,):
            raise DetectionDecodeError("error_rate", f"must have shape ({k},) like cells, got {u.shape}")
        bad = ~(np.isfinite(u) & (u > 0) & (u < 1))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DetectionDecodeError("error_rate", f"error_rate[{i}] = {u[i]!r} is not in (0, 1)")
        return u

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DetectionMessage):
            return NotImplemented
        scalars = (
            "vehicle_id",
            "camera_id",
            "seq",
            "capture_time_s",
            "pose_ned_m",
            "yaw_rad",
            "altitude_m",
            "grid",
            "objects",
            "schema_version",
        )
        return all(getattr(self, n) == getattr(other, n) for n in scalars) and all(
            np.array_equal(getattr(self, n), getattr(other, n)) for n in ("cells", "z", "error_rate")
        )

    __hash__ = None  # type: ignore[assignment]


def _pack_str(s: str) -> bytes:
    b = s.encode("utf-8")
    return bytes([len(b)]) + b


def encode(msg: DetectionMessage) -> bytes:
    """The wire bytes of a message (format in the module docstring)."""
    g = msg.grid
    parts = [
        _HEAD.pack(MAGIC, msg.schema_version, 0),
        _pack_str(msg.vehicle_id),
        _pack_str(msg.camera_id),
        _BODY.pack(
            msg.seq,
            msg.capture_time_s,
            *msg.pose_ned_m,
            msg.yaw_rad,
            msg.altitude_m,
            g.shape[0],
            g.shape[1],
            g.cell_m,
            *g.origin_ne_m,
        ),
        struct.pack("<I", msg.n_cells),
        msg.cells[:, 0].astype("<i4").tobytes(),
        msg.cells[:, 1].astype("<i4").tobytes(),
        msg.z.tobytes(),
        msg.error_rate.astype("<f8").tobytes(),
        struct.pack("<H", len(msg.objects)),
    ]
    for o in msg.objects:
        parts.append(_pack_str(o.class_name))
        parts.append(
            _OBJ.pack(o.score, *o.position_ne_m, o.cov_ne_m2[0][0], o.cov_ne_m2[0][1], o.cov_ne_m2[1][1])
        )
    return b"".join(parts)


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data, self.pos = memoryview(data), 0

    def take(self, n: int, field: str) -> memoryview:
        if self.pos + n > len(self.data):
            raise DetectionDecodeError(field, f"message truncated ({len(self.data)} bytes)")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, st: struct.Struct, field: str) -> tuple[Any, ...]:
        return st.unpack(self.take(st.size, field))

    def string(self, field: str) -> str:
        n = self.take(1, field)[0]
        try:
            return bytes(self.take(n, field)).decode("utf-8")
        except UnicodeDecodeError:
            raise DetectionDecodeError(field, "is not UTF-8") from None


def _read_readings(r: _Reader) -> tuple[IntArray, UInt8Array, FloatArray]:
    (k,) = r.unpack(struct.Struct("<I"), "n_cells")
    if k > MAX_CELLS:
        raise DetectionDecodeError("n_cells", f"{k} exceeds {MAX_CELLS}")
    i = np.frombuffer(r.take(4 * k, "cells"), dtype="<i4")
    j = np.frombuffer(r.take(4 * k, "cells"), dtype="<i4")
    z = np.frombuffer(r.take(k, "z"), dtype=np.uint8)
    u = np.frombuffer(r.take(8 * k, "error_rate"), dtype="<f8")
    return np.stack([i, j], axis=1).astype(np.int64), z.copy(), u.astype(np.float64)


def _read_objects(r: _Reader) -> tuple[ObjectDetection, ...]:
    (n_obj,) = r.unpack(struct.Struct("<H"), "n_objects")
    objects = []
    for _ in range(n_obj):
        name = r.string("objects.class_name")
        score, on_m, oe_m, cnn, cne, cee = r.unpack(_OBJ, "objects")
        objects.append(ObjectDetection(name, score, (on_m, oe_m), ((cnn, cne), (cne, cee))))
    return tuple(objects)


def decode(data: bytes) -> DetectionMessage:
    """Parse and validate wire bytes; DetectionDecodeError names the first bad field."""
    r = _Reader(bytes(data))
    magic, version, _flags = r.unpack(_HEAD, "magic")
    if magic != MAGIC:
        raise DetectionDecodeError("magic", f"{bytes(magic)!r} is not {MAGIC!r}")
    if version != SCHEMA_VERSION:
        raise DetectionDecodeError(
            "version", f"{version} is not supported (this build reads {SCHEMA_VERSION})"
        )
    vehicle_id, camera_id = r.string("vehicle_id"), r.string("camera_id")
    seq, t, n, e, d, yaw, alt, rows, cols, cell_m, on, oe = r.unpack(_BODY, "header")
    try:
        grid = GridSpec((rows, cols), cell_m, (on, oe))
    except ValueError as exc:
        raise DetectionDecodeError("grid", str(exc)) from None
    cells, z, u = _read_readings(r)
    objects = _read_objects(r)
    if r.pos != len(r.data):
        raise DetectionDecodeError("length", f"{len(r.data) - r.pos} trailing bytes")
    return DetectionMessage(vehicle_id, camera_id, seq, t, (n, e, d), yaw, alt, grid, cells, z, u, objects)
