"""Setpoint stream timing under CPU load: period jitter of the daemon's stream vs an unloaded run.

    .venv/bin/python -m benchmarks.stream [--seconds 8] [--rate-hz 50] [--json out/bench/stream.json]

Setup: the SITL stub in a subprocess at real time (PX4 flavour), and in this process the
daemon's own stream task (``companion.mission.stream_task``) on a ``MavlinkLink``, streaming a
chain of agile-lattice primitives at ``--rate-hz``. Measured per phase: the wall-clock period
between consecutive sends; jitter = |period - 1 / rate|, reported as p50 / p99 / max, plus the
largest vehicle-time gap the daemon itself recorded.

Baseline (same run): nothing added -- the machine as it is (on a shared machine that includes
everybody else's load). Candidates: one core kept busy by another process (a spin loop), and
the same with the stream at SCHED_RR (``stream.realtime_priority``) when the machine allows it.
The ratio is candidate p99 jitter / baseline p99 jitter (1.0: the load makes no difference).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from companion.mission.config import SHIPPED_LATTICES
from companion.mission.link import MavlinkLink
from companion.mission.stream_task import stream_setpoints
from companion.mission.streamer import GapStats, Geofence, Setpoint, SetpointStreamer
from companion.mission.trajectory import EdgeSegment
from primitives.lattice import Lattice


def _spin() -> None:
    """The load: one core busy until terminated."""
    x = 0
    while True:
        x += 1


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _streamer(t0: float, seconds: float) -> SetpointStreamer:
    """A chain of primitives from vertex 0 covering at least `seconds` of vehicle time."""
    lattice = Lattice.load(SHIPPED_LATTICES / "agile.json")
    s = SetpointStreamer(Geofence((-1e4, -1e4), (1e4, 1e4)))
    pos, v, k = np.zeros(2), 0, 0
    while s.end_s < t0 + seconds + 5.0:
        out = lattice.edges_from(v)
        e = int(out[(13 * k) % out.size])
        s.push(EdgeSegment(lattice, e, pos, -10.0), start_s=t0 if k == 0 else None)
        pos, v, k = pos + lattice.displacement_m(e)[0], int(lattice.edge_to[e]), k + 1
    return s


async def _phase(link: MavlinkLink, seconds: float, rate_hz: float) -> dict[str, float]:
    sends: list[float] = []
    gaps = GapStats()

    def sent(_t: float, _sp: Setpoint) -> None:
        sends.append(time.perf_counter())

    task = asyncio.ensure_future(stream_setpoints(link, _streamer(link.vehicle_time_s(), seconds), gaps,
                                                  rate_hz, sent))
    await asyncio.sleep(seconds)
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
    jitter = np.abs(np.diff(np.asarray(sends)) - 1.0 / rate_hz) * 1e3
    return {"setpoints": len(sends), "jitter_p50_ms": float(np.percentile(jitter, 50)),
            "jitter_p99_ms": float(np.percentile(jitter, 99)), "jitter_max_ms": float(jitter.max()),
            "max_gap_vehicle_ms": 1e3 * gaps.max_gap_s, "overruns": gaps.overruns}


def _set_realtime(on: bool) -> bool:
    try:
        if on:
            os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(10))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        return False
    return True


async def _measure(port: int, seconds: float, rate_hz: float) -> dict[str, dict[str, float]]:
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}")
    try:
        await link.wait_vehicle(20.0)
        await link.sleep_vehicle(1.0)  # the clock has a rate fit
        results = {"baseline: no added load": await _phase(link, seconds, rate_hz)}
        spinner = multiprocessing.get_context("spawn").Process(target=_spin, daemon=True)
        spinner.start()
        try:
            await asyncio.sleep(0.5)
            results["one core busy"] = await _phase(link, seconds, rate_hz)
            if _set_realtime(True):
                try:
                    results["one core busy, SCHED_RR stream"] = await _phase(link, seconds, rate_hz)
                finally:
                    _set_realtime(False)
        finally:
            spinner.terminate()
            spinner.join()
        return results
    finally:
        await link.close()


def _print(results: dict[str, dict[str, float]], rate_hz: float) -> None:
    base = results["baseline: no added load"]["jitter_p99_ms"]
    print(f"setpoint period jitter at {rate_hz:g} Hz (period {1e3 / rate_hz:.0f} ms), wall clock")
    cols = ("sent", "p50 ms", "p99 ms", "max ms", "gap ms")
    print(f"{'phase':<36} " + " ".join(f"{c:>8}" for c in cols) + f" {'p99 ratio':>10}")
    for name, r in results.items():
        keys = ("jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms", "max_gap_vehicle_ms")
        ratio = r["jitter_p99_ms"] / base
        cells = " ".join(f"{r[k]:>8.2f}" for k in keys)
        print(f"{name:<36} {r['setpoints']:>8.0f} {cells} {ratio:>9.2f}x")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.stream",
                                     description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="length of each phase, s (default: 8)")
    parser.add_argument("--rate-hz", type=float, default=50.0, help="setpoint rate (default: 50)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    port = _free_udp_port()
    sitl = subprocess.Popen([sys.executable, "-m", "sitl_stub", "--mavlink", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        results = asyncio.run(_measure(port, args.seconds, args.rate_hz))
    finally:
        sitl.terminate()
        sitl.wait(10)
    _print(results, args.rate_hz)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rate_hz": args.rate_hz, "phases": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
