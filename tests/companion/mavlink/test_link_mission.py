"""The fence upload's protocol logic over a scripted vehicle (a fake link: pure logic; the real exchange
with the SITL stub is in test_geofence_sitl): items asked for, legacy requests, refusals, silence, other
clients."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from companion.mavlink.codec import mavlink2
from companion.mavlink.fence import FenceItem
from companion.mavlink.mission_items import MissionClient, MissionUploadError

US = 245
ITEMS = [FenceItem(5001, 3, 10 * i, 20 * i) for i in range(3)]


class ScriptedVehicle:
    """Answers what the client sends with a scripted function; listeners as on a real link."""

    url = "fake:1"
    target_system = 1
    target_component = 1

    def __init__(self, reply: Any) -> None:
        self.sent: list[Any] = []
        self.reply = reply
        self.listeners: dict[str, list[Any]] = {}

    def add_message_listener(self, msg_type: str, callback: Any) -> None:
        self.listeners.setdefault(msg_type, []).append(callback)

    def send(self, msg: Any) -> bool:
        self.sent.append(msg)
        for answer in self.reply(msg, self) or []:
            asyncio.get_running_loop().call_soon(self._deliver, answer)
        return True

    def _deliver(self, msg: Any) -> None:
        for cb in self.listeners.get(msg.get_type(), []):
            cb(msg)


def honest(legacy: bool = False, result: int = 0) -> Any:
    def reply(msg: Any, v: ScriptedVehicle) -> list[Any]:
        kind = (mavlink2.MAVLink_mission_request_message if legacy
                else mavlink2.MAVLink_mission_request_int_message)
        if msg.get_type() == "MISSION_COUNT":
            v.count = msg.count  # type: ignore[attr-defined]
            # a request for another client first: must be ignored
            return [kind(255, 0, 0, 1), kind(US, 191, 0, 1)]
        if msg.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if msg.seq + 1 < v.count:  # type: ignore[attr-defined]
                return [kind(US, 191, msg.seq + 1, 1)]
            return [mavlink2.MAVLink_mission_ack_message(US, 191, result, 1)]
        return []

    return reply


def test_upload_sends_every_item_in_order() -> None:
    v = ScriptedVehicle(honest())
    asyncio.run(MissionClient(v, US).upload_fence(ITEMS, item_timeout_s=0.2))
    items = [m for m in v.sent if m.get_type() == "MISSION_ITEM_INT"]
    assert [m.seq for m in items] == [0, 1, 2] and [m.x for m in items] == [0, 10, 20]
    assert all(m.mission_type == 1 and m.frame == 5 and m.param1 == 3 for m in items)


def test_legacy_requests_get_float_items() -> None:
    v = ScriptedVehicle(honest(legacy=True))
    asyncio.run(MissionClient(v, US).upload_fence(ITEMS, item_timeout_s=0.2))
    items = [m for m in v.sent if m.get_type() == "MISSION_ITEM"]
    assert [m.seq for m in items] == [0, 1, 2] and abs(items[2].x - 20e-7) < 1e-12


def test_refusal_names_the_result() -> None:
    v = ScriptedVehicle(honest(result=4))
    with pytest.raises(MissionUploadError, match="refused: MAV_MISSION_NO_SPACE") as info:
        asyncio.run(MissionClient(v, US).upload_fence(ITEMS, item_timeout_s=0.2))
    assert info.value.result == 4


def test_silence_retries_then_fails() -> None:
    v = ScriptedVehicle(lambda msg, v: [])
    with pytest.raises(MissionUploadError, match="no answer from the vehicle after 3 tries"):
        asyncio.run(MissionClient(v, US).upload_fence(ITEMS, item_timeout_s=0.01, retries=2))
    assert [m.get_type() for m in v.sent] == ["MISSION_COUNT"] * 3


def test_param_write_checks_the_reported_value() -> None:
    def keeps_old(msg: Any, v: ScriptedVehicle) -> list[Any]:
        return [mavlink2.MAVLink_param_value_message(msg.param_id.encode(), 9.0, 2, 10, 1)]

    v = ScriptedVehicle(keeps_old)
    with pytest.raises(MissionUploadError, match=r"FENCE_ACTION=4 not taken \(the vehicle kept 9\)"):
        asyncio.run(MissionClient(v, US).set_param("FENCE_ACTION", 4, bytewise=False, timeout_s=0.05))

    def takes(msg: Any, v: ScriptedVehicle) -> list[Any]:
        return [mavlink2.MAVLink_param_value_message(msg.param_id.encode(), msg.param_value, 6, 10, 1)]

    v = ScriptedVehicle(takes)
    asyncio.run(MissionClient(v, US).set_param("GF_ACTION", 2, bytewise=True, timeout_s=0.05))
    assert len(v.sent) == 1
