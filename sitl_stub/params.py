"""The autopilot's parameters over the MAVLink parameter protocol (pure).

A small table per flavour maps the real autopilot's parameter names onto
:class:`~sitl_stub.autopilot_types.AutopilotConfig` fields, so that clients that tune a
vehicle through parameters (MAVSDK ``set_takeoff_altitude``, QGroundControl, the companion
daemon) work unchanged. PARAM_SET is validated like the config itself: a rejected value
leaves the parameter unchanged and the reply carries the current value (the protocol's way
of refusing), with a STATUSTEXT naming the problem.

Encoding: PX4 sends integer parameters "bytewise" (the int32 bits in the float field),
ArduPilot "C-cast" (the integer converted to float); AUTOPILOT_VERSION advertises which.
ArduPilot lengths and speeds are in centimetres (per second), as on the real vehicle.

Besides the simulated ones, each flavour lists the parameters MAVSDK, MAVProxy and
QGroundControl read at connect (ARMING_CHECK, SYS_AUTOSTART, FENCE_* / GF_*, battery,
calibration ids, RC and data-link failsafes ...), with the real autopilot's types and
defaults. Those without a ``field`` are stored: a client may set them (the value is kept
and read back) but the simulation does not use them; ``read_only`` ones describe the
simulated vehicle (battery pack, system id) and refuse a PARAM_SET with a reason.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

from companion.configs import replace_config
from sitl_stub.autopilot_types import AutopilotConfig, BatteryAction, FenceAction, LossAction
from sitl_stub.battery import BatteryConfig

REAL32, INT32, INT16, INT8 = 9, 6, 4, 2  # MAV_PARAM_TYPE
_INT_TYPES = frozenset({INT32, INT16, INT8})


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its name, the config field, unit scale and type.

    Attributes:
        name: parameter id (at most 16 characters). field: AutopilotConfig field ('' for a
            stored parameter the simulation does not use).
        scale: parameter value = field value x scale (100 for ArduPilot cm and cm/s).
        param_type: REAL32, INT32, INT16 or INT8. choices: integer code -> value, for enum
            and boolean fields (the first code listed for a value is the one reported).
        default: value of a stored parameter. read_only: refuse PARAM_SET.
    """

    name: str
    field: str = ""
    scale: float = 1.0
    param_type: int = REAL32
    choices: tuple[tuple[int, Any], ...] = ()
    default: float = 0.0
    read_only: bool = False


def _stored(name: str, default: float, param_type: int = INT32) -> ParamSpec:
    return ParamSpec(name, param_type=param_type, default=default)


def _fixed(name: str, value: float, param_type: int = REAL32) -> ParamSpec:
    return ParamSpec(name, param_type=param_type, default=value, read_only=True)


