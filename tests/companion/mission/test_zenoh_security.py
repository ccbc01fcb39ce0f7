"""Issue 21, finding 1 rerun: hostile Zenoh peers publishing detections during a live intake.

Real Zenoh sessions on loopback: the daemon's bridge (mutual TLS + default-deny ACL) feeds a
live DetectionIntake while the real camera certificate publishes genuine frames and hostile
peers publish forged ones, under their own camera id ("evil") and spoofing the camera's
("down0"): a plaintext peer, a TLS peer without a certificate, a certificate from another CA,
and valid certificates of this network that the ACL does not allow to put detections (the
ground station's, the daemon's own). Not one forged frame may reach the intake. The plaintext
control shows the same attack does get through without security (the test can fail).
"""

from __future__ import annotations

import asyncio
import dataclasses
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.core.belief import BeliefMap
from companion.core.detections import decode, encode
from companion.mission.config.mission_config import DetectionsConfig
from companion.mission.core.detections_intake import DetectionIntake
from companion.mission.runtime.zenoh_bridge import ZenohBridge
from companion.net.keys import init_keys
from companion.net.zenoh_session import open_session
from tests.companion.mission.mission_helpers import SMALL_GRID, frame
from tests.companion.mission.secure_zenoh import (
    DET_KEY,
    STATUS_KEY,
    VEHICLE,
    camera_security,
    daemon_security,
    ground_security,
    hostile_security,
    linked_within,
    open_no_cert_tls_peer,
    open_plain_peer,
    tls_endpoint,
)
from tests.conftest import free_port

pytestmark = pytest.mark.integration

NOW = 50.0
FORGED_SEQ = 1_000_000  # every forged frame's seq is at least this
N_GENUINE = 12
N_FORGED_PER_ID = 60


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """This network's key set and a rogue one (another CA, the same CNs)."""
    good, rogue = tmp_path_factory.mktemp("keys"), tmp_path_factory.mktemp("rogue")
    init_keys(good, VEHICLE)
    init_keys(rogue, VEHICLE)
    return good, rogue


def _cells(n: int) -> list[tuple[float, float]]:
    """n poses over distinct centre cells of the small grid (so the sensing gate passes them all)."""
    centres = [(i, j) for i in range(1, 11) for j in range(1, 11)]
    return [tuple(SMALL_GRID.center_of(np.asarray(centres[k % len(centres)]))) for k in range(n)]


def genuine(k: int) -> bytes:
    return encode(frame(t_s=NOW, seq=k, pose_ne_m=_cells(N_GENUINE)[k], z=0, u=0.2))


def forged(k: int, camera_id: str) -> bytes:
    msg = frame(t_s=NOW, seq=FORGED_SEQ + k, pose_ne_m=_cells(100)[k % 100], z=1, u=0.01)
    return encode(dataclasses.replace(msg, camera_id=camera_id))


def _publish_forged(session: Any) -> None:
    pub = session.declare_publisher(DET_KEY)
    time.sleep(0.2)  # a linked peer has heard the daemon's subscriber by now
    for k in range(N_FORGED_PER_ID):
        pub.put(forged(k, "evil"))
        pub.put(forged(k, "down0"))
    time.sleep(0.2)
    pub.undeclare()


def _attack(ep: str, good: Path, rogue: Path, plain_ep: str) -> dict[str, bool]:
    """Genuine camera frames interleaved with five hostile peers' floods; returns who linked."""
    linked: dict[str, bool] = {}
    hostile: list[tuple[str, Callable[[], Any]]] = [
        ("plaintext", lambda: open_plain_peer(plain_ep)),
        ("tls_without_certificate", lambda: open_no_cert_tls_peer(ep)),
        ("other_ca", lambda: open_session(connect=[ep], security=hostile_security(rogue, "camera"))),
        ("ground_certificate", lambda: open_session(connect=[ep], security=hostile_security(good, "ground"))),
        ("daemon_certificate", lambda: open_session(connect=[ep], security=hostile_security(good, "daemon"))),
    ]
    with open_session(connect=[ep], security=camera_security(good)) as camera:
        assert linked_within(camera, 10.0), "the genuine camera did not link"
        pub = camera.declare_publisher(DET_KEY)
        time.sleep(0.3)  # let the daemon's subscriber declaration reach the camera
        per_peer = N_GENUINE // len(hostile)
        k = 0
        for name, opener in hostile:
            with opener() as peer:
                linked[name] = linked_within(peer, 1.0)  # a valid peer links in ms
                _publish_forged(peer)
            for _ in range(per_peer):
                pub.put(genuine(k))
                k += 1
        while k < N_GENUINE:
            pub.put(genuine(k))
            k += 1
        time.sleep(0.3)
        pub.undeclare()
    return linked


