"""The sections of a mission file, each a frozen pydantic dataclass whose fields are the section's keys.

``companion.mission.config.mission_config`` assembles them into ``MissionConfig``; the one loader
(``companion.configs.load_config``) validates YAML into them. Every field below is documented on its
class (units in the names); ranges are in the field types, checks across fields are model validators.
Input files (prior, TLS) are taken relative to the ``base_dir`` of the validation context.
"""

from __future__ import annotations

from dataclasses import field
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic.dataclasses
from pydantic import BeforeValidator, Field, Strict, ValidationInfo, model_validator

from companion.configs import CONFIG, Flag, Integer, NonNegative, Number, Positive, Section, Text
from companion.core.frames import GridSpec

YawMode = Literal["constant", "velocity"]
YAW_MODES = ("constant", "velocity")


def resolve_input_file(value: Any, info: ValidationInfo) -> Any:
    """A path string -> the file it names, relative to the context's base_dir; it must exist."""
    if isinstance(value, Path):
        return value
    if not isinstance(value, str) or not value:
        raise ValueError(f"must be a path, got {value!r}")
    p = Path(value).expanduser()
    if not p.is_absolute():
        p = Path((info.context or {}).get("base_dir", ".")) / p
    if not p.is_file():
        raise ValueError(f"no such file: {p}" if not p.exists() else f"not a readable file: {p}")
    return p


def _output_path(value: Any) -> Any:
    """A path string -> a Path (relative to the current folder, as outputs are)."""
    if isinstance(value, Path):
        return value
    if not isinstance(value, str) or not value:
        raise ValueError(f"must be a path, got {value!r}")
    return Path(value).expanduser()


InputFile = Annotated[Path, BeforeValidator(resolve_input_file)]
"""An input file: relative to the mission file's folder, and it must exist."""
OutputPath = Annotated[Path, BeforeValidator(_output_path)]
Params = Section[dict[str, Any]]
"""A free mapping (null = empty), checked by whoever uses it."""
MavlinkId = Annotated[int, Strict(), Field(ge=1, le=255)]
Probability = Annotated[float, Strict(), Field(gt=0, lt=1, allow_inf_nan=False)]

