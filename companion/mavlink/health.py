"""Link health from the vehicle's HEARTBEATs: CONNECTED -> LOST -> RECONNECTED (pure, time passed in).

The vehicle's autopilot sends a HEARTBEAT at 1 Hz (faster under a SITL speedup, as the stub
stamps rates in simulated time). :class:`LinkMonitor` turns "heartbeat arrived at wall_s" and
"the time is now wall_s" into :class:`~companion.mavlink.values.LinkEvent` transitions:

* WAITING --heartbeat--> UP, event CONNECTED (once per link);
* UP --no heartbeat for ``timeout_s``--> DOWN, event LOST;
* DOWN --heartbeat--> UP, event RECONNECTED.
"""

from __future__ import annotations

import enum
import math

from companion.mavlink.values import LinkEvent


class LinkStatus(enum.Enum):
    """Where the link stands."""

    WAITING = "waiting"  # no heartbeat yet
    UP = "up"
    DOWN = "down"        # heartbeats stopped; waiting for them to come back


class LinkMonitor:
    """Heartbeat-timeout state machine (see the module docstring).

    Args:
        timeout_s: heartbeat silence (wall s) after which the link counts as lost (> 0).
    """

    def __init__(self, timeout_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"heartbeat_timeout_s must be a positive finite number of seconds, "
                             f"got {timeout_s!r}")
        self.timeout_s = timeout_s
        self.status = LinkStatus.WAITING
        self.last_heartbeat_s: float | None = None
        self.lost_at_s: float | None = None

    def heartbeat(self, wall_s: float) -> LinkEvent | None:
        """A vehicle HEARTBEAT arrived at wall_s; the event it causes, if any."""
        self.last_heartbeat_s = wall_s
        if self.status is LinkStatus.UP:
            return None
        was = self.status
        self.status = LinkStatus.UP
        self.lost_at_s = None
        return LinkEvent.CONNECTED if was is LinkStatus.WAITING else LinkEvent.RECONNECTED

    def check(self, wall_s: float) -> LinkEvent | None:
        """The time is wall_s: LOST when the heartbeat has been silent for longer than timeout_s."""
        if self.status is not LinkStatus.UP or self.last_heartbeat_s is None:
            return None
        if wall_s - self.last_heartbeat_s > self.timeout_s:
            self.status = LinkStatus.DOWN
            self.lost_at_s = wall_s
            return LinkEvent.LOST
        return None

    def silence_s(self, wall_s: float) -> float:
        """Wall seconds since the last heartbeat (inf before the first)."""
        return math.inf if self.last_heartbeat_s is None else wall_s - self.last_heartbeat_s
