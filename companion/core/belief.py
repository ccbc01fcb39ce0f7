"""The log-odds belief map over a search area: target occupancy, coverage and obstacles.

Each cell holds the log-odds ``l = log(b / (1 - b))`` of the belief ``b`` that a target is in
it. A reading ``z`` with error rate ``u`` adds ``+/- log((1 - u) / u)`` (see
``companion.core.sensor.log_odds_delta``); ``b = sigmoid(l)``. A target is "found" when
``b >= found_threshold`` (0.95, the paper's). Entropies are binary entropies in bits.

Log-odds are clamped to ``[-LOG_ODDS_LIMIT, LOG_ODDS_LIMIT]`` after every update (readings of
one call are summed first, then clamped), the usual occupancy-mapping guard that keeps every
belief strictly inside (0, 1) (also in float32) and lets later readings overturn a run of
earlier ones. The limit (b = 1 - 1.1e-7) is far beyond the found threshold.

Two layers:

* pure array functions over one map (H, W) or a batch (N, H, W), used by the batched
  training environment: ``apply_readings``, ``prob_from_log_odds``, ``log_odds_from_prob``,
  ``cell_entropy_bits``, ``entropy_bits``, ``found_mask``;
* ``BeliefMap``: one map with validation, coverage counts and an obstacle (no-fly) mask, used by
  the planners, the benchmark and the flight daemon (``to_arrays``/``from_arrays`` for its
  atomic checkpoints).

Readings of cells inside obstacles update the belief like any other: a no-fly zone can still be
looked into from outside.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.special import expit

from companion.core.frames import GridSpec
from companion.core.sensor import log_odds_delta

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

LOG_ODDS_LIMIT = 16.0
DEFAULT_FOUND_THRESHOLD = 0.95
CHECKPOINT_VERSION = 1
_LN2 = math.log(2.0)


def log_odds_from_prob(prob: npt.ArrayLike, limit: float = LOG_ODDS_LIMIT) -> FloatArray:
    """Log-odds (same shape) of probabilities in (0, 1), clamped to +/- limit."""
    p = np.asarray(prob, dtype=np.float64)
    with np.errstate(divide="ignore"):
        lo = np.log(p) - np.log1p(-p)
    return np.clip(lo, -limit, limit)


def prob_from_log_odds(log_odds: npt.ArrayLike) -> npt.NDArray[np.floating[Any]]:
    """Belief sigmoid(l), elementwise, keeping the input's float dtype (float32 stays float32)."""
    arr = np.asarray(log_odds)
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
    return np.asarray(expit(arr))


def cell_entropy_bits(prob: npt.ArrayLike) -> FloatArray:
    """Binary entropy in bits of each cell's belief, elementwise (0 where b is exactly 0 or 1)."""
    p = np.asarray(prob, dtype=np.float64)
    q = 1.0 - p
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -(p * np.log2(p) + q * np.log2(q))
    return np.where((p > 0) & (q > 0), h, 0.0)


def entropy_bits(prob: npt.ArrayLike) -> FloatArray | float:
    """Total map entropy in bits: a float for one map (H, W), an array (N,) for a batch (N, H, W)."""
    p = np.asarray(prob, dtype=np.float64)
    if p.ndim < 2:
        raise ValueError(f"entropy_bits needs maps of shape (H, W) or (N, H, W), got {p.shape}")
    total = cell_entropy_bits(p).sum(axis=(-2, -1))
    return float(total) if p.ndim == 2 else total


def entropy_bits_from_log_odds(log_odds: npt.ArrayLike) -> FloatArray:
    """Per-cell binary entropy in bits straight from log-odds (one pass, no 0*log 0 issues):
    ``H = (softplus(l) - l * sigmoid(l)) / ln 2``."""
    lo = np.asarray(log_odds, dtype=np.float64)
    return (np.logaddexp(0.0, lo) - lo * expit(lo)) / _LN2


def found_mask(prob: npt.ArrayLike, threshold: float = DEFAULT_FOUND_THRESHOLD) -> BoolArray:
    """Cells whose belief is at least ``threshold`` (same shape as prob)."""
    return np.asarray(prob) >= threshold


