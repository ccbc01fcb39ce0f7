"""What ground stations look at, over in-memory bytes: STATUSTEXT chunks, data streams, versions,
DO_REPOSITION, the fence switch and the connect-time parameters."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import ned_to_geodetic
from sitl_stub.config import DEFAULT_HOME
from sitl_stub.geofence import Fence, Polygon
from sitl_stub.params import INT32, REAL32
from sitl_stub.protocol import statustext_messages
from tests.sitl_stub.helpers import NAN, Client, acks, run, sim, takeoff

ACCEPTED, DENIED = 0, 2


def of(msgs: list[Any], kind: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == kind]


def reassemble(msgs: list[Any]) -> list[str]:
    """STATUSTEXT texts as a ground station rebuilds them from (id, chunk_seq)."""
    texts: dict[int, list[str]] = {}
    out = []
    for m in of(msgs, "STATUSTEXT"):
        text = m.text if isinstance(m.text, str) else m.text.decode()
        if m.id == 0:
            out.append(text)
            continue
        texts.setdefault(m.id, []).append(text)
        if len(m.text) < 50:
            out.append("".join(texts.pop(m.id)))
    return out


def test_statustext_chunks() -> None:
    assert [(m.id, m.chunk_seq) for m in statustext_messages(4, "short", 9)] == [(0, 0)]
    long = "x" * 120
    chunks = statustext_messages(4, long, 7)
    assert [(m.id, m.chunk_seq, len(m.text)) for m in chunks] == [(7, 0, 50), (7, 1, 50), (7, 2, 20)]
    exact = statustext_messages(4, "y" * 100, 8)
    assert [len(m.text) for m in exact] == [50, 50, 0]  # an empty chunk ends it


def test_a_long_rejection_reason_arrives_whole_in_chunks() -> None:
    s, c = sim(), Client()
    s.autopilot.set_fence(Fence((Polygon(((100.0, 100.0), (100.0, 200.0), (200.0, 200.0)), inclusion=True),)))
    msgs = c.parse(s.receive(c.command(400, 1)))
    msgs += c.parse(run(s, 0.1))
    texts = reassemble(msgs)
    assert "cmd 400: home is outside the geofence (outside the inclusion fence)" in texts
    assert "Arming denied: home is outside the geofence (outside the inclusion fence)" in texts
    ids = {m.id for m in of(msgs, "STATUSTEXT") if m.id}
    assert len(ids) == 2  # one id per text


def test_request_data_stream_sets_ardupilot_group_rates_and_px4_ignores_it() -> None:
    s, c = sim(autopilot="ardupilot"), Client()
    run(s, 0.5)
    s.receive(c.pack(mavlink2.MAVLink_request_data_stream_message(1, 1, 6, 2, 1)))  # POSITION at 2 Hz
    assert len(of(c.parse(run(s, 2.0)), "GLOBAL_POSITION_INT")) in (4, 5)
    s.receive(c.pack(mavlink2.MAVLink_request_data_stream_message(1, 1, 0, 0, 0)))  # ALL, stop
    msgs = c.parse(run(s, 2.0))
    assert of(msgs, "ATTITUDE") == [] and of(msgs, "SYS_STATUS") == [] and of(msgs, "HEARTBEAT")
    s.receive(c.command(511, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000))  # a client's own 50 Hz
    s.receive(c.pack(mavlink2.MAVLink_request_data_stream_message(1, 1, 6, 4, 1)))  # a GCS asks 4 Hz
    msgs = c.parse(run(s, 1.0))
    assert len(of(msgs, "LOCAL_POSITION_NED")) >= 49 and len(of(msgs, "GLOBAL_POSITION_INT")) in (4, 5)
    p = sim()
    p.receive(c.pack(mavlink2.MAVLink_request_data_stream_message(1, 1, 6, 2, 1)))
    assert len(of(c.parse(run(p, 1.0)), "GLOBAL_POSITION_INT")) >= 29


def test_protocol_version_by_command_and_by_request_message() -> None:
    s, c = sim(), Client()
    out = c.parse(s.receive(c.command(mavlink2.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1)))
    assert [m.get_type() for m in out] == ["COMMAND_ACK", "PROTOCOL_VERSION"]
    assert (out[1].version, out[1].min_version, out[1].max_version) == (200, 100, 200)
    again = c.parse(s.receive(c.command(512, 300)))
    assert [m.get_type() for m in again] == ["COMMAND_ACK", "PROTOCOL_VERSION"] and again[0].result == 0


@pytest.mark.parametrize(("flavour", "version"), [("px4", (1, 14, 0)), ("ardupilot", (4, 5, 7))])
def test_autopilot_version_per_flavour(flavour: str, version: tuple[int, int, int]) -> None:
    s, c = sim(autopilot=flavour), Client()
    av = of(
        c.parse(s.receive(c.command(512, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION))), "AUTOPILOT_VERSION"
    )[0]
    sw = av.flight_sw_version
    assert (sw >> 24, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF, sw & 0xFF) == (*version, 0xFF)
    assert av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    assert av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT


def reposition(c: Client, n: float, e: float, alt_amsl: float, flags: int = 1) -> bytes:
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *DEFAULT_HOME)
    return c.pack(
        mavlink2.MAVLink_command_int_message(
            1, 1, 0, 192, 0, 0, -1, flags, 0, NAN, round(lat * 1e7), round(lon * 1e7), alt_amsl
        )
    )


def test_do_reposition_px4_loiters_at_the_target() -> None:
    s, c = sim(), Client()
    assert acks(c, s.receive(reposition(c, 10.0, 0.0, DEFAULT_HOME[2] + 5)))[0].result == DENIED  # on ground
    takeoff(s, c)
    assert acks(c, s.receive(reposition(c, 15.0, -5.0, DEFAULT_HOME[2] + 6)))[0].result == ACCEPTED
    assert s.autopilot.mode.name == "AUTO.LOITER"
    run(s, 15.0)
    assert s.vehicle.pos_ned_m == pytest.approx((15.0, -5.0, -6.0), abs=0.1)
    bad = c.parse(s.receive(reposition(c, 15.0, -5.0, math.inf)))
    assert of(bad, "COMMAND_ACK")[0].result == DENIED and "param7" in reassemble(bad)[0]


def test_do_reposition_ardupilot_needs_guided_or_the_change_mode_flag() -> None:
    s, c = sim(autopilot="ardupilot"), Client()
    assert acks(c, s.receive(c.command(176, 1, 4)))[0].result == ACCEPTED
    s.receive(c.command(400, 1))
    s.receive(c.command(22, 0, 0, 0, 0, 0, 0, 5.0))
    run(s, 6.0)
    assert acks(c, s.receive(c.command(176, 1, 5)))[0].result == ACCEPTED  # LOITER
    assert acks(c, s.receive(reposition(c, 8.0, 0.0, DEFAULT_HOME[2] + 5, flags=0)))[0].result == DENIED
    assert acks(c, s.receive(reposition(c, 8.0, 0.0, DEFAULT_HOME[2] + 5)))[0].result == ACCEPTED
    assert s.autopilot.mode.name == "GUIDED"
    run(s, 10.0)
    assert s.vehicle.pos_ned_m[0] == pytest.approx(8.0, abs=0.1)


def params(s: Any, c: Client) -> dict[str, Any]:
    return {
        m.param_id: m
        for m in of(
            c.parse(s.receive(c.pack(mavlink2.MAVLink_param_request_list_message(1, 1)))), "PARAM_VALUE"
        )
    }


def param_set(c: Client, name: str, value: float, kind: int) -> bytes:
    return c.pack(mavlink2.MAVLink_param_set_message(1, 1, name.encode(), value, kind))


def as_int_bytewise(value: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", value))[0])


def test_connect_time_parameters_px4() -> None:
    s, c = sim(), Client()
    p = params(s, c)
    assert as_int_bytewise(p["SYS_AUTOSTART"].param_value) == 10016 and p["SYS_AUTOSTART"].param_type == INT32
    assert as_int_bytewise(p["GF_ACTION"].param_value) == 2  # hold
    assert as_int_bytewise(p["BAT1_N_CELLS"].param_value) == 4
    assert p["BAT_LOW_THR"].param_value == pytest.approx(0.15)
    for name in (
        "RTL_RETURN_ALT",
        "COM_RC_IN_MODE",
        "NAV_DLL_ACT",
        "GF_MAX_HOR_DIST",
        "CAL_ACC0_ID",
        "MAV_SYS_ID",
    ):
        assert name in p
    gf_return = struct.unpack("<f", struct.pack("<i", 3))[0]
    s.receive(param_set(c, "GF_ACTION", gf_return, INT32))
    assert s.autopilot.config.fence_action.value == "return"
    refused = c.parse(
        s.receive(param_set(c, "BAT1_N_CELLS", struct.unpack("<f", struct.pack("<i", 6))[0], INT32))
    )
    assert (
        as_int_bytewise(of(refused, "PARAM_VALUE")[0].param_value) == 4
        and "read-only" in reassemble(refused)[0]
    )
    s.receive(param_set(c, "RTL_DESCEND_ALT", 12.0, REAL32))  # stored, read back
    assert params(s, c)["RTL_DESCEND_ALT"].param_value == pytest.approx(12.0)


def test_connect_time_parameters_ardupilot_and_the_fence_switch() -> None:
    s, c = sim(autopilot="ardupilot"), Client()
    p = params(s, c)
    assert p["ARMING_CHECK"].param_value == 1.0 and p["ARMING_CHECK"].param_type == INT32
    assert p["FENCE_ENABLE"].param_value == 1.0 and p["FENCE_ACTION"].param_value == 4.0  # brake
    assert p["FENCE_TYPE"].param_value == 4.0 and p["FENCE_RADIUS"].param_value == 300.0
    assert p["SYSID_THISMAV"].param_value == 1.0 and p["BATT_CAPACITY"].param_value > 4000
    assert p["RTL_ALT"].param_value == 3000.0  # cm
    assert acks(c, s.receive(c.command(mavlink2.MAV_CMD_DO_FENCE_ENABLE, 0)))[0].result == ACCEPTED
    assert params(s, c)["FENCE_ENABLE"].param_value == 0.0 and not s.autopilot.config.fence_enabled
    s.receive(param_set(c, "FENCE_ENABLE", 1.0, 2))
    assert s.autopilot.config.fence_enabled
    assert acks(c, s.receive(c.command(mavlink2.MAV_CMD_DO_FENCE_ENABLE, 5)))[0].result == DENIED
    s.receive(param_set(c, "FENCE_ACTION", 1.0, 2))
    assert s.autopilot.config.fence_action.value == "return"
    bad = c.parse(s.receive(param_set(c, "FENCE_TYPE", 2.5, 2)))
    assert "not an integer" in reassemble(bad)[0] and s.autopilot.config.fence_types == 4


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_fence_status_is_streamed_by_ardupilot_while_a_fence_is_enforced(flavour: str) -> None:
    s, c = sim(autopilot=flavour), Client()
    assert of(c.parse(run(s, 2.0)), "FENCE_STATUS") == []  # no fence yet
    s.autopilot.set_fence(Fence((Polygon(((-50.0, -50.0), (-50.0, 50.0), (50.0, 0.0)), inclusion=True),)))
    status = of(c.parse(run(s, 2.1)), "FENCE_STATUS")
    if flavour == "px4":
        assert status == []
    else:
        assert len(status) == 2 and (status[-1].breach_status, status[-1].breach_count) == (0, 0)
