"""The mission daemon (``companion run``): startup -> the flight -> shutdown, around the pure cores.

Lifecycle (uvicorn's): **startup** opens the log folder (mission log, detection record,
.tlog), the Zenoh bridge and the MAVLink link, and starts the background tasks; the **main
loop** is the flight (:mod:`companion.mission.flight.controller`); **shutdown** cancels every task with a
reason, waits for them at most ``timeouts.shutdown_grace_s``, writes the final checkpoint and
report and closes the link, Zenoh and the logs. SIGINT / SIGTERM set the stop flag (the search
ends, the vehicle returns home and lands: outcome ABORTED_BY_OPERATOR); a second SIGINT forces
an immediate stop (the vehicle is told to hold; the autopilot flies it from there).

Background tasks and outputs are in :mod:`companion.mission.runtime.daemon_core`.

Everything paces itself on vehicle time (``link.vehicle_time_s`` / ``sleep_vehicle``), so a SITL
running K times faster flies the same mission K times faster. Latency of the stream: the planner
runs in its own process by default (``planner.isolate``; in a thread its numpy calls hold the
GIL), the GIL switch interval is lowered to 1 ms, the objects loaded at startup are frozen out
of the garbage collector (``gc.freeze``) so that collections during the flight stay short, and
``stream.realtime_priority`` can ask for SCHED_RR.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import os
import signal
import sys
from typing import Any

import numpy as np

from companion.mavlink.link import MavlinkLink
from companion.mavlink.mission_items import MissionClient
from companion.mavlink.transport import LinkOpenError
from companion.mission.core.checkpoint import check_fits, load_checkpoint
from companion.mission.core.resume import (
    RecordScan,
    cut_torn_tail,
    decisions_after,
    read_events,
    replay_frames,
    scan_record_file,
)
from companion.mission.core.state_machine import MissionOutcome
from companion.mission.outputs.mission_log import MissionLog
from companion.mission.runtime.daemon_core import DaemonCore
from companion.mission.runtime.planner_worker import PlannerWorker
from companion.mission.runtime.zenoh_bridge import ZenohBridge

log = logging.getLogger("companion.mission")
MONITOR_PERIOD_S = 0.2  # vehicle s between monitor passes
PATH_PERIOD_S = 0.5  # vehicle s between path samples
REJECT_LOG_LIMIT = 20  # rejected detections logged one by one per reason, then every 100th


def _request_realtime(priority: int) -> bool:
    """SCHED_RR at priority for this thread and the threads it starts (not child processes); False if
    refused or not asked for (0)."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_RR | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.warning("realtime priority %d refused (%s): normal scheduling", priority, exc)
        return False
    return True


def _warm_up_io() -> None:
    """Start the checkpoint thread and import what writing a checkpoint needs, before the flight."""
    import io

    np.savez(io.BytesIO(), x=np.zeros(1))


