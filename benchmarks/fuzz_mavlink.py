"""Seeded MAVLink mutation fuzzer: the SITL stub over real UDP and the daemon's link parsing path.

    .venv/bin/python -m benchmarks.fuzz_mavlink [--cases 100000] [--seed 0] [--json out/bench/fuzz.json]

Cases (:func:`cases`, deterministic for a seed), MAVLink v1 and v2 alike:

* ``random``: random bytes, 0..300 of them;
* ``bitflip``: a valid frame with 1..8 bits flipped;
* ``truncated``: a valid frame cut short;
* ``bad_crc``: a valid frame with its checksum changed;
* ``hostile``: a valid frame of any message of the dialect (all 300) with extreme field values
  (NaN, +-inf, +-3.4e38, integer limits, random text), half of them aimed at system 1;
* ``concatenated``: two to five of the above in one datagram.

Targets: (1) the SITL stub as its own process (``python -m sitl_stub``) on a loopback UDP port:
it must stay up, keep its state finite and still answer a command afterwards; (2) the daemon's
``MavlinkLink`` on ``udpin``, locked onto a vehicle socket from which the cases are sent (so
that every case is parsed and handled): no handler may raise, the link stays open and its
vehicle snapshot finite. The tests run the same code with fewer cases
(``tests/sitl_stub/test_fuzz_mavlink.py``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import os
import random
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

KINDS = ("random", "bitflip", "truncated", "bad_crc", "hostile", "concatenated")
FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, 0.0, -0.0, 1.0, 1e9)
DOUBLES = (*FLOATS, 1e308, -1e308)
INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
              "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-(2**63), 2**63 - 1),
              "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255)}
MESSAGE_TYPES = sorted(mavlink2.mavlink_map)
PAYLOAD_SEND_SLEEP_S = 0.002  # between bursts of BURST datagrams: the receiver's socket must not drop
BURST = 50


def _value(rng: random.Random, ftype: str, length: int) -> Any:
    if ftype == "char":
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, max(length, 1))))
    if ftype in ("float", "double"):
        pool = FLOATS if ftype == "float" else DOUBLES
        one = lambda: rng.choice(pool) if rng.random() < 0.8 else rng.uniform(-1e6, 1e6)  # noqa: E731
        return [one() for _ in range(length)] if length else one()
    lo, hi = INT_RANGES[ftype]
    one_i = lambda: rng.choice((lo, hi, 0, 1, lo + 1, hi - 1, rng.randint(lo, hi)))  # noqa: E731
    return [one_i() for _ in range(length)] if length else one_i()


def hostile_message(rng: random.Random, msg_id: int | None = None) -> Any:
    """A message of a random (or the given) type with extreme field values; target_system mostly 1."""
    cls = mavlink2.mavlink_map[rng.choice(MESSAGE_TYPES) if msg_id is None else msg_id]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if name in ("target_system", "target") and rng.random() < 0.5:
            args.append(1)
        else:
            args.append(_value(rng, ftype, lengths[name]))
    return cls(*args)


class _Encoder:
    """Valid frames from random senders, v1 or v2."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    def frame(self) -> bytes:
        rng = self.rng
        for _ in range(20):
            msg = hostile_message(rng)
            self.mav.srcSystem = rng.choice((1, 1, 255, rng.randint(1, 255)))
            self.mav.srcComponent = rng.choice((1, 1, 0, rng.randint(0, 255)))
            v1 = msg.id < 256 and rng.random() < 0.3
            try:
                return bytes(msg.pack(self.mav, force_mavlink1=v1))
            except Exception:  # a value pymavlink cannot pack (e.g. text of the wrong type): draw again
                continue
        return bytes(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(self.mav))


def _mutate(rng: random.Random, enc: _Encoder, kind: str) -> bytes:
    if kind == "random":
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))
    if kind == "hostile":
        return enc.frame()
    if kind == "concatenated":
        return b"".join(_mutate(rng, enc, rng.choice(KINDS[:5])) for _ in range(rng.randint(2, 5)))
    frame = bytearray(enc.frame())
    if kind == "bitflip":
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(frame))
            frame[i] ^= 1 << rng.randrange(8)
    elif kind == "truncated":
        del frame[rng.randrange(1, len(frame)):]
    elif kind == "bad_crc":
        v2 = frame[0] == mavlink2.PROTOCOL_MARKER_V2
        end = len(frame) - (13 if v2 and frame[2] & 1 else 0)
        frame[end - 2] ^= rng.randint(1, 255)
    return bytes(frame)


def cases(seed: int, n: int) -> Iterator[tuple[str, bytes]]:
    """n (kind, datagram) fuzz cases, the same for the same seed."""
    rng = random.Random(seed)
    enc = _Encoder(rng)
    for i in range(n):
        kind = KINDS[i % len(KINDS)]
        yield kind, _mutate(rng, enc, kind)


@dataclass
class FuzzResult:
    """What one target did with the cases."""

    target: str
    cases: int = 0
    by_kind: dict[str, int] = field(default_factory=dict)
    crashes: int = 0  # the process died / a handler raised
    non_finite_state: int = 0
    still_answers: bool = False
    seconds: float = 0.0
    counters: dict[str, Any] = field(default_factory=dict)


