"""The umbrella command line: ``companion <subcommand> ...``.

Each subcommand lives in its own module exposing::

    def build_parser(parser: argparse.ArgumentParser) -> None   # add the flags
    def run(args: argparse.Namespace) -> int                     # do it, return exit code

and is imported only when it is invoked, so ``companion run`` (the flight path) never imports
training or simulation code. To add a subcommand, add one row to ``SUBCOMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from companion import __version__

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("companion.cli.demo", "run the best end-to-end job that exists (the README's main job)"),
    "worlds": ("companion.cli.worlds", "generate seeded world suites (KL histogram) and inspect world files"),
    "train": ("companion.cli.train", "train the learned planner (PPO or A3C, as the config says)"),
    "export": ("companion.cli.export", "export a checkpoint as a flyable policy (export CKPT -o DIR)"),
    "benchmark": ("companion.cli.benchmark", "fly planners over a seeded world suite: Table 1, Fig. 3-4"),
    "run": ("companion.cli.run", "fly a search mission (--connection URL --config mission.yaml)"),
    "validate": ("companion.cli.run", "check a mission file without flying (companion validate FILE)"),
    "replay": ("companion.cli.replay", "rebuild a mission's belief from detections.rec, redraw it (LOGDIR)"),
    "watch": ("companion.cli.watch", "live one-line view of a vehicle from Zenoh (--vehicle-id ID)"),
    "keys": ("companion.net.keys", "make a demo CA and Zenoh mTLS certificates (keys init DIR)"),
}


# a package that only an extra installs -> that extra (pyproject.toml; README "Which install"), and
# the subcommands that need a whole extra (export imports policies.env, so gymnasium, as train does)
EXTRA_OF: dict[str, str] = {"torch": "learned", "gymnasium": "train", "tensorboard": "train", "ray": "ray",
                            "mavsdk": "dev"}
SUBCOMMAND_EXTRA: dict[str, str] = {"train": "train", "export": "train"}


def missing_extra(exc: ModuleNotFoundError, subcommand: str | None = None) -> str | None:
    """The one-line error for a missing package that an extra installs, naming the subcommand's extra
    where it has one (None: not such a package)."""
    root = (exc.name or "").partition(".")[0]
    if root not in EXTRA_OF:
        return None
    extra = SUBCOMMAND_EXTRA.get(subcommand or "", EXTRA_OF[root])
    return f"needs {root}, which is not installed: pip install '.[{extra}]' (after pip install torch==2.13.0)"


class UsageError(Exception):
    """Bad input from the user: printed as 'companion: error: ...' with exit code 2."""


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="companion",
        description="UAV active target search: planners, benchmark, training and the mission daemon.",
    )
    parser.add_argument("--version", action="version", version=f"companion {__version__}")
    lines = [f"  {name:<12} {help_}" for name, (_, help_) in SUBCOMMANDS.items()]
    parser.epilog = "subcommands:\n" + "\n".join(lines)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("subcommand", choices=sorted(SUBCOMMANDS), metavar="SUBCOMMAND")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0].startswith("-"):
        top.parse_args(argv)  # handles --help / --version, errors on anything else
        top.print_help()
        return 2
    name = argv[0]
    if name not in SUBCOMMANDS:
        top.parse_args(argv[:1])  # argparse prints the choices and exits 2
        return 2
    module_name, help_ = SUBCOMMANDS[name]
    try:
        module = importlib.import_module(module_name)
        parser = argparse.ArgumentParser(prog=f"companion {name}", description=help_)
        module.build_parser(parser)
        args = parser.parse_args(argv[1:])
        return int(module.run(args))
    except ModuleNotFoundError as exc:
        hint = missing_extra(exc, name)
        if hint is None:
            raise
        print(f"companion {name}: error: {hint}", file=sys.stderr)
        return 2
    except UsageError as exc:
        print(f"companion {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"companion {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
