"""Setpoint decoding: type_mask combinations, frames, field validation (pure)."""

from __future__ import annotations

import math

import pytest

from companion.core.frames import ned_to_geodetic
from sitl_stub import setpoints as spm
from sitl_stub.setpoints import RawTarget, SetpointError

HOME = (47.4, 8.5, 488.0)


def raw(
    mask: int,
    frame: int = 1,
    pos: tuple[float, float, float] = (1.0, 2.0, -3.0),
    vel: tuple[float, float, float] = (0.1, 0.2, 0.3),
    acc: tuple[float, float, float] = (0.01, 0.02, 0.03),
    yaw: float = 0.5,
    yaw_rate: float = 0.1,
) -> RawTarget:
    return RawTarget(frame, mask, pos, vel, acc, yaw, yaw_rate)


@pytest.mark.parametrize(
    ("mask", "has"),
    [
        (0x0800, "pos vel acc yaw"),
        (0x09F8, "pos yaw"),
        (0x09C7, "vel yaw"),
        (0x0C00, "pos vel acc"),
        (0x0DF8, "pos"),
        (0x0DC7, "vel"),
        (0x0C3F, "acc"),
        (0x0DDC, "pos_ne vel_d"),
    ],
)
def test_px4_and_ardupilot_masks_are_accepted(mask: int, has: str) -> None:
    sp = spm.local_setpoint(raw(mask), (0.0, 0.0, 0.0), 0.0)
    used = set(has.split())
    assert math.isfinite(sp.pos_ned_m[0]) == bool(used & {"pos", "pos_ne"})
    assert math.isfinite(sp.vel_ned_m_s[0]) == ("vel" in used)
    assert math.isfinite(sp.acc_ned_m_s2[0]) == ("acc" in used)
    assert math.isfinite(sp.yaw_rad) == ("yaw" in used)
    if "vel_d" in used:
        assert math.isnan(sp.pos_ned_m[2]) and sp.vel_ned_m_s[2] == pytest.approx(0.3)


def test_position_velocity_acceleration_values_pass_through() -> None:
    sp = spm.local_setpoint(raw(0x0800), (9.0, 9.0, 9.0), 1.0)
    assert sp.pos_ned_m == (1.0, 2.0, -3.0)
    assert sp.vel_ned_m_s == pytest.approx((0.1, 0.2, 0.3))
    assert sp.acc_ned_m_s2 == pytest.approx((0.01, 0.02, 0.03))
    assert sp.yaw_rad == 0.5 and math.isnan(sp.yaw_rate_rad_s)


@pytest.mark.parametrize(
    ("mask", "message"),
    [
        (0x0800 | 512, "force"),
        (0x0DFF, "axis north"),
        (0x0800 | 1 | 8 | 64, "axis north"),
        (0x0800 | 4 | 32 | 256, "axis down"),
        (0x0800 | 1, "north and east position"),
        (0x0800 | 16, "north and east velocity"),
        (0x0800 | 64, "north and east acceleration"),
        (1 << 16, "uint16"),
    ],
)
def test_rejected_masks_name_the_problem(mask: int, message: str) -> None:
    with pytest.raises(SetpointError, match=message) as err:
        spm.local_setpoint(raw(mask), (0.0, 0.0, 0.0), 0.0)
    assert err.value.field == "type_mask"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"pos": (math.nan, 0.0, 0.0)}, "x"),
        ({"pos": (0.0, 0.0, 2e5)}, "z"),
        ({"vel": (0.0, math.inf, 0.0)}, "vy"),
        ({"vel": (0.0, 0.0, 101.0)}, "vz"),
        ({"acc": (-500.0, 0.0, 0.0)}, "afx"),
        ({"yaw": math.nan}, "yaw"),
        ({"yaw_rate": 50.0}, "yaw_rate"),
        ({"frame": 3}, "coordinate_frame"),
    ],
)
def test_bad_fields_are_rejected_by_name(kwargs: dict[str, object], field: str) -> None:
    mask = 0  # everything used, so every field is checked
    with pytest.raises(SetpointError) as err:
        spm.local_setpoint(raw(mask, **kwargs), (0.0, 0.0, 0.0), 0.0)  # type: ignore[arg-type]
    assert err.value.field == field


def test_ignored_fields_may_hold_garbage() -> None:
    sp = spm.local_setpoint(
        raw(0x09C7, pos=(math.nan, math.inf, 1e30), yaw_rate=math.nan), (0.0, 0.0, 0.0), 0.0
    )
    assert all(math.isnan(p) for p in sp.pos_ned_m)


def test_offset_and_body_frames() -> None:
    here, yaw = (10.0, 20.0, -5.0), math.pi / 2  # facing east
    off = spm.local_setpoint(raw(0x0DF8, frame=spm.FRAME_LOCAL_OFFSET_NED, pos=(1.0, 0.0, -1.0)), here, yaw)
    assert off.pos_ned_m == pytest.approx((11.0, 20.0, -6.0))
    body = spm.local_setpoint(raw(0x0DC7, frame=spm.FRAME_BODY_NED, vel=(2.0, 0.0, 0.0)), here, yaw)
    assert body.vel_ned_m_s == pytest.approx((0.0, 2.0, 0.0), abs=1e-12)  # forward = east
    bpos = spm.local_setpoint(
        raw(0x09F8, frame=spm.FRAME_BODY_OFFSET_NED, pos=(1.0, 0.0, 0.0), yaw=0.1), here, yaw
    )
    assert bpos.pos_ned_m == pytest.approx((10.0, 21.0, -5.0))
    assert bpos.yaw_rad == pytest.approx(yaw + 0.1)


def test_global_setpoints_convert_through_the_frames_module() -> None:
    lat, lon, alt = ned_to_geodetic(30.0, -40.0, -12.0, *HOME)
    pos = (lat * 1e7, lon * 1e7, alt)
    sp = spm.global_setpoint(raw(0x0DF8, frame=spm.FRAME_GLOBAL_INT, pos=pos), HOME, HOME[2])
    assert sp.pos_ned_m == pytest.approx((30.0, -40.0, -12.0), abs=0.02)
    rel = spm.global_setpoint(
        raw(0x0DF8, frame=spm.FRAME_GLOBAL_RELATIVE_ALT_INT, pos=(pos[0], pos[1], 12.0)), HOME, HOME[2]
    )
    assert rel.pos_ned_m[2] == pytest.approx(-12.0)


@pytest.mark.parametrize(
    ("pos", "field"),
    [
        ((91e7, 0.0, 500.0), "lat_int"),
        ((47e7, 181e7, 500.0), "lon_int"),
        ((47.4e7, 8.5e7, math.nan), "alt"),
        ((10e7, 8.5e7, 500.0), "lat_int"),
    ],
)
def test_bad_global_setpoints_name_the_field(pos: tuple[float, float, float], field: str) -> None:
    with pytest.raises(SetpointError) as err:
        spm.global_setpoint(raw(0x0DF8, frame=spm.FRAME_GLOBAL_INT, pos=pos), HOME, HOME[2])
    assert err.value.field == field
    with pytest.raises(SetpointError, match="coordinate_frame"):
        spm.global_setpoint(raw(0x0DF8, frame=spm.FRAME_LOCAL_NED), HOME, HOME[2])
