"""The vehicle side of the MAVLink protocol: incoming messages -> autopilot, replies out (pure).

:meth:`VehicleProtocol.handle` takes one decoded message and a :class:`Snapshot` of the
simulation and returns the messages to send back; :meth:`VehicleProtocol.outgoing` builds
the telemetry due now plus queued STATUSTEXTs. Every command
addressed to this vehicle (COMMAND_LONG, COMMAND_INT, SET_MODE) is answered by a
COMMAND_ACK; unknown commands get MAV_RESULT_UNSUPPORTED, bad parameters MAV_RESULT_DENIED
with the parameter named in a STATUSTEXT. Setpoints have no acknowledgement in MAVLink:
rejected ones are counted (and the reason sent as a STATUSTEXT at most once a second).

STATUSTEXT longer than 50 bytes goes out in MAVLink 2 chunks (one ``id`` per text,
``chunk_seq`` 0, 1, ..., the last chunk shorter than 50 bytes or empty), as PX4 and
ArduPilot send them. The mission, fence and rally lists are served by
:class:`sitl_stub.mission.MissionService`; an accepted fence list becomes the autopilot's
geofence (:mod:`sitl_stub.geofence`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import geodetic_to_ned, ned_to_geodetic
from sitl_stub import mission as mission_mod
from sitl_stub import telemetry
from sitl_stub.autopilot import (
    ACCEPTED,
    DENIED,
    FORCE_MAGIC,
    SEV_NOTICE,
    SEV_WARNING,
    UNSUPPORTED,
    Autopilot,
    CommandResult,
)
from sitl_stub.battery import BatteryConfig
from sitl_stub.extra_messages import MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message
from sitl_stub.geofence import Fence, FenceError, FenceVertex, fence_from_items
from sitl_stub.mission import GLOBAL_FRAMES, MissionItem, MissionService
from sitl_stub.mission_flight import MissionStep, steps_from_items
from sitl_stub.modes import Behaviour
from sitl_stub.params import ParameterTable, ParamSpec, param_id, vehicle_params
from sitl_stub.setpoints import RawTarget, SetpointError, global_setpoint, local_setpoint
from sitl_stub.telemetry import Snapshot, TelemetryStreams

STATUSTEXT_CHUNK = 50
MAX_STATUSTEXT_BYTES = 50 * 20
FRAME_GLOBAL_RELATIVE = frozenset({3, 6})  # MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)
DO_REPOSITION_CHANGE_MODE = 1
# ArduPilot's REQUEST_DATA_STREAM groups (MAV_DATA_STREAM) -> the streamed messages in each
DATA_STREAMS: dict[int, tuple[str, ...]] = {
    2: ("SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT", "EXTENDED_SYS_STATE", "FENCE_STATUS"),  # EXT_STATUS
    6: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),  # POSITION
    10: ("ATTITUDE",),  # EXTRA1
    11: ("VFR_HUD",),  # EXTRA2
    12: ("BATTERY_STATUS", "SYSTEM_TIME", "HOME_POSITION"),  # EXTRA3
}
DATA_STREAMS[0] = tuple(n for names in DATA_STREAMS.values() for n in names)  # ALL


def statustext_messages(severity: int, text: str, chunk_id: int) -> list[Any]:
    """STATUSTEXT message(s) for a text: one if it fits 50 bytes, else chunks sharing chunk_id."""
    data = text.encode("utf-8", errors="replace")[:MAX_STATUSTEXT_BYTES]
    if len(data) <= STATUSTEXT_CHUNK:
        return [mavlink2.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
    if len(chunks[-1]) == STATUSTEXT_CHUNK:
        chunks.append(b"")  # the empty chunk ends a text of a whole number of chunks
    return [mavlink2.MAVLink_statustext_message(severity, c, chunk_id, k) for k, c in enumerate(chunks)]


# commands whose params 5/6 are latitude/longitude (COMMAND_INT sends them as degE7 integers)
_LAT_LON_COMMANDS = frozenset(
    {
        mavlink2.MAV_CMD_DO_SET_HOME,
        mavlink2.MAV_CMD_NAV_LAND,
        mavlink2.MAV_CMD_NAV_TAKEOFF,
        mavlink2.MAV_CMD_DO_REPOSITION,
    }
)


@dataclass
class ProtocolCounters:
    """Protocol-level outcomes (link-level rejections are in LinkCounters)."""

    messages: int = 0
    not_for_us: int = 0
    unhandled_messages: int = 0
    unhandled_by_type: dict[str, int] = field(default_factory=dict)
    commands: int = 0
    commands_by_result: dict[int, int] = field(default_factory=dict)
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    out_of_range: int = 0
    last_rejection: str = ""


class VehicleProtocol:
    """Dispatches incoming MAVLink messages for one vehicle (system_id, component_id)."""

    def __init__(
        self,
        streams: TelemetryStreams,
        flavour_name: str,
        system_id: int = 1,
        component_id: int = 1,
        origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
        battery: BatteryConfig | None = None,
    ) -> None:
        self.streams = streams
        self.flavour_name = flavour_name
        self.params = ParameterTable(
            flavour_name, vehicle_params(flavour_name, battery or BatteryConfig(), system_id)
        )
        self.system_id = system_id
        self.component_id = component_id
        self.origin = origin
        self.counters = ProtocolCounters()
        self.mission = MissionService(
            self._check_list, self._on_list_change, home_slot=flavour_name == "ardupilot"
        )
        self._pending_fence: Fence | None = None
        self._pending_mission: tuple[MissionItem, ...] | None = None
        self._text_id = 0
        self._requested: list[str] = []
        self._command_frame: int | None = None
        self._last_reject_text_s = -math.inf
        self._handlers: dict[str, Callable[[Any, Snapshot], list[Any]]] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_setpoint,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_setpoint,
            "TIMESYNC": self._on_timesync,
            "HEARTBEAT": lambda m, s: [],
            "PING": self._on_ping,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            **dict.fromkeys(MissionService.MESSAGES, self._on_mission),
        }
        self._commands: dict[int, Callable[[tuple[float, ...], Snapshot], CommandResult]] = {
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            mavlink2.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink2.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink2.MAV_CMD_NAV_LAND: lambda p, s: s.autopilot.land(s.t_s, s.vehicle),
            mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, s: s.autopilot.return_to_launch(
                s.t_s, s.vehicle
            ),
            mavlink2.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            mavlink2.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            mavlink2.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._cmd_protocol_version,
            mavlink2.MAV_CMD_DO_FENCE_ENABLE: self._cmd_fence_enable,
            mavlink2.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_mission_current,
            mavlink2.MAV_CMD_MISSION_START: self._cmd_mission_start,
        }
        self._replies: list[Any] = []

    # ------------------------------------------------------------------ dispatch
    def handle(self, msg: Any, snap: Snapshot) -> list[Any]:
        """Replies to one incoming message (empty for most)."""
        self.counters.messages += 1
        kind = msg.get_type()
        handler = self._handlers.get(kind)
        if handler is None:
            c = self.counters
            c.unhandled_messages += 1
            if kind in c.unhandled_by_type or len(c.unhandled_by_type) < 64:
                c.unhandled_by_type[kind] = c.unhandled_by_type.get(kind, 0) + 1
            return []
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.system_id):
            self.counters.not_for_us += 1
            return []
        comp = getattr(msg, "target_component", None)
        if comp is not None and kind.startswith("COMMAND") and comp not in (0, self.component_id):
            self.counters.not_for_us += 1
            return []
        return handler(msg, snap)

    def busy(self, autopilot: Autopilot) -> bool:
        """Whether outgoing() has work besides due telemetry (an upload to time out, mission progress)."""
        return self.mission.uploading or bool(autopilot.mission_progress)

    def outgoing(self, snap: Snapshot, due: list[str]) -> list[Any]:
        """The telemetry messages named in due (from TelemetryStreams.due) and queued STATUSTEXTs."""
        out = [
            self._build(name, snap) for name in due if name != "FENCE_STATUS" or self._fence_status_due(snap)
        ]
        out.extend(self.mission.poll(snap.t_s))
        progress = snap.autopilot.mission_progress
        while progress:
            kind, seq = progress.popleft()
            if kind == "reached":
                out.append(mavlink2.MAVLink_mission_item_reached_message(seq))
            else:
                self.mission.current_seq = seq
                out.append(self._mission_current(snap))
        for text in self.mission.take_errors():
            out.extend(self.statustext(SEV_WARNING, text))
        events = snap.autopilot.events
        while events:
            ev = events.popleft()
            out.extend(self.statustext(ev.severity, ev.text))
        return out

    def statustext(self, severity: int, text: str) -> list[Any]:
        """STATUSTEXT message(s) for text (chunked beyond 50 bytes, see the module docstring)."""
        if len(text.encode("utf-8", errors="replace")) > STATUSTEXT_CHUNK:
            self._text_id = self._text_id % 0xFFFF + 1
        return statustext_messages(severity, text, self._text_id)

    def _fence_status_due(self, snap: Snapshot) -> bool:
        return self.flavour_name == "ardupilot" and snap.autopilot.fence_active()

    def _mission_current(self, snap: Snapshot) -> Any:
        ap = snap.autopilot
        in_mission = ap.mode.behaviour is Behaviour.MISSION
        return self.mission.mission_current(ap.mission_state, 1 if in_mission else 2)

    def _build(self, name: str, snap: Snapshot) -> Any:
        if name == "MISSION_CURRENT":
            return self._mission_current(snap)
        return telemetry.build(name, snap)

    def _ack(self, command: int, result: CommandResult, msg: Any, snap: Snapshot) -> list[Any]:
        c = self.counters
        c.commands += 1
        c.commands_by_result[result.result] = c.commands_by_result.get(result.result, 0) + 1
        out = [
            mavlink2.MAVLink_command_ack_message(
                command, result.result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        ]
        if result.result != ACCEPTED and result.text:
            sev = SEV_NOTICE if result.result == UNSUPPORTED else SEV_WARNING
            out.extend(self.statustext(sev, f"cmd {command}: {result.text}"))
        return out

    def _run_command(self, command: int, params: tuple[float, ...], msg: Any, snap: Snapshot) -> list[Any]:
        fn = self._commands.get(command)
        if fn is None:
            result = CommandResult(UNSUPPORTED, "unsupported command")
        else:
            result = fn(params, snap)
            if result.result == DENIED and result.text.startswith("param"):
                self.counters.out_of_range += 1
        out = self._ack(command, result, msg, snap)
        out.extend(self._replies)
        out.extend(self._build(name, snap) for name in self._requested)
        self._replies.clear()
        self._requested.clear()
        return out

    def _on_command_long(self, msg: Any, snap: Snapshot) -> list[Any]:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command_frame = None
        return self._run_command(msg.command, tuple(float(p) for p in params), msg, snap)

    def _on_command_int(self, msg: Any, snap: Snapshot) -> list[Any]:
        latlon = msg.command in _LAT_LON_COMMANDS
        scale = 1e-7 if latlon else 1.0
        # INT32_MAX in x/y means "not given" for position commands (as NaN in COMMAND_LONG)
        x = math.nan if latlon and msg.x == 0x7FFFFFFF else msg.x * scale
        y = math.nan if latlon and msg.y == 0x7FFFFFFF else msg.y * scale
        params = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
        self._command_frame = int(msg.frame)
        return self._run_command(msg.command, tuple(float(p) for p in params), msg, snap)

    def _on_set_mode(self, msg: Any, snap: Snapshot) -> list[Any]:
        if not msg.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = CommandResult(DENIED, "base_mode lacks MAV_MODE_FLAG_CUSTOM_MODE_ENABLED")
        else:
            result = snap.autopilot.request_mode(msg.custom_mode, snap.t_s, snap.vehicle)
        return self._ack(mavlink2.MAVLINK_MSG_ID_SET_MODE, result, msg, snap)

    def _on_timesync(self, msg: Any, snap: Snapshot) -> list[Any]:
        if msg.tc1 != 0:
            return []
        return [mavlink2.MAVLink_timesync_message(int(snap.t_s * 1e9), msg.ts1)]

    # ------------------------------------------------------------------ parameters
    def _param_value(self, spec: ParamSpec, snap: Snapshot) -> Any:
        table = self.params
        value = table.wire(spec, table.value(spec, snap.autopilot.config))
        return mavlink2.MAVLink_param_value_message(
            spec.name.encode(), value, spec.param_type, len(table), table.index_of(spec.name)
        )

    def _on_param_list(self, msg: Any, snap: Snapshot) -> list[Any]:
        return [self._param_value(spec, snap) for spec in self.params.specs]

    def _on_param_read(self, msg: Any, snap: Snapshot) -> list[Any]:
        if 0 <= msg.param_index < len(self.params):
            spec: ParamSpec | None = self.params.specs[msg.param_index]
        else:
            spec = self.params.spec(param_id(msg.param_id))
        if spec is None:  # as PX4: no PARAM_VALUE for an unknown parameter
            return self._rejection(f"unknown parameter {param_id(msg.param_id)!r}", snap)
        return [self._param_value(spec, snap)]

    def _on_param_set(self, msg: Any, snap: Snapshot) -> list[Any]:
        name = param_id(msg.param_id)
        spec = self.params.spec(name)
        if spec is None:
            return self._rejection(f"unknown parameter {name!r}", snap)
        ap = snap.autopilot
        value = self.params.unwire(spec, msg.param_value, msg.param_type)
        try:
            ap.reconfigure(self.params.apply(spec, value, ap.config))
        except ValueError as exc:
            self.counters.out_of_range += 1
            return [self._param_value(spec, snap), *self._rejection(str(exc), snap, force=True)]
        return [self._param_value(spec, snap)]

    def _on_ping(self, msg: Any, snap: Snapshot) -> list[Any]:
        if msg.target_system != 0:  # a reply to someone's ping, not a request
            return []
        return [
            mavlink2.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
        ]

    def _on_setpoint(self, msg: Any, snap: Snapshot) -> list[Any]:
        c = self.counters
        local = msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
        raw = RawTarget(
            msg.coordinate_frame,
            msg.type_mask,
            (msg.x, msg.y, msg.z) if local else (msg.lat_int, msg.lon_int, msg.alt),
            (msg.vx, msg.vy, msg.vz),
            (msg.afx, msg.afy, msg.afz),
            msg.yaw,
            msg.yaw_rate,
        )
        v = snap.vehicle
        try:
            if local:
                sp = local_setpoint(raw, v.pos_ned_m, v.yaw_rad)
            else:
                home = snap.autopilot.home_ned_m
                sp = global_setpoint(raw, snap.origin, snap.origin[2] - home[2])
        except SetpointError as exc:
            c.setpoints_rejected += 1
            c.out_of_range += 1
            return self._rejection(f"setpoint {exc}", snap)
        result = snap.autopilot.offer_setpoint(sp, snap.t_s)
        if result.result != ACCEPTED:
            c.setpoints_rejected += 1
            return self._rejection(f"setpoint: {result.text}", snap)
        c.setpoints_accepted += 1
        return []

    def _rejection(self, text: str, snap: Snapshot, force: bool = False) -> list[Any]:
        self.counters.last_rejection = text
        if not force and snap.t_s - self._last_reject_text_s < 1.0:
            return []
        self._last_reject_text_s = snap.t_s
        return self.statustext(SEV_WARNING, text)

    # ------------------------------------------------------------------ commands
    def _cmd_arm(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        if p[0] not in (0.0, 1.0):
            return CommandResult(DENIED, f"param1 must be 0 (disarm) or 1 (arm), got {p[0]!r}")
        return snap.autopilot.arm(p[0] == 1.0, p[1] == FORCE_MAGIC, snap.t_s, snap.vehicle, snap.battery)

    def _cmd_set_mode(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        if not math.isfinite(p[0]) or not int(p[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return CommandResult(DENIED, f"param1 base_mode {p[0]!r} lacks CUSTOM_MODE_ENABLED")
        custom = snap.autopilot.flavour.custom_mode_from_command(p[1], p[2])
        if custom is None:
            return CommandResult(DENIED, f"param2/3: mode {p[1]!r}/{p[2]!r} is not an integer mode")
        return snap.autopilot.request_mode(custom, snap.t_s, snap.vehicle)

    def _cmd_takeoff(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        ap = snap.autopilot
        alt = p[6]
        if ap.flavour.name == "px4" and math.isfinite(alt):  # PX4: param7 is AMSL
            alt = alt - (snap.origin[2] - ap.home_ned_m[2])
        return ap.takeoff(alt, snap.t_s, snap.vehicle)

    def _cmd_set_home(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        ap = snap.autopilot
        if p[0] == 1.0:
            return ap.set_home(snap.estimate.pos_ned_m)
        lat, lon, alt = p[4], p[5], p[6]
        if not (math.isfinite(lat) and -90 <= lat <= 90 and math.isfinite(lon) and -180 <= lon <= 180):
            return CommandResult(DENIED, f"param5/6: ({lat!r}, {lon!r}) is not a latitude/longitude")
        if not math.isfinite(alt):
            return CommandResult(DENIED, f"param7: altitude {alt!r} is not finite")
        n, e, d = geodetic_to_ned(lat, lon, alt, *snap.origin)
        if math.hypot(n, e) > 100_000:
            return CommandResult(DENIED, "param5/6: home is more than 100 km from the origin")
        return ap.set_home((n, e, d))

    def _cmd_set_interval(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        msg_id = int(p[0]) if math.isfinite(p[0]) else -1
        error = self.streams.set_interval_us(msg_id, p[1])
        return CommandResult(DENIED, error) if error else CommandResult(ACCEPTED)

    def _cmd_get_interval(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        msg_id = int(p[0]) if math.isfinite(p[0]) else -1
        self._replies.append(
            mavlink2.MAVLink_message_interval_message(msg_id, self.streams.interval_us(msg_id))
        )
        return CommandResult(ACCEPTED)

    def _cmd_request_message(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        msg_id = int(p[0]) if math.isfinite(p[0]) and 0 <= p[0] < 2**24 else -1
        if msg_id == MAVLINK_MSG_ID_PROTOCOL_VERSION:
            self._replies.append(protocol_version())
            return CommandResult(ACCEPTED)
        name = telemetry.NAME_OF_ID.get(msg_id)
        if name is None:
            return CommandResult(UNSUPPORTED, f"message id {msg_id} is not provided")
        self._requested.append(name)
        return CommandResult(ACCEPTED)

    def _cmd_capabilities(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        self._requested.append("AUTOPILOT_VERSION")
        return CommandResult(ACCEPTED)

    # ------------------------------------------------------------------ mission, fence, rally
    def _on_mission(self, msg: Any, snap: Snapshot) -> list[Any]:
        if self.mission.home_slot:
            h = snap.autopilot.home_ned_m
            self.mission.set_home(*ned_to_geodetic(h[0], h[1], h[2], *snap.origin))
        out = self.mission.handle(msg, snap.t_s)
        fence, self._pending_fence = self._pending_fence, None
        if fence is not None:
            snap.autopilot.set_fence(fence)
        items, self._pending_mission = self._pending_mission, None
        if items is not None:
            snap.autopilot.set_mission(self.mission_steps(items, snap))
        if msg.get_type() == "MISSION_SET_CURRENT" and out:
            snap.autopilot.set_mission_index(self.mission.current_seq)
        for text in self.mission.take_errors():
            out.extend(self.statustext(SEV_WARNING, text))
        return out

    def _fence_of(self, items: tuple[MissionItem, ...]) -> Fence:
        for it in items:
            if it.frame not in GLOBAL_FRAMES:
                raise FenceError(it.seq, f"frame {it.frame} is not a global (latitude/longitude) frame")
        vertices = [FenceVertex(it.command, it.param1, it.lat_deg, it.lon_deg) for it in items]
        return fence_from_items(vertices, self.origin)

    def _check_list(self, kind: int, items: tuple[MissionItem, ...]) -> str:
        if kind != mission_mod.FENCE:
            return ""
        try:
            self._fence_of(items)
        except FenceError as exc:
            return str(exc)
        return ""

    def _on_list_change(self, kind: int, items: tuple[MissionItem, ...]) -> None:
        if kind == mission_mod.FENCE:
            self._pending_fence = self._fence_of(items)
        elif kind == mission_mod.MISSION:
            self._pending_mission = items

    def mission_steps(self, items: tuple[MissionItem, ...], snap: Snapshot) -> tuple[MissionStep, ...]:
        return steps_from_items(items, snap.origin, snap.autopilot.home_ned_m, self.mission.home_slot)

    def _cmd_mission_start(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        ap = snap.autopilot
        first = p[0]
        if not (math.isfinite(first) and first == int(first) and first >= 0):
            return CommandResult(DENIED, f"param1: first item {first!r} is not an index")
        if first > 0:
            reason = self.mission.set_current(int(first))
            if reason:
                return CommandResult(DENIED, f"param1: {reason}")
            ap.set_mission_index(int(first))
        return ap.request_mode(ap.flavour.mode(ap.flavour.mission_mode).custom_mode, snap.t_s, snap.vehicle)

    def _cmd_set_mission_current(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        seq = p[0]
        if not (math.isfinite(seq) and seq == int(seq)):
            return CommandResult(DENIED, f"param1: mission item {seq!r} is not an integer")
        reason = self.mission.set_current(int(seq))
        if reason:
            return CommandResult(DENIED, f"param1: {reason}")
        snap.autopilot.set_mission_index(int(seq))
        self._requested.append("MISSION_CURRENT")
        return CommandResult(ACCEPTED)

    def _cmd_fence_enable(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        if p[0] == 2.0:  # ArduPilot: disable the floor only (the stub has no floor)
            return CommandResult(ACCEPTED)
        if p[0] not in (0.0, 1.0):
            return CommandResult(DENIED, f"param1 must be 0 (disable), 1 (enable) or 2, got {p[0]!r}")
        return snap.autopilot.enable_fence(p[0] == 1.0)

    # ------------------------------------------------------------------ more commands
    def _cmd_protocol_version(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        self._replies.append(protocol_version())
        return CommandResult(ACCEPTED)

    def _cmd_reposition(self, p: tuple[float, ...], snap: Snapshot) -> CommandResult:
        ap, v = snap.autopilot, snap.vehicle
        speed, flags, yaw_deg, lat, lon, alt = p[0], p[1], p[3], p[4], p[5], p[6]
        if not math.isfinite(flags) or flags != int(flags) or not 0 <= flags < 256:
            return CommandResult(DENIED, f"param2: flags {flags!r} are not a bitmask")
        if not (math.isnan(yaw_deg) or (math.isfinite(yaw_deg) and abs(yaw_deg) <= 360)):
            return CommandResult(DENIED, f"param4: yaw {yaw_deg!r} deg is not NaN or within +-360")
        n, e, d = v.pos_ned_m
        if not (math.isnan(lat) and math.isnan(lon)):
            if not (math.isfinite(lat) and -90 <= lat <= 90 and math.isfinite(lon) and -180 <= lon <= 180):
                return CommandResult(DENIED, f"param5/6: ({lat!r}, {lon!r}) is not a latitude/longitude")
            n, e, _ = geodetic_to_ned(lat, lon, snap.origin[2], *snap.origin)
            if math.hypot(n, e) > 100_000:
                return CommandResult(DENIED, "param5/6: target is more than 100 km from the origin")
        if not math.isnan(alt):
            if not (math.isfinite(alt) and abs(alt) < 20_000):
                return CommandResult(DENIED, f"param7: altitude {alt!r} m is not finite")
            home_amsl = snap.origin[2] - ap.home_ned_m[2]
            amsl = alt + home_amsl if self._command_frame in FRAME_GLOBAL_RELATIVE else alt
            d = snap.origin[2] - amsl
            if d > ap.home_ned_m[2] - 0.5:
                return CommandResult(DENIED, f"param7: altitude {alt!r} m is less than 0.5 m above home")
        yaw = math.nan if math.isnan(yaw_deg) else math.radians(yaw_deg)
        return ap.reposition((n, e, d), yaw, speed, bool(int(flags) & DO_REPOSITION_CHANGE_MODE), v)

    def _on_request_data_stream(self, msg: Any, snap: Snapshot) -> list[Any]:
        """ArduPilot's stream-group rates (PX4 ignores the message, as does its flavour here)."""
        if self.flavour_name != "ardupilot":
            return []
        if not 0 <= msg.req_stream_id <= 12:
            return self._rejection(f"REQUEST_DATA_STREAM: {msg.req_stream_id} is not a MAV_DATA_STREAM", snap)
        names = DATA_STREAMS.get(msg.req_stream_id, ())  # RAW_SENSORS, RC_CHANNELS ...: none simulated
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        for name in names:
            self.streams.set_group_rate_hz(name, hz)
        return []


def protocol_version() -> Any:
    """PROTOCOL_VERSION: MAVLink 2 (200), min 100; the hashes are unknown (zero)."""
    return MAVLink_protocol_version_message(200, 100, 200, [0] * 8, [0] * 8)
