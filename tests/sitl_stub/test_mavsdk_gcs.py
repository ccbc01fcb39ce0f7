"""MAVSDK 4.x as a ground station: mission, fence and rally lists, a fence breach, ArduPilot re-arm.

Real client over loopback UDP; the vehicle is the stub in this process (real time).
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from typing import Any

import pytest

from companion.core.frames import ned_to_geodetic
from sitl_stub.config import DEFAULT_HOME, SitlConfig
from sitl_stub.server import SitlServer

pytestmark = [pytest.mark.integration, pytest.mark.slow]

Flight = Callable[[Any, SitlServer], Awaitable[None]]


def latlon(n: float, e: float) -> tuple[float, float]:
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *DEFAULT_HOME)
    return lat, lon


def with_mavsdk(port: int, autopilot: str, flight: Flight, speedup: float = 1.0) -> SitlServer:
    """Run flight(system, server) against a fresh vehicle; the stopped server."""

    async def main(server: SitlServer) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(timeout_s=15.0)
            assert system is not None, "MAVSDK found no autopilot"
            await flight(system, server)

    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{port}", autopilot=autopilot, speedup=speedup))
    server.start()
    try:
        asyncio.run(asyncio.wait_for(main(server), 90.0))
    finally:
        server.stop()
    assert server.error is None
    return server


def raw_item(seq: int, n: float, e: float, alt_m: float, command: int = 16, mission_type: int = 0) -> Any:
    from mavsdk.asyncio.plugins.mission_raw import MissionItem

    lat, lon = latlon(n, e)
    return MissionItem(
        seq, 6, command, int(seq == 0), 1, 0.0, 0.0, 0.0, math.nan,
        round(lat * 1e7), round(lon * 1e7), alt_m, mission_type,
    )  # fmt: skip


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mission_raw_upload_download_clear_and_rally(gcs_port: int, autopilot: str) -> None:
    async def flight(system: Any, server: SitlServer) -> None:
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

        mission = MissionRawAsync(system)
        items = [raw_item(i, 20.0 * i, 5.0 * i, 10.0 + i) for i in range(4)]
        await mission.upload_mission(items)
        got = await mission.download_mission()
        fields = [(m.seq, m.command, m.x, m.y, m.z) for m in got]
        expected = [(i.seq, i.command, i.x, i.y, i.z) for i in items]
        home_lat = round(DEFAULT_HOME[0] * 1e7)
        if autopilot == "ardupilot":  # item 0 is home on ArduPilot, whatever was uploaded there
            assert fields[0] == (0, 16, home_lat, round(DEFAULT_HOME[1] * 1e7), DEFAULT_HOME[2])
            assert fields[1:] == expected[1:]
        else:
            assert fields == expected
        await mission.set_current_mission_item(2)
        assert server.sim.protocol.mission.current_seq == 2
        rally = [raw_item(0, -10.0, 10.0, 15.0, command=5100, mission_type=2)]
        await mission.upload_rally_points(rally)
        assert [(r.command, r.x) for r in await mission.download_rallypoints()] == [(5100, rally[0].x)]
        await mission.clear_mission()
        cleared = [(m.seq, m.x) for m in await mission.download_mission()]
        assert cleared == ([(0, home_lat)] if autopilot == "ardupilot" else [])

    server = with_mavsdk(gcs_port, autopilot, flight)
    counters = server.sim.protocol.mission.counters
    # MAVSDK clears an ArduPilot mission by uploading a home-only list, a PX4 one by MISSION_CLEAR_ALL
    assert counters.uploads_accepted == (3 if autopilot == "ardupilot" else 2)
    assert counters.uploads_rejected == 0 and counters.uploads_timed_out == 0


def square_fence(half_m: float) -> Any:
    from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon

    corners = [(-half_m, -half_m), (-half_m, half_m), (half_m, half_m), (half_m, -half_m)]
    polygon = Polygon([Point(*latlon(n, e)) for n, e in corners], FenceType.INCLUSION)
    hole = Circle(Point(*latlon(-half_m / 2, -half_m / 2)), 3.0, FenceType.EXCLUSION)
    return GeofenceData([polygon], [hole])


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_geofence_plugin_upload_download_clear(gcs_port: int, autopilot: str) -> None:
    async def flight(system: Any, server: SitlServer) -> None:
        from mavsdk.asyncio.plugins.geofence import FenceType, GeofenceAsync

        geofence = GeofenceAsync(system)
        await geofence.upload_geofence(square_fence(20.0))
        fence = server.sim.autopilot.fence
        assert len(fence.polygons) == 1 and fence.polygons[0].inclusion and len(fence.circles) == 1
        assert max(abs(c) for v in fence.polygons[0].vertices_ne_m for c in v) == pytest.approx(
            20.0, abs=0.01
        )
        back = await geofence.download_geofence()
        assert len(back.polygons) == 1 and len(back.polygons[0].points) == 4
        assert back.polygons[0].fence_type == FenceType.INCLUSION
        assert [(c.radius, c.fence_type) for c in back.circles] == [(3.0, FenceType.EXCLUSION)]
        await geofence.clear_geofence()
        assert server.sim.autopilot.fence.polygons == () and server.sim.autopilot.fence.circles == ()

    with_mavsdk(gcs_port, autopilot, flight)


def test_fence_breach_in_offboard_holds_the_vehicle_inside(gcs_port: int) -> None:
    """PX4 flavour: a 20 m square fence, offboard at 4 m/s north: the failsafe stops it inside."""

    async def flight(system: Any, server: SitlServer) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.geofence import GeofenceAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
        await GeofenceAsync(system).upload_geofence(square_fence(20.0))
        await action.arm()
        await action.takeoff()
        async for pos in telemetry.subscribe_position():
            if pos.relative_altitude_m > 2.4:
                break
        await offboard.set_velocity_ned(VelocityNedYaw(4.0, 0.0, 0.0, 0.0))
        await offboard.start()
        for _ in range(100):  # up to 10 s: the edge is 5 s away
            await asyncio.sleep(0.1)
            if server.status().mode == "AUTO.LOITER":
                break
        await asyncio.sleep(3.0)  # let it come to rest
        status = server.status()
        assert status.mode == "AUTO.LOITER" and status.failsafe == "geofence"
        assert 15.0 < status.vehicle.pos_ned_m[0] < 20.0 and abs(status.vehicle.vel_ned_m_s[0]) < 0.1

    server = with_mavsdk(gcs_port, "px4", flight)
    assert server.sim.autopilot.fence_breaches == 1


def test_ardupilot_arm_and_takeoff_again_after_an_rtl_landing(gcs_port: int) -> None:
    async def flight(system: Any, server: SitlServer) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        action, telemetry = ActionAsync(system), TelemetryAsync(system)
        for _ in range(2):
            await action.arm()
            await action.takeoff()
            async for pos in telemetry.subscribe_position():
                if pos.relative_altitude_m > 1.9:
                    break
            await action.return_to_launch()
            async for armed in telemetry.subscribe_armed():
                if not armed:
                    break
            assert server.status().mode == "LOITER"  # armable, as MAVSDK's arm() needs

    server = with_mavsdk(gcs_port, "ardupilot", flight, speedup=5.0)
    assert server.status().protocol["commands_by_result"].get(2, 0) == 0  # nothing denied


def test_mavsdk_flies_an_uploaded_mission_and_follows_its_progress(gcs_port: int) -> None:
    """PX4 flavour at 5x: mission_raw upload, arm, start_mission, progress to the end."""

    async def flight(system: Any, server: SitlServer) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

        mission, action = MissionRawAsync(system), ActionAsync(system)
        items = [raw_item(0, 0.0, 0.0, 10.0, command=22)]
        items += [raw_item(i, 15.0 * i, 5.0 * i, 10.0) for i in (1, 2, 3)]
        await mission.upload_mission(items)
        await action.arm()
        await mission.start_mission()
        seen = []
        async for progress in mission.subscribe_mission_progress():
            seen.append((progress.current, progress.total))
            if progress.current == progress.total:
                break
        assert seen[-1] == (4, 4) and len(set(seen)) >= 3
        assert await mission.is_mission_finished()

    server = with_mavsdk(gcs_port, "px4", flight, speedup=5.0)
    n, e, _ = server.status().vehicle.pos_ned_m
    assert math.hypot(n - 45.0, e - 15.0) < 3.0 and server.status().mode == "AUTO.LOITER"
