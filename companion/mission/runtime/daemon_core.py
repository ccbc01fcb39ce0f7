"""The mission daemon's state, background tasks and outputs (the base of :class:`MissionDaemon`).

Background tasks, each owned and cancelled with a reason at shutdown:

* ``detections``: payloads from the Zenoh bridge -> :class:`DetectionIntake` (one per loop turn,
  so a burst never delays a setpoint);
* ``monitor``: battery -> energy monitor, battery-critical flag, path samples, live status,
  periodic atomic checkpoints (written in a worker thread, off the loop);
* ``link-events``: LOST / RECONNECTED -> flags the flight reacts to.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
from collections.abc import AsyncIterator, Callable, Coroutine
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from companion.core.belief import BeliefMap
from companion.mavlink.link import MavlinkLink
from companion.mavlink.mission_items import MissionClient
from companion.mavlink.values import LinkEvent, VehicleState
from companion.mission.core.assets import MissionAssets
from companion.mission.core.checkpoint import Checkpoint, save_checkpoint
from companion.mission.core.detections_intake import DetectionIntake, write_record
from companion.mission.core.energy_monitor import EnergyMonitor, resumed_spend_j
from companion.mission.core.search_loop import SearchSession
from companion.mission.core.state_machine import (
    UNDER_OUR_CONTROL,
    MissionStateMachine,
    ModeKind,
    Transition,
    classify_mode,
)
from companion.mission.flight.streamer import GapStats, Geofence, SetpointStreamer
from companion.mission.outputs.mission_log import MissionLog
from companion.mission.outputs.status import MissionStatus, progress_line
from companion.mission.runtime.planner_worker import PlannerWorker
from companion.mission.runtime.zenoh_bridge import ZenohBridge

log = logging.getLogger("companion.mission")
MONITOR_PERIOD_S = 0.2  # vehicle s between monitor passes
PATH_PERIOD_S = 0.5  # vehicle s between path samples
REJECT_LOG_LIMIT = 20  # rejected detections logged one by one per reason, then every 100th


class DaemonCore:
    """The state of one mission daemon, its background tasks and its outputs (see the module docstring).

    Args:
        assets: the loaded mission. planner: a companion.planners Planner run in a thread, or None
            for the configured one in its own process (``planner.isolate``; see planner_worker).
        connection: the MAVLink URL (udpin:0.0.0.0:14540, /dev/ttyUSB0,921600, ...).
        log_dir: output folder (created). resume: continue from log_dir/checkpoint.npz.
        signing_key_path: MAVLink 2 signing key file, or None.
        progress: called with a one-line progress view (``status.progress_line``) every
            progress_interval_s vehicle seconds (None: no progress lines).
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
        self.progress = progress
        self.progress_interval_s = progress_interval_s
        self.assets = assets
        self.config = assets.config
        self.planner = planner
        self.connection = connection
        self.log_dir = Path(log_dir)
        self.resume = resume
        self.signing_key_path = signing_key_path
        self._build_cores()
        self.resumed_from: Checkpoint | None = None
        self.link: MavlinkLink | None = None
        self.spent_high_j = 0.0  # the status stream's and the report's spend: never decreasing
        self.last_status: MissionStatus | None = None
        self.mission_client: MissionClient | None = None  # fence upload, parameters (set with the link)
        self.bridge: ZenohBridge | None = None
        self.mlog: MissionLog | None = None
        self.path: list[tuple[float, float, float]] = []
        self.executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")
        self.io_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="checkpoint")
        self.stop_requested = asyncio.Event()
        self.force_requested = asyncio.Event()
        self.link_lost = asyncio.Event()
        self.link_back = asyncio.Event()
        self.battery_critical = asyncio.Event()
        self.offboard_lost = asyncio.Event()
        self._foreign_mode_passes = 0
        self.search_started = False
        self.report: dict[str, Any] = {}
        self.flight: Any = None
        self.planner_worker: PlannerWorker | None = None
        self.realtime = False
        self._tasks: dict[str, asyncio.Task[Any]] = {}
        self._record_fh: BinaryIO | None = None
        self.record_start_bytes = 0  # where this mission's first fused frame begins in detections.rec
        self.record_bytes = 0  # the record's end: just after the last frame fused into the belief
        self.record_count = 0  # this mission's fused frames in the belief (replayed ones included)
        self.resume_summary: dict[str, Any] = {}  # what --resume recovered beyond the checkpoint
        self._rejects_logged: dict[str, int] = {}
        self._wall_start = time.monotonic()
        self._signals = 0

    def _build_cores(self) -> None:
        """The pure parts: state machine, belief, energy monitor, search session, streamer, intake."""
        assets = self.assets
        self.sm = MissionStateMachine(self._on_transition)
        self.belief = BeliefMap(
            assets.grid, assets.prior, self.config.search.found_threshold, assets.obstacles
        )
        self.monitor = EnergyMonitor(
            self.config.energy, assets.table, assets.grid, altitude_m=self.config.altitude_m
        )
        self.session = SearchSession(assets, self.belief, self.monitor)
        self.streamer = SetpointStreamer(
            Geofence.around(assets.grid, self.config.stream.geofence_margin_m),
            self.config.stream.yaw,
            float(np.radians(self.config.stream.yaw_deg)),
        )
        self.gaps = GapStats()
        self.intake = DetectionIntake(
            self.belief, self.config.vehicle_id, self.config.detections, self._record,
            sensor=self.config.sensor_config(),
        )

    # ------------------------------------------------------------------ helpers
    @property
    def t(self) -> float:
        """Vehicle time now (s)."""
        return self.link.vehicle_time_s() if self.link is not None else 0.0

    def wall_for(self, vehicle_s: float) -> float:
        """Wall seconds that vehicle_s vehicle seconds take (for wall-clock timeouts)."""
        rate = self.link.vehicle_clock_rate if self.link is not None else 1.0
        return vehicle_s / max(rate, 1e-3)

    def refresh_energy(self) -> None:
        """Fold the latest battery reading in at the vehicle time now (before any energy decision)."""
        if self.link is not None:
            self.monitor.observe_battery(self.link.state.battery_consumed_j, self.t)

    def event(self, name: str, **fields: Any) -> None:
        if self.mlog is not None:
            self.mlog.event(name, self.t, **fields)

    def spawn(self, coro: Coroutine[Any, Any, Any], name: str) -> asyncio.Task[Any]:
        """Start a task the daemon owns (cancelled with a reason at shutdown)."""
        old = self._tasks.get(name)
        if old is not None and not old.done():
            raise RuntimeError(f"task {name!r} is already running")
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks[name] = task
        return task

    async def cancel(self, name: str, reason: str) -> None:
        """Cancel an owned task with a reason and wait for it (at most the shutdown grace)."""
        task = self._tasks.pop(name, None)
        if task is None or task.done():
            return
        task.cancel(reason)
        with contextlib.suppress(asyncio.CancelledError, TimeoutError, Exception):
            await asyncio.wait_for(task, self.config.timeouts.shutdown_grace_s)

    async def hold_vehicle(self, why: str, timeout_s: float = 2.0) -> bool:
        """Best effort: tell the autopilot to hold position (PX4 AUTO.LOITER, ArduPilot BRAKE)."""
        if self.link is None:
            return False
        try:
            await asyncio.wait_for(self.link.hold(), timeout_s)
        except Exception as exc:  # CommandError, timeout, link down: logged, nothing else to do
            self.event("hold", why=why, ok=False, error=str(exc))
            return False
        self.event("hold", why=why, ok=True)
        return True

    def carried_j(self, consumed_now_j: float) -> float:
        """Spend carried into this run at arming (J): 0, or a resumed mission's (see resumed_spend_j)."""
        c = self.resumed_from
        if c is None:
            return 0.0
        return resumed_spend_j(c.spent_j, c.battery_baseline_j, c.carried_j, consumed_now_j)

    def _on_transition(self, tr: Transition) -> None:
        log.info("mission: %s -> %s (%s)", tr.source.value, tr.target.value, tr.reason)
        if self.mlog is not None:
            fields = tr.as_dict()
            fields.pop("t_vehicle_s")
            self.mlog.event("transition", tr.t_vehicle_s, **fields)

    def _record(self, payload: bytes) -> None:
        """Append a fused frame to detections.rec (unbuffered: one write per frame, so a killed daemon
        leaves every frame it fused) and move the record's end, which the next checkpoint stores."""
        if self._record_fh is not None:
            write_record(self._record_fh, payload)
            self.record_bytes += 4 + len(payload)
            self.record_count += 1

    def _sync_record(self) -> None:
        """fsync the detection record (before a checkpoint that names its end is written)."""
        fh = self._record_fh
        if fh is not None:
            with contextlib.suppress(OSError, ValueError):
                os.fsync(fh.fileno())

    # ------------------------------------------------------------------ background tasks
    async def _link_events(self, events: AsyncIterator[LinkEvent]) -> None:
        assert self.link is not None
        async for ev in events:
            self.event("link", link_event=ev.value, counters=self.link.counters.as_dict())
            if ev is LinkEvent.LOST:
                self.link_back.clear()
                self.link_lost.set()
            elif ev is LinkEvent.RECONNECTED:
                self.link_lost.clear()
                self.link_back.set()

    async def _detections(self) -> None:
        assert self.bridge is not None
        while True:
            payload = await self.bridge.get()
            verdict = self.intake.handle(payload, self.t)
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
        while True:
            st = self.link.state
            now = self.t
            self.monitor.observe_battery(st.battery_consumed_j, now)
            self._watch_battery(st)
            self._watch_mode(st)
            if now >= next_path and st.in_air:
                self.path.append((now, st.position_ned_m[0], st.position_ned_m[1]))
                next_path = now + PATH_PERIOD_S
            if rate > 0 and now >= next_status:
                self.publish_status()
                next_status = now + 1.0 / rate
            if self.progress is not None and self.progress_interval_s > 0 and now >= next_progress:
                self.progress(progress_line(self.status()))
                next_progress = now + self.progress_interval_s
            if self.search_started and now >= next_ckpt:
                if next_ckpt > 0:
                    await self.write_checkpoint_async("periodic")
                next_ckpt = now + self.config.checkpoint_interval_s
            await self.link.sleep_vehicle(MONITOR_PERIOD_S)

    def _watch_battery(self, st: VehicleState) -> None:
        if (self.sm.airborne and not self.battery_critical.is_set()
                and self.monitor.battery_critical(st.battery_remaining_pct)):
            self.event("battery", critical=True, remaining_pct=st.battery_remaining_pct)
            self.battery_critical.set()

    def _watch_mode(self, st: VehicleState) -> None:
        """Flag OFFBOARD_LOST when the vehicle has left our mode on two passes in a row while we fly it."""
        if self.sm.state not in UNDER_OUR_CONTROL or classify_mode(st.mode_name) is ModeKind.OURS:
            self._foreign_mode_passes = 0
            return
        self._foreign_mode_passes += 1
        if self._foreign_mode_passes == 2 and not self.offboard_lost.is_set():
            self.event("offboard_lost", mode=st.mode_name, kind=classify_mode(st.mode_name).value)
            self.offboard_lost.set()

    # ------------------------------------------------------------------ outputs
    def found(self) -> tuple[Any, Any]:
        return self.intake.found_arrays()

    def energy_figures(self) -> tuple[float, float, float]:
        """(spent_j, left_j, reserve_margin_j) as the status stream and the report give them: the spend
        is the high mark of the monitor's figure, so it never decreases (see ``status``)."""
        self.spent_high_j = max(self.spent_high_j, self.monitor.spent_j)
        left_j = self.config.energy.budget_j - self.spent_high_j
        return self.spent_high_j, left_j, left_j - self.config.energy.reserve_j

    def confirmed_targets(self) -> int:
        """Found cells whose belief is still at or above the found threshold (the report's targets_found)."""
        cells, _ = self.found()
        if not cells.size:
            return 0
        prob = self.belief.prob
        return int(np.count_nonzero(prob[cells[:, 0], cells[:, 1]] >= self.belief.found_threshold))

    def status(self, final: bool = False) -> MissionStatus:
        """The live status now (the last one: final=True, with the outcome and its reason)."""
        assert self.link is not None
        st = self.link.state
        c = self.intake.counters
        spent_j, left_j, margin_j = self.energy_figures()
        return MissionStatus(
            self.config.vehicle_id,
            self.t,
            self.sm.state.value,
            self.sm.outcome.value if self.sm.outcome else None,
            st.position_ned_m,
            st.battery_remaining_pct,
            self.link.link_status.value,
            spent_j,
            left_j,
            self.session.decisions,
            self.confirmed_targets(),
            float(100.0 * self.belief.covered_mask.mean()),
            {
                "fused": c.fused,
                "gated": c.gated,
                "rejected": sum(c.rejected.values()),
                "dropped": self.bridge.dropped if self.bridge is not None else 0,
            },
            reserve_margin_j=margin_j,
            found_ever=len(self.intake.found_at_s),
            final=final,
            reason=(self.sm.outcome_reason or "") if final else "",
        )

    def publish_status(self, final: bool = False) -> None:
        if self.bridge is None or self.link is None:
            return
        status = self.status(final)
        self.last_status = status
        self.bridge.publish_status(status.encode())

    def _snapshot(self) -> Checkpoint:
        cells, times = self.found()
        return Checkpoint(
            self.belief.copy(),
            self.assets.lattice.identity,
            self.monitor.spent_j,
            self.session.vertex,
            self.session.node_ne_m.copy(),
            cells,
            times,
            self.session.decisions,
            self.t,
            self.monitor.baseline_j,
            self.monitor.carried_j,
            self.record_start_bytes,
            self.record_bytes,
            self.record_count,
        )

    def _saved(self, ckpt: Checkpoint, why: str, error: BaseException | None) -> None:
        if error is not None:
            log.error("checkpoint failed: %s", error)
            self.event("checkpoint", ok=False, why=why, error=str(error))
        else:
            self.event(
                "checkpoint",
                ok=True,
                why=why,
                decisions=ckpt.decisions,
                spent_j=ckpt.spent_j,
                record_end_bytes=ckpt.record_end_bytes,
                frames=ckpt.record_count,
            )

    def write_checkpoint(self, why: str) -> None:
        """Atomic checkpoint of belief, budget, node and found targets (after the search began)."""
        if not self.search_started:
            return
        ckpt = self._snapshot()
        try:
            self._sync_record()
            save_checkpoint(self.log_dir / "checkpoint.npz", ckpt)
        except OSError as exc:
            self._saved(ckpt, why, exc)
            return
        self._saved(ckpt, why, None)

    async def write_checkpoint_async(self, why: str) -> None:
        """write_checkpoint with the file write (and its fsync) in a worker thread, off the loop."""
        ckpt = self._snapshot()
        try:
            await asyncio.get_running_loop().run_in_executor(self.io_executor, self._sync_record)
            await asyncio.get_running_loop().run_in_executor(
                self.io_executor, save_checkpoint, self.log_dir / "checkpoint.npz", ckpt
            )
        except OSError as exc:
            self._saved(ckpt, why, exc)
            return
        self._saved(ckpt, why, None)

    def _write_report(self) -> None:
        from companion.mission.outputs.report import write_report
        from companion.mission.outputs.report_build import build_report

        self.report = build_report(self)
        cells, _ = self.found()
        path = np.asarray([(n, e) for _, n, e in self.path], dtype=np.float64).reshape(-1, 2)
        try:
            write_report(self.log_dir, self.report, self.belief, path, cells)
        except Exception as exc:  # the report must not hide the outcome
            log.error("report failed: %s", exc)
        self.event(
            "outcome",
            outcome=self.sm.outcome.value if self.sm.outcome else None,
            reason=self.sm.outcome_reason,
        )
