"""The telemetry log (.tlog) of a flight: every MAVLink frame sent and received, time-stamped.

Format (MAVProxy's and QGroundControl's, read by pymavlink's ``mavutil.mavlink_connection``,
``mavlogdump.py`` and every ground station): a sequence of records, each an 8-byte big-endian
count of microseconds since the UNIX epoch followed by one raw MAVLink frame as it went over
the wire (signature included). Stamps are strictly increasing, even when the wall clock
steps back or two frames share a microsecond.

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
