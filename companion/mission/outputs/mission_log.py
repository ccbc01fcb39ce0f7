"""The JSONL mission log: one JSON object per line, flushed per line, so a crash loses nothing written.

Every line has ``event`` (what happened), ``t_vehicle_s`` (vehicle time) and ``wall_utc`` (ISO
8601), then the event's own fields: ``transition`` (from, to, reason), ``decision`` (node,
action, edge, energy, margin), ``detection_rejected`` (reason, detail), ``link`` (event),
``geofence`` (clamped setpoint), ``checkpoint``, ``battery``, ``outcome``, ...
Values numpy or pathlib give are converted; non-finite floats become null.
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path
from typing import Any, TextIO

from companion.mission.outputs.report import jsonable


class MissionLog:
    """Appends events to a JSONL file (see the module docstring). Close it (idempotent)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._fh: TextIO | None = open(self.path, "a", encoding="utf-8")  # noqa: SIM115
        self.lines = 0

    def event(self, event: str, t_vehicle_s: float, **fields: Any) -> None:
        """Write one line (ignored after close)."""
        if self._fh is None:
            return
        record = {
            "event": event,
            "t_vehicle_s": round(float(t_vehicle_s), 4),
            "wall_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds"),
            **fields,
        }
        self._fh.write(json.dumps(jsonable(record), separators=(",", ":")) + "\n")
        self._fh.flush()
        self.lines += 1

    def close(self) -> None:
        if self._fh is not None:
            fh, self._fh = self._fh, None
            fh.close()


def read_log(path: Path) -> list[dict[str, Any]]:
    """Every event of a mission log, in order."""
    return [json.loads(line) for line in Path(path).read_text(encoding="utf-8").splitlines() if line.strip()]
