"""What a mission file refers to, loaded and cross-checked: lattice, edge table, prior, sensor, planner.

``load_assets(config)`` reads every file the mission names and checks they fit together
(lattice is 2-D; the prior or world file has the area's grid; the altitude is inside the
sensor model's range; the planner exists); errors name the key and the path. ``describe``
gives the facts ``companion validate`` prints, and ``feasibility_problems`` the reasons a
mission cannot fly as configured (e.g. a budget that cannot even reach the area and return).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.core.frames import GridSpec
from companion.core.search import EdgeTable, build_edge_table
from companion.core.sensor import SensorModel
from companion.mission.config.mission_config import MissionConfig, MissionConfigError
from companion.mission.core.energy_monitor import climb_energy_j, landing_energy_j, power_model
from companion.mission.core.trajectory import line_energy_j
from primitives.lattice import Lattice

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class MissionAssets:
    """Everything loaded for one mission (arrays read-only).

    Attributes:
        config: the mission. grid: the search area. lattice / table: the primitive library and
        its edge table (energies under the mission's power model). sensor: the camera model.
        prior: (H, W) prior belief. obstacles: (H, W) no-fly cells. world_seed: the seed of
        the world file the prior came from, if any.
    """

    config: MissionConfig
    grid: GridSpec
    lattice: Lattice
    table: EdgeTable
    sensor: SensorModel
    prior: FloatArray
    obstacles: BoolArray
    world_seed: int | None = None


def _fail(config: MissionConfig, key: str, why: str) -> MissionConfigError:
    where = str(config.source) if config.source is not None else "mission"
    return MissionConfigError(f"{where}: {key}: {why}")


def _load_prior(config: MissionConfig, grid: GridSpec) -> tuple[FloatArray, BoolArray, int | None]:
    pc = config.prior
    if pc.uniform is not None:
        return np.full(grid.shape, pc.uniform), np.zeros(grid.shape, dtype=bool), None
    if pc.world is not None:
        from companion.worlds import load_world

        try:
            world = load_world(pc.world)
        except (OSError, ValueError) as exc:
            raise _fail(config, "prior.world", str(exc)) from None
        if world.grid != grid:
            raise _fail(
                config, "prior.world", f"{pc.world} has grid {world.grid}, the mission's area is {grid}"
            )
        return np.array(world.prior), np.array(world.no_fly), world.seed
    assert pc.map is not None
    try:
        prior = np.load(pc.map, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise _fail(config, "prior.map", f"{pc.map}: not a .npy array ({exc})") from None
    if prior.shape != grid.shape or not np.issubdtype(prior.dtype, np.floating):
        raise _fail(
            config,
            "prior.map",
            f"{pc.map} must be a float array of the area's shape {grid.shape}, "
            f"got {prior.dtype} {prior.shape}",
        )
    if not np.all(np.isfinite(prior) & (prior > 0) & (prior < 1)):
        raise _fail(config, "prior.map", f"{pc.map}: every value must be a probability in (0, 1)")
    return np.asarray(prior, dtype=np.float64), np.zeros(grid.shape, dtype=bool), None


def load_assets(config: MissionConfig) -> MissionAssets:
    """Load and cross-check what the mission names (MissionConfigError naming the key)."""
    grid = config.grid
    try:
        lattice = Lattice.load(config.lattice)
    except (OSError, ValueError) as exc:
        raise _fail(config, "lattice", f"{config.lattice}: {exc}") from None
    if lattice.dims != 2:
        raise _fail(config, "lattice", f"{config.lattice} is {lattice.dims}-D; flight needs a 2-D lattice")
    prior, obstacles, seed = _load_prior(config, grid)
    try:
        sensor = SensorModel(config.sensor_config())
    except ValueError as exc:
        raise _fail(config, "sensor", str(exc)) from None
    table = build_edge_table(lattice, power=power_model(config.energy))
    # The content hash is lazy and costs ~60 ms of pure Python; the first checkpoint in flight
    # needs it, and computing it there held the setpoint stream up past 100 ms. Now, on the ground.
    _ = lattice.identity
    for arr in (prior, obstacles):
        arr.flags.writeable = False
    return MissionAssets(config, grid, lattice, table, sensor, prior, obstacles, seed)


def _planner_params(config: MissionConfig) -> dict[str, Any]:
    """The planner's params, a relative ``policy`` path resolved against the mission file's folder
    (like every other path in it) when it exists there."""
    params = dict(config.planner.params)
    policy = params.get("policy")
    if isinstance(policy, str) and config.source is not None and not Path(policy).is_absolute():
        candidate = config.source.parent / policy
        if candidate.exists():
            params["policy"] = str(candidate)
    return params


def make_planner(config: MissionConfig, assets: MissionAssets | None = None) -> Any:
    """The configured planner (``companion.planners.registry``), reset with the mission's seed.

    A ``policy`` parameter given as a relative path is resolved against the mission file's folder
    (like every other path in it) when it exists there. With ``assets``, a planner that can check
    itself against the mission (``check_compatible(lattice, grid)``, e.g. a learned policy pinned
    to a lattice and cell size) is checked now, so a mismatch fails before takeoff.
    """
    from companion.planners.registry import make_planner as registry_make

    try:
        planner = registry_make(config.planner.name, _planner_params(config))
        check = getattr(planner, "check_compatible", None)
        if assets is not None and check is not None:
            check(assets.lattice, assets.grid)
    except (KeyError, ValueError, TypeError) as exc:
        raise _fail(config, "planner", str(exc).strip("'\"")) from None
    planner.reset(config.search.seed)
    return planner


def check_planner(assets: MissionAssets) -> None:
    """Check the configured planner without loading it here, for a mission whose planner runs in its
    own process (``planner.isolate``): a learned policy is checked without torch (its folder, manifest,
    file hashes and fit to the lattice and map; ``companion.planners.registry.preflight``) and loaded
    only in the planner process. MissionConfigError naming the key."""
    from companion.planners.registry import preflight

    config = assets.config
    try:
        preflight(config.planner.name, _planner_params(config), assets.lattice, assets.grid)
    except (KeyError, ValueError, TypeError) as exc:
        raise _fail(config, "planner", str(exc).strip("'\"")) from None


def start_node_ne_m(assets: MissionAssets, from_ne_m: npt.ArrayLike) -> FloatArray:
    """Centre (2,) of the free cell nearest to from_ne_m: where the search starts (hover vertex)."""
    grid = assets.grid
    free = np.argwhere(~assets.obstacles)
    if free.size == 0:
        raise _fail(assets.config, "prior.world", "every cell of the area is a no-fly cell")
    centres = grid.center_of(free)
    d = np.linalg.norm(centres - np.asarray(from_ne_m, dtype=np.float64).reshape(1, 2), axis=1)
    return np.asarray(centres[int(np.argmin(d))], dtype=np.float64)


def farthest_return_j(assets: MissionAssets) -> float:
    """Straight-line return energy (J, with the margin) from the area corner farthest from home."""
    grid, e = assets.grid, assets.config.energy
    o = np.asarray(grid.origin_ne_m)
    s = np.asarray(grid.size_m)
    corners = np.array([o, o + np.array([s[0], 0.0]), o + np.array([0.0, s[1]]), o + s])
    d = float(np.linalg.norm(corners, axis=1).max())
    return float(e.return_margin * line_energy_j(d, e.return_speed_m_s, e.return_accel_m_s2, power_model(e)))


def feasibility_problems(assets: MissionAssets) -> list[str]:
    """Reasons the mission cannot fly as configured (empty: it can)."""
    e = assets.config.energy
    start = start_node_ne_m(assets, (0.0, 0.0))
    d = float(np.linalg.norm(start))
    pm = power_model(e)
    there_and_back = (1 + e.return_margin) * float(
        line_energy_j(d, e.return_speed_m_s, e.return_accel_m_s2, pm)
    )
    cheapest = float(assets.table.energy_j.min())
    alt = assets.config.altitude_m
    up_and_down = climb_energy_j(alt, e, pm) + e.return_margin * landing_energy_j(alt, e, pm)
    need = up_and_down + there_and_back + cheapest + e.reserve_j
    problems = []
    if need > e.budget_j:
        problems.append(
            f"energy.budget_j {e.budget_j:.0f} J cannot cover the takeoff and the landing "
            f"({up_and_down:.0f} J), the transit to the first node and back ({there_and_back:.0f} J), "
            f"one primitive ({cheapest:.0f} J) and the reserve on the ground ({e.reserve_j:.0f} J)"
        )
    if not assets.sensor.radius_cells(assets.config.altitude_m, assets.grid.cell_m) >= 0:
        problems.append("the camera footprint is empty at this altitude")
    return problems


def describe(assets: MissionAssets) -> list[str]:
    """Readable facts about the mission (what ``companion validate`` prints)."""
    c, g, lat, t = assets.config, assets.grid, assets.lattice, assets.table
    r = assets.sensor.radius_cells(c.altitude_m, g.cell_m)
    fp = assets.sensor.footprint(c.altitude_m, g.cell_m)
    return [
        f"area: {g.shape[0]} x {g.shape[1]} cells of {g.cell_m:.3g} m = {g.size_m[0]:.0f} m x "
        f"{g.size_m[1]:.0f} m, south-west corner at ({g.origin_ne_m[0]:.1f}, {g.origin_ne_m[1]:.1f}) m "
        "from home",
        f"altitude: {c.altitude_m:g} m; camera footprint {2 * r + 1} x {2 * r + 1} cells, error rate "
        f"{float(fp.error_rate.min()):.3f}..{float(fp.error_rate.max()):.3f}",
        f"prior: {c.prior.world or c.prior.map or f'uniform {c.prior.uniform}'} "
        f"(mean {assets.prior.mean():.3f}); {int(assets.obstacles.sum())} no-fly cells",
        f"lattice: {lat.name} ({c.lattice}), {lat.n_vertices} vertices, {lat.n_edges} edges, "
        f"v_max {lat.v_max_m_s:g} m/s, primitive {lat.duration_s.min():.1f}..{lat.duration_s.max():.1f} s, "
        f"{t.energy_j.min():.0f}..{t.energy_j.max():.0f} J (mean {t.energy_j.mean():.0f} J)",
        f"planner: {c.planner.name} {dict(c.planner.params) or ''}".rstrip(),
        f"energy: budget {c.energy.budget_j:.0f} J, reserve {c.energy.reserve_j:.0f} J, return from the "
        f"farthest corner {farthest_return_j(assets):.0f} J, about "
        f"{int(c.energy.budget_j // t.energy_j.mean())} primitives at the mean energy",
        f"zenoh: listen {list(c.zenoh.listen)}, connect {list(c.zenoh.connect)}; detections on "
        f"{c.detections_key!r}, status on {c.status_key!r}",
        f"stream: {c.stream.rate_hz:g} Hz, yaw {c.stream.yaw}, geofence margin "
        f"{c.stream.geofence_margin_m:g} m; log dir {c.log_dir}",
    ]
