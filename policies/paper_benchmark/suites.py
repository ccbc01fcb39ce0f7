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

import dataclasses
from pathlib import Path
from typing import Annotated, Any

import pydantic.dataclasses
from pydantic import Field, model_validator

from companion.configs import CONFIG, Integer, Positive, Section, Text, load_config, load_yaml_mapping
from companion.core.simulate import SearchConfig
from companion.worlds import WorldConfig

SUITE_DIR = Path(__file__).resolve().parent / "suites"
DEFAULT_SUITE = "paper"
SUITE_SEED_SPAN = 5000  # world seeds each suite owns, from its seed

# World seeds training plays on purpose (validation, checkpoint picks): (first, stop, who).
TRAINING_SEED_RANGES: tuple[tuple[int, int, str], ...] = (
    (5000, 7100, "the A3C runs' validation worlds 5000-5099 / 6000-6099 / 7000-7099"),
    (900_000, 1_000_000, "the PPO trainer's validation worlds (ppo.validation_seed, default 900000)"),
)

NonEmptyText = Annotated[Text, Field(min_length=1, pattern=r"\S")]


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class Suite:
    """One benchmark suite (module docstring); ``path`` is the file it came from (not a key)."""

    name: NonEmptyText
    description: NonEmptyText
    seed: Annotated[Integer, Field(ge=0)]
    maps: Annotated[Integer, Field(ge=1, le=SUITE_SEED_SPAN)]
    budget_j: Positive
    world: Section[WorldConfig]
    path: Path | None = dataclasses.field(default=None, init=False, compare=False)

    @model_validator(mode="after")
    def _seeds_apart_from_training(self) -> Suite:
        clash = training_seed_clash(self.seed_range)
        if clash is not None:
            raise ValueError(f"suite seeds {self.seed}-{self.seed + SUITE_SEED_SPAN - 1} meet {clash}: "
                             "benchmark worlds must be worlds training never validates on")
        return self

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
    suite = suite_from_dict(load_yaml_mapping(path), str(path))
    if suite.name != path.stem:
        raise ValueError(f"{path}: name {suite.name!r} must be the file's stem {path.stem!r}")
    object.__setattr__(suite, "path", path)  # where it came from: not a key of the file
    return suite


def suite_from_dict(data: Any, where: str = "suite") -> Suite:
    """A Suite from a parsed mapping (module docstring); one-line ValueError naming ``where`` and the key."""
    return load_config(Suite, data, where)
