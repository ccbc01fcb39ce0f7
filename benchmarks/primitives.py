"""Motion primitive benchmarks (a script, not a test).

1. Generation time of both shipped libraries from their configs (one build each; a build is
   deterministic, so repeats only measure noise). Baseline: the notes' numpy prototype figure
   (1024 samples -> 60 vertices in 9 s on this kind of machine) is printed for reference only.
2. Edge evaluations per second (p, v, a, jerk at 31 times per edge): ``Lattice.evaluate`` over
   all edges at once versus a plain per-edge Python loop with numpy.polynomial.
3. LQMT edge solves per second: one ``lqmt.solve_edges`` call over many state pairs versus the
   same function called once per pair in a Python loop.

Run from the repository root:
``.venv/bin/python -m benchmarks.primitives [--skip-build] [--json out/bench_primitives.json]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from numpy.polynomial import polynomial as npoly

from benchmarks._common import Timing, report, time_call
from primitives import Lattice, lqmt
from primitives.build import build_lattice
from primitives.config import load_config

ROOT = Path(__file__).resolve().parents[1]

N_TIMES = 31


def bench_builds() -> None:
    for name in ("paper", "agile"):
        cfg = load_config(ROOT / f"primitives/configs/{name}.yaml")
        t0 = time.perf_counter()
        lat = build_lattice(cfg)
        dt = time.perf_counter() - t0
        print(f"build {name:<6} {dt:7.2f} s   ({cfg.n_dense} dense samples -> {lat.n_vertices} vertices, "
              f"{lat.n_edges} edges)")
    print("reference: numpy prototype in the notes, 1024 samples -> 60 vertices in 9 s (other settings)")


def per_edge_loop(lat: Lattice, t: np.ndarray) -> list[np.ndarray]:
    """Baseline: evaluate p, v, a, j edge by edge, axis by axis, with numpy.polynomial."""
    out = []
    for e in range(lat.n_edges):
        te = t[e]
        vals = np.empty((4, te.size, lat.dims))
        for axis in range(lat.dims):
            c = lat.coeffs[e, axis]
            for k in range(4):
                vals[k, :, axis] = npoly.polyval(te, npoly.polyder(c, k) if k else c)
        out.append(vals)
    return out


def bench_evaluate(lat: Lattice) -> tuple[str, Timing, Timing, float]:
    ids = np.arange(lat.n_edges)
    t = lat.duration_s[:, None] * np.linspace(0.0, 1.0, N_TIMES)
    vec = time_call("evaluate (all edges)", lambda: lat.evaluate(ids, t))
    one = per_edge_loop(lat, t)
    ev = lat.evaluate(ids, t)
    assert np.allclose(np.stack(one)[:, 0], ev.p_m), "vectorized and loop evaluations disagree"
    base = time_call("per-edge loop (all edges)", lambda: per_edge_loop(lat, t))
    # Both calls evaluate every edge: report edges/s by counting one call as n_edges evaluations.
    cand = Timing(vec.name, vec.calls, vec.median_s / lat.n_edges, vec.best_s / lat.n_edges)
    basel = Timing(base.name, base.calls, base.median_s / lat.n_edges, base.best_s / lat.n_edges)
    return (f"edge evaluations/s ({lat.name}, {N_TIMES} times)", cand, basel, 1.0)


def bench_solve(n_pairs: int = 4096) -> tuple[str, Timing, Timing, float]:
    rng = np.random.default_rng(0)
    x0 = rng.uniform(-1.5, 1.5, (n_pairs, 6))
    x1 = rng.uniform(-1.5, 1.5, (n_pairs, 6))
    limits = lqmt.EdgeLimits(1.5, 1.5, 10.0)
    vec = time_call("solve_edges (batch)", lambda: lqmt.solve_edges(x0, x1, 3, 2, 1000.0, limits),
                    repeats=3)
    n_loop = 128

    def loop() -> None:
        for i in range(n_loop):
            lqmt.solve_edges(x0[i : i + 1], x1[i : i + 1], 3, 2, 1000.0, limits)

    base = time_call("solve_edges per pair", loop, repeats=3)
    cand = Timing(vec.name, vec.calls, vec.median_s / n_pairs, vec.best_s / n_pairs)
    basel = Timing(base.name, base.calls, base.median_s / n_loop, base.best_s / n_loop)
    return (f"LQMT edge solves/s (q=3, 2-D, {n_pairs} pairs)", cand, basel, 1.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-build", action="store_true", help="skip the (tens of seconds) builds")
    parser.add_argument("--json", type=Path, default=None, help="also write the ratios as JSON")
    args = parser.parse_args()
    if not args.skip_build:
        bench_builds()
    rows = [bench_evaluate(Lattice.load(ROOT / f"primitives/data/{n}.json")) for n in ("paper", "agile")]
    rows.append(bench_solve())
    report(rows, args.json)


if __name__ == "__main__":
    main()
