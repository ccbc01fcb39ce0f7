"""The simulated downward camera (pure): vehicle state + world + sensor + rng -> DetectionMessage.

The camera looks straight down and its footprint is grid-aligned (a gimbal that keeps north
up), so heading does not rotate it. Readings are drawn from the world's ground truth with
the *true* sensor at the true pose; the message is labelled the way the onboard processing
would label it, from the vehicle's *estimated* pose: the footprint is shifted by the cell
offset between the estimated and the true centre (no shift without sensor noise) and cells
that fall outside the area are dropped. The reported error rates are those of the nominal
sensor (the camera's spec, what the receiver's belief assumes); a different true sensor
models a mismatch. Ground truth never leaves the simulator except through these readings.

No frame is produced below the sensor model's minimum altitude or above its maximum (on the
ground, during takeoff): there is nothing trustworthy to report there.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
import pydantic.dataclasses
from pydantic import Field, Strict

from companion.configs import CONFIG, Flag, NonNegative, Text
from companion.core.detections import DetectionMessage, FloatArray, IntArray, ObjectDetection, UInt8Array
from companion.core.sensor import SensorModel
from companion.worlds import World
from sitl_stub.dynamics import Vec3, VehicleState


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class CameraConfig:
    """The simulated camera.

    Attributes:
        camera_id: its id in detection messages.
        rate_hz: frames per simulated second (> 0, <= 100).
        object_class: class name given to positive readings reported as object detections.
        report_objects: add one ObjectDetection per positive reading.
        position_sigma_m: 1-sigma position error assumed in object covariances, m (>= 0; added to
            the cell quantisation variance cell_m^2 / 12).
    """

    camera_id: Text = "down0"
    rate_hz: Annotated[float, Strict(), Field(gt=0, le=100, allow_inf_nan=False)] = 2.0
    object_class: Text = "person"
    report_objects: Flag = True
    position_sigma_m: NonNegative = 0.0


def in_range(sensor: SensorModel, altitude_m: float) -> bool:
    """Whether the sensor model is valid at this altitude above ground."""
    c = sensor.config
    return math.isfinite(altitude_m) and c.min_altitude_m <= altitude_m <= c.max_altitude_m


def capture(
    *,
    world: World,
    vehicle: VehicleState,
    estimated_pos_ned_m: Vec3,
    t_s: float,
    seq: int,
    vehicle_id: str,
    config: CameraConfig,
    nominal: SensorModel,
    rng: np.random.Generator,
    true_sensor: SensorModel | None = None,
) -> DetectionMessage | None:
    """One frame, or None when the altitude is outside the sensor's range (see module docstring).

    Args:
        world: ground truth and grid. vehicle: the true state at capture.
        estimated_pos_ned_m: the vehicle's own position estimate (labels the footprint), m.
        t_s: capture time (vehicle time), s. seq: frame counter.
        nominal: the sensor the message's error rates describe; true_sensor: the one that draws
            the readings (default: nominal).
    """
    true_model = nominal if true_sensor is None else true_sensor
    altitude = vehicle.altitude_m
    if vehicle.on_ground or not (in_range(nominal, altitude) and in_range(true_model, altitude)):
        return None
    cells, z, u = _labelled_readings(world, vehicle, estimated_pos_ned_m, nominal, true_sensor, rng)
    n, e, d = (float(x) for x in estimated_pos_ned_m)
    objects = _objects(world, cells, z, u, config) if config.report_objects else ()
    return DetectionMessage(
        vehicle_id,
        config.camera_id,
        seq & 0xFFFFFFFF,
        t_s,
        (n, e, d),
        vehicle.yaw_rad,
        -d,
        world.grid,
        cells,
        z,
        u,
        objects,
    )


def _labelled_readings(
    world: World,
    vehicle: VehicleState,
    estimated_pos_ned_m: Vec3,
    nominal: SensorModel,
    true_sensor: SensorModel | None,
    rng: np.random.Generator,
) -> tuple[IntArray, UInt8Array, FloatArray]:
    """Readings drawn at the true pose, cells labelled from the estimated one (K,2), (K,), (K,)."""
    grid = world.grid
    true_centre = grid.cell_of(vehicle.pos_ned_m[:2])
    est_centre = grid.cell_of(estimated_pos_ned_m[:2])
    obs = nominal.simulate_observation(
        grid, world.target_mask, true_centre, vehicle.altitude_m, rng, true_sensor
    )
    cells = obs.cells + (est_centre - true_centre)
    keep = grid.contains_cells(cells)
    return cells[keep], obs.z[keep], obs.error_rate[keep]


def _objects(
    world: World, cells: IntArray, z: UInt8Array, u: FloatArray, config: CameraConfig
) -> tuple[ObjectDetection, ...]:
    """One object detection per positive reading: score 1 - u, at the cell centre."""
    grid = world.grid
    var = grid.cell_m**2 / 12.0 + config.position_sigma_m**2
    cov = ((var, 0.0), (0.0, var))
    centres = grid.center_of(cells[z == 1])
    return tuple(
        ObjectDetection(config.object_class, float(1.0 - ui), (float(c[0]), float(c[1])), cov)
        for c, ui in zip(centres, u[z == 1], strict=True)
    )
