"""pack_frame gives the bytes of pymavlink's own pack for every message of the dialect, signed or not."""

from __future__ import annotations

import random
import re
import struct
from typing import Any

import pytest

import sitl_stub.extra_messages  # noqa: F401  (registers PROTOCOL_VERSION, a class of our own)
from companion.mavlink.codec import MavlinkCodec, mavlink2, pack_frame
from companion.mavlink.values import LinkCounters

KEY = bytes(range(40, 72))
_INTS = {"B": 8, "H": 16, "I": 32, "Q": 64}


def _value(code: str, rng: random.Random) -> Any:
    """A random value of one struct item, zero half the time (trailing zeros are stripped)."""
    if rng.random() < 0.5:
        return 0.0 if code in "fd" else 0
    if code == "f":
        return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e6, 1e6)))[0]
    if code == "d":
        return rng.random()
    bits = _INTS[code.upper()]
    return rng.randrange(2**bits) if code.isupper() else rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))


def _random_message(cls: Any, rng: random.Random) -> Any:
    """An instance with random fields, built through its generated __init__ (declared order)."""
    codes = iter(re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format.lstrip("<")))
    by_name: dict[str, Any] = {}
    for name in cls.ordered_fieldnames:
        count, code = next(codes)
        n = int(count or 1)
        if code == "s":
            by_name[name] = bytes(rng.randrange(32, 127) for _ in range(rng.randrange(n + 1)))
        elif n > 1 or cls.array_lengths[cls.ordered_fieldnames.index(name)]:
            by_name[name] = [_value(code, rng) for _ in range(n)]
        else:
            by_name[name] = _value(code, rng)
    return cls(*(by_name[name] for name in cls.fieldnames))


def _pair(signed: bool) -> tuple[Any, Any]:
    mavs = []
    for _ in range(2):
        mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=191)
        if signed:
            mav.signing.secret_key = KEY
            mav.signing.sign_outgoing = True
            mav.signing.link_id = 3
            mav.signing.timestamp = 0x1234_5678_9A
        mavs.append(mav)
    return mavs[0], mavs[1]


@pytest.mark.parametrize("signed", [False, True])
def test_every_message_packs_to_pymavlinks_bytes(signed: bool) -> None:
    rng = random.Random(23)
    ours, theirs = _pair(signed)
    classes = sorted(mavlink2.mavlink_map.values(), key=lambda c: c.id)
    assert len(classes) > 300
    for cls in classes:
        for _ in range(4):
            msg = _random_message(cls, rng)
            expected = bytes(msg.pack(theirs))
            assert pack_frame(ours, msg) == expected, cls.msgname
            assert ours.signing.timestamp == theirs.signing.timestamp
            ours.seq = theirs.seq = (theirs.seq + 37) % 256


def test_an_all_zero_payload_keeps_one_byte_and_bad_fields_raise_as_pymavlinks() -> None:
    ours, theirs = _pair(False)
    msg = mavlink2.MAVLink_local_position_ned_message(0, 0, 0, 0, 0, 0, 0)
    assert pack_frame(ours, msg) == bytes(msg.pack(theirs)) and pack_frame(ours, msg)[1] == 1
    bad = mavlink2.MAVLink_heartbeat_message(300, 0, 0, 0, 0, 3)
    with pytest.raises(struct.error):
        pack_frame(ours, bad)
    with pytest.raises(struct.error):
        bad.pack(theirs)


def test_the_codec_frames_decode_back_signed_and_counts_a_bad_field() -> None:
    sender = MavlinkCodec(1, 1, LinkCounters(), KEY)
    receiver = MavlinkCodec(255, 190, LinkCounters(), KEY)
    frames = [sender.encode(mavlink2.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0, 0, 0)) for i in range(5)]
    got = receiver.decode(b"".join(frames))
    assert [m.time_boot_ms for m in got] == list(range(5)) and [m.get_seq() for m in got] == list(range(5))
    assert receiver.counters.bad_signature == 0 and receiver.counters.received == 5
    with pytest.raises(ValueError, match="HEARTBEAT"):
        sender.encode(mavlink2.MAVLink_heartbeat_message(300, 0, 0, 0, 0, 3))
    assert sender.counters.encode_errors == 1 and sender.counters.sent == 5
