"""The mission file: typed, validated sections of one search mission (pure; files only checked to exist).

A mission file is YAML (``companion/configs/mission.yaml`` is the documented default)::

    vehicle_id: uav1
    area: {origin_ne_m: [-50, -50], size_cells: [30, 30], cell_m: 3.3333333333333335}
    altitude_m: 30
    prior: {world: world.npz}          # or {map: prior.npy} or {uniform: 0.3}
    lattice: agile                     # a shipped library name, or a path to a lattice file
    planner: {name: greedy, params: {}}
    sensor: {}                         # companion.core.sensor.SensorConfig keys (the camera model)
    energy: {budget_j: 120000, reserve_j: 15000, ...}
    zenoh: {listen: [tcp/127.0.0.1:7447], connect: [], tls: {...}}   # tls: mutual TLS + ACL
    stream: {rate_hz: 50, ...}
    detections: {max_age_s: 5, ...}
    search: {max_decisions: 0, ...}
    timeouts: {...}
    geofence: {enabled: true, margin_m: 15, action: hold}   # the autopilot's fence, uploaded before takeoff
    mavlink: {system_id: 245, component_id: 191}            # the companion's own MAVLink ids
    log_dir: runs/mission
    checkpoint_interval_s: 10

Every key of every section is documented on its dataclass below (validated by the one config loader,
``companion.configs.load_config``). Unknown keys are errors naming
the key (``area.orgin_ne_m``); values of the wrong type name the key; relative input paths
(prior, lattice) are taken from the mission file's folder, the output ``log_dir`` from the
current folder; a missing file is an error naming the key and the path.
The area's ``origin_ne_m`` is the (north, east) of its south-west corner in local NED metres
relative to home (``companion.core.frames``).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import field
from pathlib import Path
from typing import Annotated, Any

import pydantic.dataclasses
from pydantic import AfterValidator, BeforeValidator, ValidationInfo, model_validator

from companion.configs import CONFIG, Positive, Section, Text, load_config, load_yaml_mapping
from companion.core.frames import GridSpec
from companion.core.sensor import SensorConfig
from companion.mission.config.sections import (
    YAW_MODES,
    AreaConfig,
    DetectionsConfig,
    EnergyConfig,
    GeofenceConfig,
    MavlinkIdsConfig,
    OutputPath,
    PlannerConfig,
    PowerConfig,
    PriorConfig,
    SearchLimits,
    StreamConfig,
    Timeouts,
    ZenohConfig,
    ZenohTlsConfig,
    resolve_input_file,
)

if typing.TYPE_CHECKING:
    from companion.net.zenoh_session import ZenohSecurity

__all__ = [
    "SHIPPED_LATTICES", "YAW_MODES", "AreaConfig", "DetectionsConfig", "EnergyConfig", "GeofenceConfig",
    "MavlinkIdsConfig", "MissionConfig", "MissionConfigError", "PlannerConfig", "PowerConfig", "PriorConfig",
    "SearchLimits", "StreamConfig",
    "Timeouts", "ZenohConfig", "ZenohTlsConfig", "load_mission", "mission_from_mapping",
]

SHIPPED_LATTICES = Path(__file__).resolve().parents[3] / "primitives" / "data"


class MissionConfigError(ValueError):
    """A mission file that is invalid; the message names the file and the key."""


def _lattice_file(value: Any, info: ValidationInfo) -> Any:
    """A shipped library name (``agile``) or a lattice file (relative to the mission's folder)."""
    if isinstance(value, str) and value and "/" not in value and not value.endswith(".json"):
        p = SHIPPED_LATTICES / f"{value}.json"
        if not p.is_file():
            shipped = sorted(q.stem for q in SHIPPED_LATTICES.glob("*.json"))
            raise ValueError(f"no shipped lattice named {value!r} (shipped: {', '.join(shipped)})")
        return p
    return resolve_input_file(value, info)


def _vehicle_id(value: str) -> str:
    from companion.core.detections import detections_key

    detections_key(value)  # a valid key segment, or a ValueError naming it
    return value


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class MissionConfig:
    """One mission (see the module docstring); ``source`` is the file it came from."""

    area: AreaConfig
    altitude_m: Positive
    prior: PriorConfig
    vehicle_id: Annotated[Text, AfterValidator(_vehicle_id)] = "uav1"
    lattice: Annotated[Path, BeforeValidator(_lattice_file)] = SHIPPED_LATTICES / "agile.json"
    planner: Section[PlannerConfig] = field(default_factory=PlannerConfig)
    sensor: Section[SensorConfig] = field(default_factory=SensorConfig)
    energy: Section[EnergyConfig] = field(default_factory=EnergyConfig)
    zenoh: Section[ZenohConfig] = field(default_factory=lambda: ZenohConfig(listen=("tcp/127.0.0.1:7447",)))
    stream: Section[StreamConfig] = field(default_factory=StreamConfig)
    detections: Section[DetectionsConfig] = field(default_factory=DetectionsConfig)
    search: Section[SearchLimits] = field(default_factory=SearchLimits)
    timeouts: Section[Timeouts] = field(default_factory=Timeouts)
    geofence: Section[GeofenceConfig] = field(default_factory=GeofenceConfig)
    mavlink: Section[MavlinkIdsConfig] = field(default_factory=MavlinkIdsConfig)
    log_dir: OutputPath = Path("runs/mission")
    checkpoint_interval_s: Positive = 10.0
    source: Path | None = None

    @model_validator(mode="after")
    def _sections_agree(self) -> MissionConfig:
        if self.geofence.enabled and self.geofence.margin_m <= self.stream.geofence_margin_m:
            raise ValueError(
                f"geofence.margin_m {self.geofence.margin_m:g} must be more than stream.geofence_margin_m "
                f"{self.stream.geofence_margin_m:g}: the autopilot's fence must hold the daemon's clamped "
                "setpoints"
            )
        sensor = self.sensor
        if not sensor.min_altitude_m <= self.altitude_m <= sensor.max_altitude_m:
            raise ValueError(
                f"altitude_m {self.altitude_m!r} is outside the sensor model's range "
                f"[{sensor.min_altitude_m}, {sensor.max_altitude_m}] m"
            )
        from companion.core.belief import LOG_ODDS_LIMIT

        if math.log1p(-sensor.min_error_rate) - math.log(sensor.min_error_rate) > LOG_ODDS_LIMIT:
            raise ValueError(
                f"sensor.min_error_rate {sensor.min_error_rate!r} would let one frame move a cell "
                f"beyond the belief's log-odds limit {LOG_ODDS_LIMIT}"
            )
        return self

    def sensor_config(self) -> SensorConfig:
        """The camera model of the ``sensor`` section."""
        return self.sensor

    @property
    def grid(self) -> GridSpec:
        return self.area.grid()

    @property
    def detections_key(self) -> str:
        return self.zenoh.detections_key or f"uav/{self.vehicle_id}/detections"

    @property
    def status_key(self) -> str:
        return self.zenoh.status_key or f"uav/{self.vehicle_id}/mission/status"

    def zenoh_security(self) -> ZenohSecurity | None:
        """The daemon's mutual TLS + ACL (None: zenoh.tls not given, plaintext)."""
        from companion.net.keys import common_name
        from companion.net.zenoh_session import TlsFiles, ZenohSecurity, daemon_grants

        z = self.zenoh
        if z.tls is None:
            return None
        cams = z.camera_common_names if z.camera_common_names is not None else (
            common_name(self.vehicle_id, "camera"),)
        grounds = z.ground_common_names if z.ground_common_names is not None else (
            common_name(self.vehicle_id, "ground"),)
        tls = TlsFiles(z.tls.ca_certificate, z.tls.certificate, z.tls.private_key)
        return ZenohSecurity(tls, daemon_grants(self.detections_key, self.status_key, cams, grounds))


# ----------------------------------------------------------------------------------- loading
def load_mission(path: Path | str) -> MissionConfig:
    """Read and validate a mission file; MissionConfigError names the file and the key."""
    p = Path(path)
    if not p.is_file():
        raise MissionConfigError(f"mission file {p}: no such file")
    try:
        data = load_yaml_mapping(p)
    except ValueError as exc:
        raise MissionConfigError(str(exc)) from None
    return mission_from_mapping(data, where=str(p), base_dir=p.parent, source=p)


def mission_from_mapping(
    data: Mapping[str, Any], where: str = "mission", base_dir: Path = Path("."), source: Path | None = None
) -> MissionConfig:
    """A MissionConfig from a parsed mapping (see load_mission); input paths are taken from base_dir."""
    if isinstance(data, Mapping) and "source" in data:  # set by the loader, never by the file
        raise MissionConfigError(f"{where}: unknown key 'source'")
    config = load_config(MissionConfig, data, where, context={"base_dir": base_dir}, error=MissionConfigError)
    return dataclasses.replace(config, source=source)
