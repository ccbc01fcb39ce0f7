"""Search worlds: a ground-truth GMM with unique target cells, and the perturbed prior the agent gets.

Generation (the paper's "Environment Generation", defaults = its reference implementation):

1. Ground truth: a Gaussian mixture of 3-4 equally weighted components, centres uniform over
   the area, covariance diagonal in [30, 40] cells^2 and off-diagonal in [0, 15) cells^2,
   evaluated at cell centres and normalised to sum 1 (``truth_density``).
2. Targets: 10-29 *distinct* cells drawn from the ground truth without replacement.
3. Prior, the paper's three perturbations, each with a knob::

       prior = clip(tau * GT'/max(GT') + (1 - tau) * NoiseGMM/max(NoiseGMM) + D, 0.1, 0.9)

   * centre shift: GT' is the GT with each centre moved by N(0, centre_shift_std_cells^2)
     (0 by default, as in the reference implementation);
   * GMM noise: tau = clip(N(gt_weight_mean, gt_weight_std^2), 0, 1) (half of the maps get
     tau = 0, a pure-noise prior); the noise GMM has n_GT + 5 components whose centres lie at
     least ``noise_min_separation_cells`` from every GT centre;
   * discrete noise: D = 0.2 * clip(|N(0.5, 1)|, 1e-6, 0.3), independently per cell.
4. No-fly rectangles (optional): fixed ones from the config plus ``random_no_fly`` random ones.
5. A start cell, uniform over the cells outside no-fly zones.

Each stage draws from its own random stream spawned from the seed, so the same seed gives the
same ground truth and targets whatever the prior or no-fly knobs.

``World.kl`` is the symmetric (Jeffreys) KL divergence of the prior and the ground truth, both
normalised to sum 1 (``prior_truth_kl``). By default (``kl_truth_map="clipped"``) the ground
truth enters on the prior's scale, ``clip(GT/max(GT), prior_min, prior_max)``: that is the form
that reproduces the reference implementation's published figures (mean ~0.7, range ~0.1-1.5 at
the defaults). ``kl_truth_map="density"`` uses the raw GT density instead: mean ~1.3 with a long
tail to ~4.7 over seeds 0-99 (GMM tails far from every component are tiny, and the prior's 0.1
floor makes ``Q log(Q/P)`` large there).

World files (``save_world`` / ``load_world``, format in ``companion.worlds.files``) are read by the
benchmark, the training environment and the SITL camera.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
import numpy.typing as npt
import pydantic.dataclasses
from pydantic import Field, Strict, model_validator

from companion.configs import (
    CONFIG,
    Finite,
    Flag,
    Integer,
    NonNegative,
    Number,
    Positive,
    load_config,
    load_config_file,
)
from companion.core.frames import GridSpec
from companion.core.metrics import KL_BIN_EDGES, KLHistogram, kl_histogram, symmetric_kl

if TYPE_CHECKING:
    from companion.core.belief import BeliefMap

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

_DISCRETE_NOISE_FLOOR = 1e-6
KLTruthMap = Literal["clipped", "density"]
KL_TRUTH_MAPS: tuple[str, ...] = typing.get_args(KLTruthMap)
_STREAMS = ("no_fly", "ground_truth", "targets", "prior", "start")

Rect = tuple[int, int, int, int]


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class WorldConfig:
    """How to generate a world; every length is in cells unless its name says metres.

    Attributes:
        rows, cols: area size in cells (north, east); cell_m: cell edge (m);
            origin_n_m, origin_e_m: south-west corner of the area in local NED (m).
        gt_components_min/max: number of ground-truth GMM components (inclusive range).
        cov_diag_min/max_cells2: range of the covariance diagonal (cells^2).
        cov_offdiag_max_cells2: the off-diagonal is uniform in [0, this) (cells^2).
        targets_min/max: number of distinct target cells (inclusive range).
        targets_avoid_no_fly: never place targets inside no-fly rectangles.
        gt_weight_mean/std: tau = clip(N(mean, std^2), 0, 1), the GT's weight in the prior.
        centre_shift_std_cells: std of the shift of each GT centre in the prior (0 = off).
        noise_extra_components: the noise GMM has n_GT + this many components.
        noise_min_separation_cells: minimum distance of noise centres from every GT centre.
        discrete_noise_scale/mean/std/max: D = scale * clip(|N(mean, std^2)|, 1e-6, max).
        prior_min/max: final clip of the prior, 0 < min < max < 1.
        kl_truth_map: "clipped" or "density": how the GT enters World.kl (module docstring).
        no_fly_rects: fixed no-fly rectangles (row_start, col_start, row_stop, col_stop),
            half-open like Python slices.
        random_no_fly: number of extra random no-fly rectangles, with sides uniform in
            [random_no_fly_side_min, random_no_fly_side_max] cells.
    """

    rows: Annotated[int, Strict(), Field(gt=0)] = 30
    cols: Annotated[int, Strict(), Field(gt=0)] = 30
    cell_m: Positive = 1.0
    origin_n_m: Finite = 0.0
    origin_e_m: Finite = 0.0
    gt_components_min: Annotated[int, Strict(), Field(ge=1)] = 3
    gt_components_max: Integer = 4
    cov_diag_min_cells2: Annotated[float, Strict(), Field(gt=0)] = 30.0
    cov_diag_max_cells2: Number = 40.0
    cov_offdiag_max_cells2: Number = 15.0
    targets_min: Annotated[int, Strict(), Field(ge=1)] = 10
    targets_max: Integer = 29
    targets_avoid_no_fly: Flag = False
    gt_weight_mean: Finite = 0.0
    gt_weight_std: NonNegative = 0.25
    centre_shift_std_cells: NonNegative = 0.0
    noise_extra_components: Annotated[int, Strict(), Field(ge=0)] = 5
    noise_min_separation_cells: NonNegative = 4.0
    discrete_noise_scale: NonNegative = 0.2
    discrete_noise_mean: Finite = 0.5
    discrete_noise_std: NonNegative = 1.0
    discrete_noise_max: Annotated[float, Strict(), Field(ge=_DISCRETE_NOISE_FLOOR)] = 0.3
    prior_min: Number = 0.1
    prior_max: Number = 0.9
    kl_truth_map: KLTruthMap = "clipped"
    no_fly_rects: tuple[tuple[Integer, Integer, Integer, Integer], ...] = ()
    random_no_fly: Annotated[int, Strict(), Field(ge=0)] = 0
    random_no_fly_side_min: Annotated[int, Strict(), Field(ge=1)] = 2
    random_no_fly_side_max: Integer = 5

    @model_validator(mode="after")
    def _fields_agree(self) -> WorldConfig:
        c = self

        def need(ok: bool, name: str, rule: str) -> None:
            if not ok:
                raise ValueError(f"{name} {rule}, got {getattr(c, name)!r}")

        need(c.gt_components_max >= c.gt_components_min, "gt_components_max", "must be >= gt_components_min")
        need(c.cov_diag_max_cells2 >= c.cov_diag_min_cells2, "cov_diag_max_cells2",
             "must be >= cov_diag_min_cells2")
        need(0 <= c.cov_offdiag_max_cells2 < c.cov_diag_min_cells2, "cov_offdiag_max_cells2",
             "must be in [0, cov_diag_min_cells2) so every covariance is positive definite")
        need(c.targets_max >= c.targets_min, "targets_max", "must be >= targets_min")
        need(c.targets_max <= c.rows * c.cols, "targets_max", "must not exceed the number of cells")
        need(0 < c.prior_min < c.prior_max < 1, "prior_min", "and prior_max must satisfy 0 < min < max < 1")
        for k, (r0, c0, r1, c1) in enumerate(c.no_fly_rects):
            if not (0 <= r0 < r1 <= c.rows and 0 <= c0 < c1 <= c.cols):
                raise ValueError(f"no_fly_rects[{k}] = {[r0, c0, r1, c1]} must be a non-empty "
                                 f"rectangle inside the {c.rows} x {c.cols} grid")
        need(c.random_no_fly_side_min <= c.random_no_fly_side_max <= min(c.rows, c.cols),
             "random_no_fly_side_max", "must be in [random_no_fly_side_min, min(rows, cols)]")
        return self

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "") -> WorldConfig:
        """From a mapping (parsed YAML or a world file header); unknown keys raise ValueError."""
        return load_config(cls, data, where)

    @classmethod
    def from_yaml(cls, path: Path) -> WorldConfig:
        """From a YAML file of WorldConfig keys (see companion/configs/worlds.yaml)."""
        return load_config_file(cls, path)

    def to_dict(self) -> dict[str, Any]:
        """JSON/YAML-ready mapping (rectangles as lists)."""
        d = dataclasses.asdict(self)
        d["no_fly_rects"] = [list(r) for r in self.no_fly_rects]
        return d

    @property
    def grid(self) -> GridSpec:
        return GridSpec((self.rows, self.cols), self.cell_m, (self.origin_n_m, self.origin_e_m))


@dataclass(frozen=True, eq=False)
class World:
    """One generated (or loaded) search world; arrays are read-only.

    Attributes:
        grid: the search area.
        truth_density: (H, W) float64 ground-truth distribution, >= 0, sums to 1.
        targets: (K, 2) int64 distinct target cells, row-major order.
        target_mask: (H, W) bool, True at the targets.
        prior: (H, W) float64 prior belief, strictly inside (0, 1).
        no_fly: (H, W) bool no-fly cells.
        seed: the seed it was generated from; config: how.
        kl: symmetric KL divergence of prior vs truth_density (nats).
        tau: the GT's weight in the prior; start_cell: (row, col) where the UAV starts.
    """

    grid: GridSpec
    truth_density: FloatArray
    targets: IntArray
    target_mask: BoolArray
    prior: FloatArray
    no_fly: BoolArray
    seed: int
    config: WorldConfig
    kl: float
    tau: float
    start_cell: tuple[int, int]

    def __post_init__(self) -> None:
        check_world(self)
        for arr in (self.truth_density, self.targets, self.target_mask, self.prior, self.no_fly):
            arr.flags.writeable = False

    @property
    def n_targets(self) -> int:
        return int(self.targets.shape[0])

    def new_belief(self, found_threshold: float = 0.95) -> BeliefMap:
        """A fresh belief map for an episode in this world: its prior and its no-fly cells."""
        from companion.core.belief import BeliefMap

        return BeliefMap(self.grid, self.prior, found_threshold, self.no_fly)


def check_world(w: World) -> None:
    """Validate a World's fields against each other; ValueError naming the field."""
    shape = w.grid.shape
    if w.grid != w.config.grid:
        raise ValueError(f"World.grid {w.grid} does not match the grid of its config {w.config.grid}")
    for name in ("truth_density", "prior", "target_mask", "no_fly"):
        arr = getattr(w, name)
        if not isinstance(arr, np.ndarray) or arr.shape != shape:
            raise ValueError(f"World.{name} must be an array of shape {shape}, got "
                             f"{getattr(arr, 'shape', type(arr).__name__)}")
    if w.target_mask.dtype != np.bool_ or w.no_fly.dtype != np.bool_:
        raise ValueError("World.target_mask and World.no_fly must be bool arrays")
    d = w.truth_density
    if d.dtype != np.float64 or not np.all(np.isfinite(d)) or np.any(d < 0) or not math.isclose(
            float(d.sum()), 1.0, rel_tol=1e-9):
        raise ValueError("World.truth_density must be float64, finite, >= 0 and sum to 1")
    p = w.prior
    if p.dtype != np.float64 or not np.all(np.isfinite(p) & (p > 0) & (p < 1)):
        raise ValueError("World.prior must be float64 with every value strictly inside (0, 1)")
    _check_targets(w)
    i, j = w.start_cell
    if not (0 <= i < shape[0] and 0 <= j < shape[1]) or w.no_fly[i, j]:
        raise ValueError(f"World.start_cell {w.start_cell} must be a cell of the grid outside no-fly zones")
    if not (math.isfinite(w.kl) and w.kl >= 0):
        raise ValueError(f"World.kl must be finite and >= 0, got {w.kl!r}")
    if not 0 <= w.tau <= 1:
        raise ValueError(f"World.tau must be in [0, 1], got {w.tau!r}")


