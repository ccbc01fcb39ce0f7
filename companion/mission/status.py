"""The live mission status published on Zenoh (``uav/<vehicle_id>/mission/status``): UTF-8 JSON.

One message every ``1 / zenoh.status_rate_hz`` vehicle seconds, so a ground station (or a
test) can follow a mission without the MAVLink link. Fields (units in names)::

    {"schema": "uav-active-search/mission-status", "version": 1, "vehicle_id": "uav1",
     "t_vehicle_s": 41.2, "state": "searching", "outcome": null,
     "position_ned_m": [12.1, -3.4, -30.0], "battery_pct": 91.0, "link": "up",
     "energy_spent_j": 10432.0, "energy_left_j": 109568.0, "decisions": 7,
     "targets_found": 2, "cells_seen_pct": 18.5,
     "detections": {"fused": 40, "gated": 3, "rejected": 4, "dropped": 0}}
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any

STATUS_SCHEMA = "uav-active-search/mission-status"
STATUS_VERSION = 1


@dataclass(frozen=True)
class MissionStatus:
    """One status message (see the module docstring)."""

    vehicle_id: str
    t_vehicle_s: float
    state: str
    outcome: str | None
    position_ned_m: tuple[float, float, float]
    battery_pct: float | None
    link: str
    energy_spent_j: float
    energy_left_j: float
    decisions: int
    targets_found: int
    cells_seen_pct: float
    detections: dict[str, int]

    def encode(self) -> bytes:
        return json.dumps(
            {"schema": STATUS_SCHEMA, "version": STATUS_VERSION, **asdict(self)}, separators=(",", ":")
        ).encode()


def decode_status(payload: bytes) -> MissionStatus:
    """Parse a status message; ValueError naming what is wrong."""
    try:
        data: dict[str, Any] = json.loads(payload.decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"mission status: not UTF-8 JSON ({exc})") from None
    if not isinstance(data, dict) or data.pop("schema", None) != STATUS_SCHEMA:
        raise ValueError(f"mission status: field 'schema' is not {STATUS_SCHEMA!r}")
    if data.pop("version", None) != STATUS_VERSION:
        raise ValueError(f"mission status: field 'version' is not {STATUS_VERSION}")
    try:
        data["position_ned_m"] = tuple(data["position_ned_m"])
        return MissionStatus(**data)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"mission status: bad fields ({exc})") from None
