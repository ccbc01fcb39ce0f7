"""Setpoint stream timing under load: period jitter of the daemon's stream, before and after its own thread.

    .venv/bin/python -m benchmarks.stream [--seconds 6] [--repeat 3] [--rate-hz 50] [--json F]

Setup: the SITL stub in a subprocess at real time (PX4 flavour), and in this process a
``MavlinkLink`` streaming a chain of agile-lattice primitives at ``--rate-hz``, with
``sys.setswitchinterval(0.001)`` as the daemon sets it (``--switch-interval-ms``). Two
implementations, measured in the same run, phases interleaved: "thread" is the daemon's stream
(``companion.mission.flight.stream_task``: its own sender thread with absolute deadlines); "loop" is the
stream as it was before, a task on the event loop sleeping with ``sleep_vehicle`` (kept here,
verbatim, as the reference). Measured per
phase, the same way for both: the wall-clock period between consecutive sends (perf_counter taken
as ``send_setpoint`` returns, by a thin wrapper around the link); jitter = |period - 1 / rate|,
reported as p50 / p99 / max, plus the largest vehicle-time gap the stream itself recorded.

A third "implementation", "bare thread (machine floor)", is a thread that only sleeps to the same
absolute deadlines and notes the time: no stream can do better on this machine at that moment.

Loads: "idle" adds nothing (the machine as it is: on a shared machine that includes everybody
else's load, so the 1-minute load average is printed per phase); "one core busy": another process
spins; "event loop busy": a task on this process's loop computes for 5 ms at a time between
awaits (a stand-in for the rest of the daemon). With --repeat N every (load, implementation) phase
runs N times, interleaved; the table shows the median of each figure over the N runs. A SCHED_RR
phase (``stream.realtime_priority``) is added when the machine allows it.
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
import threading
import time
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

import numpy as np

from companion.mavlink.link import MavlinkLink
from companion.mission.config.mission_config import SHIPPED_LATTICES
from companion.mission.core.trajectory import EdgeSegment
from companion.mission.flight.stream_task import stream_setpoints
from companion.mission.flight.streamer import GapStats, Geofence, Setpoint, SetpointStreamer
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


async def stream_on_loop(link: Any, streamer: SetpointStreamer, gaps: GapStats, rate_hz: float,
                         on_sent: Callable[[float, Setpoint], None] | None = None) -> None:
    """The stream as it was before its thread: a task on the event loop (the reference; verbatim)."""
    period = 1.0 / rate_hz
    gaps.start_run()
    next_t = link.vehicle_time_s()
    while True:
        now = link.vehicle_time_s()
        sp = streamer.setpoint_at(now)
        link.send_setpoint(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, sp.yaw_rad)
        gaps.sent_at(now)
        if on_sent is not None:
            on_sent(now, sp)
        next_t += period
        if next_t < now:
            gaps.overruns += 1
            next_t = now + period
        await link.sleep_vehicle(max(next_t - link.vehicle_time_s(), 0.0))


async def bare_thread(link: _TimedLink, streamer: SetpointStreamer, gaps: GapStats, rate_hz: float) -> None:
    """The floor: a thread that only sleeps to absolute wall deadlines and notes the time (no setpoint,
    no send, no GIL work to speak of) -- what this machine allows any thread at this moment."""
    period = 1.0 / rate_hz
    stop = threading.Event()

    def run() -> None:
        deadline = time.monotonic()
        while not stop.wait(max(deadline - time.monotonic(), 0.0)):
            link.sends.append(time.perf_counter())
            deadline += period

    thread = threading.Thread(target=run, name="bench-floor", daemon=True)
    thread.start()
    try:
        await asyncio.Event().wait()
    finally:
        stop.set()
        thread.join()


StreamFn = Callable[..., Coroutine[Any, Any, None]]
IMPLEMENTATIONS: dict[str, StreamFn] = {"loop (before)": stream_on_loop, "thread (after)": stream_setpoints,
                                        "bare thread (machine floor)": bare_thread}


class _TimedLink:
    """The link, with the wall time every setpoint send returns at recorded (from any thread)."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link
        self.sends: list[float] = []

    def vehicle_time_s(self) -> float:
        return self.link.vehicle_time_s()

    @property
    def vehicle_clock_rate(self) -> float:
        return self.link.vehicle_clock_rate

    async def sleep_vehicle(self, dt_s: float) -> None:
        await self.link.sleep_vehicle(dt_s)

    def send_setpoint(self, pos_ned_m: Any, vel_ned_m_s: Any, acc_ned_m_s2: Any, yaw_rad: float) -> None:
        self.link.send_setpoint(pos_ned_m, vel_ned_m_s, acc_ned_m_s2, yaw_rad)
        self.sends.append(time.perf_counter())


async def _busy_loop(chunk_s: float) -> None:
    """The rest of the daemon, exaggerated: compute chunk_s at a time on the loop between awaits."""
    while True:
        end = time.perf_counter() + chunk_s
        while time.perf_counter() < end:
            pass
        await asyncio.sleep(0)


