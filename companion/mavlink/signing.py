"""MAVLink helpers shared by the companion's link and the SITL stub: signing key files, the signature
check with MAVLink 2 signing's replay rules, and the parser reset both codecs need.

Signature check (:class:`SigningStreams`, pure; :func:`install_signature_check` puts it into a
pymavlink parser in place of pymavlink's own ``check_signature``). A signed frame ends with
``link_id`` (1 byte), ``timestamp`` (6 bytes, 10 us units since 2015-01-01) and the first 6 bytes
of ``sha256(key + frame[:-6])``. In order, a frame is rejected when:

1. the signature is wrong (``bad_signature``; compared in constant time);
2. it claims our own system and component (``reflected``: our own frames sent back to us);
3. its stream (system id, component id, link id) was seen before and the timestamp does not
   increase (``replayed``);
4. its stream is new and its timestamp is more than one minute (``NEW_STREAM_WINDOW``) behind
   the local timestamp -- the later of our own clock and the newest timestamp accepted on any
   stream (``stale_stream``: a replay opening a stream it has never been on).

Only an accepted frame changes the state (a forged frame cannot move a stream's timestamp;
pymavlink 2.4 records it before checking the signature, so one forged frame with a huge
timestamp would lock the real sender out).
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01T00:00:00Z
NEW_STREAM_WINDOW = 60 * 100_000  # one minute in signing timestamp units (10 us)
SIGNATURE_BLOCK_LEN = 13  # link id, 6-byte timestamp, 6-byte signature
REJECT_REASONS = ("bad_signature", "reflected", "replayed", "stale_stream")


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte secret in a key file: 32 raw bytes, or 64 hex digits (surrounding whitespace ignored).

    Raises ValueError naming the file and what is wrong with it.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"signing key file {p}: cannot read it ({exc.strerror or exc})") from None
    if len(data) == 32:
        return data
    text = data.decode("ascii", errors="replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise ValueError(f"signing key file {p}: expected 32 raw bytes or 64 hex digits, got {len(data)} bytes")


def signing_timestamp(unix_s: float) -> int:
    """The MAVLink signing timestamp of a UNIX time (10 us units since 2015-01-01; 0 before)."""
    return int((max(unix_s, SIGNING_EPOCH_UNIX_S) - SIGNING_EPOCH_UNIX_S) * 100_000)


def signing_timestamp_now() -> int:
    """The MAVLink signing timestamp of the current wall time."""
    return signing_timestamp(time.time())


def outgoing_timestamp(last: int, now: int) -> int:
    """The signing timestamp of our next outgoing frame: the wall clock ``now``, never below ``last``.

    The one policy of both ends (the companion and the SITL stub share the codec that calls it).
    pymavlink alone only counts up by one per frame from its start value, which falls behind real
    time on a long-running link and gets it refused by a vehicle that restarted (its new streams
    judge us against its own clock); following the wall clock keeps our timestamps increasing
    across our own restarts and current after the vehicle's. ``last`` is what pymavlink would use
    next (our previous timestamp + 1, or the newest timestamp accepted from the other end), so
    timestamps never repeat even when the wall clock steps back.
    """
    return max(last, now)


def signature_of(key: bytes, frame_without_signature: bytes | bytearray) -> bytes:
    """The 6-byte MAVLink 2 signature of a frame up to and including its timestamp."""
    h = hashlib.sha256()
    h.update(key)
    h.update(frame_without_signature)
    return h.digest()[:6]


class SigningStreams:
    """The per-stream timestamps of one receiver and its rejections by reason (see the module docstring).

    Args:
        own_ids: (system id, component id) pairs this receiver signs as itself.
    """

    def __init__(self, own_ids: frozenset[tuple[int, int]] | set[tuple[int, int]] = frozenset()) -> None:
        self.own_ids = frozenset(own_ids)
        self.streams: dict[tuple[int, int, int], int] = {}
        self.newest = 0
        self.rejected: collections.Counter[str] = collections.Counter()
        self.accepted = 0

    def judge(self, system_id: int, component_id: int, link_id: int, timestamp: int,
              local_now: int) -> str | None:
        """Why a correctly signed frame must be refused (a ``REJECT_REASONS`` entry), or None to accept.

        local_now: our own clock as a signing timestamp. Changes nothing.
        """
        if (system_id, component_id) in self.own_ids:
            return "reflected"
        last = self.streams.get((system_id, component_id, link_id))
        if last is not None:
            return "replayed" if timestamp <= last else None
        if timestamp + NEW_STREAM_WINDOW < max(local_now, self.newest):
            return "stale_stream"
        return None

    def accept(self, system_id: int, component_id: int, link_id: int, timestamp: int) -> None:
        """Record an accepted frame: its stream's timestamp and the newest one seen."""
        self.streams[(system_id, component_id, link_id)] = timestamp
        self.newest = max(self.newest, timestamp)
        self.accepted += 1

    def check(self, key: bytes, frame: bytes | bytearray, system_id: int, component_id: int,
              local_now: int) -> str | None:
        """Check one whole signed frame (its last 13 bytes the signature block); None when accepted
        (and recorded), else the reason (counted in ``rejected``)."""
        reason: str | None
        if len(frame) <= SIGNATURE_BLOCK_LEN or not hmac.compare_digest(
                signature_of(key, frame[:-6]), bytes(frame[-6:])):
            reason = "bad_signature"
        else:
            link_id = frame[-13]
            timestamp = int.from_bytes(frame[-12:-6], "little")
            reason = self.judge(system_id, component_id, link_id, timestamp, local_now)
            if reason is None:
                self.accept(system_id, component_id, link_id, timestamp)
        if reason is not None:
            self.rejected[reason] += 1
        return reason


def install_signature_check(mav: Any, streams: SigningStreams,
                            clock: Callable[[], int] = signing_timestamp_now) -> None:
    """Make a pymavlink ``MAVLink`` parser (with ``signing.secret_key`` set) check signatures with
    streams' rules instead of its own. clock: our signing timestamp now."""

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        sig = mav.signing
        local_now = max(clock(), int(sig.timestamp))
        if streams.check(sig.secret_key, msgbuf, src_system, src_component, local_now) is not None:
            return False
        sig.timestamp = max(int(sig.timestamp), streams.newest)  # we send with the newest time seen
        return True

    mav.check_signature = check_signature


def reset_parser(mav: Any) -> None:
    """Drop any partial frame held by a pymavlink ``MAVLink`` parser (start of a new datagram,
    or a reopened stream). Touches pymavlink's private parser state, hence one place for it."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
