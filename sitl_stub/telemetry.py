"""Telemetry: which message is due when (in simulated time), and how each one is filled.

Pure: builds pymavlink message objects from a :class:`Snapshot` of the simulation; the link
packs and sends them. Every time field is simulated time: ``time_boot_ms`` / ``time_usec``
count from the simulator's boot, ``SYSTEM_TIME.time_unix_usec`` is the wall clock at start
plus simulated time. Position estimates carry the configured sensor noise; ground truth
stays inside the simulator.

When each message is due is decided by :mod:`sitl_stub.streams`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import pydantic.dataclasses
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.configs import CONFIG, NonNegative
from companion.core.frames import ned_to_geodetic
from sitl_stub.autopilot import Autopilot, Failsafe
from sitl_stub.battery import BatteryConfig, BatteryState, time_remaining_s
from sitl_stub.dynamics import Vec3, VehicleState
from sitl_stub.modes import Behaviour
from sitl_stub.streams import DEFAULT_RATES_HZ, NAME_OF_ID, ON_REQUEST_ONLY, TelemetryStreams, message_id

__all__ = ["DEFAULT_RATES_HZ", "NAME_OF_ID", "ON_REQUEST_ONLY", "TelemetryStreams", "message_id"]

_SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink2.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink2.MAV_SYS_STATUS_AHRS
)
_GPS = mavlink2.MAV_SYS_STATUS_SENSOR_GPS
_BATTERY = mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
_PREARM = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
_GEOFENCE = mavlink2.MAV_SYS_STATUS_GEOFENCE
CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
# flight_sw_version = major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE (255 = official)
FLIGHT_SW_VERSION = {
    "px4": (1 << 24) | (14 << 16) | (0 << 8) | 0xFF,  # PX4 v1.14.0
    "ardupilot": (4 << 24) | (5 << 16) | (7 << 8) | 0xFF,  # ArduCopter V4.5.7
}
# the first 8 hex digits of each release's git hash, as flight_custom_version bytes
FLIGHT_CUSTOM_VERSION = {"px4": b"b2ed6cc8", "ardupilot": b"2a3dc4b7"}


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class NoiseConfig:
    """White Gaussian noise on the published estimates (0 = exact; every sigma finite and >= 0).

    Attributes:
        pos_sigma_m: per-axis position noise, m. vel_sigma_m_s: per-axis velocity noise, m/s.
        att_sigma_deg: roll/pitch/yaw noise, degrees.
    """

    pos_sigma_m: NonNegative = 0.0
    vel_sigma_m_s: NonNegative = 0.0
    att_sigma_deg: NonNegative = 0.0


class Estimate(NamedTuple):
    """What the vehicle believes about itself (truth + noise): NED m, m/s; angles rad."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


def estimate(vehicle: VehicleState, noise: NoiseConfig, normals: tuple[float, ...]) -> Estimate:
    """The noisy estimate of a state given nine standard normal draws."""
    p, v, a = noise.pos_sigma_m, noise.vel_sigma_m_s, math.radians(noise.att_sigma_deg)
    pos, vel = vehicle.pos_ned_m, vehicle.vel_ned_m_s
    return Estimate(
        (pos[0] + p * normals[0], pos[1] + p * normals[1], pos[2] + p * normals[2]),
        (vel[0] + v * normals[3], vel[1] + v * normals[4], vel[2] + v * normals[5]),
        vehicle.roll_rad + a * normals[6],
        vehicle.pitch_rad + a * normals[7],
        vehicle.yaw_rad + a * normals[8],
    )


class Snapshot(NamedTuple):
    """Everything a telemetry message may report, at one simulated instant (a NamedTuple: cheap
    to build, once per physics step that has telemetry due or input to handle)."""

    t_s: float
    vehicle: VehicleState
    estimate: Estimate
    battery: BatteryState
    battery_config: BatteryConfig
    autopilot: Autopilot
    origin: tuple[float, float, float]  # lat deg, lon deg, alt m AMSL of local (0, 0, 0)
    wall_start_unix_s: float = 0.0


def _clamp_int(value: float, lo: int, hi: int) -> int:
    if not math.isfinite(value):
        return 0
    r = round(value)
    return lo if lo > r else (hi if hi < r else r)  # min(max(r, lo), hi) without the calls


def _ms(t_s: float) -> int:
    return int(t_s * 1000.0) & 0xFFFFFFFF


