"""The vehicle's codec (the companion's own): hostile bytes are counted and dropped; signing (no sockets).

The URL grammar both ends share is tested in tests/companion/mavlink/test_url.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.codec import MavlinkCodec
from companion.mavlink.signing import load_signing_key, signing_timestamp_now
from companion.mavlink.values import LinkCounters
from tests.sitl_stub.helpers import Client, acks, sim

KEY = bytes(range(32))


def arm_frame(client: Client) -> bytes:
    return client.command(400, 1)


def test_garbage_truncated_and_corrupted_frames_are_counted_and_survived() -> None:
    s, c = sim(), Client()
    good = arm_frame(c)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    for datagram in (
        b"",
        b"\x00" * 50,
        b"hello world",
        good[:7],
        bytes(bad_crc),
        good[:-3],
        b"\xfd" + b"\xff" * 300,
    ):
        assert s.receive(datagram) == []
    cnt = s.codec.counters
    assert cnt.truncated >= 2 and cnt.bad_data >= 3 and not s.autopilot.armed
    assert acks(c, s.receive(good))[0].result == 0 and s.autopilot.armed  # still works afterwards


def test_two_frames_in_one_datagram_are_both_handled() -> None:
    s, c = sim(), Client()
    out = s.receive(c.command(31000) + c.command(31001))
    assert sorted(a.command for a in acks(c, out)) == [31000, 31001]


def test_a_valid_frame_of_an_unknown_message_id_is_counted() -> None:
    s, c = sim(), Client()
    frame = bytearray(c.command(31000))
    frame[7:10] = (0x99, 0x99, 0x00)  # message id 0x9999, not in the dialect (CRC no longer checked)
    s.receive(bytes(frame))
    assert s.codec.counters.unknown_message + s.codec.counters.bad_data == 1


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 60), st.integers(0, 255))
def test_fuzzed_datagrams_never_raise(noise: bytes, flip_at: int, flip: int) -> None:
    s, c = sim(), Client()
    frame = bytearray(
        c.pack(
            mavlink2.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 0, 1e30, -1e30, float("nan"), 0, 0, 0, 0, 0, 0, float("inf"), 0
            )
        )
    )
    frame[flip_at % len(frame)] ^= flip
    s.receive(noise)
    s.receive(bytes(frame))
    s.receive(noise + arm_frame(c))
    s.step()
    assert s.codec.counters.datagrams_in == 3


def test_signing_rejects_unsigned_and_wrongly_signed_and_accepts_signed() -> None:
    s = sim()
    s.codec = MavlinkCodec(1, 1, LinkCounters(), KEY)
    assert s.receive(arm_frame(Client())) == [] and not s.autopilot.armed
    assert s.codec.counters.unsigned_rejected == 1
    now = s.codec._mav.signing.timestamp  # a current timestamp, so only the key can be wrong
    wrong = Client(signing_key=bytes(32))
    wrong.mav.signing.timestamp = now
    assert s.receive(arm_frame(wrong)) == [] and not s.autopilot.armed
    assert s.codec.counters.bad_signature == 1
    signed = Client(signing_key=KEY, system_id=254)
    signed.mav.signing.timestamp = now
    out = s.receive(arm_frame(signed))
    assert s.autopilot.armed and out[0][2] & mavlink2.MAVLINK_IFLAG_SIGNED  # the reply is signed too
    replay = s.receive(arm_frame(Client(signing_key=KEY)))  # an old timestamp: replay protection
    assert replay == [] and s.codec.counters.bad_signature == 1 and s.codec.counters.stale_stream == 1


def test_radio_status_may_come_unsigned() -> None:
    s = sim()
    s.codec = MavlinkCodec(1, 1, LinkCounters(), KEY)
    c = Client()
    s.receive(c.pack(mavlink2.MAVLink_radio_status_message(200, 190, 50, 20, 10, 0, 0)))
    assert s.codec.counters.received == 1 and s.codec.counters.unsigned_rejected == 0


def test_signing_key_files(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexed = tmp_path / "hex.key"
    hexed.write_text(KEY.hex() + "\n")
    assert load_signing_key(raw) == KEY == load_signing_key(hexed)
    short = tmp_path / "short.key"
    short.write_text("abc")
    with pytest.raises(ValueError, match=r"short\.key.*32 raw bytes or 64 hex"):
        load_signing_key(short)
    with pytest.raises(ValueError, match=r"missing\.key: cannot read"):
        load_signing_key(tmp_path / "missing.key")
    with pytest.raises(ValueError, match="32 bytes"):
        MavlinkCodec(1, 1, LinkCounters(), b"short")


def test_encode_errors_are_counted_and_the_simulation_sends_nothing_for_them() -> None:
    s = sim()
    bad = mavlink2.MAVLink_heartbeat_message(2, 12, 999, 0, 3, 3)  # base_mode > uint8
    with pytest.raises(ValueError, match="cannot encode HEARTBEAT"):
        s.codec.encode(bad)
    out: list[bytes] = []
    s._encode_into(bad, out)
    assert out == [] and s.codec.counters.encode_errors == 2


def test_the_vehicle_signs_with_the_wall_clock_like_the_companion() -> None:
    s = sim()
    s.codec = MavlinkCodec(1, 1, LinkCounters(), KEY)
    s.codec._mav.signing.timestamp -= 360_000_000  # as if an hour of sending had let it fall behind
    before = signing_timestamp_now()
    frame = s.codec.encode(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
    assert int.from_bytes(frame[-12:-6], "little") >= before  # current, not an hour behind
