"""The setpoint stream's schedule and sender thread with an injected clock (no sockets), and the loop-side
task around it (hand-back of what was sent, errors, stop-and-join)."""

from __future__ import annotations

import asyncio
import threading
import time
from typing import Any

import numpy as np
import pytest

from companion.mission.core.trajectory import HoldSegment, LineSegment
from companion.mission.flight.stream_task import (
    MAX_WAIT_SLICE_S,
    THREAD_NAME,
    SetpointSender,
    StreamSchedule,
    stream_setpoints,
)
from companion.mission.flight.streamer import GapStats, Geofence, SetpointStreamer

FENCE = Geofence((-1e3, -1e3), (1e3, 1e3))


def _streamer(start_s: float) -> SetpointStreamer:
    s = SetpointStreamer(FENCE)
    s.push(LineSegment((0.0, 0.0), (40.0, 0.0), -10.0, 4.0, 2.0), start_s=start_s)
    s.push(HoldSegment((40.0, 0.0), -10.0))
    return s


# ---------------------------------------------------------------------- the pure schedule
def test_schedule_slots_are_absolute_and_never_drift() -> None:
    sch = StreamSchedule(0.02, 100.0)
    assert sch.wait_s(100.0) == 0.0
    sent_at = [100.0, 100.0213, 100.0401, 100.0650]  # each send a little late, never a whole period
    for t in sent_at:
        assert sch.sent(t) is False
    assert sch.next_s == pytest.approx(100.08)  # slot 4, whatever the lateness of slots 0-3
    assert sch.wait_s(100.07) == pytest.approx(0.01)
    assert sch.overruns == 0


def test_schedule_overrun_restarts_from_now_without_a_burst() -> None:
    sch = StreamSchedule(0.02, 0.0)
    sch.sent(0.0)
    assert sch.sent(0.1) is True  # held up 0.1 s: slots 0.04..0.1 are not caught up with
    assert sch.next_s == pytest.approx(0.12) and sch.overruns == 1
    assert sch.sent(0.125) is False and sch.next_s == pytest.approx(0.14)


def test_schedule_wall_wait_follows_the_clock_rate_in_slices() -> None:
    sch = StreamSchedule(0.02, 10.0)
    sch.sent(10.0)
    assert sch.wall_wait_s(10.0, 1.0) == pytest.approx(0.02)
    assert sch.wall_wait_s(10.0, 5.0) == pytest.approx(0.004)  # SITL speedup 5
    assert sch.wall_wait_s(10.03, 1.0) == 0.0
    long = StreamSchedule(60.0, 0.0)
    long.sent(0.0)
    assert long.wall_wait_s(0.0, 1.0) == MAX_WAIT_SLICE_S
    assert long.wall_wait_s(0.0, float("nan")) == MAX_WAIT_SLICE_S  # no rate yet: look again soon


@pytest.mark.parametrize("period", [0.0, -0.02, float("inf"), float("nan")])
def test_schedule_rejects_a_bad_period(period: float) -> None:
    with pytest.raises(ValueError, match="stream period"):
        StreamSchedule(period, 0.0)


# ---------------------------------------------------------------------- the thread, fake clock
class FakeClockLink:
    """Vehicle time = rate x wall; the sender's wait advances the wall clock (stop once past end_wall_s);
    send_setpoint records (vehicle time, pos) and can hold the sender up."""

    def __init__(self, rate: float, end_wall_s: float, holdups: dict[int, float] | None = None) -> None:
        self.wall_s = 0.0
        self.vehicle_clock_rate = rate
        self.end_wall_s = end_wall_s
        self.holdups = holdups or {}
        self.sent: list[tuple[float, np.ndarray]] = []
        self.waits: list[float] = []

    def vehicle_time_s(self) -> float:
        return 50.0 + self.vehicle_clock_rate * self.wall_s

    def wait(self, dt_s: float) -> bool:
        self.waits.append(dt_s)
        self.wall_s += dt_s
        return self.wall_s > self.end_wall_s

    def send_setpoint(self, pos: Any, vel: Any, acc: Any, yaw_rad: float) -> None:
        self.sent.append((self.vehicle_time_s(), np.array(pos)))
        self.wall_s += self.holdups.get(len(self.sent), 0.0)


def _run(link: FakeClockLink, streamer: SetpointStreamer, period_s: float = 0.02) -> SetpointSender:
    notified = threading.Semaphore(0)
    sender = SetpointSender(link, streamer, period_s, notified.release, wait=link.wait)
    sender.start()
    sender._thread.join(10.0)
    assert not sender.running
    return sender


@pytest.mark.parametrize("rate", [1.0, 4.0])
def test_sender_sends_every_period_of_vehicle_time(rate: float) -> None:
    link = FakeClockLink(rate, end_wall_s=1.01 / rate)
    streamer = _streamer(50.0)
    sender = _run(link, streamer)
    times = np.array([t for t, _ in link.sent])
    assert len(times) == 51 and np.allclose(np.diff(times), 0.02)
    assert np.allclose(link.waits[1:-1], 0.02 / rate)  # one sleep per slot, at the clock's rate
    sent = sender.take_sent()
    assert [r.t_s for r in sent] == list(times) and not any(r.overrun for r in sent)
    reference = _streamer(50.0)  # the same setpoints at the same vehicle times as the pure streamer
    for rec, (t, pos) in zip(sent, link.sent, strict=True):
        assert np.array_equal(rec.setpoint.pos_ned_m, pos)
        assert np.array_equal(reference.setpoint_at(t).pos_ned_m, pos)
    assert sender.take_sent() == [] and sender.error is None


