"""The simulation clock: speedup, catch-up bound and slips (pure, times passed in)."""

from __future__ import annotations

import pytest

from sitl_stub.server import SimClock


def test_simulated_time_runs_speedup_times_the_wall_clock() -> None:
    clock = SimClock(20.0, 0.05, wall_s=100.0)
    assert clock.target(100.5, sim_s=9.98) == pytest.approx(10.0)
    assert clock.wall_due(10.0) == pytest.approx(100.5)
    assert clock.slips == 0


def test_a_stall_is_caught_up_only_up_to_the_bound_then_time_pauses() -> None:
    clock = SimClock(4.0, 0.05, wall_s=0.0)
    # the loop stalled 0.5 s wall at sim 1.0 (should be at 3.0): catch up 0.05, drop 1.95
    assert clock.target(0.75, sim_s=1.0) == pytest.approx(1.05)
    assert clock.slips == 1 and clock.slipped_s == pytest.approx(1.95)
    # from the new anchor simulated time runs at 4x again
    assert clock.target(0.76, sim_s=1.05) == pytest.approx(1.09)
    assert clock.wall_due(1.09) == pytest.approx(0.76)
    assert clock.slips == 1


def test_small_lags_are_caught_up_without_a_slip() -> None:
    clock = SimClock(1.0, 0.05, wall_s=0.0)
    assert clock.target(1.0, sim_s=0.96) == pytest.approx(1.0) and clock.slips == 0


@pytest.mark.parametrize(("speedup", "catchup"), [(0.0, 0.05), (1.0, 0.0), (-2.0, 1.0)])
def test_bad_clock_parameters_are_refused(speedup: float, catchup: float) -> None:
    with pytest.raises(ValueError, match="SimClock"):
        SimClock(speedup, catchup, 0.0)
