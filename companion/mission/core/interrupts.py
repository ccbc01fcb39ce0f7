"""The daemon's one interrupt channel: typed interrupts on one asyncio.Queue, and the pure watches
that raise them.

An :class:`Interrupt` is raised by whoever notices it -- a signal handler (OPERATOR_STOP,
FORCED_STOP), the link-event task (LINK_LOST, LINK_BACK), the telemetry watch (BATTERY_CRITICAL,
OFFBOARD_LOST) -- and stays *raised* (latched) until the condition it names is over (LINK_BACK
withdraws LINK_LOST and the other way round; the flight withdraws OFFBOARD_LOST once the mode is ours
again). Every raise also puts the value on the channel's queue, which is what a waiter wakes on:
:meth:`InterruptChannel.wait_for` returns the first of the interrupts it asks for that is raised
(in the order asked), now or later, so an interrupt raised while nobody waited is not lost and one
already withdrawn is not acted on. One consumer waits at a time (the flight: its supervisor while
airborne, the link-loss wait after it).

:class:`TelemetryWatch` is the pure rule that turns telemetry snapshots into interrupts (battery
at the critical threshold while airborne; the vehicle out of our mode on two passes in a row while
we fly it); :func:`link_interrupt` maps a link event to its interrupt. Nothing here reads a clock.
"""

from __future__ import annotations

import asyncio
import enum
from collections.abc import Sequence

from companion.mavlink.values import LinkEvent
from companion.mission.core.state_machine import UNDER_OUR_CONTROL, MissionState, ModeKind


class Interrupt(enum.Enum):
    """What can interrupt the flight's plan (see the module docstring)."""

    OPERATOR_STOP = "operator_stop"  # SIGINT / SIGTERM: end the search, return home, land
    FORCED_STOP = "forced_stop"  # a second SIGINT: stop now, the vehicle is told to hold
    LINK_LOST = "link_lost"  # no vehicle heartbeat: planning and streaming stop
    LINK_BACK = "link_back"  # heartbeats again after LINK_LOST
    BATTERY_CRITICAL = "battery_critical"  # at or below the critical charge while airborne: land here
    OFFBOARD_LOST = "offboard_lost"  # the vehicle left our mode (a failsafe hold, the pilot, a GCS)


# What stops the airborne phase at once, in the order it is acted on when several are raised.
AIRBORNE_STOPS: tuple[Interrupt, ...] = (
    Interrupt.LINK_LOST,
    Interrupt.OFFBOARD_LOST,
    Interrupt.BATTERY_CRITICAL,
    Interrupt.FORCED_STOP,
)
_WITHDRAWS = {Interrupt.LINK_BACK: Interrupt.LINK_LOST, Interrupt.LINK_LOST: Interrupt.LINK_BACK}


class InterruptChannel:
    """Raised interrupts and the one queue that carries them (see the module docstring)."""

    def __init__(self) -> None:
        self._raised: set[Interrupt] = set()
        self._queue: asyncio.Queue[Interrupt] = asyncio.Queue()

    def raise_(self, interrupt: Interrupt) -> bool:
        """Raise interrupt (withdrawing its opposite: LINK_BACK <-> LINK_LOST); False when it already was."""
        opposite = _WITHDRAWS.get(interrupt)
        if opposite is not None:
            self._raised.discard(opposite)
        if interrupt in self._raised:
            return False
        self._raised.add(interrupt)
        self._queue.put_nowait(interrupt)
        return True

    def withdraw(self, interrupt: Interrupt) -> None:
        """The condition is over (e.g. OFFBOARD_LOST once the vehicle is in our mode again)."""
        self._raised.discard(interrupt)

    def is_raised(self, interrupt: Interrupt) -> bool:
        return interrupt in self._raised

    @property
    def raised(self) -> frozenset[Interrupt]:
        """The interrupts raised now."""
        return frozenset(self._raised)

    def first_raised(self, wanted: Sequence[Interrupt]) -> Interrupt | None:
        """The first of wanted (in that order) that is raised now, or None."""
        return next((i for i in wanted if i in self._raised), None)

    async def wait_for(self, wanted: Sequence[Interrupt]) -> Interrupt:
        """The first of wanted that is raised, now or as soon as one is (see the module docstring)."""
        while True:
            hit = self.first_raised(wanted)
            if hit is not None:
                return hit
            await self._queue.get()


def link_interrupt(event: LinkEvent) -> Interrupt | None:
    """The interrupt a link event raises (CONNECTED raises none)."""
    if event is LinkEvent.LOST:
        return Interrupt.LINK_LOST
    if event is LinkEvent.RECONNECTED:
        return Interrupt.LINK_BACK
    return None


class TelemetryWatch:
    """Telemetry snapshots -> BATTERY_CRITICAL / OFFBOARD_LOST (pure; one pass per monitor period).

    ``check`` is given the mission state, whether the battery is at the critical threshold, the
    kind of the vehicle's mode and which interrupts are raised now; it returns the interrupts to
    raise: the battery once while airborne, the mode when the vehicle has left our mode on two
    passes in a row while we fly it (``UNDER_OUR_CONTROL``).
    """

    FOREIGN_PASSES = 2

    def __init__(self) -> None:
        self.foreign_mode_passes = 0

    def check(self, state: MissionState, airborne: bool, battery_critical: bool, mode: ModeKind,
              raised: frozenset[Interrupt]) -> list[Interrupt]:
        out: list[Interrupt] = []
        if airborne and Interrupt.BATTERY_CRITICAL not in raised and battery_critical:
            out.append(Interrupt.BATTERY_CRITICAL)
        if state not in UNDER_OUR_CONTROL or mode is ModeKind.OURS:
            self.foreign_mode_passes = 0
            return out
        self.foreign_mode_passes += 1
        if self.foreign_mode_passes == self.FOREIGN_PASSES and Interrupt.OFFBOARD_LOST not in raised:
            out.append(Interrupt.OFFBOARD_LOST)
        return out
