"""``companion worlds``: generate seeded test suites of world files, and inspect world files.

    companion worlds generate --n 100 --seed 0 --out DIR [--config YAML]
    companion worlds info FILE [FILE ...]

``generate`` writes ``DIR/world_<seed>.npz`` for seeds ``seed .. seed + n - 1`` plus
``DIR/suite.json`` (the config, and each file's seed, KL and target count), then prints the KL
histogram in the paper's five bins and the KL mean / std / min / max.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from companion.cli import UsageError
from companion.worlds import WorldConfig

SUITE_MANIFEST = "suite.json"


def build_parser(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    gen = sub.add_parser("generate", help="write a seeded suite of world files and print its KL histogram")
    gen.add_argument("--n", type=int, default=100, help="number of worlds (default 100)")
    gen.add_argument("--seed", type=int, default=0, help="seed of the first world (default 0)")
    gen.add_argument("--out", type=Path, required=True, help="output folder")
    gen.add_argument("--config", type=Path, default=None,
                     help="WorldConfig YAML (default: the paper's, companion/configs/worlds.yaml)")
    info = sub.add_parser("info", help="validate world files and print a summary of each")
    info.add_argument("files", type=Path, nargs="+", help="world files")


def run(args: argparse.Namespace) -> int:
    if args.action == "generate":
        return _generate(args.n, args.seed, args.out, args.config)
    return _info(args.files)


def _load_config(path: Path | None) -> WorldConfig:
    if path is None:
        return WorldConfig()
    if not path.is_file():
        raise UsageError(f"--config {path}: no such file")
    try:
        return WorldConfig.from_yaml(path)
    except ValueError as exc:
        raise UsageError(f"--config {exc}") from None


def _generate(n: int, seed: int, out: Path, config_path: Path | None) -> int:
    from companion.core.metrics import kl_histogram, kl_summary
    from companion.worlds import generate_world, save_world

    if n < 1:
        raise UsageError(f"--n must be >= 1, got {n}")
    if seed < 0:
        raise UsageError(f"--seed must be >= 0, got {seed}")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    config = _load_config(config_path)
    records = []
    for s in range(seed, seed + n):
        try:
            world = generate_world(s, config)
        except ValueError as exc:
            raise UsageError(f"world seed {s}: {exc}") from None
        name = f"world_{s:06d}.npz"
        save_world(world, out / name)
        records.append({"file": name, "seed": s, "kl": world.kl, "n_targets": world.n_targets,
                        "tau": world.tau})
    manifest = {"seed": seed, "n": n, "config": config.to_dict(), "worlds": records}
    (out / SUITE_MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    kls = np.array([r["kl"] for r in records])
    stats = kl_summary(kls)
    targets = np.array([r["n_targets"] for r in records])
    print(f"wrote {n} worlds (seeds {seed}..{seed + n - 1}, {config.rows} x {config.cols} cells) to {out}")
    print(f"symmetric KL of prior vs ground truth ({config.kl_truth_map}):")
    print(kl_histogram(kls).format())
    print(f"KL mean {stats.mean:.3f}  std {stats.std:.3f}  min {stats.min:.3f}  max {stats.max:.3f}")
    print(f"targets per world: mean {targets.mean():.1f}  min {targets.min()}  max {targets.max()}; "
          f"pure-noise priors (tau = 0): {np.mean([r['tau'] == 0 for r in records]):.0%}")
    return 0


def _info(files: list[Path]) -> int:
    from companion.worlds import load_world

    for path in files:
        try:
            w = load_world(path)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        rows, cols = w.grid.shape
        print(f"{path}: seed {w.seed}, {rows} x {cols} cells of {w.grid.cell_m:g} m, {w.n_targets} targets, "
              f"KL {w.kl:.3f}, tau {w.tau:.2f}, start {w.start_cell}, no-fly cells {int(w.no_fly.sum())}")
    return 0
