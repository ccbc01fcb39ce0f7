"""What every flight phase is given: the link, the mission core, the config, the event log, the task
owner and the interrupt channel (:class:`FlightContext`), with the small helpers they share."""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from dataclasses import dataclass
from typing import Any, Protocol

from companion.mission.config.mission_config import MissionConfig
from companion.mission.core.interrupts import InterruptChannel
from companion.mission.core.mission_core import MissionCore
from companion.mission.core.state_machine import MissionOutcome, MissionState
from companion.mission.flight.vehicle_link import VehicleLink


class EventLog(Protocol):
    """Writes one mission-log event (name and fields) at the vehicle time now."""

    def __call__(self, name: str, /, **fields: Any) -> None: ...


class TaskOwner(Protocol):
    """Owns the daemon's tasks: each started under a name and cancelled with a reason
    (``runtime.lifecycle.TaskGroup``)."""

    def spawn(self, coro: Coroutine[Any, Any, Any], name: str) -> asyncio.Task[Any]: ...

    async def cancel(self, name: str, reason: str) -> None: ...


@dataclass(frozen=True)
class FlightContext:
    """The flight's collaborators (see the module docstring)."""

    link: VehicleLink
    core: MissionCore
    config: MissionConfig
    event: EventLog
    tasks: TaskOwner
    interrupts: InterruptChannel

    @property
    def t(self) -> float:
        """Vehicle time now (s)."""
        return self.link.vehicle_time_s()

    @property
    def down_m(self) -> float:
        """The flight altitude as NED down (m)."""
        return -self.config.altitude_m

    def wall_for(self, vehicle_s: float) -> float:
        """Wall seconds that vehicle_s vehicle seconds take (for wall-clock timeouts)."""
        return vehicle_s / max(self.link.vehicle_clock_rate, 1e-3)

    def to(self, state: MissionState, reason: str) -> None:
        self.core.sm.to(state, reason, self.t)

    def finish(self, outcome: MissionOutcome, reason: str) -> None:
        self.core.sm.finish(outcome, reason, self.t)

    def refresh_energy(self) -> None:
        """Fold the latest battery reading in at the vehicle time now (before any energy decision)."""
        self.core.monitor.observe_battery(self.link.state.battery_consumed_j, self.t)

    def energy_fields(self) -> dict[str, float]:
        m = self.core.monitor
        return {
            "left_j": m.left_j,
            "measured_j": m.measured_j,
            "predicted_j": m.predicted_j,
            "committed_j": m.committed_j,
        }
