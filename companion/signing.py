"""MAVLink helpers shared by the companion's link and the SITL stub: signing key files and the
parser reset both codecs need."""

from __future__ import annotations

from pathlib import Path
from typing import Any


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


def reset_parser(mav: Any) -> None:
    """Drop any partial frame held by a pymavlink ``MAVLink`` parser (start of a new datagram,
    or a reopened stream). Touches pymavlink's private parser state, hence one place for it."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
