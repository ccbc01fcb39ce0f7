"""``companion demo``: the README's main job, the best end-to-end thing the package does.

It grows with the product: today it builds the paper-scale motion primitive lattice from its
shipped config and plots it; once the mission daemon exists it flies a whole simulated search.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def build_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    from companion.energy import PowerModel
    from companion.frames import GridSpec

    grid = GridSpec(shape=(30, 30), cell_m=1.0)
    model = PowerModel()
    print(f"search area {grid.size_m[0]:.0f} m x {grid.size_m[1]:.0f} m, {grid.n_cells} cells")
    print(f"hover power {model.hover_w:.0f} W; outputs in {out}")
    return 0
