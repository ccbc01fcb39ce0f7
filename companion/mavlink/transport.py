"""MAVLink connection URLs and the non-blocking transports behind them (UDP, TCP, serial).

URLs are written as pymavlink writes them (MAVSDK's ``scheme://`` spelling is accepted too):

=============================  ===========================================================
``udpin:HOST:PORT``            bind HOST:PORT and answer the vehicle that speaks to us
                               (PX4 SITL's offboard link: ``udpin:0.0.0.0:14540``)
``udpout:HOST:PORT``           send to HOST:PORT from an ephemeral port
``udpbcast:HOST:PORT``         broadcast to HOST:PORT until the vehicle answers, then unicast
``udp:HOST:PORT``              pymavlink's legacy spelling of ``udpin``
``tcp:HOST:PORT``              connect to a TCP server (ArduPilot SITL: ``tcp:127.0.0.1:5760``)
``/dev/ttyUSB0[,BAUD]``        a serial device (``serial:/dev/ttyUSB0:BAUD`` also); baud
                               115200 by default, as in pymavlink
=============================  ===========================================================

``udpin`` may leave HOST empty (``udpin::14540``, ``udpin://:14540``): it binds every
interface. This one grammar serves the companion (``companion run --connection``) and the
SITL stub (``python -m sitl_stub --mavlink``, which speaks the datagram kinds only).

:func:`parse_url` is pure and raises ``ValueError`` naming the URL and what is wrong, on one
line. Every transport satisfies :class:`Transport`: a file descriptor for ``loop.add_reader``
or ``select``, and nothing blocks: reads return what is waiting, writes that the OS cannot take
at once are buffered (streams) or counted as failed (datagrams). UDP opens either on the event
loop (:meth:`UdpTransport.open`, the name resolved without blocking the loop) or in a plain
thread (:meth:`UdpTransport.open_blocking`, the SITL stub's loop). A ``udpout`` to a loopback
address binds a loopback-only socket: nothing answers from other interfaces.

Serial ports are configured with ``termios`` (raw 8N1, no flow control), so no extra dependency
is needed; pyserial would add a package for these few lines, and pymavlink's own connection
layer (``mavutil``) blocks and parses frames itself, so it cannot sit behind the link's
non-blocking reader and codec. A stream transport raises :class:`TransportClosedError` from
:meth:`read` when the peer hangs up or the device goes away; the link then reopens it.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os
import re
import select
import socket
import termios
from dataclasses import dataclass
from typing import Protocol

DEFAULT_BAUD = 115_200
MAX_DATAGRAM = 65_535
MAX_STREAM_BUFFER = 256 * 1024  # bytes of unsent stream data before writes are dropped
EXPECTED = ("expected udpin:HOST:PORT, udpout:HOST:PORT, udpbcast:HOST:PORT, tcp:HOST:PORT "
            "or a serial device such as /dev/ttyUSB0,57600")
_UDP_KINDS = ("udpin", "udpout", "udpbcast")
Address = tuple[str, int]


class TransportClosedError(Exception):
    """The stream's peer hung up or the device disappeared (the link reopens it)."""


class LinkOpenError(ConnectionError):
    """A well-formed URL that could not be opened (port in use, no such device, refused...)."""


class DiscoveryTimeoutError(LinkOpenError, TimeoutError):
    """The link opened, but no autopilot's HEARTBEAT arrived in time (the message says what did)."""


def os_reason(exc: OSError) -> str:
    """The OS's words for an error ("Connection refused"), without asyncio's wrapping."""
    if exc.errno:
        return os.strerror(exc.errno)
    return str(exc.strerror or exc)


@dataclass(frozen=True)
class LinkUrl:
    """A parsed connection URL.

    Attributes:
        url: the text as given. kind: "udpin", "udpout", "udpbcast", "tcp" or "serial".
        host / port: for UDP and TCP. device / baud: for serial.
    """

    url: str
    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def datagram(self) -> bool:
        """Whether frames arrive one datagram at a time (UDP) rather than as a byte stream."""
        return self.kind in _UDP_KINDS


