"""The downward camera's sensor model: footprint and error rates vs altitude and distance.

The camera returns one binary reading ``z`` per ground cell in its footprint (1 = "target
seen"). False-positive and false-negative rates are equal (the paper's symmetric model), so a
cell's reading is described by one error rate ``u``: ``P(z != truth) = u``.

Footprint (which cells are seen)
--------------------------------
The ground footprint is a square centred on the centre of the cell under the UAV, of
half-width ``w(h)`` metres at altitude ``h`` above ground::

    w(h) = ref_half_width_m * h / ref_altitude_m      (a fixed field-of-view camera)
    w(h) = ref_half_width_m                            (footprint_scales_with_altitude=False)

A cell is seen when its centre lies inside that square: Chebyshev offset ``r`` cells with
``r * cell_m <= w(h)``. The footprint radius in cells is therefore ``floor(w(h) / cell_m)``.

Error rate (how reliable each reading is)
-----------------------------------------
With ``d`` the ground distance in metres from the footprint centre to the cell centre
(Chebyshev by default, ``distance_metric="euclidean"`` to change it)::

    u(h, d) = clip(centre_error + error_per_m_altitude * (h - ref_altitude_m)
                   + error_per_m_from_centre * d * ref_altitude_m / h,
                   min_error_rate, max_error_rate)

The centre term grows with altitude (coarser ground sampling); the distance term depends on the
off-nadir angle, so a fixed ground offset counts less as the camera climbs: when the footprint
scales with altitude, the distance term at its edge stays about ``error_per_m_from_centre *
ref_half_width_m`` at every altitude, while the whole footprint gets noisier with altitude.

Defaults reproduce the paper's 2-D setting exactly at ``ref_altitude_m`` = 10 m with 1 m cells:
a 5 x 5 footprint with u = 0.01 + 0.1 * Chebyshev distance in cells (0.01 / 0.11 / 0.21).

The same ``SensorModel`` updates the belief (``log_odds_delta``) and, in simulation, draws
noisy readings from ground truth (``sample_readings``); ``simulate_observation`` lets the
simulated "true" camera differ from the model the belief assumes (model mismatch).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import numpy.typing as npt
import pydantic.dataclasses
from pydantic import model_validator

from companion.configs import CONFIG, Finite, Flag, NonNegative, Positive, load_config, load_config_file
from companion.core.frames import GridSpec

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
UInt8Array = npt.NDArray[np.uint8]

DistanceMetric = Literal["chebyshev", "euclidean"]
DISTANCE_METRICS: tuple[str, ...] = typing.get_args(DistanceMetric)


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class SensorConfig:
    """Camera footprint and error model; see the module docstring for the formulas.

    Attributes:
        ref_altitude_m: altitude above ground (m) at which the paper's 2-D setting holds.
        ref_half_width_m: half the side of the square ground footprint at ref_altitude_m (m).
        footprint_scales_with_altitude: True for a fixed field of view (w grows with h).
        centre_error: error rate at the footprint centre at ref_altitude_m.
        error_per_m_from_centre: error added per metre of ground distance from the centre,
            at ref_altitude_m (scaled by ref_altitude_m / h at other altitudes).
        error_per_m_altitude: error added per metre of altitude above ref_altitude_m.
        distance_metric: "chebyshev" (the paper) or "euclidean" ground distance.
        min_error_rate, max_error_rate: clip range for u; 0 < min <= max < 0.5.
        min_altitude_m, max_altitude_m: altitudes the model is valid for (m above ground).
    """

    ref_altitude_m: Positive = 10.0
    ref_half_width_m: Positive = 2.5
    footprint_scales_with_altitude: Flag = True
    centre_error: NonNegative = 0.01
    error_per_m_from_centre: NonNegative = 0.1
    error_per_m_altitude: NonNegative = 0.004
    distance_metric: DistanceMetric = "chebyshev"
    min_error_rate: Finite = 0.001
    max_error_rate: Finite = 0.45
    min_altitude_m: Positive = 2.0
    max_altitude_m: Positive = 60.0

    @model_validator(mode="after")
    def _ranges_agree(self) -> SensorConfig:
        if not (0 < self.min_error_rate <= self.max_error_rate < 0.5):
            raise ValueError(
                "min_error_rate / max_error_rate must satisfy 0 < min <= max < 0.5, got "
                f"{self.min_error_rate!r} / {self.max_error_rate!r}"
            )
        if not self.min_altitude_m <= self.ref_altitude_m <= self.max_altitude_m:
            raise ValueError(
                "ref_altitude_m must lie in [min_altitude_m, max_altitude_m], got "
                f"{self.ref_altitude_m!r} not in [{self.min_altitude_m!r}, {self.max_altitude_m!r}]"
            )
        return self

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "") -> SensorConfig:
        """From a mapping (e.g. parsed YAML); unknown keys raise ValueError naming the key."""
        return load_config(cls, data, where)

    @classmethod
    def from_yaml(cls, path: Path) -> SensorConfig:
        """From a YAML file of SensorConfig keys (see companion/configs/sensor.yaml)."""
        return load_config_file(cls, path)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class Footprint(NamedTuple):
    """Cells seen from one pose: offsets (K, 2) int64 [d_row_north, d_col_east] from the centre
    cell, row-major order, and each cell's error rate (K,) float64."""

    offsets: IntArray
    error_rate: FloatArray


