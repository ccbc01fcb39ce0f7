"""Geofence geometry (pure): polygons, circles, inclusion rules, limits, item lists."""

from __future__ import annotations

import math

import pytest

from companion.core.frames import ned_to_geodetic
from sitl_stub.geofence import (
    CMD_CIRCLE_EXCLUSION,
    CMD_CIRCLE_INCLUSION,
    CMD_POLYGON_EXCLUSION,
    CMD_POLYGON_INCLUSION,
    CMD_RETURN_POINT,
    Circle,
    Fence,
    FenceError,
    FenceVertex,
    Polygon,
    fence_from_items,
    point_in_polygon,
    stop_point,
)

ORIGIN = (47.397742, 8.545594, 488.0)
SQUARE = ((-50.0, -50.0), (-50.0, 50.0), (50.0, 50.0), (50.0, -50.0))
L_SHAPE = ((0.0, 0.0), (0.0, 30.0), (10.0, 30.0), (10.0, 10.0), (30.0, 10.0), (30.0, 0.0))


def vertex(cmd: int, param1: float, n: float, e: float) -> FenceVertex:
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *ORIGIN)
    return FenceVertex(cmd, param1, lat, lon)


@pytest.mark.parametrize(
    ("p", "inside"),
    [((0.0, 0.0), True), ((49.9, -49.9), True), ((50.0, 0.0), True), ((50.1, 0.0), False), ((0, -60), False)],
)
def test_point_in_square(p: tuple[float, float], inside: bool) -> None:
    assert point_in_polygon(p, SQUARE) is inside


def test_point_in_a_concave_polygon() -> None:
    assert point_in_polygon((5.0, 25.0), L_SHAPE) and point_in_polygon((25.0, 5.0), L_SHAPE)
    assert not point_in_polygon((20.0, 20.0), L_SHAPE)  # the notch
    assert not point_in_polygon((-1.0, 5.0), L_SHAPE)


def test_exclusion_zones_and_the_inclusion_rules() -> None:
    a = Polygon(SQUARE, inclusion=True)
    b = Circle((100.0, 0.0), 60.0, inclusion=True)  # overlaps the square's north edge
    hole = Circle((0.0, 0.0), 10.0, inclusion=False)
    px4 = Fence((a,), (b, hole), inclusion_rule="any")
    apm = Fence((a,), (b, hole), inclusion_rule="all")
    assert px4.violation((30.0, 0.0), 10.0) == ""  # in the square only: enough for PX4
    assert apm.violation((30.0, 0.0), 10.0) == "outside the inclusion fence"  # ArduPilot wants both
    assert apm.violation((45.0, 0.0), 10.0) == ""  # in both
    assert "exclusion circle" in px4.violation((5.0, 0.0), 10.0)
    assert px4.violation((0.0, 200.0), 10.0) == "outside the inclusion fence"
    assert Fence().violation((1e4, 1e4), 1e3) == "" and Fence().empty


def test_altitude_and_home_radius_limits() -> None:
    f = Fence(max_alt_m=100.0, home_radius_m=300.0)
    assert not f.empty and f.violation((0.0, 0.0), 99.0) == ""
    assert "altitude" in f.violation((0.0, 0.0), 101.0)
    assert "from home" in f.violation((250.0, 0.0), 10.0, home_ne_m=(-100.0, 0.0))


def test_stop_point_is_where_the_hold_controller_stops() -> None:
    assert stop_point((10.0, 0.0), (5.0, -2.0), 1.0) == (15.0, -2.0)


def test_items_build_polygons_circles_and_the_return_point() -> None:
    items = [vertex(CMD_POLYGON_INCLUSION, 4, n, e) for n, e in SQUARE]
    items += [vertex(CMD_POLYGON_EXCLUSION, 3, n, e) for n, e in ((0, 0), (0, 10), (10, 0))]
    items += [vertex(CMD_CIRCLE_EXCLUSION, 5.0, -30, -30), vertex(CMD_CIRCLE_INCLUSION, 500.0, 0, 0)]
    items.append(vertex(CMD_RETURN_POINT, 0, 1, 2))
    fence = fence_from_items(items, ORIGIN)
    assert [len(p.vertices_ne_m) for p in fence.polygons] == [4, 3]
    assert [p.inclusion for p in fence.polygons] == [True, False]
    assert [(c.inclusion, c.radius_m) for c in fence.circles] == [(False, 5.0), (True, 500.0)]
    n, e = fence.polygons[0].vertices_ne_m[2]
    assert n == pytest.approx(50.0, abs=1e-3) and e == pytest.approx(50.0, abs=1e-3)
    assert fence.return_point_ne_m == pytest.approx((1.0, 2.0), abs=1e-3)
    assert fence.violation((2.0, 2.0), 5.0) == "inside exclusion polygon 1"
    assert fence.violation((20.0, 20.0), 5.0) == ""


@pytest.mark.parametrize(
    ("items", "seq", "words"),
    [
        ([vertex(CMD_POLYGON_INCLUSION, 2, 0, 0), vertex(CMD_POLYGON_INCLUSION, 2, 1, 1)], 0, "vertex count"),
        ([vertex(CMD_POLYGON_INCLUSION, 4, 0, 0), vertex(CMD_POLYGON_INCLUSION, 4, 1, 1)], 0, "past the end"),
        (
            [
                vertex(CMD_POLYGON_INCLUSION, 3, 0, 0),
                vertex(CMD_POLYGON_EXCLUSION, 3, 1, 1),
                vertex(CMD_POLYGON_INCLUSION, 3, 2, 2),
            ],
            1,
            "expected vertex 2 of 3",
        ),
        ([vertex(CMD_CIRCLE_INCLUSION, -5.0, 0, 0)], 0, "radius"),
        ([vertex(CMD_CIRCLE_INCLUSION, math.nan, 0, 0)], 0, "radius"),
        ([FenceVertex(CMD_CIRCLE_INCLUSION, 5.0, 91.0, 0.0)], 0, "latitude"),
        ([FenceVertex(CMD_CIRCLE_INCLUSION, 5.0, -47.0, 8.0)], 0, "km from home"),
        ([FenceVertex(16, 5.0, 47.0, 8.0)], 0, "not a MAV_CMD_NAV_FENCE"),
    ],
)
def test_malformed_item_lists_are_refused_naming_the_item(
    items: list[FenceVertex], seq: int, words: str
) -> None:
    with pytest.raises(FenceError, match=words) as info:
        fence_from_items(items, ORIGIN)
    assert info.value.seq == seq and str(info.value).startswith(f"fence item {seq}:")
