"""The fence built from a search area (pure): shape, margin, home, no-fly rectangles, geodetic items, and the
mission file's geofence / mavlink keys."""

from __future__ import annotations

import numpy as np
import pytest

from companion.core.frames import GridSpec, geodetic_to_ned
from companion.mavlink.fence import (
    CMD_FENCE_POLYGON_VERTEX_EXCLUSION,
    CMD_FENCE_POLYGON_VERTEX_INCLUSION,
    FencePlanError,
    convex_hull,
    fence_action_param,
    local_origin,
    no_fly_rectangles,
    plan_fence,
)
from companion.mission.config.mission_config import MissionConfigError, mission_from_mapping

GRID = GridSpec((10, 20), 5.0, (20.0, -50.0))  # 50 m north x 100 m east, south-west corner (20, -50)


def test_inclusion_holds_area_margin_and_home() -> None:
    plan = plan_fence(GRID, 10.0, (0.0, 0.0))
    assert plan.exclusions_ne_m == ()
    for p in [(20.0, -50.0), (70.0, 50.0), (10.5, -59.5), (79.5, 59.5), (0.0, 0.0), (-9.5, 9.5)]:
        assert plan.contains(p), p
    for p in [(81.0, 0.0), (45.0, 61.0), (-11.0, 0.0), (0.0, 45.0), (5.0, -58.0)]:
        assert not plan.contains(p), p
    assert len(plan.inclusion_ne_m) <= 8


def test_convex_hull_drops_inner_and_collinear_points() -> None:
    hull = convex_hull([(0, 0), (2, 0), (1, 0), (2, 2), (0, 2), (1, 1)])
    assert sorted(hull) == [(0.0, 0.0), (0.0, 2.0), (2.0, 0.0), (2.0, 2.0)]


def test_no_fly_cells_become_exact_rectangles() -> None:
    rng = np.random.default_rng(4)
    mask = rng.random((9, 11)) < 0.3
    rects = no_fly_rectangles(mask)
    cover = np.zeros_like(mask, dtype=int)
    for r0, c0, r1, c1 in rects:
        cover[r0:r1, c0:c1] += 1
    assert np.array_equal(cover, mask.astype(int))  # every no-fly cell once, nothing else
    block = np.zeros((6, 6), bool)
    block[1:4, 2:5] = True
    assert no_fly_rectangles(block) == [(1, 2, 4, 5)]


def test_exclusions_and_their_items() -> None:
    obstacles = np.zeros(GRID.shape, bool)
    obstacles[2:4, 5:7] = True  # north 30..40, east -25..-15
    plan = plan_fence(GRID, 10.0, (0.0, 0.0), obstacles)
    assert len(plan.exclusions_ne_m) == 1
    assert not plan.contains((35.0, -20.0)) and plan.contains((35.0, -10.0))
    origin = (47.0, 8.0, 400.0)
    items = plan.items(*origin)
    n_inc = len(plan.inclusion_ne_m)
    assert [it.command for it in items] == [CMD_FENCE_POLYGON_VERTEX_INCLUSION] * n_inc + [
        CMD_FENCE_POLYGON_VERTEX_EXCLUSION] * 4
    assert all(it.vertex_count == n_inc for it in items[:n_inc]) and items[-1].vertex_count == 4
    for it, (n, e) in zip(items, [*plan.inclusion_ne_m, *plan.exclusions_ne_m[0]], strict=True):
        back_n, back_e, _ = geodetic_to_ned(it.lat_e7 * 1e-7, it.lon_e7 * 1e-7, 400.0, *origin)
        assert abs(back_n - n) < 0.02 and abs(back_e - e) < 0.02


def test_bad_inputs_are_named() -> None:
    with pytest.raises(FencePlanError, match="margin_m"):
        plan_fence(GRID, 0.0, (0.0, 0.0))
    with pytest.raises(FencePlanError, match="not finite"):
        plan_fence(GRID, 5.0, (float("nan"), 0.0))
    with pytest.raises(FencePlanError, match="shape"):
        plan_fence(GRID, 5.0, (0.0, 0.0), np.zeros((3, 3), bool))
    checker = np.indices(GRID.shape).sum(axis=0) % 2 == 0  # 100 separate cells: more than 256 items
    with pytest.raises(FencePlanError, match="more than the 256"):
        plan_fence(GRID, 5.0, (0.0, 0.0), checker)
    home_blocked = np.zeros((4, 4), bool)
    home_blocked[0, 0] = True
    with pytest.raises(FencePlanError, match="no-fly"):
        plan_fence(GridSpec((4, 4), 5.0, (-2.0, -2.0)), 5.0, (0.0, 0.0), home_blocked)
    with pytest.raises(FencePlanError, match="out of range"):
        local_origin(95.0, 0.0, 0.0, (0.0, 0.0, 0.0))
    with pytest.raises(FencePlanError, match="not one of"):
        fence_action_param("px4", "explode")


def test_action_params_per_flavour() -> None:
    assert fence_action_param("px4", "hold") == ("GF_ACTION", 2)
    assert fence_action_param("ardupilot", "hold") == ("FENCE_ACTION", 4)
    assert fence_action_param("ardupilot", "return") == ("FENCE_ACTION", 1)
    assert local_origin(47.0, 8.0, 400.0, (0.0, 0.0, 0.0)) == (47.0, 8.0, 400.0)


BASE = {"area": {"origin_ne_m": [0, 0], "size_cells": [10, 10], "cell_m": 5.0}, "altitude_m": 30.0,
        "prior": {"uniform": 0.3}}


def test_mission_keys_geofence_and_ids() -> None:
    c = mission_from_mapping(BASE)
    assert c.geofence.enabled and c.geofence.action == "hold"
    assert (c.mavlink.system_id, c.mavlink.component_id) == (245, 191)
    c = mission_from_mapping(
        {**BASE, "geofence": {"margin_m": 30, "action": "land"}, "mavlink": {"system_id": 7}}
    )
    assert c.geofence.margin_m == 30.0 and c.geofence.action == "land" and c.mavlink.system_id == 7
    for bad, what in [
        ({"geofence": {"action": "boom"}}, "geofence: action 'boom'"),
        ({"geofence": {"margin_m": -1}}, "margin_m"),
        ({"geofence": {"margin_m": 3}}, "more than stream.geofence_margin_m"),
        ({"geofence": {"enabled": "yes"}}, "geofence.enabled: must be true or false"),
        ({"geofence": {"radius": 3}}, "unknown key 'geofence.radius'"),
        ({"mavlink": {"system_id": 0}}, "mavlink.system_id: must be >= 1, got 0"),
        ({"mavlink": {"component_id": 256}}, "mavlink.component_id: must be <= 255, got 256"),
    ]:
        with pytest.raises(MissionConfigError, match=what.replace("(", r"\(")):
            mission_from_mapping({**BASE, **bad})