class Observed(NamedTuple):
    """Footprint clipped to the area: cells (K', 2) int64 and error rates (K',) float64."""

    cells: IntArray
    error_rate: FloatArray


class BatchObserved(NamedTuple):
    """Footprints of M centres at once: flat cell indices (M, K) int64 into the grid's H*W
    (row-major), -1 where the footprint cell lies outside the area, and error rates (K,)."""

    flat_idx: IntArray
    error_rate: FloatArray


class SimulatedObservation(NamedTuple):
    """A simulated camera frame: cells (K, 2) int64, readings z (K,) uint8 drawn with the true
    sensor, and the error rates (K,) the belief's sensor model assumes for those cells."""

    cells: IntArray
    z: UInt8Array
    error_rate: FloatArray


@dataclass(frozen=True)
class SensorModel:
    """Footprints, error rates, simulated readings and log-odds increments of one camera."""

    config: SensorConfig = field(default_factory=SensorConfig)
    _cache: dict[tuple[float, float], Footprint] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @property
    def ref_altitude_m(self) -> float:
        return self.config.ref_altitude_m

    def _check_altitude(self, altitude_m: float | None) -> float:
        h = self.config.ref_altitude_m if altitude_m is None else float(altitude_m)
        lo, hi = self.config.min_altitude_m, self.config.max_altitude_m
        if not (math.isfinite(h) and lo <= h <= hi):
            raise ValueError(f"altitude_m must be finite and within [{lo}, {hi}] m, got {altitude_m!r}")
        return h

    def half_width_m(self, altitude_m: float | None = None) -> float:
        """Half-width w(h) of the square ground footprint in metres."""
        h = self._check_altitude(altitude_m)
        cfg = self.config
        if not cfg.footprint_scales_with_altitude:
            return cfg.ref_half_width_m
        return cfg.ref_half_width_m * h / cfg.ref_altitude_m

    def radius_cells(self, altitude_m: float | None = None, cell_m: float = 1.0) -> int:
        """Footprint radius in cells: the footprint is (2r+1) x (2r+1) cells."""
        _check_cell_m(cell_m)
        return math.floor(self.half_width_m(altitude_m) / cell_m + 1e-9)

    def error_rate_at(self, offsets: npt.ArrayLike, altitude_m: float | None = None,
                      cell_m: float = 1.0) -> FloatArray:
        """Error rates (K,) for cell offsets (K, 2) from the footprint centre (any offsets, also
        beyond this model's own footprint, as a mismatched true camera may see them)."""
        h = self._check_altitude(altitude_m)
        _check_cell_m(cell_m)
        off = np.asarray(offsets, dtype=np.float64).reshape(-1, 2) * cell_m
        cfg = self.config
        if cfg.distance_metric == "chebyshev":
            d_m = np.max(np.abs(off), axis=1)
        else:
            d_m = np.hypot(off[:, 0], off[:, 1])
        u = (cfg.centre_error + cfg.error_per_m_altitude * (h - cfg.ref_altitude_m)
             + cfg.error_per_m_from_centre * d_m * (cfg.ref_altitude_m / h))
        return np.clip(u, cfg.min_error_rate, cfg.max_error_rate)

    def footprint(self, altitude_m: float | None = None, cell_m: float = 1.0) -> Footprint:
        """The footprint at ``altitude_m`` (default: the reference altitude) for cells of
        ``cell_m`` metres. The arrays are cached and read-only."""
        h = self._check_altitude(altitude_m)
        key = (h, float(cell_m))
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        r = self.radius_cells(h, cell_m)
        ii, jj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        offsets = np.stack([ii.ravel(), jj.ravel()], axis=1).astype(np.int64)
        error = self.error_rate_at(offsets, h, cell_m)
        offsets.flags.writeable = False
        error.flags.writeable = False
        fp = Footprint(offsets, error)
        if len(self._cache) < 4096:
            self._cache[key] = fp
        return fp

    def observe(self, grid: GridSpec, center_cell: npt.ArrayLike | None = None,
                altitude_m: float | None = None, *, position_ne_m: npt.ArrayLike | None = None) -> Observed:
        """Cells seen from above ``center_cell`` (i, j) or from ``position_ne_m`` (north, east m),
        clipped to the area (a footprint wholly outside gives K' = 0)."""
        center = _center_cell(grid, center_cell, position_ne_m)
        fp = self.footprint(altitude_m, grid.cell_m)
        cells = fp.offsets + center
        inside = grid.contains_cells(cells)
        return Observed(cells[inside], fp.error_rate[inside])

    def observe_batch(self, grid: GridSpec, center_cells: npt.ArrayLike,
                      altitude_m: float | None = None) -> BatchObserved:
        """Footprints of M centre cells (M, 2) at one altitude, as flat indices with -1 padding
        (the layout ``belief.apply_readings`` takes for a batch)."""
        centers = _int_cells(center_cells, "center_cells")
        fp = self.footprint(altitude_m, grid.cell_m)
        cells = centers[:, None, :] + fp.offsets[None, :, :]
        inside = grid.contains_cells(cells)
        flat = cells[..., 0] * grid.shape[1] + cells[..., 1]
        return BatchObserved(np.where(inside, flat, -1).astype(np.int64), fp.error_rate)

    def sample_readings(self, truth_occupied: npt.ArrayLike, error_rate: npt.ArrayLike,
                        rng: np.random.Generator) -> UInt8Array:
        """Noisy readings z (K,) uint8 of cells whose truth (K,) bool is given: z = truth,
        flipped with probability error_rate (K,)."""
        return sample_readings(truth_occupied, error_rate, rng)

    def log_odds_delta(self, z: npt.ArrayLike, error_rate: npt.ArrayLike) -> FloatArray:
        """Log-odds increments (K,): +log((1-u)/u) for z = 1, -log((1-u)/u) for z = 0."""
        return log_odds_delta(z, error_rate)

    def simulate_observation(self, grid: GridSpec, truth_mask: npt.ArrayLike, center_cell: npt.ArrayLike,
                             altitude_m: float | None, rng: np.random.Generator,
                             true_sensor: SensorModel | None = None) -> SimulatedObservation:
        """One simulated frame over ``truth_mask`` (H, W) bool. The true camera (``true_sensor``,
        default: this model) decides which cells are seen and how noisy they are; the returned
        error rates are the ones this model (the belief's) assumes for those cells."""
        truth = np.asarray(truth_mask, dtype=bool)
        if truth.shape != grid.shape:
            raise ValueError(f"truth_mask must have the grid's shape {grid.shape}, got {truth.shape}")
        true_model = self if true_sensor is None else true_sensor
        center = _center_cell(grid, center_cell, None)
        seen = true_model.observe(grid, center, altitude_m)
        z = sample_readings(truth[seen.cells[:, 0], seen.cells[:, 1]], seen.error_rate, rng)
        if true_model is self or true_model.config == self.config:
            assumed = seen.error_rate
        else:
            assumed = self.error_rate_at(seen.cells - center, altitude_m, grid.cell_m)
        return SimulatedObservation(seen.cells, z, assumed)


