"""MavlinkLink against the real SITL stub over loopback UDP: discovery, flights, clock, loss, tlog, signing.

The SITL runs in-process (its own thread) except where a vehicle is killed: there it is a
``python -m sitl_stub`` subprocess.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import itertools
import math
import os
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import pytest

from companion.mavlink import (
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    Autopilot,
    CommandError,
    LinkEvent,
    LinkOpenError,
    MavlinkLink,
)
from companion.mavlink.clock import VehicleClock
from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.values import LinkCounters
from sitl_stub.config import SitlConfig
from sitl_stub.server import SitlServer
from tests.conftest import free_port

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[3]


@contextlib.contextmanager
def sitl(mavlink: str, autopilot: str = "px4", speedup: float = 10.0,
         key: bytes | None = None, max_catchup_s: float | None = None) -> Iterator[SitlServer]:
    """An in-process SITL stub running in its own thread."""
    config = SitlConfig(mavlink=mavlink, autopilot=autopilot, speedup=speedup)
    if max_catchup_s is not None:
        config = dataclasses.replace(config, max_catchup_s=max_catchup_s)
    server = SitlServer(config, signing_key=key)
    server.start()
    try:
        yield server
    finally:
        server.stop()
        assert server.error is None


@contextlib.asynccontextmanager
async def opened(url: str, **kwargs: object) -> AsyncIterator[MavlinkLink]:
    link = await MavlinkLink.open(url, **kwargs)  # type: ignore[arg-type]
    try:
        yield link
    finally:
        await link.close()


async def _stream_setpoints(link: MavlinkLink, pos_ned_m: tuple[float, float, float]) -> None:
    while True:  # 20 Hz of vehicle time, as the mission's streamer will
        link.send_setpoint(pos_ned_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
        await link.sleep_vehicle(0.05)


def run(coro: object) -> None:
    asyncio.run(coro)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- discovery
@pytest.mark.parametrize(("autopilot", "we_listen", "mode"), [("px4", True, "AUTO.LOITER"),
                                                              ("ardupilot", False, "STABILIZE")])
def test_discovers_the_vehicle_and_its_flavour_from_the_heartbeat(autopilot: str, we_listen: bool,
                                                                  mode: str) -> None:
    port = free_port()
    ours, theirs = (f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}")
    if not we_listen:  # the vehicle listens; it learns our address from our heartbeat
        ours, theirs = theirs, ours

    async def go() -> None:
        async with opened(ours) as link:
            with sitl(theirs, autopilot):
                await link.wait_vehicle(timeout_s=5.0)
                assert link.autopilot is Autopilot(autopilot)
                assert (link.target_system, link.target_component) == (1, 1)
                s = await link.wait_until(lambda s: s.home_set and s.landed is not None, 5.0)
                assert s.mode_name == mode and not s.armed and s.landed and s.battery_remaining_pct == 100.0
                assert link.connected and link.counters.bad_data == 0

    run(go())


# ---------------------------------------------------------------------- flights
@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_arm_takeoff_offboard_land_disarm_against_the_sitl(autopilot: str, tmp_path: Path) -> None:
    port = free_port()
    tlog = tmp_path / "flight.tlog"

    async def go() -> None:
        async with opened(f"udpin:127.0.0.1:{port}", tlog_path=tlog) as link:
            with sitl(f"udpout:127.0.0.1:{port}", autopilot) as server:
                await link.wait_vehicle(timeout_s=5.0)
                await fly(link, server)
        assert link.closed

    async def fly(link: MavlinkLink, server: SitlServer) -> None:
        await link.request_telemetry({"LOCAL_POSITION_NED": 50.0, "EXTENDED_SYS_STATE": 10.0})
        if autopilot == "px4":  # OFFBOARD needs a running setpoint stream: refused without one
            with pytest.raises(CommandError) as info:
                await link.start_offboard()
            assert info.value.result == MAV_RESULT_TEMPORARILY_REJECTED
        await link.arm()
        s = await link.wait_until(lambda s: s.armed, 5.0, "armed")
        assert s.mode_name == ("AUTO.LOITER" if autopilot == "px4" else "GUIDED")  # ArduPilot arms in GUIDED
        await link.takeoff(3.0)
        await link.wait_until(lambda s: bool(s.in_air) and s.position_ned_m[2] < -2.9
                              and abs(s.velocity_ned_m_s[2]) < 0.05, 10.0, "climbed to 3 m")
        streamer = asyncio.create_task(_stream_setpoints(link, (4.0, -2.0, -3.0)))
        try:
            await link.sleep_vehicle(0.3)
            await link.start_offboard()
            flying = "OFFBOARD" if autopilot == "px4" else "GUIDED"
            await link.wait_until(lambda s: s.mode_name == flying, 5.0, flying)
            s = await link.wait_until(lambda s: math.dist(s.position_ned_m, (4.0, -2.0, -3.0)) < 0.3, 20.0,
                                      "reached the setpoint")
        finally:
            streamer.cancel()
        assert s.armed and s.in_air
        await link.land()
        await link.wait_until(lambda s: bool(s.landed), 20.0, "landed")
        await link.disarm()
        await link.wait_until(lambda s: not s.armed, 5.0, "disarmed")
        proto = server.status().protocol
        assert proto["setpoints_accepted"] > 5 and proto["setpoints_rejected"] == 0
        assert link.counters.command_timeouts == 0 and link.counters.setpoints > 5

    run(go())
    _check_tlog(tlog)


def _check_tlog(path: Path) -> None:
    """The tlog reads back with pymavlink: both sides' messages, increasing stamps, vehicle-time setpoints."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    types: set[tuple[int, str]] = set()
    stamps: list[float] = []
    last_vehicle_ms, setpoint_lags_ms = None, []
    while (m := log.recv_match()) is not None:
        types.add((m.get_srcSystem(), m.get_type()))
        stamps.append(m._timestamp)
        if m.get_srcSystem() == 1 and m.get_type() == "LOCAL_POSITION_NED":
            last_vehicle_ms = m.time_boot_ms
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and last_vehicle_ms is not None:
            setpoint_lags_ms.append(m.time_boot_ms - last_vehicle_ms)
    for kind in ("HEARTBEAT", "COMMAND_LONG", "SET_POSITION_TARGET_LOCAL_NED"):
        assert (245, kind) in types
    for kind in ("HEARTBEAT", "COMMAND_ACK", "LOCAL_POSITION_NED", "STATUSTEXT"):
        assert (1, kind) in types
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert setpoint_lags_ms and all(-100 <= lag <= 1000 for lag in setpoint_lags_ms)  # in vehicle time


