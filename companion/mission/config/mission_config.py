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

Every key of every section is documented on its dataclass below. Unknown keys are errors naming
the key (``area.orgin_ne_m``); values of the wrong type name the key; relative input paths
(prior, lattice) are taken from the mission file's folder, the output ``log_dir`` from the
current folder; a missing file is an error naming the key and the path.
The area's ``origin_ne_m`` is the (north, east) of its south-west corner in local NED metres
relative to home (``companion.core.frames``).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from companion.configs import config_from_dict, load_yaml_mapping
from companion.core.frames import GridSpec
from companion.core.sensor import SensorConfig
from companion.mission.config.sections import (
    YAW_MODES,
    AreaConfig,
    DetectionsConfig,
    EnergyConfig,
    GeofenceConfig,
    MavlinkIdsConfig,
    PlannerConfig,
    PowerConfig,
    PriorConfig,
    SearchLimits,
    StreamConfig,
    Timeouts,
    ZenohConfig,
    ZenohTlsConfig,
    _positive,
)

if typing.TYPE_CHECKING:
    from companion.net.zenoh_session import ZenohSecurity

__all__ = [
    "SHIPPED_LATTICES", "YAW_MODES", "AreaConfig", "DetectionsConfig", "EnergyConfig", "GeofenceConfig",
    "MavlinkIdsConfig", "MissionConfig", "MissionConfigError", "PlannerConfig", "PowerConfig", "PriorConfig",
    "SearchLimits", "StreamConfig",
    "Timeouts", "ZenohConfig", "ZenohTlsConfig", "load_mission", "mission_from_mapping",
]

C = TypeVar("C")
SHIPPED_LATTICES = Path(__file__).resolve().parents[3] / "primitives" / "data"


class MissionConfigError(ValueError):
    """A mission file that is invalid; the message names the file and the key."""


@dataclass(frozen=True)
class MissionConfig:
    """One mission (see the module docstring); ``source`` is the file it came from."""

    area: AreaConfig
    altitude_m: float
    prior: PriorConfig
    vehicle_id: str = "uav1"
    lattice: Path = SHIPPED_LATTICES / "agile.json"
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    sensor: Mapping[str, Any] = field(default_factory=dict)
    energy: EnergyConfig = field(default_factory=EnergyConfig)
    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(listen=("tcp/127.0.0.1:7447",)))
    stream: StreamConfig = field(default_factory=StreamConfig)
    detections: DetectionsConfig = field(default_factory=DetectionsConfig)
    search: SearchLimits = field(default_factory=SearchLimits)
    timeouts: Timeouts = field(default_factory=Timeouts)
    geofence: GeofenceConfig = field(default_factory=GeofenceConfig)
    mavlink: MavlinkIdsConfig = field(default_factory=MavlinkIdsConfig)
    log_dir: Path = Path("runs/mission")
    checkpoint_interval_s: float = 10.0
    source: Path | None = None

    def __post_init__(self) -> None:
        from companion.core.detections import detections_key

        detections_key(self.vehicle_id)
        _positive(self, "altitude_m", "checkpoint_interval_s")
        if self.geofence.enabled and self.geofence.margin_m <= self.stream.geofence_margin_m:
            raise ValueError(
                f"geofence.margin_m {self.geofence.margin_m:g} must be more than stream.geofence_margin_m "
                f"{self.stream.geofence_margin_m:g}: the autopilot's fence must hold the daemon's clamped "
                "setpoints"
            )
        sensor = self.sensor_config()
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

    def sensor_config(self) -> SensorConfig:
        """The camera model of the ``sensor`` section (ValueError naming a bad key)."""
        return config_from_dict(SensorConfig, self.sensor, "sensor")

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
_REQUIRED_FILES = {
    "prior.world", "prior.map", "lattice",
    "zenoh.tls.ca_certificate", "zenoh.tls.certificate", "zenoh.tls.private_key",
}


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
    """A MissionConfig from a parsed mapping (see load_mission)."""
    loader = _Loader(where, base_dir)
    for key in ("area", "altitude_m", "prior"):
        if key not in data:
            raise MissionConfigError(f"{where}: missing required key {key!r}")
    config = loader.build(MissionConfig, data, "")
    return dataclasses.replace(config, source=source)


