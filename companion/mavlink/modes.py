"""Flight mode names and encodings of PX4 and ArduPilot Copter (pure).

PX4 (``px4_custom_mode.h``): ``HEARTBEAT.custom_mode = (main_mode << 16) | (sub_mode << 24)``;
MAV_CMD_DO_SET_MODE carries ``param2 = main_mode``, ``param3 = sub_mode``. Sub modes only
exist for AUTO (main mode 4).
ArduPilot Copter: ``custom_mode`` is the mode number (GUIDED 4, RTL 6, LAND 9, BRAKE 17, ...)
and DO_SET_MODE carries it in ``param2``. (ArduPlane/Rover number their modes differently;
this layer speaks Copter, the vehicle this project flies.)
"""

from __future__ import annotations

from companion.mavlink.values import Autopilot

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED", 8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION"}
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                      7: "RTGS", 8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF"}
ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
                    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE",
                    16: "POSHOLD", 17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS",
                    21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID",
                    26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE"}
_ARDUCOPTER_BY_NAME = {name: number for number, name in ARDUCOPTER_MODES.items()}


def autopilot_of(mav_autopilot: int) -> Autopilot | None:
    """The flavour of a HEARTBEAT.autopilot value (None: neither PX4 nor ArduPilot)."""
    if mav_autopilot == MAV_AUTOPILOT_PX4:
        return Autopilot.PX4
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Autopilot.ARDUPILOT
    return None


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode of a main and sub mode."""
    return (main_mode << 16) | (sub_mode << 24)


def mode_name(autopilot: Autopilot | None, custom_mode: int) -> str:
    """Readable name of a HEARTBEAT custom_mode, e.g. "AUTO.LOITER" or "GUIDED".

    Unknown values read "PX4_MODE_0x..." / "MODE_<n>" so logs still show what was sent.
    """
    if autopilot is Autopilot.PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = PX4_MAIN_MODES.get(main)
        if name is None:
            return f"PX4_MODE_{custom_mode:#010x}"
        if main == 4:
            return f"AUTO.{PX4_AUTO_SUB_MODES.get(sub, str(sub))}"
        return name
    if autopilot is Autopilot.ARDUPILOT:
        return ARDUCOPTER_MODES.get(custom_mode, f"MODE_{custom_mode}")
    return f"MODE_{custom_mode}"


def mode_params(autopilot: Autopilot, name: str, armed: bool) -> tuple[float, float, float]:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for the mode called name.

    param1 is the base mode: CUSTOM_MODE_ENABLED, plus SAFETY_ARMED when armed (as QGC and
    MAVSDK send it). Raises ValueError naming the mode and listing the known ones.
    """
    base = float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0))
    if autopilot is Autopilot.PX4:
        if name.startswith("AUTO."):
            sub = {v: k for k, v in PX4_AUTO_SUB_MODES.items()}.get(name[5:])
            if sub is not None:
                return base, 4.0, float(sub)
        else:
            main = {v: k for k, v in PX4_MAIN_MODES.items()}.get(name)
            if main is not None and main != 4:
                return base, float(main), 0.0
        known = [n for n in PX4_MAIN_MODES.values() if n != "AUTO"]
        known += [f"AUTO.{s}" for s in PX4_AUTO_SUB_MODES.values()]
        raise ValueError(f"PX4 has no mode {name!r}; known: {', '.join(known)}")
    number = _ARDUCOPTER_BY_NAME.get(name)
    if number is None:
        raise ValueError(f"ArduPilot Copter has no mode {name!r}; known: {', '.join(_ARDUCOPTER_BY_NAME)}")
    return base, float(number), 0.0


def custom_mode_of(autopilot: Autopilot, name: str) -> int:
    """HEARTBEAT custom_mode the vehicle shows once in the mode called name (ValueError if unknown)."""
    _, p2, p3 = mode_params(autopilot, name, armed=False)
    if autopilot is Autopilot.PX4:
        return px4_custom_mode(int(p2), int(p3))
    return int(p2)


# The modes the link's flight commands use, per flavour.
OFFBOARD_MODE = {Autopilot.PX4: "OFFBOARD", Autopilot.ARDUPILOT: "GUIDED"}
HOLD_MODE = {Autopilot.PX4: "AUTO.LOITER", Autopilot.ARDUPILOT: "BRAKE"}
