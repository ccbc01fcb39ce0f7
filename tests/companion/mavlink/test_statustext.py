"""STATUSTEXT reassembly: whole texts from MAVLink 2 chunks (pure, time passed in; no sockets).

The last test checks the round trip with the SITL stub's own chunker and pymavlink's encoding.
"""

from __future__ import annotations

import itertools

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.statustext import MISSING_MARK, StatusText, StatusTextAssembler
from sitl_stub.protocol import statustext_messages

VEHICLE = (1, 1)


def chunks_of(data: bytes) -> list[bytes]:
    return [data[i:i + 50] for i in range(0, len(data), 50)]


def feed_all(asm: StatusTextAssembler, pieces: list[tuple[int, int, bytes]], now_s: float = 0.0,
             source: tuple[int, int] = VEHICLE, severity: int = 4) -> list[StatusText]:
    out: list[StatusText] = []
    for text_id, seq, data in pieces:
        out += asm.feed(*source, severity, data, text_id, seq, now_s)
    return out


def test_an_unchunked_text_is_whole_at_once() -> None:
    asm = StatusTextAssembler()
    assert asm.feed(1, 1, 6, b"Takeoff detected", 0, 0, 0.0) == [StatusText(6, "Takeoff detected", 1, 1)]
    assert asm.feed(1, 1, 6, b"x" * 50, 0, 0, 0.0)[0].text == "x" * 50  # id 0: one message, even when full
    assert asm.pending == 0


def test_chunks_in_order_make_one_text_when_the_short_chunk_arrives() -> None:
    text = b"PreArm: " + b"a" * 60 + b" compass not calibrated"
    asm = StatusTextAssembler()
    parts = chunks_of(text)
    assert feed_all(asm, [(7, k, c) for k, c in enumerate(parts[:-1])]) == []
    assert asm.pending == 1
    (whole,) = asm.feed(1, 1, 4, parts[-1], 7, len(parts) - 1, 0.1)
    assert whole == StatusText(4, text.decode(), 1, 1, chunks=len(parts)) and whole.complete
    assert asm.pending == 0


def test_chunks_out_of_order_wait_for_the_missing_one() -> None:
    text = bytes(range(65, 91)) * 5  # 130 bytes: chunks of 50, 50, 30
    parts = chunks_of(text)
    asm = StatusTextAssembler()
    assert feed_all(asm, [(3, 2, parts[2]), (3, 0, parts[0])]) == []  # the end is known, chunk 1 is not
    (whole,) = asm.feed(1, 1, 4, parts[1], 3, 1, 0.0)
    assert whole.text == text.decode() and whole.chunks == 3


def test_a_missing_chunk_is_marked_and_counted_when_the_text_times_out() -> None:
    parts = chunks_of(b"A" * 50 + b"B" * 50 + b"C" * 20)
    asm = StatusTextAssembler(timeout_s=1.0)
    assert feed_all(asm, [(5, 0, parts[0]), (5, 2, parts[2])], now_s=10.0) == []
    assert asm.expire(10.9) == []
    (cut,) = asm.expire(11.0)
    assert cut.text == "A" * 50 + MISSING_MARK + "C" * 20 and cut.missing_chunks == 1 and not cut.complete
    assert asm.pending == 0 and asm.expire(20.0) == []


def test_a_text_that_fills_its_last_chunk_without_a_terminator_comes_out_on_timeout() -> None:
    text = b"x" * 50 + b"y" * 50  # a sender that adds no empty chunk after a full one
    asm = StatusTextAssembler(timeout_s=0.5)
    assert feed_all(asm, [(9, k, c) for k, c in enumerate(chunks_of(text))], now_s=3.0) == []
    (whole,) = asm.expire(3.5)
    assert whole.text == text.decode() and whole.complete and whole.chunks == 2


def test_the_timeout_runs_from_the_latest_chunk() -> None:
    asm = StatusTextAssembler(timeout_s=1.0)
    assert asm.feed(1, 1, 4, b"a" * 50, 4, 0, 0.0) == []
    assert asm.feed(1, 1, 4, b"b" * 50, 4, 1, 0.8) == []
    assert asm.expire(1.5) == []  # 0.7 s since the last chunk: still waiting
    assert asm.expire(1.8)[0].text == "a" * 50 + "b" * 50


def test_interleaved_ids_and_senders_stay_apart() -> None:
    first, second = b"first " * 12, b"second " * 9  # 72 and 63 bytes
    a, b = chunks_of(first), chunks_of(second)
    asm = StatusTextAssembler()
    out = []
    for (ka, ca), (kb, cb) in zip(enumerate(a), enumerate(b), strict=True):
        out += asm.feed(1, 1, 4, ca, 11, ka, 0.0)
        out += asm.feed(1, 1, 6, cb, 12, kb, 0.0)
        out += asm.feed(1, 191, 2, cb, 11, kb, 0.0)  # same id, another component: another text
    assert [(t.text, t.severity, t.component_id) for t in out] == [
        (first.decode(), 4, 1), (second.decode(), 6, 1), (second.decode(), 2, 191)]


def test_repeated_chunks_change_nothing_and_utf8_split_across_chunks_survives() -> None:
    text = ("é" * 30).encode()  # 60 bytes: the 25th "é" is cut between chunk 0 and chunk 1
    parts = chunks_of(text)
    asm = StatusTextAssembler()
    assert feed_all(asm, [(2, 0, parts[0]), (2, 0, b"z" * 50)]) == []
    (whole,) = asm.feed(1, 1, 4, parts[1], 2, 1, 0.0)
    assert whole.text == "é" * 30


def test_too_many_waiting_texts_release_the_oldest_as_it_stands() -> None:
    asm = StatusTextAssembler(timeout_s=5.0, max_pending=2)
    assert asm.feed(1, 1, 4, b"a" * 50, 1, 0, 0.0) == []
    assert asm.feed(1, 1, 4, b"b" * 50, 2, 0, 1.0) == []
    (released,) = asm.feed(1, 1, 4, b"c" * 50, 3, 0, 2.0)
    assert released.text == "a" * 50 and asm.pending == 2


@pytest.mark.parametrize("bad", [{"timeout_s": 0.0}, {"max_pending": 0}])
def test_bad_settings_are_errors_naming_them(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        StatusTextAssembler(**bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("length", [10, 50, 51, 99, 100, 150, 333])
def test_the_stubs_chunks_through_pymavlink_come_back_whole(length: int) -> None:
    text = "".join(itertools.islice(itertools.cycle("0123456789abcdef"), length))
    sender = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    receiver = mavlink2.MAVLink(None)
    asm = StatusTextAssembler()
    out = []
    for msg in reversed(statustext_messages(4, text, 42)):  # out of order, for good measure
        (decoded,) = receiver.parse_buffer(msg.pack(sender))
        out += asm.feed_message(decoded, 0.0)
    assert [t.text for t in out] == [text] and asm.pending == 0
