"""COMMAND_LONG with acknowledgement, retries and timeouts (asyncio, over a send function).

MAVLink's command protocol: the sender repeats a COMMAND_LONG (``confirmation`` counts the
repeats) until a COMMAND_ACK for that command id arrives. :class:`CommandChannel` implements
it for one link:

* one command per command id in flight at a time (acks carry only the id); different ids
  run concurrently;
* each attempt waits ``timeout_s`` (wall) for the ack; ``retries`` re-sends follow, then
  :class:`~companion.mavlink.values.CommandError` with ``result=None``;
* MAV_RESULT_IN_PROGRESS acks keep the command alive without re-sending (long-running
  commands report progress); the final ack decides;
* a result other than ACCEPTED raises CommandError with that result (or, with
  ``check=False``, is returned), carrying the STATUSTEXT the vehicle sent meanwhile --
  autopilots explain refusals there ("Arming denied: ...").
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from companion.mavlink.codec import mavlink2
from companion.mavlink.values import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    CommandError,
    LinkCounters,
)

STATUS_TEXT_GRACE_S = 0.05  # after a refusal, wait this long (wall) for the vehicle's explanation


def command_name(command: int) -> str:
    """The MAV_CMD name of a command id ("MAV_CMD 31000" when the dialect does not know it)."""
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return str(entry.name) if entry is not None else f"MAV_CMD {command}"


@dataclass
class _Pending:
    future: asyncio.Future[int]
    progress: bool = False
    texts: list[str] = field(default_factory=list)


def _check_args(command: int, params: Sequence[float], retries: int, timeout_s: float) -> list[float]:
    if isinstance(command, bool) or not isinstance(command, int) or not 0 <= command <= 65535:
        raise ValueError(f"command must be a MAV_CMD id in 0..65535, got {command!r}")
    if len(params) > 7:
        raise ValueError(f"{command_name(command)}: COMMAND_LONG has 7 params, got {len(params)}")
    out = []
    for i, p in enumerate(params, start=1):
        try:
            out.append(float(p))
        except (TypeError, ValueError):
            raise ValueError(f"{command_name(command)}: param{i} must be a number, got {p!r}") from None
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"timeout_s must be a positive number of seconds, got {timeout_s!r}")
    return out + [0.0] * (7 - len(out))


class CommandChannel:
    """Commands of one link (see the module docstring).

    Args:
        send: writes one message to the vehicle (the link's encoder + transport).
        counters: where retries, timeouts and refusals are counted.
        url: named in error messages.
    """

    def __init__(self, send: Callable[[Any], object], counters: LinkCounters, url: str = "") -> None:
        self._send = send
        self._counters = counters
        self._url = url
        self._pending: dict[int, _Pending] = {}
        self._locks: dict[int, asyncio.Lock] = {}

    @property
    def in_flight(self) -> list[int]:
        """Command ids waiting for their acknowledgement."""
        return list(self._pending)

    async def command_long(self, target: tuple[int, int], command: int, params: Sequence[float], *,
                           retries: int = 3, timeout_s: float = 1.0, check: bool = True) -> int:
        """Send a command until acknowledged; its MAV_RESULT (ACCEPTED unless check=False).

        Args:
            target: (target_system, target_component) of the vehicle.
            command: MAV_CMD id. params: up to 7 floats (missing ones are 0; NaN means
                "unchanged / current" for many commands).
            retries: re-sends after the first attempt. timeout_s: wall seconds per attempt.
            check: raise CommandError unless ACCEPTED (else return any final result).

        Raises:
            ValueError: bad arguments (nothing sent). CommandError: timeout or refusal.
        """
        p = _check_args(command, params, retries, timeout_s)
        lock = self._locks.setdefault(command, asyncio.Lock())
        async with lock:
            pending = _Pending(asyncio.get_running_loop().create_future())
            self._pending[command] = pending
            try:
                result, attempts = await self._exchange(target, command, p, pending, retries, timeout_s)
                if result is not None and result != MAV_RESULT_ACCEPTED and not pending.texts:
                    await asyncio.sleep(STATUS_TEXT_GRACE_S)
            finally:
                self._pending.pop(command, None)
        if result is None:
            self._counters.command_timeouts += 1
        elif result != MAV_RESULT_ACCEPTED:
            self._counters.commands_rejected += 1
        if result is None or (check and result != MAV_RESULT_ACCEPTED):
            raise CommandError(command, result, command_name=command_name(command),
                               status_text=pending.texts[-1] if pending.texts else "", attempts=attempts,
                               url=self._url)
        return result

    async def _exchange(self, target: tuple[int, int], command: int, p: list[float], pending: _Pending,
                        retries: int, timeout_s: float) -> tuple[int | None, int]:
        attempts = 0
        while attempts <= retries:
            confirmation = min(attempts, 255)
            self._send(mavlink2.MAVLink_command_long_message(target[0], target[1], command, confirmation, *p))
            attempts += 1
            if attempts > 1:
                self._counters.command_retries += 1
            while True:
                pending.progress = False
                try:
                    return await asyncio.wait_for(asyncio.shield(pending.future), timeout_s), attempts
                except TimeoutError:
                    if not pending.progress:
                        break  # silence: send again
        return None, attempts

    def on_ack(self, msg: Any) -> None:
        """A COMMAND_ACK from the vehicle (already filtered to acks meant for us)."""
        pending = self._pending.get(int(msg.command))
        if pending is None or pending.future.done():
            return
        if int(msg.result) == MAV_RESULT_IN_PROGRESS:
            pending.progress = True
            return
        pending.future.set_result(int(msg.result))

    def on_status_text(self, text: str) -> None:
        """A STATUSTEXT from the vehicle: remembered by every command in flight."""
        for pending in self._pending.values():
            pending.texts.append(text)

    def fail_all(self, exc: BaseException) -> None:
        """Abort every command in flight with exc (the link is closing)."""
        for pending in self._pending.values():
            if not pending.future.done():
                pending.future.set_exception(exc)
