"""The search area as the autopilot's geofence: which polygons to upload (pure).

Before takeoff the daemon gives the autopilot a fence so that the vehicle stays inside even if
the companion computer dies mid-primitive (the autopilot's own breach failsafe then flies it):

* one **inclusion** polygon: the convex hull of the search area grown by ``margin_m`` and of a
  square of half-side ``margin_m`` around home, so the takeoff, the transit and the return
  home are inside too;
* one **exclusion** rectangle per block of no-fly cells (the mission's obstacles, merged into
  as few axis-aligned rectangles as a greedy row/column sweep finds).

:func:`plan_fence` builds the polygons in local NED metres; :meth:`FencePlan.items` turns them
into MISSION_ITEM_INT fields (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION, param1
the vertex count, x / y in 1e-7 degrees, MAV_FRAME_GLOBAL_INT) with the frame conversion of
:mod:`companion.core.frames`, as MAVSDK and QGroundControl upload them. The fence action names
map to each flavour's parameter (PX4 ``GF_ACTION``, ArduPilot ``FENCE_ACTION``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.core.frames import GridSpec, ned_to_geodetic

CMD_FENCE_POLYGON_VERTEX_INCLUSION = 5001
CMD_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_FRAME_GLOBAL_INT = 5
MAX_FENCE_ITEMS = 256  # what PX4 and the SITL stub store (MAV_MISSION_NO_SPACE beyond)
FENCE_ACTIONS = ("hold", "return", "land", "warn")
PX4_GF_ACTION = {"warn": 1, "hold": 2, "return": 3, "land": 5}
ARDUPILOT_FENCE_ACTION = {"warn": 0, "return": 1, "land": 2, "hold": 4}

NE = tuple[float, float]


class FencePlanError(ValueError):
    """A fence that cannot be built or uploaded (too many no-fly blocks, bad margin, bad home)."""


@dataclass(frozen=True)
class FenceItem:
    """One MISSION_ITEM_INT of a fence list (the fields that vary; frame MAV_FRAME_GLOBAL_INT)."""

    command: int
    vertex_count: int
    lat_e7: int
    lon_e7: int


@dataclass(frozen=True)
class FencePlan:
    """The polygons to upload, local NED (north, east) m, counter-clockwise, not closed."""

    inclusion_ne_m: tuple[NE, ...]
    exclusions_ne_m: tuple[tuple[NE, ...], ...] = ()

    @property
    def n_items(self) -> int:
        return len(self.inclusion_ne_m) + sum(len(p) for p in self.exclusions_ne_m)

    def items(self, origin_lat_deg: float, origin_lon_deg: float, origin_alt_m: float) -> list[FenceItem]:
        """The upload list: the inclusion polygon's vertices, then each exclusion's.

        origin_*: the geodetic position of the local NED origin (see :func:`local_origin`).
        """
        out: list[FenceItem] = []
        polygons = [(CMD_FENCE_POLYGON_VERTEX_INCLUSION, self.inclusion_ne_m)]
        polygons += [(CMD_FENCE_POLYGON_VERTEX_EXCLUSION, p) for p in self.exclusions_ne_m]
        for command, vertices in polygons:
            for n, e in vertices:
                lat, lon, _ = ned_to_geodetic(n, e, 0.0, origin_lat_deg, origin_lon_deg, origin_alt_m)
                out.append(FenceItem(command, len(vertices), round(lat * 1e7), round(lon * 1e7)))
        return out

    def contains(self, p_ne_m: NE) -> bool:
        """Whether a point is inside the inclusion polygon and outside every exclusion."""
        return point_in_polygon(p_ne_m, self.inclusion_ne_m) and not any(
            point_in_polygon(p_ne_m, x) for x in self.exclusions_ne_m
        )


def convex_hull(points: Sequence[NE]) -> tuple[NE, ...]:
    """The convex hull, counter-clockwise (north = x, east = y), without collinear points."""
    pts = sorted(set((float(p[0]), float(p[1])) for p in points))
    if len(pts) < 3:
        return tuple(pts)

    def cross(o: NE, a: NE, b: NE) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[NE] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[NE] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return tuple(lower[:-1] + upper[:-1])


def point_in_polygon(p_ne_m: NE, vertices: Sequence[NE]) -> bool:
    """Ray casting (even-odd); points on an edge may go either way."""
    n, e = p_ne_m
    inside = False
    for i in range(len(vertices)):
        (n1, e1), (n2, e2) = vertices[i], vertices[(i + 1) % len(vertices)]
        if (e1 > e) != (e2 > e) and n < n1 + (e - e1) * (n2 - n1) / (e2 - e1):
            inside = not inside
    return inside


def _rect(n0: float, e0: float, n1: float, e1: float) -> tuple[NE, ...]:
    return ((n0, e0), (n1, e0), (n1, e1), (n0, e1))


def no_fly_rectangles(mask: npt.ArrayLike) -> list[tuple[int, int, int, int]]:
    """Cover the True cells of a (rows, cols) mask exactly with rectangles (r0, c0, r1, c1), stops
    exclusive: each grows along its row, then down as far as the same columns are all True."""
    m = np.array(mask, dtype=bool)
    if m.ndim != 2:
        raise FencePlanError(f"no-fly mask must be 2-D (rows, cols), got shape {m.shape}")
    left = m.copy()
    rects = []
    for r in range(m.shape[0]):
        c = 0
        while c < m.shape[1]:
            if not left[r, c]:
                c += 1
                continue
            c1 = c
            while c1 < m.shape[1] and left[r, c1]:
                c1 += 1
            r1 = r + 1
            while r1 < m.shape[0] and left[r1, c:c1].all():
                r1 += 1
            left[r:r1, c:c1] = False
            rects.append((r, c, r1, c1))
            c = c1
    return rects


def plan_fence(
    grid: GridSpec, margin_m: float, home_ne_m: NE, obstacles: npt.ArrayLike | None = None
) -> FencePlan:
    """The fence of a search (see the module docstring); FencePlanError when it does not fit.

    Args:
        grid: the search area (rows along north, cols along east, origin its south-west corner).
        margin_m: how far beyond the area (and around home) the vehicle may go, m (> 0).
        home_ne_m: home (north, east) in local NED, m.
        obstacles: (rows, cols) bool no-fly cells, or None.
    """
    if not (math.isfinite(margin_m) and margin_m > 0):
        raise FencePlanError(f"geofence margin_m must be a positive number of metres, got {margin_m!r}")
    hn, he = (float(v) for v in home_ne_m)
    if not (math.isfinite(hn) and math.isfinite(he)):
        raise FencePlanError(f"home position {home_ne_m!r} is not finite")
    n0, e0 = (float(v) for v in grid.origin_ne_m)
    size_n, size_e = grid.size_m
    m = margin_m
    corners = _rect(n0 - m, e0 - m, n0 + size_n + m, e0 + size_e + m)
    corners += _rect(hn - m, he - m, hn + m, he + m)
    exclusions: list[tuple[NE, ...]] = []
    if obstacles is not None:
        mask = np.asarray(obstacles, dtype=bool)
        if mask.shape != tuple(grid.shape):
            raise FencePlanError(f"no-fly mask shape {mask.shape} is not the area's {tuple(grid.shape)}")
        c = grid.cell_m
        for r0, c0, r1, c1 in no_fly_rectangles(mask):
            exclusions.append(_rect(n0 + r0 * c, e0 + c0 * c, n0 + r1 * c, e0 + c1 * c))
    plan = FencePlan(convex_hull(corners), tuple(exclusions))
    if plan.n_items > MAX_FENCE_ITEMS:
        raise FencePlanError(
            f"the fence needs {plan.n_items} items ({len(exclusions)} no-fly rectangles), more than the "
            f"{MAX_FENCE_ITEMS} an autopilot stores"
        )
    if plan.exclusions_ne_m and not plan.contains((hn, he)):
        raise FencePlanError(f"home ({hn:.1f}, {he:.1f}) m is inside a no-fly zone")
    return plan


def local_origin(home_lat_deg: float, home_lon_deg: float, home_alt_amsl_m: float,
                 home_ned_m: Sequence[float]) -> tuple[float, float, float]:
    """The geodetic position of the local NED origin, from HOME_POSITION (home's lat/lon/alt and its
    local NED position); FencePlanError when home is not a real position."""
    values = (home_lat_deg, home_lon_deg, home_alt_amsl_m, *home_ned_m)
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise FencePlanError(f"home position not usable for a fence: {values!r}")
    if not (-90.0 < home_lat_deg < 90.0 and -180.0 <= home_lon_deg <= 180.0):
        raise FencePlanError(f"home latitude / longitude out of range: {home_lat_deg!r}, {home_lon_deg!r}")
    n, e, d = (float(v) for v in home_ned_m)
    return ned_to_geodetic(-n, -e, -d, home_lat_deg, home_lon_deg, home_alt_amsl_m)


def fence_action_param(autopilot: str, action: str) -> tuple[str, int]:
    """The flavour's fence-action parameter and its value: ("GF_ACTION", 2) for PX4 hold."""
    if action not in FENCE_ACTIONS:
        raise FencePlanError(f"geofence action {action!r} is not one of {', '.join(FENCE_ACTIONS)}")
    if autopilot == "px4":
        return "GF_ACTION", PX4_GF_ACTION[action]
    if autopilot == "ardupilot":
        return "FENCE_ACTION", ARDUPILOT_FENCE_ACTION[action]
    raise FencePlanError(f"no fence-action parameter known for autopilot {autopilot!r}")
