"""MAVLink 2 encode/decode for one link, with optional signing, over bytes in memory (no I/O).

The one codec of both ends: the companion's link (:mod:`companion.mavlink.link_io`) and the
SITL stub's vehicle (``sitl_stub.simulation``). pymavlink's generated ``ardupilotmega``
dialect (a superset of ``common``, so it speaks to PX4 and ArduPilot alike) does the framing,
CRC and signatures; :class:`MavlinkCodec` adds what a link needs around it:

* datagram mode (UDP): each datagram is parsed on its own, so a truncated or corrupt
  datagram never disturbs the next one; stream mode (TCP, serial): bytes accumulate and
  frames are cut out as they complete;
* every rejected input is counted in exactly one counter of
  :class:`~companion.mavlink.values.LinkCounters` and dropped, nothing raises: ``bad_data``
  (garbage, bad CRC, bad length), ``truncated`` (a datagram that ends inside a frame),
  ``unknown_message`` (a valid frame of a message this dialect does not know), and the
  signing rejections below;
* signing (MAVLink 2, 32-byte key): outgoing frames carry the timestamp of
  :func:`companion.mavlink.signing.outgoing_timestamp` (the wall clock, never going back);
  incoming frames must carry a valid signature unless ``accept_unsigned`` (RADIO_STATUS,
  which radios inject unsigned, is always let through, as ArduPilot does), and pass MAVLink 2
  signing's replay rules (:class:`companion.mavlink.signing.SigningStreams`): rejections
  counted by reason (``bad_signature``, ``replayed``, ``stale_stream``, ``reflected``,
  ``unsigned_rejected``).

Outgoing frames are packed by :func:`pack_frame`: the bytes of pymavlink's ``msg.pack(mav)``
(the payload from the message class's own ``unpacker`` in wire order, trailing zeros stripped,
header, CRC with the class's CRC extra, signature) without the intermediate header and buffer
objects pymavlink builds per frame, a third of its cost; the SITL stub packs ~100 telemetry
frames per vehicle second. A datagram of nothing but whole MAVLink 2 frames (the usual one) is
cut at the frame lengths and each frame handed to pymavlink's own ``decode``, as its byte parser
would hand it, without that parser's per-datagram buffer work; anything else (garbage, MAVLink 1,
a truncated frame) goes through the byte parser.
"""

from __future__ import annotations

import hashlib
import operator
import os
import struct
from collections.abc import Callable
from typing import Any, NamedTuple

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.signing import (
    REJECT_REASONS,
    SIGNING_EPOCH_UNIX_S,
    SigningStreams,
    install_signature_check,
    outgoing_timestamp,
    signing_timestamp_now,
)
from companion.mavlink.signing import reset_parser as reset_mavlink_parser
from companion.mavlink.values import LinkCounters

__all__ = ["SIGNING_EPOCH_UNIX_S", "MavlinkCodec", "mavlink2", "pack_frame", "signing_timestamp_now"]
ALWAYS_UNSIGNED_OK = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})

_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id & 0xFFFF, id >> 16
_SIGNATURE_HEAD = struct.Struct("<BQ")  # link id, 48-bit timestamp (the first 7 bytes of this)
_MCRF4XX = getattr(mavlink2, "mcrf4xx", None)  # pymavlink's CRC: fastcrc's when installed


def _crc16(data: bytes) -> int:
    """X.25 CRC (CRC-16/MCRF4XX) of data, as pymavlink's x25crc computes it."""
    if _MCRF4XX is not None:
        return int(_MCRF4XX(data, 0xFFFF))
    return int(mavlink2.x25crc(data).crc)


class _Layout(NamedTuple):
    """How a message class goes on the wire, from pymavlink's generated class tables."""

    values: Callable[[Any], tuple[Any, ...]]  # a message's payload values in wire order, arrays flat
    unpacker: struct.Struct
    id_low: int  # msg id & 0xFFFF
    id_high: int  # msg id >> 16
    crc_extra: bytes


