"""The sections of a mission file, each a frozen dataclass whose fields are the section's keys.

``companion.mission.config.mission_config`` assembles them into ``MissionConfig`` and loads YAML into them;
every field below is documented on its class (units in the names).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.core.frames import GridSpec

YAW_MODES = ("constant", "velocity")


def _positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class AreaConfig:
    """The search area.

    Attributes:
        origin_ne_m: (north, east) of the area's south-west corner relative to home, m.
        size_cells: (rows along north, cols along east).
        cell_m: cell edge, m.
    """

    origin_ne_m: tuple[float, float] = (0.0, 0.0)
    size_cells: tuple[int, int] = (30, 30)
    cell_m: float = 10.0 / 3.0

    def grid(self) -> GridSpec:
        return GridSpec(self.size_cells, self.cell_m, self.origin_ne_m)

    def __post_init__(self) -> None:
        if len(self.origin_ne_m) != 2 or len(self.size_cells) != 2:
            raise ValueError("origin_ne_m and size_cells take two values each (north, east)")
        self.grid()


@dataclass(frozen=True)
class PriorConfig:
    """Where the prior belief comes from: exactly one of the three.

    Attributes:
        world: a world file (companion worlds format): its prior, and its no-fly cells as obstacles.
        map: a .npy float array of the area's shape with every value in (0, 1).
        uniform: one probability in (0, 1) for every cell.
    """

    world: Path | None = None
    map: Path | None = None
    uniform: float | None = None

    def __post_init__(self) -> None:
        given = [n for n in ("world", "map", "uniform") if getattr(self, n) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of world, map, uniform (got {given or 'none'})")
        if self.uniform is not None and not 0 < self.uniform < 1:
            raise ValueError(f"uniform must be a probability in (0, 1), got {self.uniform!r}")


@dataclass(frozen=True)
class PlannerConfig:
    """The planner.

    Attributes:
        name: a name known to ``companion.planners.registry`` (or ``package.module:factory``).
        params: its parameters.
        isolate: run it in its own process (its computation then never delays the setpoint
            stream); false runs it in a thread of the daemon.
    """

    name: str = "greedy"
    params: Mapping[str, Any] = field(default_factory=dict)
    isolate: bool = True


@dataclass(frozen=True)
class PowerConfig:
    """The power model the energy monitor predicts with (companion.core.energy.PowerModel), W."""

    hover_w: float = 200.0
    accel_w_per_m_s2: float = 20.0
    drag_w_per_m3_s3: float = 0.5


@dataclass(frozen=True)
class EnergyConfig:
    """The energy budget and the return-home reserve.

    Attributes:
        budget_j: energy the mission may use from arming, J.
        reserve_j: energy that must remain on the ground, after the landing, J.
        return_speed_m_s / return_accel_m_s2: the straight return flight's cruise speed and
            acceleration (also the transit to the first node), m/s and m/s^2.
        return_margin: factor (>= 1) on the predicted return energy (flight home and landing).
        land_fast_speed_m_s / land_speed_m_s / land_slow_alt_m: the autopilot's landing descent:
            its speed above land_slow_alt_m and below it (PX4 MPC_Z_V_AUTO_DN, MPC_LAND_SPEED,
            MPC_LAND_ALT2; ArduPilot LAND_SPEED_HIGH, LAND_SPEED, LAND_ALT_LOW), m/s, m/s and m.
        land_hover_s: hover priced into the landing: settling over home before the descent and the
            motors running on the ground until the disarm, s.
        wind_margin_m_s: headwind priced into the return: the drag power of the flight home, the
            settling and the descent at this much more airspeed, m/s.
        battery_critical_pct: battery charge at or below which the mission aborts to land, %.
        power: the power model.
    """

    budget_j: float = 120_000.0
    reserve_j: float = 15_000.0
    return_speed_m_s: float = 4.0
    return_accel_m_s2: float = 2.0
    return_margin: float = 1.2
    land_fast_speed_m_s: float = 1.5
    land_speed_m_s: float = 0.7
    land_slow_alt_m: float = 5.0
    land_hover_s: float = 5.0
    wind_margin_m_s: float = 2.0
    battery_critical_pct: float = 10.0
    power: PowerConfig = PowerConfig()

    def __post_init__(self) -> None:
        _positive(self, "budget_j", "return_speed_m_s", "return_accel_m_s2", "land_fast_speed_m_s",
                  "land_speed_m_s")
        for name in ("land_slow_alt_m", "land_hover_s", "wind_margin_m_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.reserve_j) and 0 <= self.reserve_j < self.budget_j):
            raise ValueError(f"reserve_j must be in [0, budget_j), got {self.reserve_j!r}")
        if not (math.isfinite(self.return_margin) and self.return_margin >= 1):
            raise ValueError(f"return_margin must be >= 1, got {self.return_margin!r}")
        if not 0 <= self.battery_critical_pct < 100:
            raise ValueError(f"battery_critical_pct must be in [0, 100), got {self.battery_critical_pct!r}")


@dataclass(frozen=True)
class ZenohTlsConfig:
    """Mutual TLS of the daemon's Zenoh session (PEM files, e.g. from ``companion keys init``).

    Attributes:
        ca_certificate: the CA that signs every peer (camera, daemon, ground stations).
        certificate / private_key: the daemon's own certificate and key.
    """

    ca_certificate: Path
    certificate: Path
    private_key: Path

    def __post_init__(self) -> None:
        from companion.net.zenoh_session import TlsFiles

        TlsFiles(self.ca_certificate, self.certificate, self.private_key)  # readable PEMs, or name it


@dataclass(frozen=True)
class ZenohConfig:
    """Zenoh (peer mode, scouting off): endpoints and key expressions ("" = the default key).

    Attributes:
        listen / connect: endpoints such as tcp/127.0.0.1:7447 (tls/localhost:7447 with tls).
        detections_key: where the camera publishes (default uav/<vehicle_id>/detections).
        status_key: where the live mission status goes (default uav/<vehicle_id>/mission/status).
        status_rate_hz: status messages per vehicle second (0 = none).
        tls: mutual TLS files; given, every endpoint must be tls/ and the access-control list is
            on (default deny). Omitted: plaintext, anyone who reaches the port can publish.
        camera_common_names: certificate CNs allowed to put detections (default
            [<vehicle_id>-camera]).
        ground_common_names: certificate CNs allowed to subscribe to the status (default
            [<vehicle_id>-ground]); they may put nothing.
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    detections_key: str = ""
    status_key: str = ""
    status_rate_hz: float = 2.0
    tls: ZenohTlsConfig | None = None
    camera_common_names: tuple[str, ...] | None = None
    ground_common_names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        from companion.net.zenoh_session import ZenohEndpoints, check_secure_endpoints

        endpoints = ZenohEndpoints(self.listen, self.connect)
        if self.tls is not None:
            check_secure_endpoints(endpoints)
        if not (math.isfinite(self.status_rate_hz) and 0 <= self.status_rate_hz <= 100):
            raise ValueError(f"status_rate_hz must be in [0, 100], got {self.status_rate_hz!r}")
        for name in ("camera_common_names", "ground_common_names"):
            for cn in getattr(self, name) or ():
                if not cn or cn.strip() != cn:
                    raise ValueError(f"{name}: {cn!r} must be a non-empty name without outer spaces")


