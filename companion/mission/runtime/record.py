"""The detection record file ``detections.rec``: every fused frame, appended as it is fused.

:meth:`DetectionRecord.open` scans the file, cuts off a torn last record (a crash mid-write) with a
one-line warning, and opens it for appending, unbuffered: one write per frame, so a killed daemon
leaves every frame it fused. It keeps where this mission's first frame begins (``start_bytes``),
where the last fused frame ends (``end_bytes``, what the next checkpoint stores) and how many
frames of this mission the belief holds (``count``, replayed ones included).
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path
from typing import BinaryIO

from companion.mission.core.detections_intake import write_record
from companion.mission.core.resume import RecordScan, cut_torn_tail, scan_record_file

log = logging.getLogger("companion.mission")


class DetectionRecord:
    """The open record file and its offsets (see the module docstring); create with :meth:`open`."""

    def __init__(self, path: Path, fh: BinaryIO, scan: RecordScan) -> None:
        self.path = path
        self.scan = scan  # the intact records found at open (a resume replays those after its checkpoint)
        self._fh: BinaryIO | None = fh
        self.start_bytes = self.end_bytes = scan.intact_bytes
        self.count = 0

    @classmethod
    def open(cls, path: Path) -> DetectionRecord:
        scan = scan_record_file(path)
        if scan.problem is not None:
            log.warning("%s: %s", path, scan.problem)
            cut_torn_tail(path, scan)
        return cls(path, open(path, "ab", buffering=0), scan)

    def append(self, payload: bytes) -> None:
        """Append a fused frame and move the record's end."""
        if self._fh is not None:
            write_record(self._fh, payload)
            self.end_bytes += 4 + len(payload)
            self.count += 1

    def sync(self) -> None:
        """fsync the record (before a checkpoint that names its end is written)."""
        fh = self._fh
        if fh is not None:
            with contextlib.suppress(OSError, ValueError):
                os.fsync(fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
