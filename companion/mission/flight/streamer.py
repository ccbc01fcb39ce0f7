"""The setpoint streamer: segments scheduled back to back in vehicle time -> setpoints (pure).

``SetpointStreamer.push(segment)`` schedules a segment to start when the previous one ends
(the first at the time given); ``setpoint_at(t_s)`` gives the setpoint (position, velocity,
acceleration feed-forward, yaw) at vehicle time ``t_s``. Past the end of the last segment it
holds the last end point at rest and counts the time as *starved* (the daemon plans early so
that this never happens; a brake primitive is its fallback).

Geofence: every setpoint's (north, east) is clamped into the fence box (the search area and
home, grown by a margin); the clamped axes lose their velocity and acceleration feed-forward.
Each clamp is counted and reported through ``clamps`` / ``last_clamp``.

Yaw: "constant" (a fixed heading) or "velocity" (along the horizontal velocity when faster
than ``YAW_MIN_SPEED_M_S``, else the last heading).

Threads: the stream's sender thread (``stream_task``) calls ``setpoint_at`` while the daemon's
event loop pushes and clears; those three take the streamer's one lock (no I/O is done under
it), and the properties read one immutable reference each, so every caller sees the schedule whole.
"""

from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from companion.core.frames import GridSpec
from companion.mission.core.trajectory import Segment

FloatArray = npt.NDArray[np.float64]
YAW_MIN_SPEED_M_S = 0.5


@dataclass(frozen=True)
class Geofence:
    """An axis-aligned (north, east) box, m: ``lo_ne_m`` <= position <= ``hi_ne_m``."""

    lo_ne_m: tuple[float, float]
    hi_ne_m: tuple[float, float]

    @classmethod
    def around(cls, grid: GridSpec, margin_m: float, home_ne_m: npt.ArrayLike = (0.0, 0.0)) -> Geofence:
        """The area grown to include home, then by margin_m on every side."""
        home = np.asarray(home_ne_m, dtype=np.float64)
        lo = np.minimum(np.asarray(grid.origin_ne_m), home) - margin_m
        hi = np.maximum(np.asarray(grid.origin_ne_m) + np.asarray(grid.size_m), home) + margin_m
        return cls((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])))

    def contains(self, ne_m: npt.ArrayLike) -> bool:
        p = np.asarray(ne_m, dtype=np.float64)
        return bool(np.all(p >= self.lo_ne_m) and np.all(p <= self.hi_ne_m))


class Setpoint(NamedTuple):
    """One setpoint: pos (3,) m, vel (3,) m/s, acc (3,) m/s^2 local NED, yaw rad; clamped: the
    geofence moved it; segment: index of the segment it came from (-1 = starved hold)."""

    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    acc_ned_m_s2: FloatArray
    yaw_rad: float
    clamped: bool
    segment: int


class _Scheduled(NamedTuple):
    number: int
    start_s: float
    segment: Segment

    @property
    def end_s(self) -> float:
        return self.start_s + self.segment.duration_s


