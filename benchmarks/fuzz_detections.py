"""Detection-payload fuzzer against the daemon's intake (``DetectionIntake.handle``), seeded.

Each case is one payload handed straight to the intake's pure path (no sockets), the way the
Zenoh bridge hands it over. Kinds of case (``KINDS``), drawn in turn from one seeded stream:

* ``valid``: a realistic camera frame (sensor-model footprint, readings, objects), a control
  that must be accepted (fused or gated);
* ``random``: random bytes, some behind a valid magic and version;
* ``bitflip``: a valid payload with 1-8 random bits flipped;
* ``truncated`` / ``extended``: a valid payload cut short, or with bytes appended;
* ``extreme``: one numeric field (scalar or array element) of a valid payload set to NaN,
  +-inf, 1e308, 5e-324, -0.0, out-of-range error rates, integer extremes, ...;
* ``type_confusion``: a field's bytes reinterpreted (an f64 written as a u32, counts and string
  lengths lying about what follows, text or JSON payloads, non-bytes Python objects);
* ``wrong_id``: another vehicle or camera id, empty, too long, non-UTF-8, path-like ids;
* ``splice``: the head of one valid payload glued to the tail of another.

Checked for every case: ``handle`` never raises (numpy's divide / overflow / invalid errors and
Python warnings are turned into exceptions for the run, so a RuntimeWarning counts as a crash), and
a case that is not fused leaves the belief (log-odds, coverage, found targets) bit-for-bit
unchanged; a fused one changes no cell by more than the sensor model's one-frame bound.

    .venv/bin/python -m benchmarks.fuzz_detections [--cases 100000] [--seed 0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.belief import BeliefMap
from companion.core.detections import DetectionMessage, ObjectDetection, encode
from companion.core.frames import GridSpec
from companion.core.sensor import SensorConfig, SensorModel
from companion.mission.config.mission_config import DetectionsConfig
from companion.mission.core.detections_intake import DetectionIntake

KINDS = (
    "valid", "random", "bitflip", "truncated", "extended", "extreme", "type_confusion", "wrong_id", "splice",
)
VEHICLE_ID, CAMERA_ID = "uav1", "down0"
GRID = GridSpec((30, 30), 10.0 / 3.0, (-10.0, -10.0))  # the shipped mission's area
SENSOR = SensorConfig(ref_altitude_m=30.0, ref_half_width_m=7.5, error_per_m_from_centre=0.03)
ALTITUDE_M = 30.0
NOW_S = 1000.0
SEGMENT_EVERY = 40  # a new flown segment every this many cases, so valid frames keep fusing

_F64_POOL = (
    math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324,
    0.0, -0.0, 1e-9, 1.0, -1.0, 0.5, 0.4999999, 0.45000001, 0.00099, 1e10, -1e10, 2 * math.pi + 1e-9,
    61.0, 1.9, 1e7 + 1, NOW_S + 0.6, NOW_S - 5.1,
)
_INT_LIMITS = {"I": (0, 2**32 - 1), "i": (-(2**31), 2**31 - 1), "H": (0, 2**16 - 1), "B": (0, 255)}


@dataclass(frozen=True)
class Field:
    """One numeric field of an encoded payload: name, byte offset, struct format char."""

    name: str
    offset: int
    fmt: str


def layout(msg: DetectionMessage) -> list[Field]:
    """Every numeric field of encode(msg), with its offset (the wire format of companion.core.detections)."""
    out: list[Field] = [Field("version", 4, "H"), Field("flags", 6, "H")]
    pos = 8 + 1 + len(msg.vehicle_id.encode()) + 1 + len(msg.camera_id.encode())
    out.append(Field("vehicle_id.len", 8, "B"))
    out.append(Field("camera_id.len", 8 + 1 + len(msg.vehicle_id.encode()), "B"))
    for name, fmt in (("seq", "I"), ("capture_t", "d"), ("north", "d"), ("east", "d"), ("down", "d"),
                      ("yaw", "d"), ("altitude", "d"), ("rows", "I"), ("cols", "I"), ("cell_m", "d"),
                      ("origin_n", "d"), ("origin_e", "d"), ("n_cells", "I")):
        out.append(Field(name, pos, fmt))
        pos += struct.calcsize("<" + fmt)
    k = msg.n_cells
    for name, fmt, size in (("cells.i", "i", 4), ("cells.j", "i", 4), ("z", "B", 1), ("error_rate", "d", 8)):
        out.extend(Field(f"{name}[{n}]", pos + n * size, fmt) for n in range(k))
        pos += k * size
    out.append(Field("n_objects", pos, "H"))
    pos += 2
    for n, o in enumerate(msg.objects):
        out.append(Field(f"objects[{n}].class.len", pos, "B"))
        pos += 1 + len(o.class_name.encode())
        for name in ("score", "north", "east", "cov_nn", "cov_ne", "cov_ee"):
            out.append(Field(f"objects[{n}].{name}", pos, "d"))
            pos += 8
    return out


class Generator:
    """Seeded fuzz cases (kind, payload) over valid frames of the shipped mission's setting.

    The valid frames are a seeded pool (POOL frames, encoded once, with their layouts) that
    every mutator draws from, so generating a case costs little next to handling it.
    """

    POOL = 256

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.sensor = SensorModel(SENSOR)
        self.seq = 0
        self.pool: list[tuple[DetectionMessage, bytes, list[Field]]] = []
        for _ in range(self.POOL):
            msg = self.new_message()
            self.pool.append((msg, encode(msg), layout(msg)))

    def pick(self) -> tuple[DetectionMessage, bytes, list[Field]]:
        return self.pool[int(self.rng.integers(0, len(self.pool)))]

    def new_message(self) -> DetectionMessage:
        """A fresh realistic frame: a random pose over the area, at one of a few altitudes."""
        rng = self.rng
        pos = GRID.center_of(rng.integers(0, GRID.shape, size=2)) + rng.uniform(-1.0, 1.0, size=2)
        alt = float(rng.choice([ALTITUDE_M - 5, ALTITUDE_M, ALTITUDE_M + 5, SENSOR.min_altitude_m,
                                SENSOR.max_altitude_m]))
        obs = self.sensor.observe(GRID, altitude_m=alt, position_ne_m=pos)
        z = np.asarray(rng.random(obs.cells.shape[0]) < 0.1).astype(np.uint8)
        var = GRID.cell_m**2 / 12
        objects = tuple(
            ObjectDetection("person", float(1 - u), (float(c[0]), float(c[1])), ((var, 0.0), (0.0, var)))
            for c, u in zip(GRID.center_of(obs.cells[z == 1]), obs.error_rate[z == 1], strict=True)
        )[:3]
        self.seq += 1
        return DetectionMessage(
            VEHICLE_ID, CAMERA_ID, self.seq & 0xFFFFFFFF, NOW_S - float(rng.uniform(0, 2)),
            (float(pos[0]), float(pos[1]), -alt), float(rng.uniform(-math.pi, math.pi)), alt, GRID,
            obs.cells, z, obs.error_rate, objects,
        )

    def cases(self, n: int) -> Iterator[tuple[str, Any]]:
        makers: dict[str, Callable[[], Any]] = {
            "valid": lambda: self.pick()[1],
            "random": self.random,
            "bitflip": self.bitflip,
            "truncated": self.truncated,
            "extended": self.extended,
            "extreme": self.extreme,
            "type_confusion": self.type_confusion,
            "wrong_id": self.wrong_id,
            "splice": self.splice,
        }
        weights = np.array([1, 1, 2, 1, 1, 3, 2, 1, 1], dtype=np.float64)
        kinds = self.rng.choice(len(KINDS), size=n, p=weights / weights.sum())
        for k in kinds:
            kind = KINDS[int(k)]
            yield kind, makers[kind]()

    # -- mutators ------------------------------------------------------------------------
    def _bytes(self, n: int) -> bytes:
        return self.rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()

    def random(self) -> bytes:
        body = self._bytes(int(self.rng.integers(0, 600)))
        return body if self.rng.random() < 0.5 else b"UADM\x01\x00\x00\x00" + body

    def bitflip(self) -> bytes:
        data = bytearray(self.pick()[1])
        for _ in range(int(self.rng.integers(1, 9))):
            bit = int(self.rng.integers(0, 8 * len(data)))
            data[bit // 8] ^= 1 << (bit % 8)
        return bytes(data)

    def truncated(self) -> bytes:
        data = self.pick()[1]
        return data[: int(self.rng.integers(0, len(data)))]

    def extended(self) -> bytes:
        return self.pick()[1] + self._bytes(int(self.rng.integers(1, 64)))

    def extreme(self) -> bytes:
        _, raw, fields = self.pick()
        data = bytearray(raw)
        f = fields[int(self.rng.integers(0, len(fields)))]
        if f.fmt == "d":
            value: float | int = _F64_POOL[int(self.rng.integers(0, len(_F64_POOL)))]
            if self.rng.random() < 0.2:
                value = float(self.rng.choice([-1, 1]) * 10.0 ** self.rng.uniform(-320, 308))
        else:
            lo, hi = _INT_LIMITS[f.fmt]
            options = [lo, hi, hi - 1, lo + 1, (lo + hi) // 2, int(self.rng.integers(lo, hi))]
            value = options[int(self.rng.integers(0, len(options)))]
        struct.pack_into("<" + f.fmt, data, f.offset, value)
        return bytes(data)

    def type_confusion(self) -> Any:
        choice = int(self.rng.integers(0, 6))
        msg, raw, fields = self.pick()
        data = bytearray(raw)
        if choice == 0:  # an f64 field written as a u32 (+ the rest shifted by 4 bytes)
            doubles = [x for x in fields if x.fmt == "d"]
            f = doubles[int(self.rng.integers(0, len(doubles)))]
            return bytes(data[: f.offset]) + struct.pack("<I", 7) + bytes(data[f.offset + 8 :])
        if choice == 1:  # a count or a string length that lies
            counts = [x for x in fields if x.name.endswith((".len", "n_cells", "n_objects"))]
            g = counts[int(self.rng.integers(0, len(counts)))]
            lo, hi = _INT_LIMITS[g.fmt]
            struct.pack_into("<" + g.fmt, data, g.offset, int(self.rng.integers(lo, hi + 1)))
            return bytes(data)
        if choice == 2:  # text instead of binary
            return json.dumps({"vehicle_id": VEHICLE_ID, "camera_id": CAMERA_ID, "z": [1] * 25}).encode()
        if choice == 3:  # integers where floats go: i32 cell indices read as error rates
            k = msg.n_cells
            pos = next(x.offset for x in fields if x.name == "error_rate[0]") if k else len(data) - 2
            data[pos : pos + 8 * k] = (np.arange(k, dtype="<i8") + 1).tobytes()
            return bytes(data)
        if choice == 4:  # a valid buffer of another Python type (what a callback could hand over)
            return bytearray(data) if self.rng.random() < 0.5 else memoryview(bytes(data))
        return [None, 0, 3.5, "UADM", [1, 2], {"a": 1}][int(self.rng.integers(0, 6))]  # not a buffer at all

    def wrong_id(self) -> bytes:
        msg, data, _ = self.pick()
        head, rest = data[:8], data[8 + 1 + len(msg.vehicle_id) + 1 + len(msg.camera_id) :]
        options = [b"evil", b"uav2", b"", b"x" * 65, b"\xff\xfe", b"uav1/../x", b"down0 ", b"DOWN0"]
        bad = options[int(self.rng.integers(0, len(options)))]
        vid, cid = (bad, b"down0") if self.rng.random() < 0.5 else (b"uav1", bad)
        return head + bytes([len(vid) & 0xFF]) + vid + bytes([len(cid) & 0xFF]) + cid + rest

    def splice(self) -> bytes:
        a, b = self.pick()[1], self.pick()[1]
        return a[: int(self.rng.integers(0, len(a)))] + b[int(self.rng.integers(0, len(b))) :]


@dataclass
class FuzzResult:
    """What the intake made of the cases (see the module docstring)."""

    cases: int = 0
    crashes: int = 0
    fused: int = 0
    gated: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    by_kind: dict[str, Counter[str]] = field(default_factory=dict)
    rejected_changed_belief: int = 0
    fused_beyond_bound: int = 0
    valid_not_accepted: int = 0
    first_crashes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def accepted(self) -> int:
        return self.fused + self.gated

    def as_dict(self) -> dict[str, Any]:
        return {
            "cases": self.cases, "crashes": self.crashes, "accepted": self.accepted, "fused": self.fused,
            "gated": self.gated, "rejected": dict(sorted(self.rejected.items())),
            "rejected_total": sum(self.rejected.values()),
            "rejected_changed_belief": self.rejected_changed_belief,
            "fused_beyond_bound": self.fused_beyond_bound, "valid_not_accepted": self.valid_not_accepted,
            "by_kind": {k: dict(v) for k, v in sorted(self.by_kind.items())},
            "first_crashes": self.first_crashes, "seconds": round(self.seconds, 3),
        }


def make_intake() -> DetectionIntake:
    prior = np.random.default_rng(1).uniform(0.05, 0.6, size=GRID.shape)
    belief = BeliefMap(GRID, prior)
    return DetectionIntake(belief, VEHICLE_ID, DetectionsConfig(camera_ids=(CAMERA_ID,)), sensor=SENSOR)


def _state(intake: DetectionIntake) -> tuple[bytes, bytes, int]:
    return intake.belief.log_odds.tobytes(), intake.belief.coverage.tobytes(), len(intake.found_at_s)


def run_fuzz(n_cases: int, seed: int = 0, intake: DetectionIntake | None = None) -> FuzzResult:
    """Run n_cases seeded cases through one intake whose belief evolves with what it fuses."""
    intake = make_intake() if intake is None else intake
    gen = Generator(seed)
    res = FuzzResult()
    bound = math.log((1 - intake.sensor.min_error_rate) / intake.sensor.min_error_rate) + 1e-9
    t0 = time.perf_counter()
    segment = 0
    intake.begin_segment(segment, 0.0)
    with warnings.catch_warnings(), np.errstate(divide="raise", over="raise", invalid="raise"):
        warnings.simplefilter("error")
        for n, (kind, payload) in enumerate(gen.cases(n_cases)):
            if n % SEGMENT_EVERY == SEGMENT_EVERY - 1:
                segment += 1
                intake.begin_segment(segment, NOW_S - 2.5 + segment * 1e-6)
            before = _state(intake)
            lo_before = np.array(intake.belief.log_odds)
            res.cases += 1
            tally = res.by_kind.setdefault(kind, Counter())
            try:
                verdict = intake.handle(payload, NOW_S)
            except Exception as exc:  # the finding: anything raised is a crash
                res.crashes += 1
                tally["crash"] += 1
                if len(res.first_crashes) < 10:
                    res.first_crashes.append(f"{kind}: {type(exc).__name__}: {exc}")
                continue
            if verdict.fused:
                res.fused += 1
                tally["fused"] += 1
                if np.abs(np.array(intake.belief.log_odds) - lo_before).max() > bound:
                    res.fused_beyond_bound += 1
                continue
            if verdict.reject is None:
                res.gated += 1
                tally["gated"] += 1
            else:
                res.rejected[verdict.reject.value] += 1
                tally[verdict.reject.value] += 1
                if kind == "valid":
                    res.valid_not_accepted += 1
            if _state(intake) != before:
                res.rejected_changed_belief += 1
    res.seconds = time.perf_counter() - t0
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.fuzz_detections", description=__doc__.split("\n")[0]
    )
    p.add_argument("--cases", type=int, default=100_000, help="number of cases (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    p.add_argument("--json", type=Path, default=None, help="also write the result as JSON here")
    args = p.parse_args(argv)
    res = run_fuzz(args.cases, args.seed)
    d = res.as_dict()
    print(f"cases {d['cases']}  crashes {d['crashes']}  accepted {d['accepted']} "
          f"(fused {d['fused']}, gated {d['gated']})  rejected {d['rejected_total']}  "
          f"in {d['seconds']:.1f} s ({res.cases / max(res.seconds, 1e-9):.0f} cases/s)")
    print("rejected by reason: " + ", ".join(f"{k} {v}" for k, v in d["rejected"].items()))
    print(f"belief changed by a rejected case: {d['rejected_changed_belief']}; fused frames beyond the "
          f"one-frame bound: {d['fused_beyond_bound']}; valid frames not accepted: {d['valid_not_accepted']}")
    for kind, tally in d["by_kind"].items():
        print(f"  {kind:<15} " + ", ".join(f"{k} {v}" for k, v in sorted(tally.items())))
    for line in d["first_crashes"]:
        print(f"  crash: {line}")
    if args.json:
        args.json.write_text(json.dumps(d, indent=2))
    bad = res.crashes or res.rejected_changed_belief or res.fused_beyond_bound or res.valid_not_accepted
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