def _fail(url: str, reason: str) -> ValueError:
    return ValueError(f"MAVLink connection URL {url!r}: {reason}; {EXPECTED}")


def _host_port(url: str, rest: str) -> tuple[str, int]:
    host, sep, port_s = rest.rpartition(":")
    if not sep:
        raise _fail(url, "missing :PORT")
    if not re.fullmatch(r"[A-Za-z0-9.\-_]*", host):
        raise _fail(url, f"host {host!r} is not a hostname or IPv4 address")
    if not port_s.isdigit():
        raise _fail(url, f"port {port_s!r} is not a number")
    port = int(port_s)
    if not 1 <= port <= 65535:
        raise _fail(url, f"port {port} is outside 1..65535")
    return host, port


def _serial(url: str, device: str, baud_s: str | None) -> LinkUrl:
    if not device:
        raise _fail(url, "empty serial device path")
    baud = DEFAULT_BAUD
    if baud_s is not None:
        if not baud_s.isdigit():
            raise _fail(url, f"baud {baud_s!r} is not a number")
        baud = int(baud_s)
    if not hasattr(termios, f"B{baud}"):
        raise _fail(url, f"baud {baud} is not a standard serial speed (e.g. 57600, 115200, 921600)")
    return LinkUrl(url, "serial", device=device, baud=baud)


def parse_url(url: str) -> LinkUrl:
    """The LinkUrl of a connection string (see the module docstring); ValueError naming it otherwise."""
    if not isinstance(url, str) or not url.strip():
        raise _fail(str(url), "empty")
    text = url.strip()
    m = re.fullmatch(r"([a-z]+)://(.*)", text)
    if m:  # MAVSDK spelling: udpin://0.0.0.0:14540, serial:///dev/ttyUSB0:57600
        text = f"{m.group(1)}:{m.group(2)}"
    if text.startswith("/"):
        device, sep, baud_s = text.partition(",")
        return _serial(url, device, baud_s if sep else None)
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise _fail(url, "no scheme")
    if scheme == "serial":
        device, sep, baud_s = rest.replace(",", ":").rpartition(":")
        return _serial(url, device if sep else rest, baud_s if sep else None)
    if scheme == "udp":
        scheme = "udpin"
    if scheme not in (*_UDP_KINDS, "tcp"):
        raise _fail(url, f"unknown scheme {scheme!r}")
    host, port = _host_port(url, rest)
    if not host:
        if scheme != "udpin":
            raise _fail(url, "empty host")
        host = "0.0.0.0"
    return LinkUrl(url, scheme, host=host, port=port)


async def _resolve(url: LinkUrl, kind: socket.SocketKind) -> Address:
    """:func:`_resolve_blocking` without blocking the event loop."""
    try:
        infos = await asyncio.get_running_loop().getaddrinfo(url.host, url.port, family=socket.AF_INET,
                                                             type=kind)
    except OSError as exc:
        raise _unresolved(url, exc) from None
    return str(infos[0][4][0]), int(infos[0][4][1])


def _resolve_blocking(url: LinkUrl, kind: socket.SocketKind) -> Address:
    """The first IPv4 address of url's host and port; LinkOpenError naming the URL."""
    try:
        infos = socket.getaddrinfo(url.host, url.port, family=socket.AF_INET, type=kind)
    except OSError as exc:
        raise _unresolved(url, exc) from None
    return str(infos[0][4][0]), int(infos[0][4][1])


def _unresolved(url: LinkUrl, exc: OSError) -> LinkOpenError:
    return LinkOpenError(f"MAVLink connection {url.url!r}: cannot resolve host {url.host!r} ({exc})")


