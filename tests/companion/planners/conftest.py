"""Shared fixtures of the planner tests: the shipped lattice's edge table and small searches."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from companion.core.search import EdgeTable, build_edge_table
from companion.core.sensor import SensorModel
from companion.core.simulate import SearchBatch, SearchConfig
from companion.planners.base import PlanningContext
from companion.planners.context import batch_context
from companion.worlds import World, WorldConfig, generate_world
from primitives.lattice import Lattice

PAPER = Path(__file__).resolve().parents[3] / "primitives" / "data" / "paper.json"
SMALL = WorldConfig(rows=16, cols=16, targets_min=3, targets_max=6)


@pytest.fixture(scope="session")
def table() -> EdgeTable:
    return build_edge_table(Lattice.load(PAPER))


def small_world(seed: int, **overrides: object) -> World:
    """A 16 x 16 world (optionally with other WorldConfig fields)."""
    return generate_world(seed, dataclasses.replace(SMALL, **overrides))  # type: ignore[arg-type]


def new_batch(world: World, table: EdgeTable, budget_j: float = 20_000.0) -> SearchBatch:
    return SearchBatch([world], table, SensorModel(), [np.random.default_rng(world.seed)],
                       SearchConfig(budget_j=budget_j))


ContextFactory = Callable[..., tuple[SearchBatch, PlanningContext]]


@pytest.fixture
def make_context(table: EdgeTable) -> ContextFactory:
    """(batch, context) of a small world after ``steps`` random primitives."""

    def make(seed: int = 0, steps: int = 0, budget_j: float = 20_000.0, **world: object) -> tuple[
            SearchBatch, PlanningContext]:
        batch = new_batch(small_world(seed, **world), table, budget_j)
        rng = np.random.default_rng(seed + 1000)
        for _ in range(steps):
            mask = batch.valid_mask()[0]
            batch.step([int(rng.choice(np.flatnonzero(mask)))])
        return batch, batch_context(batch, 0)

    return make