def _layout(cls: type) -> _Layout:
    """The layout of a pymavlink message class: its fields in wire order (``ordered_fieldnames``),
    char arrays as the raw bytes pymavlink keeps (``_NAME_raw``), numeric arrays flattened to
    ``array_lengths`` items."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))  # type: ignore[attr-defined]
    attrs: list[tuple[str, int]] = []  # (attribute, items to flatten, 0 = a scalar or a char array)
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):  # type: ignore[attr-defined]
        char_array = types[name] == "char" and n > 0
        attrs.append((f"_{name}_raw" if char_array else name, 0 if char_array else n))
    if not any(n for _, n in attrs):
        get = operator.attrgetter(*(a for a, _ in attrs))
        values = get if len(attrs) > 1 else lambda msg: (get(msg),)
    else:
        def values(msg: Any) -> tuple[Any, ...]:
            out: list[Any] = []
            for attr, n in attrs:
                v = getattr(msg, attr)
                if n:
                    out.extend(v[:n])
                else:
                    out.append(v)
            return tuple(out)
    msg_id = int(cls.id)  # type: ignore[attr-defined]
    return _Layout(values, cls.unpacker, msg_id & 0xFFFF, msg_id >> 16,  # type: ignore[attr-defined]
                   bytes([cls.crc_extra]))  # type: ignore[attr-defined]


_LAYOUTS: dict[type, _Layout] = {}


def _whole_frames(data: bytes) -> list[bytearray] | None:
    """A datagram cut into its frames when it is nothing but whole MAVLink 2 frames (marker, known
    incompat flags, lengths that end exactly at its end), else None: pymavlink's byte parser then
    reads it (garbage, MAVLink 1, truncation). Cut where that parser cuts them: 10-byte header,
    payload, CRC, the 13-byte signature block when the signed flag is set."""
    frames: list[bytearray] = []
    i, n = 0, len(data)
    while i < n:
        if n - i < 12 or data[i] != 0xFD or data[i + 2] & ~1:
            return None
        end = i + 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        if end > n:
            return None
        frames.append(bytearray(data[i:end]))
        i = end
    return frames or None


def pack_frame(mav: Any, msg: Any) -> bytes:
    """The MAVLink 2 frame of msg from mav's ids, sequence number and signing state: the bytes
    ``msg.pack(mav)`` gives, signed when ``mav.signing.sign_outgoing`` (the signing timestamp then
    steps by one, as pymavlink's). Raises what pymavlink's pack raises for a field that does not fit
    its type (struct.error, or an IndexError for a short array). mav.seq is left to the caller."""
    layout = _LAYOUTS.get(type(msg))
    if layout is None:
        layout = _LAYOUTS[type(msg)] = _layout(type(msg))
    payload = layout.unpacker.pack(*layout.values(msg))
    body = payload.rstrip(b"\0") or payload[:1]  # MAVLink 2 strips trailing zeros, keeps one byte
    sig = mav.signing
    signed = bool(sig.sign_outgoing)
    frame = _HEADER.pack(0xFD, len(body), 1 if signed else 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                         layout.id_low, layout.id_high) + body
    frame += _crc16(frame[1:] + layout.crc_extra).to_bytes(2, "little")
    if signed:
        frame += _SIGNATURE_HEAD.pack(sig.link_id, sig.timestamp)[:7]
        frame += hashlib.sha256(sig.secret_key + frame).digest()[:6]
        sig.timestamp += 1
    return frame


class MavlinkCodec:
    """Encoder/decoder of one link (see the module docstring).

    Args:
        source_system / source_component: our MAVLink ids (1..255 / 0..255).
        counters: where rejections and traffic are counted (shared with the link).
        signing_key: 32-byte secret, or None for no signing.
        accept_unsigned: with a key, still accept unsigned incoming frames.
        link_id: the signing link id of outgoing frames (0..255).
    """

    def __init__(self, source_system: int, source_component: int, counters: LinkCounters,
                 signing_key: bytes | None = None, accept_unsigned: bool = False, link_id: int = 0) -> None:
        if not (1 <= source_system <= 255):
            raise ValueError(f"source_system must be 1..255, got {source_system!r}")
        if not (0 <= source_component <= 255):
            raise ValueError(f"source_component must be 0..255, got {source_component!r}")
        if not (0 <= link_id <= 255):
            raise ValueError(f"signing link_id must be 0..255, got {link_id!r}")
        self.counters = counters
        self.accept_unsigned = accept_unsigned
        self._mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._mav.robust_parsing = True
        self.streams = SigningStreams({(source_system, source_component)})
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError(f"signing key must be 32 bytes, got {len(signing_key)}")
            sig = self._mav.signing
            sig.secret_key = bytes(signing_key)
            sig.sign_outgoing = True
            sig.link_id = link_id
            sig.timestamp = signing_timestamp_now()
            sig.allow_unsigned_callback = self._allow_unsigned
            install_signature_check(self._mav, self.streams)
        self._leader: MavlinkCodec | None = None

    def sibling(self, link_id: int) -> MavlinkCodec:
        """An encoder of our ids and key on another signing link id, i.e. its own signing stream (for
        frames put on the wire by another process: their timestamps then stay monotonic on their
        stream whatever this codec sends meanwhile); its timestamps never fall behind this codec's."""
        sig = self._mav.signing
        key = bytes(sig.secret_key) if sig.sign_outgoing else None
        twin = MavlinkCodec(self._mav.srcSystem, self._mav.srcComponent, self.counters, key,
                            self.accept_unsigned, link_id)
        twin._leader = self
        return twin

    @property
    def signing(self) -> bool:
        """Whether a signing key is set."""
        return self._mav.signing.secret_key is not None

    @property
    def source_system(self) -> int:
        return int(self._mav.srcSystem)

    def _allow_unsigned(self, _mav: Any, msg_id: int) -> bool:
        return self.accept_unsigned or msg_id in ALWAYS_UNSIGNED_OK

    def reset_parser(self) -> None:
        """Drop any partial frame (start of a new datagram, or a reopened stream)."""
        reset_mavlink_parser(self._mav)

    def decode(self, data: bytes, datagram: bool = True) -> list[Any]:
        """The messages in data (one UDP datagram, or the next chunk of a stream); rejects counted."""
        c = self.counters
        c.bytes_in += len(data)
        mav = self._mav
        sig = mav.signing
        badsig_before, reject_before = sig.badsig_count, sig.reject_count
        rejected_before = dict(self.streams.rejected) if sig.secret_key is not None else {}
        frames = _whole_frames(data) if datagram else None
        try:
            if frames is not None:  # the usual datagram: pymavlink's decode of each frame, no byte parser
                c.datagrams_in += 1
                msgs = [self._decode_frame(f) for f in frames]
                mav.total_bytes_received += len(data)
                mav.total_packets_received += len(msgs)
            else:
                if datagram:
                    self.reset_parser()
                    c.datagrams_in += 1
                msgs = mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises more than MAVError on hostile bytes
            msgs = []
            c.bad_data += 1
            self.reset_parser()
        out = []
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                if "signature" not in str(getattr(m, "reason", "")).lower():
                    c.bad_data += 1
            elif kind.startswith("UNKNOWN_"):
                c.unknown_message += 1  # a valid frame of a message this dialect does not know
            else:
                out.append(m)
        if datagram and frames is None and mav.buf_len() > 0:
            c.truncated += 1  # the datagram ended inside a frame
        badsig = sig.badsig_count - badsig_before
        if badsig:
            rejected = self.streams.rejected
            for reason in REJECT_REASONS:
                setattr(c, reason, getattr(c, reason) + rejected[reason] - rejected_before.get(reason, 0))
        c.unsigned_rejected += max(sig.reject_count - reject_before - badsig, 0)
        c.received += len(out)
        return out

    def _decode_frame(self, frame: bytearray) -> Any:
        """One whole frame as pymavlink's robust parser hands it on: the message, or BAD_DATA."""
        try:
            return self._mav.decode(frame)
        except mavlink2.MAVError as reason:
            self._mav.total_receive_errors += 1
            return mavlink2.MAVLink_bad_data(frame, reason.message)

    def encode(self, msg: Any) -> bytes:
        """The (signed, when a key is set) frame of one message; ValueError naming the message if a
        field does not fit its type (counted in ``encode_errors``)."""
        sig = self._mav.signing
        if sig.sign_outgoing:
            lead = self._leader._mav.signing.timestamp if self._leader is not None else 0
            sig.timestamp = outgoing_timestamp(max(sig.timestamp, lead), signing_timestamp_now())
        try:
            buf = pack_frame(self._mav, msg)
        except Exception as exc:
            self.counters.encode_errors += 1
            raise ValueError(f"cannot encode {msg.get_type()}: {exc}") from None
        self._mav.seq = (self._mav.seq + 1) % 256
        self.counters.sent += 1
        self.counters.bytes_out += len(buf)
        return buf
