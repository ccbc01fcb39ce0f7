"""Reassembles MAVLink 2 STATUSTEXT chunks into whole texts (pure, time passed in).

A STATUSTEXT carries at most 50 bytes of text. MAVLink 2 sends a longer text as chunks that
share a nonzero ``id`` (one per text and sender) and count up in ``chunk_seq`` from 0; a chunk
shorter than 50 bytes (its text ends in a NUL) is the last one. ``id`` 0 means "a text of one
message": it is whole at once.

:class:`StatusTextAssembler` keeps the chunks of each (sender, id) until the text is whole (a
last chunk has arrived and every chunk before it), and then returns it. A text whose last
chunk never comes -- it was lost, or the text filled its last chunk exactly and the sender did
not add an empty one -- is returned by :meth:`StatusTextAssembler.expire` once no chunk of it
has arrived for ``timeout_s``: with what did arrive, a missing chunk shown as ``MISSING_MARK``
and counted in :attr:`StatusText.missing_chunks`. Chunks of several texts may interleave. At
most ``max_pending`` texts wait at once: beyond that the one silent longest is returned as it
stands, so a flood of ids cannot grow memory.

Text bytes are joined before they are decoded (UTF-8, invalid bytes replaced), so a character
split across two chunks survives.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

STATUSTEXT_CHUNK_BYTES = 50
DEFAULT_TIMEOUT_S = 1.0
DEFAULT_MAX_PENDING = 16
MISSING_MARK = "[...]"


@dataclass(frozen=True)
class StatusText:
    """One whole text of the vehicle (or as much of it as arrived).

    Attributes:
        severity: MAV_SEVERITY of its first chunk to arrive (0 emergency .. 7 debug).
        text: the text, trailing NULs removed.
        system_id / component_id: the sender.
        chunks: chunks it was assembled from (1 for an unchunked text).
        missing_chunks: chunks known to be missing (before the last one that arrived).
    """

    severity: int
    text: str
    system_id: int
    component_id: int
    chunks: int = 1
    missing_chunks: int = 0

    @property
    def complete(self) -> bool:
        """Whether no chunk is known to be missing."""
        return self.missing_chunks == 0


@dataclass
class _Pending:
    severity: int
    last_s: float
    chunks: dict[int, bytes] = field(default_factory=dict)
    end_seq: int | None = None  # chunk_seq of the chunk shorter than 50 bytes, once it arrived


def _decode(data: bytes) -> str:
    return data.decode("utf-8", errors="replace").rstrip("\x00")


def statustext_fields(msg: Any) -> tuple[int, bytes, int, int]:
    """(severity, text bytes, id, chunk_seq) of a decoded pymavlink STATUSTEXT (MAVLink 1 frames have
    no id: 0). The text's own bytes, not pymavlink's ASCII decoding, so UTF-8 survives."""
    raw = getattr(msg, "_text_raw", None)  # pymavlink keeps the bytes it decoded as ASCII
    if not isinstance(raw, bytes | bytearray):
        text = msg.text
        raw = text if isinstance(text, bytes | bytearray) else str(text).encode("utf-8", errors="replace")
    data = bytes(raw).split(b"\x00", 1)[0]
    return int(msg.severity), data, int(getattr(msg, "id", 0) or 0), int(getattr(msg, "chunk_seq", 0) or 0)


class StatusTextAssembler:
    """The STATUSTEXT chunks of one link, waiting to become whole texts (see the module docstring).

    Args:
        timeout_s: how long a text may go without a new chunk before it is returned as it stands.
        max_pending: texts that may wait at once (older ones are returned as they stand).
    """

    def __init__(self, timeout_s: float = DEFAULT_TIMEOUT_S, max_pending: int = DEFAULT_MAX_PENDING) -> None:
        if not timeout_s > 0:
            raise ValueError(f"StatusTextAssembler timeout_s must be > 0, got {timeout_s!r}")
        if max_pending < 1:
            raise ValueError(f"StatusTextAssembler max_pending must be >= 1, got {max_pending!r}")
        self.timeout_s = timeout_s
        self.max_pending = max_pending
        self._pending: dict[tuple[int, int, int], _Pending] = {}

    @property
    def pending(self) -> int:
        """Texts waiting for more chunks."""
        return len(self._pending)

    def feed_message(self, msg: Any, now_s: float) -> list[StatusText]:
        """:meth:`feed` for a decoded pymavlink STATUSTEXT."""
        severity, data, text_id, chunk_seq = statustext_fields(msg)
        system_id, component_id = msg.get_srcSystem(), msg.get_srcComponent()
        return self.feed(system_id, component_id, severity, data, text_id, chunk_seq, now_s)

    def feed(self, system_id: int, component_id: int, severity: int, data: bytes, text_id: int,
             chunk_seq: int, now_s: float) -> list[StatusText]:
        """One STATUSTEXT's fields; the texts it makes whole (this one, or none yet, or ones it evicts).

        data: the chunk's text bytes up to its first NUL. now_s: arrival time, s (any monotonic clock).
        """
        data = bytes(data).split(b"\x00", 1)[0]
        if text_id == 0:
            return [StatusText(severity, _decode(data), system_id, component_id)]
        key = (system_id, component_id, text_id)
        out: list[StatusText] = []
        pending = self._pending.get(key)
        if pending is None:
            if len(self._pending) >= self.max_pending:
                oldest = min(self._pending, key=lambda k: self._pending[k].last_s)
                out.append(self._finish(oldest))
            pending = self._pending[key] = _Pending(severity, now_s)
        pending.last_s = now_s
        pending.chunks.setdefault(chunk_seq, data)  # a repeated chunk changes nothing
        if len(data) < STATUSTEXT_CHUNK_BYTES and (pending.end_seq is None or chunk_seq < pending.end_seq):
            pending.end_seq = chunk_seq
        end = pending.end_seq
        if end is not None and all(k in pending.chunks for k in range(end + 1)):
            out.append(self._finish(key))
        return out

    def expire(self, now_s: float) -> list[StatusText]:
        """The waiting texts that got no chunk for timeout_s, as they stand (oldest first)."""
        due = sorted((p.last_s, k) for k, p in self._pending.items() if now_s - p.last_s >= self.timeout_s)
        return [self._finish(k) for _, k in due]

    def _finish(self, key: tuple[int, int, int]) -> StatusText:
        p = self._pending.pop(key)
        last = p.end_seq if p.end_seq is not None else max(p.chunks)
        parts: list[str] = []
        run = bytearray()
        missing = 0
        for k in range(last + 1):
            chunk = p.chunks.get(k)
            if chunk is None:
                missing += 1
                if run:
                    parts.append(_decode(bytes(run)))
                    run.clear()
                if not parts or parts[-1] != MISSING_MARK:
                    parts.append(MISSING_MARK)
            else:
                run += chunk
        if run:
            parts.append(_decode(bytes(run)))
        used = sum(1 for k in p.chunks if k <= last)
        return StatusText(p.severity, "".join(parts), key[0], key[1], chunks=used, missing_chunks=missing)
