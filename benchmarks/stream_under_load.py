"""Setpoint stream deadline under a hostile flood: the largest gap between setpoints, in vehicle time.

    .venv/bin/python -m benchmarks.stream_under_load [--seconds 20] [--rate 2500] [--speedup 1] [--json F]

Setup per phase: the SITL stub in this process (its simulation thread at realtime priority where
the machine allows it: the autopilot has its own CPU) records the simulated time at which every
setpoint it accepts arrives; the daemon's own link and stream task (``MavlinkLink`` on
``udpin`` + ``companion.mission.flight.stream_task``, 50 Hz) run in a child process exactly as in
``companion run``; a second child floods the daemon's port from its own socket at ``--rate``
datagrams/s (random bytes, bad-CRC frames, and frames claiming to be the vehicle: system 1
component 1 heartbeats of another autopilot, SYSTEM_TIME going back). The flood starts once the
stream runs.

Phases (same run): the baseline without a flood, unsigned; the flood, unsigned; the flood with
MAVLink 2 signing on (a fresh key for the stub and the daemon). Reported per phase: setpoints the
vehicle accepted, the largest gap between two of them in vehicle time (the figure PX4's 1 s
offboard-loss timeout acts on; the goal is <= 100 ms), its p99, the daemon's own largest gap, the
flood's achieved rate, what the daemon counted as foreign_address (dropped unread), and the
longest freeze of the machine itself over the phase (a realtime-priority probe process sleeping
2 ms at a time: on a shared virtual machine every process can stand still for tens of ms,
flood or not).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REALTIME_PRIORITY = 10


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ---------------------------------------------------------------------- children
async def _daemon(port: int, seconds: float, key: str | None) -> dict[str, Any]:
    from benchmarks.stream import _streamer
    from companion.mavlink.link import MavlinkLink
    from companion.mission.flight.stream_task import stream_setpoints
    from companion.mission.flight.streamer import GapStats

    sys.setswitchinterval(0.001)  # as the daemon does
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}", signing_key_path=Path(key) if key else None)
    try:
        await link.wait_vehicle(30.0)
        await link.sleep_vehicle(1.0)
        gaps = GapStats()
        task = asyncio.ensure_future(stream_setpoints(link, _streamer(link.vehicle_time_s(), seconds * 10),
                                                      gaps, 50.0))
        await asyncio.sleep(seconds)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return {**gaps.summary(), "link": link.counters.as_dict()}
    finally:
        await link.close()


def _flood(port: int, rate: float, seconds: float) -> dict[str, Any]:
    from companion.mavlink.codec import MavlinkCodec, mavlink2
    from companion.mavlink.values import LinkCounters

    rng = random.Random(5)
    spoof = MavlinkCodec(1, 1, LinkCounters())
    frames = [spoof.encode(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 3197958169, 4, 3)),
              spoof.encode(mavlink2.MAVLink_system_time_message(0, 1000))]
    bad_crc = bytearray(spoof.encode(mavlink2.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0)))
    bad_crc[-1] ^= 0xFF
    frames.append(bytes(bad_crc))
    frames += [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 120))) for _ in range(61)]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    dest = ("127.0.0.1", port)
    sent, t0 = 0, time.monotonic()
    while (now := time.monotonic()) - t0 < seconds:
        due = int((now - t0) * rate)
        while sent < due:
            with contextlib.suppress(OSError):
                sock.sendto(frames[sent % len(frames)], dest)
            sent += 1
        time.sleep(0.001)
    sock.close()
    return {"sent": sent, "rate_per_s": sent / (time.monotonic() - t0)}


def _probe(seconds: float) -> dict[str, Any]:
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(REALTIME_PRIORITY))
    worst, t0 = 0.0, time.perf_counter()
    last = t0
    while last - t0 < seconds:
        time.sleep(0.002)
        now = time.perf_counter()
        worst = max(worst, now - last - 0.002)
        last = now
    return {"worst_freeze_s": worst}


def _child(argv: list[str]) -> int:
    kind, port, seconds = argv[0], int(argv[1]), float(argv[2])
    if kind == "probe":
        out = _probe(seconds)
    elif kind == "daemon":
        out = asyncio.run(_daemon(port, seconds, argv[3] if len(argv) > 3 else None))
    else:
        out = _flood(port, float(argv[3]), seconds)
    print(json.dumps(out))
    return 0


# ---------------------------------------------------------------------- a phase
def _realtime_server(base: Any) -> Any:
    """The stub's server class with its simulation thread at realtime priority where allowed."""

    class RealtimeServer(base):
        def run(self, *args: Any, **kwargs: Any) -> None:
            with contextlib.suppress(OSError, AttributeError):
                os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(REALTIME_PRIORITY))
            super().run(*args, **kwargs)

    return RealtimeServer