def apply_readings(log_odds: npt.NDArray[np.floating[Any]], flat_idx: npt.ArrayLike, delta: npt.ArrayLike,
                   *, limit: float = LOG_ODDS_LIMIT, inplace: bool = False) -> npt.NDArray[np.floating[Any]]:
    """Add log-odds increments to cells, as one vectorized operation.

    Args:
        log_odds: one map (H, W) or a batch (N, H, W), float.
        flat_idx: row-major cell indices into H*W: (K,) for one map, (N, K) for a batch;
            negative entries are padding and ignored. Repeated cells accumulate.
        delta: increments broadcastable to flat_idx's shape (see sensor.log_odds_delta).
        limit: clamp of the touched cells' log-odds, |l| <= limit.
        inplace: update ``log_odds`` itself (must be C-contiguous) instead of a copy.

    Returns:
        The updated map(s), same shape and dtype.
    """
    lo = np.asarray(log_odds)
    if lo.ndim not in (2, 3):
        raise ValueError(f"log_odds must have shape (H, W) or (N, H, W), got {lo.shape}")
    if inplace and not lo.flags.c_contiguous:
        raise ValueError("apply_readings(inplace=True) needs a C-contiguous log_odds array")
    idx = np.asarray(flat_idx)
    if not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"flat_idx must be integer cell indices, got dtype {idx.dtype}")
    batch_shape = lo.shape[:-2]
    if idx.shape[:-1] != batch_shape or idx.ndim != lo.ndim - 1:
        raise ValueError(
            f"flat_idx must have shape {(*batch_shape, 'K')} for log_odds {lo.shape}, got {idx.shape}"
        )
    d = np.broadcast_to(np.asarray(delta, dtype=lo.dtype), idx.shape)
    n_cells = lo.shape[-2] * lo.shape[-1]
    if idx.size == 0:
        return lo if inplace else lo.copy()
    lo_idx, hi_idx = int(idx.min()), int(idx.max())
    if hi_idx >= n_cells:
        raise ValueError(f"flat_idx {hi_idx} is outside the map's {n_cells} cells")
    out = lo if inplace else lo.copy()
    flat = out.reshape(-1)
    g = idx.astype(np.int64, copy=False)
    if lo.ndim == 3:
        g = g + (np.arange(lo.shape[0], dtype=np.int64) * n_cells)[:, None]
    if lo_idx < 0:  # drop the -1 padding
        valid = idx >= 0
        g, d = g[valid], d[valid]
    else:
        g, d = g.ravel(), d.ravel()
    np.add.at(flat, g, d)
    flat[g] = np.clip(flat[g], -limit, limit)
    return out