async def _live(bridge: ZenohBridge, intake: DetectionIntake, attack: Callable[[], Any], expect: int) -> Any:
    """Run the intake on the bridge's queue while attack runs in a thread; wait for expect payloads."""

    async def consume() -> None:
        while True:
            intake.handle(await bridge.get(), NOW)

    bridge.open()
    task = asyncio.create_task(consume())
    try:
        result = await asyncio.to_thread(attack)
        deadline = time.monotonic() + 10.0
        while (bridge.received < expect or not bridge.queue.empty()) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        await asyncio.sleep(0.2)  # anything late would land now
        return result
    finally:
        task.cancel()
        bridge.close()


def _intake() -> tuple[DetectionIntake, list[bytes]]:
    fused: list[bytes] = []
    belief = BeliefMap(SMALL_GRID, np.full(SMALL_GRID.shape, 0.3))
    intake = DetectionIntake(belief, VEHICLE, DetectionsConfig(camera_ids=("down0",)), fused.append)
    intake.begin_segment(0, 0.0)
    return intake, fused


def _replayed(payloads: list[bytes]) -> np.ndarray:
    intake, _ = _intake()
    for p in payloads:
        assert intake.handle(p, NOW).fused
    return np.array(intake.belief.log_odds)


def test_no_forged_detection_is_fused_with_mtls_and_acl(keys: tuple[Path, Path]) -> None:
    good, rogue = keys
    ep = tls_endpoint(free_port(socket.SOCK_STREAM))
    intake, fused = _intake()
    bridge = ZenohBridge([ep], [], DET_KEY, STATUS_KEY, 4096, security=daemon_security(good))
    plain_ep = ep.replace("tls/", "tcp/")
    linked = asyncio.run(_live(bridge, intake, lambda: _attack(ep, good, rogue, plain_ep), N_GENUINE))

    # TLS keeps out who has no certificate of this CA; the ACL who has one but may not put
    assert linked == {
        "plaintext": False, "tls_without_certificate": False, "other_ca": False,
        "ground_certificate": True, "daemon_certificate": True,
    }
    forged_fused = [p for p in fused if decode(p).seq >= FORGED_SEQ]
    assert forged_fused == []
    assert bridge.received == N_GENUINE  # no forged payload even reached the daemon's callback
    assert sorted(decode(p).seq for p in fused) == list(range(N_GENUINE))
    assert np.array_equal(intake.belief.log_odds, _replayed([genuine(k) for k in range(N_GENUINE)]))


def test_without_security_the_spoofed_camera_id_gets_fused(tcp_port: int) -> None:
    """The control: the same spoofing peer on a plaintext session is fused (what finding 1 saw)."""
    ep = f"tcp/127.0.0.1:{tcp_port}"
    intake, fused = _intake()
    bridge = ZenohBridge([ep], [], DET_KEY, STATUS_KEY, 4096)

    def attack() -> None:
        with open_plain_peer(ep) as peer:
            assert linked_within(peer, 10.0)
            _publish_forged(peer)

    asyncio.run(_live(bridge, intake, attack, 2 * N_FORGED_PER_ID))
    spoofed = [decode(p) for p in fused if decode(p).seq >= FORGED_SEQ]
    assert spoofed and {m.camera_id for m in spoofed} == {"down0"}
    assert intake.counters.rejected["wrong_camera"] == N_FORGED_PER_ID  # "evil" is caught by the id check


def test_status_reaches_the_ground_station_only_from_the_daemon(keys: tuple[Path, Path]) -> None:
    good, _ = keys
    daemon_ep = tls_endpoint(free_port(socket.SOCK_STREAM))
    ground_ep = tls_endpoint(free_port(socket.SOCK_STREAM))
    got: list[bytes] = []

    async def main() -> None:
        bridge = ZenohBridge([daemon_ep], [], DET_KEY, STATUS_KEY, 16, security=daemon_security(good))
        bridge.open()
        try:
            await asyncio.to_thread(exchange, bridge)
        finally:
            bridge.close()

    def exchange(bridge: ZenohBridge) -> None:
        with open_session([ground_ep], [daemon_ep], security=ground_security(good)) as ground:
            sub = ground.declare_subscriber(STATUS_KEY, lambda s: got.append(s.payload.to_bytes()))
            assert linked_within(ground, 10.0)
            # the camera's valid certificate, put on the status key: at the daemon and straight at the ground
            for ep in (daemon_ep, ground_ep):
                with open_session(connect=[ep], security=hostile_security(good, "camera")) as liar:
                    assert linked_within(liar, 10.0)
                    pub = liar.declare_publisher(STATUS_KEY)
                    time.sleep(0.3)
                    for _ in range(5):
                        pub.put(b'{"forged": true}')
                    time.sleep(0.2)
                    pub.undeclare()
            deadline = time.monotonic() + 10.0
            while not got and time.monotonic() < deadline:
                bridge.publish_status(b'{"state": "search"}')
                time.sleep(0.05)
            time.sleep(0.2)
            sub.undeclare()

    asyncio.run(main())
    assert got and set(got) == {b'{"state": "search"}'}
