"""The mission daemon (``companion run``): the I/O shell around the mission core and the flight.

Composition: a :class:`~companion.mission.runtime.lifecycle.Lifecycle` (startup -> the flight ->
shutdown, signals, the owned tasks), a :class:`~companion.mission.core.mission_core.MissionCore`
(state machine, the one belief, energy monitor, search session, detection intake; a resumed
mission builds a new one from the checkpoint and the daemon swaps that one object in), the
:class:`~companion.mission.flight.controller.FlightController` (given the core, the link and the
planner) and one :class:`~companion.mission.core.interrupts.InterruptChannel` that the signals,
the link events and the telemetry watch raise interrupts on and the flight waits on.

**Startup** opens the log folder (mission log, detection record, .tlog), restores a resumed
mission, the Zenoh bridge and the MAVLink link, and starts the background tasks, each owned and
cancelled with a reason at shutdown:

* ``link-events``: LOST / RECONNECTED -> LINK_LOST / LINK_BACK on the interrupt channel;
* ``detections``: payloads from the Zenoh bridge -> the intake (one per loop turn, so a burst never
  delays a setpoint);
* ``monitor``: battery -> energy monitor, the telemetry watch (BATTERY_CRITICAL, OFFBOARD_LOST),
  path samples, live status, progress lines, periodic atomic checkpoints (written in a worker
  thread, off the loop).

The **main task** is the flight (its own tasks: ``airborne``, ``stream``). **Shutdown** cancels
every task with a reason, waits for them at most ``timeouts.shutdown_grace_s``, writes the final
checkpoint and report, publishes the final status and closes the planner, the link, Zenoh and the
logs. SIGINT / SIGTERM: OPERATOR_STOP (the search ends, the vehicle returns home and lands:
outcome ABORTED_BY_OPERATOR); a second SIGINT: FORCED_STOP (the vehicle is told to hold).

Everything paces itself on vehicle time (``link.vehicle_time_s`` / ``sleep_vehicle``), so a SITL
running K times faster flies the same mission K times faster. Latency of the stream: the planner
runs in its own process by default (``planner.isolate``; in a thread its numpy calls hold the
GIL), the GIL switch interval is lowered to 1 ms, the objects loaded at startup are frozen out
of the garbage collector (``gc.freeze``) so that collections during the flight stay short, and
``stream.realtime_priority`` can ask for SCHED_RR.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import os
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from companion.mavlink.link import MavlinkLink
from companion.mavlink.mission_items import MissionClient
from companion.mavlink.transport import LinkOpenError
from companion.mavlink.values import LinkEvent
from companion.mission.core.assets import MissionAssets
from companion.mission.core.checkpoint import check_fits, load_checkpoint
from companion.mission.core.interrupts import Interrupt, InterruptChannel, TelemetryWatch, link_interrupt
from companion.mission.core.mission_core import MissionCore
from companion.mission.core.resume import decisions_after, read_events, replay_frames
from companion.mission.core.state_machine import MissionOutcome, Transition, classify_mode
from companion.mission.flight.controller import FlightController, hold_vehicle
from companion.mission.flight.phases.context import FlightContext
from companion.mission.flight.streamer import GapStats, Geofence, SetpointStreamer
from companion.mission.outputs.mission_log import MissionLog
from companion.mission.outputs.report import write_report
from companion.mission.outputs.report_build import LinkFacts, RunFacts, build_report
from companion.mission.outputs.status import MissionStatus, progress_line
from companion.mission.runtime.checkpoints import Checkpointer
from companion.mission.runtime.lifecycle import Lifecycle
from companion.mission.runtime.planner_worker import PlannerWorker
from companion.mission.runtime.record import DetectionRecord
from companion.mission.runtime.zenoh_bridge import ZenohBridge
from companion.planners.base import PlanningContext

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


class MissionDaemon:
    """One mission against one vehicle: startup, the flight, shutdown (see the module docstring).

    Args:
        assets: the loaded mission. planner: a companion.planners Planner run in a thread, or None
            for the configured one in its own process (``planner.isolate``; see planner_worker).
        connection: the MAVLink URL (udpin:0.0.0.0:14540, /dev/ttyUSB0,921600, ...).
        log_dir: output folder (created). resume: continue from log_dir/checkpoint.npz.
        signing_key_path: MAVLink 2 signing key file, or None.
        progress: called with a one-line progress view (``status.progress_line``) every
            progress_interval_s vehicle seconds (None: no progress lines).

    ``connection_error`` is set (one line naming the URL and the cause) when the flight never
    began because the link could not be opened or no vehicle answered (``companion run`` exits 2).
    """

    def __init__(
        self,
        assets: MissionAssets,
        planner: Any,
        connection: str,
        log_dir: Path,
        *,
        resume: bool = False,
        signing_key_path: Path | None = None,
        progress: Callable[[str], object] | None = None,
        progress_interval_s: float = 5.0,
    ) -> None:
        self.assets = assets
        self.config = c = assets.config
        self.planner = planner
        self.connection = connection
        self.log_dir = Path(log_dir)
        self.resume = resume
        self.signing_key_path = signing_key_path
        self.progress = progress
        self.progress_interval_s = progress_interval_s
        self.interrupts = InterruptChannel()
        self.lifecycle = Lifecycle(self.interrupts, c.timeouts.shutdown_grace_s)
        self.core = MissionCore.fresh(assets, self._on_transition, self._on_fused)
        self.streamer = SetpointStreamer(
            Geofence.around(assets.grid, c.stream.geofence_margin_m), c.stream.yaw,
            float(np.radians(c.stream.yaw_deg)),
        )
        self.gaps = GapStats()
        self.watch = TelemetryWatch()
        self.link: MavlinkLink | None = None
        self.mission_client: MissionClient | None = None  # fence upload, parameters (set with the link)
        self.bridge: ZenohBridge | None = None
        self.mlog: MissionLog | None = None
        self.record: DetectionRecord | None = None
        self.flight: FlightController | None = None
        self.planner_worker: PlannerWorker | None = None
        self._planner_starting: asyncio.Future[None] | None = None
        self.executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")
        self.io_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="checkpoint")
        self.checkpoints = Checkpointer(self.log_dir / "checkpoint.npz", self.event, self.io_executor)
        self.path: list[tuple[float, float, float]] = []
        self.last_status: MissionStatus | None = None
        self.realtime = False
        self.report: dict[str, Any] = {}
        self.resume_summary: dict[str, Any] = {}  # what --resume recovered beyond the checkpoint
        self.connection_error: str | None = None
        self._rejects_logged: dict[str, int] = {}
        self._wall_start = time.monotonic()

    # ------------------------------------------------------------------ helpers
    @property
    def t(self) -> float:
        """Vehicle time now (s)."""
        return self.link.vehicle_time_s() if self.link is not None else 0.0

    def event(self, name: str, /, **fields: Any) -> None:
        if self.mlog is not None:
            self.mlog.event(name, self.t, **fields)

    def _on_transition(self, tr: Transition) -> None:
        log.info("mission: %s -> %s (%s)", tr.source.value, tr.target.value, tr.reason)
        if self.mlog is not None:
            fields = tr.as_dict()
            fields.pop("t_vehicle_s")
            self.mlog.event("transition", tr.t_vehicle_s, **fields)

    def _on_fused(self, payload: bytes) -> None:
        """A fused frame: appended to detections.rec (the next checkpoint stores the record's end)."""
        if self.record is not None:
            self.record.append(payload)

    def _ask_planner(self, planning: PlanningContext) -> asyncio.Future[int]:
        """The planner on planning, in the planner thread (a worker process's proxy, or the planner)."""
        loop = asyncio.get_running_loop()
        return loop.run_in_executor(self.executor, self.planner.choose, planning)

    # ------------------------------------------------------------------ lifecycle
    async def run(self) -> dict[str, Any]:
        """Startup, fly, shutdown; returns the report (also written to log_dir/report.json)."""
        await self.lifecycle.run(self._startup, self._fly, self._failed, self._shutdown,
                                 on_cancelled=self._fly_cancelled)
        return self.report

    async def _fly(self) -> None:
        assert self.flight is not None
        await self.flight.fly()

    def _fly_cancelled(self) -> None:
        if self.core.sm.outcome is None:
            self.core.sm.finish(MissionOutcome.FAILED, "forced stop (second SIGINT)", self.t)

    async def _failed(self, exc: Exception) -> None:
        sm = self.core.sm
        if isinstance(exc, LinkOpenError):  # no link or no vehicle: nothing flew, one line says why
            self.connection_error = str(exc)
        else:
            log.error("mission failed", exc_info=exc)
            if sm.airborne and self.link is not None:  # do not leave it to the offboard-loss failsafe alone
                await hold_vehicle(self.link, self.event, f"mission failed: {exc}")
        if sm.outcome is None:
            sm.finish(MissionOutcome.FAILED, f"{type(exc).__name__}: {exc}", self.t)

    async def _startup(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        logged, log_problem = read_events(self.log_dir / "mission.jsonl") if self.resume else ([], None)
        self.mlog = MissionLog(self.log_dir / "mission.jsonl")
        self.record = record = DetectionRecord.open(self.log_dir / "detections.rec")
        if record.scan.problem is not None:
            self.event("record_repaired", problem=record.scan.problem, intact_bytes=record.scan.intact_bytes)
        if self.resume:
            self.core = self._resumed_core(record, logged, log_problem)  # the one swap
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
        starting: asyncio.Future[None] | None = None
        if self.planner is None:
            self.planner = self.planner_worker = PlannerWorker(c)
            starting = asyncio.ensure_future(asyncio.to_thread(self.planner_worker.start))
            self._planner_starting = starting  # awaited in _shutdown if startup fails before it is
        self.bridge = ZenohBridge(
            c.zenoh.listen, c.zenoh.connect, c.detections_key, c.status_key, c.detections.queue_size,
            security=c.zenoh_security(),
        )
        self.bridge.open()
        self.link = link = await MavlinkLink.open(
            self.connection,
            heartbeat_timeout_s=c.timeouts.heartbeat_s,
            tlog_path=self.log_dir / "flight.tlog",
            signing_key_path=self.signing_key_path,
            source_system=c.mavlink.system_id,
            source_component=c.mavlink.component_id,
        )
        self.mission_client = MissionClient(link, c.mavlink.system_id)  # sees HOME_POSITION from now on
        events = link.events()  # subscribed now, before any await: CONNECTED cannot be missed
        tasks = self.lifecycle.tasks
        tasks.spawn(self._link_events(events), "link-events")
        await asyncio.get_running_loop().run_in_executor(self.io_executor, _warm_up_io)
        if starting is not None:
            await starting
        tasks.spawn(self._detections(), "detections")
        tasks.spawn(self._monitor(), "monitor")
        self.realtime = _request_realtime(c.stream.realtime_priority)
        self.event("scheduling", realtime_priority=c.stream.realtime_priority, granted=self.realtime)
        gc.collect()
        gc.freeze()  # everything loaded so far is permanent: collections during the flight stay short
        ctx = FlightContext(link, self.core, c, self.event, tasks, self.interrupts)
        self.flight = FlightController(ctx, self._ask_planner, self.streamer, self.gaps, self.mission_client,
                                       self.connection, on_vehicle=self.bridge.warn_if_plaintext)

    def _resumed_core(self, record: DetectionRecord, events: list[dict[str, Any]],
                      log_problem: str | None) -> MissionCore:
        """A core from the checkpoint, plus every frame fused and every decision taken after it (see
        resume.py)."""
        path = self.log_dir / "checkpoint.npz"
        ckpt = load_checkpoint(path)
        a = self.assets
        check_fits(ckpt, a.grid, a.lattice.identity, a.lattice.n_vertices, path)
        if ckpt.record_end_bytes < 0:
            after: tuple[bytes, ...] = ()
            problem: str | None = "the checkpoint does not say where its belief ends in detections.rec: " \
                "nothing replayed"
        else:
            after, problem = record.scan.after(ckpt.record_end_bytes)
        later = decisions_after(events, ckpt.decisions)
        core = MissionCore.from_checkpoint(a, ckpt, later.count, self._on_transition, self._on_fused)
        replay = replay_frames(core.intake, after)
        record.start_bytes = ckpt.record_start_bytes
        record.count = ckpt.record_count + replay.fused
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
            "record_repaired": record.scan.problem,
            "problems": problems,
        }
        log.info(
            "resumed from %s: %d decisions (+%d after it), %.0f J spent, %d targets found; "
            "%d fused frames after the checkpoint replayed from detections.rec",
            path,
            ckpt.decisions,
            later.count,
            ckpt.spent_j,
            len(core.intake.found_at_s),
            replay.fused,
        )
        return core

    async def _shutdown(self) -> None:
        sm = self.core.sm
        if sm.outcome is None:
            sm.finish(MissionOutcome.FAILED, "the flight ended without an outcome", self.t)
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
        if self.record is not None:
            self.record.close()
        if self.mlog is not None:
            self.mlog.close()

    # ------------------------------------------------------------------ background tasks
    async def _link_events(self, events: AsyncIterator[LinkEvent]) -> None:
        assert self.link is not None
        async for ev in events:
            self.event("link", link_event=ev.value, counters=self.link.counters.as_dict())
            interrupt = link_interrupt(ev)
            if interrupt is not None:
                self.interrupts.raise_(interrupt)

    async def _detections(self) -> None:
        assert self.bridge is not None
        while True:
            payload = await self.bridge.get()
            verdict = self.core.intake.handle(payload, self.t)
            if verdict.reject is not None:
                reason = verdict.reject.value
                n = self._rejects_logged.get(reason, 0) + 1
                self._rejects_logged[reason] = n
                if n <= REJECT_LOG_LIMIT or n % 100 == 0:
                    self.event("detection_rejected", reason=reason, detail=verdict.detail, count=n)
            elif verdict.newly_found.size:
                self.event(
                    "targets_found",
                    cells=verdict.newly_found,
                    ne_m=self.assets.grid.center_of(verdict.newly_found),
                )
            await asyncio.sleep(0)  # one payload per loop turn: the setpoint stream goes first

    async def _monitor(self) -> None:
        assert self.link is not None
        next_path = next_status = next_ckpt = next_progress = 0.0
        rate = self.config.zenoh.status_rate_hz
        core = self.core
        while True:
            st = self.link.state
            now = self.t
            core.monitor.observe_battery(st.battery_consumed_j, now)
            self._watch(st)
            if now >= next_path and st.in_air:
                self.path.append((now, st.position_ned_m[0], st.position_ned_m[1]))
                next_path = now + PATH_PERIOD_S
            if rate > 0 and now >= next_status:
                self.publish_status()
                next_status = now + 1.0 / rate
            if self.progress is not None and self.progress_interval_s > 0 and now >= next_progress:
                self.progress(progress_line(self.status()))
                next_progress = now + self.progress_interval_s
            if core.search_started and now >= next_ckpt:
                if next_ckpt > 0:
                    await self.write_checkpoint_async("periodic")
                next_ckpt = now + self.config.checkpoint_interval_s
            await self.link.sleep_vehicle(MONITOR_PERIOD_S)

    def _watch(self, st: Any) -> None:
        """The telemetry watch's interrupts, each logged and raised."""
        core = self.core
        kind = classify_mode(st.mode_name)
        for interrupt in self.watch.check(core.sm.state, core.sm.airborne,
                                          core.monitor.battery_critical(st.battery_remaining_pct), kind,
                                          self.interrupts.raised):
            if interrupt is Interrupt.BATTERY_CRITICAL:
                self.event("battery", critical=True, remaining_pct=st.battery_remaining_pct)
            else:
                self.event("offboard_lost", mode=st.mode_name, kind=kind.value)
            self.interrupts.raise_(interrupt)

    # ------------------------------------------------------------------ outputs
    def status(self, final: bool = False) -> MissionStatus:
        """The live status now (the last one: final=True, with the outcome and its reason)."""
        assert self.link is not None
        core = self.core
        st = self.link.state
        c = core.intake.counters
        spent_j, left_j, margin_j = core.energy_figures()
        return MissionStatus(
            self.config.vehicle_id,
            self.t,
            core.sm.state.value,
            core.sm.outcome.value if core.sm.outcome else None,
            st.position_ned_m,
            st.battery_remaining_pct,
            self.link.link_status.value,
            spent_j,
            left_j,
            core.session.decisions,
            core.confirmed_targets(),
            float(100.0 * core.belief.covered_mask.mean()),
            {
                "fused": c.fused,
                "gated": c.gated,
                "rejected": sum(c.rejected.values()),
                "dropped": self.bridge.dropped if self.bridge is not None else 0,
            },
            reserve_margin_j=margin_j,
            found_ever=len(core.intake.found_at_s),
            final=final,
            reason=(core.sm.outcome_reason or "") if final else "",
        )

    def publish_status(self, final: bool = False) -> None:
        if self.bridge is None or self.link is None:
            return
        status = self.status(final)
        self.last_status = status
        self.bridge.publish_status(status.encode())

    def write_checkpoint(self, why: str) -> None:
        """Atomic checkpoint of belief, budget, node and found targets (after the search began)."""
        if self.core.search_started:
            self.checkpoints.write(self.core, self.record, self.t, why)

    async def write_checkpoint_async(self, why: str) -> None:
        """write_checkpoint with the file write (and its fsync) in a worker thread, off the loop."""
        await self.checkpoints.write_async(self.core, self.record, self.t, why)

    def _run_facts(self) -> RunFacts:
        link = self.link
        facts = None
        if link is not None:
            autopilot = link.autopilot.value if link.autopilot else None
            facts = LinkFacts(link.state, autopilot, link.counters.as_dict())
        return RunFacts(
            connection=self.connection,
            resumed=self.resume,
            resume_summary=self.resume_summary,
            link=facts,
            realtime=self.realtime,
            bridge_received=self.bridge.received if self.bridge else 0,
            bridge_dropped=self.bridge.dropped if self.bridge else 0,
            fused_mission=self.record.count if self.record is not None else 0,
            t_end_vehicle_s=self.t,
            wall_s=time.monotonic() - self._wall_start,
            log_dir=self.log_dir,
        )

    def _write_report(self) -> None:
        core = self.core
        stats = self.flight.stats if self.flight is not None else None
        self.report = build_report(core, stats, self.streamer, self.gaps, self._run_facts())
        cells, _ = core.found()
        path = np.asarray([(n, e) for _, n, e in self.path], dtype=np.float64).reshape(-1, 2)
        try:
            write_report(self.log_dir, self.report, core.belief, path, cells)
        except Exception as exc:  # the report must not hide the outcome
            log.error("report failed: %s", exc)
        self.event(
            "outcome",
            outcome=core.sm.outcome.value if core.sm.outcome else None,
            reason=core.sm.outcome_reason,
        )
