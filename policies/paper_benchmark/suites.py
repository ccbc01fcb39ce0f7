"""Benchmark suites: named sets of worlds a planner is judged on, shipped as YAML in ``suites/``.

``companion benchmark --suite NAME`` flies one (``paper``, the default, is the paper's
Table 1 setting; ``nofly60`` and ``wide40x80`` are validation suites on areas the paper never
flew). A suite file holds exactly::

    name: nofly60              # the file's stem
    description: "..."         # one line for the table's title
    seed: 10000                # first world seed (worlds seed, seed + 1, ...)
    maps: 30                   # default number of worlds
    budget_j: 120000.0         # energy budget per search (J)
    world: {...}               # companion.worlds.WorldConfig keys; missing ones are the paper's

Unknown or missing keys, values of the wrong type and a seed range that meets training's (below)
are errors naming the file and the key.

Seed ranges: who may use which world seeds, so that nobody tunes on the benchmark's worlds.

* Every suite owns ``SUITE_SEED_SPAN`` world seeds from its ``seed``: paper 0-4999, nofly60
  10000-14999, wide40x80 20000-24999 (``--seed`` / ``--maps`` choose worlds inside that range;
  results quoted for a suite come from its default seed).
* Training validates (and picks checkpoints) on ``TRAINING_SEED_RANGES``: the A3C runs'
  hand-picked validation worlds 5000-5099 / 6000-6099 / 7000-7099 (``policies/SHIPPED.md``) and
  the PPO trainer's ``ppo.validation_seed`` worlds (default 900000 on,
  ``policies.train.config.PPOConfig``). A suite's range may not meet them (``load_suite``
  refuses it), nor may a shipped training config's validation worlds meet a suite's (tested).
* Training worlds themselves are drawn by the environment's generator, uniform over
  [0, 2**31 - 1) (``policies.env_core``): a run of E episodes plays a given benchmark world
  with probability about E / 2**31 (3e-5 for the shipped runs' ~56k episodes); and its world
  *configuration* (area, no-fly zones) is a draw of ``env.scenario``, not a suite file.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from companion.core.simulate import SearchConfig
from companion.worlds import WorldConfig

SUITE_DIR = Path(__file__).resolve().parent / "suites"
DEFAULT_SUITE = "paper"
SUITE_SEED_SPAN = 5000  # world seeds each suite owns, from its seed
SUITE_KEYS = ("name", "description", "seed", "maps", "budget_j", "world")

# World seeds training plays on purpose (validation, checkpoint picks): (first, stop, who).
TRAINING_SEED_RANGES: tuple[tuple[int, int, str], ...] = (
    (5000, 7100, "the A3C runs' validation worlds 5000-5099 / 6000-6099 / 7000-7099"),
    (900_000, 1_000_000, "the PPO trainer's validation worlds (ppo.validation_seed, default 900000)"),
)


@dataclass(frozen=True)
class Suite:
    """One benchmark suite (module docstring); ``path`` is the file it came from."""

    name: str
    description: str
    seed: int
    maps: int
    budget_j: float
    world: WorldConfig = field(default_factory=WorldConfig)
    path: Path | None = None

    @property
    def search(self) -> SearchConfig:
        """The episode settings: the suite's budget, the default altitude and found threshold."""
        return SearchConfig(budget_j=self.budget_j)

    @property
    def seed_range(self) -> range:
        """The world seeds this suite owns."""
        return range(self.seed, self.seed + SUITE_SEED_SPAN)


def training_seed_clash(seeds: range) -> str | None:
    """Which of training's seed ranges ``seeds`` meets (None when none)."""
    for first, stop, who in TRAINING_SEED_RANGES:
        if seeds.start < stop and first < seeds.stop:
            return f"{who} ({first}-{stop - 1})"
    return None


def suite_names() -> list[str]:
    """The shipped suites, sorted."""
    return sorted(p.stem for p in SUITE_DIR.glob("*.yaml"))


def suite_path(ref: str | Path) -> Path:
    """A suite file: a path, or the name of a shipped suite (ValueError listing them)."""
    path = Path(ref)
    if path.suffix in (".yaml", ".yml") or "/" in str(ref):
        if not path.is_file():
            raise ValueError(f"no suite file at {path}")
        return path
    shipped = SUITE_DIR / f"{ref}.yaml"
    if not shipped.is_file():
        raise ValueError(f"no suite named {str(ref)!r} (shipped: {', '.join(suite_names())})")
    return shipped


def load_suite(ref: str | Path) -> Suite:
    """Read and check a suite file or a shipped suite by name (ValueError naming the problem)."""
    path = suite_path(ref)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not YAML ({exc})") from None
    suite = suite_from_dict(data, str(path))
    if suite.name != path.stem:
        raise ValueError(f"{path}: name {suite.name!r} must be the file's stem {path.stem!r}")
    return Suite(suite.name, suite.description, suite.seed, suite.maps, suite.budget_j, suite.world, path)


def suite_from_dict(data: Any, where: str = "suite") -> Suite:
    """A Suite from a parsed mapping (module docstring); ValueError naming ``where`` and the key."""
    if not isinstance(data, typing.Mapping):
        raise ValueError(f"{where}: a suite must be a mapping, got {type(data).__name__}")
    unknown = sorted(str(k) for k in data if k not in SUITE_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown suite key(s) {unknown} (known: {list(SUITE_KEYS)})")
    missing = [k for k in SUITE_KEYS if k not in data]
    if missing:
        raise ValueError(f"{where}: suite lacks {missing}")
    name, description = data["name"], data["description"]
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str) or not value.strip():
            raise ValueError(f"{where}: suite {key} must be a non-empty string, got {value!r}")
    seed, maps = _integer(data, "seed", 0, where), _integer(data, "maps", 1, where)
    if maps > SUITE_SEED_SPAN:
        raise ValueError(f"{where}: suite maps must be <= {SUITE_SEED_SPAN} (the seeds a suite owns), "
                         f"got {maps}")
    budget = data["budget_j"]
    if isinstance(budget, bool) or not isinstance(budget, int | float) or not (math.isfinite(budget)
                                                                              and budget > 0):
        raise ValueError(f"{where}: suite budget_j must be positive joules, got {budget!r}")
    world_data = data["world"]
    if world_data is None:
        world_data = {}
    if not isinstance(world_data, typing.Mapping):
        raise ValueError(f"{where}: suite world must be a mapping of WorldConfig keys, got {world_data!r}")
    world = WorldConfig.from_dict(world_data, where=f"{where}: world")
    clash = training_seed_clash(range(seed, seed + SUITE_SEED_SPAN))
    if clash is not None:
        raise ValueError(f"{where}: suite seeds {seed}-{seed + SUITE_SEED_SPAN - 1} meet {clash}: "
                         "benchmark worlds must be worlds training never validates on")
    return Suite(name, description, seed, maps, float(budget), world)


def _integer(data: typing.Mapping[str, Any], key: str, low: int, where: str) -> int:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{where}: suite {key} must be an integer >= {low}, got {value!r}")
    return value
