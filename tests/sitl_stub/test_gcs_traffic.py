"""Ground-station traffic over real loopback UDP, on both flavours.

* QGroundControl's connect-time requests replayed (version, protocol version, capabilities,
  the whole parameter list, mission / fence / rally download, home): every one is answered.
* MAVProxy's way with missions and fences (``wp load`` / ``wp list`` / ``wp clear`` with
  pymavlink's mavwp and the legacy MISSION_ITEM / MISSION_REQUEST; ``fence`` over the
  mission protocol with mission_type FENCE; ``fence enable``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavwp
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import ned_to_geodetic
from sitl_stub.config import DEFAULT_HOME, SitlConfig
from sitl_stub.server import SitlServer
from tests.conftest import free_port
from tests.sitl_stub.helpers import UdpClient

pytestmark = pytest.mark.integration
MISSION, FENCE, RALLY = 0, 1, 2


@pytest.fixture(params=["px4", "ardupilot"])
def link(request: pytest.FixtureRequest) -> Iterator[tuple[SitlServer, UdpClient]]:
    port = free_port()
    gcs = UdpClient(port)
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{port}", autopilot=request.param, speedup=2.0))
    server.start()
    assert gcs.wait_for("HEARTBEAT") is not None
    yield server, gcs
    server.stop()
    gcs.close()
    assert server.error is None


def ask(gcs: UdpClient, msg: Any, want: dict[str, int], timeout_s: float = 5.0) -> dict[str, list[Any]]:
    """Send msg; collect replies until `want` (kind -> how many) has arrived (fails otherwise)."""
    gcs.send(gcs.codec.pack(msg))
    got: dict[str, list[Any]] = {}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for m in gcs.recv(0.1):
            got.setdefault(m.get_type(), []).append(m)
        if all(len(got.get(k, [])) >= n for k, n in want.items()):
            return got
    missing = {k: n - len(got.get(k, [])) for k, n in want.items() if len(got.get(k, [])) < n}
    raise AssertionError(f"unanswered {type(msg).__name__}: still waiting for {missing}")


def command(cmd: int, *params: float) -> Any:
    p = [*params, *([0.0] * (7 - len(params)))]
    return mavlink2.MAVLink_command_long_message(1, 1, cmd, 0, *p)


def latlon_e7(n: float, e: float) -> tuple[int, int]:
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *DEFAULT_HOME)
    return round(lat * 1e7), round(lon * 1e7)


def item_int(seq: int, kind: int, cmd: int, n: float, e: float, param1: float = 0.0) -> Any:
    x, y = latlon_e7(n, e)
    return mavlink2.MAVLink_mission_item_int_message(
        1, 1, seq, 6, cmd, 0, 1, param1, 0, 0, 0, x, y, 20.0, kind
    )


def upload(gcs: UdpClient, items: list[Any], kind: int) -> int:
    """The MISSION_ACK type after answering every request (INT or legacy) with items[seq]."""
    replies = ask(gcs, mavlink2.MAVLink_mission_count_message(1, 1, len(items), kind), {})
    pending = replies.get("MISSION_REQUEST_INT", []) + replies.get("MISSION_REQUEST", [])
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        for m in pending:
            if m.get_type() == "MISSION_ACK" and m.mission_type == kind:
                return int(m.type)
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.mission_type == kind:
                gcs.send(gcs.codec.pack(items[m.seq]))
        pending = gcs.recv(0.1)
    raise AssertionError("upload did not end")


def download(gcs: UdpClient, kind: int, legacy: bool = False) -> list[Any]:
    count = ask(gcs, mavlink2.MAVLink_mission_request_list_message(1, 1, kind), {"MISSION_COUNT": 1})
    n = next(m for m in count["MISSION_COUNT"] if m.mission_type == kind).count
    out = []
    for seq in range(n):
        if legacy:
            got = ask(gcs, mavlink2.MAVLink_mission_request_message(1, 1, seq, kind), {"MISSION_ITEM": 1})
            out.append(got["MISSION_ITEM"][0])
        else:
            got = ask(
                gcs, mavlink2.MAVLink_mission_request_int_message(1, 1, seq, kind), {"MISSION_ITEM_INT": 1}
            )
            out.append(got["MISSION_ITEM_INT"][0])
    gcs.send(gcs.codec.pack(mavlink2.MAVLink_mission_ack_message(1, 1, 0, kind)))
    return out


def test_qgroundcontrol_connect_time_traffic_is_answered(link: tuple[SitlServer, UdpClient]) -> None:
    server, gcs = link
    flavour = server.config.autopilot
    # what a previous session left on the vehicle
    square = [(-40, -40), (-40, 40), (40, 40), (40, -40)]
    assert upload(gcs, [item_int(i, MISSION, 16, 10.0 * i, 0.0) for i in range(3)], MISSION) == 0
    assert upload(gcs, [item_int(i, FENCE, 5001, n, e, 4) for i, (n, e) in enumerate(square)], FENCE) == 0
    assert upload(gcs, [item_int(0, RALLY, 5100, 5.0, 5.0)], RALLY) == 0

    # QGroundControl's connect: heartbeat, versions, capabilities
    gcs.send(gcs.codec.pack(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
    av = ask(
        gcs,
        command(512, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
        {"COMMAND_ACK": 1, "AUTOPILOT_VERSION": 1},
    )
    assert av["COMMAND_ACK"][0].result == 0
    major = av["AUTOPILOT_VERSION"][0].flight_sw_version >> 24
    assert major == (1 if flavour == "px4" else 4)
    pv = ask(gcs, command(519, 1), {"PROTOCOL_VERSION": 1})["PROTOCOL_VERSION"][0]
    assert pv.version == 200 and pv.max_version == 200
    ask(gcs, command(520, 1), {"AUTOPILOT_VERSION": 1})
    home = ask(gcs, command(512, mavlink2.MAVLINK_MSG_ID_HOME_POSITION), {"HOME_POSITION": 1})
    assert home["HOME_POSITION"][0].latitude == round(DEFAULT_HOME[0] * 1e7)
    for unknown in (397, 435):  # COMPONENT_METADATA, AVAILABLE_MODES: answered, if only "unsupported"
        ack = ask(gcs, command(512, unknown), {"COMMAND_ACK": 1})["COMMAND_ACK"]
        assert [a.result for a in ack if a.command == 512] == [mavlink2.MAV_RESULT_UNSUPPORTED]

    # the whole parameter list, then one re-read by index as QGroundControl does for gaps
    n_params = len(server.sim.protocol.params)
    values = ask(gcs, mavlink2.MAVLink_param_request_list_message(1, 1), {"PARAM_VALUE": n_params})[
        "PARAM_VALUE"
    ]
    assert sorted(v.param_index for v in values) == list(range(n_params))
    assert {v.param_count for v in values} == {n_params}
    names = {v.param_id for v in values}
    assert ("SYS_AUTOSTART" if flavour == "px4" else "ARMING_CHECK") in names
    assert ("GF_ACTION" if flavour == "px4" else "FENCE_ENABLE") in names
    again = ask(gcs, mavlink2.MAVLink_param_request_read_message(1, 1, b"", 3), {"PARAM_VALUE": 1})
    assert again["PARAM_VALUE"][0].param_index == 3

    # mission, fence and rally download
    mission = download(gcs, MISSION)
    assert [m.seq for m in mission] == [0, 1, 2]
    fence = download(gcs, FENCE)
    assert [m.command for m in fence] == [5001] * 4 and all(m.mission_type == FENCE for m in fence)
    assert [m.command for m in download(gcs, RALLY)] == [5100]
    if flavour == "ardupilot":  # QGroundControl's stream requests
        gcs.send(gcs.codec.pack(mavlink2.MAVLink_request_data_stream_message(1, 1, 0, 4, 1)))
        assert gcs.wait_for("ATTITUDE") is not None

    status = server.status()
    assert status.protocol["unhandled_messages"] == 0, status.protocol["unhandled_by_type"]
    m = status.mission
    assert (m["mission"], m["fence"], m["rally"], m["uploads_accepted"], m["uploads_rejected"]) == (
        3,
        4,
        1,
        3,
        0,
    )


def wpl_file(path: Path, points: list[tuple[float, float, float]]) -> Path:
    """A QGC WPL 110 waypoint file as MAVProxy's `wp save` writes it (item 0: home)."""
    lines = ["QGC WPL 110"]
    for i, (n, e, alt) in enumerate(points):
        lat, lon, _ = ned_to_geodetic(n, e, 0.0, *DEFAULT_HOME)
        frame, cmd = (0, 16) if i == 0 else (3, 16)
        lines.append(f"{i}\t{int(i == 0)}\t{frame}\t{cmd}\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{alt:.2f}\t1")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_mavproxy_wp_load_list_clear_and_fence(link: tuple[SitlServer, UdpClient], tmp_path: Path) -> None:
    server, gcs = link
    loader = mavwp.MAVWPLoader(target_system=1, target_component=1)
    loader.load(str(wpl_file(tmp_path / "mission.txt", [(0, 0, 0), (30, 0, 20), (30, 30, 25), (0, 30, 20)])))
    items = [loader.wp(i) for i in range(loader.count())]
    for it in items:
        it.mission_type = MISSION
    assert all(it.get_type() == "MISSION_ITEM" for it in items)
    assert upload(gcs, items, MISSION) == 0  # wp load (legacy MISSION_ITEM)
    listed = download(gcs, MISSION, legacy=True)  # wp list (legacy MISSION_REQUEST)
    assert [m.get_type() for m in listed] == ["MISSION_ITEM"] * 4
    for got, sent in zip(listed[1:], items[1:], strict=True):
        # legacy MISSION_ITEM carries float32 degrees: about 4e-6 deg (0.4 m) at this latitude
        assert abs(got.x - sent.x) < 1e-5 and abs(got.y - sent.y) < 1e-5 and got.z == pytest.approx(sent.z)
    cleared = ask(gcs, mavlink2.MAVLink_mission_clear_all_message(1, 1, MISSION), {"MISSION_ACK": 1})
    assert cleared["MISSION_ACK"][0].type == 0  # wp clear
    assert len(download(gcs, MISSION)) == (1 if server.config.autopilot == "ardupilot" else 0)

    # fence: MAVProxy's fence module uploads polygon vertices with mission_type FENCE
    tri = [(-20, -20), (-20, 20), (25, 0)]
    fence = [item_int(i, FENCE, 5001, n, e, 3) for i, (n, e) in enumerate(tri)]
    fence.append(item_int(3, FENCE, 5004, 0.0, 0.0, 5.0))  # a 5 m exclusion circle
    assert upload(gcs, fence, FENCE) == 0
    listed_fence = download(gcs, FENCE, legacy=True)
    assert [m.command for m in listed_fence] == [5001, 5001, 5001, 5004]  # the fence types
    ap = server.sim.autopilot
    assert len(ap.fence.polygons) == 1 and not ap.fence.circles[0].inclusion
    ack = ask(gcs, command(mavlink2.MAV_CMD_DO_FENCE_ENABLE, 0), {"COMMAND_ACK": 1})["COMMAND_ACK"][0]
    assert ack.result == 0 and not ap.config.fence_enabled  # fence disable
    ask(gcs, command(mavlink2.MAV_CMD_DO_FENCE_ENABLE, 1), {"COMMAND_ACK": 1})
    assert ap.config.fence_enabled
    assert ask(gcs, mavlink2.MAVLink_mission_clear_all_message(1, 1, FENCE), {"MISSION_ACK": 1})
    assert download(gcs, FENCE) == [] and ap.fence.empty  # fence clear