def test_sender_held_up_counts_an_overrun_and_does_not_burst() -> None:
    link = FakeClockLink(1.0, end_wall_s=0.5, holdups={5: 0.2})  # the 5th send takes 200 ms
    sender = _run(link, _streamer(50.0))
    times = np.array([t for t, _ in link.sent])
    gaps = np.diff(times)
    assert gaps.max() == pytest.approx(0.2) and np.all(gaps >= 0.02 - 1e-9)
    assert [r.overrun for r in sender.take_sent()].count(True) == 1


def test_sender_error_is_kept_and_notified() -> None:
    link = FakeClockLink(1.0, end_wall_s=1.0)
    notified = threading.Event()
    sender = SetpointSender(link, SetpointStreamer(FENCE), 0.02, notified.set, wait=link.wait)
    sender.start()
    assert notified.wait(10.0)
    sender.stop()
    assert isinstance(sender.error, ValueError) and "no segment" in str(sender.error)
    assert link.sent == []


def test_sender_stop_joins_and_nothing_is_sent_after() -> None:
    class RealClock(FakeClockLink):
        def vehicle_time_s(self) -> float:
            return time.monotonic()

    link = RealClock(1.0, end_wall_s=float("inf"))
    sender = SetpointSender(link, _streamer(time.monotonic()), 0.02, lambda: None)
    sender.start()
    while not link.sent:
        time.sleep(0.005)
    sender.stop()
    assert not sender.running
    n = len(link.sent)
    time.sleep(0.06)
    assert len(link.sent) == n
    sender.stop()  # idempotent


# ---------------------------------------------------------------------- the loop side
class MonotonicLink:
    vehicle_clock_rate = 1.0

    def __init__(self) -> None:
        self.sent_from: set[str] = set()
        self.sends = 0

    def vehicle_time_s(self) -> float:
        return time.monotonic()

    def send_setpoint(self, pos: Any, vel: Any, acc: Any, yaw_rad: float) -> None:
        self.sent_from.add(threading.current_thread().name)
        self.sends += 1


def _stream_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == THREAD_NAME]


def test_stream_task_hands_back_every_send_in_order_and_joins_on_cancel() -> None:
    async def main() -> tuple[MonotonicLink, GapStats, list[float]]:
        link, gaps, seen = MonotonicLink(), GapStats(), []
        task = asyncio.ensure_future(stream_setpoints(link, _streamer(time.monotonic()), gaps, 50.0,
                                                      lambda t, sp: seen.append(t)))
        while len(seen) < 5:
            await asyncio.sleep(0.01)
        assert len(_stream_threads()) == 1
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert _stream_threads() == []  # joined before the task ended
        return link, gaps, seen

    link, gaps, seen = asyncio.run(main())
    assert link.sent_from == {THREAD_NAME}
    assert gaps.sent == link.sends == len(seen) and seen == sorted(seen)


def test_stream_task_raises_the_threads_error_and_joins() -> None:
    async def main() -> None:
        with pytest.raises(ValueError, match="no segment"):
            await stream_setpoints(MonotonicLink(), SetpointStreamer(FENCE), GapStats(), 50.0)
        assert _stream_threads() == []

    asyncio.run(main())


def test_stream_task_raises_an_on_sent_error_and_joins() -> None:
    def on_sent(_t: float, _sp: Any) -> None:
        raise RuntimeError("listener broke")

    async def main() -> None:
        with pytest.raises(RuntimeError, match="listener broke"):
            await stream_setpoints(MonotonicLink(), _streamer(time.monotonic()), GapStats(), 50.0, on_sent)
        assert _stream_threads() == []

    asyncio.run(main())


def test_on_sent_sees_the_clamp_count_of_its_own_setpoint() -> None:
    streamer = SetpointStreamer(Geofence((-1.0, -1.0), (1.0, 1.0)))
    streamer.push(HoldSegment((5.0, 0.0), -10.0), start_s=time.monotonic())  # outside: every setpoint clamped
    counts: list[int] = []

    def on_sent(_t: float, sp: Any) -> None:
        assert sp.clamped and streamer.last_clamp is not None and streamer.last_clamp[1][0] == 1.0
        counts.append(streamer.clamps)

    async def main() -> None:
        task = asyncio.ensure_future(stream_setpoints(MonotonicLink(), streamer, GapStats(), 50.0, on_sent))
        while len(counts) < 5:
            await asyncio.sleep(0.01)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(main())
    assert counts == list(range(1, len(counts) + 1)) and streamer.clamps == len(counts)


def test_setpoint_at_can_leave_the_clamp_count_to_the_caller() -> None:
    s = SetpointStreamer(Geofence((-1.0, -1.0), (1.0, 1.0)))
    s.push(HoldSegment((5.0, 0.0), -10.0), start_s=0.0)
    sp = s.setpoint_at(0.1, count_clamp=False)
    assert sp.clamped and s.clamps == 0 and s.last_clamp is None
    s.count_clamp(0.1, sp.pos_ned_m)
    assert s.clamps == 1 and s.last_clamp is not None and s.last_clamp[0] == 0.1