def _check_targets(w: World) -> None:
    t = w.targets
    if not isinstance(t, np.ndarray) or t.dtype != np.int64 or t.ndim != 2 or t.shape[1] != 2:
        raise ValueError(f"World.targets must be an int64 array of shape (K, 2), got "
                         f"{getattr(t, 'shape', None)} {getattr(t, 'dtype', type(t).__name__)}")
    if not np.all(w.grid.contains_cells(t)):
        raise ValueError("World.targets has cells outside the grid")
    mask = np.zeros(w.grid.shape, dtype=bool)
    mask[t[:, 0], t[:, 1]] = True
    if int(mask.sum()) != t.shape[0]:
        raise ValueError("World.targets must be distinct cells")
    if not np.array_equal(mask, w.target_mask):
        raise ValueError("World.target_mask does not match World.targets")


def gmm_density(means: FloatArray, covs: FloatArray, shape: tuple[int, int]) -> FloatArray:
    """Equal-weight Gaussian mixture evaluated at the cell centres (i + 0.5, j + 0.5), in cells.

    Args: means (C, 2) cells; covs (C, 2, 2) cells^2, positive definite; shape (H, W).
    Returns: (H, W) density (not normalised over the grid).
    """
    ii, jj = np.meshgrid(np.arange(shape[0]) + 0.5, np.arange(shape[1]) + 0.5, indexing="ij")
    pts = np.stack([ii, jj], axis=-1).reshape(-1, 2)
    inv = np.linalg.inv(covs)
    det = np.linalg.det(covs)
    d = pts[None, :, :] - means[:, None, :]
    maha = np.einsum("cpi,cij,cpj->cp", d, inv, d)
    pdf = np.exp(-0.5 * maha) / (2 * np.pi * np.sqrt(det))[:, None]
    return np.asarray(pdf.mean(axis=0).reshape(shape), dtype=np.float64)


