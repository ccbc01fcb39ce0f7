"""What a resumed mission recovers beyond its checkpoint: the frames fused and the decisions taken after it.

A checkpoint is written every ``checkpoint_interval_s``; a crash (SIGKILL, power) between two of
them would lose what was learned in between, although the detection record (``detections.rec``:
u32 little-endian length + payload per fused frame, appended and written through per frame) and
the mission log (``mission.jsonl``, flushed per line) hold it. The checkpoint therefore names
where in the record its belief ends (``record_end_bytes``: the byte offset after the last frame
fused into it) and ``companion run --resume``:

* scans the record (:func:`scan_records`): the intact records and their end offsets; a torn or
  corrupt tail (the kill can land mid-write; a disk can fill) is reported in one line and cut off
  (:func:`cut_torn_tail`), so that the frames appended by the resumed run stay readable;
* replays every intact record after ``record_end_bytes`` into the restored belief with the same
  fusion rule as the intake (:func:`replay_frames` calls :meth:`DetectionIntake.fuse`),
  latching the targets those frames find (at the frame's capture time);
* counts the decisions the crashed run took after the checkpoint from the mission log
  (:func:`decisions_after`) so that the decision count and numbering continue, never repeat.

Energy across a crash is not replayed: the battery's consumed-energy counter is the source of truth
(see :func:`companion.mission.core.energy_monitor.resumed_spend_j`).

Pure functions over bytes and lists, plus small file reads at the edges.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.detections import DetectionDecodeError, decode
from companion.mission.core.detections_intake import DetectionIntake

LENGTH_BYTES = 4
MAX_RECORD_BYTES = 16 * 1024 * 1024  # a length prefix above this is corruption, not a camera frame


@dataclass(frozen=True)
class RecordScan:
    """The intact records of a detection record file.

    Attributes:
        payloads: the intact records' payloads, in order.
        ends_bytes: the byte offset just after each of them.
        size_bytes: the file's size; intact_bytes: the end of the last intact record (0: none).
        problem: one line naming a torn or corrupt tail (None: the file ends on a record).
    """

    payloads: tuple[bytes, ...]
    ends_bytes: tuple[int, ...]
    size_bytes: int
    problem: str | None

    @property
    def intact_bytes(self) -> int:
        return self.ends_bytes[-1] if self.ends_bytes else 0

    def after(self, end_bytes: int) -> tuple[tuple[bytes, ...], str | None]:
        """The payloads recorded after byte offset end_bytes (a record end or 0), and a problem line
        (None when end_bytes is a record boundary of this file)."""
        if end_bytes == 0:
            return self.payloads, None
        k = int(np.searchsorted(np.asarray(self.ends_bytes, dtype=np.int64), end_bytes))
        if k < len(self.ends_bytes) and self.ends_bytes[k] == end_bytes:
            return self.payloads[k + 1 :], None
        if end_bytes > self.intact_bytes:
            why = f"holds {self.intact_bytes} intact bytes, fewer than the checkpoint's {end_bytes}"
        else:
            why = f"has no record boundary at the checkpoint's byte {end_bytes}"
        return (), f"detection record {why}: nothing replayed (the checkpoint's belief is kept)"


def scan_records(data: bytes) -> RecordScan:
    """Split a detection record into its intact records; stop at the first torn or corrupt one."""
    payloads: list[bytes] = []
    ends: list[int] = []
    pos, size = 0, len(data)
    problem: str | None = None
    while pos < size:
        if pos + LENGTH_BYTES > size:
            problem = f"torn length prefix at byte {pos} ({size - pos} of {LENGTH_BYTES} bytes)"
            break
        n = int.from_bytes(data[pos : pos + LENGTH_BYTES], "little")
        if n > MAX_RECORD_BYTES:
            problem = f"corrupt record at byte {pos} (length {n} > {MAX_RECORD_BYTES})"
            break
        if pos + LENGTH_BYTES + n > size:
            problem = f"torn record at byte {pos} ({size - pos - LENGTH_BYTES} of {n} payload bytes)"
            break
        payloads.append(data[pos + LENGTH_BYTES : pos + LENGTH_BYTES + n])
        pos += LENGTH_BYTES + n
        ends.append(pos)
    if problem is not None:
        problem += f": {size - pos} trailing bytes dropped, {len(payloads)} intact records kept"
    return RecordScan(tuple(payloads), tuple(ends), size, problem)


def scan_record_file(path: Path) -> RecordScan:
    """scan_records of a file (a missing file is an empty record)."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        data = b""
    return scan_records(data)


