"""``companion watch``: the one-line view (pure), and the command against a real publisher on loopback with
the demo's kind of keys (mutual TLS, the daemon's ACL lets the ground-station certificate read the status)."""

from __future__ import annotations

import io
import queue
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from companion.cli.watch import status_line, watch
from companion.mission.outputs.status import MissionStatus
from companion.net.keys import init_keys
from companion.net.zenoh_session import open_session
from tests.companion.mission.secure_zenoh import daemon_security
from tests.conftest import free_port

ST = MissionStatus(
    "uav1", 12.0, "searching", None, (1.0, 2.0, -10.0), 88.0, "up", 1500.0, 8500.0, 3, 1, 5.5,
    {"fused": 4, "gated": 1, "rejected": 0, "dropped": 0}, reserve_margin_j=5500.0, found_ever=2,
)
FINAL = replace(ST, state="done", outcome="completed", final=True, reason="search over", t_vehicle_s=99.0)


def test_status_line_names_the_figures() -> None:
    line = status_line(ST)
    for part in ("searching", "targets 1 (found ever 2)", "spent 1500 J", "left 8500 J",
                 "reserve margin 5500 J", "decisions 3", "battery 88 %", "link up"):
        assert part in line, (part, line)
    assert "outcome completed (search over)" in status_line(FINAL)
    assert "pos (0, 0, 0 up) m" in status_line(replace(ST, position_ned_m=(-0.3, -0.2, 0.1)))  # no "-0"


def test_watch_skips_bad_messages_and_ends_on_final() -> None:
    inbox: queue.Queue[bytes] = queue.Queue()
    for p in (ST.encode(), b"\xff not json", b'{"schema": "uav-active-search/mission-status", "version": 2}',
              replace(ST, decisions=4).encode(), FINAL.encode(), ST.encode()):
        inbox.put(p)
    out, err = io.StringIO(), io.StringIO()
    assert watch(inbox, out, err, timeout_s=1.0) == 0
    lines = out.getvalue().splitlines()
    assert len(lines) == 3 and "decisions 4" in lines[1] and "outcome completed" in lines[2]
    assert err.getvalue().count("skipped a message") == 2 and len(err.getvalue().splitlines()) == 2
    assert inbox.qsize() == 1  # nothing read past the final message


def test_watch_gives_up_after_silence() -> None:
    err = io.StringIO()
    assert watch(queue.Queue(), io.StringIO(), err, timeout_s=0.05) == 1
    assert "no status for 0.05 s" in err.getvalue()


def test_watch_command_over_mutual_tls(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    init_keys(keys, "uav1")
    port = free_port(socket.SOCK_STREAM)
    endpoint = f"tls/127.0.0.1:{port}"
    daemon = open_session(listen=[endpoint], security=daemon_security(keys))
    proc = subprocess.Popen(
        [sys.executable, "-m", "companion", "watch", "--vehicle-id", "uav1", "--connect", endpoint,
         "--tls", str(keys), "--timeout-s", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        pub = daemon.declare_publisher("uav/uav1/mission/status")
        deadline = time.monotonic() + 60
        k = 0
        while proc.poll() is None and time.monotonic() < deadline:
            k += 1
            pub.put(replace(ST, decisions=k).encode())
            if k >= 40:  # the watcher has had time to connect: end the mission
                pub.put(FINAL.encode())
            time.sleep(0.1)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        daemon.close()
    assert proc.returncode == 0, err
    lines = out.splitlines()
    assert lines and "outcome completed (search over)" in lines[-1], out
    assert any("searching" in line and "reserve margin 5500 J" in line for line in lines[:-1]), out
    assert "mutual TLS as the ground station" in err


def test_watch_refuses_tls_with_plain_endpoint(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    init_keys(keys, "uav1")
    proc = subprocess.run(
        [sys.executable, "-m", "companion", "watch", "--connect", "tcp/127.0.0.1:7447", "--tls", str(keys)],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2 and "--tls needs tls/ endpoints" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
