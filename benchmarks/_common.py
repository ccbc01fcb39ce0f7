"""Shared helpers for the benchmark scripts (scripts, not tests: never assert on timings).

Every benchmark measures a candidate against the baseline it names *in the same run* and
reports the ratio, so that machine noise affects both sides alike.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class Timing:
    """Repeated timing of one callable: seconds per call (median and best of the repeats)."""

    name: str
    calls: int
    median_s: float
    best_s: float

    @property
    def per_s(self) -> float:
        return 1.0 / self.median_s if self.median_s > 0 else float("inf")


def time_call(name: str, fn: Callable[[], object], min_time_s: float = 0.3, repeats: int = 5) -> Timing:
    """Time ``fn()``: calibrate a batch that runs >= min_time_s / repeats, repeat, keep median."""
    fn()  # warm-up
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= min_time_s / repeats or n >= 1 << 20:
            break
        n *= 2
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter() - t0) / n)
    return Timing(name, n * repeats, statistics.median(samples), min(samples))


def report(rows: list[tuple[str, Timing, Timing, float]], out_json: Path | None = None) -> None:
    """Print ``(label, candidate, baseline, work_ratio)`` rows as speed-up ratios.

    ``work_ratio`` is how many units of work one candidate call does per baseline call (e.g. a
    vectorized call over 1000 edges vs one per-edge call: 1000), so the ratio compares
    throughput per unit of work.
    """
    print(f"{'benchmark':<44} {'candidate/s':>14} {'baseline/s':>14} {'speed-up':>10}")
    records = []
    for label, cand, base, work in rows:
        cand_rate = cand.per_s * work
        base_rate = base.per_s
        ratio = cand_rate / base_rate
        print(f"{label:<44} {cand_rate:>14.4g} {base_rate:>14.4g} {ratio:>9.1f}x")
        records.append({"label": label, "candidate": asdict(cand), "baseline": asdict(base),
                        "work_ratio": work, "candidate_per_s": cand_rate,
                        "baseline_per_s": base_rate, "speedup": ratio})
    if out_json is not None:
        out_json.parent.mkdir(parents=True, exist_ok=True)
        out_json.write_text(json.dumps(records, indent=2))
