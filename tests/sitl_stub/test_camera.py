"""The simulated downward camera (pure): footprint, readings from ground truth, labels, objects."""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from companion.core.detections import DetectionMessage
from companion.core.sensor import SensorConfig, SensorModel
from companion.worlds import World, generate_world
from sitl_stub import dynamics as dyn
from sitl_stub.camera import CameraConfig, capture
from sitl_stub.simulation import Simulation
from tests.sitl_stub.helpers import Client

EXACT = SensorModel(
    SensorConfig(
        centre_error=0.001, error_per_m_from_centre=0.0, error_per_m_altitude=0.0, min_error_rate=0.001
    )
)


@pytest.fixture(scope="module")
def world() -> World:
    return generate_world(0)


def flying(n: float, e: float, alt: float) -> dyn.VehicleState:
    return dyn.VehicleState(pos_ned_m=(n, e, -alt), on_ground=False)


def maybe_shoot(
    world: World,
    v: dyn.VehicleState,
    est: dyn.Vec3 | None = None,
    sensor: SensorModel = EXACT,
    true_sensor: SensorModel | None = None,
    seed: int = 0,
    cfg: CameraConfig | None = None,
) -> DetectionMessage | None:
    return capture(
        world=world,
        vehicle=v,
        estimated_pos_ned_m=est or v.pos_ned_m,
        t_s=3.25,
        seq=9,
        vehicle_id="uav7",
        config=cfg or CameraConfig(),
        nominal=sensor,
        rng=np.random.default_rng(seed),
        true_sensor=true_sensor,
    )


def shoot(world: World, v: dyn.VehicleState, **kw: Any) -> DetectionMessage:
    msg = maybe_shoot(world, v, **kw)
    assert msg is not None
    return msg


def test_footprint_and_readings_come_from_the_sensor_model_and_the_truth(world: World) -> None:
    target = world.targets[0]
    n, e = world.grid.center_of(target)
    msg = shoot(world, flying(float(n), float(e), 10.0))
    seen = EXACT.observe(world.grid, target, 10.0)
    assert np.array_equal(msg.cells, seen.cells) and np.allclose(msg.error_rate, 0.001)
    assert np.array_equal(msg.z.astype(bool), world.target_mask[msg.cells[:, 0], msg.cells[:, 1]])
    assert msg.capture_time_s == 3.25 and msg.seq == 9 and msg.vehicle_id == "uav7"
    assert msg.altitude_m == 10.0 and msg.pose_ned_m == (float(n), float(e), -10.0)
    assert len(msg.objects) == int(msg.z.sum()) >= 1
    centres = {tuple(np.round(o.position_ne_m, 6)) for o in msg.objects}
    assert tuple(np.round(world.grid.center_of(target), 6)) in centres


def test_the_footprint_grows_with_altitude(world: World) -> None:
    low = shoot(world, flying(15.0, 15.0, 10.0))
    high = shoot(world, flying(15.0, 15.0, 20.0))
    assert low.n_cells == 25 and high.n_cells == 121


def test_no_frame_outside_the_sensor_altitude_range(world: World) -> None:
    assert maybe_shoot(world, flying(15.0, 15.0, 1.0)) is None
    assert maybe_shoot(world, flying(15.0, 15.0, 100.0)) is None
    assert maybe_shoot(world, dyn.at_rest((15.0, 15.0, 0.0))) is None


def test_the_edge_of_the_area_clips_the_footprint(world: World) -> None:
    msg = shoot(world, flying(0.5, 0.5, 10.0))
    assert msg.n_cells == 9 and world.grid.contains_cells(msg.cells).all()
    assert shoot(world, flying(-50.0, -50.0, 10.0)).n_cells == 0  # seen, but nothing of the area


def test_labels_follow_the_estimated_pose_readings_the_true_one(world: World) -> None:
    v = flying(15.5, 15.5, 10.0)
    truth = shoot(world, v)
    shifted = shoot(world, v, est=(17.5, 14.5, -10.0))
    assert np.array_equal(shifted.cells, truth.cells + np.array([2, -1]))
    assert np.array_equal(shifted.z, truth.z)  # same ground seen, labelled two cells north, one west
    assert shifted.pose_ned_m == (17.5, 14.5, -10.0)


def test_error_rates_are_the_nominal_models_even_with_a_mismatched_true_sensor(world: World) -> None:
    noisy = SensorModel(SensorConfig(centre_error=0.4, error_per_m_from_centre=0.0, max_error_rate=0.45))
    flips = []
    for seed in range(40):
        msg = shoot(world, flying(15.5, 15.5, 10.0), true_sensor=noisy, seed=seed)
        assert np.allclose(msg.error_rate, 0.001)
        flips.append(np.mean(msg.z.astype(bool) != world.target_mask[msg.cells[:, 0], msg.cells[:, 1]]))
    assert 0.3 < float(np.mean(flips)) < 0.5


def test_objects_can_be_switched_off(world: World) -> None:
    n, e = world.grid.center_of(world.targets[0])
    assert (
        shoot(world, flying(float(n), float(e), 10.0), cfg=CameraConfig(report_objects=False)).objects == ()
    )


@pytest.mark.parametrize(
    ("field", "value"), [("rate_hz", 0.0), ("rate_hz", 1000.0), ("position_sigma_m", -1.0)]
)
def test_bad_camera_config_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        replace(CameraConfig(), **{field: value})


def test_the_simulation_takes_frames_at_the_camera_rate_in_simulated_time(world: World) -> None:
    from sitl_stub.config import SitlConfig

    s = Simulation(SitlConfig(), world=world)
    c = Client()
    s.receive(c.command(400, 1))
    s.receive(c.command(22, *([float("nan")] * 6), 488.0 + 12.0))
    frames = []
    for _ in range(round(20.0 / s.config.physics_dt_s)):
        frames.extend(s.step().detections)
    assert s.camera_skipped > 0  # on the ground and below 2 m: no frames
    times = [f.capture_time_s for f in frames]
    assert len(frames) >= 30 and all(
        b - a == pytest.approx(0.5, abs=0.005) for a, b in itertools.pairwise(times)
    )
    assert [f.seq for f in frames] == list(range(len(frames)))
