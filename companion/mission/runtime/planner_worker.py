"""The planner in its own process, so its computation never holds the daemon's interpreter lock.

A planner's numpy work runs in long C calls that keep Python's GIL; in a thread of the daemon
that delays the setpoint stream by up to tens of milliseconds (measured: p99 8 ms, max 13-24 ms
of loop lag on 2 loaded cores -- at a SITL speedup of 4 that is a 100 ms vehicle-time gap). In
a separate process it only competes for a CPU core.

:class:`PlannerWorker` has the planner's ``choose(ctx)``: it sends the parts of the
``PlanningContext`` that change (belief, coverage, node, budget, valid mask, step) to the
worker process, which rebuilds the context around its own copy of the static parts (grid,
prior, obstacles, primitive library, sensor -- loaded from the same mission config at start)
and answers the action, or the planner's error. Calls are serial; ``choose`` blocks, so the
daemon calls it from a worker thread (waiting on a pipe releases the GIL).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from companion.mission.config.mission_config import MissionConfig
from companion.planners.base import PlanningContext

_DYNAMIC = (
    "belief",
    "coverage",
    "vertex",
    "position_ne_m",
    "budget_left_j",
    "valid",
    "step",
    "previous_action",
    "reserve_j",
)
_STATIC = ("grid", "prior", "obstacles", "table", "sensor", "altitude_m")  # the worker's own copies


class PlannerWorkerError(RuntimeError):
    """The worker failed to start, died, or the planner raised (the message says which and why)."""


def _worker_main(conn: Connection, config: MissionConfig) -> None:
    """The worker process: load the mission's static parts once, then answer choose requests.

    A daemon that is gone (it failed to connect and abandoned the start, or it crashed) closes its
    end of the pipe: the worker then ends quietly, never with a traceback on the shared stderr."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the daemon owns shutdown; it sends "stop"
    try:
        _serve(conn, config)
    except (BrokenPipeError, EOFError, ConnectionResetError):
        return


def _serve(conn: Connection, config: MissionConfig) -> None:
    try:
        from companion.mission.core.assets import load_assets, make_planner

        assets = load_assets(config)
        planner = make_planner(config, assets)
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", getattr(planner, "name", config.planner.name)))
    static: dict[str, Any] = {
        "grid": assets.grid,
        "prior": assets.prior,
        "obstacles": assets.obstacles,
        "table": assets.table,
        "sensor": assets.sensor,
        "altitude_m": config.altitude_m,
    }  # = _STATIC
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] != "choose":
            return
        try:
            conn.send(("ok", int(planner.choose(PlanningContext(**static, **msg[1])))))
        except (BrokenPipeError, ConnectionResetError):
            raise
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


class PlannerWorker:
    """A planner running in a child process (see the module docstring)."""

    def __init__(self, config: MissionConfig) -> None:
        self.config = config
        self.name = config.planner.name
        self._conn: Connection | None = None
        self._proc: Any = None
        self._abandoned = threading.Event()

    def start(self, timeout_s: float = 120.0) -> None:
        """Start the process and wait until its planner is ready (PlannerWorkerError otherwise, also
        when :meth:`abandon` is called meanwhile from another thread)."""
        mp = multiprocessing.get_context("spawn")
        parent, child = mp.Pipe()
        self._proc = mp.Process(target=_worker_main, args=(child, self.config), name="planner", daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent
        deadline = time.monotonic() + timeout_s
        while not parent.poll(0.05):
            if self._abandoned.is_set():
                self.close()
                raise PlannerWorkerError("planner worker start abandoned (the mission ended first)")
            if time.monotonic() >= deadline:
                self.close()
                raise PlannerWorkerError(f"planner worker not ready within {timeout_s:g} s")
        kind, value = self._recv()
        if kind != "ready":
            self.close()
            raise PlannerWorkerError(f"planner worker failed to start: {value}")

    def abandon(self) -> None:
        """Make a :meth:`start` running in another thread give up soon (thread-safe)."""
        self._abandoned.set()

    def reset(self, seed: int | None = None) -> None:
        """Nothing to do: the worker's planner was reset with the mission's seed at start."""

    def _recv(self) -> tuple[str, Any]:
        if self._conn is None:
            raise PlannerWorkerError("planner worker is not running")
        try:
            kind, value = self._conn.recv()
        except (EOFError, OSError) as exc:
            raise PlannerWorkerError(f"planner worker died ({exc or 'pipe closed'})") from None
        return kind, value

    def choose(self, ctx: PlanningContext) -> int:
        """The planner's action for ctx (blocks; PlannerWorkerError carries the planner's error)."""
        if self._conn is None:
            raise PlannerWorkerError("planner worker is not running")
        fields = {name: getattr(ctx, name) for name in _DYNAMIC}
        fields["position_ne_m"] = np.asarray(fields["position_ne_m"], dtype=np.float64)
        self._conn.send(("choose", fields))
        kind, value = self._recv()
        if kind != "ok":
            raise PlannerWorkerError(f"planner {self.name}: {value}")
        return int(value)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the process (asks, then terminates); idempotent."""
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(OSError, ValueError):
                conn.send(("stop", None))
            conn.close()
        if self._proc is not None:
            self._proc.join(timeout_s)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout_s)
            self._proc = None
