"""The seeded MAVLink mutation fuzzer in CI (issue 21): 10,000 cases against the SITL stub over real UDP
and 10,000 against the daemon's link (udpin, parsed from the locked sender). 0 crashes, state finite,
both still answer. ``python -m benchmarks.fuzz_mavlink`` runs 100,000 against each."""

from __future__ import annotations

import asyncio
import socket
import time
from collections import Counter

import pytest

from benchmarks.fuzz_mavlink import KINDS, cases, fuzz_link, vehicle_state_finite
from sitl_stub.config import SitlConfig
from sitl_stub.server import SitlServer
from tests.sitl_stub.helpers import UdpClient

pytestmark = pytest.mark.integration
N_CASES = 10_000
SEED = 2026


def test_cases_are_seeded_and_cover_every_kind_and_both_versions() -> None:
    first = list(cases(SEED, 600))
    assert first == list(cases(SEED, 600)) and first != list(cases(SEED + 1, 600))
    assert Counter(k for k, _ in first) == {k: 100 for k in KINDS}
    hostile = [d for k, d in first if k == "hostile"]
    assert any(d[0] == 0xFE for d in hostile) and any(d[0] == 0xFD for d in hostile)  # MAVLink v1 and v2
    assert len({d[5] if d[0] == 0xFE else d[7] for d in hostile}) > 50  # many message types


def test_the_stub_survives_the_fuzzer_over_udp(gcs_port: int) -> None:
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{gcs_port}", speedup=5.0)).start()
    gcs = UdpClient(gcs_port)
    try:
        assert gcs.wait_for("HEARTBEAT") is not None and gcs.vehicle is not None
        before = server.status().link["datagrams_in"]
        for i, (_, data) in enumerate(cases(SEED, N_CASES)):
            gcs.sock.sendto(data, gcs.vehicle)
            if i % 50 == 49:
                time.sleep(0.002)  # paced so that the stub's socket drops none
        deadline = time.monotonic() + 20.0
        while server.status().link["datagrams_in"] - before < N_CASES and time.monotonic() < deadline:
            time.sleep(0.05)
        status = server.status()
        assert status.link["datagrams_in"] - before >= N_CASES
        assert server.error is None and server._thread is not None and server._thread.is_alive()
        assert vehicle_state_finite(status.vehicle) and vehicle_state_finite(status.battery)
        gcs.recv(0.2)  # what queued up meanwhile
        ack = gcs.command(31337)  # it still answers
        assert ack is not None
    finally:
        gcs.close()
        server.stop()
    assert server.error is None


def test_the_daemon_link_survives_the_fuzzer() -> None:
    result = asyncio.run(fuzz_link(SEED, N_CASES))
    assert result.cases == N_CASES
    assert result.crashes == 0 and result.non_finite_state == 0 and result.still_answers
    c = result.counters
    assert c["bad_data"] > 1000 and c["received"] > 1000  # both rejected and parsed cases were exercised


def test_fuzzed_datagrams_from_another_address_are_never_parsed() -> None:
    async def go() -> None:
        from companion.mavlink.codec import mavlink2
        from companion.mavlink.link import MavlinkLink

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}")
        vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
            hb = bytes(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))
            vehicle.sendto(hb, ("127.0.0.1", port))
            await link.wait_vehicle(5.0)
            received = link.counters.received
            for i, (_, data) in enumerate(cases(SEED, 2000)):
                attacker.sendto(data, ("127.0.0.1", port))
                if i % 50 == 49:
                    await asyncio.sleep(0.002)
            await asyncio.sleep(0.3)
            assert link.counters.foreign_address == 2000 and link.counters.received == received
            assert link.state.custom_mode == 0 and link.state.system_status == 3  # the vehicle's word only
        finally:
            await link.close()
            vehicle.close()
            attacker.close()

    asyncio.run(go())
