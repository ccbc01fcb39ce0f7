"""The mission daemon that runs on the companion computer (``companion run``).

This package's MAVLink link layer (asyncio, I/O at the edge):

* :mod:`~companion.mavlink.link` -- :class:`MavlinkLink`, the one object the mission talks to:
  discovery, telemetry snapshot, vehicle clock, commands, flight flows, setpoints, events;
* ``link_*`` -- its parts: I/O core (``link_io``), commands with acks/retries
  (``link_commands``), heartbeat health (``link_health``), event fan-out (``link_events``);
* ``mav_*`` -- pure pieces: value types (``mav_types``), mode tables (``mav_modes``), the
  vehicle clock (``mav_clock``), telemetry folding (``mav_telemetry``), codec and signing
  (``mav_codec``), URLs and transports (``mav_transport``), the .tlog writer (``mav_tlog``).

The names below are importable from ``companion.mission`` directly. MAVLink 2 is selected
(``MAVLINK20=1``) before pymavlink is first imported.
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
