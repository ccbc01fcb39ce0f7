"""A clock that follows the vehicle's time stamps, so a SITL running K times faster just works (pure).

Every telemetry message of an autopilot carries its boot time (``time_boot_ms`` /
``time_usec``). :class:`VehicleClock` is fed ``(vehicle_s, wall_s)`` pairs -- the stamp and the
local monotonic time it arrived -- and estimates ``vehicle_s = rate * wall_s + offset``:

* ``rate`` (vehicle seconds per wall second: 1 on a real vehicle, K for ``--speedup K``) is the
  least-squares slope over the last ``window_s`` of wall time, one sample per ``bucket_s``;
* ``offset`` follows the *least delayed* sample of the last ``offset_window_s`` (a message can
  arrive late, never early), so the estimate is the upper envelope of the recent stamps rather
  than their average; the short window lets it recover within that time when the vehicle's
  clock stalls (a loaded SITL falling behind its speedup).

Between messages the time is extrapolated at the measured rate. :meth:`VehicleClock.now_s`
never goes backwards, except after :meth:`reset` -- done automatically when the vehicle
restarted and its clock began again at 0: a stamp more than ``reboot_jump_s`` behind the newest,
or, after :meth:`expect_discontinuity` (the link was lost), the first stamp that is behind.
Time passed in as arguments: no clocks are read here.
"""

from __future__ import annotations

import collections
import math

