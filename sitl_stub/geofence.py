"""Geofence geometry: inclusion / exclusion polygons and circles in local NED (pure).

A :class:`Fence` is what the autopilot enforces: the polygons and circles a ground station
uploaded with the mission protocol (mission_type FENCE), plus the flavour's own limits
(ArduPilot's FENCE_TYPE altitude and home-circle bits). :func:`fence_from_items` builds it
from uploaded items (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION/EXCLUSION 5001/5002, where
param1 is the polygon's vertex count and consecutive items form one polygon;
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION/EXCLUSION 5003/5004, param1 the radius in metres;
MAV_CMD_NAV_FENCE_RETURN_POINT 5000 is kept but not enforced), refusing malformed lists
with a :class:`FenceError` naming the item.

Rules (as PX4 and ArduPilot): a position is outside the fence when it is inside any
exclusion zone, or when inclusion zones exist and it is inside none of them (PX4, ``any``)
or outside one of them (ArduPilot, ``all``). :func:`stop_point` is where a vehicle moving
at a velocity comes to rest under the hold controller: the autopilot checks that point,
not the current position, so that its failsafe stops the vehicle inside the fence
(PX4's GF_PREDICT).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from companion.core.frames import geodetic_to_ned

CMD_RETURN_POINT = 5000
CMD_POLYGON_INCLUSION, CMD_POLYGON_EXCLUSION = 5001, 5002
CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION = 5003, 5004
FENCE_COMMANDS = frozenset(
    {
        CMD_RETURN_POINT,
        CMD_POLYGON_INCLUSION,
        CMD_POLYGON_EXCLUSION,
        CMD_CIRCLE_INCLUSION,
        CMD_CIRCLE_EXCLUSION,
    }
)
MAX_VERTICES = 256
MAX_RADIUS_M = 100_000.0

NE = tuple[float, float]


class FenceError(ValueError):
    """A fence item list that cannot be enforced; ``seq`` is the offending item's index."""

    def __init__(self, seq: int, reason: str) -> None:
        super().__init__(f"fence item {seq}: {reason}")
        self.seq = seq


@dataclass(frozen=True)
class Polygon:
    """A simple polygon; vertices_ne_m: (north, east) from home, m, in order (not closed)."""

    vertices_ne_m: tuple[NE, ...]
    inclusion: bool

    def contains(self, p_ne_m: NE) -> bool:
        return _in_edges(p_ne_m[0], p_ne_m[1], self._edges)

    @functools.cached_property
    def _edges(self) -> tuple[Edge, ...]:
        """The edges' coefficients, computed once (the fence is checked 25x per vehicle second)."""
        return _edges_of(self.vertices_ne_m)


@dataclass(frozen=True)
class Circle:
    """A circle of radius_m around centre_ne_m (north, east from home, m)."""

    centre_ne_m: NE
    radius_m: float
    inclusion: bool

    def contains(self, p_ne_m: NE) -> bool:
        return math.hypot(p_ne_m[0] - self.centre_ne_m[0], p_ne_m[1] - self.centre_ne_m[1]) <= self.radius_m


@dataclass(frozen=True)
class Fence:
    """The zones and limits one vehicle enforces (an empty fence allows everything).

    Attributes:
        polygons / circles: uploaded zones.
        inclusion_rule: "any" (PX4: inside at least one inclusion zone) or "all" (ArduPilot).
        max_alt_m: highest altitude above home, m (inf: none).
        home_radius_m: largest horizontal distance from home, m (inf: none).
        return_point_ne_m: ArduPilot's fence return point, if uploaded (not enforced).
    """

    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()
    inclusion_rule: str = "any"
    max_alt_m: float = math.inf
    home_radius_m: float = math.inf
    return_point_ne_m: NE | None = None

    @property
    def zones(self) -> tuple[Polygon | Circle, ...]:
        return (*self.polygons, *self.circles)

    @property
    def empty(self) -> bool:
        return not self.zones and math.isinf(self.max_alt_m) and math.isinf(self.home_radius_m)

    def violation(self, p_ne_m: NE, alt_m: float, home_ne_m: NE = (0.0, 0.0)) -> str:
        """Why a position breaches the fence ('' when it does not)."""
        if alt_m > self.max_alt_m:
            return f"altitude {alt_m:.1f} m above the fence's {self.max_alt_m:g} m"
        dist = math.hypot(p_ne_m[0] - home_ne_m[0], p_ne_m[1] - home_ne_m[1])
        if dist > self.home_radius_m:
            return f"{dist:.0f} m from home, beyond the fence's {self.home_radius_m:g} m"
        inclusions = [z for z in self.zones if z.inclusion]
        for i, z in enumerate(self.zones):
            if not z.inclusion and z.contains(p_ne_m):
                return f"inside exclusion {_kind(z)} {i}"
        if inclusions:
            inside = [z.contains(p_ne_m) for z in inclusions]
            if (self.inclusion_rule == "all" and not all(inside)) or not any(inside):
                return "outside the inclusion fence"
        return ""


def _kind(zone: Polygon | Circle) -> str:
    return "polygon" if isinstance(zone, Polygon) else "circle"


def point_in_polygon(p_ne_m: NE, vertices_ne_m: Sequence[NE]) -> bool:
    """Whether a point is inside a simple polygon (even-odd rule; edges count as inside)."""
    return _in_edges(p_ne_m[0], p_ne_m[1], _edges_of(vertices_ne_m))


