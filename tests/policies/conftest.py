"""Shared fixtures: the shipped paper lattice's edge table, built once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.core.search import EdgeTable, build_edge_table
from companion.core.simulate import SearchConfig
from policies.env_config import EnvConfig
from primitives.lattice import Lattice

PAPER = Path(__file__).resolve().parents[2] / "primitives" / "data" / "paper.json"


@pytest.fixture(scope="session")
def table() -> EdgeTable:
    return build_edge_table(Lattice.load(PAPER))


@pytest.fixture(scope="session")
def short_config() -> EnvConfig:
    """Episodes of ~8 primitives (8 kJ) so that tests see several episode ends quickly."""
    return EnvConfig(lattice=str(PAPER), search=SearchConfig(budget_j=8000.0))
