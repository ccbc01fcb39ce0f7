"""A LiPo battery pack drained by the point-mass power model (pure, time passed in).

The electrical power comes from :class:`companion.core.energy.PowerModel` (the same model the
companion's energy monitor predicts with), so predicted and simulated energy agree when the
vehicle tracks its setpoints. The pack voltage is the open-circuit voltage of the state of
charge (a typical LiPo discharge curve, per cell) minus the sag over the internal
resistance at the drawn current: ``V = (OCV + sqrt(OCV^2 - 4 R P)) / 2`` (from ``V = OCV - R P / V``).

Levels follow PX4's thresholds on remaining charge (``BAT_LOW_THR``, ``BAT_CRIT_THR``,
``BAT_EMERGEN_THR``): the autopilot maps them to failsafe actions.
"""

from __future__ import annotations

import bisect
import enum
import functools
import math
from dataclasses import field
from typing import Annotated, NamedTuple

import pydantic.dataclasses
from pydantic import Field, Strict, model_validator

from companion.configs import CONFIG, NonNegative, Positive, Section
from companion.core.energy import PowerModel

Percent = Annotated[float, Strict(), Field(ge=0, lt=100, allow_inf_nan=False)]
"""A level threshold on remaining charge, % in [0, 100)."""

# Normalized open-circuit voltage (0 = empty cell voltage, 1 = full) against state of charge.
_SOC_POINTS = (0.0, 0.05, 0.10, 0.20, 0.30, 0.50, 0.70, 0.90, 1.0)
_OCV_POINTS = (0.0, 0.25, 0.40, 0.50, 0.55, 0.65, 0.77, 0.90, 1.0)
# per segment from point k to k + 1: soc and ocv at its start, its ocv and soc spans
_SEGMENTS = tuple(
    (s0, o0, o1 - o0, s1 - s0)
    for s0, s1, o0, o1 in zip(_SOC_POINTS, _SOC_POINTS[1:], _OCV_POINTS, _OCV_POINTS[1:], strict=False)
)


class BatteryLevel(enum.Enum):
    """Charge level against the configured thresholds (values = MAV_BATTERY_CHARGE_STATE)."""

    OK = 1
    LOW = 2
    CRITICAL = 3
    EMERGENCY = 4


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class BatteryConfig:
    """The pack and its thresholds.

    Attributes:
        capacity_wh: usable energy of a full pack, Wh (> 0).
        cells: cells in series (1..10).
        cell_full_v / cell_empty_v: open-circuit cell voltage at 100 % and 0 %, V, with
            cell_full_v > cell_empty_v > 0.
        internal_resistance_ohm: pack resistance, ohm (>= 0).
        start_pct: charge at power-on, % (0, 100].
        low_pct / critical_pct / emergency_pct: level thresholds on remaining charge, %,
            with 0 <= emergency <= critical <= low < 100.
        power: the power model that turns kinematics into electrical power.
    """

    capacity_wh: Positive = 75.0
    cells: Annotated[int, Strict(), Field(ge=1, le=10)] = 4
    cell_full_v: Positive = 4.2
    cell_empty_v: Positive = 3.5
    internal_resistance_ohm: NonNegative = 0.02
    start_pct: Annotated[float, Strict(), Field(gt=0, le=100, allow_inf_nan=False)] = 100.0
    low_pct: Percent = 15.0
    critical_pct: Percent = 7.0
    emergency_pct: Percent = 5.0
    power: Section[PowerModel] = field(default_factory=PowerModel)

    @model_validator(mode="after")
    def _levels_agree(self) -> BatteryConfig:
        if not self.cell_full_v > self.cell_empty_v:
            raise ValueError(
                f"cell_full_v must be > cell_empty_v, got {self.cell_full_v!r} and {self.cell_empty_v!r}"
            )
        if not self.emergency_pct <= self.critical_pct <= self.low_pct:
            raise ValueError(
                "thresholds need emergency_pct <= critical_pct <= low_pct, "
                f"got {self.emergency_pct!r}, {self.critical_pct!r}, {self.low_pct!r}"
            )
        return self

    @functools.cached_property
    def capacity_j(self) -> float:
        """Usable energy of a full pack, J (cached: read every physics step)."""
        return self.capacity_wh * 3600.0

    @functools.cached_property
    def start_soc(self) -> float:
        """State of charge at power-on, [0, 1]."""
        return self.start_pct / 100.0

    def ocv_v(self, soc: float) -> float:
        """Open-circuit pack voltage, V, at a state of charge in [0, 1]."""
        soc = min(max(soc, 0.0), 1.0)
        k = min(bisect.bisect_right(_SOC_POINTS, soc), len(_SOC_POINTS) - 1)
        s0, o0, d_ocv, d_soc = _SEGMENTS[k - 1]
        frac = o0 + d_ocv * (soc - s0) / d_soc
        return self.cells * (self.cell_empty_v + frac * self._cell_span_v)

    @functools.cached_property
    def _cell_span_v(self) -> float:
        return self.cell_full_v - self.cell_empty_v

    def level_of(self, remaining_pct: float) -> BatteryLevel:
        if remaining_pct <= self.emergency_pct:
            return BatteryLevel.EMERGENCY
        if remaining_pct <= self.critical_pct:
            return BatteryLevel.CRITICAL
        if remaining_pct <= self.low_pct:
            return BatteryLevel.LOW
        return BatteryLevel.OK


