"""Setpoint stream timing under load: period jitter of the daemon's sender, thread vs its own process.

    .venv/bin/python -m benchmarks.stream [--seconds 6] [--repeat 3] [--rate-hz 50] [--json F]

Setup: the SITL stub in a subprocess at real time (PX4 flavour), and in this process a
``MavlinkLink`` on ``udpin`` streaming a chain of agile-lattice primitives at ``--rate-hz``, with
``sys.setswitchinterval`` as the daemon sets it (1 ms; ``--switch-interval-ms``). The senders are
the daemon's own classes from ``companion.mission.flight.stream_task``, driven as
``stream_setpoints`` drives them: "thread" is :class:`SetpointSender` (a thread sending at absolute
deadlines); "process" is :class:`ProcessSender` (the thread encodes ahead, the sender process
``timed_send`` sends at the deadline; the default of ``stream_setpoints`` on UDP). A third line,
"bare process (machine floor)", is a process that only sleeps to the same absolute deadlines (own
session, the same scheduling requests as the sender process) and notes the time: no sender can
do better on this machine at that moment.

Measured per phase, the same way for every sender: the wall time (``time.monotonic``) each setpoint
went out (taken after ``sendto`` returns, in the process that sent it); jitter = |period - 1 / rate|
between consecutive sends, reported as p50 / p99 / max. The process's first sends are the thread's
(until the process is up): they are left out for every sender alike (the first ``WARMUP_S``).

Loads: "idle" adds nothing (the machine as it is: on a shared machine that includes everybody
else's load, so the 1-minute load average is printed per phase); "daemon busy": a task on this
process's event loop does what the daemon's main thread does, without pause: numpy belief updates
of a 200 x 200 map and its entropy, then every candidate primitive of the paper's lattice scored in
interpreted Python (its footprint cells from the search core, cell by cell), awaiting between the
pieces (a few ms each, as the daemon's loop does; the planner's own search runs in its worker
process, ``runtime/planner_worker.py``); its rounds per second are printed as "work/s" (the
senders' cost to the daemon); "one core busy": another process spins; "one core + daemon busy":
both. With ``--repeat N`` every
(load, sender) phase runs N times, interleaved; the table shows the median of each figure over
the N runs and the p99 of each run.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import multiprocessing
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from companion.mavlink.link import MavlinkLink
from companion.mission.config.mission_config import SHIPPED_LATTICES
from companion.mission.core.trajectory import EdgeSegment
from companion.mission.flight import timed_send
from companion.mission.flight.stream_task import ProcessSender, SetpointSender
from companion.mission.flight.streamer import Geofence, SetpointStreamer
from primitives.lattice import Lattice

WARMUP_S = 0.5  # wall s left out at the start of each phase (the process sender's start-up)
LOADS = ("idle", "daemon busy", "one core busy", "one core + daemon busy")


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


# ---------------------------------------------------------------------- the daemon's main-thread work
class DaemonWork:
    """What the daemon's main thread computes: belief updates and planning (see the module docstring)."""

    def __init__(self) -> None:
        from benchmarks.planners import PAPER, _cells
        from companion.core.belief import BeliefMap, cell_entropy_bits
        from companion.core.frames import GridSpec
        from companion.core.search import build_edge_table
        from companion.core.sensor import SensorModel
        from companion.core.simulate import SearchBatch
        from companion.planners.context import batch_context
        from companion.worlds import generate_world

        table = build_edge_table(Lattice.load(PAPER))
        batch = SearchBatch([generate_world(0)], table, SensorModel(), [np.random.default_rng(0)])
        self.ctx = batch_context(batch, 0)
        self.cells = _cells
        self.entropy = cell_entropy_bits
        self.belief = BeliefMap(GridSpec((200, 200)), np.full((200, 200), 0.05))
        self.rng = np.random.default_rng(1)
        self.rounds = 0

    def _score(self, action: int) -> float:
        """One candidate scored in interpreted Python: its footprint cells, cell by cell."""
        ctx = self.ctx
        cells, rates = self.cells(ctx, int(ctx.vertex), np.asarray(ctx.position_ne_m), action)
        b = np.asarray(ctx.belief).reshape(-1)
        total = 0.0
        for c, u in zip(cells.tolist(), rates.tolist(), strict=True):
            p = min(max(float(b[c]), 1e-9), 1.0 - 1e-9)
            h = -(p * math.log2(p) + (1.0 - p) * math.log2(1.0 - p))
            total += h * (1.0 - 2.0 * u) ** 2
        return total

    async def run(self) -> None:
        """Forever, awaiting between pieces of work (a few ms each, as the daemon does); counts rounds."""
        actions = np.flatnonzero(self.ctx.valid).tolist()
        while True:
            for _ in range(25):
                cells = self.rng.integers(0, 200, (25, 2))
                self.belief.update(cells, self.rng.integers(0, 2, 25), np.full(25, 0.2))
            float(self.entropy(self.belief.prob).sum())
            await asyncio.sleep(0)
            for a in actions:
                self._score(a)
                await asyncio.sleep(0)
            self.rounds += 1


