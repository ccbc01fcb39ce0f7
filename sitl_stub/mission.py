"""The vehicle side of the MAVLink mission microservice, for mission, fence and rally lists (pure).

Messages in, messages out, time passed in (:meth:`MissionService.handle`,
:meth:`MissionService.poll`):

* upload: MISSION_COUNT -> MISSION_REQUEST_INT(0) -> MISSION_ITEM_INT(0) -> ... ->
  MISSION_ACK. Legacy MISSION_ITEM replies (MAVProxy) are accepted, and a client that
  answers with them is asked with MISSION_REQUEST from then on. An item out of sequence
  is answered by re-requesting the expected one; a request that gets no item is repeated
  every ``ITEM_TIMEOUT_S`` (1.5 s, the spec's default), and after ``MAX_RETRIES`` (5) the
  upload is abandoned with MISSION_ACK OPERATION_CANCELLED; a MISSION_ACK from the uploading
  client (MAVSDK's cancel) abandons it at once. The list replaces the stored
  one only when complete and valid: an invalid item, an invalid whole list (the check
  injected per mission type: the fence's geometry) or too many items (``MAX_ITEMS``,
  MAV_MISSION_NO_SPACE) leave the stored list as it was. A second client's MISSION_COUNT
  while an upload runs is DENIED; COUNT 0 clears the list.
* download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT(seq) ->
  MISSION_ITEM_INT, MISSION_REQUEST(seq) -> MISSION_ITEM; stateless, so a client's retries
  cost nothing; a seq past the end gets MISSION_ACK INVALID_SEQUENCE.
* MISSION_CLEAR_ALL (mission_type ALL clears the three), MISSION_SET_CURRENT -> MISSION_CURRENT.
* ArduPilot (``home_slot``): mission item 0 is the home position, as on the real vehicle:
  it is what a download returns as item 0 (whatever was uploaded there), and a cleared
  mission still counts one item, home. MAVSDK's and MAVProxy's ArduPilot code expect this.

Every list is kept as MISSION_ITEM_INT fields (:class:`MissionItem`; legacy float degrees are
converted to 1e-7 degrees in global frames). pymavlink 2.4's dialect has no ``opaque_id``
in MISSION_COUNT / MISSION_ACK, so none is sent (clients then always download in full).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_stub.geofence import FENCE_COMMANDS

MISSION, FENCE, RALLY, ALL = 0, 1, 2, 255
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}
MAX_ITEMS = {MISSION: 500, FENCE: 256, RALLY: 32}
ITEM_TIMEOUT_S = 1.5
MAX_RETRIES = 5
CMD_RALLY_POINT = 5100

# MAV_MISSION_RESULT
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID = 0, 1, 2, 3, 4, 5
INVALID_PARAM1, INVALID_PARAM5_X, INVALID_PARAM7 = 6, 10, 12
INVALID_SEQUENCE, DENIED, OPERATION_CANCELLED = 13, 14, 15

# MAV_FRAME values whose x/y are latitude/longitude
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
KNOWN_FRAMES = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21})
_KNOWN_COMMANDS = frozenset(
    int(v) for k, v in vars(mavlink2).items() if k.startswith("MAV_CMD_") and isinstance(v, int)
)


@dataclass(frozen=True)
class MissionItem:
    """One stored item, as MISSION_ITEM_INT's fields (x / y: 1e-7 deg in global frames)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


def item_from_message(msg: Any) -> MissionItem:
    """A MissionItem from MISSION_ITEM_INT or the legacy MISSION_ITEM (ValueError if it cannot be)."""
    legacy = msg.get_type() == "MISSION_ITEM"
    x, y = msg.x, msg.y
    if legacy:
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"x/y ({x!r}, {y!r}) are not finite")
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1.0
        if abs(x * scale) >= 2**31 or abs(y * scale) >= 2**31:
            raise ValueError(f"x/y ({x!r}, {y!r}) do not fit MISSION_ITEM_INT")
        x, y = round(x * scale), round(y * scale)
    return MissionItem(
        int(msg.seq),
        int(msg.frame),
        int(msg.command),
        int(msg.current),
        int(msg.autocontinue),
        float(msg.param1),
        float(msg.param2),
        float(msg.param3),
        float(msg.param4),
        int(x),
        int(y),
        float(msg.z),
        int(getattr(msg, "mission_type", 0) or 0),
    )


