"""The companion's asyncio MAVLink link to one autopilot (PX4 or ArduPilot), never blocking the loop.

Typical use (inside a running event loop)::

    link = await MavlinkLink.open("udpin:0.0.0.0:14540", tlog_path=Path("runs/flight.tlog"))
    await link.wait_vehicle(timeout_s=10)          # first autopilot HEARTBEAT: PX4 or ArduPilot
    await link.request_telemetry({"LOCAL_POSITION_NED": 30, "EXTENDED_SYS_STATE": 5})
    await link.arm(); await link.takeoff(10.0)
    # offboard: the setpoint stream must be running (> 2 Hz) before PX4 accepts OFFBOARD
    link.send_setpoint(pos, vel, acc, yaw_rad)     # ... every 20 ms of vehicle time
    await link.start_offboard()
    ...
    await link.land(); await link.close()

What happens inside:

* Receiving: the transport's descriptor is registered with ``loop.add_reader``; each readable
  event decodes what is waiting (:mod:`~companion.mavlink.codec`), writes it to the tlog, and updates the
  clock, link health, command acknowledgements and the :class:`VehicleState` snapshot.
* Sending: :meth:`send` encodes (and signs) a message and hands it to the non-blocking
  transport; our own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) goes out once a second.
* Time: :meth:`vehicle_time_s` follows the vehicle's stamps (:mod:`~companion.mavlink.clock`), so under a
  SITL ``--speedup K`` vehicle time runs K times faster than the wall; telemetry rates and
  :meth:`sleep_vehicle` are in vehicle time. Command timeouts, ``wait_*`` timeouts and the
  heartbeat timeout are wall seconds (they bound how long *we* wait).
* Link loss (:mod:`~companion.mavlink.health`): no vehicle HEARTBEAT for ``heartbeat_timeout_s`` -> LOST;
  heartbeats again -> RECONNECTED (telemetry rates requested earlier are requested again).
  UDP needs no reconnecting; a TCP connection or serial device that goes away is reopened
  once a second. What to do meanwhile (stop streaming, re-assess) is the mission's decision.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.events import LinkEventStream
from companion.mavlink.health import LinkMonitor, LinkStatus
from companion.mavlink.link_io import LinkIO
from companion.mavlink.modes import HOLD_MODE, OFFBOARD_MODE, mode_params
from companion.mavlink.signing import load_signing_key
from companion.mavlink.tlog import TlogWriter, VehicleTimeStamps
from companion.mavlink.transport import DiscoveryTimeoutError, UdpTransport, open_transport, parse_url
from companion.mavlink.values import Autopilot, LinkCounters, LinkEvent, VehicleState

log = logging.getLogger(__name__)

MAV_COMP_ID_ONBOARD_COMPUTER = 191
TYPE_MASK_PX4 = 0x0800        # position + velocity + acceleration + yaw (ignore yaw rate)
TYPE_MASK_ARDUPILOT = 0x0C00  # position + velocity + acceleration (ArduPilot steers yaw itself)
MAV_FRAME_LOCAL_NED = 1
MAX_SLEEP_SLICE_S = 0.25      # sleep_vehicle re-reads the clock rate at least this often (wall s)


def message_id(name: str) -> int:
    """MAVLink message id of a message name such as "LOCAL_POSITION_NED" (ValueError naming it)."""
    value = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}", None) if isinstance(name, str) else None
    if not isinstance(value, int):
        raise ValueError(f"unknown MAVLink message name {name!r} (e.g. LOCAL_POSITION_NED, BATTERY_STATUS)")
    return value


def _vec3(name: str, value: Sequence[float] | Any) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers (north, east, down), got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be finite, got {(x, y, z)!r}")
    return x, y, z


def _check_open_args(target_system: int | None, target_component: int, tlog_path: Path | None,
                     connect_timeout_s: float) -> None:
    if target_system is not None and not 1 <= target_system <= 255:
        raise ValueError(f"target_system must be 1..255, got {target_system!r}")
    if not 0 <= target_component <= 255:
        raise ValueError(f"target_component must be 0..255, got {target_component!r}")
    if tlog_path is not None and not Path(tlog_path).parent.is_dir():
        raise ValueError(f"tlog {tlog_path}: folder {Path(tlog_path).parent} does not exist")
    if not (math.isfinite(connect_timeout_s) and connect_timeout_s > 0):
        raise ValueError(f"connect_timeout_s must be a positive number of seconds, got {connect_timeout_s!r}")


class MavlinkLink(LinkIO):
    """One MAVLink connection to one vehicle (see the module docstring). Create with :meth:`open`."""

    @classmethod
    async def open(cls, url: str, *, source_system: int = 245,
                   source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER, heartbeat_timeout_s: float = 3.0,
                   tlog_path: Path | None = None, signing_key_path: Path | None = None,
                   accept_unsigned: bool = False, target_system: int | None = None, target_component: int = 1,
                   connect_timeout_s: float = 3.0) -> MavlinkLink:
        """Open the connection (nothing is sent before it is up, nothing is left open on error).

        Args:
            url: connection string (:func:`~companion.mavlink.transport.parse_url`): udpin:HOST:PORT,
                udpout:HOST:PORT, udpbcast:HOST:PORT, tcp:HOST:PORT, /dev/ttyUSB0[,BAUD].
            source_system / source_component: our MAVLink ids (default 245 / 191, the onboard
                computer).
            heartbeat_timeout_s: vehicle HEARTBEAT silence (wall s) that counts as link loss.
            tlog_path: write every frame sent and received to this .tlog (appended to).
            signing_key_path: MAVLink 2 signing key file (32 bytes or 64 hex digits): outgoing
                frames are signed; incoming ones must be signed too unless accept_unsigned.
            target_system / target_component: talk to this vehicle only (default: the first
                autopilot whose HEARTBEAT arrives).
            connect_timeout_s: TCP connect timeout (wall s).

        Raises:
            ValueError: a bad URL, argument or key file, naming it.
            LinkOpenError: the URL is well formed but cannot be opened (port in use, no device...).
        """
        parsed = parse_url(url)
        monitor = LinkMonitor(heartbeat_timeout_s)
        _check_open_args(target_system, target_component, tlog_path, connect_timeout_s)
        counters = LinkCounters()
        key = load_signing_key(Path(signing_key_path)) if signing_key_path is not None else None
        codec = MavlinkCodec(source_system, source_component, counters, key, accept_unsigned)
        transport = await open_transport(parsed, connect_timeout_s)
        stamps = VehicleTimeStamps()  # the tlog is stamped in vehicle time (mav_tlog)
        try:
            tlog = TlogWriter(Path(tlog_path), clock=stamps) if tlog_path is not None else None
        except ValueError:
            transport.close()
            raise
        target = (target_system, target_component) if target_system is not None else None
        link = cls(parsed, transport, codec, counters, monitor, tlog, target, connect_timeout_s)
        stamps.bind(link.vehicle_time_s)
        return link

    # ------------------------------------------------------------------ state and time
    @property
    def state(self) -> VehicleState:
        """The latest telemetry snapshot (immutable; never awaits)."""
        return self._tracker.state

    @property
    def connected(self) -> bool:
        """Whether the vehicle's heartbeat is current (status UP)."""
        return self._monitor.status is LinkStatus.UP

    @property
    def link_status(self) -> LinkStatus:
        return self._monitor.status

    def vehicle_time_s(self) -> float:
        """The vehicle's clock now, s since its boot: the latest stamps extrapolated at the measured
        rate (K x wall under a SITL speedup K). 0.0 before the first stamp; never decreasing
        except when the vehicle restarts."""
        return self._vehicle_time_at(time.monotonic())  # under io_lock: the stream's thread reads it too

    @property
    def vehicle_clock_rate(self) -> float:
        """Measured vehicle seconds per wall second (1 for a real vehicle)."""
        return self._clock.rate

    async def sleep_vehicle(self, dt_s: float) -> None:
        """Sleep dt_s seconds of vehicle time (dt_s / rate wall seconds, re-checked as stamps arrive).

        Before the first stamp, sleeps dt_s / prior rate of wall time. Returns early if the
        vehicle restarts meanwhile (its clock began again).
        """
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"sleep_vehicle: dt_s must be a finite number >= 0, got {dt_s!r}")
        if not self._clock.synced:
            await asyncio.sleep(self._clock.wall_duration_s(dt_s))
            return
        resets = self._clock.resets
        target = self.vehicle_time_s() + dt_s
        while self._clock.resets == resets:
            remaining = target - self.vehicle_time_s()
            if remaining <= 0:
                return
            await asyncio.sleep(min(self._clock.wall_duration_s(remaining), MAX_SLEEP_SLICE_S))

    async def wait_vehicle(self, timeout_s: float) -> None:
        """Wait (wall s) for the first HEARTBEAT of an autopilot; sets autopilot and target ids.

        Raises DiscoveryTimeoutError (a TimeoutError and a LinkOpenError) naming the URL and what
        did arrive (bad frames, other senders...), ConnectionError when the link is closed.
        """
        if self._discovered.done():
            self._discovered.result()  # ConnectionError once the link is closed
            return
        try:
            await asyncio.wait_for(asyncio.shield(self._discovered), timeout_s)
        except TimeoutError:
            c = self.counters
            raise DiscoveryTimeoutError(
                f"no autopilot HEARTBEAT on {self.url} within {timeout_s:g} s (received {c.received} "
                f"messages, {c.bad_data + c.truncated} bad frames, {c.bad_signature} bad signatures, "
                f"{c.unsigned_rejected} unsigned rejected, {self._ignored_heartbeats} heartbeats of "
                f"non-autopilots)") from None

    async def wait_until(self, predicate: Callable[[VehicleState], bool], timeout_s: float,
                         what: str = "condition") -> VehicleState:
        """The first snapshot (now or later) satisfying predicate; TimeoutError after timeout_s (wall).

        what names the condition in the error; ConnectionError if the link closes meanwhile.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            s = self.state
            if predicate(s):
                return s
            if self._closed:
                raise ConnectionError(f"{self.url}: link closed while waiting for {what}")
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise TimeoutError(f"{self.url}: {what} not met within {timeout_s:g} s "
                                   f"(mode {s.mode_name!r}, armed {s.armed}, in_air {s.in_air}, "
                                   f"link {self.link_status.value})")
            fut: asyncio.Future[None] = loop.create_future()
            self._state_waiters.append(fut)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(fut, remaining)

    # ------------------------------------------------------------------ events
    def events(self, maxsize: int = 64) -> LinkEventStream:
        """A new async iterator of LinkEvents (CONNECTED, LOST, RECONNECTED) from now on;
        it ends when the link closes. Check :attr:`connected` for the state before it."""
        return self._events.stream(maxsize)

    def add_event_callback(self, callback: Callable[[LinkEvent], object]) -> None:
        """Call callback(event) on the loop for every LinkEvent."""
        self._events.add_callback(callback)

    # ------------------------------------------------------------------ commands
    async def command_long(self, command: int, *params: float, retries: int = 3, timeout_s: float = 1.0,
                           check: bool = True) -> int:
        """Send COMMAND_LONG to the vehicle until acknowledged (``link_commands``); its MAV_RESULT.

        Raises CommandError (result None: no ack after 1 + retries attempts of timeout_s wall
        seconds each; else the refusal), ValueError on bad arguments, RuntimeError before a
        vehicle is known.
        """
        target = self._require_target()
        if self._closed:
            raise ConnectionError(f"{self.url}: link closed")
        return await self._commands.command_long(target, command, params, retries=retries,
                                                 timeout_s=timeout_s, check=check)

    async def request_telemetry(self, rates_hz: Mapping[str, float]) -> None:
        """Ask for messages at rates (Hz of vehicle time; 0 stops one) with MAV_CMD_SET_MESSAGE_INTERVAL.

        Every name and rate is checked before anything is sent (ValueError naming it); then
        one acknowledged command per message, in order (CommandError stops at the refused
        one). Accepted rates are requested again after a reconnection.
        """
        plan = []
        for name, hz in rates_hz.items():
            msg_id = message_id(name)
            if isinstance(hz, bool) or not isinstance(hz, int | float) or not (math.isfinite(hz) and hz >= 0):
                raise ValueError(f"telemetry rate of {name}: {hz!r} is not a finite number of Hz >= 0")
            plan.append((name, msg_id, float(hz)))
        for name, msg_id, hz in plan:
            interval_us = -1.0 if hz == 0 else 1e6 / hz
            await self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval_us)
            self._rates[name] = hz

    async def request_message(self, name: str) -> None:
        """Ask the vehicle to send one message now (MAV_CMD_REQUEST_MESSAGE)."""
        await self.command_long(mavlink2.MAV_CMD_REQUEST_MESSAGE, float(message_id(name)))

    async def set_mode(self, name: str) -> None:
        """Switch to the flavour's mode called name ("OFFBOARD", "AUTO.LOITER", "GUIDED", ...)."""
        params = mode_params(self._require_autopilot(), name, self.state.armed)
        await self.command_long(mavlink2.MAV_CMD_DO_SET_MODE, *params)

    async def arm(self) -> None:
        """Arm the motors (MAV_CMD_COMPONENT_ARM_DISARM 1); CommandError if the vehicle refuses.

        ArduPilot is switched to GUIDED first (the companion-computer flow: without an RC
        transmitter, arming in STABILIZE fails its throttle checks, and takeoff needs GUIDED).
        """
        if self._require_autopilot() is Autopilot.ARDUPILOT and self.state.mode_name != "GUIDED":
            await self.set_mode("GUIDED")
        await self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    async def disarm(self, force: bool = False) -> None:
        """Disarm; force (magic 21196) disarms even in the air -- the vehicle falls."""
        await self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0 if force else 0.0)

    async def takeoff(self, altitude_m: float) -> None:
        """Take off to altitude_m above home (MAV_CMD_NAV_TAKEOFF), armed first.

        PX4: param7 is an altitude above mean sea level, so home's altitude is needed (asked
        for with REQUEST_MESSAGE when no HOME_POSITION has arrived yet); PX4 then climbs in
        AUTO.TAKEOFF and switches to AUTO.LOITER. ArduPilot: takes off in GUIDED (switched to if
        needed; takeoff is refused elsewhere), param7 relative to home.
        """
        if not (math.isfinite(altitude_m) and 0 < altitude_m <= 10_000):
            raise ValueError(f"takeoff: altitude_m must be in (0, 10000] m above home, got {altitude_m!r}")
        nan = math.nan
        if self._require_autopilot() is Autopilot.PX4:
            home_alt = await self._home_alt_amsl_m()
            amsl_m = home_alt + altitude_m
            await self.command_long(mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, amsl_m)
            return
        if self.state.mode_name != "GUIDED":
            await self.set_mode("GUIDED")
        await self.command_long(mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)

    async def _home_alt_amsl_m(self) -> float:
        if self.state.home_alt_amsl_m is None:
            await self.request_message("HOME_POSITION")
            await self.wait_until(lambda s: s.home_alt_amsl_m is not None, 2.0, "HOME_POSITION")
        alt = self.state.home_alt_amsl_m
        assert alt is not None
        return alt

    async def land(self) -> None:
        """Land where the vehicle is (MAV_CMD_NAV_LAND; both flavours switch to their land mode)."""
        latlon = math.nan if self._require_autopilot() is Autopilot.PX4 else 0.0
        await self.command_long(mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, latlon, latlon, math.nan)

    async def return_to_launch(self) -> None:
        """Fly home and land (MAV_CMD_NAV_RETURN_TO_LAUNCH)."""
        await self.command_long(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    async def hold(self) -> None:
        """Stop and hold position: PX4 AUTO.LOITER, ArduPilot BRAKE."""
        await self.set_mode(HOLD_MODE[self._require_autopilot()])

    async def start_offboard(self) -> None:
        """Hand the vehicle to our setpoints: PX4 OFFBOARD, ArduPilot GUIDED.

        PX4 accepts OFFBOARD only while a setpoint stream is running (> 2 Hz, caller's job:
        send setpoints first and keep sending; PX4 leaves OFFBOARD by its COM_OF_LOSS_T
        failsafe when the stream stops). Otherwise CommandError(TEMPORARILY_REJECTED).
        """
        await self.set_mode(OFFBOARD_MODE[self._require_autopilot()])

    # ------------------------------------------------------------------ setpoints
    def send_setpoint(self, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float],
                      acc_ned_m_s2: Sequence[float], yaw_rad: float) -> None:
        """Send SET_POSITION_TARGET_LOCAL_NED now (non-blocking), stamped with vehicle time.

        Args:
            pos_ned_m / vel_ned_m_s / acc_ned_m_s2: (3,) local NED target, m, m/s, m/s^2.
            yaw_rad: heading, rad (PX4 only; ArduPilot's type mask 0x0C00 leaves yaw to it).
        Raises ValueError naming a non-finite or mis-shaped field, RuntimeError before a vehicle is known.
        """
        msg = self._setpoint_message(self.vehicle_time_s(), pos_ned_m, vel_ned_m_s, acc_ned_m_s2, yaw_rad)
        self.send(msg)
        self.counters.setpoints += 1

    def _setpoint_message(self, t_vehicle_s: float, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float],
                          acc_ned_m_s2: Sequence[float], yaw_rad: float) -> Any:
        p = _vec3("pos_ned_m", pos_ned_m)
        v = _vec3("vel_ned_m_s", vel_ned_m_s)
        a = _vec3("acc_ned_m_s2", acc_ned_m_s2)
        if not math.isfinite(yaw_rad):
            raise ValueError(f"yaw_rad must be finite, got {yaw_rad!r}")
        mask = TYPE_MASK_PX4 if self._require_autopilot() is Autopilot.PX4 else TYPE_MASK_ARDUPILOT
        ts, tc = self._require_target()
        t_ms = int(t_vehicle_s * 1000.0) & 0xFFFFFFFF
        return mavlink2.MAVLink_set_position_target_local_ned_message(
            t_ms, ts, tc, MAV_FRAME_LOCAL_NED, mask, *p, *v, *a, yaw_rad, 0.0)

    def setpoint_channel(self) -> SetpointChannel | None:
        """The setpoint stream for a sender in another process (``stream_task``), or None when the
        transport is not UDP (a byte stream cannot take frames from two writers)."""
        t = self._transport
        return SetpointChannel(self, t) if isinstance(t, UdpTransport) else None

    # ------------------------------------------------------------------ lifecycle
    def _on_reconnected(self) -> None:
        if self._rates:  # the vehicle may have restarted and forgotten them
            self._spawn_task(self._reapply_rates(dict(self._rates)), "re-request telemetry rates")

    async def _reapply_rates(self, rates: dict[str, float]) -> None:
        try:
            await self.request_telemetry(rates)
        except Exception as exc:  # logged: nobody awaits this task
            log.warning("%s: re-requesting telemetry rates after reconnection failed: %s", self.url, exc)

    async def close(self) -> None:
        """Stop tasks, fail commands in flight, close the transport and flush/close the tlog. Idempotent."""
        if self._closed:
            return
        await self._shutdown()

    async def __aenter__(self) -> MavlinkLink:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


