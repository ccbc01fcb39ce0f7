"""The daemon's lifecycle (uvicorn's): startup -> main task -> shutdown, signals, and the tasks it owns.

:class:`TaskGroup` owns every task of the daemon by name: ``spawn`` starts one (a name is held
by one running task at a time), ``cancel`` cancels it with a reason and waits for it at most the
shutdown grace, ``cancel_all`` does so for every task, the ones named ``last`` (the flight) after
the others.

:class:`Lifecycle` runs ``startup``, then ``main`` as the task ``flight``, then -- however
these ended -- cancels every owned task with the reason "mission shutdown" and runs
``shutdown`` (a main task cancelled from outside calls ``on_cancelled`` first). An exception
from startup or main goes to ``on_error`` (the daemon turns it into the mission's outcome).
SIGINT / SIGTERM raise OPERATOR_STOP on the interrupt channel (the search ends, the vehicle
returns home and lands); a second SIGINT raises FORCED_STOP (the vehicle is told to hold).
During the run the GIL switch interval is 1 ms (the setpoint stream's thread gets the GIL back
within it); the previous one is restored at the end.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

from companion.mission.core.interrupts import Interrupt, InterruptChannel

log = logging.getLogger("companion.mission")
MAIN_TASK = "flight"
SWITCH_INTERVAL_S = 0.001


class TaskGroup:
    """The daemon's named tasks, each cancelled with a reason (see the module docstring).

    Args: grace_s: wall seconds a cancelled task is waited for before it is left behind.
    """

    def __init__(self, grace_s: float) -> None:
        self.grace_s = grace_s
        self._tasks: dict[str, asyncio.Task[Any]] = {}

    def spawn(self, coro: Coroutine[Any, Any, Any], name: str) -> asyncio.Task[Any]:
        """Start a task under name (RuntimeError while one of that name still runs)."""
        old = self._tasks.get(name)
        if old is not None and not old.done():
            coro.close()
            raise RuntimeError(f"task {name!r} is already running")
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks[name] = task
        return task

    def names(self) -> list[str]:
        return list(self._tasks)

    async def cancel(self, name: str, reason: str) -> None:
        """Cancel an owned task with a reason and wait for it (at most the grace)."""
        task = self._tasks.pop(name, None)
        if task is None or task.done():
            return
        task.cancel(reason)
        with contextlib.suppress(asyncio.CancelledError, TimeoutError, Exception):
            await asyncio.wait_for(task, self.grace_s)

    async def cancel_all(self, reason: str, last: tuple[str, ...] = ()) -> None:
        """Cancel every owned task with reason, those named in last after the others."""
        first = [n for n in self._tasks if n not in last]
        for name in first + [n for n in last if n in self._tasks]:
            await self.cancel(name, reason)


class Lifecycle:
    """Startup, the main task, shutdown, signals (see the module docstring).

    Args: interrupts: where the signals go. grace_s: the shutdown grace of every owned task.
    """

    def __init__(self, interrupts: InterruptChannel, grace_s: float) -> None:
        self.interrupts = interrupts
        self.tasks = TaskGroup(grace_s)
        self.signals = 0

    async def run(self, startup: Callable[[], Awaitable[None]], main: Callable[[], Coroutine[Any, Any, None]],
                  on_error: Callable[[Exception], Awaitable[None]], shutdown: Callable[[], Awaitable[None]],
                  on_cancelled: Callable[[], None] | None = None) -> bool:
        """Run the daemon's life; True when the main task was cancelled (not ended by itself: then
        on_cancelled is called, before the shutdown)."""
        previous_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        cancelled = False
        try:
            self.install_signals()
            await startup()
            task = self.tasks.spawn(main(), MAIN_TASK)
            with contextlib.suppress(asyncio.CancelledError):
                await task
            cancelled = task.cancelled()
            if cancelled and on_cancelled is not None:
                on_cancelled()
        except Exception as exc:
            await on_error(exc)
        finally:
            await self.tasks.cancel_all("mission shutdown", last=(MAIN_TASK,))
            try:
                await shutdown()
            finally:
                self.remove_signals()
                sys.setswitchinterval(previous_interval)
        return cancelled

    def install_signals(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, self.on_signal, sig)

    def remove_signals(self) -> None:
        with contextlib.suppress(Exception):
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)

    def on_signal(self, sig: int) -> None:
        """SIGINT / SIGTERM: OPERATOR_STOP; a SIGINT after any of them: FORCED_STOP."""
        self.signals += 1
        if self.signals > 1 and sig == signal.SIGINT:
            log.warning("second SIGINT: forcing the stop")
            self.interrupts.raise_(Interrupt.FORCED_STOP)
            return
        log.warning(
            "%s: ending the search, returning home and landing (SIGINT again forces)",
            signal.Signals(sig).name,
        )
        self.interrupts.raise_(Interrupt.OPERATOR_STOP)