class Transport(Protocol):
    """What the link (and the SITL stub's loop) needs of a connection: see the module docstring.

    Attributes:
        url: the parsed URL it was opened from.
        datagram: True when each read item is one whole datagram (UDP), False for a byte stream.
    """

    url: LinkUrl

    @property
    def datagram(self) -> bool: ...

    def fileno(self) -> int: ...

    def read(self, max_items: int = ..., /) -> list[tuple[bytes, Address | None]]:
        """(data, sender) pairs waiting now (sender None on streams); never blocks."""
        ...

    def write(self, data: bytes) -> bool:
        """Send or queue data; False when it was dropped (no peer yet, OS refused, buffer full)."""
        ...

    @property
    def wants_write(self) -> bool:
        """Whether unsent bytes wait for the descriptor to become writable."""
        ...

    def flush(self) -> None: ...

    def set_peer(self, addr: Address) -> None:
        """The vehicle (or the ground station) spoke from addr: answer there where the kind allows."""
        ...

    def close(self) -> None: ...


class UdpTransport:
    """A non-blocking UDP socket (udpin / udpout / udpbcast); see the module docstring.

    Attributes:
        peer: where write() sends: the udpout / udpbcast address from the start, the sender
            given to set_peer() for udpin (None until then).
    """

    datagram = True

    def __init__(self, url: LinkUrl, sock: socket.socket, peer: Address | None) -> None:
        self.url = url
        self.sock = sock
        self.peer = peer
        # readiness without an exception: the SITL stub reads before every physics step, and an
        # empty socket's recvfrom raises (3 us) where poll(0) just answers (1 us)
        self._poll = select.poll()
        self._poll.register(sock, select.POLLIN)

    @classmethod
    async def open(cls, url: LinkUrl) -> UdpTransport:
        """Open on the running event loop (the name resolved without blocking it)."""
        return cls._bind(url, await _resolve(url, socket.SOCK_DGRAM))

    @classmethod
    def open_blocking(cls, url: LinkUrl) -> UdpTransport:
        """Open from a plain thread (the name resolved in it); LinkOpenError naming the URL."""
        if not url.datagram:
            raise ValueError(f"MAVLink connection {url.url!r}: not a UDP URL")
        return cls._bind(url, _resolve_blocking(url, socket.SOCK_DGRAM))

    @classmethod
    def _bind(cls, url: LinkUrl, addr: Address) -> UdpTransport:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if url.kind == "udpin":
                sock.bind(addr)
            elif url.kind == "udpbcast":
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
                sock.bind(("0.0.0.0", 0))
            else:  # udpout: a loopback peer gets a loopback-only socket
                sock.bind(("127.0.0.1" if addr[0].startswith("127.") else "0.0.0.0", 0))
        except OSError as exc:
            sock.close()
            raise LinkOpenError(f"MAVLink connection {url.url!r}: cannot bind {addr[0]}:{addr[1]} "
                                f"({os_reason(exc)})") from None
        sock.setblocking(False)
        return cls(url, sock, None if url.kind == "udpin" else addr)

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def local_address(self) -> Address:
        host, port = self.sock.getsockname()
        return str(host), int(port)

    def set_peer(self, addr: Address) -> None:
        """The other end spoke from addr: answer there (udpin, and udpbcast once answered)."""
        if self.url.kind != "udpout":
            self.peer = addr

    def pending(self) -> bool:
        """Whether a datagram is waiting (the SITL stub asks before every physics step)."""
        return bool(self._poll.poll(0))

    def read(self, max_items: int = 256) -> list[tuple[bytes, Address | None]]:
        """(datagram, sender) pairs waiting now; never blocks."""
        out: list[tuple[bytes, Address | None]] = []
        if not self._poll.poll(0):
            return out
        for _ in range(max_items):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable from an earlier send, and the like
                continue
            out.append((data, (str(addr[0]), int(addr[1]))))
        return out

    def write(self, data: bytes) -> bool:
        """Send one datagram to the peer; False when there is none yet or the OS refused it."""
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            return False
        return True

    @property
    def wants_write(self) -> bool:
        return False

    def flush(self) -> None:
        """Nothing is buffered for datagrams."""

    def close(self) -> None:
        self.sock.close()