def _check_cell_m(cell_m: float) -> None:
    if not (math.isfinite(cell_m) and cell_m > 0):
        raise ValueError(f"cell_m must be a positive finite number, got {cell_m!r}")


def _int_cells(cells: npt.ArrayLike, name: str) -> IntArray:
    arr = np.asarray(cells)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (M, 2), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must be integer cell indices, got dtype {arr.dtype}")
    return arr.astype(np.int64)


def _center_cell(grid: GridSpec, center_cell: npt.ArrayLike | None,
                 position_ne_m: npt.ArrayLike | None) -> IntArray:
    """The centre cell (2,) int64 from exactly one of a cell or a (north, east) position."""
    if (center_cell is None) == (position_ne_m is None):
        raise ValueError("give exactly one of center_cell or position_ne_m")
    if position_ne_m is not None:
        pos = np.asarray(position_ne_m, dtype=np.float64)
        if pos.shape != (2,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"position_ne_m must be two finite numbers (north, east), got {position_ne_m!r}")
        return grid.cell_of(pos)
    return _int_cells(np.asarray(center_cell).reshape(1, -1), "center_cell")[0]


def _check_error_rate(error_rate: npt.ArrayLike, k: int, closed: bool) -> FloatArray:
    u = np.asarray(error_rate, dtype=np.float64)
    if u.shape != (k,):
        raise ValueError(f"error_rate must have shape ({k},) like the readings, got {u.shape}")
    if k == 0:
        return u
    lo, hi = u.min(), u.max()  # NaN propagates into both and fails the test below
    if (lo >= 0 and hi <= 1) if closed else (lo > 0 and hi < 1):
        return u
    bad = ~np.isfinite(u) | ((u < 0) | (u > 1) if closed else (u <= 0) | (u >= 1))
    idx = int(np.flatnonzero(bad)[0])
    span = "[0, 1]" if closed else "(0, 1)"
    raise ValueError(f"error_rate[{idx}] = {u[idx]!r} must be a finite number in {span}")


