"""A mission that flies a learned policy is checked against it before takeoff."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from companion.cli import UsageError
from companion.cli.run import load
from tests.companion.mission.mission_helpers import write_mission


def _mission(tmp_path: Path, policy_dir: Path, cell_m: float) -> Path:
    shutil.copytree(policy_dir, tmp_path / "policy")
    area = {"origin_ne_m": [-5.0, -5.0], "size_cells": [12, 12], "cell_m": cell_m}
    # the policy path is relative to the mission file, like every other path in it
    return write_mission(tmp_path, area=area, planner={"name": "learned", "params": {"policy": "policy"}})


def test_a_policy_on_the_wrong_cell_size_is_refused_before_takeoff(tmp_path: Path, ff_policy: Path) -> None:
    path = _mission(tmp_path, ff_policy, cell_m=2.5)
    with pytest.raises(UsageError, match=r"planner.*cell") as info:
        load(path)
    assert "3.333" in str(info.value)


def test_a_policy_on_its_scaled_lattice_and_cells_validates(tmp_path: Path, ff_policy: Path) -> None:
    path = _mission(tmp_path, ff_policy, cell_m=10.0 / 3.0)
    assets, planner = load(path)
    assert assets.lattice.name == "agile"
    assert planner.name == "learned"