def prior_truth_kl(truth_density: npt.ArrayLike, prior: npt.ArrayLike, config: WorldConfig) -> float:
    """World.kl: symmetric KL of the prior vs the ground truth as ``config.kl_truth_map`` says."""
    gt = np.asarray(truth_density, dtype=np.float64)
    if config.kl_truth_map == "clipped":
        gt = np.clip(gt / gt.max(), config.prior_min, config.prior_max)
    return float(symmetric_kl(gt, prior))


def generate_world(seed: int, config: WorldConfig | None = None) -> World:
    """Generate the world of ``seed`` (a non-negative int) under ``config`` (default: the paper's)."""
    cfg = WorldConfig() if config is None else config
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    streams = dict(zip(_STREAMS, (np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(
        len(_STREAMS))), strict=True))
    shape = (cfg.rows, cfg.cols)
    no_fly = _no_fly_mask(cfg, streams["no_fly"])
    means, covs = _sample_components(cfg, streams["ground_truth"], _randint(streams["ground_truth"],
                                     cfg.gt_components_min, cfg.gt_components_max))
    density = gmm_density(means, covs, shape)
    density /= density.sum()
    targets = _sample_targets(cfg, density, no_fly, streams["targets"])
    prior, tau = _perturbed_prior(cfg, means, covs, streams["prior"])
    free = np.flatnonzero(~no_fly.ravel())
    if free.size == 0:
        raise ValueError("the no-fly rectangles cover the whole area: no start cell")
    start = divmod(int(streams["start"].choice(free)), cfg.cols)
    target_mask = np.zeros(shape, dtype=bool)
    target_mask[targets[:, 0], targets[:, 1]] = True
    return World(cfg.grid, density, targets, target_mask, prior, no_fly, int(seed), cfg,
                 prior_truth_kl(density, prior, cfg), tau, (int(start[0]), int(start[1])))


