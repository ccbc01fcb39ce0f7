"""The flight-side learned planner: valid actions through the PlanningContext, state, factories."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.core.search import build_edge_table
from companion.core.sensor import SensorModel
from companion.core.simulate import SearchBatch, SearchConfig
from companion.planners.base import NoValidActionError, Planner
from companion.planners.config import PlannersConfig
from companion.planners.context import batch_context
from companion.planners.learned import LearnedPlanner, PolicyError, learned_planner, load_policy
from companion.planners.registry import check_planner_name, display_name, make_planner
from companion.worlds import WorldConfig, generate_world
from primitives.lattice import Lattice
from tests.policies.train.conftest import AGILE, PAPER, REPO


def _fly(planner: Planner, lattice_path: Path, cell_m: float, seed: int, budget_j: float) -> list[int]:
    """One simulated search flown by the planner; returns the actions (each checked valid)."""
    world = generate_world(seed, WorldConfig(cell_m=cell_m))
    table = build_edge_table(Lattice.load(lattice_path))
    batch = SearchBatch([world], table, SensorModel(), [np.random.default_rng(seed)],
                        SearchConfig(budget_j=budget_j))
    planner.reset(seed)
    actions: list[int] = []
    while True:
        mask = batch.valid_mask()[0]
        if not mask.any():
            return actions
        ctx = batch_context(batch, 0, mask, step=len(actions), previous_action=actions[-1] if actions else -1)
        a = planner.choose(ctx)
        assert mask[a], f"planner chose invalid action {a}"
        batch.step([a])
        actions.append(a)


@pytest.mark.parametrize("variant", ["gru", "ff"])
def test_flies_a_whole_search_with_valid_actions(variant: str, request: pytest.FixtureRequest) -> None:
    planner = LearnedPlanner(load_policy(request.getfixturevalue(f"{variant}_policy")))
    assert isinstance(planner, Planner)
    actions = _fly(planner, PAPER, 1.0, seed=4, budget_j=8000.0)
    assert len(actions) >= 3
    assert _fly(planner, PAPER, 1.0, seed=4, budget_j=8000.0) == actions, "deterministic after reset"


@pytest.mark.parametrize("variant", ["gru", "ff"])
def test_sampling_is_valid_and_reproducible_per_seed(variant: str, request: pytest.FixtureRequest) -> None:
    folder = request.getfixturevalue(f"{variant}_policy")
    planner = learned_planner({"policy": str(folder), "sample": True})
    first = _fly(planner, PAPER, 1.0, seed=4, budget_j=8000.0)
    assert _fly(planner, PAPER, 1.0, seed=4, budget_j=8000.0) == first, "same reset seed, same draws"
    greedy = LearnedPlanner(load_policy(folder))
    differs = [_fly(planner, PAPER, 1.0, s, 8000.0) != _fly(greedy, PAPER, 1.0, s, 8000.0) for s in (4, 5)]
    assert any(differs), "sampling a barely trained policy departs from its argmax"


def test_flies_the_agile_lattice_on_cells_of_ten_thirds_metres(gru_policy: Path) -> None:
    planner = LearnedPlanner(load_policy(gru_policy))
    paper = _fly(planner, PAPER, 1.0, seed=2, budget_j=8000.0)
    agile = _fly(planner, AGILE, 10.0 / 3.0, seed=2, budget_j=8000.0 * (10.0 / 3.0) ** 2)
    assert planner.scale == pytest.approx(10.0 / 3.0)
    assert len(agile) >= 3
    # The same world in cells, the same lattice in cells: the same first observation, the same decision.
    assert agile[0] == paper[0]


def test_refuses_to_fly_a_mismatched_map_before_choosing(gru_policy: Path) -> None:
    planner = LearnedPlanner(load_policy(gru_policy))
    with pytest.raises(PolicyError, match="cells per tile"):
        _fly(planner, AGILE, 1.0, seed=2, budget_j=8000.0)


def test_recurrent_state_is_carried_and_reset(gru_policy: Path) -> None:
    planner = LearnedPlanner(load_policy(gru_policy))
    world = generate_world(1)
    table = build_edge_table(Lattice.load(PAPER))
    batch = SearchBatch([world], table, SensorModel(), [np.random.default_rng(1)])
    planner.reset()
    ctx = batch_context(batch, 0)
    planner.choose(ctx)
    carried = planner._state.clone()
    assert carried.abs().sum() > 0
    planner.choose(ctx)
    assert not np.allclose(planner._state.numpy(), carried.numpy()), "the state evolves between decisions"
    planner.reset()
    assert not planner._state.any()


def test_no_valid_action_raises_the_planner_error(gru_policy: Path) -> None:
    planner = LearnedPlanner(load_policy(gru_policy))
    batch = SearchBatch([generate_world(1)], build_edge_table(Lattice.load(PAPER)), SensorModel(),
                        [np.random.default_rng(1)])
    ctx = batch_context(batch, 0, np.zeros(80, dtype=bool))
    with pytest.raises(NoValidActionError):
        planner.choose(ctx)


def test_factories_and_their_errors(gru_policy: Path) -> None:
    planner = learned_planner({"policy": str(gru_policy)})
    assert planner.name == "learned" and planner.policy.recurrent
    via_registry = make_planner("companion.planners.learned:learned_planner", {"policy": str(gru_policy)})
    assert isinstance(via_registry, LearnedPlanner)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['polcy'\]"):
        learned_planner({"polcy": "x"})
    with pytest.raises(ValueError, match=r"give params\.policy"):
        learned_planner({})
    with pytest.raises(ValueError, match=r"params\.sample must be true or false"):
        learned_planner({"policy": str(gru_policy), "sample": "yes"})
    with pytest.raises(PolicyError, match="no shipped policy of that name"):
        learned_planner({"policy": "ours-nosuch"})


def test_registry_names_for_the_benchmark_and_the_daemon(gru_policy: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """``learned`` takes a folder (a mission's ``planner: {name: learned, params: {policy: DIR}}``);
    ``ours-lstm`` / ``ours-nolstm`` are the shipped folders (the benchmark rows), which ignore the
    baselines' PlannersConfig the benchmark hands every registry name."""
    import companion.planners.policy_files as policy_files  # resolve_policy_path reads it there

    check_planner_name("ours-lstm")
    assert display_name("ours-lstm") == "Ours-LSTM" and display_name("ours-nolstm") == "Ours-noLSTM"
    assert isinstance(make_planner("learned", {"policy": str(gru_policy)}), LearnedPlanner)
    monkeypatch.setattr(policy_files, "SHIPPED_POLICIES", tmp_path)
    with pytest.raises(PolicyError, match="no shipped policy of that name"):
        make_planner("ours-lstm", PlannersConfig())
    shutil.copytree(gru_policy, tmp_path / "ours-lstm")
    planner = make_planner("ours-lstm", PlannersConfig())
    assert isinstance(planner, LearnedPlanner) and planner.name == "ours-lstm"
    with pytest.raises(ValueError, match="ours-nolstm"):
        check_planner_name("ours-gru")


@pytest.mark.integration
def test_flight_path_does_not_import_the_training_code(gru_policy: Path) -> None:
    code = ("import sys; from companion.planners.learned import load_policy; "
            f"load_policy({str(gru_policy)!r}); "
            "bad = sorted(m for m in sys.modules if m == 'policies' or m.startswith('policies.')); "
            "print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
