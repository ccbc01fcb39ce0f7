"""Value types of the MAVLink link: autopilot flavour, link events, command errors, telemetry snapshot.

Pure (no pymavlink import): the mission logic can depend on these names without pulling in I/O.
All positions are local NED metres (``companion.core.frames``), times in seconds, and every
field says its unit in its name.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

# MAV_RESULT (common.xml) -- kept here so callers need not import pymavlink to compare results.
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_CANCELLED = 6
_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                 5: "IN_PROGRESS", 6: "CANCELLED", 7: "COMMAND_LONG_ONLY", 8: "COMMAND_INT_ONLY",
                 9: "COMMAND_UNSUPPORTED_MAV_FRAME"}


def result_name(result: int | None) -> str:
    """Readable name of a MAV_RESULT code ("TIMEOUT" for None: no acknowledgement)."""
    if result is None:
        return "TIMEOUT"
    return _RESULT_NAMES.get(result, f"MAV_RESULT {result}")


class Autopilot(enum.Enum):
    """Autopilot flavour, detected from HEARTBEAT.autopilot (MAV_AUTOPILOT_PX4 12 / ARDUPILOTMEGA 3)."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class LinkEvent(enum.Enum):
    """Link health transitions, driven by the vehicle's HEARTBEATs (see ``link_health``).

    CONNECTED: first heartbeat of the vehicle. LOST: no heartbeat for ``heartbeat_timeout_s``
    (the autopilot's own failsafe now flies the vehicle). RECONNECTED: heartbeats again after LOST.
    """

    CONNECTED = "connected"
    LOST = "lost"
    RECONNECTED = "reconnected"


class CommandError(Exception):
    """A COMMAND_LONG that was not accepted.

    Attributes:
        command: the MAV_CMD id.
        result: the MAV_RESULT of the COMMAND_ACK, or None when no acknowledgement arrived
            after every retry (timeout).
        command_name: e.g. "MAV_CMD_COMPONENT_ARM_DISARM".
        status_text: the last STATUSTEXT the vehicle sent while the command was pending
            (autopilots explain refusals there), or "".
        attempts: how many times the command was sent.
    """

    def __init__(self, command: int, result: int | None, *, command_name: str = "", status_text: str = "",
                 attempts: int = 1, url: str = "") -> None:
        self.command = command
        self.result = result
        self.command_name = command_name or f"MAV_CMD {command}"
        self.status_text = status_text
        self.attempts = attempts
        if result is None:
            what = f"no COMMAND_ACK after {attempts} attempt{'s' if attempts != 1 else ''}"
        else:
            what = f"vehicle answered {result_name(result)} ({result})"
        where = f" on {url}" if url else ""
        said = f"; vehicle said: {status_text!r}" if status_text else ""
        super().__init__(f"{self.command_name} ({command}){where}: {what}{said}")