@dataclass(frozen=True)
class StreamConfig:
    """The setpoint stream.

    Attributes:
        rate_hz: setpoints per vehicle second (PX4 needs > 2).
        yaw: "constant" (yaw_deg) or "velocity" (along the horizontal velocity).
        yaw_deg: the constant heading, deg (0 north, 90 east).
        geofence_margin_m: how far beyond the area (and home) a setpoint may go, m.
        planning_lead_s: the next decision starts this long (vehicle s) before the current
            primitive ends (or when it starts, if shorter).
        realtime_priority: 1-99 runs the daemon's threads under SCHED_RR at this priority, so
            other load on the companion computer cannot delay the stream (needs CAP_SYS_NICE;
            refused: logged, normal scheduling); 0 = normal scheduling.
    """

    rate_hz: float = 50.0
    yaw: str = "constant"
    yaw_deg: float = 0.0
    geofence_margin_m: float = 5.0
    planning_lead_s: float = 1.5
    realtime_priority: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.realtime_priority <= 99:
            raise ValueError(f"realtime_priority must be 0 (off) or 1..99, got {self.realtime_priority!r}")
        if not (math.isfinite(self.rate_hz) and 2 < self.rate_hz <= 500):
            raise ValueError(f"rate_hz must be in (2, 500], got {self.rate_hz!r}")
        if self.yaw not in YAW_MODES:
            raise ValueError(f"yaw must be one of {YAW_MODES}, got {self.yaw!r}")
        _positive(self, "planning_lead_s")
        if not (math.isfinite(self.geofence_margin_m) and self.geofence_margin_m >= 0):
            raise ValueError(f"geofence_margin_m must be >= 0, got {self.geofence_margin_m!r}")