def cut_torn_tail(path: Path, scan: RecordScan) -> None:
    """Truncate the file to its last intact record (when scan found a torn tail), so appends stay framed."""
    if scan.problem is not None and scan.size_bytes > scan.intact_bytes:
        with open(path, "r+b") as fh:
            fh.truncate(scan.intact_bytes)
            fh.flush()
            os.fsync(fh.fileno())


@dataclass
class ReplayResult:
    """What replaying recorded frames did: frames fused, skipped (with why), targets newly found."""

    fused: int = 0
    skipped: int = 0
    newly_found: list[tuple[tuple[int, int], float]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def replay_frames(intake: DetectionIntake, payloads: tuple[bytes, ...] | list[bytes]) -> ReplayResult:
    """Fuse recorded payloads into the intake's belief (in place) with the intake's own fusion rule
    (:meth:`DetectionIntake.fuse`), latching the cells they lift to the found threshold at the frame's
    capture time. A payload that does not decode, is for another area or is outside the sensor
    model's ranges (a damaged or edited record) is skipped and named."""
    out = ReplayResult()
    belief = intake.belief
    for k, payload in enumerate(payloads):
        try:
            msg = decode(payload)
            if msg.grid != belief.grid:
                raise ValueError(f"grid {msg.grid} is not the mission's {belief.grid}")
            problem = intake.sensor_range_problem(msg)
            if problem is not None:
                raise ValueError(problem)
        except (DetectionDecodeError, ValueError) as exc:
            out.skipped += 1
            if len(out.problems) < 5:
                out.problems.append(f"recorded frame {k} after the checkpoint skipped: {exc}")
            continue
        out.fused += 1
        for c in intake.fuse(msg, float(msg.capture_time_s)).tolist():
            out.newly_found.append(((int(c[0]), int(c[1])), float(msg.capture_time_s)))
    return out


@dataclass(frozen=True)
class DecisionsAfter:
    """Decisions the crashed run took after its checkpoint, from the mission log.

    Attributes:
        count: primitives committed after the checkpoint (planned decisions and brake fallbacks);
        numbers: the logged numbers of the planned ones.
    """

    count: int
    numbers: tuple[int, ...]


def read_events(path: Path) -> tuple[list[dict[str, Any]], str | None]:
    """The events of a mission log; a torn or corrupt line (a crash mid-write) is skipped and named."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return [], None
    events: list[dict[str, Any]] = []
    problem: str | None = None
    for i, line in enumerate(text.splitlines()):
        if not line.strip():
            continue
        try:
            ev = json.loads(line)
        except json.JSONDecodeError as exc:
            problem = problem or f"mission log line {i + 1} unreadable ({exc.msg}): skipped"
            continue
        if isinstance(ev, dict):
            events.append(ev)
    return events, problem


def decisions_after(events: list[dict[str, Any]], checkpoint_decisions: int) -> DecisionsAfter:
    """The decisions of the last run in events (from its last ``startup``) after a checkpoint that held
    checkpoint_decisions: every commit numbers itself with the count before it, so the planned
    ``decision`` events numbered >= checkpoint_decisions give the count up to the last of them; the
    brake ``fallback`` events (brake_edge >= 0: they commit a primitive too, unnumbered) after it add
    one each (after the checkpoint's own log line when no planned decision followed it)."""
    start = max((i for i, e in enumerate(events) if e.get("event") == "startup"), default=-1) + 1
    run = events[start:]
    numbers = [
        int(e["number"]) for e in run
        if e.get("event") == "decision" and isinstance(e.get("number"), int)
        and e["number"] >= checkpoint_decisions
    ]
    if numbers:
        top = max(numbers)
        last = max(i for i, e in enumerate(run) if e.get("event") == "decision" and e.get("number") == top)
        count = top + 1 - checkpoint_decisions
    else:
        last = max(
            (i for i, e in enumerate(run) if e.get("event") == "checkpoint" and e.get("ok")
             and e.get("decisions") == checkpoint_decisions),
            default=len(run),
        )
        count = 0
    count += sum(
        1 for e in run[last + 1 :]
        if e.get("event") == "fallback" and isinstance(e.get("brake_edge"), int) and e["brake_edge"] >= 0
    )
    return DecisionsAfter(count, tuple(numbers))