def _send_all(sock: socket.socket, dest: tuple[str, int], seed: int, n: int, result: FuzzResult) -> None:
    by_kind: Counter[str] = Counter()
    for i, (kind, data) in enumerate(cases(seed, n)):
        try:
            sock.sendto(data, dest)
        except OSError:
            continue
        by_kind[kind] += 1
        if i % BURST == BURST - 1:
            time.sleep(PAYLOAD_SEND_SLEEP_S)
    result.cases = sum(by_kind.values())
    result.by_kind = dict(by_kind)


# ---------------------------------------------------------------------- the stub
def _finite_status_line(line: str) -> bool:
    return "nan" not in line.lower() and "inf" not in line.lower()


def fuzz_stub_process(seed: int, n: int) -> FuzzResult:
    """The SITL stub in its own process: fuzz it over UDP, then check it is up, finite and answering."""
    result = FuzzResult("sitl stub (process, UDP)")
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(5.0)
    port = gcs.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "sitl_stub", "--mavlink", f"udpout:127.0.0.1:{port}",
                             "--status-interval-s", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    t0 = time.monotonic()
    try:
        _, vehicle = gcs.recvfrom(65535)
        _send_all(gcs, vehicle, seed, n, result)
        time.sleep(1.5)
        result.crashes = int(proc.poll() is not None)
        result.still_answers = _stub_answers(gcs, vehicle)
    finally:
        result.seconds = time.monotonic() - t0
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
        gcs.close()
    status = [ln for ln in out.splitlines() if ln.startswith("sitl_stub: t=")]
    result.non_finite_state = sum(not _finite_status_line(ln) for ln in status)
    result.crashes += int("Traceback" in out)
    result.counters = {"status_lines": len(status), "last_status": status[-1] if status else ""}
    return result


def _drain(sock: socket.socket) -> None:
    timeout = sock.gettimeout()
    sock.setblocking(False)
    try:
        while True:
            sock.recvfrom(65535)
    except (BlockingIOError, OSError):
        pass
    finally:
        sock.settimeout(timeout)


def _stub_answers(gcs: socket.socket, vehicle: tuple[str, int]) -> bool:
    """Whether the stub acknowledges a command (three tries: our own full socket may drop its answer)."""
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    for _ in range(3):
        _drain(gcs)  # telemetry queued while we fuzzed
        gcs.sendto(bytes(mavlink2.MAVLink_command_long_message(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
                         .pack(mav)), vehicle)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            try:
                data, _ = gcs.recvfrom(65535)
            except TimeoutError:
                break
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == 31337:
                    return True
    return False


def vehicle_state_finite(state: Any) -> bool:
    """Whether every number in a daemon VehicleState (or a stub status) is finite."""
    if hasattr(state, "__dataclass_fields__"):
        values: Iterable[Any] = asdict(state).values()
    else:  # the stub's states are NamedTuples
        values = state if isinstance(state, tuple) else vars(state).values()
    for value in values:
        items = value if isinstance(value, tuple | list) else (value,)
        for v in items:
            if isinstance(v, float) and not math.isfinite(v):
                return False
    return True


# ---------------------------------------------------------------------- the daemon's link
class _ErrorCount(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1


async def fuzz_link(seed: int, n: int) -> FuzzResult:
    """The daemon's MavlinkLink on udpin, locked onto a vehicle socket that then sends every case."""
    from companion.mavlink.link import MavlinkLink

    result = FuzzResult("daemon link (udpin, locked sender)")
    errors = _ErrorCount()
    logger = logging.getLogger("companion.mission")
    logger.addHandler(errors)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=60.0)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    t0 = time.monotonic()
    try:
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        heartbeat = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
        vehicle.sendto(bytes(heartbeat.pack(mav)), ("127.0.0.1", port))
        await link.wait_vehicle(5.0)
        by_kind: Counter[str] = Counter()
        for i, (kind, data) in enumerate(cases(seed, n)):
            vehicle.sendto(data, ("127.0.0.1", port))
            by_kind[kind] += 1
            if i % BURST == BURST - 1:
                await asyncio.sleep(PAYLOAD_SEND_SLEEP_S)  # the link reads on this loop
            if i % 1000 == 0 and not vehicle_state_finite(link.state):
                result.non_finite_state += 1
        await asyncio.sleep(0.5)
        result.cases, result.by_kind = sum(by_kind.values()), dict(by_kind)
        result.non_finite_state += int(not vehicle_state_finite(link.state))
        result.non_finite_state += int(not math.isfinite(link.vehicle_time_s()))
        result.crashes = errors.count + int(link.closed)
        result.still_answers = not link.closed
        result.counters = link.counters.as_dict()
    finally:
        result.seconds = time.monotonic() - t0
        await link.close()
        vehicle.close()
        logger.removeHandler(errors)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.fuzz_mavlink",
                                     description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--cases", type=int, default=100_000, help="cases per target (default: 100000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the cases (default: 0)")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    results = [fuzz_stub_process(args.seed, args.cases), asyncio.run(fuzz_link(args.seed, args.cases))]
    for r in results:
        print(f"{r.target}: {r.cases} cases ({r.by_kind}) in {r.seconds:.0f} s: {r.crashes} crashes, "
              f"{r.non_finite_state} non-finite states, still answers: {r.still_answers}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps([asdict(r) for r in results], indent=2))
    ok = all(r.crashes == 0 and r.non_finite_state == 0 and r.still_answers for r in results)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
