"""The setpoint stream: one setpoint every 1 / rate_hz of vehicle time, on an absolute schedule, sent
from a process of its own.

The I/O edge around :class:`~companion.mission.flight.streamer.SetpointStreamer`. A dedicated thread
reads the vehicle clock, keeps the schedule (:class:`StreamSchedule`, pure) and takes the setpoint of
each slot; who puts it on the wire depends on the link:

* :class:`ProcessSender` (UDP links, the default): up to ``HORIZON_S`` ahead the thread computes,
  encodes and signs the frames of the coming slots (``MavlinkLink.setpoint_channel()``, their own
  signing link id) and hands them to the sender process (:mod:`.timed_send`), which sends each at
  its slot's wall deadline from a duplicate of the link's socket. A thread alone cannot keep the
  period: every send needs the GIL, and while the daemon's main thread runs Python (belief
  updates, planning, the loop) the GIL comes back only once its holder is scheduled and drops it
  (``sys.setswitchinterval``, 1 ms in the daemon, bounds only the second part; numpy calls that
  keep the GIL, and a holder preempted on a busy machine, hold it for tens of ms). The process
  needs no GIL, runs in its own session and asks for a short time slice.
* :class:`SetpointSender` (other links, ``process=False``, and while the process starts): the
  thread sends itself at the deadline (``MavlinkLink.send_setpoint``: encoded, signed, tlogged and
  sent under the link's ``io_lock``).

A slot that is already past (the process was held up) is not caught up with a burst: the schedule
restarts from now and the overrun is counted in :class:`GapStats`.

The event loop side, :func:`stream_setpoints`, only starts and stops the sender: segments
reach the thread through the streamer (``push`` / ``clear`` under its lock) and what was sent
comes back as :class:`SentSetpoint` records, handed over through a deque and applied on the loop
in order (the streamer's geofence clamp count, ``GapStats`` and the ``on_sent`` callback are
updated there, as before: on_sent sees the count of its own setpoint). Cancelling the task
stops the sender (thread joined, process quit) before the task ends -- always, also on an error
or a second cancellation -- so once ``await``-ing the cancelled task returns no setpoint is sent
any more. Used by the flight and by ``benchmarks/stream.py`` (the same code is measured as flown).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import math
import os
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from companion.mission.flight import timed_send
from companion.mission.flight.streamer import GapStats, Setpoint, SetpointStreamer

log = logging.getLogger(__name__)

MAX_WAIT_SLICE_S = 0.25  # the thread re-reads the clock (and its rate) at least this often (wall s)
THREAD_NAME = "setpoint-stream"
HORIZON_S = 0.2          # ProcessSender: frames are handed to the sender process this long ahead (wall s)
HORIZON_PERIODS = 20     # ... and at most this many periods ahead: the whole HORIZON_S up to 2x vehicle
                         # time (a sim at speedup; 10 periods at 50 Hz on a real vehicle), bounded beyond
REVOKE_MARGIN_S = 0.005  # ... and revoked on a change of the streamer unless due within this (wall s)
SLEW = 0.1               # ProcessSender: wall deadlines drawn towards the vehicle clock this much per slot,
SLEW_MAX_S = 0.0002      # ... by at most this (wall s),
RESYNC_S = 0.05          # ... and set from it when they differ by more (wall s)
READY_TIMEOUT_S = 10.0   # the sender process must be up by then, else the thread sends on its own
QUIT_TIMEOUT_S = 2.0     # the sender process must confirm it quit by then, else it is killed


class StreamLink(Protocol):
    """What the sender needs of a link (``MavlinkLink``); every member callable from any thread."""

    def vehicle_time_s(self) -> float: ...

    @property
    def vehicle_clock_rate(self) -> float: ...

    def send_setpoint(self, pos_ned_m: Any, vel_ned_m_s: Any, acc_ned_m_s2: Any, yaw_rad: float) -> None:
        """(3,) m, m/s, m/s^2 local NED and rad, as ``MavlinkLink.send_setpoint``."""


class StreamSchedule:
    """The absolute send schedule in vehicle time (pure: times are passed in).

    Slot k is due at ``start_s + k * period_s``; a send late by more than one period (the slot
    after it is already past too) restarts the schedule one period after that send and counts
    an overrun. Never drifts: the next slot is computed from the last slot, not from when the
    send happened.
    """

    def __init__(self, period_s: float, start_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"stream period must be a positive number of seconds, got {period_s!r}")
        self.period_s = period_s
        self.next_s = float(start_s)
        self.overruns = 0

    def wait_s(self, now_s: float) -> float:
        """Vehicle seconds until the next slot (0: due now)."""
        return max(self.next_s - now_s, 0.0)

    def wall_wait_s(self, now_s: float, rate: float) -> float:
        """Wall seconds to sleep before looking again: the wait at rate vehicle s per wall s,
        at most ``MAX_WAIT_SLICE_S`` (so a changed rate or a clock reset is seen soon)."""
        wait = self.wait_s(now_s)
        if wait <= 0.0:
            return 0.0
        if not (math.isfinite(rate) and rate > 0):
            return MAX_WAIT_SLICE_S
        return min(wait / rate, MAX_WAIT_SLICE_S)

    def sent(self, now_s: float) -> bool:
        """A setpoint was sent at vehicle time now_s: advance to the next slot; True on an overrun."""
        self.next_s += self.period_s
        if self.next_s < now_s:
            self.overruns += 1
            self.next_s = now_s + self.period_s
            return True
        return False


class SentSetpoint(NamedTuple):
    """One send, as handed back to the loop: vehicle time s, the setpoint, whether it overran, and the
    wall time (``time.monotonic``) it went out."""

    t_s: float
    setpoint: Setpoint
    overrun: bool
    wall_s: float = math.nan


class SetpointChannel(Protocol):
    """What :class:`ProcessSender` needs of a link besides :class:`StreamLink`
    (``MavlinkLink.setpoint_channel()``): encoded frames, the socket and peer, and the books."""

    @property
    def socket(self) -> socket.socket: ...

    @property
    def peer(self) -> tuple[str, int] | None: ...

    def frame(self, t_vehicle_s: float, pos_ned_m: Any, vel_ned_m_s: Any, acc_ned_m_s2: Any,
              yaw_rad: float) -> bytes: ...

    def sent(self, frame: bytes, ok: bool) -> None: ...


class SetpointSender:
    """The stream's thread (see the module docstring).

    Args:
        link: where to send (``StreamLink``). streamer: the segments. period_s: vehicle s between
            setpoints. notify: called from the thread after each send and on an error (hand it
            to the loop, e.g. ``loop.call_soon_threadsafe``). wait: sleeps up to the given wall
            seconds, True when asked to stop (default: the stop event's ``wait``; tests inject a
            fake clock here).
    """

    def __init__(self, link: StreamLink, streamer: SetpointStreamer, period_s: float,
                 notify: Callable[[], None], wait: Callable[[float], bool] | None = None) -> None:
        StreamSchedule(period_s, 0.0)  # checks the period before a thread exists
        self.link = link
        self.streamer = streamer
        self.period_s = period_s
        self._notify = notify
        self._stop = threading.Event()
        self._wait = wait if wait is not None else self._stop.wait
        self._sent: collections.deque[SentSetpoint] = collections.deque()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=THREAD_NAME, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Ask the thread to stop and wait until it has (returns at once when it never started)."""
        self._stop.set()
        if not self._thread.is_alive():
            return
        try:
            self._thread.join()
        except BaseException:  # interrupted while joining (KeyboardInterrupt): join, then go on raising
            self._thread.join()
            raise

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def take_sent(self) -> list[SentSetpoint]:
        """The sends not taken yet, oldest first (safe while the thread runs)."""
        out = []
        while self._sent:
            out.append(self._sent.popleft())
        return out

    def _run(self) -> None:
        link, streamer = self.link, self.streamer
        try:
            schedule = StreamSchedule(self.period_s, link.vehicle_time_s())
            while not self._stop.is_set():
                now = link.vehicle_time_s()
                pause = schedule.wall_wait_s(now, link.vehicle_clock_rate)
                if pause > 0.0:
                    if self._wait(pause):
                        return
                    continue
                sp = streamer.setpoint_at(now, count_clamp=False)  # counted on the loop, in order
                link.send_setpoint(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, sp.yaw_rad)
                self._sent.append(SentSetpoint(now, sp, schedule.sent(now), time.monotonic()))
                self._notify()
        except BaseException as exc:  # handed to the loop, which raises it from the stream task
            self.error = exc
            self._notify()


