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
"""

from __future__ import annotations

import os
from typing import Any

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

__all__ = ["SIGNING_EPOCH_UNIX_S", "MavlinkCodec", "mavlink2", "signing_timestamp_now"]
ALWAYS_UNSIGNED_OK = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})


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
        if datagram:
            self.reset_parser()
            c.datagrams_in += 1
        c.bytes_in += len(data)
        sig = self._mav.signing
        badsig_before, reject_before = sig.badsig_count, sig.reject_count
        rejected_before = dict(self.streams.rejected)
        try:
            msgs = self._mav.parse_buffer(data) or []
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
        if datagram and self._mav.buf_len() > 0:
            c.truncated += 1  # the datagram ended inside a frame
        badsig = sig.badsig_count - badsig_before
        if badsig:
            rejected = self.streams.rejected
            for reason in REJECT_REASONS:
                setattr(c, reason, getattr(c, reason) + rejected[reason] - rejected_before.get(reason, 0))
        c.unsigned_rejected += max(sig.reject_count - reject_before - badsig, 0)
        c.received += len(out)
        return out

    def encode(self, msg: Any) -> bytes:
        """The (signed, when a key is set) frame of one message; ValueError naming the message if a
        field does not fit its type (counted in ``encode_errors``)."""
        sig = self._mav.signing
        if sig.sign_outgoing:
            lead = self._leader._mav.signing.timestamp if self._leader is not None else 0
            sig.timestamp = outgoing_timestamp(max(sig.timestamp, lead), signing_timestamp_now())
        try:
            buf = msg.pack(self._mav)
        except Exception as exc:
            self.counters.encode_errors += 1
            raise ValueError(f"cannot encode {msg.get_type()}: {exc}") from None
        self._mav.seq = (self._mav.seq + 1) % 256
        self.counters.sent += 1
        self.counters.bytes_out += len(buf)
        return bytes(buf)
