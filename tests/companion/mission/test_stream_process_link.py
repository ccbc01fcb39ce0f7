"""The stream's sender process on one real, signed link beside the event loop (loopback UDP, a tlog):
every frame arrives whole and passes the vehicle's signing checks, each signing stream keeps its
own order, a new plan replaces the frames computed ahead, the tlog and counters hold every
setpoint sent, and nothing is sent once the task ended.
Also the sender process's own command/report protocol, driven in this process (no subprocess)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from companion.mavlink import MavlinkLink
from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.link import SETPOINT_LINK_ID
from companion.mavlink.values import LinkCounters
from companion.mission.core.trajectory import HoldSegment, LineSegment
from companion.mission.flight import timed_send
from companion.mission.flight.stream_task import HORIZON_PERIODS, stream_setpoints
from companion.mission.flight.streamer import GapStats, Geofence, SetpointStreamer
from tests.companion.mission.loopback_vehicle import LoopbackVehicle, drain, loopback_socket
from tests.conftest import free_port


# ---------------------------------------------------------------------- the protocol, in this process
def test_commands_round_trip_in_pieces() -> None:
    wire = (timed_send.encode_send(12.5, 12.52, 7, ("127.0.0.1", 14550), b"\xfd" * 40)
            + timed_send.encode_send(12.52, 12.54, 8, ("::1", 1), b"") + timed_send.encode_revoke(8)
            + timed_send.encode_quit())
    buf, got = bytearray(), []
    for k in range(0, len(wire), 5):  # a pipe may deliver any split
        buf += wire[k:k + 5]
        got += timed_send.decode_commands(buf)
    assert got == [timed_send.Send(12.5, 12.52, 7, ("127.0.0.1", 14550), b"\xfd" * 40),
                   timed_send.Send(12.52, 12.54, 8, ("::1", 1), b""), timed_send.Revoke(8), None]
    assert buf == bytearray()


def test_serve_sends_in_deadline_order_drops_expired_and_revoked_and_the_rest_on_quit() -> None:
    out, into = loopback_socket(), loopback_socket()
    cmd_r, cmd_w = os.pipe()
    rep_r, rep_w = os.pipe()
    result: list[int] = []
    server = threading.Thread(target=lambda: result.append(timed_send.serve(out, cmd_r, rep_w)))
    server.start()
    now = time.monotonic()
    dest = into.getsockname()
    os.write(cmd_w, timed_send.encode_send(now - 1.0, now - 0.98, 50, dest, b"expired"))  # dropped, not sent
    for slot in range(5):
        os.write(cmd_w, timed_send.encode_send(now + 0.01 * slot, now + 60.0, slot, dest, bytes([slot]) * 3))
    os.write(cmd_w, timed_send.encode_send(now + 3600.0, now + 3601.0, 99, dest, b"revoked"))
    os.write(cmd_w, timed_send.encode_revoke(99))
    os.write(cmd_w, timed_send.encode_send(now + 3600.0, now + 3601.0, 100, dest, b"never"))
    deadline = time.monotonic() + 10.0
    got: list[bytes] = []
    while len(got) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
        got += drain(into)
    os.write(cmd_w, timed_send.encode_quit())
    server.join(10.0)
    assert not server.is_alive() and result == [1]  # the far-off frame was dropped, not sent
    assert got == [bytes([k]) * 3 for k in range(5)] and drain(into) == []
    os.close(rep_w)
    reports = b""
    while chunk := os.read(rep_r, 4096):
        reports += chunk
    recs = [timed_send.REPORT.unpack_from(reports, k) for k in range(0, len(reports), timed_send.REPORT.size)]
    assert recs[0][0] == b"R" and {(b"D", 50), (b"V", 99)} <= {r[:2] for r in recs}
    sends = [r for r in recs if r[0] == b"S"]
    assert [r[1] for r in sends] == [0, 1, 2, 3, 4]
    assert all(r[3] == 1 for r in sends) and np.all(np.diff([r[2] for r in sends]) >= 0)
    for fd in (cmd_r, cmd_w, rep_r):
        os.close(fd)
    out.close()
    into.close()


# ---------------------------------------------------------------------- a real signed link
async def _scenario(tlog: Path, key_path: Path, key: bytes) -> tuple[MavlinkLink, GapStats, list[bytes],
                                                                      list[bytes], float]:
    port = free_port()
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}", tlog_path=tlog, heartbeat_timeout_s=5.0,
                                  signing_key_path=key_path)
    vehicle = LoopbackVehicle(port, key)
    try:
        await vehicle.introduce(link)
        streamer = SetpointStreamer(Geofence((-1e3, -1e3), (1e3, 1e3)))
        streamer.push(LineSegment((0.0, 0.0), (20.0, 0.0), -5.0, 3.0, 2.0), start_s=link.vehicle_time_s())
        gaps = GapStats()
        task = asyncio.ensure_future(stream_setpoints(link, streamer, gaps, 50.0))
        hold_from = math.nan
        for k in range(600):  # meanwhile the loop sends (its own signing stream) and receives
            if k == 300:  # a new plan: hold at (5, 5) 0.15 s from now, within the frames computed ahead
                hold_from = link.vehicle_time_s() + 0.15
                streamer.clear()
                streamer.push(HoldSegment((5.0, 5.0), -5.0), start_s=hold_from)
            link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            if k % 3 == 0:
                vehicle.tell(mavlink2.MAVLink_attitude_message(vehicle.stamp_ms(), 0, 0, 0, 0, 0, 0))
            await asyncio.sleep(0.002 if k % 2 else 0)
        while gaps.sent < 40:
            await asyncio.sleep(0.01)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        frames = vehicle.frames()
        await asyncio.sleep(0.1)
        return link, gaps, frames, vehicle.frames(), hold_from
    finally:
        await link.close()
        vehicle.close()


@pytest.mark.integration
def test_process_sends_signed_setpoints_on_their_own_stream(tmp_path: Path) -> None:
    key = os.urandom(32)
    key_path = tmp_path / "mavlink.key"
    key_path.write_text(key.hex())
    tlog = tmp_path / "flight.tlog"
    link, gaps, frames, after, hold_from = asyncio.run(_scenario(tlog, key_path, key))
    decoder = MavlinkCodec(1, 1, LinkCounters(), key)
    msgs = [(f[-13], m) for f in frames for m in decoder.decode(f)]  # (signing link id, message)
    dc = decoder.counters
    rejected = (dc.bad_data, dc.bad_signature, dc.replayed, dc.stale_stream, dc.unsigned_rejected)
    assert rejected == (0, 0, 0, 0, 0)
    assert len(msgs) == len(frames)
    setpoints = [(lid, m) for lid, m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(setpoints) == link.counters.setpoints == gaps.sent
    from_process = [m for lid, m in setpoints if lid == SETPOINT_LINK_ID]
    assert len(from_process) > 20  # the thread sends only until the process is up
    for lid in {lid for lid, _ in msgs}:  # every signing stream in its own encoder's order
        steps = np.diff([m.get_seq() for i, m in msgs if i == lid]) % 256
        if lid == SETPOINT_LINK_ID:  # frames revoked for the new plan were encoded, never sent
            assert np.all((steps >= 1) & (steps <= HORIZON_PERIODS + 1)) and (steps > 1).sum() <= 1
        else:
            assert np.all(steps == 1), lid
    stamps = np.array([m.time_boot_ms for _, m in setpoints])
    assert np.all(np.diff(stamps) > 0)  # one setpoint per slot, in vehicle-time order
    at_hold = np.array([(m.x, m.y) == (5.0, 5.0) for _, m in setpoints])
    held = stamps >= int(hold_from * 1000.0) + 1
    assert held.sum() > 10 and at_hold[held].all()  # the new plan replaced the frames computed ahead
    assert held[~at_hold].sum() == 0 and (~held).sum() > 10 and not at_hold[~held].any()
    late = [m for f in after for m in decoder.decode(f) if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert late == []  # nothing once the task has ended

    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    logged = 0
    while (m := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        logged += m.get_srcSystem() == 245
    assert logged == len(setpoints)  # each setpoint sent is in the tlog once; none that was dropped


# ---------------------------------------------------------------------- the process dies: the thread goes on
class _WallLink:
    """Vehicle time = wall time; send_setpoint records what the thread sent by itself."""

    vehicle_clock_rate = 1.0

    def __init__(self) -> None:
        self.direct: list[float] = []

    def vehicle_time_s(self) -> float:
        return time.monotonic()

    def send_setpoint(self, pos: object, vel: object, acc: object, yaw_rad: float) -> None:
        self.direct.append(time.monotonic())


class _Channel:
    """A socket and peer of its own; frames are the slot's vehicle time; books what was reported sent."""

    def __init__(self, peer: tuple[str, int]) -> None:
        self.socket = loopback_socket()
        self.peer = peer
        self.booked: list[bytes] = []

    def frame(self, t_vehicle_s: float, pos: object, vel: object, acc: object, yaw_rad: float) -> bytes:
        return repr(t_vehicle_s).encode()

    def sent(self, frame: bytes, ok: bool) -> None:
        self.booked.append(frame)


