"""The mission microservice (mission, fence, rally) over in-memory bytes, with time stepped by hand."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import ned_to_geodetic
from sitl_stub import mission as ms
from sitl_stub.config import DEFAULT_HOME
from sitl_stub.geofence import CMD_POLYGON_INCLUSION
from sitl_stub.simulation import Simulation
from tests.sitl_stub.helpers import Client, run, sim

WAYPOINT, FRAME_REL_INT = 16, 6


def latlon_e7(n: float, e: float) -> tuple[int, int]:
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *DEFAULT_HOME)
    return round(lat * 1e7), round(lon * 1e7)


def item(
    seq: int, kind: int = ms.MISSION, cmd: int = WAYPOINT, n: float = 0.0, e: float = 0.0, **kw: Any
) -> Any:
    x, y = latlon_e7(n, e)
    f = {"param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": math.nan, "z": 10.0 + seq, **kw}
    return mavlink2.MAVLink_mission_item_int_message(
        1,
        1,
        seq,
        FRAME_REL_INT,
        cmd,
        0,
        1,
        f["param1"],
        f["param2"],
        f["param3"],
        f["param4"],
        x,
        y,
        f["z"],
        kind,
    )


def fence_items(square_m: float = 50.0) -> list[Any]:
    corners = ((-square_m, -square_m), (-square_m, square_m), (square_m, square_m), (square_m, -square_m))
    return [item(i, ms.FENCE, CMD_POLYGON_INCLUSION, n, e, param1=4.0) for i, (n, e) in enumerate(corners)]


def send(s: Simulation, c: Client, msg: Any) -> list[Any]:
    return c.parse(s.receive(c.pack(msg)))


def of(msgs: list[Any], kind: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == kind]


def upload(s: Simulation, c: Client, items: list[Any], kind: int = ms.MISSION) -> Any:
    """Answer every request in order; the final MISSION_ACK."""
    replies = send(s, c, mavlink2.MAVLink_mission_count_message(1, 1, len(items), kind))
    for _ in range(len(items) + 1):
        acks = of(replies, "MISSION_ACK")
        if acks:
            return acks[0]
        req = of(replies, "MISSION_REQUEST_INT") + of(replies, "MISSION_REQUEST")
        assert req and req[0].mission_type == kind, replies
        replies = send(s, c, items[req[0].seq])
    raise AssertionError("upload did not end")


def download(s: Simulation, c: Client, kind: int = ms.MISSION) -> list[Any]:
    count = of(send(s, c, mavlink2.MAVLink_mission_request_list_message(1, 1, kind)), "MISSION_COUNT")[0]
    assert count.mission_type == kind
    out = []
    for seq in range(count.count):
        out += of(
            send(s, c, mavlink2.MAVLink_mission_request_int_message(1, 1, seq, kind)), "MISSION_ITEM_INT"
        )
    send(s, c, mavlink2.MAVLink_mission_ack_message(1, 1, ms.ACCEPTED, kind))
    return out


def test_mission_upload_download_set_current_and_clear() -> None:
    s, c = sim(), Client()
    items = [item(i, n=10.0 * i) for i in range(3)]
    assert upload(s, c, items).type == ms.ACCEPTED
    got = download(s, c)
    assert [(m.seq, m.command, m.x, m.y, m.z) for m in got] == [
        (i.seq, i.command, i.x, i.y, i.z) for i in items
    ]
    assert [m.current for m in got] == [1, 0, 0]
    cur = of(send(s, c, mavlink2.MAVLink_mission_set_current_message(1, 1, 2)), "MISSION_CURRENT")[0]
    assert (cur.seq, cur.total) == (2, 3)
    assert [m.seq for m in of(c.parse(run(s, 1.1)), "MISSION_CURRENT")] == [2, 2]  # streamed at 1 Hz
    ack = c.parse(s.receive(c.command(mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT, 7)))
    assert of(ack, "COMMAND_ACK")[0].result == 2 and "no mission item 7" in of(ack, "STATUSTEXT")[0].text
    assert (
        of(send(s, c, mavlink2.MAVLink_mission_clear_all_message(1, 1, ms.MISSION)), "MISSION_ACK")[0].type
        == 0
    )
    assert download(s, c) == [] and s.protocol.mission.counters.uploads_accepted == 1


def test_fence_upload_becomes_the_autopilots_geofence_and_downloads_back() -> None:
    s, c = sim(), Client()
    assert s.autopilot.fence.empty
    assert upload(s, c, fence_items(), ms.FENCE).type == ms.ACCEPTED
    assert len(s.autopilot.fence.polygons) == 1 and s.autopilot.fence.polygons[0].inclusion
    assert [m.command for m in download(s, c, ms.FENCE)] == [CMD_POLYGON_INCLUSION] * 4
    assert download(s, c, ms.MISSION) == [] and download(s, c, ms.RALLY) == []
    rally = [item(0, ms.RALLY, ms.CMD_RALLY_POINT, 5.0, 5.0)]
    assert upload(s, c, rally, ms.RALLY).type == ms.ACCEPTED and len(download(s, c, ms.RALLY)) == 1
    assert (
        of(send(s, c, mavlink2.MAVLink_mission_clear_all_message(1, 1, ms.ALL)), "MISSION_ACK")[0].type == 0
    )
    assert s.autopilot.fence.empty and download(s, c, ms.RALLY) == []


def test_an_invalid_fence_is_refused_and_the_old_one_kept() -> None:
    s, c = sim(), Client()
    assert upload(s, c, fence_items(), ms.FENCE).type == ms.ACCEPTED
    before = s.autopilot.fence
    bad = [item(i, ms.FENCE, CMD_POLYGON_INCLUSION, i, i * i, param1=2.0) for i in range(2)]
    replies = send(s, c, mavlink2.MAVLink_mission_count_message(1, 1, 2, ms.FENCE))
    replies = send(s, c, bad[0])
    replies = send(s, c, bad[1])
    assert of(replies, "MISSION_ACK")[0].type == ms.INVALID
    assert "vertex count" in "".join(m.text for m in of(replies, "STATUSTEXT"))
    assert s.autopilot.fence == before and len(download(s, c, ms.FENCE)) == 4
    wrong_cmd = [item(0, ms.FENCE, WAYPOINT)]
    assert upload(s, c, wrong_cmd, ms.FENCE).type == ms.UNSUPPORTED and s.autopilot.fence == before


def test_hostile_uploads_are_bounded_and_lose_nothing() -> None:
    s, c = sim(), Client()
    items = [item(i) for i in range(2)]
    assert upload(s, c, items).type == ms.ACCEPTED
    huge = send(s, c, mavlink2.MAVLink_mission_count_message(1, 1, 65535, ms.MISSION))
    assert of(huge, "MISSION_ACK")[0].type == ms.NO_SPACE and of(huge, "MISSION_REQUEST_INT") == []
    bad = [item(0), item(1, param2=math.inf)]
    assert upload(s, c, bad).type == ms.INVALID_PARAM1 + 1
    not_lat = [item(0)]
    not_lat[0].x = 95 * 10**7
    assert upload(s, c, not_lat).type == ms.INVALID_PARAM5_X
    assert upload(s, c, [item(0, cmd=54321)]).type == ms.UNSUPPORTED
    assert of(send(s, c, mavlink2.MAVLink_mission_request_list_message(1, 1, 7)), "MISSION_ACK")[0].type == (
        ms.UNSUPPORTED
    )
    assert len(download(s, c)) == 2  # the accepted list survived every attempt
    past = send(s, c, mavlink2.MAVLink_mission_request_int_message(1, 1, 9, ms.MISSION))
    assert of(past, "MISSION_ACK")[0].type == ms.INVALID_SEQUENCE
    stray = send(s, c, item(0))  # an item with no upload in progress
    assert stray == [] and s.protocol.mission.counters.items_ignored == 1


def test_out_of_order_items_are_re_requested_and_duplicates_ignored() -> None:
    s, c = sim(), Client()
    items = [item(i) for i in range(3)]
    send(s, c, mavlink2.MAVLink_mission_count_message(1, 1, 3, ms.MISSION))
    ahead = of(send(s, c, items[2]), "MISSION_REQUEST_INT")
    assert [r.seq for r in ahead] == [0]
    assert [r.seq for r in of(send(s, c, items[0]), "MISSION_REQUEST_INT")] == [1]
    assert send(s, c, items[0]) == []  # a duplicate
    send(s, c, items[1])
    assert of(send(s, c, items[2]), "MISSION_ACK")[0].type == ms.ACCEPTED
    assert s.protocol.mission.counters.items_out_of_sequence == 2


def test_a_second_client_cannot_interleave_an_upload() -> None:
    s, c, other = sim(), Client(), Client(system_id=200)
    send(s, c, mavlink2.MAVLink_mission_count_message(1, 1, 2, ms.MISSION))
    denied = send(s, other, mavlink2.MAVLink_mission_count_message(1, 1, 1, ms.MISSION))
    assert of(denied, "MISSION_ACK")[0].type == ms.DENIED
    assert send(s, other, item(0)) == []
    send(s, c, item(0))
    assert of(send(s, c, item(1)), "MISSION_ACK")[0].type == ms.ACCEPTED and len(download(s, c)) == 2


def test_a_stalled_upload_is_re_requested_then_cancelled() -> None:
    s, c = sim(), Client()
    send(s, c, mavlink2.MAVLink_mission_count_message(1, 1, 2, ms.MISSION))
    msgs = c.parse(run(s, ms.ITEM_TIMEOUT_S * (ms.MAX_RETRIES + 1) + 0.5))
    assert [r.seq for r in of(msgs, "MISSION_REQUEST_INT")] == [0] * ms.MAX_RETRIES
    assert [a.type for a in of(msgs, "MISSION_ACK")] == [ms.OPERATION_CANCELLED]
    assert not s.protocol.mission.uploading and s.protocol.mission.counters.uploads_timed_out == 1


def test_legacy_mission_item_as_mavproxy_sends_it() -> None:
    s, c = sim(autopilot="ardupilot"), Client()
    lat, lon, _ = ned_to_geodetic(20.0, -5.0, 0.0, *DEFAULT_HOME)
    legacy = [
        mavlink2.MAVLink_mission_item_message(1, 1, i, 3, WAYPOINT, 0, 1, 0, 0, 0, 0, lat, lon, 15.0, 0)
        for i in range(2)
    ]
    replies = send(s, c, mavlink2.MAVLink_mission_count_message(1, 1, 2, ms.MISSION))
    assert of(replies, "MISSION_REQUEST_INT")[0].seq == 0
    assert of(send(s, c, legacy[0]), "MISSION_REQUEST")[0].seq == 1  # answered in kind
    assert of(send(s, c, legacy[1]), "MISSION_ACK")[0].type == ms.ACCEPTED
    got = of(send(s, c, mavlink2.MAVLink_mission_request_message(1, 1, 1, ms.MISSION)), "MISSION_ITEM")[0]
    assert abs(got.x - lat) < 1e-6 and abs(got.y - lon) < 1e-6 and got.z == 15.0


def test_ardupilot_mission_item_0_is_home() -> None:
    s, c = sim(autopilot="ardupilot"), Client()
    assert [(m.seq, m.x) for m in download(s, c)] == [(0, round(DEFAULT_HOME[0] * 1e7))]  # home only
    items = [item(i, n=10.0 * i + 5.0) for i in range(3)]
    assert upload(s, c, items).type == ms.ACCEPTED
    got = download(s, c)
    assert got[0].x == round(DEFAULT_HOME[0] * 1e7) and got[0].z == DEFAULT_HOME[2]  # not what was sent
    assert [(m.x, m.z) for m in got[1:]] == [(i.x, i.z) for i in items[1:]]
    assert upload(s, c, [item(0)]).type == ms.ACCEPTED  # MAVSDK's "clear": a home-only list
    assert len(download(s, c)) == 1


def mission_plan(first_seq: int = 0) -> list[Any]:
    """Takeoff to 10 m, two waypoints (one held 2 s), return to launch."""
    out = [item(first_seq, cmd=22, z=10.0)]
    out.append(item(first_seq + 1, n=30.0, e=0.0, z=10.0, param1=2.0))
    out.append(item(first_seq + 2, n=30.0, e=20.0, z=15.0))
    out.append(item(first_seq + 3, cmd=20, z=0.0))
    return out


def test_px4_flies_the_mission_reporting_items_reached_and_current() -> None:
    s, c = sim(), Client()
    assert of(c.parse(s.receive(c.command(176, 1, 4, 4))), "COMMAND_ACK")[0].result == 2  # no mission yet
    assert of(c.parse(run(s, 1.1)), "MISSION_CURRENT")[-1].mission_state == 1  # MISSION_STATE_NO_MISSION
    assert upload(s, c, mission_plan()).type == ms.ACCEPTED
    assert of(c.parse(run(s, 1.1)), "MISSION_CURRENT")[-1].mission_state == 2  # not started
    assert of(c.parse(s.receive(c.command(400, 1))), "COMMAND_ACK")[0].result == 0
    assert of(c.parse(s.receive(c.command(176, 1 | 128, 4, 4))), "COMMAND_ACK")[0].result == 0
    assert s.autopilot.mode.name == "AUTO.MISSION"
    msgs: list[Any] = []
    for _ in range(8):
        msgs += c.parse(run(s, 5.0))
        if s.autopilot.mode.name == "AUTO.RTL":
            break
    reached = [m.seq for m in of(msgs, "MISSION_ITEM_REACHED")]
    assert reached == [0, 1, 2, 3]
    current = [m.seq for m in of(msgs, "MISSION_CURRENT")]
    assert [q for i, q in enumerate(current) if i == 0 or q != current[i - 1]] == [0, 1, 2, 3]
    assert s.autopilot.mode.name == "AUTO.RTL"
    states = [(m.mission_state, m.mission_mode) for m in of(msgs, "MISSION_CURRENT")]
    assert states[0] == (3, 1) and states[-1] == (5, 2)  # active in AUTO.MISSION, then complete
    n, e, d = s.vehicle.pos_ned_m
    assert math.hypot(n - 30.0, e - 20.0) < 3.0 and d < -14.0  # left from the last waypoint


def test_ardupilot_mission_start_skips_home_and_set_current_jumps() -> None:
    s, c = sim(autopilot="ardupilot"), Client()
    plan = [item(0, z=0.0), *mission_plan(first_seq=1)]
    assert upload(s, c, plan).type == ms.ACCEPTED
    s.receive(c.command(176, 1, 4))  # GUIDED: AUTO is not armable on ArduPilot
    assert of(c.parse(s.receive(c.command(400, 1))), "COMMAND_ACK")[0].result == 0
    set_current = mavlink2.MAVLink_mission_set_current_message(1, 1, 3)
    assert of(send(s, c, set_current), "MISSION_CURRENT")[0].seq == 3
    assert (
        of(c.parse(s.receive(c.command(mavlink2.MAV_CMD_MISSION_START, 0, 0))), "COMMAND_ACK")[0].result == 0
    )
    assert s.autopilot.mode.name == "AUTO"
    msgs = c.parse(run(s, 15.0))
    reached = [m.seq for m in of(msgs, "MISSION_ITEM_REACHED")]
    assert reached[:1] == [3]  # straight to item 3 (30 m N, 20 m E at 15 m)
    n, e, _ = s.vehicle.pos_ned_m
    assert s.autopilot.mode.name in ("AUTO", "RTL") and math.hypot(n - 30.0, e - 20.0) < 25.0


def test_the_uploading_client_can_cancel() -> None:
    s, c = sim(), Client()
    assert upload(s, c, [item(0)]).type == ms.ACCEPTED
    send(s, c, mavlink2.MAVLink_mission_count_message(1, 1, 3, ms.MISSION))
    send(s, c, item(0))
    assert send(s, c, mavlink2.MAVLink_mission_ack_message(1, 1, ms.OPERATION_CANCELLED, ms.MISSION)) == []
    counters = s.protocol.mission.counters
    assert not s.protocol.mission.uploading and counters.uploads_cancelled == 1
    assert of(c.parse(run(s, 10.0)), "MISSION_REQUEST_INT") == [] and len(download(s, c)) == 1  # kept
