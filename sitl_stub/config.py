"""The SITL stub's whole configuration, and the vehicle YAML file that tunes its models.

A vehicle file holds optional sections, each mapping to one frozen pydantic dataclass whose
field types carry the ranges; it loads through :func:`companion.configs.load_config`, so an
unknown section or key, a bool or a string where a number goes, or a value out of range is one
line naming the file and the key path (``vehicle.yaml: dynamics.max_speed_h_m_s: must be > 0, got 0``)::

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
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import pydantic.dataclasses
from pydantic import AfterValidator, Field, Strict, model_validator

from companion.configs import CONFIG, Finite, Integer, Number, Section, Text, load_config, load_yaml_mapping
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


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class VehicleFile:
    """A vehicle file as written (the module docstring): VehicleModels' sections and ``power``,
    the battery's power model (given here, it replaces the battery section's own)."""

    dynamics: Section[DynamicsConfig] = field(default_factory=DynamicsConfig)
    battery: Section[BatteryConfig] = field(default_factory=BatteryConfig)
    power: PowerModel | None = None
    autopilot: Section[AutopilotConfig] = field(default_factory=AutopilotConfig)
    wind: Section[WindConfig] = field(default_factory=WindConfig)
    noise: Section[NoiseConfig] = field(default_factory=NoiseConfig)
    camera: Section[CameraConfig] = field(default_factory=CameraConfig)

    def models(self) -> VehicleModels:
        battery = self.battery if self.power is None else dataclasses.replace(self.battery, power=self.power)
        return VehicleModels(self.dynamics, battery, self.autopilot, self.wind, self.noise, self.camera)


def models_from_mapping(data: typing.Mapping[str, Any], where: str = "vehicle config") -> VehicleModels:
    """VehicleModels from a parsed vehicle file; ValueError naming the section and key."""
    return load_config(VehicleFile, data, where).models()


def load_vehicle_file(path: str | Path) -> VehicleModels:
    """VehicleModels from a YAML vehicle file (format in the module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"vehicle config {p}: no such file")
    return models_from_mapping(load_yaml_mapping(p), where=str(p))


def _flavour(value: str) -> str:
    if value not in FLAVOURS:
        raise ValueError(f"must be one of {sorted(FLAVOURS)}, got {value!r}")
    return value


def _home(home: tuple[float, float, float]) -> tuple[float, float, float]:
    lat, lon, alt = home
    if not (-89 <= lat <= 89 and -180 <= lon <= 180 and -500 <= alt <= 9000):  # NaN fails every test
        raise ValueError(
            f"must be LAT,LON,ALT within [-89, 89] deg, [-180, 180] deg and [-500, 9000] m AMSL, got {home!r}"
        )
    return home


def _vehicle_id(value: str) -> str:
    detections_key(value)  # a valid key segment, or a ValueError naming it
    return value


def _listen_endpoint(value: str) -> str:
    check_endpoint(value, listen=True)
    return value


def _connect_endpoint(value: str) -> str:
    check_endpoint(value)
    return value


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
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

    mavlink: Text = "udpout:127.0.0.1:14540"
    autopilot: Annotated[str, Strict(), AfterValidator(_flavour)] = "px4"
    system_id: Annotated[int, Strict(), Field(ge=1, le=255)] = 1
    component_id: Annotated[int, Strict(), Field(ge=0, le=255)] = 1
    speedup: Annotated[float, Strict(), Field(gt=0, le=1000, allow_inf_nan=False)] = 1.0
    physics_dt_s: Annotated[float, Strict(), Field(ge=0.0005, le=0.005, allow_inf_nan=False)] = 0.004
    home: Annotated[tuple[Number, Number, Number], AfterValidator(_home)] = DEFAULT_HOME
    seed: Integer = 0
    rates_hz: tuple[tuple[Text, Number], ...] = ()
    models: VehicleModels = field(default_factory=VehicleModels)
    vehicle_id: Annotated[str, Strict(), AfterValidator(_vehicle_id)] = "uav1"
    zenoh_listen: tuple[Annotated[str, Strict(), AfterValidator(_listen_endpoint)], ...] = ()
    zenoh_connect: tuple[Annotated[str, Strict(), AfterValidator(_connect_endpoint)], ...] = ()
    zenoh_tls: TlsFiles | None = None
    zenoh_subscriber_cns: tuple[Text, ...] = ()
    max_catchup_s: Finite = 0.25

    @model_validator(mode="after")
    def _fields_agree(self) -> SitlConfig:
        if not self.physics_dt_s <= self.max_catchup_s <= 10.0:
            raise ValueError(f"max_catchup_s must be in [physics_dt_s, 10] s, got {self.max_catchup_s!r}")
        if self.zenoh_tls is not None and (self.zenoh_listen or self.zenoh_connect):
            check_secure_endpoints(ZenohEndpoints(self.zenoh_listen, self.zenoh_connect))
        return self


def camera_security(config: SitlConfig) -> ZenohSecurity | None:
    """The camera session's mutual TLS + ACL (None without zenoh_tls)."""
    if config.zenoh_tls is None:
        return None
    cns = config.zenoh_subscriber_cns or (f"{config.vehicle_id}-daemon", f"{config.vehicle_id}-ground")
    return ZenohSecurity(config.zenoh_tls, camera_grants(detections_key(config.vehicle_id), cns))
