"""MAVProxy (a real ground station, driven through its command line) lists, uploads and clears
missions and fences on both flavours.

MAVProxy is not a dependency (it pulls opencv and vtk). The test runs where it can be
imported: installed in the venv, or pointed at with MAVPROXY_SITE, a folder holding it
(``pip install --no-deps --target DIR MAVProxy pyserial pynmeagps defusedxml`` is enough
for these headless modules). Elsewhere it is skipped, saying so.
"""

from __future__ import annotations

import importlib.util
import os
import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from companion.core.frames import ned_to_geodetic
from sitl_stub.config import DEFAULT_HOME, SitlConfig
from sitl_stub.server import SitlServer
from tests.conftest import free_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]
SITE = os.environ.get("MAVPROXY_SITE", "")


def _available() -> bool:
    if SITE:
        return (Path(SITE) / "MAVProxy" / "mavproxy.py").is_file()
    return importlib.util.find_spec("MAVProxy") is not None


class MavProxy:
    """mavproxy.py as a subprocess: commands on stdin, output lines read by a thread."""

    def __init__(self, port: int, state_dir: Path) -> None:
        env = dict(os.environ, MAVLINK20="1")
        if SITE:
            env["PYTHONPATH"] = os.pathsep.join(p for p in (SITE, env.get("PYTHONPATH", "")) if p)
        self.proc = subprocess.Popen(
            [
                sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
                "--default-modules=wp,fence,param,cmdlong,mode", f"--state-basedir={state_dir}",
            ],
            env=env, cwd=state_dir, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def expect(self, pattern: str, timeout_s: float = 20.0) -> re.Match[str]:
        """The first new output line matching pattern (AssertionError with the output otherwise)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if m := re.search(pattern, line):
                return m
        raise AssertionError(f"MAVProxy never printed {pattern!r}; output:\n" + "\n".join(self.seen[-40:]))

    def run(self, command: str, pattern: str) -> re.Match[str]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return self.expect(pattern)

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(2)
        except subprocess.TimeoutExpired:  # MAVProxy's own threads can outlive SIGTERM
            self.proc.kill()
            self.proc.wait(5)


def wpl(path: Path, rows: list[tuple[int, int, float, float, float, float]]) -> Path:
    """A QGC WPL 110 file; rows: (frame, command, param1, north m, east m, alt m)."""
    lines = ["QGC WPL 110"]
    for i, (frame, cmd, p1, n, e, alt) in enumerate(rows):
        lat, lon, _ = ned_to_geodetic(n, e, 0.0, *DEFAULT_HOME)
        lines.append(f"{i}\t{int(i == 0)}\t{frame}\t{cmd}\t{p1}\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{alt}\t1")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(params=["ardupilot", "px4"])
def mavproxy(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[MavProxy, SitlServer]]:
    if not _available():
        pytest.skip("MAVProxy is not importable (set MAVPROXY_SITE to a folder holding it)")
    port = free_port()
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{port}", autopilot=request.param)).start()
    mp = MavProxy(port, tmp_path)
    try:
        mp.expect(r"Received \d+ parameters", 40.0)
        yield mp, server
    finally:
        mp.close()
        server.stop()
    assert server.error is None


def test_mavproxy_wp_and_fence(mavproxy: tuple[MavProxy, SitlServer], tmp_path: Path) -> None:
    mp, server = mavproxy
    ardupilot = server.config.autopilot == "ardupilot"
    mission = wpl(tmp_path / "wp.txt", [(0, 16, 0, 0, 0, 488), (3, 16, 0, 30, 0, 20), (3, 16, 0, 30, 30, 25)])
    mp.run(f"wp load {mission}", r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
    assert len(server.sim.protocol.mission.lists[0]) == 3
    mp.run("wp list", r"Saved 3 waypoints")
    mp.run("wp clear", r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
    mp.run("wp list", rf"Requesting {1 if ardupilot else 0} waypoints")  # ArduPilot keeps home as item 0

    square = [(-40.0, -40.0), (-40.0, 40.0), (40.0, 40.0), (40.0, -40.0)]
    rows = [(0, 5001, 4.0, n, e, 0.0) for n, e in square] + [(0, 5004, 5.0, 10.0, 10.0, 0.0)]
    mp.run(f"fence load {wpl(tmp_path / 'fence.txt', rows)}", r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED")
    fence = server.sim.autopilot.fence
    assert len(fence.polygons) == 1 and [c.inclusion for c in fence.circles] == [False]
    mp.run("fence list", r"Requesting 5 fence items")
    mp.run("fence disable", r"DO_FENCE_ENABLE: ACCEPTED")
    assert not server.sim.autopilot.config.fence_enabled
    mp.run("fence enable", r"DO_FENCE_ENABLE: ACCEPTED")
    assert server.sim.autopilot.config.fence_enabled
    mp.run("fence clear", r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED")
    assert server.sim.autopilot.fence.empty
    counters = server.sim.protocol.mission.counters
    assert counters.uploads_rejected == 0 and counters.uploads_timed_out == 0
    assert not any("fence breach" in line for line in mp.seen)  # SYS_STATUS's geofence bit is healthy