SETPOINT_LINK_ID = 1  # the signing link id of setpoints put on the wire by the stream's own process


class SetpointChannel:
    """A link's setpoints for a sender in another process that owns a duplicate of the link's UDP socket.

    :meth:`frame` encodes and signs here, in the link's process, on the signing link id
    ``SETPOINT_LINK_ID``: that stream's timestamps then stay monotonic in the order its frames are
    sent, whatever the link sends on its own stream meanwhile. The sender reports each send back
    through :meth:`sent` (tlog record, counters), so the link's books read as if it had sent it.
    """

    def __init__(self, link: MavlinkLink, transport: UdpTransport) -> None:
        self._link = link
        self._transport = transport
        self._codec = link._codec.sibling(SETPOINT_LINK_ID)

    @property
    def socket(self) -> socket.socket:
        """The link's UDP socket (for the sender to duplicate; never read there)."""
        return self._transport.sock

    @property
    def peer(self) -> tuple[str, int] | None:
        """Where the vehicle listens now (it may move: read it for every frame)."""
        return self._transport.peer

    def frame(self, t_vehicle_s: float, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float],
              acc_ned_m_s2: Sequence[float], yaw_rad: float) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED stamped t_vehicle_s, encoded and signed (as ``send_setpoint``)."""
        msg = self._link._setpoint_message(t_vehicle_s, pos_ned_m, vel_ned_m_s, acc_ned_m_s2, yaw_rad)
        with self._link.io_lock:
            return self._codec.encode(msg)

    def sent(self, frame: bytes, ok: bool) -> None:
        """The sender put frame on the wire (ok) or the OS refused it: tlog and counters."""
        link = self._link
        with link.io_lock:
            if link._tlog is not None:
                link._tlog.write(frame)
                link.counters.tlog_records += 1
            link.counters.setpoints += 1
            if not ok:
                link.counters.send_errors += 1