def generate_suite(n: int, seed: int = 0, config: WorldConfig | None = None) -> list[World]:
    """``n`` worlds of seeds ``seed, seed + 1, ..., seed + n - 1`` (each regenerable alone)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    return [generate_world(seed + k, config) for k in range(n)]


@dataclass(frozen=True, eq=False)
class WorldPool:
    """Worlds generated once, for training loops that would otherwise spend a fifth of their time
    generating a world per episode: ``size`` worlds of seeds ``seed, seed + 1, ...`` under
    ``config``. An episode whose world seed is s plays ``worlds[s % size]``, so episodes stay
    reproducible from their seeds; the cost is that training sees ``size`` distinct worlds.

    Attributes:
        config: the generation settings of every world of the pool.
        seed: the seed of ``worlds[0]``.
        worlds: the worlds, ``worlds[k].seed == seed + k``.
    """

    config: WorldConfig
    seed: int
    worlds: tuple[World, ...]

    @classmethod
    def generate(cls, size: int, seed: int = 0, config: WorldConfig | None = None) -> WorldPool:
        """Generate ``size`` (>= 1) worlds of seeds ``seed .. seed + size - 1`` (~5 ms each on the paper's
        30 x 30 area)."""
        if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
            raise ValueError(f"world pool size must be an integer >= 1, got {size!r}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"world pool seed must be a non-negative integer, got {seed!r}")
        cfg = WorldConfig() if config is None else config
        return cls(cfg, int(seed), tuple(generate_world(int(seed) + k, cfg) for k in range(int(size))))

    def __len__(self) -> int:
        return len(self.worlds)

    def pick(self, world_seed: int) -> World:
        """The world an episode of world seed ``world_seed`` (>= 0) plays."""
        if world_seed < 0:
            raise ValueError(f"world seed must be non-negative, got {world_seed}")
        return self.worlds[int(world_seed) % len(self.worlds)]


def _randint(rng: np.random.Generator, lo: int, hi: int) -> int:
    return int(rng.integers(lo, hi + 1))


def _sample_components(cfg: WorldConfig, rng: np.random.Generator, n: int) -> tuple[FloatArray, FloatArray]:
    """n component centres (n, 2) uniform over the area and covariances (n, 2, 2), in cells."""
    means = rng.uniform((0.0, 0.0), (cfg.rows, cfg.cols), size=(n, 2))
    return means, _sample_covs(cfg, rng, n)


def _sample_covs(cfg: WorldConfig, rng: np.random.Generator, n: int) -> FloatArray:
    diag = rng.uniform(cfg.cov_diag_min_cells2, cfg.cov_diag_max_cells2, size=(n, 2))
    off = rng.uniform(0.0, cfg.cov_offdiag_max_cells2, size=n)
    covs = np.zeros((n, 2, 2))
    covs[:, 0, 0], covs[:, 1, 1] = diag[:, 0], diag[:, 1]
    covs[:, 0, 1] = covs[:, 1, 0] = off
    return covs


def _sample_targets(cfg: WorldConfig, density: FloatArray, no_fly: BoolArray,
                    rng: np.random.Generator) -> IntArray:
    """Distinct target cells (K, 2), row-major order, drawn from the density without replacement."""
    p = density.ravel().copy()
    if cfg.targets_avoid_no_fly:
        p[no_fly.ravel()] = 0.0
    n = _randint(rng, cfg.targets_min, cfg.targets_max)
    n_possible = int(np.count_nonzero(p))
    if n_possible < n:
        raise ValueError(f"only {n_possible} cells can hold targets but {n} were requested")
    flat = np.sort(rng.choice(p.size, size=n, replace=False, p=p / p.sum()))
    return np.stack([flat // cfg.cols, flat % cfg.cols], axis=1).astype(np.int64)


def _noise_centres(cfg: WorldConfig, gt_means: FloatArray, rng: np.random.Generator, n: int) -> FloatArray:
    """n noise centres, each at least noise_min_separation_cells from every GT centre where the
    area allows it (rejection sampling, 200 tries per centre, then the farthest candidate)."""
    out = np.empty((n, 2))
    for k in range(n):
        cand = rng.uniform((0.0, 0.0), (cfg.rows, cfg.cols), size=(200, 2))
        dist = np.min(np.linalg.norm(cand[:, None, :] - gt_means[None, :, :], axis=-1), axis=1)
        ok = np.flatnonzero(dist >= cfg.noise_min_separation_cells)
        out[k] = cand[ok[0]] if ok.size else cand[int(np.argmax(dist))]
    return out


def _perturbed_prior(cfg: WorldConfig, means: FloatArray, covs: FloatArray,
                     rng: np.random.Generator) -> tuple[FloatArray, float]:
    """The prior (H, W) in [prior_min, prior_max] and tau (see the module docstring)."""
    shape = (cfg.rows, cfg.cols)
    tau = float(np.clip(rng.normal(cfg.gt_weight_mean, cfg.gt_weight_std), 0.0, 1.0))
    shift = rng.normal(0.0, 1.0, size=means.shape) * cfg.centre_shift_std_cells
    shifted = np.clip(means + shift, (0.0, 0.0), (cfg.rows, cfg.cols))
    gt = gmm_density(shifted, covs, shape)
    n_noise = means.shape[0] + cfg.noise_extra_components
    noise = np.zeros(shape)
    if n_noise > 0:
        noise = gmm_density(_noise_centres(cfg, means, rng, n_noise), _sample_covs(cfg, rng, n_noise), shape)
        noise /= noise.max()
    raw = np.abs(rng.normal(cfg.discrete_noise_mean, cfg.discrete_noise_std, size=shape))
    discrete = cfg.discrete_noise_scale * np.clip(raw, _DISCRETE_NOISE_FLOOR, cfg.discrete_noise_max)
    prior = tau * gt / gt.max() + (1.0 - tau) * noise + discrete
    return np.clip(prior, cfg.prior_min, cfg.prior_max), tau


def _no_fly_mask(cfg: WorldConfig, rng: np.random.Generator) -> BoolArray:
    """(H, W) bool: the fixed rectangles plus cfg.random_no_fly random ones."""
    mask = np.zeros((cfg.rows, cfg.cols), dtype=bool)
    for r0, c0, r1, c1 in cfg.no_fly_rects:
        mask[r0:r1, c0:c1] = True
    for _ in range(cfg.random_no_fly):
        h = _randint(rng, cfg.random_no_fly_side_min, cfg.random_no_fly_side_max)
        w = _randint(rng, cfg.random_no_fly_side_min, cfg.random_no_fly_side_max)
        r0, c0 = _randint(rng, 0, cfg.rows - h), _randint(rng, 0, cfg.cols - w)
        mask[r0:r0 + h, c0:c0 + w] = True
    return mask


__all__ = [
    "KL_BIN_EDGES", "KL_TRUTH_MAPS", "KLHistogram", "World", "WorldConfig", "WorldPool", "generate_suite",
    "generate_world", "gmm_density", "kl_histogram", "prior_truth_kl", "symmetric_kl",
]
