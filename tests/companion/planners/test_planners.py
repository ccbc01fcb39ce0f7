"""Every planner: valid choices, untouched contexts, seeded determinism, clear end of search."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.core.search import EdgeTable
from companion.planners import NoValidActionError, Planner, PlanningContext
from companion.planners.context import batch_context
from companion.planners.registry import PLANNER_NAMES, make_planner
from tests.companion.planners.conftest import ContextFactory, new_batch, small_world

ARRAYS = ("belief", "prior", "coverage", "obstacles", "valid", "position_ne_m")
FAST = {"cmaes": {"population": 16, "max_generations": 5}, "dp": {"beam_per_action": 1}}


def _planner(name: str) -> Planner:
    return make_planner(name, FAST.get(name))


def _writable_copy(ctx: PlanningContext) -> PlanningContext:
    return dataclasses.replace(ctx, **{k: getattr(ctx, k).copy() for k in ARRAYS})


@pytest.mark.parametrize("name", PLANNER_NAMES)
def test_planner_flies_valid_primitives_and_never_touches_the_context(name: str, table: EdgeTable) -> None:
    planner = _planner(name)
    assert isinstance(planner, Planner) and planner.name == name
    planner.reset(7)
    batch = new_batch(small_world(2, random_no_fly=1), table, budget_j=9_000.0)
    steps = 0
    while (mask := batch.valid_mask()[0]).any():
        ctx = _writable_copy(batch_context(batch, 0, mask, step=steps))
        before = {k: getattr(ctx, k).copy() for k in ARRAYS}
        action = planner.choose(ctx)
        assert isinstance(action, int) and mask[action], f"{name} chose invalid action {action}"
        for k in ARRAYS:
            np.testing.assert_array_equal(getattr(ctx, k), before[k], err_msg=f"{name} modified ctx.{k}")
        batch.step([action])
        steps += 1
    assert steps >= 5


@pytest.mark.parametrize("name", PLANNER_NAMES)
def test_planner_is_deterministic_for_a_seed(name: str, make_context: ContextFactory) -> None:
    _, ctx = make_context(seed=6, steps=3)
    choices = []
    for _ in range(2):
        planner = _planner(name)
        planner.reset(11)
        choices.append(planner.choose(ctx))
    assert choices[0] == choices[1]


@pytest.mark.parametrize("name", PLANNER_NAMES)
def test_planner_raises_when_nothing_is_valid(name: str, make_context: ContextFactory) -> None:
    _, ctx = make_context(seed=1)
    spent = dataclasses.replace(ctx, valid=np.zeros_like(ctx.valid))
    planner = _planner(name)
    planner.reset(0)
    with pytest.raises(NoValidActionError, match="no valid primitive at vertex"):
        planner.choose(spent)


def test_random_planner_spreads_over_the_valid_actions(make_context: ContextFactory) -> None:
    _, ctx = make_context(seed=2)
    planner = make_planner("random")
    planner.reset(3)
    picks = np.array([planner.choose(ctx) for _ in range(400)])
    valid = np.flatnonzero(ctx.valid)
    assert set(picks.tolist()) <= set(valid.tolist())
    assert len(set(picks.tolist())) > 0.8 * valid.size
