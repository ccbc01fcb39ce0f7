"""Mission steps from stored items and the runner's progress (pure; the vehicle moved by hand)."""

from __future__ import annotations

import math

import pytest

from companion.core.frames import ned_to_geodetic
from sitl_stub import dynamics as dyn
from sitl_stub.config import DEFAULT_HOME
from sitl_stub.mission import MissionItem
from sitl_stub.mission_flight import MissionRunner, StepKind, steps_from_items

HOME = (0.0, 0.0, -2.0)  # home 2 m above the origin


def it(
    seq: int, cmd: int, n: float = 0.0, e: float = 0.0, z: float = 10.0, frame: int = 6, **p: float
) -> MissionItem:
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *DEFAULT_HOME)
    x, y = (round(lat * 1e7), round(lon * 1e7)) if (n or e) else (0, 0)
    return MissionItem(
        seq, frame, cmd, 0, 1, p.get("p1", 0.0), p.get("p2", 0.0), 0.0, math.nan, x, y, z, 0
    )  # fmt: skip


def at(n: float, e: float, d: float) -> dyn.VehicleState:
    return dyn.VehicleState(pos_ned_m=(n, e, d))


def test_steps_convert_frames_and_kinds() -> None:
    items = [
        it(0, 22, z=10.0),
        it(1, 16, 30.0, 0.0, 488.0 + 20.0, frame=5, p1=2.0, p2=4.0),
        it(2, 183),
        it(3, 21),
    ]
    steps = steps_from_items(items, DEFAULT_HOME, HOME, skip_first=False)
    assert [s.kind for s in steps] == [StepKind.TAKEOFF, StepKind.WAYPOINT, StepKind.SKIP, StepKind.LAND]
    assert steps[0].target_ned_m[2] == pytest.approx(-12.0)  # 10 m above a home 2 m up
    assert math.isnan(steps[0].target_ned_m[0])  # lat = lon = 0: where the vehicle is
    assert steps[1].target_ned_m == pytest.approx((30.0, 0.0, -20.0), abs=0.02)  # AMSL frame (1e-7 deg steps)
    assert (steps[1].hold_s, steps[1].accept_radius_m) == (2.0, 4.0)
    assert math.isnan(steps[3].target_ned_m[2])
    assert (
        steps_from_items(items, DEFAULT_HOME, HOME, skip_first=True)[0].kind is StepKind.SKIP
    )  # ArduPilot home


def test_runner_holds_at_a_waypoint_skips_do_items_and_hands_over_the_landing() -> None:
    items = [it(0, 16, 10.0, 0.0, 5.0, p1=3.0), it(1, 183), it(2, 21)]
    runner = MissionRunner(steps_from_items(items, DEFAULT_HOME, HOME, False), 0, cruise_m_s=5.0)
    sp, task = runner.setpoint(0.0, at(0.0, 0.0, -7.0))
    assert task is None and sp is not None and sp.pos_ned_m == pytest.approx((10.0, 0.0, -7.0), abs=0.02)
    assert sp.max_speed_h_m_s == 5.0 and runner.reached == []
    runner.setpoint(5.0, at(9.0, 0.0, -7.0))  # inside the 2 m acceptance radius: reached, holding
    assert runner.reached == [0] and runner.index == 0
    runner.setpoint(7.0, at(10.0, 0.0, -7.0))
    assert runner.index == 0  # 2 s of a 3 s hold
    sp, task = runner.setpoint(8.1, at(10.0, 0.0, -7.0))
    assert sp is None and task is StepKind.LAND and runner.index == 2  # the DO item was passed over
    runner.finish_task()
    assert runner.reached == [0, 2] and runner.finished and runner.setpoint(9.0, at(0, 0, 0)) == (None, None)


def test_loiter_unlimited_never_ends() -> None:
    runner = MissionRunner(steps_from_items([it(0, 17, 5.0, 5.0)], DEFAULT_HOME, HOME, False), 0, 5.0)
    for t in range(100):
        sp, _ = runner.setpoint(float(t), at(5.0, 5.0, -12.0))
        assert sp is not None
    assert runner.reached == [0] and not runner.finished
