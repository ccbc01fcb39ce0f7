"""The autopilot state machine: modes, arming checks, takeoff/land/return, failsafes (pure)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sitl_stub import battery as bat
from sitl_stub import dynamics as dyn
from sitl_stub.autopilot import (
    ACCEPTED,
    DENIED,
    TEMPORARILY_REJECTED,
    Autopilot,
    AutopilotConfig,
    BatteryAction,
    Failsafe,
    LandedState,
    LossAction,
)
from sitl_stub.modes import ARDUPILOT, PX4, Flavour, px4_custom_mode

NAN = math.nan
DT = 0.004


class Rig:
    """Autopilot + point mass + battery stepped together, like the simulator does."""

    def __init__(
        self,
        flavour: Flavour = PX4,
        cfg: AutopilotConfig | None = None,
        battery: bat.BatteryConfig | None = None,
    ) -> None:
        self.ap = Autopilot(cfg or AutopilotConfig(), flavour)
        self.dc = dyn.DynamicsConfig()
        self.bc = battery or bat.BatteryConfig()
        self.v = dyn.at_rest()
        self.b = bat.initial_state(self.bc)
        self.t = 0.0

    def run(self, seconds: float, setpoint: dyn.Setpoint | None = None, every_s: float = 0.05) -> None:
        next_sp = self.t
        for _ in range(round(seconds / DT)):
            if setpoint is not None and self.t >= next_sp:
                self.ap.offer_setpoint(setpoint, self.t)
                next_sp += every_s
            sp = self.ap.update(self.t, self.v, self.b)
            self.v = dyn.step(self.v, sp, DT, self.dc)
            power = bat.power_of(
                self.v.vel_ned_m_s, self.v.acc_ned_m_s2, self.bc.power, sp is not None, self.v.on_ground
            )
            self.b = bat.step(self.b, power, DT, self.bc)
            self.t += DT

    def arm(self, force: bool = False) -> int:
        return self.ap.arm(True, force, self.t, self.v, self.b).result

    def mode(self, name: str) -> int:
        return self.ap.request_mode(self.ap.flavour.mode(name).custom_mode, self.t, self.v).result

    def fly_up(self) -> None:
        if self.ap.flavour is ARDUPILOT:
            assert self.mode("GUIDED") == ACCEPTED
        assert self.arm() == ACCEPTED
        assert self.ap.takeoff(NAN, self.t, self.v).result == ACCEPTED
        self.run(5.0)

    def texts(self) -> str:
        return " | ".join(e.text for e in self.ap.events)


def test_px4_takeoff_climbs_to_the_default_altitude_then_loiters() -> None:
    r = Rig()
    assert r.ap.landed_state() is LandedState.ON_GROUND
    r.arm()
    r.ap.takeoff(NAN, r.t, r.v)
    assert r.ap.mode.name == "AUTO.TAKEOFF"
    r.run(0.5)
    assert r.ap.landed_state() is LandedState.TAKEOFF
    r.run(6.0)
    assert r.ap.mode.name == "AUTO.LOITER" and r.ap.landed_state() is LandedState.IN_AIR
    assert r.v.altitude_m == pytest.approx(2.5, abs=0.05)
    assert "Takeoff complete" in r.texts()


def test_ardupilot_takes_off_inside_guided_and_holds() -> None:
    r = Rig(ARDUPILOT)
    assert r.ap.mode.name == "STABILIZE"
    r.arm()
    assert r.ap.takeoff(10.0, r.t, r.v).result == DENIED  # needs GUIDED
    r.mode("GUIDED")
    assert r.ap.takeoff(10.0, r.t, r.v).result == ACCEPTED
    r.run(12.0)
    assert r.ap.mode.name == "GUIDED" and r.v.altitude_m == pytest.approx(10.0, abs=0.1)


@pytest.mark.parametrize(
    ("setup", "reason"),
    [("rtl", "not armable"), ("gps", "GPS"), ("battery", "battery"), ("offboard", "setpoint")],
)
def test_arming_checks_refuse_with_a_reason(setup: str, reason: str) -> None:
    cfg = AutopilotConfig(gps_ready_after_s=5.0 if setup == "gps" else 0.0)
    battery = bat.BatteryConfig(start_pct=6.0) if setup == "battery" else None
    r = Rig(cfg=cfg, battery=battery)
    if setup == "rtl":
        assert r.mode("AUTO.RTL") == ACCEPTED
    if setup == "offboard":
        r.ap.offer_setpoint(dyn.Setpoint(pos_ned_m=(0, 0, -1)), r.t)
        assert r.mode("OFFBOARD") == ACCEPTED
        r.run(2.0)  # the stream stops
    result = r.ap.arm(True, False, r.t, r.v, r.b)
    assert result.result == DENIED and reason in result.text
    assert not r.ap.armed and "Arming denied" in r.texts()
    assert r.arm(force=True) == ACCEPTED  # 21196 bypasses the checks


def test_disarm_in_flight_is_refused_unless_forced() -> None:
    r = Rig()
    r.fly_up()
    assert r.ap.arm(False, False, r.t, r.v, r.b).result == DENIED and r.ap.armed
    assert r.ap.arm(False, True, r.t, r.v, r.b).result == ACCEPTED and not r.ap.armed
    r.run(2.0)
    assert r.v.on_ground and r.v.touchdown_speed_m_s > 3.0  # motors off: it fell


def test_px4_offboard_needs_a_setpoint_stream_then_tracks_it() -> None:
    r = Rig()
    r.fly_up()
    assert r.mode("OFFBOARD") == TEMPORARILY_REJECTED
    sp = dyn.Setpoint(pos_ned_m=(3.0, -2.0, -4.0))
    r.ap.offer_setpoint(sp, r.t)
    assert r.mode("OFFBOARD") == ACCEPTED
    r.run(10.0, sp)
    assert r.ap.mode.name == "OFFBOARD" and math.dist(r.v.pos_ned_m, (3.0, -2.0, -4.0)) < 0.05


@pytest.mark.parametrize(
    ("action", "mode"),
    [(LossAction.HOLD, "AUTO.LOITER"), (LossAction.LAND, "AUTO.LAND"), (LossAction.RETURN, "AUTO.RTL")],
)
def test_offboard_loss_failsafe_takes_the_configured_action(action: LossAction, mode: str) -> None:
    r = Rig(cfg=AutopilotConfig(offboard_loss_timeout_s=0.5, offboard_loss_action=action))
    r.fly_up()
    sp = dyn.Setpoint(pos_ned_m=(2.0, 0.0, -3.0))
    r.ap.offer_setpoint(sp, r.t)
    r.mode("OFFBOARD")
    r.run(2.0, sp)
    assert r.ap.mode.name == "OFFBOARD"
    r.run(0.45)
    assert r.ap.mode.name == "OFFBOARD"  # not yet: 0.45 s < 0.5 s
    r.run(0.1)
    assert r.ap.mode.name == mode and r.ap.failsafe is Failsafe.OFFBOARD_LOSS
    assert "offboard setpoints lost" in r.texts()
    r.mode("AUTO.LOITER")
    assert r.ap.failsafe is Failsafe.NONE  # the operator took over


def test_ardupilot_guided_loss_failsafe_arms_only_once_a_stream_started() -> None:
    r = Rig(ARDUPILOT, AutopilotConfig(offboard_loss_action=LossAction.LAND))
    r.fly_up()
    r.run(3.0)
    assert r.ap.mode.name == "GUIDED"  # holding after takeoff, no stream yet: no failsafe
    r.run(1.0, dyn.Setpoint(vel_ned_m_s=(1.0, 0.0, 0.0)))
    r.run(1.2)
    assert r.ap.mode.name == "LAND" and r.ap.failsafe is Failsafe.OFFBOARD_LOSS


def test_ardupilot_ignores_setpoints_outside_guided() -> None:
    r = Rig(ARDUPILOT)
    assert r.ap.offer_setpoint(dyn.Setpoint(pos_ned_m=(1, 1, -1)), 0.0).result == DENIED


def test_land_touches_down_gently_and_disarms() -> None:
    r = Rig()
    r.fly_up()
    r.ap.land(r.t, r.v)
    r.run(1.0)
    assert r.ap.landed_state() is LandedState.LANDING
    r.run(8.0)
    assert r.v.on_ground and r.v.touchdown_speed_m_s < 1.0
    assert not r.ap.armed and r.ap.mode.name == "AUTO.LOITER"
    assert "Landing detected" in r.texts() and "Disarmed (landed)" in r.texts()


def test_return_climbs_flies_home_and_lands() -> None:
    r = Rig(cfg=AutopilotConfig(return_alt_m=8.0, return_speed_m_s=4.0))
    r.fly_up()
    sp = dyn.Setpoint(pos_ned_m=(20.0, 15.0, -3.0))
    r.ap.offer_setpoint(sp, r.t)
    r.mode("OFFBOARD")
    r.run(12.0, sp)
    r.ap.return_to_launch(r.t, r.v)
    peak = 0.0
    for _ in range(300):
        r.run(0.1)
        peak = max(peak, r.v.altitude_m)
        if not r.ap.armed:
            break
    assert peak == pytest.approx(8.0, abs=0.3)
    assert math.hypot(r.v.pos_ned_m[0], r.v.pos_ned_m[1]) < 0.5 and r.v.on_ground and not r.ap.armed


def test_battery_low_returns_then_critical_lands_and_blocks_offboard() -> None:
    battery = bat.BatteryConfig(capacity_wh=4.0, low_pct=70.0, critical_pct=55.0, emergency_pct=5.0)
    r = Rig(cfg=AutopilotConfig(return_alt_m=5.0), battery=battery)
    r.fly_up()  # 4 Wh last about a minute at hover
    far = dyn.Setpoint(pos_ned_m=(60.0, 0.0, -5.0))
    r.ap.offer_setpoint(far, r.t)
    r.mode("OFFBOARD")
    while r.b.level is bat.BatteryLevel.OK:
        r.run(0.1, far)
    r.run(0.01)
    assert r.ap.mode.name == "AUTO.RTL" and r.ap.failsafe is Failsafe.BATTERY_LOW
    while r.b.level is bat.BatteryLevel.LOW:
        r.run(0.1)
    r.run(0.01)
    assert r.v.pos_ned_m[0] > 5.0  # still on the way home
    assert r.ap.mode.name == "AUTO.LAND" and r.ap.failsafe is Failsafe.BATTERY_CRITICAL
    r.ap.offer_setpoint(dyn.Setpoint(pos_ned_m=(0, 0, -3)), r.t)
    result = r.ap.request_mode(PX4.mode("OFFBOARD").custom_mode, r.t, r.v)
    assert result.result == DENIED and "battery" in result.text


def test_battery_warn_action_only_announces() -> None:
    battery = bat.BatteryConfig(capacity_wh=2.0, low_pct=60.0, critical_pct=5.0, emergency_pct=1.0)
    r = Rig(cfg=AutopilotConfig(battery_low_action=BatteryAction.WARN), battery=battery)
    r.fly_up()
    while r.b.level is bat.BatteryLevel.OK:
        r.run(0.1)
    r.run(0.01)
    assert r.ap.mode.name == "AUTO.LOITER" and "Battery low" in r.texts()


def test_preflight_auto_disarm_when_armed_without_takeoff() -> None:
    r = Rig(cfg=AutopilotConfig(disarm_preflight_s=3.0))
    r.arm()
    r.run(2.9)
    assert r.ap.armed
    r.run(0.2)
    assert not r.ap.armed and "no takeoff" in r.texts()


@pytest.mark.parametrize(("custom", "reason"), [(px4_custom_mode(3), "needs an RC"), (0x7F0000, "unknown")])
def test_bad_mode_requests_are_denied_with_a_reason(custom: int, reason: str) -> None:
    r = Rig()
    result = r.ap.request_mode(custom, 0.0, r.v)
    assert result.result == DENIED and reason in result.text and r.ap.mode.name == "AUTO.LOITER"


def test_takeoff_parameters_are_checked() -> None:
    r = Rig()
    assert r.ap.takeoff(NAN, 0.0, r.v).result == DENIED  # disarmed
    r.arm()
    result = r.ap.takeoff(-3.0, 0.0, r.v)
    assert result.result == DENIED and "param7" in result.text
    assert r.ap.set_home((0.0, NAN, 0.0)).result == DENIED and r.ap.home_ned_m == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [("takeoff_alt_m", 0.0), ("offboard_loss_timeout_s", -1.0), ("land_speed_m_s", math.inf)],
)
def test_bad_autopilot_config_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        AutopilotConfig(**{field: value})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="battery_critical_action"):
        replace(AutopilotConfig(), battery_critical_action=BatteryAction.WARN)


def test_an_empty_pack_stops_the_motors_in_flight() -> None:
    battery = bat.BatteryConfig(
        capacity_wh=2.0, low_pct=3.0, critical_pct=2.0, emergency_pct=1.0, start_pct=20.0
    )
    r = Rig(
        cfg=AutopilotConfig(
            battery_low_action=BatteryAction.WARN,
            battery_critical_action=BatteryAction.LAND,
            land_fast_speed_m_s=0.5,
            land_speed_m_s=0.2,
        ),
        battery=battery,
    )
    r.fly_up()
    sp = dyn.Setpoint(pos_ned_m=(0.0, 0.0, -30.0))
    r.ap.offer_setpoint(sp, r.t)
    r.mode("OFFBOARD")
    while r.b.remaining_pct > 0.0:
        r.run(0.1, sp if r.ap.mode.name == "OFFBOARD" else None)
    r.run(0.01)
    assert not r.ap.armed and "Battery depleted" in r.texts()
    r.run(5.0)
    assert r.v.on_ground and r.v.touchdown_speed_m_s > 3.0  # it fell
