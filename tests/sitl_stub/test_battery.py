"""The battery: energy from companion.core.energy.PowerModel, voltage, levels (pure)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from companion.core.energy import PowerModel
from sitl_stub import battery as bat
from sitl_stub.battery import BatteryConfig, BatteryLevel

CFG = BatteryConfig()


def drain(cfg: BatteryConfig, power_w: float, seconds: float, dt: float = 0.5) -> bat.BatteryState:
    s = bat.initial_state(cfg)
    for _ in range(round(seconds / dt)):
        s = bat.step(s, power_w, dt, cfg)
    return s


def test_energy_and_remaining_charge_follow_the_power_drawn() -> None:
    s = drain(CFG, 300.0, 600.0)
    assert s.energy_used_j == pytest.approx(300.0 * 600.0)
    assert s.remaining_pct == pytest.approx(100.0 * (1 - 180_000 / (75.0 * 3600)))
    # charge = integral of P / V: between energy / V_max and energy / V_min (mAh = C / 3.6)
    assert 180_000 / (3.6 * CFG.ocv_v(1.0)) < s.charge_used_mah < 180_000 / (3.6 * s.voltage_v)
    assert s.current_a == pytest.approx(300.0 / s.voltage_v)


def test_the_flying_power_is_the_shared_power_model() -> None:
    model = PowerModel(hover_w=180.0, accel_w_per_m_s2=15.0, drag_w_per_m3_s3=0.4)
    v, a = (3.0, 4.0, 0.0), (0.0, 0.0, 2.0)
    expected = float(model.power_w(np.array(v), np.array(a)))
    assert bat.power_of(v, a, model, motors_on=True, on_ground=False) == pytest.approx(expected)
    assert expected == pytest.approx(180.0 + 15.0 * 2.0 + 0.4 * 125.0)
    assert (
        bat.power_of(v, a, model, motors_on=False, on_ground=True)
        < bat.power_of(v, a, model, motors_on=True, on_ground=True)
        < expected
    )


def test_voltage_falls_with_charge_and_sags_under_load() -> None:
    socs = np.linspace(0.0, 1.0, 50)
    ocv = [CFG.ocv_v(float(x)) for x in socs]
    assert all(b > a for a, b in itertools.pairwise(ocv))
    assert CFG.ocv_v(1.0) == pytest.approx(4 * 4.2) and CFG.ocv_v(0.0) == pytest.approx(4 * 3.5)
    assert bat.terminal_voltage_v(16.0, 400.0, 0.02) < bat.terminal_voltage_v(16.0, 100.0, 0.02) < 16.0


def test_levels_follow_the_thresholds_and_charge_stops_at_zero() -> None:
    cfg = BatteryConfig(capacity_wh=1.0, low_pct=55.0, critical_pct=25.0, emergency_pct=15.0)
    levels = []
    s = bat.initial_state(cfg)
    for _ in range(40):
        s = bat.step(s, 360.0, 1.0, cfg)  # 10 % per second
        levels.append(s.level)
    assert levels[3] is BatteryLevel.OK and levels[4] is BatteryLevel.LOW  # 60 %, 50 %
    assert levels[7] is BatteryLevel.CRITICAL and levels[8] is BatteryLevel.EMERGENCY  # 20 %, 10 %
    assert s.remaining_pct == 0.0 and s.depleted
    assert math.isfinite(s.voltage_v) and s.voltage_v > 0


def test_a_partly_charged_pack_starts_lower() -> None:
    s = bat.initial_state(BatteryConfig(start_pct=40.0))
    assert s.remaining_pct == 40.0 and s.voltage_v < CFG.ocv_v(1.0)
    assert bat.time_remaining_s(bat.step(s, 270.0, 1.0, BatteryConfig(start_pct=40.0)), CFG) == pytest.approx(
        0.4 * 75 * 3600 / 270.0, rel=0.01
    )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"capacity_wh": 0.0}, "capacity_wh"),
        ({"cells": 0}, "cells"),
        ({"cell_empty_v": 5.0}, "cell_full_v"),
        ({"start_pct": 0.0}, "start_pct"),
        ({"low_pct": 5.0, "critical_pct": 7.0}, "thresholds"),
        ({"internal_resistance_ohm": -1.0}, "internal_resistance_ohm"),
        ({"low_pct": math.nan}, "low_pct"),
    ],
)
def test_bad_battery_config_names_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        BatteryConfig(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("power", "dt", "field"), [(-1.0, 1.0, "power_w"), (math.nan, 1.0, "power_w"), (1.0, -1.0, "dt_s")]
)
def test_bad_step_inputs_are_rejected(power: float, dt: float, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        bat.step(bat.initial_state(CFG), power, dt, CFG)