# ---------------------------------------------------------------------- command errors
def test_unsupported_command_raises_command_error_with_the_vehicles_result() -> None:
    port = free_port()

    async def go() -> None:
        async with opened(f"udpin:127.0.0.1:{port}") as link:
            with sitl(f"udpout:127.0.0.1:{port}"):
                await link.wait_vehicle(timeout_s=5.0)
                with pytest.raises(CommandError) as info:
                    await link.command_long(mavlink2.MAV_CMD_USER_1, 1.0)
                err = info.value
                assert (err.command, err.result) == (mavlink2.MAV_CMD_USER_1, MAV_RESULT_UNSUPPORTED)
                assert "UNSUPPORTED" in str(err) and "unsupported command" in err.status_text
                assert await link.command_long(mavlink2.MAV_CMD_USER_1, check=False) == MAV_RESULT_UNSUPPORTED
                with pytest.raises(ValueError, match="unknown MAVLink message name 'NOT_A_MESSAGE'"):
                    await link.request_telemetry({"ATTITUDE": 5.0, "NOT_A_MESSAGE": 1.0})
                assert link.counters.commands_rejected == 2

    run(go())


def test_a_long_statustext_from_the_stub_arrives_whole() -> None:
    """The stub sends a refusal longer than 50 bytes as MAVLink 2 chunks; the link puts them together
    for the command's error and the snapshot."""
    port = free_port()
    expected = "cmd 400: param1 must be 0 (disarm) or 1 (arm), got 0.5"  # 54 bytes: two chunks
    chunks: list[tuple[int, int]] = []

    async def go() -> None:
        async with opened(f"udpin:127.0.0.1:{port}") as link:
            link.add_message_listener("STATUSTEXT", lambda m: chunks.append((m.id, m.chunk_seq)))
            with sitl(f"udpout:127.0.0.1:{port}"):
                await link.wait_vehicle(timeout_s=5.0)
                with pytest.raises(CommandError) as info:
                    await link.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.5)
                assert info.value.status_text == expected
                assert link.state.last_status_text == (4, expected)  # MAV_SEVERITY_WARNING
        text_ids = {i for i, _ in chunks}
        assert len(text_ids) == 1 and 0 not in text_ids and sorted(k for _, k in chunks) == [0, 1]

    run(go())


def test_command_to_a_dead_port_times_out_after_its_retries() -> None:
    dead = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # receives, never answers
    dead.bind(("127.0.0.1", 0))
    dead.setblocking(False)

    async def go() -> None:
        url = f"udpout:127.0.0.1:{dead.getsockname()[1]}"
        async with opened(url, target_system=1, target_component=1) as link:
            with pytest.raises(CommandError) as info:
                await link.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, retries=2, timeout_s=0.1)
        assert info.value.result is None and info.value.attempts == 3 and url in str(info.value)
        assert (link.counters.command_retries, link.counters.command_timeouts) == (2, 1)

    try:
        run(go())
        codec = MavlinkCodec(1, 1, LinkCounters())
        got = []
        with contextlib.suppress(BlockingIOError):
            while True:
                got += codec.decode(dead.recv(65535))
        assert [m.confirmation for m in got if m.get_type() == "COMMAND_LONG"] == [0, 1, 2]
    finally:
        dead.close()