PX4_PARAMS = (
    ParamSpec("MIS_TAKEOFF_ALT", "takeoff_alt_m"),
    ParamSpec("MPC_TKO_SPEED", "takeoff_speed_m_s"),
    ParamSpec("MPC_LAND_SPEED", "land_speed_m_s"),
    ParamSpec("MPC_Z_V_AUTO_DN", "land_fast_speed_m_s"),
    ParamSpec("MPC_LAND_ALT1", "land_slow_alt_m"),
    ParamSpec("RTL_RETURN_ALT", "return_alt_m"),
    ParamSpec("MPC_XY_CRUISE", "return_speed_m_s"),
    ParamSpec("COM_OF_LOSS_T", "offboard_loss_timeout_s"),
    ParamSpec(
        "COM_OBL_RC_ACT",
        "offboard_loss_action",
        param_type=INT32,
        choices=((3, LossAction.RETURN), (4, LossAction.LAND), (5, LossAction.HOLD)),
    ),
    ParamSpec("COM_DISARM_LAND", "disarm_after_land_s"),
    ParamSpec("COM_DISARM_PRFLT", "disarm_preflight_s"),
    ParamSpec(
        "GF_ACTION",
        "fence_action",
        param_type=INT32,
        choices=(
            (0, FenceAction.NONE),
            (1, FenceAction.WARN),
            (2, FenceAction.HOLD),
            (3, FenceAction.RETURN),
            (5, FenceAction.LAND),
        ),
    ),
    ParamSpec("GF_MAX_HOR_DIST", "fence_max_hor_dist_m"),
    ParamSpec("GF_MAX_VER_DIST", "fence_max_ver_dist_m"),
    _stored("GF_SOURCE", 0),
    _stored("GF_PREDICT", 1),
    _stored("SYS_AUTOSTART", 10016),  # PX4 SITL's generic quadrotor airframe
    _stored("SYS_AUTOCONFIG", 0),
    _stored("SYS_HITL", 0),
    _stored("MAV_TYPE", 2),
    _stored("COM_RC_IN_MODE", 1),  # joystick / MAVLink only: no RC transmitter simulated
    _stored("COM_ARM_WO_GPS", 1),
    _stored("NAV_DLL_ACT", 0),
    _stored("NAV_RCL_ACT", 2),
    _stored("RTL_DESCEND_ALT", 30.0, REAL32),
    _stored("RTL_LAND_DELAY", 0.0, REAL32),
    _stored("MPC_XY_VEL_MAX", 12.0, REAL32),
    _stored("MPC_Z_VEL_MAX_UP", 3.0, REAL32),
    _stored("MPC_Z_VEL_MAX_DN", 1.5, REAL32),
    _stored("CAL_ACC0_ID", 1310988),  # non-zero: sensors calibrated (QGroundControl checks)
    _stored("CAL_GYRO0_ID", 1310988),
    _stored("CAL_MAG0_ID", 197388),
    _stored("SENS_BOARD_ROT", 0),
)
ARDUPILOT_PARAMS = (
    ParamSpec("PILOT_TKOFF_ALT", "takeoff_alt_m", scale=100.0),
    ParamSpec("PILOT_SPEED_UP", "takeoff_speed_m_s", scale=100.0),
    ParamSpec("LAND_SPEED", "land_speed_m_s", scale=100.0),
    ParamSpec("LAND_SPEED_HIGH", "land_fast_speed_m_s", scale=100.0),
    ParamSpec("LAND_ALT_LOW", "land_slow_alt_m", scale=100.0),
    ParamSpec("RTL_ALT", "return_alt_m", scale=100.0),
    ParamSpec("RTL_SPEED", "return_speed_m_s", scale=100.0),
    ParamSpec("GUID_TIMEOUT", "offboard_loss_timeout_s"),
    ParamSpec("DISARM_DELAY", "disarm_after_land_s"),
    ParamSpec("FENCE_ENABLE", "fence_enabled", param_type=INT8, choices=((0, False), (1, True))),
    ParamSpec(
        "FENCE_ACTION",
        "fence_action",
        param_type=INT8,
        choices=(
            (0, FenceAction.NONE),
            (0, FenceAction.WARN),
            (1, FenceAction.RETURN),
            (2, FenceAction.LAND),
            (4, FenceAction.HOLD),
        ),
    ),
    ParamSpec("FENCE_TYPE", "fence_types", param_type=INT8),
    ParamSpec("FENCE_ALT_MAX", "fence_max_alt_m"),
    ParamSpec("FENCE_RADIUS", "fence_radius_m"),
    _stored("FENCE_MARGIN", 2.0, REAL32),
    ParamSpec(
        "BATT_FS_LOW_ACT",
        "battery_low_action",
        param_type=INT8,
        choices=((0, BatteryAction.WARN), (1, BatteryAction.LAND), (2, BatteryAction.RETURN)),
    ),
    ParamSpec(
        "BATT_FS_CRT_ACT",
        "battery_critical_action",
        param_type=INT8,
        choices=((1, BatteryAction.LAND), (2, BatteryAction.RETURN)),
    ),
    _stored("ARMING_CHECK", 1),
    _stored("SYSID_MYGCS", 255, INT16),
    _stored("FRAME_CLASS", 1, INT8),  # quad
    _stored("FRAME_TYPE", 1, INT8),  # X
    _stored("RTL_ALT_FINAL", 0),
    _stored("RTL_LOIT_TIME", 5000),
    _stored("WPNAV_SPEED", 500.0, REAL32),
    _stored("WPNAV_SPEED_UP", 250.0, REAL32),
    _stored("WPNAV_SPEED_DN", 150.0, REAL32),
    _stored("FS_THR_ENABLE", 0, INT8),  # no RC transmitter simulated
    _stored("FS_GCS_ENABLE", 0, INT8),
    _stored("FS_EKF_ACTION", 1, INT8),
    _stored("GPS_TYPE", 1, INT8),
    _stored("AHRS_EKF_TYPE", 3, INT8),
    _stored("COMPASS_USE", 1, INT8),
    _stored("INS_ACCOFFS_X", 0.001, REAL32),  # non-zero: accelerometers calibrated
    _stored("INS_ACCOFFS_Y", 0.001, REAL32),
    _stored("INS_ACCOFFS_Z", 0.001, REAL32),
)