def check_item(item: MissionItem, mission_type: int) -> tuple[int, str]:
    """(MAV_MISSION_RESULT, reason) for one item; (ACCEPTED, '') when it is acceptable."""
    if item.frame not in KNOWN_FRAMES:
        return UNSUPPORTED_FRAME, f"frame {item.frame} is not a MAV_FRAME"
    if mission_type == FENCE and item.command not in FENCE_COMMANDS:
        return UNSUPPORTED, f"command {item.command} is not a fence item"
    if mission_type == RALLY and item.command != CMD_RALLY_POINT:
        return UNSUPPORTED, f"command {item.command} is not MAV_CMD_NAV_RALLY_POINT"
    if mission_type == MISSION and item.command not in _KNOWN_COMMANDS:
        return UNSUPPORTED, f"command {item.command} is not a MAV_CMD"
    for i, p in enumerate((item.param1, item.param2, item.param3, item.param4), start=1):
        if math.isinf(p):  # NaN means "unset" (PX4's yaw); infinities never do
            return INVALID_PARAM1 + i - 1, f"param{i} {p!r} is not finite"
    if not math.isfinite(item.z):
        return INVALID_PARAM7, f"z {item.z!r} is not finite"
    in_range = -90 <= item.lat_deg <= 90 and -180 <= item.lon_deg <= 180
    if item.frame in GLOBAL_FRAMES and not in_range:
        return INVALID_PARAM5_X, f"({item.lat_deg!r}, {item.lon_deg!r}) is not a latitude/longitude"
    return ACCEPTED, ""


@dataclass
class MissionCounters:
    """Outcomes of the mission protocol (what a hostile or confused client caused)."""

    uploads_accepted: int = 0
    uploads_rejected: int = 0
    uploads_timed_out: int = 0
    uploads_cancelled: int = 0
    downloads: int = 0
    items_out_of_sequence: int = 0
    items_ignored: int = 0
    requests_resent: int = 0
    last_error: str = ""
    by_result: dict[int, int] = field(default_factory=dict)


@dataclass
class _Upload:
    mission_type: int
    count: int
    partner: tuple[int, int]
    items: list[MissionItem]
    requested_s: float
    retries: int = 0
    legacy: bool = False


# (mission_type, items) -> '' when the whole list is acceptable, else the reason
ListCheck = Callable[[int, tuple[MissionItem, ...]], str]
# (mission_type, items): a list was committed (uploaded, cleared)
ListListener = Callable[[int, tuple[MissionItem, ...]], None]


