"""What the flight uses of the MAVLink link and the mission-protocol client, as Protocols.

:class:`VehicleLink` is the part of :class:`companion.mavlink.link.MavlinkLink` the flight
controller and its phases call (telemetry snapshot, the vehicle clock, commands, the setpoint
sender's ``send_setpoint``); :class:`FenceClient` the part of
:class:`companion.mavlink.mission_items.MissionClient` the geofence upload calls. The daemon gives
the real ones; unit tests give fakes with a virtual vehicle clock.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

from companion.mavlink.values import Autopilot, VehicleState


class VehicleLink(Protocol):
    """The link as the flight uses it (``MavlinkLink``'s methods of the same names)."""

    @property
    def state(self) -> VehicleState: ...

    @property
    def autopilot(self) -> Autopilot | None: ...

    @property
    def target_system(self) -> int: ...

    def vehicle_time_s(self) -> float: ...

    @property
    def vehicle_clock_rate(self) -> float: ...

    async def sleep_vehicle(self, dt_s: float) -> None: ...

    async def wait_vehicle(self, timeout_s: float) -> None: ...

    async def wait_until(self, predicate: Callable[[VehicleState], bool], timeout_s: float,
                         what: str = "condition") -> VehicleState: ...

    async def request_telemetry(self, rates_hz: Mapping[str, float]) -> None: ...

    async def request_message(self, name: str) -> None: ...

    async def command_long(self, command: int, *params: float, retries: int = 3, timeout_s: float = 1.0,
                           check: bool = True) -> int: ...

    async def arm(self) -> None: ...

    async def disarm(self, force: bool = False) -> None: ...

    async def takeoff(self, altitude_m: float) -> None: ...

    async def land(self) -> None: ...

    async def hold(self) -> None: ...

    async def start_offboard(self) -> None: ...

    def send_setpoint(self, pos_ned_m: Sequence[float], vel_ned_m_s: Sequence[float],
                      acc_ned_m_s2: Sequence[float], yaw_rad: float) -> None: ...


class FenceClient(Protocol):
    """The mission-protocol client as the geofence upload uses it (``MissionClient``)."""

    home: tuple[float, float, float, tuple[float, float, float]] | None

    async def set_param(self, name: str, value: int, *, bytewise: bool, param_type: int = ...,
                        timeout_s: float = 1.0, retries: int = 3) -> None: ...

    async def upload_fence(self, items: Sequence[Any], *, item_timeout_s: float = 1.5,
                           retries: int = 5) -> None: ...
