"""The telemetry log (.tlog) of a flight: every MAVLink frame sent and received, time-stamped.

Format (MAVProxy's and QGroundControl's, read by pymavlink's ``mavutil.mavlink_connection``,
``mavlogdump.py`` and every ground station): a sequence of records, each an 8-byte big-endian
count of microseconds since the UNIX epoch followed by one raw MAVLink frame as it went over
the wire (signature included). Stamps are strictly increasing, even when the wall clock
steps back or two frames share a microsecond.

The stamps are **vehicle time** when the link gives the writer a :class:`VehicleTimeStamps`
clock (the daemon does): UNIX time at the link's start plus the vehicle seconds elapsed since
its first time-stamped message, so a log of a SITL flown at ``--speedup 5`` replays and
summarises (MAVProxy, ``mavlogdump.py``, QGroundControl) at the flight's true duration. Before
the vehicle's first stamp, and for a plain ``TlogWriter``, the stamps are wall time.

Writes go to a buffered file and reach the disk on :meth:`TlogWriter.flush` (the link calls
it once a second) and :meth:`TlogWriter.close`, so a crash loses at most about a second.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends frames to a .tlog file (see the module docstring).

    Args:
        path: the file; its folder must exist. An existing file is appended to (a restarted
            daemon keeps one log per flight).
        clock: UNIX time in seconds (``time.time``), injectable for tests.
    """

    def __init__(self, path: Path, clock: Callable[[], float] = time.time) -> None:
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise ValueError(f"tlog {self.path}: folder {self.path.parent} does not exist")
        try:
            self._file: BinaryIO | None = open(self.path, "ab", buffering=64 * 1024)  # noqa: SIM115
        except OSError as exc:
            raise ValueError(f"tlog {self.path}: cannot open for writing ({exc.strerror or exc})") from None
        self._clock = clock
        self._last_us = 0
        self.records = 0
        self.write_errors = 0

    @property
    def closed(self) -> bool:
        return self._file is None

    def write(self, frame: bytes) -> None:
        """Record one raw frame now (ignored after close; I/O errors are counted, not raised)."""
        if self._file is None:
            return
        stamp_us = max(int(self._clock() * 1e6), self._last_us + 1)
        self._last_us = stamp_us
        try:
            self._file.write(_STAMP.pack(stamp_us) + frame)
        except OSError:
            self.write_errors += 1
            return
        self.records += 1

    def flush(self) -> None:
        if self._file is None:
            return
        try:
            self._file.flush()
        except OSError:
            self.write_errors += 1

    def close(self) -> None:
        """Flush and close; idempotent."""
        if self._file is None:
            return
        f, self._file = self._file, None
        try:
            f.close()
        except OSError:
            self.write_errors += 1


class VehicleTimeStamps:
    """A tlog clock (UNIX seconds) that runs with the vehicle's clock once it is known.

    Before :meth:`bind` and while the vehicle time is unknown (0), it is the wall time since
    construction; from the first vehicle time on it advances by the vehicle seconds elapsed
    (a vehicle restart, its clock going back, continues from the last stamp). Never decreasing.

    Args:
        wall: UNIX time, s. monotonic: a monotonic wall clock, s (both injectable for tests).
    """

    def __init__(
        self, wall: Callable[[], float] = time.time, monotonic: Callable[[], float] = time.monotonic
    ) -> None:
        self._start_unix_s = wall()
        self._start_mono_s = monotonic()
        self._monotonic = monotonic
        self._vehicle_time_s: Callable[[], float] | None = None
        self._anchor: tuple[float, float] | None = None  # (stamp, vehicle s) at the last (re)anchoring
        self._last_vehicle_s = 0.0
        self._last_s = self._start_unix_s

    def bind(self, vehicle_time_s: Callable[[], float]) -> None:
        """Follow this vehicle clock (s since the vehicle's boot; 0 while unknown)."""
        self._vehicle_time_s = vehicle_time_s

    def __call__(self) -> float:
        v = self._vehicle_time_s() if self._vehicle_time_s is not None else 0.0
        if v <= 0.0:
            now = self._start_unix_s + (self._monotonic() - self._start_mono_s)
            if self._anchor is not None:  # the vehicle clock was known: stay on it
                now = self._last_s
        else:
            if self._anchor is None or v < self._last_vehicle_s:
                self._anchor = (self._last_s, v)
            self._last_vehicle_s = v
            now = self._anchor[0] + (v - self._anchor[1])
        self._last_s = max(self._last_s, now)
        return self._last_s