async def _phase(link: MavlinkLink, stream: StreamFn, seconds: float, rate_hz: float,
                 loop_busy: bool) -> dict[str, float]:
    timed = _TimedLink(link)
    gaps = GapStats()
    load_1min = os.getloadavg()[0]
    busy = asyncio.ensure_future(_busy_loop(0.005)) if loop_busy else None
    task = asyncio.ensure_future(stream(timed, _streamer(link.vehicle_time_s(), seconds), gaps, rate_hz))
    await asyncio.sleep(seconds)
    for t in (task, busy):
        if t is not None:
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t
    jitter = np.abs(np.diff(np.asarray(timed.sends)) - 1.0 / rate_hz) * 1e3
    return {"setpoints": len(timed.sends), "jitter_p50_ms": float(np.percentile(jitter, 50)),
            "jitter_p99_ms": float(np.percentile(jitter, 99)), "jitter_max_ms": float(jitter.max()),
            "max_gap_vehicle_ms": 1e3 * gaps.max_gap_s if gaps.sent else float("nan"),
            "overruns": gaps.overruns,
            "load_1min": max(load_1min, os.getloadavg()[0])}


def _set_realtime(on: bool) -> bool:
    try:
        if on:
            os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(10))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        return False
    return True


Runs = dict[str, list[dict[str, float]]]


async def _measure(port: int, seconds: float, rate_hz: float, repeat: int) -> Runs:
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}")
    runs: Runs = {}

    async def phase(load: str, impl: str, loop_busy: bool = False) -> None:
        r = await _phase(link, IMPLEMENTATIONS[impl], seconds, rate_hz, loop_busy)
        runs.setdefault(f"{load}, {impl}", []).append(r)

    try:
        await link.wait_vehicle(20.0)
        await link.sleep_vehicle(1.0)  # the clock has a rate fit
        for _ in range(repeat):
            for impl in IMPLEMENTATIONS:
                await phase("idle", impl)
                await phase("event loop busy", impl, loop_busy=True)
        spinner = multiprocessing.get_context("spawn").Process(target=_spin, daemon=True)
        spinner.start()
        try:
            await asyncio.sleep(0.5)
            for _ in range(repeat):
                for impl in IMPLEMENTATIONS:
                    await phase("one core busy", impl)
            if _set_realtime(True):
                try:
                    for impl in IMPLEMENTATIONS:
                        await phase("one core busy, SCHED_RR", impl)
                finally:
                    _set_realtime(False)
        finally:
            spinner.terminate()
            spinner.join()
        return runs
    finally:
        await link.close()


KEYS = ("jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms", "max_gap_vehicle_ms", "load_1min")


def _medians(runs: Runs) -> dict[str, dict[str, float]]:
    return {name: {k: float(np.median([r[k] for r in rs])) for k in ("setpoints", "overruns", *KEYS)}
            for name, rs in runs.items()}


def _print(runs: Runs, rate_hz: float) -> None:
    med = _medians(runs)
    n = max(len(rs) for rs in runs.values())
    print(f"setpoint period jitter at {rate_hz:g} Hz (period {1e3 / rate_hz:.0f} ms), wall clock; "
          f"median of {n} runs per phase (p99 of each run in brackets); load = 1-min load average")
    cols = ("sent", "p50 ms", "p99 ms", "max ms", "gap ms", "load")
    print(f"{'phase':<44} " + " ".join(f"{c:>7}" for c in cols) + "  p99 per run")
    for name, m in med.items():
        cells = " ".join(f"{m[k]:>7.2f}" for k in KEYS)
        per_run = ", ".join(f"{r['jitter_p99_ms']:.2f}" for r in runs[name])
        print(f"{name:<44} {m['setpoints']:>7.0f} {cells}  [{per_run}]")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.stream",
                                     description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="length of each phase, s (default: 6)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of every phase (default: 3)")
    parser.add_argument("--rate-hz", type=float, default=50.0, help="setpoint rate (default: 50)")
    parser.add_argument("--switch-interval-ms", type=float, default=1.0,
                        help="sys.setswitchinterval, ms: how soon a busy thread hands the GIL over "
                             "(default: 1, as the daemon sets it)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    if args.repeat < 1 or not args.seconds > 0 or not args.rate_hz > 0 or not args.switch_interval_ms > 0:
        parser.error("--repeat must be >= 1; --seconds, --rate-hz and --switch-interval-ms > 0")
    sys.setswitchinterval(args.switch_interval_ms * 1e-3)
    port = _free_udp_port()
    sitl = subprocess.Popen([sys.executable, "-m", "sitl_stub", "--mavlink", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        runs = asyncio.run(_measure(port, args.seconds, args.rate_hz, args.repeat))
    finally:
        sitl.terminate()
        sitl.wait(10)
    _print(runs, args.rate_hz)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        out = {"rate_hz": args.rate_hz, "switch_interval_ms": args.switch_interval_ms,
               "phases": _medians(runs), "runs": runs}
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
