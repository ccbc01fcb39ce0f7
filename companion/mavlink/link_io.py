"""The I/O core of :class:`~companion.mavlink.link.MavlinkLink`: receive, send, heartbeat, reconnect.

Everything here runs on the event loop thread and never blocks: the transport's descriptor is
watched with ``loop.add_reader`` (and ``add_writer`` while a stream has unsent bytes), and one
housekeeping task sends our HEARTBEAT at 1 Hz, checks the vehicle's heartbeat timeout and
flushes the tlog. Decoded messages of the target vehicle feed, in order: the vehicle clock,
link health, command acknowledgements, the telemetry snapshot, then message listeners.
STATUSTEXT chunks go through a :class:`~companion.mavlink.statustext.StatusTextAssembler`: the
pending command, the log and the snapshot see each text once it is whole (or, if chunks were
lost, when it times out); message listeners still get every STATUSTEXT message as it arrived.

Discovery: the first HEARTBEAT whose ``autopilot`` is PX4 or ArduPilot and whose ``type`` is
a vehicle (not a ground station, companion computer or peripheral) fixes the target system
and component -- or only that of ``target_system`` / ``target_component`` when they were given.

Peer lock: discovery also fixes the vehicle's source address (UDP). From then on the link talks
to that one vehicle: a datagram from any other address is counted (``foreign_address``) and
dropped before it is parsed (a flood costs one ``recvfrom`` per datagram), our frames go only to
the locked address, and a message from another system on the vehicle's address is counted
(``foreign``) and ignored -- so a change of autopilot type, a clock reset or a mode change is
believed only from the locked vehicle. Each readable event reads at most ``READ_BATCH``
datagrams, so a flood cannot hold the loop (and the setpoint stream) for long. Only while the
link is DOWN (no heartbeat of the locked vehicle for the timeout: it restarted, or its bridge
did, with a new source port) does a HEARTBEAT of the same system and component from a new
address move the lock there (logged). Unsigned links are warned about once, at discovery: on
them, whoever speaks first is the vehicle; with signing only the key holder can.

Threads: one other thread may send -- the setpoint stream's own sender (``stream_task``). So
:meth:`LinkIO.send` (codec, signing state, tlog, counters, transport), decoding (the codec's
parser and signing streams), the tlog records of received frames, the vehicle clock and detaching
the transport all run under one lock, ``io_lock``, held for one frame at a time; registering the
writer of a stream transport from that thread goes through ``call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable, Coroutine
from typing import Any

from companion.mavlink.clock import VehicleClock, stamp_of
from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.commands import CommandChannel
from companion.mavlink.events import EventHub
from companion.mavlink.health import LinkMonitor, LinkStatus
from companion.mavlink.modes import autopilot_of
from companion.mavlink.statustext import StatusText, StatusTextAssembler
from companion.mavlink.telemetry import TelemetryTracker
from companion.mavlink.tlog import TlogWriter
from companion.mavlink.transport import (
    LinkOpenError,
    LinkUrl,
    Transport,
    TransportClosedError,
    open_transport,
)
from companion.mavlink.values import Autopilot, LinkCounters, LinkEvent

log = logging.getLogger("companion.mavlink.link")

HEARTBEAT_PERIOD_S = 1.0
TLOG_FLUSH_PERIOD_S = 1.0
REOPEN_PERIOD_S = 1.0
READ_BATCH = 64  # datagrams (or stream chunks) handled per readable event
NOT_A_VEHICLE = frozenset({
    mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_TYPE_GIMBAL,
    mavlink2.MAV_TYPE_ADSB, mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_TYPE_ANTENNA_TRACKER})


class LinkIO:
    """Owns the transport, codec, clock, health monitor and telemetry tracker of one link."""

    def __init__(self, url: LinkUrl, transport: Transport, codec: MavlinkCodec, counters: LinkCounters,
                 monitor: LinkMonitor, tlog: TlogWriter | None, target: tuple[int, int] | None,
                 connect_timeout_s: float) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        self.io_lock = threading.RLock()  # see the module docstring: sends may come from another thread
        self._url = url
        self.url = url.url
        self.counters = counters
        self._codec = codec
        self._monitor = monitor
        self._tlog = tlog
        self._connect_timeout_s = connect_timeout_s
        self._clock = VehicleClock()
        self._tracker = TelemetryTracker()
        self._texts = StatusTextAssembler()
        self._events = EventHub()
        self._commands = CommandChannel(self.send, counters, url.url)
        self._pinned = target
        self.target_system, self.target_component = target if target is not None else (0, 0)
        self.autopilot: Autopilot | None = None
        self._discovered: asyncio.Future[None] = self._loop.create_future()
        self._ignored_heartbeats = 0
        self._locked_addr: tuple[str, int] | None = None
        self._state_waiters: list[asyncio.Future[None]] = []
        self._rates: dict[str, float] = {}
        self._listeners: dict[str, list[Callable[[Any], object]]] = {}
        self._tasks: set[asyncio.Task[None]] = set()
        self._closed = False
        self._transport: Transport | None = None
        self._writing = False
        self._attach(transport)
        self._spawn_task(self._housekeeping(), "housekeeping")

    # ------------------------------------------------------------------ public helpers
    @property
    def closed(self) -> bool:
        return self._closed

    def send(self, msg: Any) -> bool:
        """Encode (and sign) any pymavlink message and send it now; False when the transport refused.

        Raises ValueError naming the message when a field does not fit its MAVLink type.
        Safe to call from another thread (see the module docstring).
        """
        with self.io_lock:
            frame = self._codec.encode(msg)
            if self._tlog is not None:
                self._tlog.write(frame)
                self.counters.tlog_records += 1
            t = self._transport
            ok = t is not None and t.write(frame)
            if not ok:
                self.counters.send_errors += 1
            elif t is not None and t.wants_write and not self._writing:
                self._writing = True
                if threading.get_ident() == self._loop_thread:
                    self._loop.add_writer(t.fileno(), self._on_writable)
                else:
                    self._loop.call_soon_threadsafe(self._watch_writable, t)
        return ok

    def _watch_writable(self, t: Transport) -> None:
        """On the loop: wait for t to take its buffered bytes (a send from another thread asked)."""
        with self.io_lock:
            if self._transport is t and self._writing:
                self._loop.add_writer(t.fileno(), self._on_writable)

    def _vehicle_time_at(self, wall_s: float) -> float:
        with self.io_lock:
            return self._clock.now_s(wall_s)

    def add_message_listener(self, msg_type: str, callback: Callable[[Any], object]) -> None:
        """Call callback(msg) for every message of msg_type ("*": all) from the target vehicle."""
        self._listeners.setdefault(msg_type, []).append(callback)

    def _require_target(self) -> tuple[int, int]:
        if self.target_system == 0:
            raise RuntimeError(f"{self.url}: no vehicle yet; await wait_vehicle() first")
        return self.target_system, self.target_component

    def _require_autopilot(self) -> Autopilot:
        if self.autopilot is None:
            raise RuntimeError(f"{self.url}: autopilot flavour unknown until its HEARTBEAT; "
                               f"await wait_vehicle() first")
        return self.autopilot

    # ------------------------------------------------------------------ transport
    def _attach(self, transport: Transport) -> None:
        self._transport = transport
        self._codec.reset_parser()
        self._loop.add_reader(transport.fileno(), self._on_readable)

    def _detach(self) -> None:
        with self.io_lock:
            t, self._transport = self._transport, None
            if t is None:
                return
            self._loop.remove_reader(t.fileno())
            if self._writing:
                self._loop.remove_writer(t.fileno())
                self._writing = False
            t.close()

    def _on_writable(self) -> None:
        with self.io_lock:
            t = self._transport
            if t is not None:
                t.flush()
                if t.wants_write:
                    return
                self._loop.remove_writer(t.fileno())
            self._writing = False

    def _transport_lost(self, reason: str) -> None:
        log.warning("%s: transport lost (%s); reopening every %g s", self.url, reason, REOPEN_PERIOD_S)
        self.counters.transport_losses += 1
        self._detach()
        if not self._closed:
            self._spawn_task(self._reopen(), "reopen transport")

    async def _reopen(self) -> None:
        while not self._closed:
            await asyncio.sleep(REOPEN_PERIOD_S)
            try:
                transport = await open_transport(self._url, self._connect_timeout_s)
            except LinkOpenError as exc:
                log.debug("%s: reopen failed: %s", self.url, exc)
                continue
            if self._closed:
                transport.close()
                return
            self._attach(transport)
            self.counters.transport_reopens += 1
            log.info("%s: transport reopened", self.url)
            return

    # ------------------------------------------------------------------ receiving
    def _on_readable(self) -> None:
        t = self._transport
        if t is None:
            return
        try:
            chunks = t.read(READ_BATCH) if t.datagram else t.read()
        except TransportClosedError as exc:
            self._transport_lost(str(exc))
            return
        now = time.monotonic()
        for data, addr in chunks:
            locked = self._locked_addr
            if locked is not None and addr is not None and addr != locked:
                msgs = self._relock(data, addr) if self._monitor.status is LinkStatus.DOWN else None
                if msgs is None:
                    self.counters.foreign_address += 1  # not the vehicle: never answered
                    continue
            else:
                with self.io_lock:
                    msgs = self._codec.decode(data, t.datagram)
            for msg in msgs:
                try:
                    self._handle(msg, now, addr)
                except Exception:  # one bad message must not stop the link
                    log.exception("%s: handling %s failed", self.url, msg.get_type())

    def _relock(self, data: bytes, addr: tuple[str, int]) -> list[Any] | None:
        """While the link is down: the messages of a datagram from a new address when it holds a
        HEARTBEAT of the locked vehicle (the lock moves there), else None."""
        with self.io_lock:
            msgs = self._codec.decode(data, True)
        if not any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == self.target_system
                   and m.get_srcComponent() == self.target_component and autopilot_of(m.autopilot) is not None
                   for m in msgs):
            return None
        log.warning("%s: vehicle system %d component %d is back from a new address %s:%d (was %s)",
                    self.url, self.target_system, self.target_component, addr[0], addr[1], self._locked_addr)
        self._locked_addr = addr
        if self._transport is not None:
            self._transport.set_peer(addr)
        return msgs

    def _handle(self, msg: Any, now: float, addr: tuple[str, int] | None) -> None:
        if self._tlog is not None:
            with self.io_lock:
                self._tlog.write(bytes(msg.get_msgbuf()))
                self.counters.tlog_records += 1
        mtype = msg.get_type()
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype == "HEARTBEAT" and not self._discovered.done():
            self._try_discover(msg, src, comp, addr)
        if src != self.target_system or self.target_system == 0:
            if self.target_system != 0:
                self.counters.foreign += 1
            return
        self._dispatch(msg, mtype, comp, now)

    def _dispatch(self, msg: Any, mtype: str, comp: int, now: float) -> None:
        own = comp == self.target_component
        stamp = stamp_of(msg) if own else None
        with self.io_lock:  # the stream's sender thread reads the clock
            rebooted = stamp is not None and self._clock.observe(stamp, now)
        if rebooted:
            self.counters.vehicle_reboots += 1
            log.warning("%s: vehicle clock went back to %.3f s: the vehicle restarted", self.url, stamp)
        if mtype == "HEARTBEAT":
            if not own:
                return  # another component of the vehicle (camera, gimbal...)
            self._on_heartbeat(msg, now)
        elif mtype == "COMMAND_ACK":
            if getattr(msg, "target_system", 0) in (0, self._codec.source_system):
                self._commands.on_ack(msg)
        elif mtype == "STATUSTEXT":
            for text in self._texts.feed_message(msg, now):
                self._on_status_text(text)
        if own and self._tracker.update(msg, now, self._vehicle_time_at(now), stamp):
            self._wake_state_waiters()
        for cb in (*self._listeners.get(mtype, ()), *self._listeners.get("*", ())):
            try:
                cb(msg)
            except Exception:
                log.exception("%s: message listener %r failed on %s", self.url, cb, mtype)

    def _on_status_text(self, st: StatusText) -> None:
        """A whole text of the target vehicle (any of its components)."""
        self._commands.on_status_text(st.text)
        missing = f" ({st.missing_chunks} of its chunks lost)" if st.missing_chunks else ""
        log.info("%s: vehicle says [%d] %s%s", self.url, st.severity, st.text, missing)
        if st.component_id == self.target_component:
            self._tracker.status_text(st.severity, st.text)
            self._wake_state_waiters()

    def _try_discover(self, msg: Any, src: int, comp: int, addr: tuple[str, int] | None) -> None:
        flavour = autopilot_of(msg.autopilot)
        pinned = self._pinned
        if flavour is None or msg.type in NOT_A_VEHICLE or (pinned is not None and (src, comp) != pinned):
            self._ignored_heartbeats += 1
            return
        self.target_system, self.target_component = src, comp
        self.autopilot = flavour
        if addr is not None:
            self._locked_addr = addr
            if self._transport is not None:
                self._transport.set_peer(addr)
        self._discovered.set_result(None)
        where = f" at {addr[0]}:{addr[1]}" if addr is not None else ""
        log.info("%s: found %s vehicle, system %d component %d%s; talking to it only",
                 self.url, flavour.value, src, comp, where)
        if not self._codec.signing:
            log.warning("%s: MAVLink signing is off: anyone on this network could have answered first "
                        "(give a signing key to fly signed)", self.url)

    @property
    def locked_address(self) -> tuple[str, int] | None:
        """The vehicle's source address the link is locked to (datagram links, after discovery)."""
        return self._locked_addr

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        self.counters.heartbeats += 1
        flavour = autopilot_of(msg.autopilot)
        if flavour is not None and flavour is not self.autopilot:
            log.warning("%s: autopilot changed from %s to %s", self.url, self.autopilot, flavour.value)
            self.autopilot = flavour
        event = self._monitor.heartbeat(now)
        if event is not None:
            self._emit(event)

    def _emit(self, event: LinkEvent) -> None:
        if event is LinkEvent.LOST:
            self.counters.link_losses += 1
            self._clock.expect_discontinuity()
            log.warning("%s: vehicle heartbeat lost (> %g s)", self.url, self._monitor.timeout_s)
        elif event is LinkEvent.RECONNECTED:
            self.counters.reconnections += 1
            log.info("%s: vehicle heartbeat back", self.url)
            self._on_reconnected()
        self._events.emit(event)
        self.counters.events_dropped = self._events.dropped

    def _on_reconnected(self) -> None:
        """Hook for the link: runs on every RECONNECTED, before subscribers see it."""

    def _wake_state_waiters(self) -> None:
        waiters, self._state_waiters = self._state_waiters, []
        for fut in waiters:
            if not fut.done():
                fut.set_result(None)

    # ------------------------------------------------------------------ tasks
    async def _housekeeping(self) -> None:
        period = min(0.1, self._monitor.timeout_s / 10)
        next_heartbeat = next_flush = time.monotonic()
        while not self._closed:
            now = time.monotonic()
            if now >= next_heartbeat:
                self.send(mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavlink2.MAV_STATE_ACTIVE, 3))
                next_heartbeat = now + HEARTBEAT_PERIOD_S
            if self._tlog is not None and now >= next_flush:
                with self.io_lock:
                    self._tlog.flush()
                next_flush = now + TLOG_FLUSH_PERIOD_S
            event = self._monitor.check(now)
            if event is not None:
                self._emit(event)
            for text in self._texts.expire(now):
                self._on_status_text(text)
            await asyncio.sleep(period)

    def _spawn_task(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        task = self._loop.create_task(coro, name=f"{self.url} {name}")
        self._tasks.add(task)
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task[None]) -> None:
        self._tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            log.error("%s: task %s failed", self.url, task.get_name(), exc_info=task.exception())

    async def _shutdown(self) -> None:
        self._closed = True
        current = asyncio.current_task()
        tasks = [t for t in self._tasks if t is not current]
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        closed = ConnectionError(f"{self.url}: link closed")
        self._commands.fail_all(closed)
        if not self._discovered.done():
            self._discovered.set_exception(closed)
            self._discovered.exception()  # mark retrieved: nobody may be waiting
        self._wake_state_waiters()
        self._detach()
        if self._tlog is not None:
            with self.io_lock:
                self._tlog.close()
        self._events.close()