@dataclass(frozen=True)
class DetectionsConfig:
    """Detection intake.

    Attributes:
        max_age_s: a frame captured longer ago than this (vehicle s) is stale.
        max_future_s: a frame stamped further ahead than this (vehicle s) is future-dated.
        queue_size: frames waiting for the loop; more are dropped and counted.
        camera_ids: the camera ids whose frames are fused; any other is rejected (wrong_camera).
            This checks the payload's label only: who may publish at all is zenoh.tls + the ACL.
    """

    max_age_s: float = 5.0
    max_future_s: float = 0.5
    queue_size: int = 256
    camera_ids: tuple[str, ...] = ("down0",)

    def __post_init__(self) -> None:
        from companion.core.detections import DetectionDecodeError, _check_id

        _positive(self, "max_age_s", "max_future_s")
        if self.queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {self.queue_size!r}")
        if not self.camera_ids:
            raise ValueError("camera_ids must name at least one camera")
        for cid in self.camera_ids:
            try:
                _check_id("camera_ids", cid)
            except DetectionDecodeError as exc:
                raise ValueError(str(exc)) from None


@dataclass(frozen=True)
class SearchLimits:
    """When the search is complete (0 = no limit): decisions taken, vehicle seconds searched.

    Attributes:
        max_decisions / max_time_s: limits of the search phase.
        found_threshold: belief at which a cell counts as a found target.
        seed: the planner's seed.
    """

    max_decisions: int = 0
    max_time_s: float = 0.0
    found_threshold: float = 0.95
    seed: int = 0

    def __post_init__(self) -> None:
        if self.max_decisions < 0 or not (math.isfinite(self.max_time_s) and self.max_time_s >= 0):
            raise ValueError("max_decisions and max_time_s must be >= 0")
        if not 0 < self.found_threshold < 1:
            raise ValueError(f"found_threshold must be in (0, 1), got {self.found_threshold!r}")


@dataclass(frozen=True)
class GeofenceConfig:
    """The autopilot's own geofence, uploaded before takeoff (``companion.mavlink.fence``).

    Attributes:
        enabled: upload the search area (grown by margin_m, and home) as an inclusion fence and the
            no-fly cells as exclusion fences, and enable the fence, so the autopilot keeps the vehicle
            inside even if the companion computer dies. A refused upload fails the preflight.
        margin_m: how far beyond the area (and around home) the autopilot lets the vehicle go, m; more
            than stream.geofence_margin_m, so that the daemon's own clamped setpoints stay inside.
        action: what a breach does: hold, return, land or warn (PX4 GF_ACTION, ArduPilot FENCE_ACTION).
    """

    enabled: bool = True
    margin_m: float = 15.0
    action: str = "hold"

    def __post_init__(self) -> None:
        from companion.mavlink.fence import FENCE_ACTIONS

        _positive(self, "margin_m")
        if self.action not in FENCE_ACTIONS:
            raise ValueError(f"action {self.action!r} is not one of {', '.join(FENCE_ACTIONS)}")


@dataclass(frozen=True)
class MavlinkIdsConfig:
    """The companion's own MAVLink ids.

    Attributes:
        system_id: our system id, 1..255 (245 by default; a ground station is usually 255).
        component_id: our component id, 1..255 (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    """

    system_id: int = 245
    component_id: int = 191

    def __post_init__(self) -> None:
        for name in ("system_id", "component_id"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 255:
                raise ValueError(f"{name} must be an integer in 1..255, got {v!r}")


@dataclass(frozen=True)
class Timeouts:
    """Timeouts: vehicle discovery and heartbeat in wall s, flight phases in vehicle s.

    Attributes:
        discovery_s: wait for the vehicle's first heartbeat (wall s).
        heartbeat_s: heartbeat silence that counts as link loss (wall s).
        takeoff_s / land_s: longest takeoff / landing (vehicle s).
        link_lost_give_up_s: stop waiting for a lost link after this long (wall s).
        shutdown_grace_s: graceful shutdown limit (wall s).
    """

    discovery_s: float = 30.0
    heartbeat_s: float = 3.0
    takeoff_s: float = 90.0
    land_s: float = 180.0
    link_lost_give_up_s: float = 300.0
    shutdown_grace_s: float = 5.0

    def __post_init__(self) -> None:
        _positive(self, *(f.name for f in dataclasses.fields(self)))


