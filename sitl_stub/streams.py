"""Which telemetry message is due when, in simulated time (rates per simulated second).

``MAV_CMD_SET_MESSAGE_INTERVAL`` changes a rate at run time (interval -1 disables a stream,
0 restores its default); ``MAV_CMD_GET_MESSAGE_INTERVAL`` reads it back.
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
    "BATTERY_STATUS": 1.0,
    "GPS_RAW_INT": 5.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 30.0,
    "ATTITUDE": 30.0,
    "VFR_HUD": 4.0,
    "HOME_POSITION": 0.5,
    "SYSTEM_TIME": 1.0,
    "MISSION_CURRENT": 1.0,
    "FENCE_STATUS": 1.0,  # ArduPilot only, while a fence is enforced (sitl_stub.protocol)
}
ON_REQUEST_ONLY = ("AUTOPILOT_VERSION",)
MAX_RATE_HZ = 500.0


def message_id(name: str) -> int:
    """MAVLink message id of a message name (KeyError naming it)."""
    try:
        return int(getattr(mavlink2, f"MAVLINK_MSG_ID_{name}"))
    except AttributeError:
        raise KeyError(f"unknown MAVLink message {name!r}") from None


NAME_OF_ID = {message_id(n): n for n in (*DEFAULT_RATES_HZ, *ON_REQUEST_ONLY)}


class TelemetryStreams:
    """Per-message intervals in simulated seconds and when each is next due.

    ``interval_s`` is a read-only view: rates change through :meth:`set_interval_us` and
    :meth:`set_group_rate_hz`, which keep :meth:`due`'s cache (the earliest next slot, so most
    physics steps skip the walk over the streams) and its list of the enabled streams.
    """

    def __init__(self, rates_hz: Mapping[str, float] | None = None) -> None:
        rates = dict(DEFAULT_RATES_HZ)
        for name, hz in (rates_hz or {}).items():
            if name not in DEFAULT_RATES_HZ:
                raise ValueError(
                    f"telemetry rate for {name!r}: not a streamed message "
                    f"(streamed: {', '.join(DEFAULT_RATES_HZ)})"
                )
            if not (math.isfinite(hz) and 0 <= hz <= MAX_RATE_HZ):
                raise ValueError(f"telemetry rate for {name}: {hz!r} Hz is outside [0, {MAX_RATE_HZ:g}]")
            rates[name] = hz
        self.defaults_hz = dict(rates)
        self._interval_s = {n: (1.0 / hz if hz > 0 else 0.0) for n, hz in rates.items()}
        self.interval_s: Mapping[str, float] = types.MappingProxyType(self._interval_s)
        self._next_s = dict.fromkeys(rates, 0.0)
        self._enabled: tuple[tuple[str, float], ...] = ()  # (name, interval) of the streams sent
        self._earliest_s = -math.inf  # no stream is due before this simulated time (cache of due())
        self._explicit: set[str] = set()  # set per message by SET_MESSAGE_INTERVAL
        self._changed()

    def _set(self, name: str, interval_s: float) -> None:
        self._interval_s[name] = interval_s
        self._changed()

    def _changed(self) -> None:
        self._enabled = tuple((n, i) for n, i in self._interval_s.items() if i > 0)
        self._earliest_s = -math.inf

    def set_interval_us(self, msg_id: int, interval_us: float) -> str:
        """MAV_CMD_SET_MESSAGE_INTERVAL; returns an error text ('' when accepted)."""
        name = NAME_OF_ID.get(msg_id)
        if name is None or name not in self._interval_s:
            return f"param1: message id {msg_id} is not streamed"
        if interval_us == -1:
            self._set(name, 0.0)
            self._explicit.add(name)
        elif interval_us == 0:
            hz = self.defaults_hz[name]
            self._set(name, 1.0 / hz if hz > 0 else 0.0)
            self._explicit.discard(name)
        elif math.isfinite(interval_us) and interval_us >= 1e6 / MAX_RATE_HZ:
            self._set(name, interval_us * 1e-6)
            self._explicit.add(name)
        else:
            return f"param2: interval {interval_us!r} us is not -1, 0 or >= {1e6 / MAX_RATE_HZ:g}"
        return ""

    def set_group_rate_hz(self, name: str, hz: float) -> None:
        """A stream's rate from ArduPilot's REQUEST_DATA_STREAM, Hz (0 or less stops it; capped).

        One link serves every client here, where a real vehicle gives each serial port its own
        rates: a ground station's stream-group request leaves alone the messages another client
        set one by one with SET_MESSAGE_INTERVAL (the companion's control-loop telemetry).
        """
        if name not in self._interval_s:
            raise KeyError(f"{name!r} is not a streamed message")
        if name in self._explicit:
            return
        hz = min(hz, MAX_RATE_HZ) if math.isfinite(hz) else 0.0
        self._set(name, 1.0 / hz if hz > 0 else 0.0)

    def interval_us(self, msg_id: int) -> int:
        """Current interval of a message, us (-1: disabled or not streamed), for MESSAGE_INTERVAL."""
        name = NAME_OF_ID.get(msg_id)
        if name is None or self._interval_s.get(name, 0.0) <= 0:
            return -1
        return round(self._interval_s[name] * 1e6)

    def due(self, t_s: float) -> list[str]:
        """Names of the streams due at simulated time t_s (each advanced to its next slot)."""
        if t_s < self._earliest_s:
            return []  # most physics steps: nothing due, no walk over the streams
        out = []
        earliest = math.inf
        next_s = self._next_s
        for name, interval in self._enabled:
            nxt = next_s[name]
            if t_s >= nxt:
                out.append(name)
                nxt += interval
                nxt = nxt if nxt > t_s else t_s + interval
                next_s[name] = nxt
            if nxt < earliest:
                earliest = nxt
        self._earliest_s = earliest
        return out
