"""A mission test rig: a seeded world, a small mission file, the SITL stub in-process and the daemon CLI.

The SITL server runs in a thread of the test process; its ``sim.receive`` is wrapped so that
the vehicle's own simulated time of every accepted setpoint, and the time stamp the setpoint
carries, are recorded (the vehicle-side view of the setpoint stream). The daemon runs as
``python -m companion run`` in a subprocess. Where the machine allows it (root), both the
simulation thread and the daemon run at realtime priority, so that other load on a shared
machine does not starve them.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mission.outputs.status import MissionStatus, decode_status
from companion.net.zenoh_session import TlsFiles
from companion.worlds import WorldConfig, generate_world, save_world
from sitl_stub.config import SitlConfig
from sitl_stub.server import SitlServer
from tests.companion.mission.mission_helpers import CELL_M, SMALL_AREA
from tests.companion.mission.udp_relay import UdpRelay
from tests.companion.mission.udp_router import UdpRouter
from tests.conftest import free_port

SPEEDUP = 4.0  # measured: the whole rig holds 50 Hz with < 100 ms vehicle-time gaps on 2 loaded cores
WORLD_SEED = 9
DAEMON_WALL_TIMEOUT_S = 240.0


REALTIME_PRIORITY = 10


def request_realtime() -> None:
    """SCHED_RR for the calling thread when allowed (root / CAP_SYS_NICE), else nothing changes."""
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_RR | os.SCHED_RESET_ON_FORK, os.sched_param(REALTIME_PRIORITY))


class RealtimeSitlServer(SitlServer):
    """The SITL stub with its simulation thread at realtime priority when the machine allows it: the
    hardware double must not be the part that falls behind (a real autopilot has its own CPU)."""

    def run(self) -> None:
        request_realtime()
        super().run()


def _daemon_tls(keys: Path | None) -> dict[str, Any]:
    if keys is None:
        return {}
    names = {"ca_certificate": "ca.pem", "certificate": "daemon.pem", "private_key": "daemon-key.pem"}
    return {"tls": {k: str(keys / v) for k, v in names.items()}}


class MissionRig:
    """World + mission + SITL (+ the daemon when run_daemon is called); a context manager."""

    def __init__(
        self,
        folder: Path,
        *,
        speedup: float = SPEEDUP,
        budget_j: float = 18_000.0,
        mission: dict[str, Any] | None = None,
        sitl: dict[str, Any] | None = None,
        relay: bool = False,
        signing_key: bytes | None = None,
        keys: Path | None = None,
        gcs_port: int | None = None,
    ) -> None:
        """keys: a `companion keys init` folder: Zenoh is then mutual TLS + ACL (camera, daemon certs).
        gcs_port: a ground station's udpin port: the vehicle's one link then goes through a router
        (``UdpRouter``) to the daemon and that port, as with mavlink-router on a vehicle."""
        self.folder = folder
        self.signing_key = signing_key  # MAVLink 2 signing: the stub gets it, run_daemon passes its file
        self.key_path: Path | None = None
        if signing_key is not None:
            self.key_path = folder / "mavlink.key"
            self.key_path.write_text(signing_key.hex())
        self.mav_port = free_port(socket.SOCK_DGRAM)  # the daemon listens here
        self.relay = UdpRelay(self.mav_port) if relay else None
        self.router = UdpRouter((self.mav_port, gcs_port)) if gcs_port is not None else None
        vehicle_sends_to = self.relay.vehicle_port if self.relay is not None else self.mav_port
        if self.router is not None:
            vehicle_sends_to = self.router.vehicle_port
        self.zenoh_port = free_port(socket.SOCK_STREAM)
        self.zenoh_endpoint = f"{'tls' if keys else 'tcp'}/127.0.0.1:{self.zenoh_port}"
        cfg = WorldConfig(rows=12, cols=12, cell_m=CELL_M, origin_n_m=-5.0, origin_e_m=-5.0)
        self.world = generate_world(WORLD_SEED, cfg)
        save_world(self.world, folder / "world.npz")
        self.log_dir = folder / "run"
        data: dict[str, Any] = {
            "area": dict(SMALL_AREA),
            "altitude_m": 10.0,
            "prior": {"world": "world.npz"},
            "energy": {"budget_j": budget_j, "reserve_j": 3000.0},
            "zenoh": {"listen": [self.zenoh_endpoint], "status_rate_hz": 4.0, **_daemon_tls(keys)},
            "stream": {"realtime_priority": REALTIME_PRIORITY},
            "checkpoint_interval_s": 5.0,
            "log_dir": str(self.log_dir),
            **(mission or {}),
        }
        self.mission_path = folder / "mission.yaml"
        self.mission_path.write_text(yaml.safe_dump(data))
        self.config = SitlConfig(
            mavlink=f"udpout:127.0.0.1:{vehicle_sends_to}",
            speedup=speedup,
            seed=3,
            zenoh_connect=(self.zenoh_endpoint,),
            zenoh_tls=None if keys is None else TlsFiles(
                keys / "ca.pem", keys / "camera.pem", keys / "camera-key.pem"
            ),
            **(sitl or {}),
        )
        self.server: SitlServer = self._new_server()
        self.setpoint_arrivals_s: list[float] = []  # the vehicle's simulated time at each accepted setpoint
        self.setpoint_stamps_s: list[float] = []  # their time_boot_ms stamps (the daemon's vehicle clock), s
        self.last_stdout = ""
        self.proc: subprocess.Popen[str] | None = None

    def _new_server(self) -> SitlServer:
        server = RealtimeSitlServer(self.config, self.world, signing_key=self.signing_key)
        receive = server.sim.receive

        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True

        def recording(datagram: bytes) -> list[bytes]:
            before = server.sim.protocol.counters.setpoints_accepted
            out = receive(datagram)
            if server.sim.protocol.counters.setpoints_accepted > before:
                self.setpoint_arrivals_s.append(server.sim.t_s)
                for msg in parser.parse_buffer(datagram) or []:
                    if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                        self.setpoint_stamps_s.append(msg.time_boot_ms * 1e-3)
            return out

        server.sim.receive = recording  # type: ignore[method-assign]
        return server

    def __enter__(self) -> MissionRig:
        if self.relay is not None:
            self.relay.start()
        if self.router is not None:
            self.router.start()
        self.server.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.server.stop()
        if self.relay is not None:
            self.relay.stop()
        if self.router is not None:
            self.router.stop()

    def daemon_cmd(self, *extra: str) -> list[str]:
        return [
            sys.executable,
            "-m",
            "companion",
            "run",
            "--connection",
            f"udpin:127.0.0.1:{self.mav_port}",
            "--config",
            str(self.mission_path),
            *(["--signing-key", str(self.key_path)] if self.key_path is not None else []),
            *extra,
        ]

    def start_daemon(self, *extra: str) -> subprocess.Popen[str]:
        self.proc = subprocess.Popen(
            self.daemon_cmd(*extra), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        return self.proc

    def run_daemon(self, *extra: str) -> subprocess.CompletedProcess[str]:
        """Fly the mission to its end (generous wall timeout: the assertions are on vehicle time)."""
        proc = self.start_daemon(*extra)
        out, _ = proc.communicate(timeout=DAEMON_WALL_TIMEOUT_S)
        self.last_stdout = out
        return subprocess.CompletedProcess(proc.args, proc.returncode, out, "")


class StatusWatcher:
    """Follows the daemon's live status on Zenoh (a peer connected to the daemon's endpoint)."""

    def __init__(self, zenoh_port: int, vehicle_id: str = "uav1") -> None:
        from companion.net.zenoh_session import open_session

        self.latest: MissionStatus | None = None
        self.states: list[str] = []
        self._session = open_session(connect=[f"tcp/127.0.0.1:{zenoh_port}"])
        self._sub = self._session.declare_subscriber(f"uav/{vehicle_id}/mission/status", self._on)

    def _on(self, sample: Any) -> None:
        st = decode_status(sample.payload.to_bytes())
        self.latest = st
        if not self.states or self.states[-1] != st.state:
            self.states.append(st.state)

    def wait_for(
        self, predicate: Callable[[MissionStatus], bool], timeout_s: float, what: str
    ) -> MissionStatus:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.latest
            if st is not None and predicate(st):
                return st
            time.sleep(0.02)
        raise AssertionError(f"status never showed {what} within {timeout_s} s (states {self.states})")

    def close(self) -> None:
        self._sub.undeclare()
        self._session.close()
