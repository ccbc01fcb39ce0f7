"""The daemon's checkpoint writes: a snapshot of the mission core, where it stands in the detection
record, written atomically (``core.checkpoint.save_checkpoint``) after the record is fsync'd, each
write logged as a ``checkpoint`` event (ok, or the error, which never stops the flight)."""

from __future__ import annotations

import asyncio
import logging
from concurrent.futures import Executor
from pathlib import Path

from companion.mission.core.checkpoint import Checkpoint, save_checkpoint
from companion.mission.core.mission_core import MissionCore
from companion.mission.flight.phases.context import EventLog
from companion.mission.runtime.record import DetectionRecord

log = logging.getLogger("companion.mission")


class Checkpointer:
    """Writes checkpoints to path (see the module docstring).

    Args: path: the checkpoint file. event: the mission log. executor: the thread for writes off
    the loop (``write_async``).
    """

    def __init__(self, path: Path, event: EventLog, executor: Executor) -> None:
        self.path = path
        self.event = event
        self.executor = executor

    @staticmethod
    def snapshot(core: MissionCore, record: DetectionRecord | None, t_s: float) -> Checkpoint:
        r = record
        start, end, count = (r.start_bytes, r.end_bytes, r.count) if r is not None else (0, 0, 0)
        return core.snapshot(t_s, start, end, count)

    def write(self, core: MissionCore, record: DetectionRecord | None, t_s: float, why: str) -> None:
        """A checkpoint now, on the calling thread."""
        ckpt = self.snapshot(core, record, t_s)
        try:
            if record is not None:
                record.sync()
            save_checkpoint(self.path, ckpt)
        except OSError as exc:
            self._saved(ckpt, why, exc)
            return
        self._saved(ckpt, why, None)

    async def write_async(self, core: MissionCore, record: DetectionRecord | None, t_s: float,
                          why: str) -> None:
        """A checkpoint of now, the file write (and its fsync) in the executor, off the loop."""
        ckpt = self.snapshot(core, record, t_s)
        loop = asyncio.get_running_loop()
        try:
            if record is not None:
                await loop.run_in_executor(self.executor, record.sync)
            await loop.run_in_executor(self.executor, save_checkpoint, self.path, ckpt)
        except OSError as exc:
            self._saved(ckpt, why, exc)
            return
        self._saved(ckpt, why, None)

    def _saved(self, ckpt: Checkpoint, why: str, error: BaseException | None) -> None:
        if error is not None:
            log.error("checkpoint failed: %s", error)
            self.event("checkpoint", ok=False, why=why, error=str(error))
            return
        self.event(
            "checkpoint",
            ok=True,
            why=why,
            decisions=ckpt.decisions,
            spent_j=ckpt.spent_j,
            record_end_bytes=ckpt.record_end_bytes,
            frames=ckpt.record_count,
        )
