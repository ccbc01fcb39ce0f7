"""SITL speedup benchmark: the highest --speedup K the stub holds while flying a search.

For each K the stub runs as its own process (``python -m sitl_stub``) with the full load of
a mission, as the daemon gives it: a ground station (this process) on a real UDP socket that
uploads the search area as a geofence polygon (FENCE_VERTICES vertices, checked by the stub
25x per vehicle second), drains all telemetry and streams offboard setpoints at
--setpoint-hz of *vehicle* time (50 Hz, the daemon's rate, paced on a clock fitted to the
vehicle's stamps as the daemon's is), and the camera over a world file publishing
detections on a Zenoh session with a live subscriber. After arming and climbing to 10 m in
offboard, the achieved speedup (vehicle seconds from LOCAL_POSITION_NED.time_boot_ms per
wall second, at the client) is measured over several windows. K is *held* when the median
window is at least 98 % of K; the stub's clock slips (pauses of simulated time instead of
catch-up bursts longer than its --max-catchup-s, from its status lines) are reported too, with
the load delivered (setpoints sent and telemetry drained per vehicle second: the client keeps
up) and the stub's CPU seconds per vehicle second (from /proc: 1 / that is the speedup a free
core would hold, a figure less at the mercy of other load on the machine).
``--setpoint-hz 20 --no-fence`` is the load this benchmark flew before issue #23 (its
"20x held" figure), for comparison.

Baseline (same run): the same loop at K = 1 (real time). Also reported: the free-running
physics loop without sockets (``Simulation.step``), the ceiling of any K.

    .venv/bin/python -m benchmarks.sitl [--speedups 1,10,20,40,60,80] [--window-s 2] [--windows 3]
                                        [--setpoint-hz 50] [--no-fence]
                                        [--max-catchup-s S] [--json out.json]
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import re
import select
import signal
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from benchmarks._common import Timing, report, time_call
from companion.mavlink.clock import VehicleClock
from companion.net.zenoh_session import open_session, wait_for_peers
from companion.worlds import generate_world, save_world
from sitl_stub.config import SitlConfig
from sitl_stub.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]

SETPOINT_HZ_SIM = 50.0  # the daemon's offboard rate (20 before issue #23)
HOLD_FRACTION = 0.98
LPN_ID = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED.to_bytes(3, "little")
# the replies of the mission protocol that the fence upload waits for
MISSION_IDS = {
    i.to_bytes(3, "little")
    for i in (
        mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
        mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST,
        mavlink2.MAVLINK_MSG_ID_MISSION_ACK,
    )
}
LEAD_S = 0.05  # vehicle s the setpoint clock may run ahead of the last LOCAL_POSITION_NED stamp
FENCE_VERTICES = 64  # the search area as an inclusion polygon, radius FENCE_RADIUS_M around home
FENCE_RADIUS_M = 150.0


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class GroundStation(threading.Thread):
    """Drains telemetry (noting vehicle time) and streams setpoints at setpoint_hz of vehicle time.

    Paced on vehicle time as the daemon paces its stream: a :class:`VehicleClock` fitted to the
    LOCAL_POSITION_NED stamps (the speedup the stub achieves, not the one it was asked for)
    gives the slots (never more than LEAD_S past the last stamp), one setpoint per
    1 / setpoint_hz vehicle seconds, and the thread sleeps
    in ``select`` until the next slot or datagram. Slots missed while this process was
    descheduled are sent at once (after a stall of over a vehicle second it starts afresh), so
    the stub gets setpoint_hz per vehicle second. A client sending at setpoint_hz * K of wall
    time instead loads a stub that falls behind K with more setpoints per vehicle second
    than the mission sends.
    """

    def __init__(self, port: int, speedup: float, setpoint_hz: float = SETPOINT_HZ_SIM) -> None:
        super().__init__(daemon=True)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.mission_replies: queue.Queue[object] = queue.Queue()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.period_s = 1.0 / setpoint_hz  # vehicle seconds
        self.clock = VehicleClock(prior_rate=speedup)
        self.vehicle: tuple[str, int] | None = None
        self.received = 0  # MAVLink frames (several may share a datagram)
        self.setpoints_sent = 0
        self.vehicle_time_s = 0.0  # from LOCAL_POSITION_NED.time_boot_ms, read off the raw frame
        self.stop = threading.Event()
        self.stream = threading.Event()

    def frame(self, msg: object) -> bytes:
        buf = bytes(msg.pack(self.mav))  # type: ignore[attr-defined]
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, frame: bytes) -> None:
        if self.vehicle is not None:
            self.sock.sendto(frame, self.vehicle)

    def _receive(self, timeout_s: float) -> None:
        """Every datagram waiting, after waiting up to timeout_s for the first."""
        if not select.select([self.sock], [], [], timeout_s)[0]:
            return
        for _ in range(256):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            self.vehicle = addr
            self._frames(data)

    def _frames(self, data: bytes) -> None:
        """Count the MAVLink 2 frames of a datagram (the stub batches them), reading the time of
        LOCAL_POSITION_NED off the raw frame and handing mission replies to the upload."""
        i, n = 0, len(data)
        while i + 12 <= n and data[i] == 0xFD:
            plen = data[i + 1]
            end = i + 12 + plen + (13 if data[i + 2] & 1 else 0)  # + the signature when signed
            self.received += 1
            msg_id = data[i + 7 : i + 10]
            if msg_id == LPN_ID:
                payload = data[i + 10 : i + 10 + plen] + bytes(4)  # MAVLink 2 strips trailing zeros
                self.vehicle_time_s = struct.unpack_from("<I", payload)[0] / 1000.0
                self.clock.observe(self.vehicle_time_s, time.monotonic())
            elif msg_id in MISSION_IDS:
                for msg in self.parser.parse_buffer(data[i:end]) or []:
                    self.mission_replies.put(msg)
            i = end

    def run(self) -> None:
        setpoint = self.frame(
            mavlink2.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 0x0DF8, 15.0, 15.0, -10.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        next_s: float | None = None  # vehicle time of the next setpoint slot
        while not self.stop.is_set():
            wait_s = 0.005
            if self.stream.is_set():
                # never more than LEAD_S ahead of the last stamp: a stub that stalls (a slip, or
                # descheduled) is not sent a burst ahead of its time that then leaves a gap
                now_s = min(self.clock.now_s(time.monotonic()), self.vehicle_time_s + LEAD_S)
                if next_s is None or now_s - next_s > 1.0:
                    next_s = now_s
                if now_s >= next_s:
                    self.send(setpoint)
                    self.setpoints_sent += 1
                    next_s += self.period_s
                    continue
                wait_s = min((next_s - now_s) / self.clock.rate, wait_s)
            self._receive(wait_s)
        self.sock.close()


class StatusReader(threading.Thread):
    """Keeps the last status line the SITL process prints on stderr."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        super().__init__(daemon=True)
        self.proc, self.last = proc, ""

    def run(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            if line.startswith("sitl_stub: t="):
                self.last = line.strip()

    def slips(self) -> int:
        m = re.search(r"slips=(\d+)", self.last)
        return int(m.group(1)) if m else -1

    def mode(self) -> str:
        m = re.search(r"mode=(\S+)", self.last)
        return m.group(1) if m else "?"


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far, from /proc (NaN where there is none)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _wait_vehicle_time(gcs: GroundStation, t_s: float, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while gcs.vehicle_time_s < t_s and time.monotonic() < deadline:
        time.sleep(0.01)


def _command(gcs: GroundStation, command: int, *params: float) -> None:
    p = [*params, *([0.0] * (7 - len(params)))]
    gcs.send(gcs.frame(mavlink2.MAVLink_command_long_message(1, 1, command, 0, *p)))


def _fence_items(home: tuple[float, float, float]) -> list[object]:
    """MISSION_ITEM_INTs of an inclusion polygon of FENCE_VERTICES around home (mission_type 1)."""
    lat0, lon0, _ = home
    m_per_deg_lat = 111_320.0
    m_per_deg_lon = m_per_deg_lat * math.cos(math.radians(lat0))
    items: list[object] = []
    for i in range(FENCE_VERTICES):
        a = 2 * math.pi * i / FENCE_VERTICES
        lat = lat0 + FENCE_RADIUS_M * math.cos(a) / m_per_deg_lat
        lon = lon0 + FENCE_RADIUS_M * math.sin(a) / m_per_deg_lon
        items.append(
            mavlink2.MAVLink_mission_item_int_message(
                1, 1, i, mavlink2.MAV_FRAME_GLOBAL, 5001, 0, 0, float(FENCE_VERTICES), 0, 0, 0,
                round(lat * 1e7), round(lon * 1e7), 0.0, 1,
            )
        )
    return items


def _upload_fence(gcs: GroundStation, timeout_s: float = 15.0) -> None:
    """The mission protocol's upload of the fence polygon; RuntimeError unless it is accepted."""
    items = _fence_items(SitlConfig().home)
    deadline = time.monotonic() + timeout_s
    while gcs.vehicle is None and time.monotonic() < deadline:
        time.sleep(0.01)
    gcs.send(gcs.frame(mavlink2.MAVLink_mission_count_message(1, 1, len(items), 1)))
    while time.monotonic() < deadline:
        try:
            msg: object = gcs.mission_replies.get(timeout=0.5)
        except queue.Empty:
            continue
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "MISSION_ACK":
            if msg.type != 0:  # type: ignore[attr-defined]
                raise RuntimeError(f"fence upload refused: MISSION_ACK type {msg.type}")  # type: ignore[attr-defined]
            return
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and 0 <= msg.seq < len(items):  # type: ignore[attr-defined]
            gcs.send(gcs.frame(items[msg.seq]))  # type: ignore[attr-defined]
    raise RuntimeError(f"fence upload: no MISSION_ACK within {timeout_s:g} s")


def _launch(
    gcs_port: int, speedup: float, world_file: Path, endpoint: str, extra: list[str]
) -> subprocess.Popen[str]:
    argv = [
        *extra,
        "--mavlink",
        f"udpout:127.0.0.1:{gcs_port}",
        "--speedup",
        f"{speedup:g}",
        "--world",
        str(world_file),
        "--zenoh-listen",
        endpoint,
        "--status-interval-s",
        "0.25",
    ]
    return subprocess.Popen(
        [sys.executable, "-m", "sitl_stub", *argv], stderr=subprocess.PIPE, text=True, cwd=ROOT
    )


def _fly_and_time(
    gcs: GroundStation, reader: StatusReader, window_s: float, windows: int, fence: bool
) -> tuple[list[float], float, str, tuple[float, float, float]]:
    """Upload the fence, arm, climb to 10 m, go offboard; (achieved speedup per window, slips,
    mode, (setpoints sent, telemetry messages received, the stub's CPU seconds) per vehicle
    second over the windows)."""
    _wait_vehicle_time(gcs, 0.5, 15.0)
    if fence:
        _upload_fence(gcs)
    _command(gcs, 400, 1)
    _command(gcs, 22, *([math.nan] * 6), 498.0)  # 10 m above home (488 m AMSL)
    _wait_vehicle_time(gcs, gcs.vehicle_time_s + 9.0, 60.0)
    gcs.stream.set()
    time.sleep(0.2)
    _command(gcs, 176, 1, 6)  # OFFBOARD
    time.sleep(0.5)
    slips0, achieved = reader.slips(), []
    v0, sent0, received0 = gcs.vehicle_time_s, gcs.setpoints_sent, gcs.received
    cpu0 = _cpu_s(reader.proc.pid)
    for _ in range(windows):
        t0, w0 = gcs.vehicle_time_s, time.monotonic()
        time.sleep(window_s)
        achieved.append((gcs.vehicle_time_s - t0) / (time.monotonic() - w0))
    flown_s = max(gcs.vehicle_time_s - v0, 1e-9)
    load = (
        (gcs.setpoints_sent - sent0) / flown_s,
        (gcs.received - received0) / flown_s,
        (_cpu_s(reader.proc.pid) - cpu0) / flown_s,
    )
    return achieved, float(reader.slips() - slips0), reader.mode(), load


def measure(
    speedup: float,
    window_s: float,
    windows: int,
    world_file: Path,
    extra: list[str],
    setpoint_hz: float = SETPOINT_HZ_SIM,
    fence: bool = True,
) -> dict[str, Any]:
    """Fly a camera mission at speedup K against a SITL process; median achieved speedup, slips."""
    gcs_port, zenoh_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    gcs = GroundStation(gcs_port, speedup, setpoint_hz)
    gcs.start()
    proc = _launch(gcs_port, speedup, world_file, endpoint, extra)
    reader = StatusReader(proc)
    reader.start()
    frames = [0]
    try:
        with open_session(connect=[endpoint]) as sub_session:
            wait_for_peers(sub_session, 1, 15.0)
            count = lambda _s: frames.__setitem__(0, frames[0] + 1)  # noqa: E731
            sub = sub_session.declare_subscriber("uav/*/detections", count)
            per_window, slips, mode, (setpoint_rate, telemetry_rate, cpu_per_s) = _fly_and_time(
                gcs, reader, window_s, windows, fence
            )
            sub.undeclare()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
        gcs.stop.set()
        gcs.join(2.0)
    achieved = statistics.median(per_window)
    held = achieved >= HOLD_FRACTION * speedup
    return {
        "windows": per_window,
        "speedup": speedup,
        "achieved": achieved,
        "worst_window": min(per_window),
        "slips": slips,
        "held": float(held),
        "offboard": float(mode == "OFFBOARD"),
        "detections": float(frames[0]),
        "telemetry_received": float(gcs.received),
        "setpoints_per_vehicle_s": setpoint_rate,
        "telemetry_per_vehicle_s": telemetry_rate,
        "stub_cpu_s_per_vehicle_s": cpu_per_s,
    }


def free_running() -> Timing:
    """Wall time of one simulated second of Simulation.step() with the camera, no sockets."""
    sim = Simulation(SitlConfig(), world=generate_world(0))
    steps = round(1.0 / sim.config.physics_dt_s)
    return time_call(
        "Simulation.step x 1 simulated s",
        lambda: [sim.step() for _ in range(steps)],
        min_time_s=1.0,
        repeats=3,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--speedups", default="1,10,20,40,60,80", help="comma-separated K values (1 is the baseline)"
    )
    ap.add_argument("--window-s", type=float, default=2.0, help="wall seconds of one measurement window")
    ap.add_argument("--windows", type=int, default=3, help="windows per K (the median decides)")
    ap.add_argument("--json", type=Path, help="write the report rows here")
    ap.add_argument(
        "--setpoint-hz", type=float, default=SETPOINT_HZ_SIM, help="offboard setpoints per vehicle second"
    )
    ap.add_argument("--no-fence", action="store_true", help="fly without the geofence polygon")
    ap.add_argument("--max-catchup-s", type=float, help="passed to the stub (default: the stub's)")
    args = ap.parse_args()
    ks = sorted({float(k) for k in args.speedups.split(",")} | {1.0})
    with tempfile.TemporaryDirectory() as tmp:
        world_file = save_world(generate_world(0), Path(tmp) / "bench.world")
        extra = [] if args.max_catchup_s is None else ["--max-catchup-s", str(args.max_catchup_s)]
        results = [
            measure(k, args.window_s, args.windows, world_file, extra, args.setpoint_hz, not args.no_fence)
            for k in ks
        ]
    base = results[0]
    baseline = Timing("K=1 (real time)", 1, 1.0 / base["achieved"], 1.0 / base["achieved"])
    rows = []
    for r in results:
        print(
            f"K={r['speedup']:g}: achieved x{r['achieved']:.2f} (worst window x{r['worst_window']:.2f}), "
            f"slips {r['slips']:.0f}, "
            f"held={'yes' if r['held'] else 'NO'}, offboard={'yes' if r['offboard'] else 'no'}, "
            f"detections {r['detections']:.0f}, telemetry msgs {r['telemetry_received']:.0f}; "
            f"per vehicle s: {r['setpoints_per_vehicle_s']:.1f} setpoints sent, "
            f"{r['telemetry_per_vehicle_s']:.0f} telemetry msgs drained, "
            f"stub CPU {1e3 * r['stub_cpu_s_per_vehicle_s']:.1f} ms "
            f"(x{1.0 / max(r['stub_cpu_s_per_vehicle_s'], 1e-9):.0f} on a free core); "
            f"windows x{', x'.join(f'{w:.1f}' for w in r['windows'])}"
        )
        cand = Timing(f"K={r['speedup']:g}", 1, 1.0 / r["achieved"], 1.0 / r["achieved"])
        rows.append((f"sim s per wall s, K={r['speedup']:g}", cand, baseline, 1.0))
    loop = free_running()
    rows.append(("free-running loop (no I/O) vs real time", loop, baseline, 1.0))
    report(rows, args.json)
    print(
        f"load: setpoints {args.setpoint_hz:g} Hz of vehicle time, "
        f"geofence {'off' if args.no_fence else f'{FENCE_VERTICES}-vertex polygon'}, camera over Zenoh"
    )
    held = [r["speedup"] for r in results if r["held"]]
    print(f"highest speedup held: K = {max(held):g}" if held else "no speedup held")
    print(f"machine load (1-min average) at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(
        f"free-running ceiling: x{1.0 / loop.median_s:.1f} (physics {1.0 / SitlConfig().physics_dt_s:g} Hz)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