@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class AreaConfig:
    """The search area.

    Attributes:
        origin_ne_m: (north, east) of the area's south-west corner relative to home, m.
        size_cells: (rows along north, cols along east).
        cell_m: cell edge, m.
    """

    origin_ne_m: tuple[Number, Number] = (0.0, 0.0)
    size_cells: tuple[Integer, Integer] = (30, 30)
    cell_m: Number = 10.0 / 3.0

    def grid(self) -> GridSpec:
        return GridSpec(self.size_cells, self.cell_m, self.origin_ne_m)

    @model_validator(mode="after")
    def _makes_a_grid(self) -> AreaConfig:
        self.grid()
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class PriorConfig:
    """Where the prior belief comes from: exactly one of the three.

    Attributes:
        world: a world file (companion worlds format): its prior, and its no-fly cells as obstacles.
        map: a .npy float array of the area's shape with every value in (0, 1).
        uniform: one probability in (0, 1) for every cell.
    """

    world: InputFile | None = None
    map: InputFile | None = None
    uniform: Number | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> PriorConfig:
        given = [n for n in ("world", "map", "uniform") if getattr(self, n) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of world, map, uniform (got {given or 'none'})")
        if self.uniform is not None and not 0 < self.uniform < 1:
            raise ValueError(f"uniform must be a probability in (0, 1), got {self.uniform!r}")
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class PlannerConfig:
    """The planner.

    Attributes:
        name: a name known to ``companion.planners.registry`` (or ``package.module:factory``).
        params: its parameters.
        isolate: run it in its own process (its computation then never delays the setpoint
            stream); false runs it in a thread of the daemon.
    """

    name: Text = "greedy"
    params: Params = field(default_factory=dict)
    isolate: Flag = True


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class PowerConfig:
    """The power model the energy monitor predicts with (companion.core.energy.PowerModel), W."""

    hover_w: Number = 200.0
    accel_w_per_m_s2: Number = 20.0
    drag_w_per_m3_s3: Number = 0.5


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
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

    budget_j: Positive = 120_000.0
    reserve_j: NonNegative = 15_000.0
    return_speed_m_s: Positive = 4.0
    return_accel_m_s2: Positive = 2.0
    return_margin: Annotated[float, Strict(), Field(ge=1, allow_inf_nan=False)] = 1.2
    land_fast_speed_m_s: Positive = 1.5
    land_speed_m_s: Positive = 0.7
    land_slow_alt_m: NonNegative = 5.0
    land_hover_s: NonNegative = 5.0
    wind_margin_m_s: NonNegative = 2.0
    battery_critical_pct: Annotated[float, Strict(), Field(ge=0, lt=100)] = 10.0
    power: Section[PowerConfig] = field(default_factory=PowerConfig)

    @model_validator(mode="after")
    def _reserve_below_budget(self) -> EnergyConfig:
        if not self.reserve_j < self.budget_j:
            raise ValueError(f"reserve_j must be in [0, budget_j), got {self.reserve_j!r}")
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class ZenohTlsConfig:
    """Mutual TLS of the daemon's Zenoh session (PEM files, e.g. from ``companion keys init``).

    Attributes:
        ca_certificate: the CA that signs every peer (camera, daemon, ground stations).
        certificate / private_key: the daemon's own certificate and key.
    """

    ca_certificate: InputFile
    certificate: InputFile
    private_key: InputFile

    @model_validator(mode="after")
    def _readable_pems(self) -> ZenohTlsConfig:
        from companion.net.zenoh_session import TlsFiles

        TlsFiles(self.ca_certificate, self.certificate, self.private_key)  # readable PEMs, or name it
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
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

    listen: tuple[Text, ...] = ()
    connect: tuple[Text, ...] = ()
    detections_key: Text = ""
    status_key: Text = ""
    status_rate_hz: Annotated[float, Strict(), Field(ge=0, le=100, allow_inf_nan=False)] = 2.0
    tls: ZenohTlsConfig | None = None
    camera_common_names: tuple[Text, ...] | None = None
    ground_common_names: tuple[Text, ...] | None = None

    @model_validator(mode="after")
    def _endpoints_and_names(self) -> ZenohConfig:
        from companion.net.zenoh_session import ZenohEndpoints, check_secure_endpoints

        endpoints = ZenohEndpoints(self.listen, self.connect)
        if self.tls is not None:
            check_secure_endpoints(endpoints)
        for name in ("camera_common_names", "ground_common_names"):
            for cn in getattr(self, name) or ():
                if not cn or cn.strip() != cn:
                    raise ValueError(f"{name}: {cn!r} must be a non-empty name without outer spaces")
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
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

    rate_hz: Annotated[float, Strict(), Field(gt=2, le=500, allow_inf_nan=False)] = 50.0
    yaw: YawMode = "constant"
    yaw_deg: Number = 0.0
    geofence_margin_m: NonNegative = 5.0
    planning_lead_s: Positive = 1.5
    realtime_priority: Annotated[int, Strict(), Field(ge=0, le=99)] = 0


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class DetectionsConfig:
    """Detection intake.

    Attributes:
        max_age_s: a frame captured longer ago than this (vehicle s) is stale.
        max_future_s: a frame stamped further ahead than this (vehicle s) is future-dated.
        queue_size: frames waiting for the loop; more are dropped and counted.
        camera_ids: the camera ids whose frames are fused; any other is rejected (wrong_camera).
            This checks the payload's label only: who may publish at all is zenoh.tls + the ACL.
    """

    max_age_s: Positive = 5.0
    max_future_s: Positive = 0.5
    queue_size: Annotated[int, Strict(), Field(ge=1)] = 256
    camera_ids: tuple[Text, ...] = ("down0",)

    @model_validator(mode="after")
    def _camera_ids_are_ids(self) -> DetectionsConfig:
        from companion.core.detections import DetectionDecodeError, _check_id

        if not self.camera_ids:
            raise ValueError("camera_ids must name at least one camera")
        for cid in self.camera_ids:
            try:
                _check_id("camera_ids", cid)
            except DetectionDecodeError as exc:
                raise ValueError(str(exc)) from None
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class SearchLimits:
    """When the search is complete (0 = no limit): decisions taken, vehicle seconds searched.

    Attributes:
        max_decisions / max_time_s: limits of the search phase.
        found_threshold: belief at which a cell counts as a found target.
        seed: the planner's seed.
    """

    max_decisions: Annotated[int, Strict(), Field(ge=0)] = 0
    max_time_s: NonNegative = 0.0
    found_threshold: Probability = 0.95
    seed: Integer = 0


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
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

    enabled: Flag = True
    margin_m: Positive = 15.0
    action: Text = "hold"

    @model_validator(mode="after")
    def _known_action(self) -> GeofenceConfig:
        from companion.mavlink.fence import FENCE_ACTIONS

        if self.action not in FENCE_ACTIONS:
            raise ValueError(f"action {self.action!r} is not one of {', '.join(FENCE_ACTIONS)}")
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class MavlinkIdsConfig:
    """The companion's own MAVLink ids.

    Attributes:
        system_id: our system id, 1..255 (245 by default; a ground station is usually 255).
        component_id: our component id, 1..255 (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    """

    system_id: MavlinkId = 245
    component_id: MavlinkId = 191


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class Timeouts:
    """Timeouts: vehicle discovery and heartbeat in wall s, flight phases in vehicle s.

    Attributes:
        discovery_s: wait for the vehicle's first heartbeat (wall s).
        heartbeat_s: heartbeat silence that counts as link loss (wall s).
        takeoff_s / land_s: longest takeoff / landing (vehicle s).
        link_lost_give_up_s: stop waiting for a lost link after this long (wall s).
        shutdown_grace_s: graceful shutdown limit (wall s).
    """

    discovery_s: Positive = 30.0
    heartbeat_s: Positive = 3.0
    takeoff_s: Positive = 90.0
    land_s: Positive = 180.0
    link_lost_give_up_s: Positive = 300.0
    shutdown_grace_s: Positive = 5.0
