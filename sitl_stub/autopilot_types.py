"""Types of the autopilot state machine: its config, result codes, failsafes and events."""

from __future__ import annotations

import enum
from typing import Annotated, NamedTuple

import pydantic.dataclasses
from pydantic import Field, Strict, model_validator

from companion.configs import CONFIG, Flag, NonNegative, Positive

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6
FORCE_MAGIC = 21196


class LossAction(enum.Enum):
    """What the offboard-loss failsafe does."""

    HOLD = "hold"
    LAND = "land"
    RETURN = "return"


class BatteryAction(enum.Enum):
    """What a battery failsafe does (WARN: STATUSTEXT only)."""

    WARN = "warn"
    RETURN = "return"
    LAND = "land"


class FenceAction(enum.Enum):
    """What a geofence breach does (PX4 GF_ACTION, ArduPilot FENCE_ACTION)."""

    NONE = "none"  # PX4 0: nothing at all
    WARN = "warn"  # PX4 1 / ArduPilot 0: a STATUSTEXT only
    HOLD = "hold"  # PX4 2 Hold / ArduPilot 4 Brake
    RETURN = "return"  # PX4 3 Return / ArduPilot 1 RTL
    LAND = "land"  # PX4 5 / ArduPilot 2


class Failsafe(enum.Enum):
    NONE = "none"
    OFFBOARD_LOSS = "offboard_loss"
    GEOFENCE = "geofence"
    BATTERY_LOW = "battery_low"
    BATTERY_CRITICAL = "battery_critical"
    BATTERY_EMERGENCY = "battery_emergency"


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class AutopilotConfig:
    """Parameters of the mode logic (PX4 parameter names in brackets); every number finite and >= 0.

    Attributes:
        takeoff_alt_m: default takeoff altitude above home, m (> 0) [MIS_TAKEOFF_ALT].
        takeoff_speed_m_s: climb speed of a takeoff, m/s (> 0) [MPC_TKO_SPEED].
        land_speed_m_s: descent speed below land_slow_alt_m, m/s (> 0) [MPC_LAND_SPEED].
        land_fast_speed_m_s: descent speed above land_slow_alt_m, m/s (> 0) [MPC_Z_V_AUTO_DN].
        land_slow_alt_m: altitude below which the landing slows down, m [MPC_LAND_ALT1].
        return_alt_m: minimum altitude of the return flight, m [RTL_RETURN_ALT].
        return_speed_m_s: horizontal speed of the return flight, m/s (> 0) [MPC_XY_CRUISE].
        offboard_loss_timeout_s: setpoint silence that triggers the failsafe, s (> 0) [COM_OF_LOSS_T].
        offboard_loss_action: hold, land or return [COM_OBL_RC_ACT].
        battery_low_action / battery_critical_action: see the module docstring; the critical
            action is return or land, never warn [COM_LOW_BAT_ACT].
        disarm_after_land_s: disarm this long after touchdown, s [COM_DISARM_LAND].
        disarm_preflight_s: disarm if armed this long without taking off, s; 0 = never
            [COM_DISARM_PRFLT].
        gps_ready_after_s: time after boot until the GPS has a fix (health bits, arming), s.
        land_detect_s: time on the ground before the vehicle counts as landed, s.
        fence_enabled: enforce the geofence [ArduPilot FENCE_ENABLE; MAV_CMD_DO_FENCE_ENABLE].
            On by default on both flavours, so an uploaded fence is all it takes (real
            ArduPilot boots with FENCE_ENABLE 0; PX4 enforces any uploaded fence).
        fence_action: what a breach does [GF_ACTION, FENCE_ACTION].
        fence_types: ArduPilot's FENCE_TYPE bitmask (0..15): 1 maximum altitude, 2 circle around home,
            4 uploaded polygons and circles (PX4 always enforces its uploaded zones).
        fence_max_alt_m: ArduPilot FENCE_ALT_MAX, m above home (with fence_types bit 1).
        fence_radius_m: ArduPilot FENCE_RADIUS, m from home (with fence_types bit 2).
        fence_max_hor_dist_m / fence_max_ver_dist_m: PX4 GF_MAX_HOR_DIST / GF_MAX_VER_DIST,
            largest distance from home / altitude above home, m (0: none).
    """

    takeoff_alt_m: Positive = 2.5
    takeoff_speed_m_s: Positive = 1.5
    land_speed_m_s: Positive = 0.7
    land_fast_speed_m_s: Positive = 1.5
    land_slow_alt_m: NonNegative = 5.0
    return_alt_m: NonNegative = 30.0
    return_speed_m_s: Positive = 5.0
    offboard_loss_timeout_s: Positive = 1.0
    offboard_loss_action: LossAction = LossAction.HOLD
    battery_low_action: BatteryAction = BatteryAction.RETURN
    battery_critical_action: BatteryAction = BatteryAction.LAND
    disarm_after_land_s: NonNegative = 2.0
    disarm_preflight_s: NonNegative = 10.0
    gps_ready_after_s: NonNegative = 0.0
    land_detect_s: NonNegative = 0.5
    fence_enabled: Flag = True
    fence_action: FenceAction = FenceAction.HOLD
    fence_types: Annotated[int, Strict(), Field(ge=0, le=15)] = 4
    fence_max_alt_m: NonNegative = 100.0
    fence_radius_m: NonNegative = 300.0
    fence_max_hor_dist_m: NonNegative = 0.0
    fence_max_ver_dist_m: NonNegative = 0.0

    @model_validator(mode="after")
    def _critical_acts(self) -> AutopilotConfig:
        if self.battery_critical_action is BatteryAction.WARN:
            raise ValueError("battery_critical_action must be return or land, got warn")
        return self


class CommandResult(NamedTuple):
    """A MAV_RESULT code and the reason (empty when accepted)."""

    result: int
    text: str = ""


class StatusText(NamedTuple):
    severity: int
    text: str
