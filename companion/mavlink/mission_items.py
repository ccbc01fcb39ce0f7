"""The client side of the MAVLink mission protocol (fence upload), parameter writes and home's
geodetic position, over one link (asyncio).

Upload (as MAVSDK's mission_raw and QGroundControl do): MISSION_COUNT -> the vehicle asks for
each item (MISSION_REQUEST_INT, or legacy MISSION_REQUEST, answered with MISSION_ITEM_INT /
MISSION_ITEM) -> MISSION_ACK. Silence for ``item_timeout_s`` (wall) re-sends the last message
(the count, or the last item asked for), ``retries`` times in a row at most; a MISSION_ACK other
than ACCEPTED is a :class:`MissionUploadError` naming the result. Requests and acks meant for
another client (a ground station beside us) or another list type are ignored.

:meth:`MissionClient.set_param` writes a parameter with PARAM_SET until the vehicle answers with
PARAM_VALUE (PX4 integers bytewise, ArduPilot's as floats) and checks the value it reports.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct
from collections.abc import Sequence
from typing import Any, Protocol

from companion.mavlink.codec import mavlink2
from companion.mavlink.fence import MAV_FRAME_GLOBAL_INT, FenceItem

MISSION_TYPE_FENCE = 1
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_INT8 = 2


class MissionUploadError(RuntimeError):
    """A list the vehicle refused (``result`` its MAV_MISSION_RESULT) or never took (result None)."""

    def __init__(self, message: str, result: int | None = None) -> None:
        super().__init__(message)
        self.result = result


class _Link(Protocol):
    url: str
    target_system: int
    target_component: int

    def send(self, msg: Any) -> bool: ...

    def add_message_listener(self, msg_type: str, callback: Any) -> None: ...


def mission_result_name(result: int) -> str:
    entry = mavlink2.enums["MAV_MISSION_RESULT"].get(result)
    return str(entry.name) if entry is not None else f"MAV_MISSION_RESULT {result}"


class MissionClient:
    """Mission-protocol uploads, parameter writes and home's geodetic position for one link.

    Args:
        link: the open link (its vehicle known); listeners are registered on it once.
        source_system: our MAVLink system id (requests for other systems are ignored).
    """

    def __init__(self, link: _Link, source_system: int) -> None:
        self._link = link
        self._sysid = source_system
        self._mission: asyncio.Queue[Any] = asyncio.Queue(maxsize=256)
        self._params: asyncio.Queue[Any] = asyncio.Queue(maxsize=256)
        self.home: tuple[float, float, float, tuple[float, float, float]] | None = None
        for name in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            link.add_message_listener(name, self._on_mission)
        link.add_message_listener("PARAM_VALUE", self._on_param)
        link.add_message_listener("HOME_POSITION", self._on_home)

    # ------------------------------------------------------------------ listeners (loop thread)
    def _on_mission(self, msg: Any) -> None:
        if getattr(msg, "target_system", 0) != self._sysid:
            return
        with contextlib.suppress(asyncio.QueueFull):
            self._mission.put_nowait(msg)

    def _on_param(self, msg: Any) -> None:
        with contextlib.suppress(asyncio.QueueFull):
            self._params.put_nowait(msg)

    def _on_home(self, msg: Any) -> None:
        lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
        local = (float(msg.x), float(msg.y), float(msg.z))
        if all(math.isfinite(v) for v in (lat, lon, alt, *local)):
            self.home = (lat, lon, alt, local)

    # ------------------------------------------------------------------ upload
    async def upload_fence(self, items: Sequence[FenceItem], *, item_timeout_s: float = 1.5,
                           retries: int = 5) -> None:
        """Replace the vehicle's fence list with items (MissionUploadError when refused / silent)."""
        ts, tc = self._link.target_system, self._link.target_component
        _drain(self._mission)
        last: Any = mavlink2.MAVLink_mission_count_message(ts, tc, len(items), MISSION_TYPE_FENCE)
        self._link.send(last)
        silent = 0
        while True:
            try:
                msg = await asyncio.wait_for(self._mission.get(), item_timeout_s)
            except TimeoutError:
                silent += 1
                if silent > retries:
                    raise MissionUploadError(
                        f"{self._link.url}: fence upload: no answer from the vehicle after "
                        f"{retries + 1} tries of {item_timeout_s:g} s"
                    ) from None
                self._link.send(last)
                continue
            if getattr(msg, "mission_type", 0) != MISSION_TYPE_FENCE:
                continue
            silent = 0
            if msg.get_type() == "MISSION_ACK":
                if int(msg.type) == 0:
                    if last.get_type() == "MISSION_COUNT" and items:
                        raise MissionUploadError(
                            f"{self._link.url}: fence upload acknowledged before any item"
                        )
                    return
                result = int(msg.type)
                raise MissionUploadError(
                    f"{self._link.url}: fence upload refused: {mission_result_name(result)}", result
                )
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                continue  # a request past the end: wait for the vehicle's ack or re-ask
            last = _item_message(items[seq], seq, ts, tc, legacy=msg.get_type() == "MISSION_REQUEST")
            self._link.send(last)

    # ------------------------------------------------------------------ parameters
    async def set_param(self, name: str, value: int, *, bytewise: bool,
                        param_type: int = MAV_PARAM_TYPE_INT32, timeout_s: float = 1.0,
                        retries: int = 3) -> None:
        """Write an integer parameter and check the vehicle's PARAM_VALUE (MissionUploadError otherwise)."""
        ts, tc = self._link.target_system, self._link.target_component
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if bytewise else float(value)
        msg = mavlink2.MAVLink_param_set_message(ts, tc, name.encode(), wire, param_type)
        reported: float | None = None
        for _ in range(retries + 1):
            _drain(self._params)
            self._link.send(msg)
            loop = asyncio.get_running_loop()
            deadline = loop.time() + timeout_s
            while (left := deadline - loop.time()) > 0:
                try:
                    pv = await asyncio.wait_for(self._params.get(), left)
                except TimeoutError:
                    break
                pid = pv.param_id
                pid = pid.decode("utf-8", "replace") if isinstance(pid, bytes) else str(pid)
                if pid.rstrip("\x00") != name:
                    continue
                got = float(pv.param_value)
                if bytewise:
                    got = float(struct.unpack("<i", struct.pack("<f", got))[0])
                if got == float(value):
                    return
                reported = got
                break
            if reported is not None:
                break
        raise MissionUploadError(
            f"{self._link.url}: parameter {name}={value} not taken"
            + (f" (the vehicle kept {reported:g})" if reported is not None else " (no PARAM_VALUE)")
        )


def _item_message(item: FenceItem, seq: int, ts: int, tc: int, legacy: bool) -> Any:
    if legacy:
        return mavlink2.MAVLink_mission_item_message(
            ts, tc, seq, 0, item.command, 0, 1, float(item.vertex_count), 0, 0, 0,
            item.lat_e7 * 1e-7, item.lon_e7 * 1e-7, 0.0, MISSION_TYPE_FENCE,
        )
    return mavlink2.MAVLink_mission_item_int_message(
        ts, tc, seq, MAV_FRAME_GLOBAL_INT, item.command, 0, 1, float(item.vertex_count), 0, 0, 0,
        item.lat_e7, item.lon_e7, 0.0, MISSION_TYPE_FENCE,
    )


def _drain(q: asyncio.Queue[Any]) -> None:
    while not q.empty():
        q.get_nowait()
