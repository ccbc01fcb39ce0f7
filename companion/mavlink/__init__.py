"""The one MAVLink stack of the project: the companion's link to its autopilot and the SITL stub's
vehicle side speak through the same URL grammar, transports, codec and counters.

* :mod:`~companion.mavlink.link` -- :class:`MavlinkLink`, the one object the mission talks to:
  discovery, telemetry snapshot, vehicle clock, commands, flight flows, setpoints, events;
  its parts: the I/O core (``link_io``), commands with acks and retries (``commands``),
  heartbeat health (``health``), event fan-out (``events``), mission/fence/rally upload
  (``mission_items``, ``fence``);
* pure pieces, shared with ``sitl_stub``: connection URLs and the transports behind one
  ``Transport`` protocol (``transport``: UDP in/out/broadcast, TCP, serial), the codec with
  signing (``codec``, its replay rules and timestamp policy in ``signing``), value types and
  :class:`LinkCounters` (``values``);
* pure pieces of the companion side: mode tables (``modes``), the vehicle clock (``clock``),
  telemetry folding (``telemetry``), STATUSTEXT reassembly (``statustext``), the .tlog writer
  (``tlog``).

MAVLink 2 is selected (``MAVLINK20=1``) before pymavlink is first imported.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from companion.mavlink.events import LinkEventStream
from companion.mavlink.health import LinkStatus
from companion.mavlink.link import MavlinkLink, message_id
from companion.mavlink.transport import LinkOpenError, parse_url
from companion.mavlink.values import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    Autopilot,
    CommandError,
    LinkCounters,
    LinkEvent,
    VehicleState,
    result_name,
)

__all__ = [
    "MAV_RESULT_ACCEPTED",
    "MAV_RESULT_DENIED",
    "MAV_RESULT_FAILED",
    "MAV_RESULT_IN_PROGRESS",
    "MAV_RESULT_TEMPORARILY_REJECTED",
    "MAV_RESULT_UNSUPPORTED",
    "Autopilot",
    "CommandError",
    "LinkCounters",
    "LinkEvent",
    "LinkEventStream",
    "LinkOpenError",
    "LinkStatus",
    "MavlinkLink",
    "VehicleState",
    "message_id",
    "parse_url",
    "result_name",
]
