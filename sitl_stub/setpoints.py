"""Decoding and validation of external setpoints (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT).

``type_mask`` bits are *ignore* bits (POSITION_TARGET_TYPEMASK): X/Y/Z 1/2/4, VX/VY/VZ
8/16/32, AX/AY/AZ 64/128/256, FORCE 512, YAW 1024, YAW_RATE 2048. A setpoint is accepted when,
as PX4's position controller requires:

* FORCE is not set (force setpoints are not supported, as in PX4);
* every axis (north, east, down) has at least one of position, velocity, acceleration;
* north and east come in pairs (same position / velocity / acceleration presence);
* every used field is finite and within range (|position| <= 100 km, |velocity| <= 100 m/s,
  |acceleration| <= 100 m/s^2, |yaw rate| <= 20 rad/s).

This admits every combination PX4 flies (position, velocity, acceleration, position +
velocity, ..., e.g. 0x0DF8 position, 0x0DC7 velocity, 0x0800 position + velocity +
acceleration + yaw) plus mixed axes such as horizontal position with vertical velocity.

Frames (``coordinate_frame``): MAV_FRAME_LOCAL_NED (1) absolute; MAV_FRAME_LOCAL_OFFSET_NED (7)
position relative to the vehicle; MAV_FRAME_BODY_NED (8) and MAV_FRAME_BODY_OFFSET_NED (9)
vectors rotated by the vehicle's heading and position relative to the vehicle (ArduPilot's
reading). Global setpoints: MAV_FRAME_GLOBAL_INT (5, altitude AMSL) and
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (6, altitude above home), via :mod:`companion.core.frames`.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

from companion.core.frames import geodetic_to_ned
from sitl_stub.dynamics import NAN, Setpoint, Vec3

IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET, IGNORE_YAW, IGNORE_YAW_RATE = 512, 1024, 2048

FRAME_GLOBAL_INT, FRAME_LOCAL_NED, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 1, 6
FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 7, 8, 9
LOCAL_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
GLOBAL_FRAMES = (FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT)

MAX_POS_M, MAX_VEL_M_S, MAX_ACC_M_S2, MAX_YAW_RATE_RAD_S = 100_000.0, 100.0, 100.0, 20.0
_AXES = ("north", "east", "down")


class SetpointError(ValueError):
    """A setpoint that is rejected; ``field`` names the offending MAVLink field."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class RawTarget(NamedTuple):
    """The fields of a position target message, as sent (local: metres; global: see frames)."""

    coordinate_frame: int
    type_mask: int
    position: Vec3  # x, y, z (local) or lat_int (1e-7 deg), lon_int (1e-7 deg), alt (m)
    velocity: Vec3
    acceleration: Vec3
    yaw: float
    yaw_rate: float


Used = tuple[bool, bool, bool]


def _used(type_mask: int) -> tuple[Used, Used, Used]:
    m = type_mask
    pos = (not m & IGNORE_X, not m & IGNORE_Y, not m & IGNORE_Z)
    vel = (not m & IGNORE_VX, not m & IGNORE_VY, not m & IGNORE_VZ)
    acc = (not m & IGNORE_AX, not m & IGNORE_AY, not m & IGNORE_AZ)
    return pos, vel, acc


def check_type_mask(type_mask: int) -> None:
    """Raise SetpointError('type_mask', ...) unless PX4 would accept this combination."""
    if not 0 <= type_mask < 1 << 16:
        raise SetpointError("type_mask", f"{type_mask} is not a uint16")
    if type_mask & FORCE_SET:
        raise SetpointError("type_mask", "force setpoints (bit 512) are not supported")
    pos, vel, acc = _used(type_mask)
    for i, axis in enumerate(_AXES):
        if not (pos[i] or vel[i] or acc[i]):
            raise SetpointError("type_mask", f"axis {axis} has no position, velocity or acceleration")
    for kind, used in (("position", pos), ("velocity", vel), ("acceleration", acc)):
        if used[0] != used[1]:
            raise SetpointError("type_mask", f"north and east {kind} must be given together")


@functools.lru_cache(maxsize=1024)
def _accepted_fields(type_mask: int) -> tuple[Used, Used, Used]:
    """The (position, velocity, acceleration) axes a type_mask uses, once it is checked (a
    stream repeats one mask: the check runs once per mask; a refused one raises every time)."""
    check_type_mask(type_mask)
    return _used(type_mask)


def _checked(names: tuple[str, str, str], values: Vec3, used: Used, limit: float) -> Vec3:
    out = [NAN, NAN, NAN]
    for i in range(3):
        if used[i]:
            v = float(values[i])
            if not abs(v) <= limit:  # NaN and infinities fail too
                raise SetpointError(names[i], f"{v!r} is not a finite number within +-{limit:g}")
            out[i] = v
    return (out[0], out[1], out[2])


