"""Issue 21, finding 1 rerun the way it was found: a whole mission (SITL stub + camera + the
``companion run`` daemon, real UDP and Zenoh on loopback) flown with the demo's mutual TLS +
ACL, while hostile peers flood the detections key once the search starts: a plaintext peer, a
certificate from another CA, and the network's own ground-station certificate (which may watch
the status, so it knows when the search is on), each publishing forged strong detections as
camera "evil" and spoofing the real camera id "down0". 0 forged frames may be fused."""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.core.detections import decode, encode
from companion.mission.core.detections_intake import read_record
from companion.mission.outputs.status import decode_status
from companion.net.keys import init_keys
from companion.net.zenoh_session import open_session
from tests.companion.mission.mission_helpers import SMALL_GRID, frame
from tests.companion.mission.secure_zenoh import hostile_security, linked_within
from tests.companion.mission.sitl_fixtures import MissionRig

pytestmark = [pytest.mark.integration, pytest.mark.slow]
FORGED_SEQ = 1_000_000
FLOOD_S = 4.0  # wall seconds of flooding per hostile peer, all three at once


def _forged(rng: np.random.Generator, k: int, t_s: float, camera_id: str) -> bytes:
    cell = rng.integers(1, 11, size=2)
    pose = tuple(float(v) for v in SMALL_GRID.center_of(cell))
    msg = frame(t_s=t_s, seq=FORGED_SEQ + k, pose_ne_m=pose, z=1, u=0.01)  # type: ignore[arg-type]
    return encode(dataclasses.replace(msg, camera_id=camera_id))


def _flood(name: str, opener: Callable[[], Any], rig: MissionRig, go: threading.Event,
           out: dict[str, dict[str, Any]]) -> None:
    rng = np.random.default_rng(len(name))
    with opener() as s:
        pub = s.declare_publisher("uav/uav1/detections")
        go.wait(120)
        linked = linked_within(s, 3.0)  # the daemon has been up for a while: Zenoh's retries have linked
        sent, k, end = 0, 0, time.monotonic() + FLOOD_S
        while time.monotonic() < end:
            t = rig.server.sim.t_s  # the vehicle's time now: fresh frames, only identity can stop them
            for cid in ("evil", "down0"):
                pub.put(_forged(rng, k, t, cid))
                sent += 1
            k += 1
            time.sleep(0.001)
        pub.undeclare()
    out[name] = {"linked": linked, "sent": sent}


def test_forged_detections_during_a_secured_mission_fuse_nothing(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    init_keys(keys, "uav1")
    rogue = tmp_path / "rogue"
    init_keys(rogue, "uav1")
    with MissionRig(tmp_path, speedup=2.0, keys=keys) as rig:
        ep = rig.zenoh_endpoint
        go, results = threading.Event(), {}  # type: ignore[var-annotated]
        openers: dict[str, Callable[[], Any]] = {
            "plaintext": lambda: open_session(connect=[ep.replace("tls/", "tcp/")]),
            "other_ca": lambda: open_session(connect=[ep], security=hostile_security(rogue, "camera")),
            "ground_certificate": lambda: open_session(
                connect=[ep], security=hostile_security(keys, "ground")
            ),
        }
        threads = [threading.Thread(target=_flood, args=(n, o, rig, go, results), daemon=True)
                   for n, o in openers.items()]
        states: list[str] = []

        def watch() -> None:  # the stolen ground-station certificate may watch the status
            with open_session(connect=[ep], security=hostile_security(keys, "ground")) as gs:
                def on_status(sample: Any) -> None:
                    states.append(decode_status(sample.payload.to_bytes()).state)

                sub = gs.declare_subscriber("uav/uav1/mission/status", on_status)
                deadline = time.monotonic() + 120
                while "searching" not in states and time.monotonic() < deadline:
                    time.sleep(0.05)
                go.set()
                sub.undeclare()

        for t in [*threads, threading.Thread(target=watch, daemon=True)]:
            t.start()
        proc = rig.run_daemon()
        for t in threads:
            t.join(30)
        published = rig.server.publisher.published if rig.server.publisher else -1
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert "searching" in states  # the attack ran during the search
    assert {n: r["linked"] for n, r in results.items()} == {
        "plaintext": False, "other_ca": False, "ground_certificate": True
    }
    sent = sum(r["sent"] for r in results.values())
    assert sent > 1000
    report = json.loads((rig.log_dir / "report.json").read_text())
    det = report["detections"]
    fused = [decode(p) for p in read_record(rig.log_dir / "detections.rec")]
    assert [m for m in fused if m.seq >= FORGED_SEQ or m.camera_id != "down0"] == []  # 0 forged frames fused
    assert len(fused) == det["fused"] > 10
    assert det["rejected"]["wrong_camera"] == 0  # not even the "evil" ones reached the intake
    assert det["bridge_received"] <= published  # everything the daemon got, the camera sent
    assert report["outcome"] in ("returned_on_reserve", "completed") and report["vehicle"]["landed"] is True
    print(f"forged frames sent {sent} ({results}), fused 0; camera frames fused {len(fused)}, "
          f"daemon received {det['bridge_received']} of the camera's {published}")
