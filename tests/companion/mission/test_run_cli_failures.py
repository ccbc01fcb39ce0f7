"""``companion run``'s connection failures (issue 21, finding 8), the real CLI in a subprocess: one
line on stderr naming the URL and the cause, exit status 2, no traceback, no unretrieved task."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.companion.mission.mission_helpers import write_mission
from tests.conftest import free_port

pytestmark = pytest.mark.integration


def _run(mission: Path, url: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "companion", "run", "--connection", url, "--config",
                           str(mission)], capture_output=True, text=True, timeout=120)


def _mission(folder: Path, isolate: bool = False) -> Path:
    return write_mission(folder, zenoh={"listen": [f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]},
                         timeouts={"discovery_s": 1.0}, planner={"name": "greedy", "isolate": isolate})


def _one_line(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("companion run: error: ") and all(n in lines[0] for n in needles), lines[0]
    assert "Traceback" not in proc.stdout + proc.stderr


def test_tcp_refused_with_the_planner_process_starting(tmp_path: Path) -> None:
    url = f"tcp:127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    _one_line(_run(_mission(tmp_path, isolate=True), url), url, "Connection refused")


def test_udp_port_in_use(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        url = f"udpin:127.0.0.1:{taken.getsockname()[1]}"
        _one_line(_run(_mission(tmp_path), url), url, "Address already in use")


def test_missing_serial_device(tmp_path: Path) -> None:
    url = str(tmp_path / "ttyUSB9") + ",57600"
    _one_line(_run(_mission(tmp_path), url), url, "No such file or directory")


def test_discovery_timeout(tmp_path: Path) -> None:
    url = f"udpin:127.0.0.1:{free_port()}"
    _one_line(_run(_mission(tmp_path), url), url, "no autopilot HEARTBEAT", "within 1 s")


def test_bad_url(tmp_path: Path) -> None:
    _one_line(_run(_mission(tmp_path), "udpin:127.0.0.1:70000"), "udpin:127.0.0.1:70000", "outside 1..65535")
