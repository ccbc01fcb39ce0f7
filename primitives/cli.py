"""`python -m primitives build|info|plot`: build a lattice from a config, describe it, draw it."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from primitives.config import ConfigError, load_config
from primitives.fileformat import LatticeFormatError
from primitives.lattice import Lattice


def _build(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from primitives.build import build_lattice

    config = load_config(args.config)
    with tqdm(total=config.n_vertices, desc=f"lattice {config.name}", unit="vertex",
              disable=args.quiet, file=sys.stderr) as bar:
        def on_vertex(k: int, d: float) -> None:
            bar.update(k - bar.n)
            bar.set_postfix(dispersion=f"{d:.4g}")

        lattice = build_lattice(config, on_vertex)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    lattice.save(out)
    s = lattice.summary()
    print(f"wrote {out}: {s['n_vertices']} vertices, {s['n_edges']} edges, "
          f"dispersion {s['dispersion']['final']:.6g}, identity {s['identity'][:12]}")
    return 0


def _format_info(s: dict[str, Any]) -> str:
    epv, dur, disp = s["edges_per_vertex"], s["duration_s"], s["displacement_m"]
    lim = s["limits"]
    lines = [
        f"lattice        {s['name']}  (identity {s['identity']})",
        f"model          dims={s['dims']} q={s['q']} rho={s['rho']:g} tiling={s['tiling']} "
        f"tile_size_m={s['tile_size_m']}",
        f"limits         v_max={lim['v_max_m_s']:g} m/s  a_max={lim['a_max_m_s2']:g} m/s^2  "
        f"t_max={lim['t_max_s']:g} s",
        f"vertices       {s['n_vertices']}",
        f"edges          {s['n_edges']}  (per vertex min {epv['min']} / median {epv['median']:g} / "
        f"max {epv['max']}; action table width {s['max_edges_per_vertex']})",
        f"connected      {'strongly' if s['strongly_connected'] else 'NOT strongly connected'}",
        f"durations      {dur['min']:.3f} .. {dur['max']:.3f} s (mean {dur['mean']:.3f})",
        f"displacements  {disp['min']:.3f} .. {disp['max']:.3f} m (mean {disp['mean']:.3f})",
        f"dispersion     {s['dispersion']['final']:.6g} (first {s['dispersion']['history'][0]:.6g})",
    ]
    return "\n".join(lines)


def _info(args: argparse.Namespace) -> int:
    s = Lattice.load(args.file).summary()
    print(json.dumps(s, indent=2) if args.json else _format_info(s))
    return 0


def _plot(args: argparse.Namespace) -> int:
    from primitives.plot import plot_lattice

    lattice = Lattice.load(args.file)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_lattice(lattice, out, vertex=args.vertex)
    print(f"wrote {out}")
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m primitives", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build a lattice from a YAML config")
    b.add_argument("config", help="lattice config (YAML), e.g. primitives/configs/paper.yaml")
    b.add_argument("-o", "--output", required=True, help="lattice file to write (JSON)")
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=_build)
    i = sub.add_parser("info", help="describe a lattice file")
    i.add_argument("file")
    i.add_argument("--json", action="store_true", help="machine-readable output")
    i.set_defaults(func=_info)
    p = sub.add_parser("plot", help="draw a lattice's edges and dispersion history")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.add_argument("--vertex", type=int, default=0, help="vertex whose edges are drawn (default 0)")
    p.set_defaults(func=_plot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, LatticeFormatError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
