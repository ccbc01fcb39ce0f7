"""The Zenoh edge over real loopback sessions: payloads reach the loop, overflow is counted, status out."""

from __future__ import annotations

import asyncio
import time

import pytest

from companion.mission.runtime.zenoh_bridge import ZenohBridge
from companion.net.zenoh_session import open_session, wait_for_peers
from tests.conftest import free_port

pytestmark = pytest.mark.integration


def _run(coro: object) -> object:
    return asyncio.run(coro)  # type: ignore[arg-type]


def test_detections_in_status_out_and_drops_counted() -> None:
    port = free_port(__import__("socket").SOCK_STREAM)

    async def main() -> tuple[list[bytes], int, int, list[bytes]]:
        bridge = ZenohBridge([f"tcp/127.0.0.1:{port}"], [], "uav/t1/detections", "uav/t1/mission/status", 3)
        bridge.open()
        status: list[bytes] = []
        peer = open_session(connect=[f"tcp/127.0.0.1:{port}"])
        try:
            sub = peer.declare_subscriber(
                "uav/t1/mission/status", lambda s: status.append(s.payload.to_bytes())
            )
            assert await asyncio.to_thread(wait_for_peers, peer, 1, 10.0)
            pub = peer.declare_publisher("uav/t1/detections")
            await asyncio.sleep(0.3)  # let the declarations propagate
            for k in range(5):
                pub.put(bytes([k]))
            deadline = time.monotonic() + 10
            while bridge.received < 5 and time.monotonic() < deadline:
                await asyncio.sleep(0.02)
            got = [await bridge.get() for _ in range(bridge.queue.qsize())]
            for _ in range(20):
                bridge.publish_status(b'{"x": 1}')
                await asyncio.sleep(0.02)
                if status:
                    break
            sub.undeclare()
            pub.undeclare()
            return got, bridge.received, bridge.dropped, status
        finally:
            peer.close()
            bridge.close()
            bridge.close()  # idempotent

    got, received, dropped, status = _run(main())  # type: ignore[misc]
    assert received == 5 and dropped == 2  # the queue holds 3: two dropped, counted, nothing blocked
    assert got == [b"\x00", b"\x01", b"\x02"]
    assert status and status[0] == b'{"x": 1}'