def test_guided_flight_towards_outside_an_uploaded_fence_is_held_inside() -> None:
    """ArduPilot flavour at 5x over UDP: fence upload, GUIDED takeoff, velocity setpoints north."""
    port = free_port()
    gcs = UdpClient(port)
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{port}", autopilot="ardupilot", speedup=5.0))
    server.start()
    try:
        assert gcs.wait_for("HEARTBEAT") is not None
        square = [(-25, -25), (-25, 25), (25, 25), (25, -25)]
        assert upload(gcs, [item_int(i, FENCE, 5001, n, e, 4) for i, (n, e) in enumerate(square)], FENCE) == 0
        for cmd in (command(176, 1, 4), command(400, 1), command(22, 0, 0, 0, 0, 0, 0, 5.0)):
            assert ask(gcs, cmd, {"COMMAND_ACK": 1})["COMMAND_ACK"][0].result == 0
        deadline = time.monotonic() + 4.0  # 20 s of vehicle time
        while time.monotonic() < deadline and server.status().vehicle.altitude_m < 4.8:
            gcs.recv(0.05)
        north = mavlink2.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 1, 0x0DC7, 0, 0, 0, 6.0, 0.0, 0.0, 0, 0, 0, 0, 0
        )
        texts: list[str] = []
        deadline = time.monotonic() + 6.0  # 30 s of vehicle time at 6 m/s: 180 m, far past the edge
        while time.monotonic() < deadline and server.status().mode == "GUIDED":
            gcs.send(gcs.codec.pack(north))
            texts += [m.text for m in gcs.recv(0.04) if m.get_type() == "STATUSTEXT"]
        time.sleep(1.5)  # let it come to rest
        texts += [m.text for m in gcs.recv(0.1) if m.get_type() == "STATUSTEXT"]
        status = server.status()
        assert status.mode == "BRAKE" and status.failsafe == "geofence"
        assert 18.0 < status.vehicle.pos_ned_m[0] < 25.0 and math.hypot(*status.vehicle.vel_ned_m_s[:2]) < 0.2
        assert any(t.startswith("Geofence breach: outside the inclusion fence") for t in texts)
        sys_status = gcs.wait_for("SYS_STATUS")
        assert sys_status.onboard_control_sensors_present & mavlink2.MAV_SYS_STATUS_GEOFENCE
        fence_status = gcs.wait_for("FENCE_STATUS")
        assert (fence_status.breach_count, fence_status.breach_type) == (1, mavlink2.FENCE_BREACH_BOUNDARY)
        assert fence_status.breach_status == 0  # held back inside
    finally:
        server.stop()
        gcs.close()
    assert server.error is None