class StreamTransport:
    """A non-blocking byte stream on a file descriptor: a TCP socket or a serial port."""

    datagram = False

    def __init__(self, url: LinkUrl, fd: int, sock: socket.socket | None = None) -> None:
        self.url = url
        self.sock = sock
        self._fd = fd
        self._out = bytearray()
        self.dropped_bytes = 0

    @classmethod
    async def open(cls, url: LinkUrl, connect_timeout_s: float = 3.0) -> StreamTransport:
        if url.kind == "tcp":
            return await cls._open_tcp(url, connect_timeout_s)
        return cls._open_serial(url)

    @classmethod
    async def _open_tcp(cls, url: LinkUrl, timeout_s: float) -> StreamTransport:
        addr = await _resolve(url, socket.SOCK_STREAM)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        try:
            await asyncio.wait_for(asyncio.get_running_loop().sock_connect(sock, addr), timeout_s)
        except (OSError, TimeoutError) as exc:
            sock.close()
            why = "timed out" if isinstance(exc, TimeoutError) else os_reason(exc)
            raise LinkOpenError(f"MAVLink connection {url.url!r}: cannot connect ({why})") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return cls(url, sock.fileno(), sock)

    @classmethod
    def _open_serial(cls, url: LinkUrl) -> StreamTransport:
        try:
            fd = os.open(url.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise LinkOpenError(f"MAVLink connection {url.url!r}: cannot open {url.device} "
                                f"({os_reason(exc)})") from None
        try:
            configure_serial(fd, url.baud)
        except (OSError, termios.error) as exc:
            os.close(fd)
            raise LinkOpenError(f"MAVLink connection {url.url!r}: {url.device} is not a usable serial port "
                                f"({exc})") from None
        return cls(url, fd)

    def fileno(self) -> int:
        return self._fd

    def set_peer(self, addr: Address) -> None:
        """Streams have one peer: nothing to do."""

    def read(self, max_bytes: int = 65_536) -> list[tuple[bytes, Address | None]]:
        """The bytes waiting now (one chunk); TransportClosedError on EOF or a fatal error."""
        try:
            data = self.sock.recv(max_bytes) if self.sock is not None else os.read(self._fd, max_bytes)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:
            raise TransportClosedError(f"{self.url.url}: {exc.strerror or exc}") from None
        if not data:
            raise TransportClosedError(f"{self.url.url}: closed by the other end")
        return [(data, None)]

    def _send_some(self, data: bytes | bytearray) -> int:
        if self.sock is not None:
            return self.sock.send(data)
        return os.write(self._fd, data)

    def write(self, data: bytes) -> bool:
        """Queue data and send what the OS takes now; False (data dropped) when the buffer is full."""
        if len(self._out) + len(data) > MAX_STREAM_BUFFER:
            self.dropped_bytes += len(data)
            return False
        self._out += data
        self.flush()
        return True

    @property
    def wants_write(self) -> bool:
        """Whether unsent bytes wait for the descriptor to become writable."""
        return bool(self._out)

    def flush(self) -> None:
        """Send as much of the buffered data as the OS takes now."""
        while self._out:
            try:
                n = self._send_some(self._out)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    return
                self.dropped_bytes += len(self._out)
                self._out.clear()
                return
            del self._out[:n]

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        else:
            with contextlib.suppress(OSError):
                os.close(self._fd)


def configure_serial(fd: int, baud: int) -> None:
    """Raw 8N1 at baud, no flow control, non-canonical reads that return what is there."""
    speed = getattr(termios, f"B{baud}")
    iflag, oflag, cflag, lflag, _, _, cc = termios.tcgetattr(fd)
    iflag = 0
    oflag = 0
    cflag = (cflag & ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | getattr(termios, "CRTSCTS", 0))
             ) | termios.CS8 | termios.CREAD | termios.CLOCAL
    lflag = 0
    cc[termios.VMIN] = 0
    cc[termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, speed, speed, cc])


async def open_transport(url: LinkUrl, connect_timeout_s: float = 3.0) -> Transport:
    """Open the transport of a parsed URL; LinkOpenError naming the URL when the OS refuses."""
    if url.datagram:
        return await UdpTransport.open(url)
    return await StreamTransport.open(url, connect_timeout_s)
