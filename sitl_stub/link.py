"""The MAVLink 2 link: an in-memory codec (parse, sign, count) and a non-blocking UDP endpoint.

:class:`MavlinkCodec` is pure bytes in / messages out, testable over a byte buffer. Each UDP
datagram is parsed on its own: garbage, a bad CRC, a truncated frame or a bad signature is
counted and dropped, and never disturbs the next datagram. With a signing key, every
incoming message must carry a valid signature (the only exception is RADIO_STATUS, which
radios inject unsigned, as ArduPilot allows) and pass MAVLink 2 signing's replay rules
(:class:`companion.mavlink.signing.SigningStreams`, shared with the companion's link: a replayed or
reflected signed frame is counted by reason and dropped); outgoing messages are signed.

:class:`UdpLink` speaks pymavlink's connection strings: ``udpout:HOST:PORT`` sends to a
client listening there (replies come back to our ephemeral port), ``udpin:HOST:PORT`` binds
there and answers whoever spoke last.
"""

from __future__ import annotations

import dataclasses
import select
import socket
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.signing import (
    REJECT_REASONS,
    SigningStreams,
    install_signature_check,
    reset_parser,
    signing_timestamp_now,
)

ALLOWED_UNSIGNED = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})
MAX_DATAGRAM = 65_535


@dataclass
class LinkCounters:
    """What the link saw; every rejected input lands in exactly one counter."""

    datagrams_in: int = 0
    bytes_in: int = 0
    messages_in: int = 0
    bad_data: int = 0  # bad prefix / CRC / length / payload
    truncated: int = 0  # datagram ended inside a frame
    bad_signature: int = 0  # signed, but the signature is wrong
    replayed: int = 0  # correctly signed, timestamp not increasing on its stream
    stale_stream: int = 0  # correctly signed, a new stream more than a minute in the past
    reflected: int = 0  # correctly signed, claiming our own system and component
    unsigned_rejected: int = 0  # unsigned while signing is required
    unknown_message: int = 0  # valid frame of a message id this dialect does not know
    messages_out: int = 0
    bytes_out: int = 0
    encode_errors: int = 0
    send_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


class MavlinkCodec:
    """MAVLink 2 encode/decode for one link, with optional signing and input counters."""

    def __init__(
        self, system_id: int = 1, component_id: int = 1, signing_key: bytes | None = None, link_id: int = 0
    ) -> None:
        if not (1 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError(
                f"system_id must be 1..255 and component_id 0..255, got {system_id}, {component_id}"
            )
        self.counters = LinkCounters()
        self._rejections = 0
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True
        self.streams = SigningStreams({(system_id, component_id)})
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError(f"signing key must be 32 bytes, got {len(signing_key)}")
            sig = self._mav.signing
            sig.secret_key = signing_key
            sig.sign_outgoing = True
            sig.link_id = link_id
            sig.timestamp = signing_timestamp_now()
            sig.allow_unsigned_callback = self._allow_unsigned
            install_signature_check(self._mav, self.streams)

    @property
    def signing(self) -> bool:
        return self._mav.signing.secret_key is not None

    def _allow_unsigned(self, _mav: Any, msg_id: int) -> bool:
        allowed = msg_id in ALLOWED_UNSIGNED
        if not allowed:
            self._rejections += 1
        return allowed

    def _reset_parser(self) -> None:
        reset_parser(self._mav)

    def decode(self, datagram: bytes) -> list[Any]:
        """Messages in one datagram; everything rejected is counted, nothing raises."""
        c = self.counters
        c.datagrams_in += 1
        c.bytes_in += len(datagram)
        self._reset_parser()
        badsig_before = self._mav.signing.badsig_count
        rejections_before = self._rejections
        signing_before = dict(self.streams.rejected)
        try:
            msgs = self._mav.parse_buffer(datagram) or []
        except Exception:  # pymavlink raises more than MAVError on hostile bytes
            msgs = []
            c.bad_data += 1
        if self._mav.buf_len() > 0:
            c.truncated += 1
        out = []
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                if "signature" not in str(getattr(m, "reason", "")).lower():
                    c.bad_data += 1
            elif kind.startswith("UNKNOWN_"):
                c.unknown_message += 1
            else:
                out.append(m)
        badsig = self._mav.signing.badsig_count - badsig_before
        if badsig:
            for reason in REJECT_REASONS:
                delta = self.streams.rejected[reason] - signing_before.get(reason, 0)
                setattr(c, reason, getattr(c, reason) + delta)
        c.unsigned_rejected += max(self._rejections - rejections_before - badsig, 0)
        c.messages_in += len(out)
        return out

    def encode(self, msg: Any) -> bytes | None:
        """The frame of one message (None, counted, if a field does not fit its type)."""
        try:
            buf = msg.pack(self._mav)
        except Exception:
            self.counters.encode_errors += 1
            return None
        self._mav.seq = (self._mav.seq + 1) % 256
        self.counters.messages_out += 1
        self.counters.bytes_out += len(buf)
        return bytes(buf)


def parse_mavlink_url(url: str) -> tuple[str, str, int]:
    """('udpout' | 'udpin', host, port) of a connection string; ValueError naming it."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udpin"):
        raise ValueError(f"MAVLink connection {url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
    mode, host, port_s = parts
    if not host:
        raise ValueError(f"MAVLink connection {url!r}: empty host")
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"MAVLink connection {url!r}: port {port_s!r} is not an integer") from None
    if not (0 < port < 65536):
        raise ValueError(f"MAVLink connection {url!r}: port {port} is outside 1..65535")
    return mode, host, port


class UdpLink:
    """A non-blocking UDP socket for one MAVLink peer (see the module docstring)."""

    def __init__(self, url: str) -> None:
        self.mode, host, port = parse_mavlink_url(url)
        self.url = url
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.mode == "udpin":
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((host, port))
                self.peer: tuple[str, int] | None = None
            else:
                dest = socket.gethostbyname(host)
                # a loopback peer gets a loopback-only socket: nothing listens on other interfaces
                self.sock.bind(("127.0.0.1" if dest.startswith("127.") else "0.0.0.0", 0))
                self.peer = (dest, port)
        except OSError as exc:
            self.sock.close()
            raise ValueError(f"MAVLink connection {url!r}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        # readiness without an exception: receive() runs before every physics step, and an
        # empty socket's recvfrom raises (3 us) where poll(0) just answers (1 us)
        self._poll = select.poll()
        self._poll.register(self.sock, select.POLLIN)

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()
        return str(host), int(port)

    def receive(self, max_datagrams: int = 256) -> list[bytes]:
        """Datagrams waiting now (never blocks)."""
        if not self._poll.poll(0):
            return []
        out = []
        for _ in range(max_datagrams):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable surfaced on some systems
                continue
            if self.mode == "udpin":
                self.peer = (str(addr[0]), int(addr[1]))
            out.append(data)
        return out

    def send(self, data: bytes) -> bool:
        """Send one datagram to the peer; False if there is none yet or the send failed."""
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            return False
        return True

    def close(self) -> None:
        self.sock.close()
