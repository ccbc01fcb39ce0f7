"""The SITL stub's whole configuration, and the vehicle YAML file that tunes its models.

A vehicle file holds optional sections, each mapping to one frozen dataclass (unknown
sections and keys are errors naming them)::

    dynamics: {max_tilt_deg: 30, max_speed_h_m_s: 10, drag_per_s: 0.3}      # DynamicsConfig
    battery:  {capacity_wh: 90, start_pct: 40, low_pct: 30}                  # BatteryConfig
    power:    {hover_w: 250, accel_w_per_m_s2: 25, drag_w_per_m3_s3: 0.6}    # PowerModel
    autopilot: {takeoff_alt_m: 10, offboard_loss_action: land, fence_action: return}  # AutopilotConfig
    wind:     {mean_ned_m_s: [2, 1, 0], gust_sigma_m_s: 0.5, gust_tau_s: 4}  # WindConfig
    noise:    {pos_sigma_m: 0.1, vel_sigma_m_s: 0.05, att_sigma_deg: 0.5}    # NoiseConfig
    camera:   {camera_id: down0, rate_hz: 2, report_objects: true}           # CameraConfig
"""

from __future__ import annotations

import dataclasses
import enum
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.configs import config_from_dict, load_yaml_mapping
from companion.core.detections import detections_key
from companion.core.energy import PowerModel
from companion.net.zenoh_session import (
    TlsFiles,
    ZenohEndpoints,
    ZenohSecurity,
    camera_grants,
    check_endpoint,
    check_secure_endpoints,
)
from sitl_stub.autopilot import AutopilotConfig
from sitl_stub.battery import BatteryConfig
from sitl_stub.camera import CameraConfig
from sitl_stub.dynamics import DynamicsConfig, WindConfig
from sitl_stub.modes import FLAVOURS
from sitl_stub.telemetry import NoiseConfig

DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich), deg, deg, m AMSL


@dataclass(frozen=True)
class VehicleModels:
    """The models of the simulated vehicle (each section of a vehicle file)."""

    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


_SECTIONS: dict[str, type] = {
    "dynamics": DynamicsConfig,
    "battery": BatteryConfig,
    "power": PowerModel,
    "autopilot": AutopilotConfig,
    "wind": WindConfig,
    "noise": NoiseConfig,
    "camera": CameraConfig,
}


def _convert(cls: type, data: typing.Mapping[str, Any], where: str) -> dict[str, Any]:
    """Enum names and lists -> the dataclass's field types, before config_from_dict checks the rest."""
    if not isinstance(data, typing.Mapping):
        raise ValueError(f"{where}: section must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    out = dict(data)
    for key, value in data.items():
        hint = hints.get(key)
        if isinstance(hint, type) and issubclass(hint, enum.Enum):
            try:
                out[key] = hint(value)
            except ValueError:
                choices = [m.value for m in hint]
                raise ValueError(
                    f"{where}: {cls.__name__}.{key} must be one of {choices}, got {value!r}"
                ) from None
        elif typing.get_origin(hint) is tuple:
            if not isinstance(value, list | tuple) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value
            ):
                raise ValueError(f"{where}: {cls.__name__}.{key} must be a list of numbers, got {value!r}")
            out[key] = tuple(float(v) for v in value)
    return out


def models_from_mapping(data: typing.Mapping[str, Any], where: str = "vehicle config") -> VehicleModels:
    """VehicleModels from a parsed vehicle file; ValueError naming the section and key."""
    if not isinstance(data, typing.Mapping):
        raise ValueError(f"{where}: must be a mapping of sections, got {type(data).__name__}")
    built: dict[str, Any] = {}
    for section, body in data.items():
        cls = _SECTIONS.get(section)
        if cls is None:
            raise ValueError(f"{where}: unknown section {section!r} (known: {', '.join(_SECTIONS)})")
        built[section] = config_from_dict(
            cls, _convert(cls, body or {}, f"{where} [{section}]"), f"{where} [{section}]"
        )
    power = built.pop("power", None)
    if power is not None:
        built["battery"] = dataclasses.replace(built.get("battery", BatteryConfig()), power=power)
    return VehicleModels(**built)


