"""Flyable segments of a mission, evaluated at a time since their start (pure).

Every segment is flown at a constant altitude (``down_m`` in local NED, negative above home)
and gives position, velocity and acceleration at any time ``t_s`` since its start; times past
its end give the end state (a segment "holds" its end point):

* :class:`EdgeSegment`: one motion primitive of the lattice, anchored at the node it starts
  from (``start_ne_m`` + the edge's relative trajectory, ``primitives.lattice``);
* :class:`LineSegment`: a straight flight between two points with a trapezoidal speed profile
  (accelerate at ``accel_m_s2`` to ``speed_m_s``, cruise, brake to a stop) -- the transit to the
  first node and the return home. :func:`line_energy_j` is its energy under a power model in
  closed form, the figure the energy monitor reserves for the return;
* :class:`HoldSegment`: hover at a point.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from companion.core.energy import PowerModel
from primitives.lattice import Lattice

FloatArray = npt.NDArray[np.float64]


class State3(NamedTuple):
    """Position (m), velocity (m/s) and acceleration (m/s^2), each (3,) local NED."""

    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    acc_ned_m_s2: FloatArray


class Segment(Protocol):
    """Anything flyable: a duration and the state at a time since the start."""

    kind: str
    duration_s: float

    def state_at(self, t_s: float) -> State3: ...

    @property
    def end_ne_m(self) -> FloatArray: ...


class EdgeSegment:
    """Lattice edge ``edge_id`` flown from the node at ``start_ne_m`` (north, east m) at ``down_m``."""

    kind = "edge"

    def __init__(self, lattice: Lattice, edge_id: int, start_ne_m: npt.ArrayLike, down_m: float) -> None:
        if lattice.dims != 2:
            raise ValueError(f"flight needs a 2-D lattice, got {lattice.dims}-D")
        self.lattice = lattice
        self.edge_id = int(edge_id)
        self.start_ne_m = np.asarray(start_ne_m, dtype=np.float64).reshape(2).copy()
        self.down_m = float(down_m)
        self.duration_s = float(lattice.duration_s[self.edge_id])
        self.end_vertex = int(lattice.edge_to[self.edge_id])
        self._end = self.start_ne_m + lattice.displacement_m(self.edge_id)[0]

    @property
    def end_ne_m(self) -> FloatArray:
        return self._end.copy()

    def state_at(self, t_s: float) -> State3:
        p, v, a, _ = self.lattice.evaluate(self.edge_id, np.array([t_s]), clip=True)
        pos = np.array([self.start_ne_m[0] + p[0, 0, 0], self.start_ne_m[1] + p[0, 0, 1], self.down_m])
        return State3(pos, np.array([v[0, 0, 0], v[0, 0, 1], 0.0]), np.array([a[0, 0, 0], a[0, 0, 1], 0.0]))


class _Profile(NamedTuple):
    peak_m_s: float
    accel_s: float
    cruise_s: float


def _profile(distance_m: float, speed_m_s: float, accel_m_s2: float) -> _Profile:
    """Trapezoidal (or triangular, when too short to reach speed) profile over distance_m."""
    peak = min(speed_m_s, math.sqrt(max(distance_m, 0.0) * accel_m_s2))
    if peak <= 0:
        return _Profile(0.0, 0.0, 0.0)
    t_acc = peak / accel_m_s2
    cruise = max(distance_m - peak * t_acc, 0.0) / peak
    return _Profile(peak, t_acc, cruise)


class LineSegment:
    """Straight flight from start to end (north, east m) at down_m, from rest to rest."""

    kind = "line"

    def __init__(
        self,
        start_ne_m: npt.ArrayLike,
        end_ne_m: npt.ArrayLike,
        down_m: float,
        speed_m_s: float,
        accel_m_s2: float,
    ) -> None:
        if not (speed_m_s > 0 and accel_m_s2 > 0):
            raise ValueError(f"speed_m_s and accel_m_s2 must be > 0, got {speed_m_s!r}, {accel_m_s2!r}")
        self.start_ne_m = np.asarray(start_ne_m, dtype=np.float64).reshape(2).copy()
        self._end = np.asarray(end_ne_m, dtype=np.float64).reshape(2).copy()
        self.down_m = float(down_m)
        delta = self._end - self.start_ne_m
        self.distance_m = float(np.hypot(delta[0], delta[1]))
        self._dir = delta / self.distance_m if self.distance_m > 0 else np.zeros(2)
        self._accel = float(accel_m_s2)
        self._prof = _profile(self.distance_m, float(speed_m_s), self._accel)
        self.duration_s = 2 * self._prof.accel_s + self._prof.cruise_s

    @property
    def end_ne_m(self) -> FloatArray:
        return self._end.copy()

    def state_at(self, t_s: float) -> State3:
        s, v, a = self._along(min(max(t_s, 0.0), self.duration_s))
        ne = self.start_ne_m + s * self._dir
        if t_s >= self.duration_s:
            ne, v, a = self._end, 0.0, 0.0
        return State3(
            np.array([ne[0], ne[1], self.down_m]),
            np.array([*(v * self._dir), 0.0]),
            np.array([*(a * self._dir), 0.0]),
        )

    def _along(self, t: float) -> tuple[float, float, float]:
        """Distance, speed and acceleration along the line at t (clipped to the segment)."""
        peak, ta, tc = self._prof
        acc = self._accel
        if t < ta:
            return 0.5 * acc * t * t, acc * t, acc
        d_acc = 0.5 * peak * ta
        if t < ta + tc:
            return d_acc + peak * (t - ta), peak, 0.0
        td = min(t - ta - tc, ta)
        return d_acc + peak * tc + peak * td - 0.5 * acc * td * td, peak - acc * td, -acc


class HoldSegment:
    """Hover at (north, east, down) for duration_s (inf: until replaced)."""

    kind = "hold"

    def __init__(self, ne_m: npt.ArrayLike, down_m: float, duration_s: float = math.inf) -> None:
        self._ne = np.asarray(ne_m, dtype=np.float64).reshape(2).copy()
        self.down_m = float(down_m)
        self.duration_s = float(duration_s)

    @property
    def end_ne_m(self) -> FloatArray:
        return self._ne.copy()

    def state_at(self, t_s: float) -> State3:
        return State3(np.array([self._ne[0], self._ne[1], self.down_m]), np.zeros(3), np.zeros(3))


def line_energy_j(
    distance_m: npt.ArrayLike, speed_m_s: float, accel_m_s2: float, power: PowerModel
) -> FloatArray:
    """Energy (...) J of LineSegment flights over distances (...) m, in closed form.

    P = hover + accel_w * |a| + drag * |v|^3 integrated over the accelerate / cruise / brake phases.
    """
    d = np.maximum(np.asarray(distance_m, dtype=np.float64), 0.0)
    peak = np.minimum(speed_m_s, np.sqrt(d * accel_m_s2))
    t_acc = peak / accel_m_s2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cruise = np.where(peak > 0, np.maximum(d - peak * t_acc, 0.0) / np.where(peak > 0, peak, 1.0), 0.0)
    total_s = 2 * t_acc + t_cruise
    drag = power.drag_w_per_m3_s3 * (2 * accel_m_s2**3 * t_acc**4 / 4.0 + peak**3 * t_cruise)
    return np.asarray(
        power.hover_w * total_s + power.accel_w_per_m_s2 * accel_m_s2 * 2 * t_acc + drag, dtype=np.float64
    )