# ---------------------------------------------------------------------- clock
@pytest.mark.slow
def test_vehicle_clock_follows_the_sitl_speedup() -> None:
    port = free_port()
    achieved: list[tuple[float, float]] = []  # (wall s, SITL s), sampled throughout
    Window = tuple[float, float, float, float, float, float, float, float, bool]

    async def go() -> Window:
        async with opened(f"udpin:127.0.0.1:{port}") as link:
            # In-process, the SITL shares the GIL with the link and this test: a pause of over
            # 50 ms (the default 0.25 s of catch-up at 5x) would make it drop time, so it may
            # catch up 2 s (0.4 s of wall time) here.
            with sitl(f"udpout:127.0.0.1:{port}", speedup=5.0, max_catchup_s=2.0) as server:
                stop = threading.Event()

                def sample() -> None:
                    while not stop.wait(0.01):
                        achieved.append((time.monotonic(), server.sim.t_s))

                sampler = threading.Thread(target=sample, daemon=True)
                sampler.start()
                try:
                    await link.wait_vehicle(timeout_s=5.0)
                    await asyncio.sleep(0.5)
                    # A window in which the SITL was off its schedule (it dropped time, or was
                    # still catching up at an end) measures the machine, not the link: again.
                    for attempt in range(5):
                        if attempt:
                            await asyncio.sleep(1.0)  # the clock re-anchors on the late stamps
                        slips = server.clock.slips
                        v0, s0, w0 = link.vehicle_time_s(), server.sim.t_s, time.monotonic()
                        await link.sleep_vehicle(5.0)
                        v1, s1, w1 = link.vehicle_time_s(), server.sim.t_s, time.monotonic()
                        sim_rate = (s1 - s0) / (w1 - w0)
                        clean = server.clock.slips == slips and sim_rate == pytest.approx(5.0, rel=0.05)
                        if clean:
                            break
                    return v0, s0, w0, v1, s1, w1, sim_rate, link.vehicle_clock_rate, clean
                finally:
                    stop.set()
                    sampler.join()

    v0, s0, w0, v1, s1, w1, sim_rate, rate, clean = asyncio.run(go())
    assert clean, "the SITL was off its 5x schedule in every window: the machine is overloaded"
    assert v1 - v0 >= 5.0 and s1 - s0 == pytest.approx(5.0, abs=0.5)
    assert (v1 - v0) / (w1 - w0) == pytest.approx(sim_rate, rel=0.1)
    assert v1 == pytest.approx(s1, abs=0.5)
    # The clock fits its rate over its last window_s of wall time: so is the SITL's rate here.
    fitted = [(w, s) for w, s in achieved if w1 - VehicleClock().window_s <= w <= w1 and s > 0]
    walls, sims = [w for w, _ in fitted], [s for _, s in fitted]
    assert rate == pytest.approx(statistics.linear_regression(walls, sims).slope, rel=0.1)


# ---------------------------------------------------------------------- link loss
def _start_sitl_process(port: int, *extra: str) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "sitl_stub", "--mavlink", f"udpout:127.0.0.1:{port}",
                             "--speedup", "5", *extra], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


async def _next_event(events: AsyncIterator[LinkEvent], timeout_s: float) -> LinkEvent:
    return await asyncio.wait_for(anext(events), timeout_s)


async def _attitude_interval_us(link: MavlinkLink) -> int:
    """ATTITUDE's interval as the vehicle reports it (MAV_CMD_GET_MESSAGE_INTERVAL -> MESSAGE_INTERVAL)."""
    replies: asyncio.Queue[int] = asyncio.Queue()
    link.add_message_listener("MESSAGE_INTERVAL", lambda m: replies.put_nowait(int(m.interval_us)))
    for _ in range(30):  # the re-request runs in the background right after RECONNECTED
        await link.command_long(mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_ATTITUDE)
        interval = await asyncio.wait_for(replies.get(), 2.0)
        if interval != round(1e6 / 30.0):  # the stub's default
            return interval
        await asyncio.sleep(0.1)
    return interval