class BatteryState(NamedTuple):
    """Pack state (a NamedTuple: one is built every physics step).

    Attributes:
        energy_used_j: energy drawn since power-on, J (from start_pct).
        charge_used_mah: charge drawn since power-on, mAh.
        remaining_pct: remaining charge, % of a full pack.
        voltage_v / current_a / power_w: last terminal voltage, current and power.
        level: charge level against the thresholds.
    """

    energy_used_j: float
    charge_used_mah: float
    remaining_pct: float
    voltage_v: float
    current_a: float
    power_w: float
    level: BatteryLevel

    @property
    def depleted(self) -> bool:
        return self.remaining_pct <= 0.0


def initial_state(config: BatteryConfig) -> BatteryState:
    """The pack at power-on: start_pct charge, no load."""
    return BatteryState(
        0.0,
        0.0,
        config.start_pct,
        config.ocv_v(config.start_pct / 100.0),
        0.0,
        0.0,
        config.level_of(config.start_pct),
    )


def terminal_voltage_v(ocv_v: float, power_w: float, resistance_ohm: float) -> float:
    """Terminal voltage under a constant-power load, V (clamped at OCV / 2, the power limit)."""
    disc = ocv_v * ocv_v - 4.0 * resistance_ohm * power_w
    return 0.5 * (ocv_v + math.sqrt(max(disc, 0.0)))


def step(state: BatteryState, power_w: float, dt_s: float, config: BatteryConfig) -> BatteryState:
    """Drain the pack at power_w watts for dt_s seconds (charge never goes below 0 %)."""
    if not (math.isfinite(power_w) and power_w >= 0):
        raise ValueError(f"power_w must be finite and >= 0, got {power_w!r}")
    if not dt_s >= 0:
        raise ValueError(f"dt_s must be >= 0, got {dt_s!r}")
    used = state.energy_used_j + power_w * dt_s
    soc = config.start_soc - used / config.capacity_j
    if soc < 0.0:
        soc = 0.0
    volts = terminal_voltage_v(config.ocv_v(soc), power_w, config.internal_resistance_ohm)
    amps = power_w / volts if volts > 0 else 0.0
    pct = 100.0 * soc
    return BatteryState(
        used, state.charge_used_mah + amps * dt_s / 3.6, pct, volts, amps, power_w, config.level_of(pct)
    )


def power_of(
    vel_ned_m_s: tuple[float, float, float],
    acc_ned_m_s2: tuple[float, float, float],
    model: PowerModel,
    motors_on: bool,
    on_ground: bool,
    avionics_w: float = 5.0,
) -> float:
    """Electrical power, W, of the point mass.

    Flying: the power model of its velocity and kinematic acceleration. Armed on the ground:
    motors at idle, avionics_w + 10 % of hover power. Disarmed: avionics_w only.
    """
    if not motors_on:
        return avionics_w
    if on_ground:
        return avionics_w + 0.1 * model.hover_w
    # PowerModel.power_w in scalar arithmetic (bit-identical: the same sums in the same order as
    # numpy's norm of three elements), without its array round trip on every physics step
    v, a = vel_ned_m_s, acc_ned_m_s2
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    accel = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    return model.hover_w + model.accel_w_per_m_s2 * accel + model.drag_w_per_m3_s3 * speed**3


def time_remaining_s(state: BatteryState, config: BatteryConfig) -> float:
    """Time to empty at the current power draw, s (inf with no load)."""
    if state.power_w <= 0:
        return math.inf
    return state.remaining_pct / 100.0 * config.capacity_j / state.power_w