# one edge (x1, y1) -> (x2, y2): its east extent +-1e-9 (ylo, yhi), x1, y1, y2, dx, dy, the
# on-edge tolerance of the cross product, and its north extent +-1e-9 (xlo, xhi)
Edge = tuple[float, float, float, float, float, float, float, float, float, float]


def _edges_of(vertices_ne_m: Sequence[NE]) -> tuple[Edge, ...]:
    """The edges' coefficients, sorted by ylo (so that a point's test stops at the first edge above it)."""
    n = len(vertices_ne_m)
    out = []
    for i in range(n):
        (x1, y1), (x2, y2) = vertices_ne_m[i], vertices_ne_m[(i + 1) % n]
        dx, dy = x2 - x1, y2 - y1
        out.append((
            min(y1, y2) - 1e-9, max(y1, y2) + 1e-9, x1, y1, y2, dx, dy,
            1e-9 * max(1.0, math.hypot(dx, dy)), min(x1, x2) - 1e-9, max(x1, x2) + 1e-9,
        ))
    return tuple(sorted(out, key=lambda edge: edge[0]))


def _in_edges(x: float, y: float, edges: tuple[Edge, ...]) -> bool:
    """Even-odd rule, a point on an edge inside. Only edges whose east extent holds y can touch
    or cross the ray, so the others are skipped (the result does not depend on the edge order)."""
    inside = False
    for ylo, yhi, x1, y1, y2, dx, dy, tol, xlo, xhi in edges:
        if ylo > y:
            break  # sorted by ylo: no later edge reaches y
        if y > yhi:
            continue
        if abs(dx * (y - y1) - dy * (x - x1)) <= tol and xlo <= x <= xhi:  # on the edge
            return True
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * dx / dy:
            inside = not inside
    return inside


def stop_point(pos_ne_m: NE, vel_ne_m_s: NE, lookahead_s: float) -> NE:
    """Where the hold controller brings a vehicle at pos moving at vel to rest, m."""
    return (pos_ne_m[0] + vel_ne_m_s[0] * lookahead_s, pos_ne_m[1] + vel_ne_m_s[1] * lookahead_s)


@dataclass(frozen=True)
class FenceVertex:
    """One uploaded fence item in geodetic terms (what the mission protocol carries).

    Attributes:
        command: MAV_CMD_NAV_FENCE_* id. param1: vertex count (polygons) or radius, m
            (circles). lat_deg / lon_deg: the vertex, centre or return point.
    """

    command: int
    param1: float
    lat_deg: float
    lon_deg: float


def fence_from_items(
    items: Sequence[FenceVertex],
    origin: tuple[float, float, float],
    inclusion_rule: str = "any",
) -> Fence:
    """The Fence an uploaded item list describes (FenceError naming the first bad item).

    Args:
        items: the items in upload order.
        origin: (lat deg, lon deg, alt m AMSL) of the local NED origin.
        inclusion_rule: "any" (PX4) or "all" (ArduPilot).
    """
    polygons: list[Polygon] = []
    circles: list[Circle] = []
    return_point: NE | None = None
    i = 0
    while i < len(items):
        it = items[i]
        if it.command not in FENCE_COMMANDS:
            raise FenceError(i, f"command {it.command} is not a MAV_CMD_NAV_FENCE_* command")
        ne = _to_ne(i, it, origin)
        if it.command in (CMD_POLYGON_INCLUSION, CMD_POLYGON_EXCLUSION):
            count = it.param1
            if not (math.isfinite(count) and count == int(count) and 3 <= count <= MAX_VERTICES):
                raise FenceError(i, f"param1 vertex count {count!r} is not an integer in [3, {MAX_VERTICES}]")
            n = int(count)
            if i + n > len(items):
                raise FenceError(
                    i, f"polygon of {n} vertices runs past the end of the list ({len(items)} items)"
                )
            vertices = [ne]
            for j in range(i + 1, i + n):
                other = items[j]
                if other.command != it.command or other.param1 != count:
                    raise FenceError(
                        j, f"expected vertex {j - i + 1} of {n} of the polygon starting at item {i}"
                    )
                vertices.append(_to_ne(j, other, origin))
            polygons.append(Polygon(tuple(vertices), it.command == CMD_POLYGON_INCLUSION))
            i += n
            continue
        if it.command in (CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION):
            r = it.param1
            if not (math.isfinite(r) and 0 < r <= MAX_RADIUS_M):
                raise FenceError(i, f"param1 radius {r!r} m is not in (0, {MAX_RADIUS_M:g}]")
            circles.append(Circle(ne, float(r), it.command == CMD_CIRCLE_INCLUSION))
        else:
            return_point = ne
        i += 1
    return Fence(tuple(polygons), tuple(circles), inclusion_rule, return_point_ne_m=return_point)


def _to_ne(seq: int, it: FenceVertex, origin: tuple[float, float, float]) -> NE:
    lat, lon = it.lat_deg, it.lon_deg
    if not (math.isfinite(lat) and -90 <= lat <= 90 and math.isfinite(lon) and -180 <= lon <= 180):
        raise FenceError(seq, f"({lat!r}, {lon!r}) is not a latitude/longitude")
    n, e, _ = geodetic_to_ned(lat, lon, origin[2], *origin)
    if math.hypot(n, e) > MAX_RADIUS_M:
        raise FenceError(seq, f"point is {math.hypot(n, e) / 1000:.0f} km from home (limit 100 km)")
    return (n, e)