def _rotate(vec: Vec3, yaw_rad: float) -> Vec3:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    n = vec[0] * c - vec[1] * s if math.isfinite(vec[0]) else NAN
    e = vec[0] * s + vec[1] * c if math.isfinite(vec[1]) else NAN
    return (n, e, vec[2])


def _yaw_fields(raw: RawTarget, yaw_offset_rad: float) -> tuple[float, float]:
    yaw = yaw_rate = NAN
    if not raw.type_mask & IGNORE_YAW:
        if not math.isfinite(raw.yaw) or abs(raw.yaw) > 4 * math.pi:
            raise SetpointError("yaw", f"{raw.yaw!r} is not a finite angle within +-4 pi rad")
        yaw = raw.yaw + yaw_offset_rad
    if not raw.type_mask & IGNORE_YAW_RATE:
        if not math.isfinite(raw.yaw_rate) or abs(raw.yaw_rate) > MAX_YAW_RATE_RAD_S:
            raise SetpointError("yaw_rate", f"{raw.yaw_rate!r} is not a finite rate within +-20 rad/s")
        yaw_rate = raw.yaw_rate
    return yaw, yaw_rate


def local_setpoint(raw: RawTarget, vehicle_pos_ned_m: Vec3, vehicle_yaw_rad: float) -> Setpoint:
    """The Setpoint a SET_POSITION_TARGET_LOCAL_NED asks for (SetpointError if rejected)."""
    frame = raw.coordinate_frame
    if frame not in LOCAL_FRAMES:
        raise SetpointError("coordinate_frame", f"{frame} is not one of {LOCAL_FRAMES}")
    used_p, used_v, used_a = _accepted_fields(raw.type_mask)
    pos = _checked(("x", "y", "z"), raw.position, used_p, MAX_POS_M)
    vel = _checked(("vx", "vy", "vz"), raw.velocity, used_v, MAX_VEL_M_S)
    acc = _checked(("afx", "afy", "afz"), raw.acceleration, used_a, MAX_ACC_M_S2)
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
    if body:
        pos, vel, acc = (
            _rotate(pos, vehicle_yaw_rad),
            _rotate(vel, vehicle_yaw_rad),
            _rotate(acc, vehicle_yaw_rad),
        )
    if frame != FRAME_LOCAL_NED:
        p = vehicle_pos_ned_m  # NaN stays NaN
        pos = (pos[0] + p[0], pos[1] + p[1], pos[2] + p[2])
    yaw, yaw_rate = _yaw_fields(raw, vehicle_yaw_rad if body else 0.0)
    return Setpoint(pos, vel, acc, yaw, yaw_rate)


def global_setpoint(
    raw: RawTarget, origin_lat_lon_alt: tuple[float, float, float], home_alt_m: float
) -> Setpoint:
    """The Setpoint a SET_POSITION_TARGET_GLOBAL_INT asks for (SetpointError if rejected).

    Args:
        raw: position = (lat_int 1e-7 deg, lon_int 1e-7 deg, alt m).
        origin_lat_lon_alt: geodetic origin of the local NED frame (deg, deg, m AMSL).
        home_alt_m: home altitude AMSL, m (the reference of MAV_FRAME_GLOBAL_RELATIVE_ALT_INT).
    """
    if raw.coordinate_frame not in GLOBAL_FRAMES:
        raise SetpointError("coordinate_frame", f"{raw.coordinate_frame} is not one of {GLOBAL_FRAMES}")
    used_p, used_v, used_a = _accepted_fields(raw.type_mask)
    lat, lon = raw.position[0] * 1e-7, raw.position[1] * 1e-7
    if used_p[0] and not (math.isfinite(lat) and -90 <= lat <= 90):
        raise SetpointError("lat_int", f"{raw.position[0]!r} is not a latitude in 1e-7 deg")
    if used_p[1] and not (math.isfinite(lon) and -180 <= lon <= 180):
        raise SetpointError("lon_int", f"{raw.position[1]!r} is not a longitude in 1e-7 deg")
    alt = _checked(("x", "y", "alt"), raw.position, (False, False, used_p[2]), MAX_POS_M)[2]
    if raw.coordinate_frame == FRAME_GLOBAL_RELATIVE_ALT_INT:
        alt += home_alt_m
    n, e, d = geodetic_to_ned(lat, lon, alt if used_p[2] else origin_lat_lon_alt[2], *origin_lat_lon_alt)
    if abs(n) > MAX_POS_M or abs(e) > MAX_POS_M:
        raise SetpointError("lat_int", f"target is {math.hypot(n, e):.0f} m from the origin (limit 100 km)")
    pos = (n if used_p[0] else NAN, e if used_p[1] else NAN, d if used_p[2] else NAN)
    vel = _checked(("vx", "vy", "vz"), raw.velocity, used_v, MAX_VEL_M_S)
    acc = _checked(("afx", "afy", "afz"), raw.acceleration, used_a, MAX_ACC_M_S2)
    yaw, yaw_rate = _yaw_fields(raw, 0.0)
    return Setpoint(pos, vel, acc, yaw, yaw_rate)
