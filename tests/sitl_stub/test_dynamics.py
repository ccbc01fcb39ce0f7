"""Point-mass dynamics and the tracking controller (pure, no sockets)."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_stub import dynamics as dyn
from sitl_stub.setpoints import RawTarget, SetpointError, check_type_mask, local_setpoint

CFG = dyn.DynamicsConfig()
DT = 0.004
NAN = math.nan


def fly(
    state: dyn.VehicleState,
    sp: dyn.Setpoint | None,
    seconds: float,
    cfg: dyn.DynamicsConfig = CFG,
    wind: dyn.Vec3 = dyn.ZERO3,
) -> list[dyn.VehicleState]:
    out = []
    for _ in range(round(seconds / DT)):
        state = dyn.step(state, sp, DT, cfg, wind)
        out.append(state)
    return out


def hovering(alt_m: float = 5.0) -> dyn.VehicleState:
    return dyn.VehicleState(
        pos_ned_m=(0.0, 0.0, -alt_m), thrust_ned_m_s2=(0.0, 0.0, -dyn.GRAVITY_M_S2), on_ground=False
    )


def tilt_deg(s: dyn.VehicleState) -> float:
    fn, fe, fd = s.thrust_ned_m_s2
    return math.degrees(math.atan2(math.hypot(fn, fe), -fd))


def test_hover_holds_altitude_and_needs_thrust_equal_to_weight() -> None:
    states = fly(hovering(), dyn.Setpoint(pos_ned_m=(0.0, 0.0, -5.0)), 3.0)
    assert all(abs(s.pos_ned_m[2] + 5.0) < 1e-6 for s in states)
    assert states[-1].thrust_ned_m_s2[2] == pytest.approx(-dyn.GRAVITY_M_S2)


def test_position_setpoint_converges_with_heading() -> None:
    end = fly(hovering(), dyn.Setpoint(pos_ned_m=(10.0, -5.0, -8.0), yaw_rad=1.0), 15.0)[-1]
    assert math.dist(end.pos_ned_m, (10.0, -5.0, -8.0)) < 0.05
    assert math.hypot(*end.vel_ned_m_s) < 0.05
    assert end.yaw_rad == pytest.approx(1.0, abs=1e-3)


def test_velocity_setpoint_is_reached_and_respects_speed_limits() -> None:
    end = fly(hovering(), dyn.Setpoint(vel_ned_m_s=(4.0, 3.0, 0.0)), 5.0)[-1]
    assert end.vel_ned_m_s[0] == pytest.approx(4.0, abs=0.02) and end.vel_ned_m_s[1] == pytest.approx(
        3.0, abs=0.02
    )
    fast = fly(hovering(), dyn.Setpoint(vel_ned_m_s=(50.0, 0.0, -50.0)), 10.0)
    assert max(s.vel_ned_m_s[0] for s in fast) <= CFG.max_speed_h_m_s + 0.05
    assert min(s.vel_ned_m_s[2] for s in fast) >= -CFG.max_climb_m_s - 0.05
    down = fly(hovering(200.0), dyn.Setpoint(vel_ned_m_s=(0.0, 0.0, 50.0)), 5.0)
    assert max(s.vel_ned_m_s[2] for s in down) <= CFG.max_descent_m_s + 0.05


def test_acceleration_feed_forward_alone_gives_that_acceleration() -> None:
    sp = dyn.Setpoint(pos_ned_m=(NAN, NAN, -5.0), acc_ned_m_s2=(1.0, 0.0, NAN))
    states = fly(hovering(), sp, 2.0, replace(CFG, drag_per_s=0.0))
    assert states[-1].acc_ned_m_s2[0] == pytest.approx(1.0, abs=1e-3)


def test_tilt_and_horizontal_acceleration_saturate() -> None:
    cfg = replace(CFG, max_tilt_deg=20.0)
    states = fly(hovering(), dyn.Setpoint(pos_ned_m=(500.0, 0.0, -5.0)), 4.0, cfg)
    assert max(tilt_deg(s) for s in states) <= 20.0 + 1e-6
    assert (
        max(math.hypot(s.thrust_ned_m_s2[0], s.thrust_ned_m_s2[1]) for s in states)
        <= CFG.max_accel_h_m_s2 + 2.0
    )
    assert all(abs(math.degrees(s.pitch_rad)) <= 20.0 + 1e-6 for s in states)


def test_linear_drag_decelerates_a_coasting_vehicle() -> None:
    s = hovering()._replace(vel_ned_m_s=(5.0, 0.0, 0.0))
    sp = dyn.Setpoint(pos_ned_m=(NAN, NAN, -5.0), acc_ned_m_s2=(0.0, 0.0, NAN))
    cfg = replace(CFG, thrust_tau_s=1e-4)  # thrust horizontal = 0 from the start
    # the controller feeds drag forward; without velocity feedback the horizontal thrust stays
    # k*v, so drag is exactly compensated: the vehicle coasts
    coast = fly(s, sp, 1.0, cfg)[-1]
    assert coast.vel_ned_m_s[0] == pytest.approx(5.0, rel=1e-3)
    # with the motors off it falls and drag bleeds off the horizontal speed: v(t) = v0 exp(-k t)
    falling = fly(s._replace(pos_ned_m=(0.0, 0.0, -100.0), thrust_ned_m_s2=(0.0, 0.0, 0.0)), None, 1.0, cfg)[
        -1
    ]
    assert falling.vel_ned_m_s[0] == pytest.approx(5.0 * math.exp(-CFG.drag_per_s), rel=0.01)


def test_steady_wind_is_rejected_by_the_integrator() -> None:
    end = fly(hovering(), dyn.Setpoint(pos_ned_m=(0.0, 0.0, -5.0)), 30.0, wind=(6.0, -3.0, 0.0))[-1]
    assert math.dist(end.pos_ned_m, (0.0, 0.0, -5.0)) < 0.05


def test_ground_contact_never_sinks_and_records_touchdown() -> None:
    rest = fly(dyn.at_rest(), None, 1.0)
    assert all(s.on_ground and s.pos_ned_m[2] == 0.0 for s in rest)
    drop = fly(hovering(3.0)._replace(thrust_ned_m_s2=(0.0, 0.0, 0.0)), None, 2.0)
    assert all(s.pos_ned_m[2] <= 0.0 for s in drop)
    assert drop[-1].on_ground
    assert drop[-1].touchdown_speed_m_s > 5.0  # a crash from 3 m is fast


def test_takeoff_from_the_ground_and_gentle_landing() -> None:
    up = fly(dyn.at_rest(), dyn.Setpoint(pos_ned_m=(0.0, 0.0, -3.0)), 6.0)[-1]
    assert not up.on_ground and up.pos_ned_m[2] == pytest.approx(-3.0, abs=0.05)
    land = fly(up, dyn.Setpoint(pos_ned_m=(0.0, 0.0, NAN), vel_ned_m_s=(NAN, NAN, 0.7)), 8.0)[-1]
    assert land.on_ground and land.touchdown_speed_m_s == pytest.approx(0.7, abs=0.1)


def _accepted_masks() -> list[int]:
    """Every SET_POSITION_TARGET_LOCAL_NED type_mask that check_type_mask accepts."""
    ok = []
    for mask in range(1 << 12):
        try:
            check_type_mask(mask)
        except SetpointError:
            continue
        ok.append(mask)
    return ok


def test_every_accepted_type_mask_flies_finite_and_bounded() -> None:
    masks = _accepted_masks()
    # per axis group: 7 non-empty subsets of {pos, vel, acc} for the NE pair and for down, x 4 yaw options
    assert len(masks) == 7 * 7 * 4
    for mask in masks:
        raw = RawTarget(1, mask, (2.0, -1.0, -6.0), (0.5, 0.3, -0.2), (0.2, 0.1, 0.1), 0.5, 0.2)
        sp = local_setpoint(raw, (0.0, 0.0, -5.0), 0.0)
        end = fly(hovering(), sp, 1.0)[-1]
        values = (*end.pos_ned_m, *end.vel_ned_m_s, *end.thrust_ned_m_s2, end.yaw_rad)
        assert all(math.isfinite(v) for v in values), hex(mask)
        assert tilt_deg(end) <= CFG.max_tilt_deg + 1e-6


@settings(max_examples=40, deadline=None)
@given(
    st.tuples(*[st.floats(-50, 50)] * 3),
    st.tuples(*[st.floats(-15, 15)] * 3),
    st.tuples(*[st.floats(-8, 8)] * 3),
    st.floats(-4, 4),
)
def test_random_setpoints_keep_the_state_physical(
    pos: dyn.Vec3, vel: dyn.Vec3, acc: dyn.Vec3, yaw: float
) -> None:
    states = fly(hovering(20.0), dyn.Setpoint(pos, vel, acc, yaw), 0.8)
    for s in states:
        assert all(math.isfinite(v) for v in (*s.pos_ned_m, *s.vel_ned_m_s))
        assert s.pos_ned_m[2] <= 0.0
        assert tilt_deg(s) <= CFG.max_tilt_deg + 1e-6
        assert -math.pi < s.yaw_rad <= math.pi


def test_gust_process_is_stationary_with_the_configured_sigma() -> None:
    import numpy as np

    rng = np.random.default_rng(3)
    cfg = dyn.WindConfig(gust_sigma_m_s=2.0, gust_tau_s=0.5)
    g: dyn.Vec3 = (0.0, 0.0, 0.0)
    samples = []
    for _ in range(20000):
        n = rng.standard_normal(3)
        g = dyn.gust_step(g, cfg, 0.05, (float(n[0]), float(n[1]), float(n[2])))
        samples.append(g[0])
    assert float(np.std(samples[1000:])) == pytest.approx(2.0, rel=0.1)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_tilt_deg", 0.0),
        ("max_tilt_deg", 95.0),
        ("thrust_to_weight", 0.9),
        ("drag_per_s", -1.0),
        ("thrust_tau_s", 0.0),
        ("max_climb_m_s", float("nan")),
        ("min_thrust_frac", 1.0),
    ],
)
def test_bad_dynamics_config_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        dyn.DynamicsConfig(**{field: value})


@pytest.mark.parametrize(
    ("field", "value"),
    [("gust_sigma_m_s", -1.0), ("gust_tau_s", 0.0), ("mean_ned_m_s", (1.0, math.inf, 0.0))],
)
def test_bad_wind_config_names_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        dyn.WindConfig(**{field: value})  # type: ignore[arg-type]


def test_step_rejects_a_non_positive_dt() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        dyn.step(dyn.at_rest(), None, 0.0, CFG)


def test_wrap_pi_and_tilt_from_thrust() -> None:
    for a, turns in itertools.product((-3.0, -math.pi, 0.0, 1.0, math.pi), (-2, 0, 3)):
        w = dyn.wrap_pi(a + 2 * math.pi * turns)
        assert -math.pi < w <= math.pi
        assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9) and math.cos(w) == pytest.approx(
            math.cos(a)
        )
    # thrust tilted forward (north) at yaw 0 is a nose-down (negative) pitch; east is a positive roll
    roll, pitch = dyn.tilt_from_thrust((1.0, 0.0, -9.8), 0.0)
    assert pitch < 0 and roll == pytest.approx(0.0)
    roll, pitch = dyn.tilt_from_thrust((0.0, 1.0, -9.8), 0.0)
    assert roll > 0 and pitch == pytest.approx(0.0, abs=1e-12)