def vehicle_params(flavour_name: str, battery: BatteryConfig, system_id: int) -> tuple[ParamSpec, ...]:
    """The read-only parameters that describe the simulated vehicle (pack, ids) in a flavour's terms."""
    capacity_mah = battery.capacity_wh / battery.ocv_v(0.5) * 1000.0
    if flavour_name == "px4":
        return (
            _fixed("MAV_SYS_ID", system_id, INT32),
            _fixed("BAT1_N_CELLS", battery.cells, INT32),
            _fixed("BAT1_V_CHARGED", battery.cell_full_v),
            _fixed("BAT1_V_EMPTY", battery.cell_empty_v),
            _fixed("BAT1_CAPACITY", round(capacity_mah)),
            _fixed("BAT_LOW_THR", battery.low_pct / 100.0),
            _fixed("BAT_CRIT_THR", battery.critical_pct / 100.0),
            _fixed("BAT_EMERGEN_THR", battery.emergency_pct / 100.0),
        )
    return (
        _fixed("SYSID_THISMAV", system_id, INT16),
        _fixed("BATT_MONITOR", 4, INT8),  # analog voltage and current
        _fixed("BATT_CAPACITY", round(capacity_mah), INT32),
        _fixed("BATT_LOW_VOLT", round(battery.ocv_v(battery.low_pct / 100.0), 2)),
        _fixed("BATT_CRT_VOLT", round(battery.ocv_v(battery.critical_pct / 100.0), 2)),
    )


class ParameterTable:
    """Read and write a flavour's parameters against an AutopilotConfig."""

    def __init__(self, flavour_name: str, extra: tuple[ParamSpec, ...] = ()) -> None:
        self.specs = (*(PX4_PARAMS if flavour_name == "px4" else ARDUPILOT_PARAMS), *extra)
        self.bytewise = flavour_name == "px4"
        self._by_name = {s.name: s for s in self.specs}
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self._stored = {s.name: s.default for s in self.specs if not s.field}

    def __len__(self) -> int:
        return len(self.specs)

    def spec(self, name: str) -> ParamSpec | None:
        return self._by_name.get(name)

    def index_of(self, name: str) -> int:
        return self._index[name]

    def value(self, spec: ParamSpec, config: AutopilotConfig) -> float:
        """The parameter's value (an integer code for enum parameters)."""
        if not spec.field:
            return self._stored[spec.name]
        current = getattr(config, spec.field)
        for code, choice in spec.choices:
            if choice == current:
                return float(code)
        return float(current) * spec.scale

    def wire(self, spec: ParamSpec, value: float) -> float:
        """The float sent in PARAM_VALUE.param_value (bytewise-encoded int32 on PX4)."""
        if spec.param_type in _INT_TYPES and self.bytewise:
            return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
        return value

    def unwire(self, spec: ParamSpec, wire_value: float, wire_type: int) -> float:
        """The value a PARAM_SET carries (decoding bytewise int32 on PX4)."""
        if wire_type in _INT_TYPES and self.bytewise:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return wire_value

    def apply(self, spec: ParamSpec, value: float, config: AutopilotConfig) -> AutopilotConfig:
        """A new config with the parameter set; ValueError naming the parameter if refused."""
        if not math.isfinite(value):
            raise ValueError(f"{spec.name}: {value!r} is not a finite number")
        if spec.read_only:
            raise ValueError(f"{spec.name} is read-only (it describes the simulated vehicle)")
        if spec.param_type in _INT_TYPES and value != int(value):
            raise ValueError(f"{spec.name}: {value!r} is not an integer")
        if not spec.field:
            self._stored[spec.name] = float(value)
            return config
        if spec.choices:
            options = dict(spec.choices)
            if value not in options:
                raise ValueError(f"{spec.name}: {value:g} is not one of {sorted(options)}")
            new: Any = options[int(value)]
        elif spec.param_type in _INT_TYPES:
            new = int(value)  # an integer field (FENCE_TYPE) takes an int, never 4.0
        else:
            new = value / spec.scale
        return replace_config(config, spec.name, **{spec.field: new})


def param_id(raw: bytes | str) -> str:
    """A PARAM_* message's param_id as text (pymavlink gives bytes or str, NUL-stripped)."""
    text = raw.decode("ascii", errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00")
