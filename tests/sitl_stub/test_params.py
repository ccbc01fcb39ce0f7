"""The parameter protocol: list, read, set (validated), PX4 bytewise int encoding (in memory)."""

from __future__ import annotations

import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_stub.autopilot_types import AutopilotConfig, LossAction
from sitl_stub.params import INT32, REAL32, ParameterTable
from tests.sitl_stub.helpers import Client, sim


def values(c: Client, frames: list[bytes]) -> list[Any]:
    return [m for m in c.parse(frames) if m.get_type() == "PARAM_VALUE"]


def param_set(c: Client, name: str, value: float, kind: int = REAL32) -> bytes:
    return c.pack(mavlink2.MAVLink_param_set_message(1, 1, name.encode(), value, kind))


def test_list_returns_every_parameter_with_index_and_count() -> None:
    s, c = sim(), Client()
    got = values(c, s.receive(c.pack(mavlink2.MAVLink_param_request_list_message(1, 1))))
    names = [m.param_id for m in got]
    assert "MIS_TAKEOFF_ALT" in names and "COM_OF_LOSS_T" in names
    assert [m.param_index for m in got] == list(range(len(got))) and {m.param_count for m in got} == {
        len(got)
    }
    assert next(m for m in got if m.param_id == "MIS_TAKEOFF_ALT").param_value == pytest.approx(2.5)


def test_set_changes_the_autopilot_and_replies_with_the_new_value() -> None:
    s, c = sim(), Client()
    reply = values(c, s.receive(param_set(c, "MIS_TAKEOFF_ALT", 6.0)))
    assert reply[0].param_value == pytest.approx(6.0) and s.autopilot.config.takeoff_alt_m == 6.0
    read = values(
        c, s.receive(c.pack(mavlink2.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1)))
    )
    assert read[0].param_value == pytest.approx(6.0)


def test_px4_int_parameters_are_bytewise_encoded() -> None:
    s, c = sim(), Client()
    land = struct.unpack("<f", struct.pack("<i", 4))[0]
    reply = values(c, s.receive(param_set(c, "COM_OBL_RC_ACT", land, INT32)))
    assert (
        reply[0].param_type == INT32 and struct.unpack("<i", struct.pack("<f", reply[0].param_value))[0] == 4
    )
    assert s.autopilot.config.offboard_loss_action is LossAction.LAND


def test_ardupilot_parameters_are_in_centimetres() -> None:
    s, c = sim(autopilot="ardupilot"), Client()
    values(c, s.receive(param_set(c, "RTL_ALT", 1500.0)))
    assert s.autopilot.config.return_alt_m == 15.0


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("MIS_TAKEOFF_ALT", -1.0, "takeoff_alt_m"),
        ("COM_OF_LOSS_T", float("nan"), "finite"),
        ("COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 9))[0], "not one of"),
    ],
)
def test_bad_values_are_refused_and_the_old_value_is_kept(name: str, value: float, message: str) -> None:
    s, c = sim(), Client()
    before = s.autopilot.config
    kind = INT32 if name == "COM_OBL_RC_ACT" else REAL32
    out = c.parse(s.receive(param_set(c, name, value, kind)))
    assert s.autopilot.config == before
    assert out[0].get_type() == "PARAM_VALUE" and out[0].param_id == name
    assert any(m.get_type() == "STATUSTEXT" and message in m.text for m in out)


def test_an_integer_parameter_sets_an_integer_field_and_a_refusal_is_one_line() -> None:
    table, config = ParameterTable("ardupilot"), AutopilotConfig()
    fence_type = table.spec("FENCE_TYPE")
    assert fence_type is not None
    changed = table.apply(fence_type, 3.0, config)  # PARAM_SET carries a float
    assert changed.fence_types == 3 and type(changed.fence_types) is int
    with pytest.raises(ValueError) as err:
        table.apply(fence_type, 16.0, config)
    assert str(err.value) == "FENCE_TYPE: fence_types: must be <= 15, got 16"
    takeoff = ParameterTable("px4").spec("MIS_TAKEOFF_ALT")
    assert takeoff is not None
    with pytest.raises(ValueError) as err:
        table.apply(takeoff, -1.0, config)
    assert str(err.value) == "MIS_TAKEOFF_ALT: takeoff_alt_m: must be > 0, got -1.0"


def test_unknown_parameters_are_answered_by_a_statustext_only() -> None:
    s, c = sim(), Client()
    out = c.parse(s.receive(param_set(c, "NO_SUCH_PARAM", 1.0)))
    assert [m.get_type() for m in out] == ["STATUSTEXT"] and "NO_SUCH_PARAM" in out[0].text