@pytest.mark.slow
def test_killed_sitl_is_lost_within_the_timeout_and_a_restart_reconnects() -> None:
    port = free_port()
    timeout_s = 0.6

    async def go() -> None:
        async with opened(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=timeout_s) as link:
            events = link.events()
            first = _start_sitl_process(port)
            try:
                assert await _next_event(events, 10.0) is LinkEvent.CONNECTED
                await link.request_telemetry({"ATTITUDE": 7.0})
                await link.arm()
                await link.sleep_vehicle(1.0)
            finally:
                first.kill()
                first.wait()
            killed_at = time.monotonic()
            assert await _next_event(events, timeout_s + 3.0) is LinkEvent.LOST
            assert not link.connected and time.monotonic() - killed_at >= timeout_s - 0.3
            second = _start_sitl_process(port, "--autopilot", "ardupilot")
            try:
                assert await _next_event(events, 10.0) is LinkEvent.RECONNECTED
                assert link.autopilot is Autopilot.ARDUPILOT  # re-assessed from the new heartbeat
                await link.wait_until(lambda s: s.mode_name == "STABILIZE" and not s.armed, 5.0, "rebooted")
                await link.arm()  # commands reach the new process (new source port)
                assert link.counters.vehicle_reboots >= 1 and link.vehicle_time_s() < 60.0
                assert await _attitude_interval_us(link) == round(1e6 / 7.0)  # rates requested again
            finally:
                second.kill()
                second.wait()
        assert (link.counters.link_losses, link.counters.reconnections) == (1, 1)

    run(go())


# ---------------------------------------------------------------------- signing
def test_signed_link_talks_to_a_signed_vehicle_and_rejects_a_wrong_key(tmp_path: Path) -> None:
    key = os.urandom(32)
    (tmp_path / "good.key").write_bytes(key)
    (tmp_path / "bad.key").write_text(os.urandom(32).hex())
    port = free_port()

    async def go() -> None:
        with sitl(f"udpin:127.0.0.1:{port}", key=key) as server:
            async with opened(f"udpout:127.0.0.1:{port}", signing_key_path=tmp_path / "good.key") as link:
                await link.wait_vehicle(timeout_s=5.0)
                await link.arm()
                assert link.counters.bad_signature == 0
            assert server.status().link["bad_signature"] == 0
            async with opened(f"udpout:127.0.0.1:{port}", signing_key_path=tmp_path / "bad.key") as wrong:
                with pytest.raises(TimeoutError, match="bad signatures"):
                    await wrong.wait_vehicle(timeout_s=1.0)
            assert server.status().link["bad_signature"] > 0  # the vehicle refused our frames too

    run(go())


# ---------------------------------------------------------------------- bad input
def test_bad_urls_and_unopenable_links_are_clear_errors(tmp_path: Path) -> None:
    async def go() -> None:
        for url in ("bogus:1:2", "udpin:127.0.0.1", ""):
            with pytest.raises(ValueError, match="MAVLink connection URL"):
                await MavlinkLink.open(url)
        taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        taken.bind(("127.0.0.1", 0))
        busy = f"udpin:127.0.0.1:{taken.getsockname()[1]}"
        try:
            with pytest.raises(LinkOpenError, match=busy):
                await MavlinkLink.open(busy)
        finally:
            taken.close()
        with pytest.raises(LinkOpenError, match="/dev/no-such-autopilot"):
            await MavlinkLink.open("/dev/no-such-autopilot,57600")
        closed_tcp = f"tcp:127.0.0.1:{free_port(socket.SOCK_STREAM)}"
        with pytest.raises(LinkOpenError, match=closed_tcp):
            await MavlinkLink.open(closed_tcp)
        port = free_port()
        for kwargs, match in (({"heartbeat_timeout_s": 0.0}, "heartbeat_timeout_s"),
                              ({"tlog_path": tmp_path / "missing" / "x.tlog"}, "does not exist"),
                              ({"signing_key_path": tmp_path / "nokey"}, "signing key file"),
                              ({"source_system": 0}, "source_system")):
            with pytest.raises(ValueError, match=match):
                await MavlinkLink.open(f"udpin:127.0.0.1:{port}", **kwargs)
        async with opened(f"udpin:127.0.0.1:{port}") as link:  # nothing was left bound by the failures
            with pytest.raises(RuntimeError, match="wait_vehicle"):
                link.send_setpoint((0, 0, 0), (0, 0, 0), (0, 0, 0), 0.0)
            with pytest.raises(TimeoutError, match=f"udpin:127.0.0.1:{port}"):
                await link.wait_vehicle(timeout_s=0.2)
        with pytest.raises(ConnectionError, match="link closed"):
            await link.wait_vehicle(timeout_s=0.2)
        with pytest.raises(ConnectionError, match="link closed"):
            await link.wait_until(lambda s: s.armed, 1.0, "armed")
        pinned = await MavlinkLink.open(f"udpin:127.0.0.1:{port}", target_system=1)
        await pinned.close()
        with pytest.raises(ConnectionError, match="link closed"):
            await pinned.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    run(go())