@dataclass(frozen=True)
class VehicleState:
    """One telemetry snapshot of the vehicle (immutable; the link swaps in a new one per update).

    Attributes:
        t_vehicle_s: vehicle time (s since the autopilot booted) of the latest time-stamped
            message folded in; 0.0 before any.
        armed: HEARTBEAT base_mode has MAV_MODE_FLAG_SAFETY_ARMED.
        autopilot: the flavour, None before the first autopilot HEARTBEAT.
        custom_mode: HEARTBEAT.custom_mode as sent.
        mode_name: readable mode ("OFFBOARD", "AUTO.LOITER", "GUIDED", ...; "" before a heartbeat).
        position_ned_m: (north, east, down) from LOCAL_POSITION_NED, m.
        velocity_ned_m_s: (north, east, down) velocity, m/s.
        yaw_rad: heading from ATTITUDE, rad (0 north, positive towards east).
        landed / in_air: from EXTENDED_SYS_STATE.landed_state; None while unknown.
        battery_remaining_pct: 0..100, None while unknown.
        battery_voltage_v / battery_current_a: pack voltage (V) and current (A), None while unknown.
        battery_consumed_j: energy drawn since boot, J: BATTERY_STATUS.energy_consumed (hJ) when
            the vehicle reports it, else V*I integrated over vehicle time.
        home_set: a HOME_POSITION arrived.
        home_ned_m: home in local NED, m (None until home_set).
        home_alt_amsl_m: home altitude above mean sea level, m (PX4 takeoff needs it).
        system_status: HEARTBEAT.system_status (MAV_STATE), e.g. 4 ACTIVE, 5 CRITICAL.
        last_heartbeat_wall_s: ``time.monotonic()`` of the vehicle's latest HEARTBEAT, None before.
        last_status_text: latest STATUSTEXT (severity, text), None before any.
    """

    t_vehicle_s: float = 0.0
    armed: bool = False
    autopilot: Autopilot | None = None
    custom_mode: int = 0
    mode_name: str = ""
    position_ned_m: Vec3 = (0.0, 0.0, 0.0)
    velocity_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    landed: bool | None = None
    in_air: bool | None = None
    battery_remaining_pct: float | None = None
    battery_voltage_v: float | None = None
    battery_current_a: float | None = None
    battery_consumed_j: float = 0.0
    home_set: bool = False
    home_ned_m: Vec3 | None = None
    home_alt_amsl_m: float | None = None
    system_status: int = 0
    last_heartbeat_wall_s: float | None = None
    last_status_text: tuple[int, str] | None = None

    def replace(self, **changes: object) -> VehicleState:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


@dataclass
class LinkCounters:
    """What the link did; mutable, read at any time (e.g. for the mission's health log, or the SITL
    stub's status). One class for both ends: the codec counts traffic and every rejected input (each
    in exactly one counter), the companion's link the rest.

    Attributes:
        sent / received: MAVLink messages encoded / decoded (any sender).
        datagrams_in: datagrams handed to the codec (UDP). bytes_in / bytes_out: bytes decoded /
            encoded.
        bad_data: frames rejected by the parser (bad CRC, garbage, bad length).
        truncated: datagrams that ended inside a frame.
        unknown_message: valid frames of a message id the dialect does not know (dropped).
        encode_errors: messages that could not be encoded (a field does not fit its type).
        bad_signature: signed frames with a wrong signature.
        replayed: correctly signed frames whose timestamp does not increase on their stream.
        stale_stream: correctly signed frames opening a new stream more than a minute in the past.
        reflected: correctly signed frames claiming our own system and component (sent back to us).
        unsigned_rejected: unsigned frames dropped because signing is required.
        send_errors: writes the OS refused (no route, buffer full, not connected).
        foreign: decoded messages from systems other than the target vehicle.
        foreign_address: datagrams from an address other than the locked vehicle's, dropped
            unread (udpin / udpbcast after discovery).
        heartbeats: HEARTBEATs received from the target vehicle.
        command_retries: COMMAND_LONG re-sends after a timeout.
        command_timeouts: commands given up without an acknowledgement.
        commands_rejected: commands answered with a MAV_RESULT other than ACCEPTED.
        setpoints: SET_POSITION_TARGET_LOCAL_NED messages sent.
        link_losses / reconnections: LOST / RECONNECTED events.
        vehicle_reboots: the vehicle's clock went backwards (it restarted).
        transport_losses: times the TCP connection closed or the serial device went away.
        transport_reopens: times the serial device / TCP connection was opened again.
        tlog_records: messages written to the telemetry log.
        events_dropped: link events a slow subscriber did not read in time.
    """

    sent: int = 0
    received: int = 0
    datagrams_in: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_data: int = 0
    truncated: int = 0
    unknown_message: int = 0
    encode_errors: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale_stream: int = 0
    reflected: int = 0
    unsigned_rejected: int = 0
    send_errors: int = 0
    foreign: int = 0
    foreign_address: int = 0
    heartbeats: int = 0
    command_retries: int = 0
    command_timeouts: int = 0
    commands_rejected: int = 0
    setpoints: int = 0
    link_losses: int = 0
    reconnections: int = 0
    vehicle_reboots: int = 0
    transport_losses: int = 0
    transport_reopens: int = 0
    tlog_records: int = 0
    events_dropped: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)
