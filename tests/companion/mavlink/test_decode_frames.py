"""The codec's datagram fast path (pymavlink's decode per whole frame) gives what its byte parser gives."""

from __future__ import annotations

from typing import Any

import pytest

import companion.mavlink.codec as codec_mod
from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.signing import signing_timestamp_now
from companion.mavlink.values import LinkCounters

KEY = bytes(range(9, 41))


def _sender(key: bytes | None, system_id: int = 1) -> MavlinkCodec:
    return MavlinkCodec(system_id, 1, LinkCounters(), key)


def _datagrams(key: bytes | None) -> list[bytes]:
    vehicle, other = _sender(key), _sender(key, 2)
    hb = vehicle.encode(mavlink2.MAVLink_heartbeat_message(2, 12, 128, 6 << 16, 4, 3))
    att = vehicle.encode(mavlink2.MAVLink_attitude_message(7, 0.1, 0.2, 0.3, 0, 0, 0))
    text = vehicle.encode(mavlink2.MAVLink_statustext_message(6, b"hello", 0, 0))
    foreign = _sender(bytes(32) if key else None, 3).encode(mavlink2.MAVLink_system_time_message(5, 6))
    unsigned = _sender(None, 4).encode(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    radio = _sender(None, 5).encode(mavlink2.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7))
    bad_crc = bytearray(att)
    bad_crc[12] ^= 0xFF
    unknown = bytearray(other.encode(mavlink2.MAVLink_system_time_message(5, 6)))
    unknown[7:10] = (60_000).to_bytes(3, "little")
    v1 = mavlink2.MAVLink(None, srcSystem=6, srcComponent=1)
    mav1 = bytes(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(v1, force_mavlink1=True))
    bad_flags = bytearray(text)
    bad_flags[2] |= 0x04
    return [
        hb, hb + att + text, att + hb, foreign, hb + foreign + att, unsigned, radio + hb,
        bytes(bad_crc), hb + bytes(bad_crc) + text, bytes(unknown), hb + bytes(unknown),
        mav1, hb + mav1, bytes(bad_flags), hb + bytes(bad_flags), hb[:-3], hb + att[:5],
        b"", b"\xfd", b"junk" + hb, hb + b"\x00\x00",
        other.encode(mavlink2.MAVLink_heartbeat_message(1, 2, 0, 0, 4, 3)),
        hb,  # the same signed frame again: a replay
    ]


def _view(msgs: list[Any]) -> list[tuple[Any, ...]]:
    return [(m.get_type(), bytes(m.get_msgbuf()), m.get_seq(), m.get_srcSystem(), m.get_signed(),
             m.to_dict()) for m in msgs]


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_the_fast_path_decodes_and_counts_as_the_byte_parser(key: bytes | None,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    fast, slow = MavlinkCodec(255, 190, LinkCounters(), key), MavlinkCodec(255, 190, LinkCounters(), key)
    for c in (fast, slow):
        c._mav.signing.timestamp = signing_timestamp_now()
    used = 0
    for data in _datagrams(key):
        used += codec_mod._whole_frames(data) is not None
        got = fast.decode(data)
        with monkeypatch.context() as m:
            m.setattr(codec_mod, "_whole_frames", lambda _data: None)
            expected = slow.decode(data)
        assert _view(got) == _view(expected), data
        assert fast.counters.as_dict() == slow.counters.as_dict(), data
        assert (fast._mav.total_packets_received, fast._mav.total_receive_errors) == (
            slow._mav.total_packets_received, slow._mav.total_receive_errors)
    assert used >= 10 and fast.counters.received >= 5
    assert (fast.counters.bad_data and fast.counters.truncated and fast.counters.unknown_message)
    if key is not None:
        assert fast.counters.bad_signature and fast.counters.replayed and fast.counters.unsigned_rejected
