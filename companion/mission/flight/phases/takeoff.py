"""Before the search: telemetry, the preflight checks, the geofence upload, arming and the climb."""

from __future__ import annotations

import contextlib

from companion.mavlink.fence import FencePlanError, fence_action_param, local_origin, plan_fence
from companion.mavlink.mission_items import MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT32, MissionUploadError
from companion.mavlink.values import CommandError, VehicleState
from companion.mission.core.state_machine import MissionState
from companion.mission.flight.phases.context import FlightContext
from companion.mission.flight.vehicle_link import FenceClient

S = MissionState
MAV_CMD_DO_FENCE_ENABLE = 207
ALTITUDE_TOLERANCE_M = 1.0


class GeofenceUpload:
    """Give the autopilot the search area as its fence (the mission's ``geofence`` key).

    Args: ctx; client: the mission-protocol client (None: no fence can be uploaded).
    """

    def __init__(self, ctx: FlightContext, client: FenceClient | None) -> None:
        self.ctx = ctx
        self.client = client

    async def run(self) -> str | None:
        """None when uploaded (or not asked for), else the problem in one line."""
        ctx, link, client = self.ctx, self.ctx.link, self.client
        g = ctx.config.geofence
        if not g.enabled or client is None:
            return None
        assets = ctx.core.assets
        try:
            if client.home is None:
                await link.request_message("HOME_POSITION")
                await link.wait_until(lambda s: client.home is not None, 2.0, "HOME_POSITION")
            assert client.home is not None
            lat, lon, alt, home_ned = client.home
            plan = plan_fence(assets.grid, g.margin_m, (home_ned[0], home_ned[1]), assets.obstacles)
            origin = local_origin(lat, lon, alt, home_ned)
            autopilot = link.autopilot.value if link.autopilot is not None else ""
            name, value = fence_action_param(autopilot, g.action)
            px4 = autopilot == "px4"
            await client.set_param(name, value, bytewise=px4,
                                   param_type=MAV_PARAM_TYPE_INT32 if px4 else MAV_PARAM_TYPE_INT8)
            await client.upload_fence(plan.items(*origin))
            if not px4:
                await client.set_param("FENCE_ENABLE", 1, bytewise=False, param_type=MAV_PARAM_TYPE_INT8)
            await link.command_long(MAV_CMD_DO_FENCE_ENABLE, 1.0)
        except (MissionUploadError, FencePlanError, CommandError, TimeoutError) as exc:
            return str(exc)
        ctx.event(
            "geofence",
            uploaded=True,
            vertices_ne_m=[list(v) for v in plan.inclusion_ne_m],
            exclusions=len(plan.exclusions_ne_m),
            margin_m=g.margin_m,
            action=g.action,
            param=f"{name}={value}",
        )
        return None


class Takeoff:
    """Telemetry ready, arm, take off to the mission altitude (the preflight checks are the
    controller's, with the state machine's ``preflight_problems``)."""

    def __init__(self, ctx: FlightContext) -> None:
        self.ctx = ctx

    async def telemetry_ready(self) -> VehicleState:
        """Wait (a few seconds) for position, battery and home to be known; the snapshot then."""
        link = self.ctx.link
        with contextlib.suppress(TimeoutError):
            return await link.wait_until(
                lambda s: s.battery_remaining_pct is not None and s.home_set and s.landed is not None,
                max(self.ctx.wall_for(5.0), 2.0),
                "position, battery and home known",
            )
        return link.state

    async def arm_and_climb(self) -> None:
        ctx, link = self.ctx, self.ctx.link
        alt = ctx.config.altitude_m
        st = link.state
        ctx.to(S.ARMING, f"preflight ok: battery {st.battery_remaining_pct:.0f} %, home set")
        ctx.core.start_energy(st.battery_consumed_j)
        await link.arm()
        ctx.to(S.TAKING_OFF, f"armed; climbing to {alt:g} m")
        await link.takeoff(alt)
        await link.wait_until(
            lambda s: bool(s.in_air) and -s.position_ned_m[2] >= alt - ALTITUDE_TOLERANCE_M,
            ctx.wall_for(ctx.config.timeouts.takeoff_s),
            f"reach {alt:g} m",
        )
        ctx.core.monitor.sync()