@pytest.mark.integration
def test_when_the_process_dies_the_thread_sends_on() -> None:
    from companion.mission.flight.stream_task import ProcessSender

    vehicle = loopback_socket()
    link, channel = _WallLink(), _Channel(vehicle.getsockname())
    streamer = SetpointStreamer(Geofence((-1e3, -1e3), (1e3, 1e3)))
    streamer.push(HoldSegment((0.0, 0.0), -5.0), start_s=time.monotonic())
    sender = ProcessSender(link, channel, streamer, 0.02, lambda: None)
    sender.start()
    try:
        deadline = time.monotonic() + 20.0
        while len(drain(vehicle)) == 0 and time.monotonic() < deadline:  # the process is sending
            time.sleep(0.02)
        assert sender.process_pid is not None
        os.kill(sender.process_pid, 9)
        direct_before = len(link.direct)
        while len(link.direct) < direct_before + 10 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        sender.stop()
    assert sender.error is None and len(link.direct) >= direct_before + 10  # the stream did not stop
    records = sender.take_sent()
    assert len(channel.booked) == len(records) - len(link.direct)  # every send booked once
    vehicle.close()
    channel.socket.close()


def test_a_command_to_a_sender_process_that_died_ends_it_instead_of_raising() -> None:
    # the race behind a BrokenPipeError seen once under load: the process is killed, and the thread
    # hands it the next slot before it has read the end of its report pipe
    from companion.mission.flight.stream_task import _Child

    sock = loopback_socket()
    child = _Child(sock)
    try:
        child.proc.kill()
        child.proc.wait()
        assert not child.ended  # nothing read yet: the thread does not know
        child.send_at(time.monotonic(), time.monotonic() + 0.02, 0, ("127.0.0.1", 9), b"frame")
        assert child.ended  # EPIPE: the thread falls back to sending by itself
        child.revoke(0)  # and a revoke after it is no error either
    finally:
        child.close(1.0)
        sock.close()