class _Child:
    """The sender process (``timed_send``) seen from the ProcessSender's thread: its pipes and reports."""

    def __init__(self, sock: socket.socket) -> None:
        fd = sock.fileno()
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
        path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
        env = dict(os.environ, PYTHONPATH=path)
        self.proc = subprocess.Popen([sys.executable, "-m", timed_send.__name__, str(fd)], pass_fds=(fd,),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                                     start_new_session=True)  # its own session: its own CPU share
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._in = self.proc.stdin.fileno()
        self._out = self.proc.stdout.fileno()
        os.set_blocking(self._out, False)
        self._buf = bytearray()
        self.ready = False
        self.ended = False  # it said it quit, or its pipe closed

    def send_at(self, deadline_s: float, expiry_s: float, slot: int, addr: tuple[str, int],
                frame: bytes) -> None:
        self._write(timed_send.encode_send(deadline_s, expiry_s, slot, addr, frame))

    def revoke(self, from_slot: int) -> None:
        self._write(timed_send.encode_revoke(from_slot))

    def _write(self, command: bytes) -> None:
        """One command down the pipe; a process that died before its pipe's end was read (EPIPE)
        has ended: the thread then sends what it was handed, as for any other end."""
        try:
            os.write(self._in, command)
        except OSError:
            self.ended = True

    def reports(self) -> list[tuple[bytes, int, float, bool]]:
        """(b"S", slot, monotonic s it went out, ok) per send, (b"D", slot, ...) per frame dropped as
        expired and (b"V", slot, ...) per revoke done, reported since the last call, in order."""
        while not self.ended:
            try:
                data = os.read(self._out, 65_536)
            except BlockingIOError:
                break
            if not data:
                self.ended = True
            self._buf += data
        out = []
        size = timed_send.REPORT.size
        while len(self._buf) >= size:
            kind, slot, wall_s, ok = timed_send.REPORT.unpack_from(self._buf)
            del self._buf[:size]
            if kind in (b"S", b"V", b"D"):
                out.append((kind, slot, wall_s, bool(ok)))
            elif kind == b"R":
                self.ready = True
            else:
                self.ended = True
        return out

    def close(self, timeout_s: float) -> list[tuple[bytes, int, float, bool]]:
        """Tell it to quit, wait for it (killed after timeout_s); what it reported meanwhile."""
        with contextlib.suppress(OSError):
            os.write(self._in, timed_send.encode_quit())
        out = self.reports()
        end = time.monotonic() + timeout_s
        while not self.ended and (left := end - time.monotonic()) > 0:
            select.select([self._out], [], [], left)
            out += self.reports()
        try:
            self.proc.wait(max(end - time.monotonic(), 0.1) if self.ended else 0.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for f in (self.proc.stdin, self.proc.stdout):
            if f is not None:
                with contextlib.suppress(OSError):
                    f.close()
        return out


class _InFlight(NamedTuple):
    t_s: float
    setpoint: Setpoint
    overrun: bool
    frame: bytes
    deadline_s: float


class ProcessSender(SetpointSender):
    """A :class:`SetpointSender` whose datagrams are put on the wire by a process of their own.

    The thread keeps the schedule and computes the setpoints of the coming slots *ahead*, up to
    ``HORIZON_S`` (at most ``HORIZON_PERIODS`` slots; ``SetpointStreamer.peek``, which changes
    nothing), encodes and signs each through the link's ``channel``
    (``MavlinkLink.setpoint_channel()``) and hands it, with its wall deadline, to the sender
    process (``timed_send``), which sends it at the deadline from its duplicate of the link's
    socket. It tops the queue up once a period. So the GIL and the daemon's Python work can hold
    the thread up by nearly the horizon without moving a send. When the streamer changes (a push
    or a clear: its ``revision``), the frames not due within ``REVOKE_MARGIN_S`` are revoked and
    computed again: a change reaches the wire as soon as it would have from the thread alone
    (the revoked frames were encoded: the vehicle sees their sequence numbers skipped).

    Books: the process reports every send back; only then does the thread write the link's books
    (``channel.sent``: tlog, counters), advance the streamer to it (``setpoint_at``: segments
    retired, starvation counted, as for a send from the thread) and hand the :class:`SentSetpoint`
    (the vehicle time it actually went out) to the loop.

    Deadlines: the slots are in vehicle time (:class:`StreamSchedule`), but the vehicle clock is an
    estimate from telemetry stamps that moves by fractions of a millisecond as they arrive. So the
    wall deadlines go on by whole periods (``period_s / rate``), drawn towards the vehicle clock
    by ``SLEW`` of their difference per slot (at most ``SLEW_MAX_S``), and set from it again when
    they differ by more than ``RESYNC_S`` (a clock reset): the period on the wire is steady and
    still tracks the vehicle's time (when the loop reads telemetry late, the estimate wobbles by
    milliseconds).

    Until the process is ready (it starts in tens of ms), and for good when it cannot start or
    dies, the thread sends by itself at the deadline (as :class:`SetpointSender`), so the stream
    starts at once and never stops for the process's sake. ``stop`` returns once the process has
    quit (dropping the frames not due yet) or been killed: nothing is sent after it returns.
    """

    def __init__(self, link: StreamLink, channel: SetpointChannel, streamer: SetpointStreamer,
                 period_s: float, notify: Callable[[], None],
                 wait: Callable[[float], bool] | None = None) -> None:
        super().__init__(link, streamer, period_s, notify, wait)
        self.channel = channel
        self.process_pid: int | None = None
        self._inflight: dict[int, _InFlight] = {}  # slot -> handed to the process, not reported yet
        self._revoked: dict[int, _InFlight] = {}   # slot -> revoked, the process has not confirmed yet

    def _run(self) -> None:
        child: _Child | None = None
        try:
            try:
                child = _Child(self.channel.socket)
                self.process_pid = child.proc.pid
            except OSError as exc:
                log.warning("setpoint stream: cannot start its sender process (%s); the thread sends", exc)
            self._stream(child)
        except BaseException as exc:  # handed to the loop, which raises it from the stream task
            self.error = exc
            self._notify()
        finally:
            if child is not None:
                self._reported(child.close(QUIT_TIMEOUT_S))

    def _stream(self, child: _Child | None) -> None:
        link, streamer = self.link, self.streamer
        started = time.monotonic()
        schedule = StreamSchedule(self.period_s, link.vehicle_time_s())
        ahead = _Ahead()
        while not self._stop.is_set():
            if child is not None:
                self._reported(child.reports())
                if child.ended or (not child.ready and time.monotonic() - started > READY_TIMEOUT_S):
                    log.warning("setpoint stream: its sender process %s; the thread sends from now on",
                                "ended" if child.ended else "did not start")
                    self._reported(child.close(QUIT_TIMEOUT_S))
                    if self._inflight:  # not sent: the thread sends those slots
                        schedule.next_s = min(r.t_s for r in self._inflight.values())
                    self._inflight.clear()
                    child = None
            wall = time.monotonic()
            now, rate = link.vehicle_time_s(), link.vehicle_clock_rate
            rate = rate if math.isfinite(rate) and rate > 0 else 1.0
            peer = self.channel.peer
            if child is not None and child.ready and peer is not None:
                self._top_up(child, schedule, ahead, wall, now, rate, peer)
                pause = min(self.period_s / rate, MAX_WAIT_SLICE_S)
            else:  # the thread sends, at the deadline
                ahead.next_wall = None
                pause = schedule.wall_wait_s(now, rate)
                if pause <= 0.0:
                    sp = streamer.setpoint_at(now, count_clamp=False)
                    link.send_setpoint(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, sp.yaw_rad)
                    self._sent.append(SentSetpoint(now, sp, schedule.sent(now), time.monotonic()))
                    self._notify()
                    continue
            if self._wait(pause):
                return

    def _top_up(self, child: _Child, schedule: StreamSchedule, ahead: _Ahead, wall: float, now: float,
                rate: float, peer: tuple[str, int]) -> None:
        """Revoke what a changed streamer made stale, then hand over the slots up to the horizon."""
        revision = self.streamer.revision
        if revision != ahead.revision:
            ahead.revision = revision
            stale = [k for k, r in self._inflight.items() if r.deadline_s > wall + REVOKE_MARGIN_S]
            if stale:
                child.revoke(stale[0])
                first = self._inflight[stale[0]]
                for k in stale:
                    self._revoked[k] = self._inflight.pop(k)
                schedule.next_s, ahead.next_wall = first.t_s, first.deadline_s
                kept = list(self._inflight.values())
                ahead.yaw_rad = kept[-1].setpoint.yaw_rad if kept else None
        period_wall = self.period_s / rate
        horizon = min(HORIZON_S, HORIZON_PERIODS * period_wall)
        while (ahead.next_wall is None or ahead.next_wall < wall + horizon) and not child.ended:
            overrun = False
            clock_says = wall + (schedule.next_s - now) / rate
            if ahead.next_wall is None or abs(ahead.next_wall - clock_says) > RESYNC_S:
                ahead.next_wall = clock_says
            if ahead.next_wall < wall - period_wall:  # held up a whole period: restart from now, no burst
                schedule.next_s, ahead.next_wall = now, wall
                schedule.overruns += 1
                clock_says, overrun = wall, True
            t = schedule.next_s
            sp = self.streamer.peek(t, ahead.yaw_rad)
            frame = self.channel.frame(t, sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, sp.yaw_rad)
            self._inflight[ahead.slot] = _InFlight(t, sp, overrun, frame, ahead.next_wall)
            child.send_at(ahead.next_wall, ahead.next_wall + period_wall, ahead.slot, peer, frame)
            ahead.slot += 1
            ahead.yaw_rad = sp.yaw_rad
            schedule.sent(t)
            # whole periods on the wall, drawn slowly towards the vehicle clock
            pull = min(max(SLEW * (clock_says - ahead.next_wall), -SLEW_MAX_S), SLEW_MAX_S)
            ahead.next_wall += period_wall + pull

    def _reported(self, reports: list[tuple[bytes, int, float, bool]]) -> None:
        if not reports:
            return
        rate = self.link.vehicle_clock_rate
        rate = rate if math.isfinite(rate) and rate > 0 else 1.0
        for kind, slot, wall_s, ok in reports:
            if kind == b"V":  # the revoked slots it had not sent are gone for good
                for k in [k for k in self._revoked if k >= slot]:
                    del self._revoked[k]
                continue
            rec = self._inflight.pop(slot, None) or self._revoked.pop(slot, None)
            if rec is None or kind == b"D":  # dropped: never sent
                continue
            self.channel.sent(rec.frame, ok)
            late_s = max(wall_s - rec.deadline_s, 0.0) * rate
            self.streamer.setpoint_at(rec.t_s, count_clamp=False)  # its state follows what was sent
            self._sent.append(SentSetpoint(rec.t_s + late_s, rec.setpoint, rec.overrun, wall_s))
        self._notify()


class _Ahead:
    """The ProcessSender's own schedule state: next slot number, its wall deadline, the heading of the
    last slot handed over (None: the streamer's), the streamer revision those slots were computed at."""

    def __init__(self) -> None:
        self.slot = 0
        self.next_wall: float | None = None
        self.yaw_rad: float | None = None
        self.revision = -1


def _call_soon_threadsafe(loop: asyncio.AbstractEventLoop, fn: Callable[[], None]) -> Callable[[], None]:
    def notify() -> None:
        with contextlib.suppress(RuntimeError):  # the loop is closing: the task's finally drains
            loop.call_soon_threadsafe(fn)
    return notify


async def stream_setpoints(link: StreamLink, streamer: SetpointStreamer, gaps: GapStats, rate_hz: float,
                           on_sent: Callable[[float, Setpoint], None] | None = None, *,
                           process: bool = True) -> None:
    """Stream until cancelled (see the module docstring). on_sent(t_vehicle_s, setpoint) is called on
    the loop after every send, in order; an error of the thread (or of on_sent) ends the task with it.
    process: put the datagrams on the wire from the stream's own process (:class:`ProcessSender`)
    when the link offers a ``setpoint_channel()`` (UDP); else, or when False, the thread sends."""
    loop = asyncio.get_running_loop()
    failed: asyncio.Future[None] = loop.create_future()
    gaps.start_run()

    def apply() -> None:
        for rec in sender.take_sent():
            if rec.setpoint.clamped:
                streamer.count_clamp(rec.t_s, rec.setpoint.pos_ned_m)
            gaps.sent_at(rec.t_s)
            if rec.overrun:
                gaps.overruns += 1
            if on_sent is not None:
                on_sent(rec.t_s, rec.setpoint)

    def drain() -> None:
        if failed.done():
            return
        try:
            apply()
        except Exception as exc:
            failed.set_exception(exc)
            return
        if sender.error is not None:
            failed.set_exception(sender.error)

    notify = _call_soon_threadsafe(loop, drain)
    channel_of = getattr(link, "setpoint_channel", None) if process else None
    channel: SetpointChannel | None = channel_of() if callable(channel_of) else None
    sender = (ProcessSender(link, channel, streamer, 1.0 / rate_hz, notify) if channel is not None
              else SetpointSender(link, streamer, 1.0 / rate_hz, notify))
    sender.start()
    try:
        await failed
    finally:
        sender.stop()
        if not failed.done() or failed.cancelled():
            try:
                apply()  # the sends made since the last hand-off
            except Exception:  # the task is ending already (cancelled): log, do not mask that
                log.exception("setpoint stream: on_sent failed while stopping")
