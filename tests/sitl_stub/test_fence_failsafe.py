"""The autopilot enforces the geofence: breach -> the configured failsafe, stopping inside (pure)."""

from __future__ import annotations

import math

import pytest

from sitl_stub import dynamics as dyn
from sitl_stub.autopilot import ACCEPTED, DENIED, AutopilotConfig, Failsafe, FenceAction
from sitl_stub.geofence import Circle, Fence, Polygon
from sitl_stub.modes import ARDUPILOT, PX4, Flavour
from tests.sitl_stub.test_autopilot import Rig

SQUARE_30 = Polygon(((-30.0, -30.0), (-30.0, 30.0), (30.0, 30.0), (30.0, -30.0)), inclusion=True)
NORTH_5 = dyn.Setpoint(vel_ned_m_s=(5.0, 0.0, 0.0), pos_ned_m=(math.nan, math.nan, -5.0))


def rig(flavour: Flavour = PX4, action: FenceAction = FenceAction.HOLD, **kw: object) -> Rig:
    r = Rig(flavour, AutopilotConfig(fence_action=action, takeoff_alt_m=5.0, **kw))  # type: ignore[arg-type]
    r.ap.set_fence(Fence((SQUARE_30,)))
    r.fly_up()
    r.run(1.0)
    return r


def fly_offboard(r: Rig, setpoint: dyn.Setpoint, seconds: float) -> None:
    r.ap.offer_setpoint(setpoint, r.t)
    if r.ap.mode.name not in ("OFFBOARD", "GUIDED"):
        assert r.mode(r.ap.flavour.offboard_mode) == ACCEPTED
    r.run(seconds, setpoint)


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT])
def test_hold_failsafe_stops_the_vehicle_inside_an_inclusion_fence(flavour: Flavour) -> None:
    r = rig(flavour)
    fly_offboard(r, NORTH_5, 20.0)  # 5 m/s north for 20 s: 100 m, far past the 30 m edge
    assert r.ap.mode.name == flavour.hold_mode and r.ap.failsafe is Failsafe.GEOFENCE
    assert "Geofence breach: outside the inclusion fence, hold" in r.texts()
    assert 25.0 < r.v.pos_ned_m[0] < 30.0 and math.hypot(*r.v.vel_ned_m_s) < 0.05
    assert r.ap.fence_breaches == 1


@pytest.mark.parametrize(
    ("action", "mode"), [(FenceAction.RETURN, "AUTO.RTL"), (FenceAction.LAND, "AUTO.LAND")]
)
def test_return_and_land_failsafes(action: FenceAction, mode: str) -> None:
    r = rig(action=action)
    fly_offboard(r, NORTH_5, 8.0)
    assert r.ap.mode.name == mode and r.ap.failsafe is Failsafe.GEOFENCE
    north = r.v.pos_ned_m[0]
    r.run(10.0)
    assert r.v.pos_ned_m[0] < 30.0  # it never left
    if action is FenceAction.LAND:
        assert r.ap.landed and abs(r.v.pos_ned_m[0] - north) < 5.0
    else:
        assert r.v.altitude_m > 10.0  # climbing to the return altitude, where it stopped


def test_warn_only_and_disabled_fences_let_the_vehicle_out() -> None:
    r = rig(action=FenceAction.WARN)
    fly_offboard(r, NORTH_5, 10.0)
    assert r.ap.mode.name == "OFFBOARD" and r.v.pos_ned_m[0] > 40.0 and "Geofence breach" in r.texts()
    r2 = rig()
    assert r2.ap.enable_fence(False).result == ACCEPTED
    fly_offboard(r2, NORTH_5, 10.0)
    assert r2.ap.mode.name == "OFFBOARD" and r2.v.pos_ned_m[0] > 40.0 and r2.ap.fence_breaches == 0