def load_vehicle_file(path: str | Path) -> VehicleModels:
    """VehicleModels from a YAML vehicle file (format in the module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"vehicle config {p}: no such file")
    return models_from_mapping(load_yaml_mapping(p), where=str(p))


@dataclass(frozen=True)
class SitlConfig:
    """Everything a SitlServer needs (the CLI flags map one to one onto these fields).

    Attributes:
        mavlink: connection string, udpout:HOST:PORT (send to a client) or udpin:HOST:PORT.
        autopilot: "px4" or "ardupilot" flavour.
        system_id / component_id: MAVLink ids of the vehicle.
        speedup: simulated seconds per wall second (> 0).
        physics_dt_s: fixed physics step, simulated s.
        home: (lat deg, lon deg, alt m AMSL) of home = the local NED origin.
        seed: seeds wind gusts, sensor noise and camera readings.
        rates_hz: telemetry rate overrides ((MESSAGE_NAME, Hz), ...).
        models: the vehicle's models.
        vehicle_id: id in detection messages and the Zenoh key.
        zenoh_listen / zenoh_connect: Zenoh endpoints of the camera's session.
        zenoh_tls: the camera's mutual-TLS files (None: plaintext); with them every endpoint
            must be tls/ and an ACL (default deny) lets only zenoh_subscriber_cns subscribe.
        zenoh_subscriber_cns: certificate CNs the camera sends detections to (default:
            <vehicle_id>-daemon and <vehicle_id>-ground).
        max_catchup_s: simulated seconds the loop may fall behind and catch up in a burst;
            beyond, simulated time pauses (a counted slip), see sitl_stub.server.
    """

    mavlink: str = "udpout:127.0.0.1:14540"
    autopilot: str = "px4"
    system_id: int = 1
    component_id: int = 1
    speedup: float = 1.0
    physics_dt_s: float = 0.004
    home: tuple[float, float, float] = DEFAULT_HOME
    seed: int = 0
    rates_hz: tuple[tuple[str, float], ...] = ()
    models: VehicleModels = field(default_factory=VehicleModels)
    vehicle_id: str = "uav1"
    zenoh_listen: tuple[str, ...] = ()
    zenoh_connect: tuple[str, ...] = ()
    zenoh_tls: TlsFiles | None = None
    zenoh_subscriber_cns: tuple[str, ...] = ()
    max_catchup_s: float = 0.25

    def __post_init__(self) -> None:
        if self.autopilot not in FLAVOURS:
            raise ValueError(
                f"SitlConfig.autopilot must be one of {sorted(FLAVOURS)}, got {self.autopilot!r}"
            )
        if not (math.isfinite(self.speedup) and 0 < self.speedup <= 1000):
            raise ValueError(f"SitlConfig.speedup must be in (0, 1000], got {self.speedup!r}")
        if not (math.isfinite(self.physics_dt_s) and 0.0005 <= self.physics_dt_s <= 0.005):
            raise ValueError(
                f"SitlConfig.physics_dt_s must be in [0.0005, 0.005] s (>= 200 Hz), got {self.physics_dt_s!r}"
            )
        lat, lon, alt = self.home
        if not (
            math.isfinite(lat)
            and -89 <= lat <= 89
            and math.isfinite(lon)
            and -180 <= lon <= 180
            and math.isfinite(alt)
            and -500 <= alt <= 9000
        ):
            raise ValueError(
                f"SitlConfig.home must be LAT,LON,ALT within [-89, 89] deg, [-180, 180] deg and "
                f"[-500, 9000] m AMSL, got {self.home!r}"
            )
        if not (math.isfinite(self.max_catchup_s) and self.physics_dt_s <= self.max_catchup_s <= 10.0):
            raise ValueError(
                f"SitlConfig.max_catchup_s must be in [physics_dt_s, 10] s, got {self.max_catchup_s!r}"
            )
        for ep in self.zenoh_listen:
            check_endpoint(ep, listen=True)
        for ep in self.zenoh_connect:
            check_endpoint(ep)
        detections_key(self.vehicle_id)
        if self.zenoh_tls is not None and (self.zenoh_listen or self.zenoh_connect):
            check_secure_endpoints(ZenohEndpoints(self.zenoh_listen, self.zenoh_connect))
        if not (1 <= self.system_id <= 255 and 0 <= self.component_id <= 255):
            raise ValueError(
                f"SitlConfig.system_id must be 1..255 and component_id 0..255, "
                f"got {self.system_id}, {self.component_id}"
            )


def camera_security(config: SitlConfig) -> ZenohSecurity | None:
    """The camera session's mutual TLS + ACL (None without zenoh_tls)."""
    if config.zenoh_tls is None:
        return None
    cns = config.zenoh_subscriber_cns or (f"{config.vehicle_id}-daemon", f"{config.vehicle_id}-ground")
    return ZenohSecurity(config.zenoh_tls, camera_grants(detections_key(config.vehicle_id), cns))
