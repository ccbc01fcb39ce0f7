"""The daemon's Zenoh edge: detections in (thread -> loop bridge), mission status out.

Zenoh runs its callbacks on its own thread. The subscriber callback does one thing: hand the
payload bytes to the asyncio loop with ``loop.call_soon_threadsafe``, where they go into a
bounded ``asyncio.Queue``; when the queue is full the payload is dropped and counted
(``dropped``), so a flood of messages can never block Zenoh's thread or grow memory. The
loop side (``get``) is awaited by the detection intake task; everything CPU-bound happens
there, in small steps, never in the callback.

The session is peer mode with scouting off (``companion.net.zenoh_session``); ``close()`` undeclares
and closes it (always call it: a process exiting with an open session can hang). With
``security`` (the mission's ``zenoh.tls``) it is mutual TLS with an ACL that admits detections
only from the camera's certificate and sends status only to the ground stations'; without, a
warning says that anyone who reaches the endpoint can publish detections.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Sequence
from typing import Any

from companion.net.zenoh_session import ZenohSecurity, open_session

log = logging.getLogger(__name__)


class ZenohBridge:
    """Detections subscriber + status publisher on one peer session (see the module docstring).

    Args:
        listen / connect: Zenoh endpoints. detections_key / status_key: key expressions.
        queue_size: payloads waiting for the loop before drops begin.
        security: mutual TLS + ACL (None: plaintext, warned about by :meth:`warn_if_plaintext`).
    """

    def __init__(
        self,
        listen: Sequence[str],
        connect: Sequence[str],
        detections_key: str,
        status_key: str,
        queue_size: int,
        security: ZenohSecurity | None = None,
    ) -> None:
        self.listen, self.connect = tuple(listen), tuple(connect)
        self.security = security
        self.detections_key, self.status_key = detections_key, status_key
        self.queue: asyncio.Queue[bytes] = asyncio.Queue(maxsize=queue_size)
        self.received = 0
        self.dropped = 0
        self.published = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._session: Any = None
        self._subscriber: Any = None
        self._publisher: Any = None

    def open(self) -> None:
        """Open the session, declare the subscriber and the publisher (call on the loop)."""
        self._loop = asyncio.get_running_loop()
        self._session = open_session(self.listen, self.connect, security=self.security)
        try:
            self._publisher = self._session.declare_publisher(self.status_key)
            self._subscriber = self._session.declare_subscriber(self.detections_key, self._on_sample)
        except Exception:
            self.close()
            raise

    def warn_if_plaintext(self) -> None:
        """Log once that Zenoh is unsecured (called after discovery, so that a connection failure
        stays one line on stderr)."""
        if self.security is None:
            log.warning(
                "Zenoh is plaintext (no zenoh.tls in the mission): anyone who reaches %s can publish "
                "detections", ", ".join((*self.listen, *self.connect)),
            )

    def _on_sample(self, sample: Any) -> None:
        """Zenoh's thread: hand the bytes over, nothing else."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        payload = sample.payload.to_bytes()
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(self._offer, payload)

    def _offer(self, payload: bytes) -> None:
        """The loop: queue the payload, or drop and count it."""
        self.received += 1
        try:
            self.queue.put_nowait(payload)
        except asyncio.QueueFull:
            self.dropped += 1

    async def get(self) -> bytes:
        return await self.queue.get()

    def publish_status(self, payload: bytes) -> None:
        """Put a status message (never raises: status is best effort)."""
        if self._publisher is None:
            return
        try:
            self._publisher.put(payload)
            self.published += 1
        except Exception as exc:  # zenoh raises its own error types
            log.warning("mission status publish failed: %s", exc)

    def peers(self) -> int:
        if self._session is None:
            return 0
        return len(list(self._session.info.peers_zid())) + len(list(self._session.info.routers_zid()))

    def close(self) -> None:
        """Undeclare and close the session; idempotent."""
        self._loop = None
        for ent in (self._subscriber, self._publisher):
            if ent is not None:
                try:
                    ent.undeclare()
                except Exception as exc:
                    log.debug("zenoh undeclare: %s", exc)
        self._subscriber = self._publisher = None
        if self._session is not None:
            session, self._session = self._session, None
            session.close()