class _Loader:
    """Builds nested frozen dataclasses from mappings, naming keys by their dotted path."""

    def __init__(self, where: str, base_dir: Path) -> None:
        self.where = where
        self.base_dir = base_dir

    def fail(self, key: str, why: str) -> MissionConfigError:
        return MissionConfigError(f"{self.where}: {key}: {why}" if key else f"{self.where}: {why}")

    def build(self, cls: type[C], data: Any, prefix: str) -> C:
        if not isinstance(data, Mapping):
            raise self.fail(prefix, f"must be a mapping, got {type(data).__name__}")
        hints = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            dotted = f"{prefix}.{key}" if prefix else str(key)
            if key not in names or (key == "source" and not prefix):
                known = ", ".join(n for n in names if n != "source")
                raise self.fail(
                    "", f"unknown key {dotted!r} (known{' in ' + prefix if prefix else ''}: {known})"
                )
            kwargs[key] = self.coerce(hints[key], value, dotted)
        try:
            return cls(**kwargs)
        except (ValueError, TypeError) as exc:
            raise self.fail(prefix, str(exc)) from None

    def coerce(self, hint: Any, value: Any, key: str) -> Any:
        origin, args = typing.get_origin(hint), typing.get_args(hint)
        if origin in (typing.Union, types.UnionType):
            if value is None and type(None) in args:
                return None
            (hint,) = [a for a in args if a is not type(None)]
            return self.coerce(hint, value, key)
        if dataclasses.is_dataclass(hint):
            return self.build(hint, {} if value is None else value, key)  # type: ignore[arg-type]
        if hint is Path:
            return self.path(value, key)
        if origin is tuple:
            return self.sequence(args, value, key)
        if origin is Mapping or hint is Mapping:
            if value is None:
                return {}
            if not isinstance(value, Mapping):
                raise self.fail(key, f"must be a mapping, got {value!r}")
            return dict(value)
        return self.scalar(hint, value, key)

    def scalar(self, hint: Any, value: Any, key: str) -> Any:
        if hint is float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise self.fail(key, f"must be a number, got {value!r}")
            return float(value)
        if hint is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(key, f"must be an integer, got {value!r}")
            return value
        if hint is str and not isinstance(value, str):
            raise self.fail(key, f"must be a string, got {value!r}")
        if hint is bool and not isinstance(value, bool):
            raise self.fail(key, f"must be true or false, got {value!r}")
        return value

    def sequence(self, args: tuple[Any, ...], value: Any, key: str) -> tuple[Any, ...]:
        if not isinstance(value, list | tuple):
            raise self.fail(key, f"must be a list, got {value!r}")
        item = args[0]
        if len(args) > 1 and args[1] is not Ellipsis and len(value) != len(args):
            raise self.fail(key, f"must have {len(args)} values, got {len(value)}")
        return tuple(self.scalar(item, v, f"{key}[{i}]") for i, v in enumerate(value))

    def path(self, value: Any, key: str) -> Path:
        if isinstance(value, Path):
            return value
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a path, got {value!r}")
        if key == "lattice" and "/" not in value and not value.endswith(".json"):
            p = SHIPPED_LATTICES / f"{value}.json"
            if not p.is_file():
                shipped = sorted(q.stem for q in SHIPPED_LATTICES.glob("*.json"))
                raise self.fail(key, f"no shipped lattice named {value!r} (shipped: {', '.join(shipped)})")
            return p
        p = Path(value).expanduser()
        if key != "log_dir" and not p.is_absolute():  # inputs: from the mission's folder; outputs: cwd
            p = self.base_dir / p
        if key in _REQUIRED_FILES and not p.is_file():
            raise self.fail(key, f"no such file: {p}" if not p.exists() else f"not a readable file: {p}")
        return p
