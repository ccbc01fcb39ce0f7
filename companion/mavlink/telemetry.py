"""Folds decoded telemetry messages into a :class:`VehicleState` snapshot (pure, time passed in).

The link hands every message of the target vehicle to :meth:`TelemetryTracker.update`; the
snapshot is rebuilt lazily, so reading :attr:`TelemetryTracker.state` costs nothing between
updates. Messages (duck-typed pymavlink objects) and the fields read:

* HEARTBEAT: armed (base_mode), custom_mode / mode name, system_status;
* LOCAL_POSITION_NED: position and velocity, NED; ATTITUDE: yaw;
* EXTENDED_SYS_STATE: landed_state (ON_GROUND 1 -> landed; IN_AIR 2, TAKEOFF 3, LANDING 4 -> in air);
* SYS_STATUS and BATTERY_STATUS (battery id 0): voltage, current, remaining charge; energy
  from BATTERY_STATUS.energy_consumed (hJ) when reported (>= 0), else V*I integrated over
  vehicle time (trapezoid, gaps capped at ``MAX_POWER_GAP_S``);
* HOME_POSITION: home (local NED and altitude AMSL).

The latest STATUSTEXT is handed over whole (:meth:`TelemetryTracker.status_text`), once the link's
:class:`~companion.mavlink.statustext.StatusTextAssembler` has put its chunks together.

A position, velocity, yaw or home that is not finite is not folded in (counted in
``TelemetryTracker.non_finite``): the snapshot stays finite whatever arrives.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from companion.mavlink.modes import MAV_MODE_FLAG_SAFETY_ARMED, autopilot_of, mode_name
from companion.mavlink.values import VehicleState

UINT16_MAX = 65535
MAX_POWER_GAP_S = 5.0  # longer silences are integrated as this long (the link was probably down)


class TelemetryTracker:
    """The latest VehicleState of one vehicle, updated message by message."""

    def __init__(self) -> None:
        self._state = VehicleState()
        self._changes: dict[str, Any] = {}
        self._integrated_j = 0.0
        self._reported_j: float | None = None
        self._last_power: tuple[float, float] | None = None  # (vehicle s, W)
        self.non_finite = 0  # messages dropped for a NaN / infinite field
        self._handlers: dict[str, Callable[[Any, float, float], None]] = {
            "HEARTBEAT": self._heartbeat, "LOCAL_POSITION_NED": self._local_position,
            "ATTITUDE": self._attitude, "EXTENDED_SYS_STATE": self._extended_sys_state,
            "SYS_STATUS": self._sys_status, "BATTERY_STATUS": self._battery_status,
            "HOME_POSITION": self._home_position,
        }

    @property
    def state(self) -> VehicleState:
        """The snapshot including every update so far."""
        if self._changes:
            self._state = self._state.replace(**self._changes)
            self._changes = {}
        return self._state

    def handles(self, msg_type: str) -> bool:
        """Whether messages of this type change the snapshot."""
        return msg_type in self._handlers

    def update(self, msg: Any, wall_s: float, vehicle_s: float, stamp_s: float | None = None) -> bool:
        """Fold in one message of the vehicle; True when the snapshot changed.

        Args:
            msg: a decoded message (``get_type()`` and its fields).
            wall_s: local monotonic time of arrival, s.
            vehicle_s: the vehicle clock at arrival, s (integrates power between messages).
            stamp_s: the message's own vehicle time stamp, s, if it carries one.
        """
        handler = self._handlers.get(msg.get_type())
        if stamp_s is not None:
            self._changes["t_vehicle_s"] = stamp_s
        if handler is None:
            return stamp_s is not None
        handler(msg, wall_s, vehicle_s)
        return True

    def status_text(self, severity: int, text: str) -> None:
        """A whole STATUSTEXT of the vehicle (reassembled from its chunks): the latest text."""
        self._changes["last_status_text"] = (int(severity), text)

    # ------------------------------------------------------------------ handlers
    def _heartbeat(self, msg: Any, wall_s: float, _v: float) -> None:
        autopilot = autopilot_of(msg.autopilot)
        ch = self._changes
        ch["autopilot"] = autopilot
        ch["armed"] = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        ch["custom_mode"] = int(msg.custom_mode)
        ch["mode_name"] = mode_name(autopilot, int(msg.custom_mode))
        ch["system_status"] = int(msg.system_status)
        ch["last_heartbeat_wall_s"] = wall_s

    def _finite(self, *values: float) -> bool:
        if all(math.isfinite(v) for v in values):
            return True
        self.non_finite += 1
        return False

    def _local_position(self, msg: Any, _w: float, _v: float) -> None:
        pos = (float(msg.x), float(msg.y), float(msg.z))
        vel = (float(msg.vx), float(msg.vy), float(msg.vz))
        if self._finite(*pos, *vel):
            self._changes["position_ned_m"] = pos
            self._changes["velocity_ned_m_s"] = vel

    def _attitude(self, msg: Any, _w: float, _v: float) -> None:
        if self._finite(float(msg.yaw)):
            self._changes["yaw_rad"] = float(msg.yaw)

    def _extended_sys_state(self, msg: Any, _w: float, _v: float) -> None:
        state = int(msg.landed_state)
        if state == 1:
            self._changes.update(landed=True, in_air=False)
        elif state in (2, 3, 4):
            self._changes.update(landed=False, in_air=True)
        else:
            self._changes.update(landed=None, in_air=None)

    def _sys_status(self, msg: Any, _w: float, vehicle_s: float) -> None:
        voltage = None if msg.voltage_battery == UINT16_MAX else msg.voltage_battery * 1e-3
        current = None if msg.current_battery < 0 else msg.current_battery * 1e-2
        self._battery(voltage, current, msg.battery_remaining, vehicle_s)

    def _battery_status(self, msg: Any, _w: float, vehicle_s: float) -> None:
        if msg.id != 0:
            return
        cells = [v for v in msg.voltages if v != UINT16_MAX]
        cells += [v for v in getattr(msg, "voltages_ext", ()) if v not in (0, UINT16_MAX)]
        voltage = sum(cells) * 1e-3 if cells else None
        current = None if msg.current_battery < 0 else msg.current_battery * 1e-2
        if msg.energy_consumed >= 0:
            self._reported_j = msg.energy_consumed * 100.0
        self._battery(voltage, current, msg.battery_remaining, vehicle_s)

    def _battery(self, voltage_v: float | None, current_a: float | None, remaining_pct: int,
                 vehicle_s: float) -> None:
        ch = self._changes
        if voltage_v is not None:
            ch["battery_voltage_v"] = voltage_v
        if current_a is not None:
            ch["battery_current_a"] = current_a
        if remaining_pct >= 0:
            ch["battery_remaining_pct"] = float(remaining_pct)
        if voltage_v is not None and current_a is not None:
            self._integrate(voltage_v * current_a, vehicle_s)
        ch["battery_consumed_j"] = self._reported_j if self._reported_j is not None else self._integrated_j

    def _integrate(self, power_w: float, vehicle_s: float) -> None:
        if self._last_power is not None:
            t0, p0 = self._last_power
            dt = vehicle_s - t0
            if dt > 0:
                self._integrated_j += 0.5 * (p0 + power_w) * min(dt, MAX_POWER_GAP_S)
            elif dt < 0:  # vehicle clock restarted: start over from here
                self._integrated_j = 0.0
        if math.isfinite(power_w):
            self._last_power = (vehicle_s, power_w)

    def _home_position(self, msg: Any, _w: float, _v: float) -> None:
        home = (float(msg.x), float(msg.y), float(msg.z))
        if self._finite(*home):
            self._changes.update(home_set=True, home_ned_m=home, home_alt_amsl_m=msg.altitude * 1e-3)
