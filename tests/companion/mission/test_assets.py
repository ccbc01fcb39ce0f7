"""Loading what a mission names: priors from worlds and maps, cross-checks, feasibility, validate facts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.mission.config.mission_config import MissionConfigError, load_mission
from companion.mission.core.assets import describe, feasibility_problems, make_planner, start_node_ne_m
from companion.worlds import WorldConfig, generate_world, save_world
from tests.companion.mission.mission_helpers import CELL_M, small_assets, write_mission


def _world(tmp_path: Path, rows: int = 12, origin: float = -5.0) -> Path:
    cfg = WorldConfig(
        rows=rows, cols=12, cell_m=CELL_M, origin_n_m=origin, origin_e_m=-5.0, no_fly_rects=((0, 0, 2, 2),)
    )
    path = tmp_path / "world.npz"
    save_world(generate_world(4, cfg), path)
    return path


def test_world_prior_and_no_fly_cells(tmp_path: Path) -> None:
    _world(tmp_path)
    a = small_assets(tmp_path, prior={"world": "world.npz", "uniform": None})
    assert a.prior.shape == (12, 12) and a.world_seed == 4
    assert a.obstacles[:2, :2].all() and a.obstacles.sum() == 4
    assert not a.prior.flags.writeable
    # the search starts on the free cell nearest home, never in a no-fly cell
    start = start_node_ne_m(a, (-5.0, -5.0))
    assert not a.obstacles[tuple(a.grid.cell_of(start))]


def test_world_of_another_grid_is_refused(tmp_path: Path) -> None:
    _world(tmp_path, rows=10)
    with pytest.raises(MissionConfigError, match=r"prior\.world: .*world\.npz has grid"):
        small_assets(tmp_path, prior={"world": "world.npz", "uniform": None})


@pytest.mark.parametrize(
    ("array", "needle"),
    [
        (np.full((11, 12), 0.3), "shape"),
        (np.full((12, 12), 1.0), "probability"),
        (np.full((12, 12), 3, dtype=np.int64), "float array"),
    ],
)
def test_bad_prior_maps_are_refused(tmp_path: Path, array: np.ndarray, needle: str) -> None:
    np.save(tmp_path / "p.npy", array)
    with pytest.raises(MissionConfigError, match=needle):
        small_assets(tmp_path, prior={"map": "p.npy", "uniform": None})


def test_not_a_npy_file(tmp_path: Path) -> None:
    (tmp_path / "p.npy").write_text("hello")
    with pytest.raises(MissionConfigError, match=r"prior\.map"):
        small_assets(tmp_path, prior={"map": "p.npy", "uniform": None})


def test_not_a_lattice_file(tmp_path: Path) -> None:
    (tmp_path / "lat.json").write_text("{}")
    with pytest.raises(MissionConfigError, match=r"lattice: .*lat\.json"):
        small_assets(tmp_path, lattice="lat.json")


def test_unknown_planner_names_the_key(tmp_path: Path) -> None:
    c = load_mission(write_mission(tmp_path, planner={"name": "telepathy"}))
    with pytest.raises(MissionConfigError, match=r"planner: .*telepathy"):
        make_planner(c)


def test_feasibility_and_description(tmp_path: Path) -> None:
    a = small_assets(tmp_path)
    assert feasibility_problems(a) == []
    text = "\n".join(describe(a))
    assert "12 x 12 cells" in text and "footprint 3 x 3" in text and "agile" in text
    tiny = small_assets(tmp_path, energy={"budget_j": 1000.0, "reserve_j": 500.0})
    assert any("energy.budget_j" in p for p in feasibility_problems(tiny))


def test_lattice_identity_is_computed_on_the_ground(tmp_path: Path) -> None:
    # The first checkpoint in flight needs the lattice's content hash (a lazy ~60 ms of pure
    # Python): computed there, it held the 50 Hz setpoint stream up past 100 ms.
    a = small_assets(tmp_path)
    assert "identity" in vars(a.lattice)
    assert len(a.lattice.identity) == 64
