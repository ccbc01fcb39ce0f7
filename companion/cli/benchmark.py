"""``companion benchmark``: fly planners over a seeded suite of worlds; write Table 1 and Fig. 3-4.

    companion benchmark --planners all --maps 100 --seed 0 --out DIR [--workers N]
                        [--suite paper|nofly60|wide40x80|FILE.yaml]
                        [--config planners.yaml] [--world-config worlds.yaml]
                        [--sensor-config sensor.yaml] [--budget-j J] [--lattice FILE]
                        [--trajectory-map SEED] [--policy DIR] [--no-progress]

``--planners`` takes a comma-separated list of planner names (``all`` = every built-in
baseline), the shipped policies ``ours-lstm`` / ``ours-nolstm``, ``learned`` (the exported
policy folder given by ``--policy DIR``, e.g. a fresh ``companion export``), ``oracle`` (an
upper reference that cheats: it plans on the ground truth; never part of ``all``, labelled so in
the table) or external factories ``package.module:callable``. DIR receives table.md, table.csv,
results.json (every per-map result), kl_boxplot.png (Fig. 4) and trajectory.png (Fig. 3).

``--suite`` picks a shipped suite of worlds (``policies/paper_benchmark/suites/``: ``paper``, the
default and the paper's setting; ``nofly60``; ``wide40x80``) or a suite file: its world config,
budget, first seed and number of worlds. ``--world-config``, ``--budget-j``, ``--seed`` and
``--maps`` given explicitly override the suite's. Seeds other than a suite's own may be worlds
training validates on (``policies.paper_benchmark.suites`` lists the ranges): a warning says so.

A shipped learned row is named after the network it flies (``row_label`` of its manifest's
core: a policy folder flying a GRU core is the row Ours-GRU, ``ours-gru`` in table.csv's ``row``
column and results.json's ``row_labels``; the shipped ``ours-lstm`` flies an LSTM core, row
Ours-LSTM); the planner names users pass stay what they were.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from companion.cli import UsageError

OUTPUT_FILES = ("table.md", "table.csv", "results.json", "kl_boxplot.png", "trajectory.png")


def build_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--planners", default="all",
                        help="comma-separated planner names, 'all' = every built-in baseline (default all); "
                             "'oracle' adds the upper reference that plans on the ground truth")
    parser.add_argument("--suite", default=None,
                        help="suite of worlds: a shipped name (paper, nofly60, wide40x80) or a suite YAML "
                             "(default paper)")
    parser.add_argument("--maps", type=int, default=None,
                        help="number of worlds (default: the suite's, 100 for paper)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the first world (default: the suite's, 0 for paper)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="worker processes (default: the machine's cores)")
    parser.add_argument("--config", type=Path, default=None,
                        help="planner parameters YAML (default companion/configs/planners.yaml)")
    parser.add_argument("--world-config", type=Path, default=None,
                        help="WorldConfig YAML (default: the suite's)")
    parser.add_argument("--sensor-config", type=Path, default=None,
                        help="SensorConfig YAML (default: the paper's)")
    parser.add_argument("--budget-j", type=float, default=None,
                        help="energy budget per search (J; default: the suite's)")
    parser.add_argument("--lattice", type=Path, default=None,
                        help="lattice file (default primitives/data/paper.json)")
    parser.add_argument("--trajectory-map", type=int, default=None,
                        help="seed of the world drawn in trajectory.png (default: the first)")
    parser.add_argument("--policy", type=Path, default=None,
                        help="exported policy folder flown as the 'learned' row (companion export)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_planners(text: str) -> tuple[str, ...]:
    """Planner names from a comma-separated list ('all' expands); errors list the known names."""
    from companion.planners.registry import PLANNER_NAMES, check_planner_name

    names: list[str] = []
    for raw in text.split(","):
        item = raw.strip()
        if not item:
            continue
        for name in (PLANNER_NAMES if item == "all" else (item,)):
            try:
                check_planner_name(name)
            except ValueError as exc:
                raise UsageError(f"--planners: {exc}") from None
            if name not in names:
                names.append(name)
    if not names:
        raise UsageError(f"--planners: no planner named in {text!r}")
    return tuple(names)


def _load(flag: str, path: Path | None, loader: Any) -> Any:
    if path is None:
        return None
    if not path.is_file():
        raise UsageError(f"{flag} {path}: no such file")
    try:
        return loader(path)
    except ValueError as exc:
        raise UsageError(f"{flag} {exc}") from None


def make_spec(args: argparse.Namespace) -> Any:
    """The BenchmarkSpec the flags describe (every flag checked)."""
    from companion.configs import replace_config
    from companion.core.sensor import SensorConfig
    from companion.planners.config import PlannersConfig
    from companion.worlds import WorldConfig
    from policies.paper_benchmark.run import DEFAULT_LATTICE, BenchmarkSpec
    from policies.paper_benchmark.suites import DEFAULT_SUITE, load_suite, training_seed_clash

    planners = parse_planners(args.planners)
    try:
        suite = load_suite(args.suite or DEFAULT_SUITE)
    except ValueError as exc:
        raise UsageError(f"--suite: {exc}") from None
    maps = suite.maps if args.maps is None else args.maps
    first = suite.seed if args.seed is None else args.seed
    if maps < 1:
        raise UsageError(f"--maps must be >= 1, got {maps}")
    if first < 0:
        raise UsageError(f"--seed must be >= 0, got {first}")
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} exists and is not a folder")
    seeds = tuple(range(first, first + maps))
    clash = training_seed_clash(range(first, first + maps))
    if clash is not None:
        print(f"warning: worlds {first}..{first + maps - 1} include {clash}: results on them are not "
              "on unseen worlds", file=sys.stderr)
    snap = seeds[0] if args.trajectory_map is None else args.trajectory_map
    if snap not in seeds:
        raise UsageError(f"--trajectory-map {snap} is not among the world seeds {seeds[0]}..{seeds[-1]}")
    lattice = args.lattice or DEFAULT_LATTICE
    if not Path(lattice).is_file():
        raise UsageError(f"--lattice {lattice}: no such file")
    try:
        search = suite.search
        if args.budget_j is not None:
            search = replace_config(search, budget_j=args.budget_j)
    except ValueError as exc:
        raise UsageError(f"--budget-j: {exc}") from None
    learned = None
    if "learned" in planners:
        if args.policy is None:
            raise UsageError("--planners learned needs --policy DIR (an exported policy folder)")
        from companion.planners.learned import PolicyError, load_policy

        try:
            load_policy(args.policy)
        except PolicyError as exc:
            raise UsageError(f"--policy: {exc}") from None
        learned = {"policy": str(args.policy.resolve())}
    elif args.policy is not None:
        raise UsageError("--policy is the 'learned' row's policy: add learned to --planners")
    world = _load("--world-config", args.world_config, WorldConfig.from_yaml)
    return BenchmarkSpec(
        planners=planners, world_seeds=seeds, learned_params=learned,
        planner_config=_load("--config", args.config, PlannersConfig.from_yaml) or PlannersConfig.from_yaml(),
        world_config=world or suite.world,
        sensor_config=_load("--sensor-config", args.sensor_config, SensorConfig.from_yaml) or SensorConfig(),
        search=search, lattice_path=str(lattice), snapshot_seed=snap,
        suite=suite.name if world is None and args.budget_j is None else f"{suite.name}, modified",
        row_labels=learned_row_labels(planners),
    )


def learned_row_labels(planners: tuple[str, ...]) -> dict[str, str]:
    """Planner name -> row label for the shipped learned rows (``ours-lstm``, ``ours-nolstm``): the
    label of the network each flies (``PolicyManifest.row_label``, from its manifest's core, read
    without torch). The ``learned`` row (a folder of the user's) stays ``learned``; a label two rows
    would share, or an unknown core, leaves a row its planner name."""
    from companion.planners.policy_files import PolicyError, read_manifest, resolve_policy_path
    from companion.planners.registry import LEARNED_PLANNERS

    labels: dict[str, str] = {}
    for name in planners:
        if name not in LEARNED_PLANNERS or name == "learned":
            continue
        try:
            label = read_manifest(resolve_policy_path(name)).row_label
        except PolicyError as exc:
            raise UsageError(f"--planners {name}: {exc}") from None
        if label is not None:
            labels[name] = label
    taken = list(labels.values())
    return {name: label for name, label in labels.items()
            if taken.count(label) == 1 and (label == name or label not in planners)}


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from policies.paper_benchmark.run import run_benchmark

    spec = make_spec(args)
    args.out.mkdir(parents=True, exist_ok=True)
    total = len(spec.planners) * len(spec.world_seeds)
    workers = min(args.workers, total)
    print(f"benchmark: {len(spec.planners)} planners x {len(spec.world_seeds)} worlds on {workers} "
          f"worker(s): {', '.join(spec.planners)}", file=sys.stderr)
    t0 = time.perf_counter()
    with tqdm(total=total, unit="episode", disable=args.no_progress, file=sys.stderr) as bar:
        def tick(result: Any) -> None:
            bar.set_postfix_str(f"{result.planner} world {result.map_seed}", refresh=False)
            bar.update(1)

        try:
            results = run_benchmark(spec, workers, on_result=tick)
        except ValueError as exc:  # a plug-in planner's parameters, say
            raise UsageError(str(exc)) from None
    wall_s = time.perf_counter() - t0
    _write(spec, results, args.out, wall_s)
    print((args.out / "table.md").read_text())
    print(f"wrote {', '.join(OUTPUT_FILES)} to {args.out} ({wall_s:.0f} s)", file=sys.stderr)
    return 0


def _write(spec: Any, results: list[Any], out: Path, wall_s: float) -> None:
    from companion.core.search import build_edge_table
    from companion.worlds import generate_world
    from policies.paper_benchmark.figures import kl_boxplot, trajectory_figure
    from policies.paper_benchmark.report import markdown_table, summarise, write_csv, write_results
    from primitives.lattice import Lattice

    rows = summarise(results, spec.planners)
    (out / "table.md").write_text(markdown_table(rows, spec, wall_s))
    write_csv(rows, out / "table.csv", {name: spec.row_label(name) for name in spec.planners})
    write_results(results, rows, spec, out / "results.json", {"wall_s": wall_s})
    kl_boxplot(results, spec.planners, out / "kl_boxplot.png", spec.row_display)
    table = build_edge_table(Lattice.load(spec.lattice_path))
    trajectory_figure(results, generate_world(spec.snapshot_seed, spec.world_config), table,
                      out / "trajectory.png", spec.row_display)
