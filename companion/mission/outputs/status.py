"""The live mission status published on Zenoh (``uav/<vehicle_id>/mission/status``): UTF-8 JSON.

One message every ``1 / zenoh.status_rate_hz`` vehicle seconds, so a ground station (or a
test) can follow a mission without the MAVLink link, and one last message with ``final`` true
and the outcome, sent after the report is written and before the Zenoh session closes. The
figures are the report's (``report.json``), so the last message and the report agree::

    {"schema": "uav-active-search/mission-status", "version": 2, "vehicle_id": "uav1",
     "t_vehicle_s": 41.2, "state": "searching", "outcome": null,
     "position_ned_m": [12.1, -3.4, -30.0], "battery_pct": 91.0, "link": "up",
     "energy_spent_j": 10432.0, "energy_left_j": 109568.0, "decisions": 7,
     "targets_found": 2, "cells_seen_pct": 18.5,
     "detections": {"fused": 40, "gated": 3, "rejected": 4, "dropped": 0},
     "reserve_margin_j": 94568.0, "found_ever": 3, "final": false, "reason": ""}

* ``targets_found``: confirmed targets -- found cells whose belief is still at or above the
  found threshold (the report's ``search.targets_found``); ``found_ever`` counts every cell
  that ever reached it (``search.found_ever``).
* ``energy_spent_j``: spend since arming as the report gives it (``energy.spent_j``): never
  decreasing across the stream (the monitor's figure can fall when a committed primitive's
  prediction is replaced by a smaller measurement; the stream and the report keep its high
  mark). ``energy_left_j`` = budget - spent; ``reserve_margin_j`` = left - reserve (what is
  left beyond the reserve that must remain on the ground).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Any

STATUS_SCHEMA = "uav-active-search/mission-status"
STATUS_VERSION = 2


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
    reserve_margin_j: float = 0.0
    found_ever: int = 0
    final: bool = False
    reason: str = ""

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
        status = MissionStatus(**data)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"mission status: bad fields ({exc})") from None
    _check_types(status)
    return status


_NUMBERS = ("t_vehicle_s", "energy_spent_j", "energy_left_j", "cells_seen_pct", "reserve_margin_j")
_INTS = ("decisions", "targets_found", "found_ever")


def _check_types(st: MissionStatus) -> None:
    """Every field of the type it is documented with (a hostile publisher gets a one-line error)."""
    def bad(name: str) -> ValueError:
        return ValueError(f"mission status: field {name!r} has a bad value {getattr(st, name)!r}")

    for name in _NUMBERS:
        v = getattr(st, name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise bad(name)
    for name in _INTS:
        v = getattr(st, name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise bad(name)
    for name in ("vehicle_id", "state", "link", "reason"):
        if not isinstance(getattr(st, name), str):
            raise bad(name)
    if st.outcome is not None and not isinstance(st.outcome, str):
        raise bad("outcome")
    b = st.battery_pct
    if b is not None and (isinstance(b, bool) or not isinstance(b, int | float)):
        raise bad("battery_pct")
    if len(st.position_ned_m) != 3 or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in st.position_ned_m
    ):
        raise bad("position_ned_m")
    if not isinstance(st.final, bool):
        raise bad("final")
    if not isinstance(st.detections, dict) or not all(
        isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool)
        for k, v in st.detections.items()
    ):
        raise bad("detections")


def progress_line(st: MissionStatus) -> str:
    """The short progress line ``companion run`` / ``demo`` print every few vehicle seconds."""
    out = (
        f"[t={st.t_vehicle_s:6.0f} s] {st.state}: {st.targets_found} targets, {st.energy_left_j:.0f} J left, "
        f"reserve margin {st.reserve_margin_j:.0f} J, {st.decisions} decisions"
    )
    return out + (f"; outcome {st.outcome}" if st.final else "")
