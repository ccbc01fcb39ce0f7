"""Link events to any number of subscribers: async iterators and plain callbacks (asyncio).

``link.events()`` returns a :class:`LinkEventStream`, registered at once (not at the first
``__anext__``), so no event between creating it and iterating is missed::

    async for event in link.events():
        if event is LinkEvent.LOST:
            ...  # stop planning and streaming; the autopilot's failsafe flies meanwhile

Each stream has a bounded queue; when a subscriber falls ``maxsize`` events behind, the
oldest is dropped and counted. Streams end (``StopAsyncIteration``) when the link closes.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from companion.mavlink.values import LinkEvent

log = logging.getLogger(__name__)


class LinkEventStream:
    """One subscriber's events, in order (see the module docstring)."""

    def __init__(self, hub: EventHub, maxsize: int) -> None:
        self._hub = hub
        self._queue: asyncio.Queue[LinkEvent | None] = asyncio.Queue(maxsize=maxsize + 1)
        self._maxsize = maxsize
        self._ended = False

    def __aiter__(self) -> LinkEventStream:
        return self

    async def __anext__(self) -> LinkEvent:
        if self._ended and self._queue.empty():
            raise StopAsyncIteration
        item = await self._queue.get()
        if item is None:
            self._ended = True
            raise StopAsyncIteration
        return item

    def _push(self, event: LinkEvent) -> bool:
        """Queue event; False when the oldest queued event had to be dropped for it."""
        dropped = False
        if self._queue.qsize() >= self._maxsize:
            self._queue.get_nowait()
            dropped = True
        self._queue.put_nowait(event)
        return not dropped

    def _end(self) -> None:
        self._ended = True
        self._queue.put_nowait(None)

    def close(self) -> None:
        """Unsubscribe (the iteration ends)."""
        self._hub.unsubscribe(self)
        if not self._ended:
            self._end()


class EventHub:
    """Fans link events out to streams and callbacks; counts what slow streams dropped."""

    def __init__(self) -> None:
        self._streams: set[LinkEventStream] = set()
        self._callbacks: list[Callable[[LinkEvent], object]] = []
        self.dropped = 0
        self.closed = False

    def stream(self, maxsize: int = 64) -> LinkEventStream:
        if maxsize < 1:
            raise ValueError(f"event stream maxsize must be >= 1, got {maxsize!r}")
        s = LinkEventStream(self, maxsize)
        if self.closed:
            s._end()
        else:
            self._streams.add(s)
        return s

    def add_callback(self, callback: Callable[[LinkEvent], object]) -> None:
        """Call callback(event) on the loop for every event (exceptions are logged, not raised)."""
        self._callbacks.append(callback)

    def remove_callback(self, callback: Callable[[LinkEvent], object]) -> None:
        if callback in self._callbacks:
            self._callbacks.remove(callback)

    def unsubscribe(self, stream: LinkEventStream) -> None:
        self._streams.discard(stream)

    def emit(self, event: LinkEvent) -> None:
        for s in list(self._streams):
            if not s._push(event):
                self.dropped += 1
        for cb in list(self._callbacks):
            try:
                cb(event)
            except Exception:
                log.exception("link event callback %r failed on %s", cb, event)

    def close(self) -> None:
        """End every stream; later streams end at once."""
        self.closed = True
        for s in list(self._streams):
            s._end()
        self._streams.clear()
        self._callbacks.clear()