# ---------------------------------------------------------------------- the senders
def _floor_process(period_s: float, seconds: float, conn: Any) -> None:
    """The floor: sleep to absolute deadlines in a process of its own session, note the times."""
    os.setsid()
    timed_send.tune_scheduling()
    times: list[float] = []
    deadline = time.monotonic()
    end = deadline + seconds
    while deadline < end:
        pause = deadline - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        times.append(time.monotonic())
        deadline += period_s
    conn.send(times)


async def _run_sender(link: MavlinkLink, kind: str, seconds: float, rate_hz: float) -> list[float]:
    """Wall times of the sends of one sender kind over `seconds`, while the loop goes on."""
    period = 1.0 / rate_hz
    if kind == "bare process (machine floor)":
        ctx = multiprocessing.get_context("spawn")
        here, there = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_floor_process, args=(period, seconds, there), daemon=True)
        proc.start()
        loop = asyncio.get_running_loop()
        times: list[float] = await loop.run_in_executor(None, here.recv)
        proc.join()
        return times
    streamer = _streamer(link.vehicle_time_s(), seconds)
    sender: SetpointSender
    if kind == "process":
        channel = link.setpoint_channel()
        assert channel is not None
        sender = ProcessSender(link, channel, streamer, period, lambda: None)
    else:
        sender = SetpointSender(link, streamer, period, lambda: None)
    sender.start()
    try:
        await asyncio.sleep(seconds)
    finally:
        sender.stop()
    if sender.error is not None:
        raise sender.error
    return [r.wall_s for r in sender.take_sent()]


SENDERS = ("thread", "process", "bare process (machine floor)")


async def _phase(link: MavlinkLink, kind: str, seconds: float, rate_hz: float,
                 work: DaemonWork | None) -> dict[str, float]:
    load_1min = os.getloadavg()[0]
    busy = asyncio.ensure_future(work.run()) if work is not None else None
    rounds0, t0 = (work.rounds if work else 0), time.monotonic()
    try:
        times = np.asarray(await _run_sender(link, kind, seconds + WARMUP_S, rate_hz))
    finally:
        if busy is not None:
            busy.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await busy
    work_rate = ((work.rounds - rounds0) / (time.monotonic() - t0)) if work else float("nan")
    times = times[times >= times[0] + WARMUP_S]
    jitter = np.abs(np.diff(times) - 1.0 / rate_hz) * 1e3
    return {"setpoints": float(times.size), "jitter_p50_ms": float(np.percentile(jitter, 50)),
            "jitter_p99_ms": float(np.percentile(jitter, 99)), "jitter_max_ms": float(jitter.max()),
            "work_per_s": work_rate, "load_1min": max(load_1min, os.getloadavg()[0])}


