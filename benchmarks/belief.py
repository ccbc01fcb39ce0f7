"""Belief-map speed: footprint updates per second and full-map entropy, vs a plain Python loop.

    .venv/bin/python -m benchmarks.belief [--batch 64] [--json out/bench/belief.json]

Baseline (same run): the update and the entropy written as per-cell Python loops over nested
lists (``math.log``), the way a first implementation would do it. Candidates: ``BeliefMap.update``
(one validated footprint), ``belief.apply_readings`` on a batch of maps (the training
environment's path: one footprint in each of N maps per call), and ``entropy_bits`` /
``BeliefMap.entropy_bits`` on one map and on a batch. The map is the paper's 30 x 30 with the
paper's 5 x 5 footprint. Ratios are throughput per unit of work (footprints or maps).
"""

from __future__ import annotations

import argparse
import math
import sys
from functools import partial
from pathlib import Path

import numpy as np

from benchmarks._common import Timing, report, time_call
from companion.core.belief import LOG_ODDS_LIMIT, BeliefMap, apply_readings, entropy_bits, log_odds_from_prob
from companion.core.frames import GridSpec
from companion.core.sensor import SensorModel, log_odds_delta

GRID = GridSpec((30, 30))


def python_update(lo: list[list[float]], cov: list[list[int]], cells: list[tuple[int, int]],
                  z: list[int], u: list[float]) -> None:
    """Baseline: one footprint fused cell by cell into nested lists."""
    rows, cols = GRID.shape
    for (i, j), zk, uk in zip(cells, z, u, strict=True):
        if not (0 <= i < rows and 0 <= j < cols) or zk not in (0, 1) or not 0 < uk < 1:
            raise ValueError("bad reading")
        step = math.log((1 - uk) / uk)
        v = lo[i][j] + (step if zk == 1 else -step)
        lo[i][j] = min(max(v, -LOG_ODDS_LIMIT), LOG_ODDS_LIMIT)
        cov[i][j] += 1


def python_entropy_bits(lo: list[list[float]]) -> float:
    """Baseline: total binary entropy in bits, cell by cell."""
    total = 0.0
    for row in lo:
        for v in row:
            p = 1.0 / (1.0 + math.exp(-v))
            if 0.0 < p < 1.0:
                total -= p * math.log2(p) + (1.0 - p) * math.log2(1.0 - p)
    return total


class Case:
    """One footprint workload: cells, readings and error rates as arrays and as Python lists."""

    def __init__(self, cells: np.ndarray, z: np.ndarray, u: np.ndarray) -> None:
        self.cells, self.z, self.u = cells, z, u
        self.cells_list = [(int(i), int(j)) for i, j in cells]
        self.z_list, self.u_list = z.tolist(), u.tolist()


def _case(sensor: SensorModel, centres: np.ndarray, altitude_m: float, rng: np.random.Generator) -> Case:
    """Footprints of every centre (M, 2) concatenated, as one observation would fuse them."""
    parts = [sensor.observe(GRID, c, altitude_m) for c in centres]
    cells = np.concatenate([p.cells for p in parts])
    u = np.concatenate([p.error_rate for p in parts])
    return Case(cells, rng.integers(0, 2, size=len(cells)).astype(np.uint8), u)


def _update_rows(sensor: SensorModel, prior: np.ndarray, rng: np.random.Generator,
                 n: int) -> list[tuple[str, Timing, Timing, float]]:
    rows = []
    path = np.stack([np.full(36, 15), np.arange(36) // 3 + 4], axis=1)  # 36 samples over 12 cells
    cases = [("1 footprint, 5x5 (10 m)", _case(sensor, path[:1], 10.0, rng)),
             ("1 footprint, 21x21 (40 m)", _case(sensor, path[:1], 40.0, rng)),
             ("1 primitive, 36 footprints 5x5", _case(sensor, path, 10.0, rng))]
    for label, case in cases:
        belief = BeliefMap(GRID, prior)
        lo_list = belief.log_odds.tolist()
        cov_list = [[0] * GRID.shape[1] for _ in range(GRID.shape[0])]
        base = time_call("python per-cell update", partial(
            python_update, lo_list, cov_list, case.cells_list, case.z_list, case.u_list))
        cand = time_call("BeliefMap.update", partial(belief.update, case.cells, case.z, case.u))
        rows.append((f"update: {label}", cand, base, 1.0))
    batch_lo = np.repeat(log_odds_from_prob(prior)[None], n, axis=0)
    fp = sensor.observe_batch(GRID, rng.integers(0, 30, size=(n, 2)))
    z = rng.integers(0, 2, size=fp.flat_idx.shape).astype(np.uint8)
    delta = log_odds_delta(z.ravel(), np.tile(fp.error_rate, n)).reshape(z.shape)
    single = cases[0][1]
    lo_list = log_odds_from_prob(prior).tolist()
    cov_list = [[0] * GRID.shape[1] for _ in range(GRID.shape[0])]
    base = time_call("python per-cell update", lambda: python_update(
        lo_list, cov_list, single.cells_list, single.z_list, single.u_list))
    cand = time_call(f"apply_readings x{n}",
                     partial(apply_readings, batch_lo, fp.flat_idx, delta, inplace=True))
    rows.append((f"update: 1 footprint 5x5 in each of {n} maps", cand, base, float(n)))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64, help="maps per batched call (default 64)")
    parser.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    args = parser.parse_args()
    n = args.batch
    rng = np.random.default_rng(0)
    sensor = SensorModel()
    prior = rng.uniform(0.1, 0.9, size=GRID.shape)
    rows = _update_rows(sensor, prior, rng, n)
    belief = BeliefMap(GRID, prior)
    lo_list = belief.log_odds.tolist()
    batch_prob = np.repeat(prior[None], n, axis=0)
    t_py_entropy = time_call("python per-cell entropy", lambda: python_entropy_bits(lo_list))
    rows.append(("entropy: one 30x30 map", time_call("entropy", belief.entropy_bits),
                 t_py_entropy, 1.0))
    rows.append((f"entropy: {n} maps in one call",
                 time_call("entropy batch", lambda: entropy_bits(batch_prob)), t_py_entropy, float(n)))
    print(f"map {GRID.shape[0]} x {GRID.shape[1]}; baseline: the same work as per-cell Python loops; "
          "rates in calls/s, per map for the batched rows\n")
    report(rows, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
