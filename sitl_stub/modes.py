"""Flight modes of the two autopilot flavours and their MAVLink encodings.

PX4: ``HEARTBEAT.custom_mode = (main_mode << 16) | (sub_mode << 24)``; ``MAV_CMD_DO_SET_MODE``
carries ``param2 = main_mode`` and ``param3 = sub_mode`` (PX4's px4_custom_mode.h).
ArduPilot Copter: ``custom_mode`` is the mode number (GUIDED 4, RTL 6, LAND 9, BRAKE 17, ...)
and ``DO_SET_MODE`` carries it in ``param2``.

Every mode maps to one behaviour of the simulated flight controller. Modes that need an RC
transmitter (PX4 MANUAL/ALTCTL/POSCTL..., ArduPilot ALT_HOLD...) are known by name, so a
request for one is answered "denied: needs RC" instead of "unknown".
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12


class Behaviour(enum.Enum):
    """What the simulated flight controller does in a mode."""

    HOLD = "hold"  # hold position (on the ground: stay there at idle)
    TAKEOFF = "takeoff"  # climb to the takeoff altitude, then hold (PX4: switch to LOITER)
    LAND = "land"  # descend at the landing speed, disarm after touchdown
    RETURN = "return"  # climb to the return altitude, fly home, land
    OFFBOARD = "offboard"  # track the external setpoint stream
    MISSION = "mission"  # fly the uploaded mission (sitl_stub.mission_flight)
    NEEDS_RC = "needs_rc"  # not selectable without an RC transmitter (not simulated)


@dataclass(frozen=True)
class FlightMode:
    """One mode of a flavour.

    Attributes:
        name: the flavour's name for it ("AUTO.LOITER", "OFFBOARD", "GUIDED", ...).
        custom_mode: its HEARTBEAT custom_mode value.
        behaviour: what the simulated controller does in it.
        armable: whether arming is allowed while in it.
    """

    name: str
    custom_mode: int
    behaviour: Behaviour
    armable: bool


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode from main and sub mode."""
    return (main_mode << 16) | (sub_mode << 24)


_PX4_MODES = (
    FlightMode("MANUAL", px4_custom_mode(1), Behaviour.NEEDS_RC, False),
    FlightMode("ALTCTL", px4_custom_mode(2), Behaviour.NEEDS_RC, False),
    FlightMode("POSCTL", px4_custom_mode(3), Behaviour.NEEDS_RC, False),
    FlightMode("AUTO.TAKEOFF", px4_custom_mode(4, 2), Behaviour.TAKEOFF, True),
    FlightMode("AUTO.MISSION", px4_custom_mode(4, 4), Behaviour.MISSION, True),
    FlightMode("AUTO.LOITER", px4_custom_mode(4, 3), Behaviour.HOLD, True),
    FlightMode("AUTO.RTL", px4_custom_mode(4, 5), Behaviour.RETURN, False),
    FlightMode("AUTO.LAND", px4_custom_mode(4, 6), Behaviour.LAND, False),
    FlightMode("ACRO", px4_custom_mode(5), Behaviour.NEEDS_RC, False),
    FlightMode("OFFBOARD", px4_custom_mode(6), Behaviour.OFFBOARD, True),
    FlightMode("STABILIZED", px4_custom_mode(7), Behaviour.NEEDS_RC, False),
)

_ARDUPILOT_MODES = (
    FlightMode("STABILIZE", 0, Behaviour.HOLD, True),
    FlightMode("ACRO", 1, Behaviour.NEEDS_RC, False),
    FlightMode("ALT_HOLD", 2, Behaviour.NEEDS_RC, False),
    FlightMode("AUTO", 3, Behaviour.MISSION, False),
    FlightMode("GUIDED", 4, Behaviour.OFFBOARD, True),
    FlightMode("LOITER", 5, Behaviour.HOLD, True),
    FlightMode("RTL", 6, Behaviour.RETURN, False),
    FlightMode("LAND", 9, Behaviour.LAND, False),
    FlightMode("POSHOLD", 16, Behaviour.NEEDS_RC, False),
    FlightMode("BRAKE", 17, Behaviour.HOLD, False),
)


@dataclass(frozen=True)
class Flavour:
    """An autopilot flavour: its MAV_AUTOPILOT id, modes and which mode does what.

    Attributes:
        name: "px4" or "ardupilot".
        mav_autopilot: HEARTBEAT.autopilot value.
        modes: every mode it knows.
        boot_mode: mode at power-on.
        hold_mode / land_mode / return_mode: modes the autopilot switches to by itself
            (failsafes, NAV_LAND, NAV_RETURN_TO_LAUNCH, end of a PX4 takeoff).
        takeoff_mode: mode NAV_TAKEOFF switches to (ArduPilot takes off inside GUIDED).
        offboard_mode: the mode in which external setpoints are tracked.
        landed_mode: the armable mode left after an autonomous landing disarms.
        mission_mode: the mode that flies the uploaded mission.
    """

    name: str
    mav_autopilot: int
    modes: tuple[FlightMode, ...]
    boot_mode: str
    hold_mode: str
    land_mode: str
    return_mode: str
    takeoff_mode: str
    offboard_mode: str
    landed_mode: str
    mission_mode: str

    def mode(self, name: str) -> FlightMode:
        """The mode called name (KeyError naming it and the known names otherwise)."""
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(f"{self.name} has no mode {name!r}; known: {', '.join(m.name for m in self.modes)}")

    def by_custom_mode(self, custom_mode: int) -> FlightMode | None:
        for m in self.modes:
            if m.custom_mode == custom_mode:
                return m
        return None

    def custom_mode_from_command(self, param2: float, param3: float) -> int | None:
        """custom_mode requested by DO_SET_MODE's params (None when they are not integers)."""
        if not math.isfinite(param2) or param2 != int(param2) or not 0 <= param2 < 256:
            return None
        if self.mav_autopilot == MAV_AUTOPILOT_PX4:
            sub = 0.0 if math.isnan(param3) else param3
            if not math.isfinite(sub) or sub != int(sub) or not 0 <= sub < 256:
                return None
            main = int(param2)
            return px4_custom_mode(main, int(sub) if main == 4 else 0)
        return int(param2)


PX4 = Flavour(
    "px4",
    MAV_AUTOPILOT_PX4,
    _PX4_MODES,
    boot_mode="AUTO.LOITER",
    hold_mode="AUTO.LOITER",
    land_mode="AUTO.LAND",
    return_mode="AUTO.RTL",
    takeoff_mode="AUTO.TAKEOFF",
    offboard_mode="OFFBOARD",
    landed_mode="AUTO.LOITER",
    mission_mode="AUTO.MISSION",
)
ARDUPILOT = Flavour(
    "ardupilot",
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    _ARDUPILOT_MODES,
    boot_mode="STABILIZE",
    hold_mode="BRAKE",
    land_mode="LAND",
    return_mode="RTL",
    takeoff_mode="GUIDED",
    offboard_mode="GUIDED",
    landed_mode="LOITER",
    mission_mode="AUTO",
)
FLAVOURS = {"px4": PX4, "ardupilot": ARDUPILOT}


def flavour(name: str) -> Flavour:
    """The flavour called name ("px4" or "ardupilot"); ValueError naming it otherwise."""
    try:
        return FLAVOURS[name]
    except KeyError:
        raise ValueError(f"unknown autopilot flavour {name!r}; choose one of {sorted(FLAVOURS)}") from None