def test_after_a_hold_the_client_can_fly_back_in_and_a_new_breach_triggers_again() -> None:
    r = rig()
    fly_offboard(r, NORTH_5, 12.0)
    assert r.ap.mode.name == "AUTO.LOITER"
    south = dyn.Setpoint(vel_ned_m_s=(-3.0, 0.0, 0.0), pos_ned_m=(math.nan, math.nan, -5.0))
    fly_offboard(r, south, 5.0)
    assert r.ap.mode.name == "OFFBOARD" and r.v.pos_ned_m[0] < 20.0
    fly_offboard(r, NORTH_5, 15.0)
    assert r.ap.mode.name == "AUTO.LOITER" and r.ap.fence_breaches == 2 and r.v.pos_ned_m[0] < 30.0


def test_an_exclusion_zone_is_not_entered() -> None:
    r = Rig(PX4, AutopilotConfig(takeoff_alt_m=5.0))
    r.ap.set_fence(Fence((), (Circle((40.0, 0.0), 10.0, inclusion=False),)))
    r.fly_up()
    fly_offboard(r, NORTH_5, 20.0)
    assert r.ap.mode.name == "AUTO.LOITER" and r.v.pos_ned_m[0] < 30.0


def test_ardupilot_fence_type_altitude_limit() -> None:
    r = Rig(ARDUPILOT, AutopilotConfig(fence_types=1, fence_max_alt_m=20.0, takeoff_alt_m=5.0))
    r.fly_up()
    climb = dyn.Setpoint(vel_ned_m_s=(0.0, 0.0, -2.0))
    fly_offboard(r, climb, 20.0)
    assert r.ap.mode.name == "BRAKE" and 15.0 < r.v.altitude_m <= 20.0


def test_arming_is_refused_when_home_is_outside_the_fence() -> None:
    r = Rig()
    r.ap.set_fence(Fence((Polygon(((100.0, 100.0), (100.0, 200.0), (200.0, 200.0)), inclusion=True),)))
    result = r.ap.arm(True, False, r.t, r.v, r.b)
    assert result.result == DENIED and "outside the geofence" in result.text
    r.ap.set_fence(Fence())
    assert r.arm() == ACCEPTED


def test_reposition_outside_the_fence_is_refused() -> None:
    r = rig()
    out = r.ap.reposition((80.0, 0.0, -5.0), math.nan, 3.0, True, r.v)
    assert out.result == DENIED and "geofence" in out.text
    ok = r.ap.reposition((20.0, 10.0, -8.0), math.nan, 3.0, True, r.v)
    assert ok.result == ACCEPTED and r.ap.mode.name == "AUTO.LOITER"
    r.run(20.0)
    assert r.v.pos_ned_m == pytest.approx((20.0, 10.0, -8.0), abs=0.1)


def test_px4_maximum_distance_and_altitude_from_home() -> None:
    r = Rig(PX4, AutopilotConfig(fence_max_hor_dist_m=20.0, fence_max_ver_dist_m=12.0, takeoff_alt_m=5.0))
    assert not r.ap.fence.empty and r.ap.fence_active()
    r.fly_up()
    fly_offboard(r, NORTH_5, 10.0)
    assert r.ap.mode.name == "AUTO.LOITER" and 15.0 < r.v.pos_ned_m[0] < 20.0
    up = dyn.Setpoint(vel_ned_m_s=(0.0, 0.0, -2.0))
    fly_offboard(r, up, 10.0)
    assert r.ap.fence_breaches == 2 and 8.0 < r.v.altitude_m < 12.0


def test_the_vehicle_file_sets_the_fence_failsafe() -> None:
    from sitl_stub.config import models_from_mapping

    m = models_from_mapping(
        {"autopilot": {"fence_action": "return", "fence_enabled": False, "fence_types": 7}}
    )
    assert m.autopilot.fence_action is FenceAction.RETURN and not m.autopilot.fence_enabled
    with pytest.raises(ValueError, match=r"autopilot\.fence_action: must be one of 'none', 'warn'"):
        models_from_mapping({"autopilot": {"fence_action": "explode"}})
    with pytest.raises(ValueError, match=r"^vehicle\.yaml: autopilot\.fence_types: must be <= 15, got 16$"):
        models_from_mapping({"autopilot": {"fence_types": 16}}, "vehicle.yaml")
