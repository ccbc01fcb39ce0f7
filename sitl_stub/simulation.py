"""One simulated vehicle, stepped in simulated time (pure: bytes in, bytes and frames out).

``Simulation.receive(datagram)`` decodes one UDP payload and returns the encoded replies;
``Simulation.step()`` advances physics, battery and autopilot by one fixed ``physics_dt_s``
and returns the telemetry frames and camera frames due. The I/O loop in
:mod:`sitl_stub.server` only moves these bytes and keeps the clock.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, NamedTuple

import numpy as np

from companion.core.detections import DetectionMessage
from companion.core.sensor import SensorModel
from companion.mavlink.codec import MavlinkCodec
from companion.mavlink.values import LinkCounters
from companion.worlds import World
from sitl_stub import battery as battery_mod
from sitl_stub import camera, dynamics
from sitl_stub.autopilot import Autopilot
from sitl_stub.config import SitlConfig
from sitl_stub.dynamics import Vec3
from sitl_stub.modes import flavour
from sitl_stub.protocol import VehicleProtocol
from sitl_stub.telemetry import Estimate, Snapshot, TelemetryStreams, estimate


class StepOutput(NamedTuple):
    """What one physics step produced: MAVLink frames to send and camera frames to publish."""

    frames: list[bytes]
    detections: list[DetectionMessage]


class Simulation:
    """The vehicle: dynamics + battery + autopilot + protocol + optional camera."""

    def __init__(
        self,
        config: SitlConfig,
        world: World | None = None,
        sensor: SensorModel | None = None,
        true_sensor: SensorModel | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.config = config
        m = config.models
        self.t_s = 0.0
        self.vehicle = dynamics.at_rest()
        self.dynamics = dynamics.Dynamics(m.dynamics, config.physics_dt_s)
        self.battery = battery_mod.initial_state(m.battery)
        self.autopilot = Autopilot(m.autopilot, flavour(config.autopilot), now_s=0.0)
        self.streams = TelemetryStreams(dict(config.rates_hz))
        self.protocol = VehicleProtocol(
            self.streams, config.autopilot, config.system_id, config.component_id, config.home, m.battery
        )
        self.codec = MavlinkCodec(config.system_id, config.component_id, LinkCounters(), signing_key)
        self.world = world
        self.sensor = sensor if sensor is not None else SensorModel()
        self.true_sensor = true_sensor
        self.camera_frames = 0
        self.camera_skipped = 0
        self._camera_next_s = 0.0
        self._rng = np.random.default_rng(config.seed)
        self._camera_rng = np.random.default_rng([config.seed, 1])
        self._gust: Vec3 = (0.0, 0.0, 0.0)
        self._wind = self.wind_ned_m_s()  # mean + gust, updated with the gust
        self._estimate: Estimate | None = None
        self._snapshot: Snapshot | None = None
        self._wall_start_unix_s = time.time()

    # ----------------------------------------------------------------- views
    def current_estimate(self) -> Estimate:
        """The noisy estimate at the current step (drawn once per step)."""
        if self._estimate is None:
            noise = self.config.models.noise
            if noise.pos_sigma_m or noise.vel_sigma_m_s or noise.att_sigma_deg:
                normals = tuple(float(x) for x in self._rng.standard_normal(9))
            else:
                normals = (0.0,) * 9
            self._estimate = estimate(self.vehicle, noise, normals)
        return self._estimate

    def snapshot(self) -> Snapshot:
        """The state at the current step (built once per step: inputs between steps share it)."""
        if self._snapshot is None:
            self._snapshot = Snapshot(
                self.t_s,
                self.vehicle,
                self.current_estimate(),
                self.battery,
                self.config.models.battery,
                self.autopilot,
                self.config.home,
                self._wall_start_unix_s,
            )
        return self._snapshot

    def wind_ned_m_s(self) -> Vec3:
        mean = self.config.models.wind.mean_ned_m_s
        return (mean[0] + self._gust[0], mean[1] + self._gust[1], mean[2] + self._gust[2])

    # ----------------------------------------------------------------- inputs
    def receive(self, datagram: bytes) -> list[bytes]:
        """Handle one incoming UDP payload; the encoded replies."""
        msgs = self.codec.decode(datagram)
        if not msgs:
            return []
        snap = self.snapshot()
        out: list[bytes] = []
        for msg in msgs:
            for reply in self.protocol.handle(msg, snap):
                self._encode_into(reply, out)
        return out

    def _encode_into(self, msg: Any, out: list[bytes]) -> None:
        with contextlib.suppress(ValueError):  # a field out of its type's range: counted, not sent
            out.append(self.codec.encode(msg))

    # ----------------------------------------------------------------- the step
    def step(self) -> StepOutput:
        """Advance one physics step; the telemetry and camera frames due at the new time."""
        m, dt = self.config.models, self.config.physics_dt_s
        setpoint = self.autopilot.update(self.t_s, self.vehicle, self.battery)
        wind = m.wind
        if wind.gust_sigma_m_s > 0:
            n = self._rng.standard_normal(3)
            self._gust = dynamics.gust_step(self._gust, wind, dt, (float(n[0]), float(n[1]), float(n[2])))
            self._wind = self.wind_ned_m_s()
        vehicle = self.vehicle = self.dynamics.step(self.vehicle, setpoint, self._wind)
        battery = m.battery
        power = battery_mod.power_of(
            vehicle.vel_ned_m_s, vehicle.acc_ned_m_s2, battery.power, setpoint is not None, vehicle.on_ground
        )
        self.battery = battery_mod.step(self.battery, power, dt, battery)
        self.t_s = vehicle.t_s
        self._estimate = self._snapshot = None
        frames: list[bytes] = []
        due = self.streams.due(self.t_s)
        autopilot = self.autopilot
        if due or autopilot.events or self.protocol.busy(autopilot):
            for msg in self.protocol.outgoing(self.snapshot(), due):
                self._encode_into(msg, frames)
        if self.world is None or self.t_s < self._camera_next_s:
            return StepOutput(frames, [])
        return StepOutput(frames, self._camera_due())

    def _camera_due(self) -> list[DetectionMessage]:
        if self.world is None or self.t_s < self._camera_next_s:
            return []
        cam = self.config.models.camera
        self._camera_next_s = max(self._camera_next_s + 1.0 / cam.rate_hz, self.t_s)
        frame = camera.capture(
            world=self.world,
            vehicle=self.vehicle,
            estimated_pos_ned_m=self.current_estimate().pos_ned_m,
            t_s=self.t_s,
            seq=self.camera_frames,
            vehicle_id=self.config.vehicle_id,
            config=cam,
            nominal=self.sensor,
            rng=self._camera_rng,
            true_sensor=self.true_sensor,
        )
        if frame is None:
            self.camera_skipped += 1
            return []
        self.camera_frames += 1
        return [frame]