class MissionService:
    """Mission, fence and rally lists of one vehicle and the transfers that change them."""

    def __init__(
        self,
        check_list: ListCheck | None = None,
        on_change: ListListener | None = None,
        supported_types: tuple[int, ...] = (MISSION, FENCE, RALLY),
        home_slot: bool = False,
    ) -> None:
        self.lists: dict[int, tuple[MissionItem, ...]] = {t: () for t in supported_types}
        self.home_slot = home_slot
        self._home = MissionItem(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0, MISSION)
        self.current_seq = 0
        self.counters = MissionCounters()
        self._check_list = check_list
        self._on_change = on_change
        self._upload: _Upload | None = None
        self._errors: list[str] = []
        self._handlers: dict[str, Callable[[Any, float], list[Any]]] = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_CLEAR_ALL": self._on_clear,
            "MISSION_SET_CURRENT": self._on_set_current,
            "MISSION_ACK": self._on_ack,
        }

    MESSAGES = (
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ITEM",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
        "MISSION_ACK",
    )

    def set_home(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        """Where the home slot (ArduPilot's mission item 0) points."""
        self._home = MissionItem(
            0,
            0,
            16,
            0,
            1,
            0.0,
            0.0,
            0.0,
            0.0,
            round(lat_deg * 1e7),
            round(lon_deg * 1e7),
            alt_amsl_m,
            MISSION,
        )

    def served(self, mission_type: int) -> tuple[MissionItem, ...]:
        """The list a download returns (with ArduPilot's home as mission item 0)."""
        items = self.lists[mission_type]
        if mission_type != MISSION or not self.home_slot:
            return items
        return (self._home, *items[1:])

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def take_errors(self) -> list[str]:
        """Reasons of refusals since the last call (the protocol sends them as STATUSTEXT)."""
        out, self._errors = self._errors, []
        return out

    def handle(self, msg: Any, t_s: float) -> list[Any]:
        """Replies to one mission-protocol message."""
        return self._handlers[msg.get_type()](msg, t_s)

    def poll(self, t_s: float) -> list[Any]:
        """Re-requests or abandons a stalled upload; call every step."""
        up = self._upload
        if up is None or t_s - up.requested_s < ITEM_TIMEOUT_S:
            return []
        if up.retries >= MAX_RETRIES:
            self._upload = None
            self.counters.uploads_timed_out += 1
            return [self._ack(up.partner, up.mission_type, OPERATION_CANCELLED, "upload timed out")]
        up.retries += 1
        self.counters.requests_resent += 1
        return [self._request(up, t_s)]

    def mission_current(self, mission_state: int = 0, mission_mode: int = 0) -> Any:
        """MISSION_CURRENT (state and mode as the flight side reports them; 0: unknown)."""
        n = len(self.served(MISSION)) if MISSION in self.lists else 0
        seq = min(self.current_seq, max(n - 1, 0))
        return mavlink2.MAVLink_mission_current_message(seq, n, mission_state, mission_mode)

    # ------------------------------------------------------------------ helpers
    def _ack(self, partner: tuple[int, int], mission_type: int, result: int, reason: str = "") -> Any:
        c = self.counters
        c.by_result[result] = c.by_result.get(result, 0) + 1
        if result != ACCEPTED and reason:
            c.last_error = f"{TYPE_NAMES.get(mission_type, mission_type)}: {reason}"
            self._errors.append(f"Mission protocol, {c.last_error}")
        return mavlink2.MAVLink_mission_ack_message(partner[0], partner[1], result, mission_type)

    def _request(self, up: _Upload, t_s: float) -> Any:
        up.requested_s = t_s
        seq = len(up.items)
        cls = (
            mavlink2.MAVLink_mission_request_message
            if up.legacy
            else mavlink2.MAVLink_mission_request_int_message
        )
        return cls(up.partner[0], up.partner[1], seq, up.mission_type)

    def _type_of(self, msg: Any) -> int:
        return int(getattr(msg, "mission_type", 0) or 0)

    @staticmethod
    def _partner(msg: Any) -> tuple[int, int]:
        return (msg.get_srcSystem(), msg.get_srcComponent())

    def _commit(self, mission_type: int, items: tuple[MissionItem, ...]) -> None:
        self.lists[mission_type] = items
        if mission_type == MISSION:
            self.current_seq = 0
        if self._on_change is not None:
            self._on_change(mission_type, items)

    # ------------------------------------------------------------------ upload
    def _on_count(self, msg: Any, t_s: float) -> list[Any]:
        partner, kind = self._partner(msg), self._type_of(msg)
        if kind not in self.lists:
            return [self._ack(partner, kind, UNSUPPORTED, f"mission_type {kind} is not supported")]
        up = self._upload
        if up is not None and up.partner != partner:
            return [self._ack(partner, kind, DENIED, "another upload is in progress")]
        self._upload = None
        if msg.count > MAX_ITEMS[kind]:
            self.counters.uploads_rejected += 1
            return [self._ack(partner, kind, NO_SPACE, f"{msg.count} items, at most {MAX_ITEMS[kind]}")]
        if msg.count == 0:
            return self._finish(partner, kind, ())
        self._upload = _Upload(kind, int(msg.count), partner, [], t_s)
        return [self._request(self._upload, t_s)]

    def _on_item(self, msg: Any, t_s: float) -> list[Any]:
        up, partner = self._upload, self._partner(msg)
        if up is None or up.partner != partner or self._type_of(msg) != up.mission_type:
            self.counters.items_ignored += 1
            return []
        expected = len(up.items)
        if msg.seq != expected:
            self.counters.items_out_of_sequence += 1
            return [self._request(up, t_s)] if msg.seq > expected else []
        try:
            item = item_from_message(msg)
        except ValueError as exc:
            self._upload = None
            self.counters.uploads_rejected += 1
            return [self._ack(partner, up.mission_type, INVALID, f"item {msg.seq}: {exc}")]
        result, reason = check_item(item, up.mission_type)
        if result != ACCEPTED:
            self._upload = None
            self.counters.uploads_rejected += 1
            return [self._ack(partner, up.mission_type, result, f"item {msg.seq}: {reason}")]
        up.items.append(item)
        up.retries = 0
        up.legacy = msg.get_type() == "MISSION_ITEM"
        if len(up.items) < up.count:
            return [self._request(up, t_s)]
        self._upload = None
        return self._finish(partner, up.mission_type, tuple(up.items))

    def _finish(self, partner: tuple[int, int], kind: int, items: tuple[MissionItem, ...]) -> list[Any]:
        if self._check_list is not None:
            reason = self._check_list(kind, items)
            if reason:
                self.counters.uploads_rejected += 1
                return [self._ack(partner, kind, INVALID, reason)]
        self._commit(kind, items)
        self.counters.uploads_accepted += 1
        return [self._ack(partner, kind, ACCEPTED)]

    def _on_ack(self, msg: Any, t_s: float) -> list[Any]:
        """The end of a download (nothing to answer), or the uploading client cancelling."""
        up = self._upload
        if up is not None and up.partner == self._partner(msg) and self._type_of(msg) == up.mission_type:
            self._upload = None
            self.counters.uploads_cancelled += 1
        return []

    # ------------------------------------------------------------------ download
    def _on_request_list(self, msg: Any, t_s: float) -> list[Any]:
        partner, kind = self._partner(msg), self._type_of(msg)
        if kind not in self.lists:
            return [self._ack(partner, kind, UNSUPPORTED, f"mission_type {kind} is not supported")]
        items = self.served(kind)
        self.counters.downloads += 1
        return [mavlink2.MAVLink_mission_count_message(partner[0], partner[1], len(items), kind)]

    def _on_request(self, msg: Any, t_s: float) -> list[Any]:
        partner, kind = self._partner(msg), self._type_of(msg)
        if kind not in self.lists:
            return [self._ack(partner, kind, UNSUPPORTED, f"mission_type {kind} is not supported")]
        items = self.served(kind)
        if not 0 <= msg.seq < len(items):
            return [self._ack(partner, kind, INVALID_SEQUENCE, f"no item {msg.seq} ({len(items)} stored)")]
        it = items[msg.seq]
        current = int(kind == MISSION and it.seq == self.current_seq)
        if msg.get_type() == "MISSION_REQUEST_INT":
            return [
                mavlink2.MAVLink_mission_item_int_message(
                    partner[0],
                    partner[1],
                    it.seq,
                    it.frame,
                    it.command,
                    current,
                    it.autocontinue,
                    it.param1,
                    it.param2,
                    it.param3,
                    it.param4,
                    it.x,
                    it.y,
                    it.z,
                    kind,
                )
            ]
        scale = 1e-7 if it.frame in GLOBAL_FRAMES else 1.0
        return [
            mavlink2.MAVLink_mission_item_message(
                partner[0],
                partner[1],
                it.seq,
                it.frame,
                it.command,
                current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x * scale,
                it.y * scale,
                it.z,
                kind,
            )
        ]

    # ------------------------------------------------------------------ clear, current
    def _on_clear(self, msg: Any, t_s: float) -> list[Any]:
        partner, kind = self._partner(msg), self._type_of(msg)
        kinds = list(self.lists) if kind == ALL else [kind]
        if any(k not in self.lists for k in kinds):
            return [self._ack(partner, kind, UNSUPPORTED, f"mission_type {kind} is not supported")]
        if self._upload is not None and self._upload.mission_type in kinds:
            self._upload = None
        for k in kinds:
            self._commit(k, ())
        return [self._ack(partner, kind, ACCEPTED)]

    def set_current(self, seq: int) -> str:
        """Make item seq current (the reason when refused, '' when done)."""
        n = len(self.served(MISSION)) if MISSION in self.lists else 0
        if not 0 <= seq < n:
            return f"no mission item {seq} ({n} stored)"
        self.current_seq = seq
        return ""

    def _on_set_current(self, msg: Any, t_s: float) -> list[Any]:
        reason = self.set_current(int(msg.seq))
        if reason:
            self.counters.last_error = reason
            self._errors.append(f"Mission set current: {reason}")
            return []
        return [self.mission_current()]