class MissionDaemon(DaemonCore):
    """One mission against one vehicle: startup, the flight, shutdown (see the module docstring).

    Args: as :class:`~companion.mission.runtime.daemon_core.DaemonCore`.

    ``connection_error`` is set (one line naming the URL and the cause) when the flight never
    began because the link could not be opened or no vehicle answered (``companion run`` exits 2).
    """

    connection_error: str | None = None
    _planner_starting: asyncio.Future[None] | None = None

    # ------------------------------------------------------------------ lifecycle
    async def run(self) -> dict[str, Any]:
        """Startup, fly, shutdown; returns the report (also written to log_dir/report.json)."""
        from companion.mission.flight.controller import FlightController

        previous_interval = sys.getswitchinterval()
        sys.setswitchinterval(0.001)
        try:
            await self._startup()
            self.realtime = _request_realtime(self.config.stream.realtime_priority)
            self.event(
                "scheduling", realtime_priority=self.config.stream.realtime_priority, granted=self.realtime
            )
            gc.collect()
            gc.freeze()  # everything loaded so far is permanent: collections during the flight stay short
            self.flight = FlightController(self)
            flight = self.spawn(self.flight.fly(), "flight")
            with contextlib.suppress(asyncio.CancelledError):
                await flight
            if flight.cancelled() and self.sm.outcome is None:
                self.sm.finish(MissionOutcome.FAILED, "forced stop (second SIGINT)", self.t)
        except LinkOpenError as exc:  # no link or no vehicle: nothing flew, one line says why
            self.connection_error = str(exc)
            if self.sm.outcome is None:
                self.sm.finish(MissionOutcome.FAILED, f"{type(exc).__name__}: {exc}", self.t)
        except Exception as exc:
            log.exception("mission failed")
            if self.sm.airborne:  # we were flying it: do not leave it to the offboard-loss failsafe alone
                await self.hold_vehicle(f"mission failed: {exc}")
            if self.sm.outcome is None:
                self.sm.finish(MissionOutcome.FAILED, f"{type(exc).__name__}: {exc}", self.t)
        finally:
            await self._shutdown()
            sys.setswitchinterval(previous_interval)
        return self.report

    async def _startup(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        logged, log_problem = read_events(self.log_dir / "mission.jsonl") if self.resume else ([], None)
        self.mlog = MissionLog(self.log_dir / "mission.jsonl")
        scan = self._open_record()
        if self.resume:
            self._restore(scan, logged, log_problem)
        self._install_signals()
        c = self.config
        self.event(
            "startup",
            connection=self.connection,
            mission=c.source,
            resume=self.resume,
            planner=c.planner.name,
            lattice=self.assets.lattice.name,
        )
        if self.resume_summary:
            self.event("resumed", **self.resume_summary)
        if self.planner is None:
            self.planner = PlannerWorker(c)
            self.planner_worker = self.planner
            starting = asyncio.ensure_future(asyncio.to_thread(self.planner.start))
            self._planner_starting = starting  # awaited in _shutdown if startup fails before it is
        else:
            starting = None
        self.bridge = ZenohBridge(
            c.zenoh.listen, c.zenoh.connect, c.detections_key, c.status_key, c.detections.queue_size,
            security=c.zenoh_security(),
        )
        self.bridge.open()
        self.link = await MavlinkLink.open(
            self.connection,
            heartbeat_timeout_s=c.timeouts.heartbeat_s,
            tlog_path=self.log_dir / "flight.tlog",
            signing_key_path=self.signing_key_path,
            source_system=c.mavlink.system_id,
            source_component=c.mavlink.component_id,
        )
        self.mission_client = MissionClient(self.link, c.mavlink.system_id)  # sees HOME_POSITION from now on
        events = self.link.events()  # subscribed now, before any await: CONNECTED cannot be missed
        self.spawn(self._link_events(events), "link-events")
        await asyncio.get_running_loop().run_in_executor(self.io_executor, _warm_up_io)
        if starting is not None:
            await starting
        self.spawn(self._detections(), "detections")
        self.spawn(self._monitor(), "monitor")

    def _open_record(self) -> RecordScan:
        """Open detections.rec for appending, unbuffered, after cutting off a torn last record (a
        crash mid-write) with a one-line warning; its intact records (for a resume's replay)."""
        path = self.log_dir / "detections.rec"
        scan = scan_record_file(path)
        if scan.problem is not None:
            log.warning("%s: %s", path, scan.problem)
            self.event("record_repaired", problem=scan.problem, intact_bytes=scan.intact_bytes)
            cut_torn_tail(path, scan)
        self._record_fh = open(path, "ab", buffering=0)  # noqa: SIM115
        self.record_start_bytes = self.record_bytes = scan.intact_bytes
        return scan

    def _restore(self, scan: RecordScan, events: list[dict[str, Any]], log_problem: str | None) -> None:
        """The checkpoint, plus every frame fused and every decision taken after it (see resume.py)."""
        path = self.log_dir / "checkpoint.npz"
        ckpt = load_checkpoint(path)
        check_fits(ckpt, self.assets.grid, self.assets.lattice.identity, self.assets.lattice.n_vertices, path)
        self.belief = ckpt.belief
        self.intake.belief = ckpt.belief
        self.session.belief = ckpt.belief
        self.intake.restore_found(ckpt.found_cells, ckpt.found_t_s)
        if ckpt.record_end_bytes < 0:
            after: tuple[bytes, ...] = ()
            problem: str | None = "the checkpoint does not say where its belief ends in detections.rec: " \
                "nothing replayed"
        else:
            after, problem = scan.after(ckpt.record_end_bytes)
        replay = replay_frames(self.intake, after)
        later = decisions_after(events, ckpt.decisions)
        self.session.decisions = ckpt.decisions + later.count
        self.record_start_bytes = ckpt.record_start_bytes
        self.record_count = ckpt.record_count + replay.fused
        self.resumed_from = ckpt
        problems = [p for p in (problem, log_problem, *replay.problems) if p is not None]
        for p in problems:
            log.warning("resume: %s", p)
        self.resume_summary = {
            "checkpoint_decisions": ckpt.decisions,
            "decisions_after_checkpoint": later.count,
            "checkpoint_frames": ckpt.record_count,
            "frames_replayed": replay.fused,
            "frames_skipped": replay.skipped,
            "targets_found_in_replay": len(replay.newly_found),
            "record_repaired": scan.problem,
            "problems": problems,
        }
        log.info(
            "resumed from %s: %d decisions (+%d after it), %.0f J spent, %d targets found; "
            "%d fused frames after the checkpoint replayed from detections.rec",
            path,
            ckpt.decisions,
            later.count,
            ckpt.spent_j,
            len(self.intake.found_at_s),
            replay.fused,
        )

    def _install_signals(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, self._on_signal, sig)

    def _on_signal(self, sig: int) -> None:
        self._signals += 1
        if self._signals > 1 and sig == signal.SIGINT:
            log.warning("second SIGINT: forcing the stop")
            self.force_requested.set()
            return
        log.warning(
            "%s: ending the search, returning home and landing (SIGINT again forces)",
            signal.Signals(sig).name,
        )
        self.stop_requested.set()

    async def _shutdown(self) -> None:
        for name in [n for n in self._tasks if n != "flight"] + (
            ["flight"] if "flight" in self._tasks else []
        ):
            await self.cancel(name, "mission shutdown")
        if self.sm.outcome is None:
            self.sm.finish(MissionOutcome.FAILED, "the flight ended without an outcome", self.t)
        self.write_checkpoint("final")
        self._write_report()
        try:
            self.publish_status(final=True)  # the outcome, before the Zenoh session closes
        except Exception as exc:  # the report is written; a failing bridge must not lose the shutdown
            log.warning("final status not published: %s", exc)
        if self.planner_worker is not None:
            starting = self._planner_starting
            if starting is not None and not starting.done():
                self.planner_worker.abandon()
            if starting is not None:
                await asyncio.gather(starting, return_exceptions=True)  # its error, if any, is retrieved
            await asyncio.to_thread(self.planner_worker.close)
        self.executor.shutdown(wait=False, cancel_futures=True)
        self.io_executor.shutdown(wait=True)
        if self.link is not None:
            await self.link.close()
        if self.bridge is not None:
            self.bridge.close()
        if self._record_fh is not None:
            self._record_fh.close()
            self._record_fh = None
        if self.mlog is not None:
            self.mlog.close()
        with contextlib.suppress(Exception):
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
