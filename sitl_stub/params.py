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
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass
from typing import Any

from sitl_stub.autopilot_types import AutopilotConfig, LossAction

REAL32, INT32 = 9, 6  # MAV_PARAM_TYPE


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its name, the config field, unit scale and type.

    Attributes:
        name: parameter id (at most 16 characters). field: AutopilotConfig field.
        scale: parameter value = field value x scale (100 for ArduPilot cm and cm/s).
        param_type: REAL32 or INT32. choices: INT32 code -> enum value, for enum fields.
    """

    name: str
    field: str
    scale: float = 1.0
    param_type: int = REAL32
    choices: tuple[tuple[int, Any], ...] = ()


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
)


class ParameterTable:
    """Read and write a flavour's parameters against an AutopilotConfig."""

    def __init__(self, flavour_name: str) -> None:
        self.specs = PX4_PARAMS if flavour_name == "px4" else ARDUPILOT_PARAMS
        self.bytewise = flavour_name == "px4"
        self._by_name = {s.name: s for s in self.specs}

    def __len__(self) -> int:
        return len(self.specs)

    def spec(self, name: str) -> ParamSpec | None:
        return self._by_name.get(name)

    def index_of(self, name: str) -> int:
        return [s.name for s in self.specs].index(name)

    def value(self, spec: ParamSpec, config: AutopilotConfig) -> float:
        """The parameter's value (an integer code for enum parameters)."""
        current = getattr(config, spec.field)
        for code, choice in spec.choices:
            if choice == current:
                return float(code)
        return float(current) * spec.scale

    def wire(self, spec: ParamSpec, value: float) -> float:
        """The float sent in PARAM_VALUE.param_value (bytewise-encoded int32 on PX4)."""
        if spec.param_type == INT32 and self.bytewise:
            return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
        return value

    def unwire(self, spec: ParamSpec, wire_value: float, wire_type: int) -> float:
        """The value a PARAM_SET carries (decoding bytewise int32 on PX4)."""
        if wire_type == INT32 and self.bytewise:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return wire_value

    def apply(self, spec: ParamSpec, value: float, config: AutopilotConfig) -> AutopilotConfig:
        """A new config with the parameter set; ValueError naming the parameter if refused."""
        if not math.isfinite(value):
            raise ValueError(f"{spec.name}: {value!r} is not a finite number")
        if spec.choices:
            options = dict(spec.choices)
            if value not in options:
                raise ValueError(f"{spec.name}: {value:g} is not one of {sorted(options)}")
            new: Any = options[int(value)]
        else:
            new = value / spec.scale
        try:
            return dataclasses.replace(config, **{spec.field: new})
        except ValueError as exc:
            raise ValueError(f"{spec.name}: {exc}") from None


def param_id(raw: bytes | str) -> str:
    """A PARAM_* message's param_id as text (pymavlink gives bytes or str, NUL-stripped)."""
    text = raw.decode("ascii", errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00")