class BeliefMap:
    """One search area's belief (log-odds), coverage counts and obstacle mask, with validation.

    Every method that takes input validates all of it before changing anything, and raises
    ``ValueError`` naming the problem.
    """

    def __init__(self, grid: GridSpec, prior_prob: npt.ArrayLike,
                 found_threshold: float = DEFAULT_FOUND_THRESHOLD, obstacles: npt.ArrayLike | None = None,
                 *, log_odds_limit: float = LOG_ODDS_LIMIT) -> None:
        """Args: grid; prior_prob (H, W) with every value in (0, 1); found_threshold in (0, 1);
        obstacles (H, W) bool no-fly mask (default: none); log_odds_limit > 0."""
        if not isinstance(grid, GridSpec):
            raise ValueError(f"grid must be a GridSpec, got {type(grid).__name__}")
        if not (math.isfinite(log_odds_limit) and log_odds_limit > 0):
            raise ValueError(f"log_odds_limit must be a positive finite number, got {log_odds_limit!r}")
        if not (isinstance(found_threshold, int | float) and 0 < found_threshold < 1):
            raise ValueError(f"found_threshold must be a number in (0, 1), got {found_threshold!r}")
        prior = _check_prob_map(prior_prob, grid.shape, "prior_prob")
        obs = _check_mask(obstacles, grid.shape, "obstacles")
        self._grid = grid
        self._limit = float(log_odds_limit)
        self._threshold = float(found_threshold)
        self._prior_log_odds = log_odds_from_prob(prior, self._limit)
        self._log_odds = self._prior_log_odds.copy()
        self._coverage = np.zeros(grid.shape, dtype=np.int64)
        self._obstacles = obs
        _freeze(self._prior_log_odds, self._obstacles)

    # --- state -----------------------------------------------------------------------------
    @property
    def grid(self) -> GridSpec:
        return self._grid

    @property
    def found_threshold(self) -> float:
        return self._threshold

    @property
    def log_odds_limit(self) -> float:
        return self._limit

    @property
    def log_odds(self) -> FloatArray:
        """Current log-odds (H, W), a read-only view."""
        return _readonly(self._log_odds)

    @property
    def prob(self) -> FloatArray:
        """Current belief (H, W) in (0, 1), a new array."""
        return np.asarray(expit(self._log_odds))

    @property
    def prior_prob(self) -> FloatArray:
        """The prior belief (H, W) this map started from (after clamping)."""
        return np.asarray(expit(self._prior_log_odds))

    @property
    def coverage(self) -> IntArray:
        """How many readings each cell has received (H, W) int64, a read-only view."""
        return _readonly(self._coverage)

    @property
    def covered_mask(self) -> BoolArray:
        """Cells seen at least once (H, W) bool."""
        return self._coverage > 0

    @property
    def obstacles(self) -> BoolArray:
        """Obstacle / no-fly cells (H, W) bool, read-only."""
        return self._obstacles

    # --- queries ---------------------------------------------------------------------------
    def entropy_bits(self) -> float:
        """Total entropy of the map in bits."""
        return float(entropy_bits_from_log_odds(self._log_odds).sum())

    def cell_entropy_bits(self) -> FloatArray:
        """Per-cell entropy (H, W) in bits."""
        return entropy_bits_from_log_odds(self._log_odds)

    def prior_entropy_bits(self) -> float:
        """Total entropy of the prior in bits (the denominator of entropy reduction %)."""
        return float(entropy_bits_from_log_odds(self._prior_log_odds).sum())

    def found_mask(self) -> BoolArray:
        """Cells whose belief is at least found_threshold (H, W) bool."""
        return found_mask(expit(self._log_odds), self._threshold)

    def found_cells(self) -> IntArray:
        """(K, 2) int64 cells of found_mask, row-major order."""
        return np.argwhere(self.found_mask()).astype(np.int64)

    # --- updates ---------------------------------------------------------------------------
    def update(self, cells: npt.ArrayLike, z: npt.ArrayLike, error_rate: npt.ArrayLike) -> None:
        """Fuse one observation: cells (K, 2) int inside the grid, readings z (K,) in {0, 1},
        error rates (K,) in (0, 1). Validates everything first; a bad input changes nothing."""
        c = self._check_cells(cells)
        delta = log_odds_delta(z, error_rate)
        if delta.shape[0] != c.shape[0]:
            raise ValueError(f"z and error_rate have {delta.shape[0]} entries but cells has {c.shape[0]}")
        self._apply(c, delta)

    def update_log_odds(self, cells: npt.ArrayLike, delta: npt.ArrayLike) -> None:
        """Fuse precomputed log-odds increments (K,) (finite) at cells (K, 2)."""
        c = self._check_cells(cells)
        d = np.asarray(delta, dtype=np.float64)
        if d.shape != (c.shape[0],):
            raise ValueError(f"delta must have shape ({c.shape[0]},) like cells, got {d.shape}")
        if not np.all(np.isfinite(d)):
            raise ValueError(f"delta[{int(np.flatnonzero(~np.isfinite(d))[0])}] is not finite")
        self._apply(c, d)

    def _apply(self, cells: IntArray, delta: FloatArray) -> None:
        """Fuse validated cells (K, 2) and increments (K,) (the apply_readings math, inlined)."""
        if cells.shape[0] == 0:
            return
        flat = cells[:, 0] * self._grid.shape[1] + cells[:, 1]
        lo = self._log_odds.reshape(-1)
        np.add.at(lo, flat, delta)
        touched = lo[flat]
        np.clip(touched, -self._limit, self._limit, out=touched)
        lo[flat] = touched
        np.add.at(self._coverage.reshape(-1), flat, 1)

    def _check_cells(self, cells: npt.ArrayLike) -> IntArray:
        c = np.asarray(cells)
        if c.size == 0:
            c = c.reshape(0, 2)
        if c.ndim != 2 or c.shape[1] != 2:
            raise ValueError(f"cells must have shape (K, 2), got {c.shape}")
        if not np.issubdtype(c.dtype, np.integer):
            raise ValueError(f"cells must be integer (row, col) indices, got dtype {c.dtype}")
        rows, cols = self._grid.shape
        if c.shape[0] == 0 or (c.min() >= 0 and c[:, 0].max() < rows and c[:, 1].max() < cols):
            return c.astype(np.int64, copy=False)
        k = int(np.flatnonzero(~self._grid.contains_cells(c))[0])
        cell = tuple(int(v) for v in c[k])
        raise ValueError(f"cells[{k}] = {cell} is outside the {rows} x {cols} grid")

    # --- copies and checkpoints ------------------------------------------------------------
    def copy(self) -> BeliefMap:
        """An independent copy (planners roll it forward without touching the original)."""
        new = object.__new__(BeliefMap)
        new.__dict__.update(self.__dict__)
        new._log_odds = self._log_odds.copy()
        new._coverage = self._coverage.copy()
        return new

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Everything needed to rebuild this map, as plain arrays (np.savez-able)."""
        return {
            "version": np.array(CHECKPOINT_VERSION, dtype=np.int64),
            "grid_shape": np.array(self._grid.shape, dtype=np.int64),
            "grid_cell_m": np.array(self._grid.cell_m, dtype=np.float64),
            "grid_origin_ne_m": np.array(self._grid.origin_ne_m, dtype=np.float64),
            "found_threshold": np.array(self._threshold, dtype=np.float64),
            "log_odds_limit": np.array(self._limit, dtype=np.float64),
            "prior_log_odds": self._prior_log_odds.copy(),
            "log_odds": self._log_odds.copy(),
            "coverage": self._coverage.copy(),
            "obstacles": self._obstacles.copy(),
        }

    @classmethod
    def from_arrays(cls, arrays: Any) -> BeliefMap:
        """Rebuild from ``to_arrays()`` output (or an np.load of it); errors name the field."""
        a = _Fields(arrays)
        version = int(a.get("version", (), np.integer))
        if version != CHECKPOINT_VERSION:
            raise ValueError(
                f"belief checkpoint field 'version' is {version}, this code reads {CHECKPOINT_VERSION}"
            )
        shape = tuple(int(v) for v in a.get("grid_shape", (2,), np.integer))
        origin = a.get("grid_origin_ne_m", (2,), np.floating)
        try:
            grid = GridSpec((shape[0], shape[1]), float(a.get("grid_cell_m", (), np.floating)),
                            (float(origin[0]), float(origin[1])))
        except ValueError as exc:
            raise ValueError(f"belief checkpoint fields 'grid_*': {exc}") from None
        limit = float(a.get("log_odds_limit", (), np.floating))
        prior_lo = a.get("prior_log_odds", grid.shape, np.floating)
        log_odds = a.get("log_odds", grid.shape, np.floating)
        coverage = a.get("coverage", grid.shape, np.integer)
        for name, arr in (("prior_log_odds", prior_lo), ("log_odds", log_odds)):
            if not (np.all(np.isfinite(arr)) and np.all(np.abs(arr) <= limit)):
                raise ValueError(f"belief checkpoint field {name!r} must be finite with |l| <= {limit}")
        if np.any(coverage < 0):
            raise ValueError("belief checkpoint field 'coverage' has negative counts")
        new = cls(grid, expit(prior_lo), float(a.get("found_threshold", (), np.floating)),
                  a.get("obstacles", grid.shape, np.bool_), log_odds_limit=limit)
        new._prior_log_odds = np.array(prior_lo, dtype=np.float64)
        new._log_odds = np.array(log_odds, dtype=np.float64)
        new._coverage = np.array(coverage, dtype=np.int64)
        _freeze(new._prior_log_odds)
        return new


class _Fields:
    """Typed, shape-checked access to the fields of a checkpoint mapping."""

    def __init__(self, arrays: Any) -> None:
        self._arrays = arrays

    def get(self, name: str, shape: tuple[int, ...], kind: type) -> np.ndarray:
        try:
            arr = np.asarray(self._arrays[name])
        except KeyError:
            raise ValueError(f"belief checkpoint is missing field {name!r}") from None
        if arr.shape != shape:
            raise ValueError(f"belief checkpoint field {name!r} must have shape {shape}, got {arr.shape}")
        if not np.issubdtype(arr.dtype, kind):
            raise ValueError(
                f"belief checkpoint field {name!r} has dtype {arr.dtype}, expected {kind.__name__}"
            )
        return arr


def _readonly(arr: np.ndarray) -> Any:
    view = arr.view()
    view.flags.writeable = False
    return view


def _freeze(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.flags.writeable = False


def _check_prob_map(prob: npt.ArrayLike, shape: tuple[int, int], name: str) -> FloatArray:
    p = np.array(prob, dtype=np.float64)
    if p.shape != tuple(shape):
        raise ValueError(f"{name} must have the grid's shape {tuple(shape)}, got {p.shape}")
    bad = ~(np.isfinite(p) & (p > 0) & (p < 1))
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(f"{name}[{i}, {j}] = {p[i, j]!r} must be a probability strictly inside (0, 1)")
    return p


def _check_mask(mask: npt.ArrayLike | None, shape: tuple[int, int], name: str) -> BoolArray:
    if mask is None:
        return np.zeros(shape, dtype=bool)
    m = np.array(mask)
    if m.shape != tuple(shape):
        raise ValueError(f"{name} must have the grid's shape {tuple(shape)}, got {m.shape}")
    if m.dtype != np.bool_:
        raise ValueError(f"{name} must be a bool array, got dtype {m.dtype}")
    return m