def heartbeat(snap: Snapshot) -> Any:
    ap = snap.autopilot
    base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
    if ap.mode.behaviour in (
        Behaviour.TAKEOFF,
        Behaviour.HOLD,
        Behaviour.LAND,
        Behaviour.RETURN,
        Behaviour.MISSION,
    ):
        base |= mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
    elif ap.mode.behaviour is Behaviour.OFFBOARD:
        base |= mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
    if ap.armed:
        base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    if not ap.armed:
        status = mavlink2.MAV_STATE_STANDBY
    elif ap.failsafe is not Failsafe.NONE:
        status = mavlink2.MAV_STATE_CRITICAL
    else:
        status = mavlink2.MAV_STATE_ACTIVE
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, ap.flavour.mav_autopilot, base, ap.mode.custom_mode, status, 3
    )


def sys_status(snap: Snapshot) -> Any:
    """SYS_STATUS; the geofence bit is present with a fence to enforce, enabled while it is
    enforced and healthy unless breached (as ArduPilot; MAVProxy reads it)."""
    ap, b = snap.autopilot, snap.battery
    present = _SENSORS | _GPS | _BATTERY | _PREARM
    health = _SENSORS
    if ap.gps_ready(snap.t_s):
        health |= _GPS
    if b.level.value < 3:
        health |= _BATTERY
    if ap.armed or not ap.arming_check(snap.t_s, b):
        health |= _PREARM
    enabled = present
    if not ap.fence.empty:
        present |= _GEOFENCE
    if ap.fence_active():
        enabled |= _GEOFENCE
    if not ap.fence_breached:
        health |= _GEOFENCE
    return mavlink2.MAVLink_sys_status_message(
        present,
        enabled,
        health,
        250,
        _clamp_int(b.voltage_v * 1000, 0, 65534),
        _clamp_int(b.current_a * 100, -1, 32767),
        _clamp_int(b.remaining_pct, 0, 100),
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def extended_sys_state(snap: Snapshot) -> Any:
    return mavlink2.MAVLink_extended_sys_state_message(0, int(snap.autopilot.landed_state()))


def battery_status(snap: Snapshot) -> Any:
    b, cfg = snap.battery, snap.battery_config
    cell_mv = _clamp_int(b.voltage_v / cfg.cells * 1000, 0, 65534)
    cells = [cell_mv] * cfg.cells + [65535] * (10 - cfg.cells)
    remaining = time_remaining_s(b, cfg)
    return mavlink2.MAVLink_battery_status_message(
        0,
        mavlink2.MAV_BATTERY_FUNCTION_ALL,
        mavlink2.MAV_BATTERY_TYPE_LIPO,
        32767,
        cells,
        _clamp_int(b.current_a * 100, -1, 32767),
        _clamp_int(b.charge_used_mah, 0, 2**31 - 1),
        _clamp_int(b.energy_used_j / 100.0, 0, 2**31 - 1),
        _clamp_int(b.remaining_pct, 0, 100),
        _clamp_int(remaining, 0, 2**31 - 1) if math.isfinite(remaining) else 0,
        b.level.value,
        [0, 0, 0, 0],
        0,
        0,
    )


def _geodetic(snap: Snapshot) -> tuple[float, float, float]:
    p = snap.estimate.pos_ned_m
    return ned_to_geodetic(p[0], p[1], p[2], *snap.origin)


def gps_raw_int(snap: Snapshot) -> Any:
    lat, lon, alt = _geodetic(snap)
    v = snap.estimate.vel_ned_m_s
    ready = snap.autopilot.gps_ready(snap.t_s)
    cog = math.degrees(math.atan2(v[1], v[0])) % 360.0
    return mavlink2.MAVLink_gps_raw_int_message(
        int(snap.t_s * 1e6),
        3 if ready else 1,
        round(lat * 1e7),
        round(lon * 1e7),
        _clamp_int(alt * 1000, -(2**31), 2**31 - 1),
        80 if ready else 9999,
        120 if ready else 9999,
        _clamp_int(math.hypot(v[0], v[1]) * 100, 0, 65534),
        _clamp_int(cog * 100, 0, 35999),
        12 if ready else 3,
        _clamp_int(alt * 1000, -(2**31), 2**31 - 1),
        500,
        800,
        200,
        0,
        0,
    )


def local_position_ned(snap: Snapshot) -> Any:
    p, v = snap.estimate.pos_ned_m, snap.estimate.vel_ned_m_s
    return mavlink2.MAVLink_local_position_ned_message(_ms(snap.t_s), p[0], p[1], p[2], v[0], v[1], v[2])


def global_position_int(snap: Snapshot) -> Any:
    lat, lon, alt = _geodetic(snap)
    e = snap.estimate
    rel = -(e.pos_ned_m[2] - snap.autopilot.home_ned_m[2])
    hdg = _clamp_int(math.degrees(e.yaw_rad) % 360.0 * 100, 0, 35999)
    v = [_clamp_int(c * 100, -32767, 32767) for c in e.vel_ned_m_s]
    return mavlink2.MAVLink_global_position_int_message(
        _ms(snap.t_s),
        round(lat * 1e7),
        round(lon * 1e7),
        _clamp_int(alt * 1000, -(2**31), 2**31 - 1),
        _clamp_int(rel * 1000, -(2**31), 2**31 - 1),
        v[0],
        v[1],
        v[2],
        hdg,
    )


def attitude(snap: Snapshot) -> Any:
    e, s = snap.estimate, snap.vehicle
    return mavlink2.MAVLink_attitude_message(
        _ms(snap.t_s),
        e.roll_rad,
        e.pitch_rad,
        e.yaw_rad,
        s.roll_rate_rad_s,
        s.pitch_rate_rad_s,
        s.yaw_rate_rad_s,
    )


def vfr_hud(snap: Snapshot) -> Any:
    e, s = snap.estimate, snap.vehicle
    speed = math.hypot(e.vel_ned_m_s[0], e.vel_ned_m_s[1])
    thrust = math.sqrt(sum(c * c for c in s.thrust_ned_m_s2)) if snap.autopilot.armed else 0.0
    throttle = _clamp_int(100.0 * thrust / (2.0 * 9.80665), 0, 100)
    return mavlink2.MAVLink_vfr_hud_message(
        speed,
        speed,
        _clamp_int(math.degrees(e.yaw_rad) % 360.0, 0, 359),
        throttle,
        _geodetic(snap)[2],
        -e.vel_ned_m_s[2],
    )


def home_position(snap: Snapshot) -> Any:
    h = snap.autopilot.home_ned_m
    lat, lon, alt = ned_to_geodetic(h[0], h[1], h[2], *snap.origin)
    return mavlink2.MAVLink_home_position_message(
        round(lat * 1e7),
        round(lon * 1e7),
        _clamp_int(alt * 1000, -(2**31), 2**31 - 1),
        h[0],
        h[1],
        h[2],
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        int(snap.t_s * 1e6),
    )


def fence_status(snap: Snapshot) -> Any:
    """FENCE_STATUS (ArduPilot sends it while a fence is enabled): breach flag, count, type, time."""
    ap = snap.autopilot
    last = ap.last_fence_breach
    kind = mavlink2.FENCE_BREACH_NONE
    if last is not None:
        kind = (
            mavlink2.FENCE_BREACH_MAXALT if last[1].startswith("altitude") else mavlink2.FENCE_BREACH_BOUNDARY
        )
    return mavlink2.MAVLink_fence_status_message(
        int(ap.fence_breached),
        min(ap.fence_breaches, 0xFFFF),
        kind,
        _ms(last[0]) if last is not None else 0,
        mavlink2.FENCE_MITIGATE_UNKNOWN,
    )


def system_time(snap: Snapshot) -> Any:
    return mavlink2.MAVLink_system_time_message(int((snap.wall_start_unix_s + snap.t_s) * 1e6), _ms(snap.t_s))


def autopilot_version(snap: Snapshot) -> Any:
    name = snap.autopilot.flavour.name
    sw = FLIGHT_SW_VERSION[name]
    px4 = name == "px4"
    caps = CAPABILITIES | (
        mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        if px4
        else mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    )
    uid = 0x5157 + snap.autopilot.flavour.mav_autopilot  # a fixed hardware uid per flavour
    custom = list(FLIGHT_CUSTOM_VERSION[name])
    return mavlink2.MAVLink_autopilot_version_message(
        caps, sw, sw, 0, 0, custom, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
    )


BUILDERS = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "BATTERY_STATUS": battery_status,
    "GPS_RAW_INT": gps_raw_int,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "ATTITUDE": attitude,
    "VFR_HUD": vfr_hud,
    "HOME_POSITION": home_position,
    "SYSTEM_TIME": system_time,
    "FENCE_STATUS": fence_status,
    "AUTOPILOT_VERSION": autopilot_version,
}


def build(name: str, snap: Snapshot) -> Any:
    """The message called name, filled from snap."""
    return BUILDERS[name](snap)