class SetpointStreamer:
    """Segments in vehicle time -> setpoints (see the module docstring).

    Args:
        fence: the geofence. yaw_mode: "constant" or "velocity". yaw_rad: the constant heading
            (and the initial one in velocity mode).
    """

    def __init__(self, fence: Geofence, yaw_mode: str = "constant", yaw_rad: float = 0.0) -> None:
        if yaw_mode not in ("constant", "velocity"):
            raise ValueError(f"yaw_mode must be 'constant' or 'velocity', got {yaw_mode!r}")
        self.fence = fence
        self.yaw_mode = yaw_mode
        self._yaw = float(yaw_rad)
        self._queue: collections.deque[_Scheduled] = collections.deque()
        self._count = 0
        self._last: _Scheduled | None = None
        self._tail: _Scheduled | None = None
        self.clamps = 0
        self.last_clamp: tuple[float, FloatArray] | None = None
        self.starved_s = 0.0
        self._starved_since: float | None = None
        self._lock = threading.RLock()
        self._revision = 0

    # ------------------------------------------------------------------ scheduling
    def push(self, segment: Segment, start_s: float | None = None) -> tuple[int, float]:
        """Schedule segment after the last one (or at start_s when the queue is empty or start_s is
        given); returns (segment index, start vehicle time s)."""
        with self._lock:
            return self._push(segment, start_s)

    def _push(self, segment: Segment, start_s: float | None) -> tuple[int, float]:
        if start_s is None:
            if self._tail is None:
                raise ValueError("the first segment needs a start time")
            start_s = self._tail.end_s
            if not math.isfinite(start_s):
                raise ValueError("cannot schedule after a segment that never ends (give start_s)")
        item = _Scheduled(self._count, float(start_s), segment)
        self._count += 1
        self._revision += 1
        self._queue.append(item)
        self._tail = item
        return item.number, item.start_s

    def clear(self) -> None:
        """Drop every segment not started yet; the one being flown continues until a new one starts."""
        with self._lock:
            self._queue.clear()
            self._tail = self._last
            self._revision += 1

    @property
    def revision(self) -> int:
        """Counts pushes and clears: setpoints computed ahead (``peek``) are void once it changed."""
        return self._revision

    @property
    def end_s(self) -> float:
        """Vehicle time the last scheduled segment ends (-inf when none was ever pushed)."""
        tail = self._tail
        return -math.inf if tail is None else tail.end_s

    @property
    def tail(self) -> tuple[int, float, Segment] | None:
        """(index, start s, segment) of the last scheduled segment."""
        tail = self._tail
        return None if tail is None else (tail.number, tail.start_s, tail.segment)

    @property
    def current(self) -> tuple[int, float, Segment] | None:
        """(index, start s, segment) being flown at the last setpoint_at call."""
        last = self._last
        return None if last is None else (last.number, last.start_s, last.segment)

    def pending(self) -> int:
        """Segments scheduled and not yet finished."""
        with self._lock:
            return len(self._queue)

    # ------------------------------------------------------------------ output
    def setpoint_at(self, t_s: float, count_clamp: bool = True) -> Setpoint:
        """The setpoint at vehicle time t_s (non-decreasing across calls).

        count_clamp=False leaves ``clamps`` / ``last_clamp`` to the caller (``count_clamp``): the
        stream's thread does so, so that they change on the loop, as each send is handed back."""
        with self._lock:
            return self._setpoint_at(t_s, count_clamp)

    def peek(self, t_s: float, yaw_rad: float | None = None) -> Setpoint:
        """The setpoint ``setpoint_at(t_s)`` would give now, changing nothing (no segment retired, no
        starvation or clamp counted): for a sender computing ahead. yaw_rad: the heading before t_s
        (velocity mode keeps it when slow; default: the one of the last ``setpoint_at``)."""
        with self._lock:
            item = self._last
            for queued in self._queue:
                if t_s < queued.start_s:
                    break
                item = queued
            if item is None:
                raise ValueError("no segment scheduled yet")
            starved = t_s > item.end_s + 1e-9
            pos, vel, acc = item.segment.state_at(t_s - item.start_s)
            if starved:
                vel, acc = np.zeros(3), np.zeros(3)
            pos, vel, acc, clamped = self._clamp(pos, vel, acc)
            yaw = self._next_yaw(vel, self._yaw if yaw_rad is None else yaw_rad)
            return Setpoint(pos, vel, acc, yaw, clamped, -1 if starved else item.number)

    def count_clamp(self, t_s: float, pos_ned_m: FloatArray) -> None:
        """Count one geofence clamp of the setpoint at t_s (see ``setpoint_at``)."""
        self.clamps += 1
        self.last_clamp = (t_s, pos_ned_m.copy())

    def _setpoint_at(self, t_s: float, count_clamp: bool) -> Setpoint:
        while len(self._queue) > 1 and t_s >= self._queue[1].start_s:
            self._queue.popleft()
        if self._queue and t_s >= self._queue[0].start_s:
            self._last = self._queue[0]
            if t_s >= self._last.end_s and len(self._queue) == 1:
                self._queue.popleft()
        item = self._last
        if item is None:
            raise ValueError("no segment scheduled yet")
        starved = t_s > item.end_s + 1e-9
        self._account_starved(t_s, starved)
        pos, vel, acc = item.segment.state_at(t_s - item.start_s)
        if starved:
            vel, acc = np.zeros(3), np.zeros(3)
        pos, vel, acc, clamped = self._clamp(pos, vel, acc)
        if clamped and count_clamp:
            self.count_clamp(t_s, pos)
        return Setpoint(pos, vel, acc, self._yaw_for(vel), clamped, -1 if starved else item.number)

    def _account_starved(self, t_s: float, starved: bool) -> None:
        if starved:
            if self._starved_since is not None:
                self.starved_s += t_s - self._starved_since
            self._starved_since = t_s
        else:
            self._starved_since = None

    def _clamp(
        self, pos: FloatArray, vel: FloatArray, acc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
        lo, hi = self.fence.lo_ne_m, self.fence.hi_ne_m
        clamped = False
        for k in range(2):
            if pos[k] < lo[k] or pos[k] > hi[k]:
                pos[k] = min(max(pos[k], lo[k]), hi[k])
                vel[k] = 0.0
                acc[k] = 0.0
                clamped = True
        return pos, vel, acc, clamped

    def _yaw_for(self, vel: FloatArray) -> float:
        self._yaw = self._next_yaw(vel, self._yaw)
        return self._yaw

    def _next_yaw(self, vel: FloatArray, yaw_rad: float) -> float:
        if self.yaw_mode == "velocity" and math.hypot(vel[0], vel[1]) > YAW_MIN_SPEED_M_S:
            return math.atan2(vel[1], vel[0])
        return yaw_rad


class GapStats:
    """Vehicle times of sent setpoints -> period statistics (one streaming run at a time).

    ``start_run()`` begins a new run (a gap across runs, e.g. a link loss, is not a stream gap).
    """

    def __init__(self) -> None:
        self.periods_s: list[float] = []
        self.sent = 0
        self.overruns = 0
        self.max_gap_s = 0.0
        self.max_gap_at_s = math.nan
        self._last: float | None = None

    def start_run(self) -> None:
        self._last = None

    def sent_at(self, t_s: float) -> None:
        if self._last is not None:
            gap = t_s - self._last
            self.periods_s.append(gap)
            if gap > self.max_gap_s:
                self.max_gap_s, self.max_gap_at_s = gap, t_s
        self._last = t_s
        self.sent += 1

    def summary(self) -> dict[str, float | int]:
        """count, p50 / p99 / max period (vehicle s)."""
        if not self.periods_s:
            return {
                "sent": self.sent,
                "overruns": self.overruns,
                "period_p50_s": math.nan,
                "period_p99_s": math.nan,
                "max_gap_s": math.nan,
            }
        p = np.asarray(self.periods_s)
        return {
            "sent": self.sent,
            "overruns": self.overruns,
            "period_p50_s": float(np.percentile(p, 50)),
            "period_p99_s": float(np.percentile(p, 99)),
            "max_gap_s": self.max_gap_s,
            "max_gap_at_vehicle_s": self.max_gap_at_s,
        }
