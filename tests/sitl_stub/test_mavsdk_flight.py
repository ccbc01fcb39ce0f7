"""A real, independent client flies the stub: MAVSDK 4.x over loopback UDP, at real time.

Connect, wait for health, set the takeoff altitude (a parameter), arm, take off, offboard
with position + velocity + acceleration setpoints along a 3 m square (minimum-jerk sides),
land, disarm; the tracking error between the commanded trajectory and the vehicle's reported
position is asserted.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import pytest

from sitl_stub.config import SitlConfig
from sitl_stub.server import SitlServer

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SIDE_M, SIDE_S, ALT_M = 3.0, 2.0, 3.0
CORNERS = [(0.0, 0.0), (SIDE_M, 0.0), (SIDE_M, SIDE_M), (0.0, SIDE_M), (0.0, 0.0)]


def square(t_s: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """Position, velocity, acceleration (north, east) of the square at t_s (minimum-jerk sides)."""
    k = min(int(t_s // SIDE_S), 3)
    tau = min(max((t_s - k * SIDE_S) / SIDE_S, 0.0), 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / SIDE_S
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / SIDE_S**2
    (n0, e0), (n1, e1) = CORNERS[k], CORNERS[k + 1]
    dn, de = n1 - n0, e1 - e0
    return (n0 + s * dn, e0 + s * de), (ds * dn, ds * de), (dds * dn, dds * de)


async def _fly(port: int, server: SitlServer) -> dict[str, float]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync, PositionNedYaw, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK found no autopilot"
        telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        async for health in telemetry.subscribe_health():
            if health.is_armable and health.is_global_position_ok and health.is_home_position_ok:
                break
        await action.set_takeoff_altitude(ALT_M)  # PARAM_SET MIS_TAKEOFF_ALT
        assert await action.get_takeoff_altitude() == pytest.approx(ALT_M)
        await action.arm()
        await action.takeoff()
        async for pos in telemetry.subscribe_position():
            if pos.relative_altitude_m > ALT_M - 0.1:
                break

        def setpoint(t_s: float) -> tuple[Any, Any, Any]:
            (n, e), (vn, ve), (an, ae) = square(t_s)
            return (
                PositionNedYaw(n, e, -ALT_M, 0.0),
                VelocityNedYaw(vn, ve, 0.0, 0.0),
                AccelerationNed(an, ae, 0.0),
            )

        await offboard.set_position_velocity_acceleration_ned(*setpoint(0.0))
        await offboard.start()
        assert server.status().mode == "OFFBOARD"
        errors = await _track_square(telemetry, offboard, setpoint)
        await offboard.stop()
        await action.land()
        async for armed in telemetry.subscribe_armed():
            if not armed:
                break
        return errors


async def _track_square(telemetry: Any, offboard: Any, setpoint: Any) -> dict[str, float]:
    """Stream the square at 25 Hz while sampling the tracking error from telemetry."""
    samples: list[float] = []
    t0 = time.monotonic()
    duration = 4 * SIDE_S

    async def sample() -> None:
        async for pv in telemetry.subscribe_position_velocity_ned():
            t = time.monotonic() - t0
            if t > duration:
                return
            (n, e), _, _ = square(t)
            p = pv.position
            samples.append(math.sqrt((p.north_m - n) ** 2 + (p.east_m - e) ** 2 + (p.down_m + ALT_M) ** 2))

    sampler = asyncio.ensure_future(sample())
    while (t := time.monotonic() - t0) <= duration + 0.5:
        await offboard.set_position_velocity_acceleration_ned(*setpoint(t))
        await asyncio.sleep(0.04)
    await asyncio.wait_for(sampler, 5.0)
    return {
        "n": len(samples),
        "rms_m": math.sqrt(sum(x * x for x in samples) / len(samples)),
        "max_m": max(samples),
    }


def test_mavsdk_flies_a_square_in_offboard_and_lands(gcs_port: int) -> None:
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{gcs_port}")).start()
    try:
        errors = asyncio.run(asyncio.wait_for(_fly(gcs_port, server), 60.0))
    finally:
        server.stop()
    status = server.status()
    print(
        f"\nMAVSDK square {SIDE_M:g} m, {SIDE_S:g} s/side at {ALT_M:g} m: tracking error "
        f"rms {errors['rms_m']:.3f} m, max {errors['max_m']:.3f} m over {errors['n']:.0f} samples"
    )
    assert server.error is None
    assert errors["n"] > 100  # 30 Hz telemetry over 8 s
    assert errors["rms_m"] < 0.25 and errors["max_m"] < 0.5
    assert not status.armed and status.vehicle.on_ground
    assert math.hypot(*status.vehicle.pos_ned_m[:2]) < 0.3  # landed where the square closed
    assert status.vehicle.touchdown_speed_m_s < 1.0
    assert status.link["bad_data"] == 0 and status.protocol["unhandled_messages"] == 0


async def _fly_ardupilot(port: int, server: SitlServer) -> float:
    """Arm, take off (MAVSDK's ArduPilot default: 2 m), GUIDED velocity leg, land; north metres flown."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None
        telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        await action.arm()
        await action.takeoff()
        async for pos in telemetry.subscribe_position():
            if pos.relative_altitude_m > 1.9:
                break
        assert server.status().mode == "GUIDED"
        await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await asyncio.sleep(3.0)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(1.0)
        await offboard.stop()
        north = server.status().vehicle.pos_ned_m[0]
        await action.land()
        async for armed in telemetry.subscribe_armed():
            if not armed:
                break
        return north


def test_mavsdk_flies_the_ardupilot_flavour(gcs_port: int) -> None:
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{gcs_port}", autopilot="ardupilot")).start()
    try:
        north = asyncio.run(asyncio.wait_for(_fly_ardupilot(gcs_port, server), 60.0))
    finally:
        server.stop()
    status = server.status()
    assert server.error is None
    assert 2.0 < north < 4.5  # about 1 m/s for 3 s, plus the stop
    assert status.mode == "LOITER" and not status.armed and status.vehicle.on_ground  # armable again