# time_usec values at or above this are UNIX-epoch stamps (after 2001), not time since boot.
EPOCH_USEC_THRESHOLD = 1_000_000_000_000_000
# Messages stamped with the time they describe *now*. Others carry older times (HOME_POSITION:
# when home was set; GPS_RAW_INT: the fix time, UNIX time on some autopilots) and would
# mislead the clock.
CLOCK_MESSAGES = frozenset({"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                            "SYSTEM_TIME", "SCALED_IMU", "HIGHRES_IMU", "SCALED_PRESSURE", "ODOMETRY"})


def stamp_of(msg: object) -> float | None:
    """Vehicle boot time (s) of a decoded message of a ``CLOCK_MESSAGES`` type, else None.

    Uses ``time_boot_ms``, else ``time_usec`` when it counts from boot (below
    ``EPOCH_USEC_THRESHOLD``; several messages may carry UNIX time there instead).
    """
    get_type = getattr(msg, "get_type", None)
    if get_type is None or get_type() not in CLOCK_MESSAGES:
        return None
    ms = getattr(msg, "time_boot_ms", None)
    if isinstance(ms, int):
        return ms * 1e-3
    us = getattr(msg, "time_usec", None)
    if isinstance(us, int) and 0 < us < EPOCH_USEC_THRESHOLD:
        return us * 1e-6
    return None


class VehicleClock:
    """Maps local monotonic wall seconds to vehicle seconds (see the module docstring).

    Args:
        window_s: wall-time span of samples the rate is fitted over, s (> 0).
        bucket_s: one sample is kept per bucket of this wall duration, s (> 0).
        min_fit_span_s: the rate is fitted only once samples span this much wall time, s;
            before that ``prior_rate`` is used.
        offset_window_s: wall-time span of recent samples the offset envelope is taken over, s.
        reboot_jump_s: a stamp this far (vehicle s) behind the newest one resets the clock.
        prior_rate: rate assumed before the first fit (and after a reset, the last fitted rate).
    """

    def __init__(self, window_s: float = 5.0, bucket_s: float = 0.05, min_fit_span_s: float = 0.3,
                 offset_window_s: float = 0.5, reboot_jump_s: float = 1.0, prior_rate: float = 1.0) -> None:
        checks = (("window_s", window_s), ("bucket_s", bucket_s), ("min_fit_span_s", min_fit_span_s),
                  ("offset_window_s", offset_window_s), ("reboot_jump_s", reboot_jump_s),
                  ("prior_rate", prior_rate))
        for name, value in checks:
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"VehicleClock.{name} must be a positive finite number, got {value!r}")
        if min_fit_span_s >= window_s:
            raise ValueError(f"VehicleClock.min_fit_span_s ({min_fit_span_s}) must be less than "
                             f"window_s ({window_s})")
        self.window_s = window_s
        self.bucket_s = bucket_s
        self.min_fit_span_s = min_fit_span_s
        self.offset_window_s = offset_window_s
        self.reboot_jump_s = reboot_jump_s
        self.rate = prior_rate
        self.resets = 0
        self._samples: collections.deque[tuple[float, float]] = collections.deque()
        self._pending: tuple[float, float] | None = None
        self._bucket_start_s = -math.inf
        self._offset = 0.0
        self._newest_v = -math.inf
        self._last_out = 0.0
        self._gap = False

    @property
    def synced(self) -> bool:
        """Whether at least one stamp has been observed since the last reset."""
        return self._pending is not None

    def reset(self) -> None:
        """Forget every sample (the vehicle restarted); keeps the last rate as the prior."""
        self._samples.clear()
        self._pending = None
        self._bucket_start_s = -math.inf
        self._offset = 0.0
        self._newest_v = -math.inf
        self._last_out = 0.0
        self._gap = False
        self.resets += 1

    def expect_discontinuity(self) -> None:
        """The link was lost: the vehicle may restart meanwhile, so the next stamp that is behind
        the newest one (by any amount) resets the clock."""
        self._gap = True

    def observe(self, vehicle_s: float, wall_s: float) -> bool:
        """Fold in one stamp (vehicle s) that arrived at wall_s; True when it caused a reset (reboot).

        Non-finite or negative stamps are ignored.
        """
        if not (math.isfinite(vehicle_s) and vehicle_s >= 0 and math.isfinite(wall_s)):
            return False
        rebooted = False
        behind_s = self._newest_v - vehicle_s
        if self.synced and (behind_s > self.reboot_jump_s or (self._gap and behind_s > 0)):
            self.reset()
            rebooted = True
        self._gap = False
        self._newest_v = max(self._newest_v, vehicle_s)
        if self._pending is None or wall_s - self._bucket_start_s >= self.bucket_s:
            if self._pending is not None:
                self._commit(self._pending)
            self._pending = (wall_s, vehicle_s)
            self._bucket_start_s = wall_s
            self._offset = self._envelope()
        else:
            pw, pv = self._pending
            if vehicle_s - self.rate * wall_s > pv - self.rate * pw:
                self._pending = (wall_s, vehicle_s)
            self._offset = max(self._offset, vehicle_s - self.rate * wall_s)
        return rebooted

    def now_s(self, wall_s: float) -> float:
        """Vehicle time (s) at wall_s: 0.0 before any stamp; never decreasing until a reset."""
        if self._pending is None:
            return self._last_out
        raw = self.rate * wall_s + self._offset
        if raw > self._last_out:
            self._last_out = raw
        return self._last_out

    def wall_duration_s(self, vehicle_dt_s: float) -> float:
        """Wall seconds that vehicle_dt_s vehicle seconds take at the current rate."""
        return vehicle_dt_s / self.rate

    def _commit(self, sample: tuple[float, float]) -> None:
        self._samples.append(sample)
        while self._samples and sample[0] - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        if len(self._samples) >= 3 and sample[0] - self._samples[0][0] >= self.min_fit_span_s:
            self._fit_rate()

    def _fit_rate(self) -> None:
        n = len(self._samples)
        mw = sum(w for w, _ in self._samples) / n
        mv = sum(v for _, v in self._samples) / n
        sww = sum((w - mw) ** 2 for w, _ in self._samples)
        if sww <= 0:
            return
        slope = sum((w - mw) * (v - mv) for w, v in self._samples) / sww
        if math.isfinite(slope) and slope > 0:
            self.rate = slope

    def _envelope(self) -> float:
        """Largest offset v - rate * w over the recent samples and the pending one."""
        best = -math.inf
        if self._pending is not None:
            best = self._pending[1] - self.rate * self._pending[0]
        since_s = self._bucket_start_s - self.offset_window_s
        for w, v in reversed(self._samples):
            if w < since_s:
                break
            best = max(best, v - self.rate * w)
        return best
