"""Shared helpers of the mission tests: small mission files, worlds, assets and detection messages."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from companion.core.detections import DetectionMessage, encode
from companion.core.frames import GridSpec
from companion.mission.config.mission_config import load_mission
from companion.mission.core.assets import MissionAssets, load_assets

CELL_M = 2.5
SMALL_AREA = {"origin_ne_m": [-5.0, -5.0], "size_cells": [12, 12], "cell_m": CELL_M}
SMALL_GRID = GridSpec((12, 12), CELL_M, (-5.0, -5.0))


def write_mission(folder: Path, **overrides: Any) -> Path:
    """A small valid mission file in folder (uniform prior unless overridden); returns its path."""
    data: dict[str, Any] = {
        "area": dict(SMALL_AREA),
        "altitude_m": 10.0,
        "prior": {"uniform": 0.3},
        "energy": {"budget_j": 30000.0, "reserve_j": 3000.0},
        "zenoh": {"listen": ["tcp/127.0.0.1:17001"]},
        "log_dir": str(folder / "run"),
    }
    for key, value in overrides.items():
        if value is None:
            data.pop(key, None)
        elif isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    path = folder / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def small_assets(folder: Path, **overrides: Any) -> MissionAssets:
    return load_assets(load_mission(write_mission(folder, **overrides)))


def frame(
    grid: GridSpec = SMALL_GRID,
    *,
    vehicle_id: str = "uav1",
    seq: int = 0,
    t_s: float = 10.0,
    pose_ne_m: tuple[float, float] = (5.0, 5.0),
    z: int = 1,
    u: float = 0.05,
    cells: np.ndarray | None = None,
) -> DetectionMessage:
    """A detection message over the 3 x 3 cells around the pose (clipped to the grid)."""
    if cells is None:
        centre = grid.cell_of(np.asarray(pose_ne_m))
        offsets = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)])
        cells = centre + offsets
        cells = cells[grid.contains_cells(cells)]
    k = cells.shape[0]
    return DetectionMessage(
        vehicle_id=vehicle_id,
        camera_id="down0",
        seq=seq,
        capture_time_s=t_s,
        pose_ned_m=(pose_ne_m[0], pose_ne_m[1], -10.0),
        yaw_rad=0.0,
        altitude_m=10.0,
        grid=grid,
        cells=np.asarray(cells, dtype=np.int64),
        z=np.full(k, z, dtype=np.uint8),
        error_rate=np.full(k, u),
    )


def payload(**kw: Any) -> bytes:
    return encode(frame(**kw))


class FirstValid:
    """A minimal planner for tests: the first valid action (the registry's planners are tested elsewhere)."""

    name = "first_valid"

    def reset(self, seed: int | None = None) -> None:
        pass

    def choose(self, ctx: Any) -> int:
        return int(ctx.valid_actions()[0])


class TooSlow(FirstValid):
    """A planner that can never meet a decision deadline (the daemon must give the search up)."""

    name = "too_slow"

    def choose(self, ctx: Any) -> int:
        time.sleep(5.0)
        return super().choose(ctx)


def too_slow(params: Any = None) -> TooSlow:
    """Registry plug-in factory (``tests.companion.mission.mission_helpers:too_slow``)."""
    return TooSlow()


class EchoReserve(FirstValid):
    """Answers the context's reserve_j in whole joules (shows what a planner process was sent)."""

    name = "echo_reserve"

    def choose(self, ctx: Any) -> int:
        return round(float(ctx.reserve_j))


def echo_reserve(params: Any = None) -> EchoReserve:
    """Registry plug-in factory (``tests.companion.mission.mission_helpers:echo_reserve``)."""
    return EchoReserve()