Runs = dict[str, list[dict[str, float]]]


async def _measure(port: int, seconds: float, rate_hz: float, repeat: int, loads: tuple[str, ...]) -> Runs:
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}")
    work = DaemonWork()
    runs: Runs = {}
    try:
        await link.wait_vehicle(20.0)
        await link.sleep_vehicle(1.0)  # the clock has a rate fit
        for _ in range(repeat):
            for load in loads:
                spinner = None
                if "one core" in load:
                    spinner = multiprocessing.get_context("spawn").Process(target=_spin, daemon=True)
                    spinner.start()
                    await asyncio.sleep(0.3)
                try:
                    for kind in SENDERS:
                        r = await _phase(link, kind, seconds, rate_hz, work if "daemon" in load else None)
                        runs.setdefault(f"{load}, {kind}", []).append(r)
                finally:
                    if spinner is not None:
                        spinner.terminate()
                        spinner.join()
        return runs
    finally:
        await link.close()


KEYS = ("jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms", "work_per_s", "load_1min")


def _medians(runs: Runs) -> dict[str, dict[str, float]]:
    return {name: {k: float(np.median([r[k] for r in rs])) for k in ("setpoints", *KEYS)}
            for name, rs in runs.items()}


def _print(runs: Runs, rate_hz: float, switch_ms: float, print_: Callable[[str], None] = print) -> None:
    med = _medians(runs)
    n = max(len(rs) for rs in runs.values())
    print_(f"setpoint period jitter at {rate_hz:g} Hz (period {1e3 / rate_hz:.0f} ms), wall clock, switch "
           f"interval {switch_ms:g} ms; median of {n} runs per phase (p99 of each run in brackets); "
           "load = 1-min load avg")
    cols = ("sent", "p50 ms", "p99 ms", "max ms", "work/s", "load")
    print_(f"{'phase':<52} " + " ".join(f"{c:>7}" for c in cols) + "  p99 per run")
    for name, m in med.items():
        cells = " ".join(f"{m[k]:>7.2f}" for k in KEYS)
        per_run = ", ".join(f"{r['jitter_p99_ms']:.2f}" for r in runs[name])
        print_(f"{name:<52} {m['setpoints']:>7.0f} {cells}  [{per_run}]")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.stream",
                                     description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="length of each phase, s (default: 6)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of every phase (default: 3)")
    parser.add_argument("--rate-hz", type=float, default=50.0, help="setpoint rate (default: 50)")
    parser.add_argument("--loads", default=",".join(LOADS),
                        help=f"comma-separated loads to run (default: all of {', '.join(LOADS)})")
    parser.add_argument("--switch-interval-ms", type=float, default=1.0,
                        help="sys.setswitchinterval, ms: how soon a busy thread hands the GIL over "
                             "(default: 1, as the daemon sets it)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    loads = tuple(x.strip() for x in args.loads.split(",") if x.strip())
    if args.repeat < 1 or not args.seconds > 0 or not args.rate_hz > 0 or not args.switch_interval_ms > 0:
        parser.error("--repeat must be >= 1; --seconds, --rate-hz and --switch-interval-ms > 0")
    if not loads or any(x not in LOADS for x in loads):
        parser.error(f"--loads: each must be one of {', '.join(LOADS)}; got {args.loads!r}")
    sys.setswitchinterval(args.switch_interval_ms * 1e-3)
    port = _free_udp_port()
    sitl = subprocess.Popen([sys.executable, "-m", "sitl_stub", "--mavlink", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        runs = asyncio.run(_measure(port, args.seconds, args.rate_hz, args.repeat, loads))
    finally:
        sitl.terminate()
        sitl.wait(10)
    _print(runs, args.rate_hz, args.switch_interval_ms)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        out = {"rate_hz": args.rate_hz, "switch_interval_ms": args.switch_interval_ms,
               "phases": _medians(runs), "runs": runs}
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
