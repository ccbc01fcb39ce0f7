"""Environment speed: env-steps per second, single and batched, observations included.

    .venv/bin/python -m benchmarks.env [--sizes 1 16 64 128 256] [--pool 1024] [--warmup 2]
                                       [--json out/bench/env.json]

Baseline (same run): ``policies.env.SearchEnv``, one world, one ``step`` per call (a primitive
flown with sensing, belief update, reward, valid-action mask, observation and info) and a
``reset`` whenever its episode ends, as a training loop does. Candidates:
``policies.batched_env.BatchedSearchEnv`` with N = 1, 16, 64, 128, 256 worlds, one batched
``step`` per call (auto-resets included); its rate is counted per env-step (N per call). Both
run the paper's setting (30 x 30 worlds, the shipped paper lattice, the default budget) with
uniformly random valid actions chosen by one vectorized argmax (negligible next to a step), and
both take their worlds from one ``companion.worlds.world.WorldPool`` of ``--pool`` worlds, generated
once before the timings (its time is printed; ``--pool 0`` generates a world per episode
instead, as without a pool). Every case runs ``--warmup`` seconds untimed first, so that the
memo of valid primitives per lattice node (``policies.env_core.ClearMemo``) is filled as it is
after the first seconds of a training run, for the baseline and the candidates alike. Also
printed: the time of one observation build at each N, and of a reset. For scale: the reference
implementation's training loop (mask + step + observation) ran ~26 steps/s on this kind of
machine.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from benchmarks._common import Timing, report, time_call
from companion.worlds import WorldPool
from policies.batched_env import BatchedSearchEnv
from policies.env import SearchEnv
from policies.env_config import EnvConfig


class SingleLoop:
    """Baseline: step one SearchEnv with random valid actions, resetting when an episode ends."""

    def __init__(self, config: EnvConfig, pool: WorldPool | None = None) -> None:
        self.env = SearchEnv(config, world_pool=pool)
        self.rng = np.random.default_rng(0)
        _, self.info = self.env.reset(seed=0)

    def __call__(self) -> None:
        mask = self.info["action_mask"]
        action = int((self.rng.random(mask.shape) * mask).argmax())
        _, _, terminated, truncated, self.info = self.env.step(action)
        if terminated or truncated:
            _, self.info = self.env.reset()


class BatchedLoop:
    """Candidate: step a BatchedSearchEnv of N worlds (auto-reset) with random valid actions."""

    def __init__(self, config: EnvConfig, n: int, pool: WorldPool | None = None) -> None:
        self.env = BatchedSearchEnv(n, config, world_pool=pool)
        self.rng = np.random.default_rng(0)
        _, self.info = self.env.reset(seed=0)

    def __call__(self) -> None:
        mask = self.info["action_mask"]
        actions = (self.rng.random(mask.shape) * mask).argmax(axis=1)
        *_, self.info = self.env.step(actions)


def interleaved(cases: dict[str, Callable[[], None]], rounds: int, round_s: float,
                warmup_s: float = 0.0, clock: Callable[[], float] = time.perf_counter) -> dict[str, Timing]:
    """Time every case in turn, ``rounds`` times ~``round_s`` each, and keep each case's median
    seconds per call: on a shared machine load bursts then hit the baseline and the candidates
    alike instead of whichever ran during the burst. Each case first runs ``warmup_s`` seconds
    (at least one call), untimed. ``clock``: wall (perf_counter) or this process's CPU time
    (process_time, which leaves out the time other processes hold the cores)."""
    per_call: dict[str, list[float]] = {name: [] for name in cases}
    for fn in cases.values():
        t0 = clock()
        fn()
        while clock() - t0 < warmup_s:
            fn()
    for _ in range(rounds):
        for name, fn in cases.items():
            calls, t0 = 0, clock()
            while True:
                fn()
                calls += 1
                dt = clock() - t0
                if dt >= round_s:
                    break
            per_call[name].append(dt / calls)
    return {name: Timing(name, rounds, statistics.median(v), min(v)) for name, v in per_call.items()}


def _ms(t: Timing) -> str:
    return f"{t.median_s * 1e3:.3f} ms"


def _extras(config: EnvConfig, sizes: list[int], min_time_s: float, pool: WorldPool | None) -> list[str]:
    """Observation-build and reset timings, printed for context."""
    lines = []
    for n in sizes:
        loop = BatchedLoop(config, n, pool)
        rows = loop.env.rows
        prob = rows.batch.prob
        t = time_call(f"observe N={n}", functools.partial(rows.observe, prob=prob), min_time_s)
        lines.append(f"observation build, N={n:<3}: {_ms(t)} per call, "
                     f"{t.median_s / n * 1e6:.1f} us per world")
    for name, p in (("world generation", None), ("world from the pool", pool)):
        if name != "world generation" and p is None:
            continue
        env = SearchEnv(config, world_pool=p)
        seeds = iter(range(10**9))

        def reset(env: SearchEnv = env, seeds: Iterator[int] = seeds) -> None:
            env.reset(seed=next(seeds))

        t = time_call("reset", reset, min_time_s)
        lines.append(f"single reset ({name} + search state): {_ms(t)}")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64, 128, 256], help="batch sizes N")
    parser.add_argument("--warmup", type=float, default=2.0,
                        help="untimed seconds per case first (default 2): the environments' memo of "
                             "valid primitives per lattice node fills as in a training run")
    parser.add_argument("--pool", type=int, default=1024,
                        help="worlds in the shared world pool (default 1024; 0 = generate per episode)")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved timing rounds (default 7)")
    parser.add_argument("--round-time", type=float, default=0.3, help="seconds per case per round")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="time by the wall clock (default) or by this process's CPU time, steadier "
                             "on a machine shared with other work")
    parser.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    args = parser.parse_args()
    config = EnvConfig()
    config.edge_table()  # build the lattice's table once, outside the timings
    t0 = time.perf_counter()
    pool = WorldPool.generate(args.pool, seed=0, config=config.world) if args.pool > 0 else None
    pool_s = time.perf_counter() - t0
    cases: dict[str, Callable[[], None]] = {"single": SingleLoop(config, pool)}
    cases.update({f"N={n}": BatchedLoop(config, n, pool) for n in args.sizes})
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    timings = interleaved(cases, args.rounds, args.round_time, args.warmup, clock)
    base = timings["single"]
    rows = [(f"batched N={n}: env-steps incl. obs", timings[f"N={n}"], base, float(n)) for n in args.sizes]
    worlds = (f"a pool of {args.pool} worlds ({pool_s:.1f} s to generate)" if pool
              else "a world generated per episode")
    print(f"paper setting (30 x 30, paper lattice, {config.search.budget_j / 1e3:g} kJ), {worlds}; baseline: "
          f"SearchEnv.step (+ reset at episode end); rates in env-steps per {args.clock} second\n")
    report(rows, args.json)
    print(f"\nsingle env: {base.per_s:.0f} steps/s ({_ms(base)} per step); "
          "reference implementation's training loop: ~26 steps/s")
    for line in _extras(config, args.sizes, args.round_time, pool):
        print(line)
    print(f"(benchmark wall time {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
