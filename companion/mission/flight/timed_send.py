"""The setpoint stream's sender process: puts ready-made datagrams on the wire at given instants.

    python -m companion.mission.flight.timed_send FD

Started by :class:`~companion.mission.flight.stream_task.ProcessSender` (never by hand) with FD, a
duplicate of the link's UDP socket, and two pipes: commands on stdin, reports on stdout. It knows
nothing of MAVLink (frames come encoded and signed) and imports only the standard library, so it
starts in tens of milliseconds and never waits for the daemon's GIL: the daemon's Python work
(belief updates, planning, the event loop) cannot delay a send. It runs in its own session (the
parent starts it so: on Linux's autogroup scheduling that is its own CPU share, not the daemon's)
and asks the kernel for a short time slice (``sched_setattr``'s ``sched_runtime`` of a normal
task, Linux >= 6.12, allowed without privileges: wake-ups preempt sooner; real-time priority is
not used) and a 1 us timer slack. Between deadlines it sleeps in ``select`` on its command pipe,
and through the last ``FINAL_S`` before one in a plain sleep (it wakes closer to the deadline than
``select`` does; a quit waits that long at most).

Commands (parent -> child), records of ``COMMAND`` + payload:
  ``b"S"``: send ``frame`` to (host, port) at ``deadline_s`` (``time.monotonic``), tagged ``slot``
  (dropped instead when this process gets to it only after ``expiry_s``: no burst of late frames);
  ``b"V"``: revoke every frame of ``slot`` or later not sent yet;
  ``b"Q"``: quit now, dropping what is not sent yet.
Reports (child -> parent), records of ``REPORT``: ``b"R"`` once ready; ``b"S"`` per send (slot,
monotonic time it went out, ok: False when the OS refused it); ``b"D"`` per frame dropped as
expired; ``b"V"`` (the slot) once a revoke
is done (a send of a revoked slot reported before it went out before the revoke); ``b"Q"`` (the
number dropped) as the last record before exiting. The socket is only written, never read, and its flags are
left as they are (they are shared with the daemon's descriptor).
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import math
import os
import select
import socket
import struct
import sys
import time
from typing import NamedTuple

COMMAND = struct.Struct("<cddIHHH")  # kind, deadline_s, expiry_s, slot, port, len(host), len(frame); + host,
#                                      frame
REPORT = struct.Struct("<cIdB")     # kind, slot (or count), monotonic s, ok
SLICE_NS = 100_000                  # the shortest time slice the kernel grants a normal task
FINAL_S = 0.002                     # the last stretch before a deadline is slept through, not listened
_SYS_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274, "armv7l": 380}
_PR_SET_TIMERSLACK = 29


class Send(NamedTuple):
    deadline_s: float
    expiry_s: float
    slot: int
    addr: tuple[str, int]
    frame: bytes


def encode_send(deadline_s: float, expiry_s: float, slot: int, addr: tuple[str, int], frame: bytes) -> bytes:
    host = addr[0].encode()
    return COMMAND.pack(b"S", deadline_s, expiry_s, slot, addr[1], len(host), len(frame)) + host + frame


class Revoke(NamedTuple):
    from_slot: int


def encode_quit() -> bytes:
    return COMMAND.pack(b"Q", 0.0, 0.0, 0, 0, 0, 0)


def encode_revoke(from_slot: int) -> bytes:
    return COMMAND.pack(b"V", 0.0, 0.0, from_slot, 0, 0, 0)


def decode_commands(buf: bytearray) -> list[Send | Revoke | None]:
    """Complete commands at the head of buf, removed from it (None: quit)."""
    out: list[Send | Revoke | None] = []
    while len(buf) >= COMMAND.size:
        kind, deadline, expiry, slot, port, n_host, n_frame = COMMAND.unpack_from(buf)
        end = COMMAND.size + n_host + n_frame
        if len(buf) < end:
            break
        if kind == b"Q":
            out.append(None)
        elif kind == b"V":
            out.append(Revoke(slot))
        else:
            host = bytes(buf[COMMAND.size:COMMAND.size + n_host]).decode()
            out.append(Send(deadline, expiry, slot, (host, port), bytes(buf[COMMAND.size + n_host:end])))
        del buf[:end]
    return out


def tune_scheduling() -> bool:
    """Short time slice and 1 us timer slack for this process, where the kernel has them (best effort;
    never real-time priority). True when the slice was granted."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return False
    with contextlib.suppress(AttributeError):
        libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)
    number = _SYS_SCHED_SETATTR.get(os.uname().machine) if sys.platform == "linux" else None
    if number is None:
        return False
    # struct sched_attr (version 1, 56 bytes): size, policy (SCHED_OTHER), flags, nice, priority,
    # runtime (the slice, ns), deadline, period, util_min, util_max
    attr = struct.pack("=IIQiIQQQII", 56, 0, 0, os.getpriority(os.PRIO_PROCESS, 0), 0, SLICE_NS, 0, 0, 0, 0)
    return int(libc.syscall(number, 0, ctypes.create_string_buffer(attr, len(attr)), 0)) == 0


def serve(sock: socket.socket, commands_fd: int, reports_fd: int) -> int:
    """Send what comes on commands_fd at its deadline until quit or end of input; returns sends dropped."""
    pending: collections.deque[Send] = collections.deque()
    buf = bytearray()
    os.write(reports_fd, REPORT.pack(b"R", 0, time.monotonic(), 1))
    while True:
        remaining = pending[0].deadline_s - time.monotonic() if pending else math.inf
        if remaining > FINAL_S:  # listen for commands until shortly before the deadline
            timeout = None if not pending else remaining - FINAL_S
            readable, _, _ = select.select([commands_fd], [], [], timeout)
            if readable:
                data = os.read(commands_fd, 65_536)
                buf += data
                for cmd in decode_commands(buf):
                    if cmd is None:
                        return len(pending)
                    if isinstance(cmd, Revoke):
                        kept = [p for p in pending if p.slot < cmd.from_slot]
                        pending = collections.deque(kept)
                        os.write(reports_fd, REPORT.pack(b"V", cmd.from_slot, time.monotonic(), 1))
                    else:
                        pending.append(cmd)
                if not data:  # the daemon is gone
                    return len(pending)
            continue
        if remaining > 0.0:  # the last stretch: a plain sleep wakes closer to the deadline than select
            time.sleep(remaining)
        item = pending.popleft()
        if time.monotonic() > item.expiry_s:  # this process was held up: no burst of stale frames
            os.write(reports_fd, REPORT.pack(b"D", item.slot, time.monotonic(), 0))
            continue
        try:
            sock.sendto(item.frame, item.addr)
            ok = True
        except OSError:  # full buffer, unreachable: reported, the stream goes on
            ok = False
        os.write(reports_fd, REPORT.pack(b"S", item.slot, time.monotonic(), ok))


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not argv[0].isdigit():
        print("usage: python -m companion.mission.flight.timed_send FD (started by the setpoint stream)",
              file=sys.stderr)
        return 2
    tune_scheduling()
    sock = socket.socket(fileno=int(argv[0]))
    try:
        dropped = serve(sock, sys.stdin.fileno(), sys.stdout.fileno())
    finally:
        sock.detach()  # the descriptor is closed by the OS at exit; never shutdown() a shared socket
    with contextlib.suppress(OSError):
        os.write(sys.stdout.fileno(), REPORT.pack(b"Q", dropped, time.monotonic(), 1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