def sample_readings(truth_occupied: npt.ArrayLike, error_rate: npt.ArrayLike,
                    rng: np.random.Generator) -> UInt8Array:
    """Readings z (K,) uint8: truth (K,) bool, each flipped with probability error_rate (K,)."""
    truth = np.asarray(truth_occupied)
    if truth.ndim != 1 or truth.dtype != np.bool_:
        raise ValueError(
            f"truth_occupied must be a 1-D bool array, got shape {truth.shape} dtype {truth.dtype}"
        )
    u = _check_error_rate(error_rate, truth.shape[0], closed=True)
    flip = rng.random(truth.shape[0]) < u
    return (truth ^ flip).astype(np.uint8)


def log_odds_delta(z: npt.ArrayLike, error_rate: npt.ArrayLike) -> FloatArray:
    """Log-odds increments (K,) of readings z (K,) in {0, 1} with error rates (K,) in (0, 1):
    ``log p(z|occupied) / p(z|free)`` = +log((1-u)/u) for z = 1 and -log((1-u)/u) for z = 0."""
    zf = np.asarray(z, dtype=np.float64)
    if zf.ndim != 1:
        raise ValueError(f"z must be a 1-D array of readings, got shape {zf.shape}")
    sign = 2.0 * zf - 1.0  # +1 / -1 for valid readings
    if zf.size:
        mag = np.abs(sign)
        if not (mag.min() == 1.0 and mag.max() == 1.0):  # NaN fails both
            idx = int(np.flatnonzero((zf != 0) & (zf != 1))[0])
            raise ValueError(f"z[{idx}] = {zf[idx]!r}: readings must be 0 or 1")
    u = _check_error_rate(error_rate, zf.shape[0], closed=False)
    return np.asarray(sign * (np.log1p(-u) - np.log(u)))