def _phase(seconds: float, rate: float, speedup: float, signed: bool) -> dict[str, Any]:
    from sitl_stub.config import SitlConfig
    from sitl_stub.server import SitlServer

    port = _free_udp_port()
    key_path = None
    with tempfile.TemporaryDirectory() as tmp:
        key = os.urandom(32) if signed else None
        if key is not None:
            key_path = Path(tmp) / "mavlink.key"
            key_path.write_text(key.hex())
        server = _realtime_server(SitlServer)(SitlConfig(mavlink=f"udpout:127.0.0.1:{port}", speedup=speedup),
                                              signing_key=key)
        arrivals: list[float] = []
        receive = server.sim.receive

        def recording(datagram: bytes) -> list[bytes]:
            before = server.sim.protocol.counters.setpoints_accepted
            out = receive(datagram)
            if server.sim.protocol.counters.setpoints_accepted > before:
                arrivals.append(server.sim.t_s)
            return out

        server.sim.receive = recording
        stream_wall_s = seconds / speedup
        cmd = [sys.executable, "-m", "benchmarks.stream_under_load", "--child", "daemon", str(port),
               f"{stream_wall_s:g}", *([str(key_path)] if key_path else [])]
        server.start()
        daemon = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        flood = probe = None
        try:
            deadline = time.monotonic() + 60.0
            while not arrivals and time.monotonic() < deadline and daemon.poll() is None:
                time.sleep(0.02)
            flood_from = len(arrivals)
            probe = subprocess.Popen([sys.executable, "-m", "benchmarks.stream_under_load", "--child",
                                      "probe", "0", f"{stream_wall_s:g}"], stdout=subprocess.PIPE, text=True)
            if rate > 0:
                flood = subprocess.Popen([sys.executable, "-m", "benchmarks.stream_under_load", "--child",
                                          "flood", str(port), f"{stream_wall_s:g}", f"{rate:g}"],
                                         stdout=subprocess.PIPE, text=True)
            d_out, _ = daemon.communicate(timeout=stream_wall_s + 90)
            f_out = flood.communicate(timeout=60)[0] if flood is not None else "{}"
            p_out = probe.communicate(timeout=60)[0]
        finally:
            for p in (daemon, flood, probe):
                if p is not None and p.poll() is None:
                    p.kill()
                    p.wait()
            server.stop()
    times = np.asarray(arrivals[flood_from:])
    gaps_ms = np.diff(times) * 1e3 if times.size > 1 else np.asarray([np.nan])
    d = json.loads(d_out.strip().splitlines()[-1])
    f = json.loads(f_out.strip().splitlines()[-1]) if f_out.strip() else {}
    return {"signed": signed, "flood_rate_per_s": f.get("rate_per_s", 0.0), "flood_sent": f.get("sent", 0),
            "setpoints_at_vehicle": int(times.size), "vehicle_max_gap_ms": float(np.max(gaps_ms)),
            "vehicle_p99_gap_ms": float(np.percentile(gaps_ms, 99)),
            "daemon_max_gap_ms": 1e3 * float(d["max_gap_s"]), "daemon_overruns": d["overruns"],
            "foreign_address": d["link"].get("foreign_address", -1), "stub_slips": server.clock.slips,
            "machine_freeze_ms": 1e3 * json.loads(p_out.strip().splitlines()[-1])["worst_freeze_s"]}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        return _child(argv[1:])
    parser = argparse.ArgumentParser(prog="python -m benchmarks.stream_under_load",
                                     description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="vehicle seconds per phase (default: 20)")
    parser.add_argument("--rate", type=float, default=2500.0, help="flood datagrams/s (default: 2500)")
    parser.add_argument("--speedup", type=float, default=1.0, help="SITL speedup (default: 1, real time)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    phases = {"baseline: no flood, unsigned": _phase(args.seconds, 0.0, args.speedup, False),
              f"flood {args.rate:g}/s, unsigned": _phase(args.seconds, args.rate, args.speedup, False),
              f"flood {args.rate:g}/s, signed": _phase(args.seconds, args.rate, args.speedup, True)}
    print(f"setpoint stream at 50 Hz under a flood into the daemon's port; SITL x{args.speedup:g}; "
          f"{args.seconds:g} vehicle s per phase")
    cols = ("flood/s", "setpoints", "max gap ms", "p99 ms", "daemon max", "dropped", "freeze ms")
    print(f"{'phase':<30} " + " ".join(f"{c:>10}" for c in cols))
    for name, r in phases.items():
        print(f"{name:<30} {r['flood_rate_per_s']:>10.0f} {r['setpoints_at_vehicle']:>10d} "
              f"{r['vehicle_max_gap_ms']:>10.1f} {r['vehicle_p99_gap_ms']:>10.1f} "
              f"{r['daemon_max_gap_ms']:>10.1f} {r['foreign_address']:>10d} {r['machine_freeze_ms']:>10.1f}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        result = {"speedup": args.speedup, "rate": args.rate, "phases": phases}
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
