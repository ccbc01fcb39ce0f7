"""``companion export CHECKPOINT -o DIR``: a training checkpoint as a flyable policy folder.

    companion export runs/train_lstm/checkpoints/latest.pt -o policies/ours-lstm
    companion export runs/train_lstm -o policies/ours-lstm --force    # a run dir: its latest checkpoint

Writes DIR/policy.pt (TorchScript), DIR/golden.pt and DIR/manifest.json (policies/export.py;
its ``training`` says how the policy was trained: trainer, resolved config, git commit, env
steps, wall time, machine cores), then loads the folder back with the flight loader's checks.
Fly it with a mission's ``planner: {name: learned, params: {policy: DIR}}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from companion.cli import UsageError


def build_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", type=Path, help="a checkpoint file, or a run directory (its latest)")
    parser.add_argument("-o", "--out", type=Path, required=True, help="the policy folder to write")
    parser.add_argument("--golden-seed", type=int, default=0, help="seed of the golden episode (default 0)")
    parser.add_argument("--force", action="store_true", help="replace a policy already in the folder")


def run(args: argparse.Namespace) -> int:
    from policies.export import export_policy

    ckpt = args.checkpoint
    if ckpt.is_dir():
        ckpt = ckpt / "checkpoints" / "latest.pt" if (ckpt / "checkpoints").is_dir() else ckpt / "latest.pt"
    try:
        manifest = export_policy(ckpt, args.out, golden_seed=args.golden_seed, overwrite=args.force)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    t = manifest["training"]
    print(f"exported {manifest['variant']} policy ({manifest['core']}) to {args.out}: lattice "
          f"{manifest['lattice']['name']!r}, cells of {manifest['cell_m']:g} m, "
          f"{t['env_steps']} training steps, golden action {manifest['golden']['action']}")
    print(f"trained by {t['trainer']} in {t['wall_time_s']:g} s on {t['machine_cores']} cores, "
          f"commit {t['git_commit']}")
    return 0
