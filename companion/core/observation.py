"""The learned planner's observation, built the same way in training, in the benchmark and in flight.

Layout (defaults = the paper's "Observations")
---------------------------------------------
``maps`` (C, w, w) float32: egocentric windows centred on the vehicle's cell at each scale s
of ``scales`` (1x, 2x, 4x of a ``window_cells`` = 16 cell window), each covering w*s x w*s cells
and pooled (max by default) in s x s blocks down to w x w. Channels are scale-major:
``index = scale_index * len(channels) + channel_index`` with channels

* ``belief``: the current target belief in (0, 1) (0 outside the area);
* ``obstacle``: 1 in obstacle / no-fly cells and everywhere outside the search area, else 0;
* ``coverage``: this vehicle's coverage, "seen" (1 where the cell has had a reading) or
  "count" (readings / ``coverage_count_max``, capped at 1); 0 outside the area.

The window is not rotated (rows grow north, columns east, as ``companion.core.frames`` says); the
vehicle's cell is pooled block ``w // 2`` on both axes at every scale (block rows
``c - (w // 2) * s + k * s ... + s - 1`` for block k), so the scales stay aligned.

``position`` (2,): the node position minus the area's origin divided by the area's size (north,
east), in [0, 1]. ``previous_action`` (A,): one-hot of the last action index (all zeros before
the first). ``vertex`` (V,): one-hot of the current lattice vertex. ``budget`` (1,), only with
``budget_scale_j`` set (not in the paper): the energy left for the search divided by
``budget_scale_j`` and capped at 1, so a policy trained on one battery sees any larger one as
"at least that much left" instead of a value it never saw; the energy left for the search is
the budget left minus what must remain when the search ends at this node (in flight the return
home plus the reserve, ``PlanningContext.reserve_j``; 0 in simulation). ``action_mask`` (A,):
1.0 where the action is valid. A = the lattice's ``max_edges_per_vertex``, V = its vertex count.

Every entry is float32 so a policy takes the dictionary as tensors without conversion; the
layout (names, shapes, order, config) is ``observation_layout(...)``, which a policy manifest
pins so that a policy is never fed an observation it was not trained on.

Window extraction: each world's window is copied from its maps (stacked as float32) with one
slice assignment into a buffer pre-filled with the outside values (equivalent to padding the
maps and slicing, without copying whole padded maps: measured ~2x faster than pad-and-slice on
the paper's 30 x 30 maps at N = 64, ~10x faster than a fancy-index gather, and independent of
the map size), then pooled per scale over all N worlds at once with s - 1 elementwise passes
per axis (max pooling: rows first, which reads whole rows; mean pooling: columns first, the
order its rounding was fixed in).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt
import pydantic.dataclasses
from pydantic import Field, Strict, model_validator

from companion.configs import CONFIG, Positive, load_config, load_config_file
from companion.core.frames import GridSpec
from companion.core.search import EdgeTable

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]

LAYOUT_VERSION = 1
Channel = Literal["belief", "obstacle", "coverage"]
CHANNELS: tuple[Channel, ...] = ("belief", "obstacle", "coverage")
CoverageMode = Literal["seen", "count"]
Pool = Literal["max", "mean"]
COVERAGE_MODES: tuple[str, ...] = typing.get_args(CoverageMode)
POOLS: tuple[str, ...] = typing.get_args(Pool)
OBS_KEYS = ("maps", "position", "previous_action", "vertex", "budget", "action_mask")  # budget: optional
# Value of each channel outside the search area.
_OUTSIDE = {"belief": 0.0, "obstacle": 1.0, "coverage": 0.0}


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class ObservationConfig:
    """What the observation contains; see the module docstring.

    Attributes:
        window_cells: w, the side of every pooled window (cells at scale 1), >= 1.
        scales: distinct positive integer scales s; window k covers w*s cells per side.
        channels: map channels, a non-empty ordered subset of ("belief", "obstacle", "coverage").
        coverage_mode: "seen" (0/1) or "count" (readings / coverage_count_max, capped at 1).
        coverage_count_max: readings that saturate the "count" coverage channel, >= 1.
        pool: "max" (the paper) or "mean" pooling of the s x s blocks.
        budget_scale_j: None (the paper: no budget entry) or the energy (J, > 0) that the
            ``budget`` entry reads as 1. Joules as flown: on a scaled twin of the training
            lattice (other cell size) the primitives' energies differ and are not rescaled.
    """

    window_cells: Annotated[int, Strict(), Field(ge=1)] = 16
    scales: tuple[Annotated[int, Strict(), Field(ge=1)], ...] = (1, 2, 4)
    channels: tuple[Channel, ...] = CHANNELS
    coverage_mode: CoverageMode = "seen"
    coverage_count_max: Annotated[int, Strict(), Field(ge=1)] = 4
    pool: Pool = "max"
    budget_scale_j: Positive | None = None

    @model_validator(mode="after")
    def _distinct(self) -> ObservationConfig:
        if not self.scales or len(set(self.scales)) != len(self.scales):
            raise ValueError(f"scales must be distinct integers >= 1, got {list(self.scales)!r}")
        if not self.channels or len(set(self.channels)) != len(self.channels):
            raise ValueError(f"channels must be distinct names from {CHANNELS}, got {list(self.channels)!r}")
        return self

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "") -> ObservationConfig:
        """From a mapping (parsed YAML); unknown keys raise ValueError naming the key."""
        return load_config(cls, data, where)

    @classmethod
    def from_yaml(cls, path: Path) -> ObservationConfig:
        return load_config_file(cls, path)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["scales"], d["channels"] = list(self.scales), list(self.channels)
        if self.budget_scale_j is None:  # layouts written before the field existed stay equal
            del d["budget_scale_j"]
        else:
            d["budget_scale_j"] = float(self.budget_scale_j)
        return d

    @property
    def n_map_channels(self) -> int:
        return len(self.scales) * len(self.channels)

    @property
    def extent_cells(self) -> int:
        """Side (cells) of the largest window, the region read around the vehicle."""
        return self.window_cells * max(self.scales)


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


class LayoutEntry(NamedTuple):
    """One entry of the observation dictionary."""

    name: str
    shape: tuple[int, ...]
    dtype: str
    description: str


@dataclass(frozen=True)
class ObservationLayout:
    """Names, shapes and order of the observation (what a policy manifest pins)."""

    version: int
    config: ObservationConfig
    n_actions: int
    n_vertices: int
    entries: tuple[LayoutEntry, ...]
    map_channels: tuple[str, ...]

    def shapes(self) -> dict[str, tuple[int, ...]]:
        return {e.name: e.shape for e in self.entries}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (stable key order)."""
        return {"version": self.version, "config": self.config.to_dict(), "n_actions": self.n_actions,
                "n_vertices": self.n_vertices, "map_channels": list(self.map_channels),
                "entries": [{"name": e.name, "shape": list(e.shape), "dtype": e.dtype,
                             "description": e.description} for e in self.entries]}


def observation_layout(config: ObservationConfig, n_actions: int, n_vertices: int) -> ObservationLayout:
    """The layout of observations for a lattice with n_actions actions per vertex, n_vertices vertices."""
    for name, value in (("n_actions", n_actions), ("n_vertices", n_vertices)):
        if not _is_int(value) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    w = config.window_cells
    chans = tuple(f"{c}@{s}x" for s in config.scales for c in config.channels)
    entries: tuple[LayoutEntry, ...] = (
        LayoutEntry("maps", (len(chans), w, w), "float32",
                    f"egocentric {config.pool}-pooled windows, channels {list(chans)}, "
                    "rows north, cols east"),
        LayoutEntry("position", (2,), "float32", "(north, east) node position / area size, in [0, 1]"),
        LayoutEntry("previous_action", (int(n_actions),), "float32",
                    "one-hot previous action (zeros at start)"),
        LayoutEntry("vertex", (int(n_vertices),), "float32", "one-hot current lattice vertex"),
    )
    if config.budget_scale_j is not None:
        entries += (LayoutEntry("budget", (1,), "float32",
                                f"energy left for the search / {config.budget_scale_j:g} J, capped at 1"),)
    entries += (LayoutEntry("action_mask", (int(n_actions),), "float32", "1 where the action is valid"),)
    return ObservationLayout(LAYOUT_VERSION, config, int(n_actions), int(n_vertices), entries, chans)


def _vehicle_cells(grid: GridSpec, position_ne_m: FloatArray) -> npt.NDArray[np.int64]:
    """(N, 2) cells under the vehicles, clipped into the grid (a node exactly on the far edge of
    the area belongs to the last cell)."""
    cells = grid.cell_of(position_ne_m)
    return np.clip(cells, 0, np.asarray(grid.shape) - 1)


def _windows(config: ObservationConfig, sources: list[np.ndarray],
             cells: npt.NDArray[np.int64]) -> Float32Array:
    """(N, C, E, E) raw windows (E = extent_cells) of the C source maps (each (N, H, W)) around cells."""
    n = cells.shape[0]
    ext, half = config.extent_cells, (config.window_cells // 2) * max(config.scales)
    out = np.empty((n, len(sources), ext, ext), dtype=np.float32)
    out[:] = np.asarray([_OUTSIDE[c] for c in config.channels], dtype=np.float32)[None, :, None, None]
    rows, cols = sources[0].shape[1:]
    stack = np.empty((n, len(sources), rows, cols), dtype=np.float32)  # one copy per world below
    for ch, m in enumerate(sources):
        stack[:, ch] = m
    r0, c0 = cells[:, 0] - half, cells[:, 1] - half
    i0, i1 = np.maximum(r0, 0), np.minimum(r0 + ext, rows)
    j0, j1 = np.maximum(c0, 0), np.minimum(c0 + ext, cols)
    for k, (a0, a1, b0, b1, ra, cb) in enumerate(zip(i0.tolist(), i1.tolist(), j0.tolist(), j1.tolist(),
                                                     r0.tolist(), c0.tolist(), strict=True)):
        out[k, :, a0 - ra:a1 - ra, b0 - cb:b1 - cb] = stack[k, :, a0:a1, b0:b1]
    return out


def _reduce_blocks(x: Float32Array, s: int, axis: int, op: str) -> Float32Array:
    """Pool axis ``axis`` (length w*s) of x in blocks of s: (..., w*s, ...) -> (..., w, ...).

    Written as s - 1 elementwise maximum / add passes over strided views: numpy's own
    ``max(axis=...)`` over short block axes is ~15x slower."""
    shape = x.shape
    blocks = x.reshape(*shape[:axis], shape[axis] // s, s, *shape[axis + 1:])
    index: list[Any] = [slice(None)] * blocks.ndim
    index[axis + 1] = 0
    acc = np.array(blocks[tuple(index)], dtype=np.float32)
    for k in range(1, s):
        index[axis + 1] = k
        if op == "max":
            np.maximum(acc, blocks[tuple(index)], out=acc)
        else:
            np.add(acc, blocks[tuple(index)], out=acc)
    if op == "mean":
        acc /= np.float32(s)
    return acc


def _pool(config: ObservationConfig, raw: Float32Array) -> Float32Array:
    """(N, len(scales) * C, w, w) pooled maps from raw windows (N, C, E, E)."""
    n, c = raw.shape[:2]
    w, smax = config.window_cells, max(config.scales)
    out = np.empty((n, len(config.scales), c, w, w), dtype=np.float32)
    for k, s in enumerate(config.scales):
        off = (w // 2) * (smax - s)
        crop = raw[:, :, off:off + w * s, off:off + w * s]
        if s == 1:
            out[:, k] = crop
        elif config.pool == "max":  # any order gives the same maxima; rows first reads rows whole
            out[:, k] = _reduce_blocks(_reduce_blocks(crop, s, 2, "max"), s, 3, "max")
        else:  # a mean's rounding depends on the order: columns first, as always
            out[:, k] = _reduce_blocks(_reduce_blocks(crop, s, 3, "mean"), s, 2, "mean")
    return out.reshape(n, len(config.scales) * c, w, w)


def _check_batch(name: str, arr: np.ndarray, shape: tuple[int, ...]) -> None:
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")


def _one_hot(index: npt.NDArray[np.int64], size: int, name: str) -> Float32Array:
    """(N, size) float32 one-hot rows; index -1 gives a zero row."""
    if index.size and (index.min() < -1 or index.max() >= size):
        raise ValueError(f"{name} must be in [-1, {size - 1}], got {index.tolist()}")
    out = np.zeros((index.shape[0], size), dtype=np.float32)
    rows = np.flatnonzero(index >= 0)
    out[rows, index[rows]] = 1.0
    return out


def build_observation(config: ObservationConfig, grid: GridSpec, belief: npt.ArrayLike,
                      obstacles: npt.ArrayLike, coverage: npt.ArrayLike, position_ne_m: npt.ArrayLike,
                      vertex: npt.ArrayLike, previous_action: npt.ArrayLike, action_mask: npt.ArrayLike,
                      n_vertices: int, search_left_j: npt.ArrayLike | None = None) -> dict[str, Float32Array]:
    """Observations of N vehicles at once (see the module docstring).

    Args:
        belief: (N, H, W) beliefs in [0, 1]; obstacles: (N, H, W) bool; coverage: (N, H, W)
            readings per cell (int, >= 0).
        position_ne_m: (N, 2) node positions (north, east) in metres; vertex: (N,) lattice
            vertices; previous_action: (N,) last action indices, -1 = none.
        action_mask: (N, A) bool valid actions; n_vertices: V, the lattice's vertex count.
        search_left_j: (N,) energy left for the search (J); required when the config has
            ``budget_scale_j``, ignored otherwise.

    Returns:
        {"maps": (N, C, w, w), "position": (N, 2), "previous_action": (N, A), "vertex": (N, V),
        ["budget": (N, 1),] "action_mask": (N, A)}, all float32, freshly allocated.
    """
    b = np.asarray(belief)
    if b.ndim != 3 or b.shape[1:] != grid.shape:
        raise ValueError(f"belief must have shape (N, {grid.shape[0]}, {grid.shape[1]}), got {b.shape}")
    n = b.shape[0]
    obst, cov = np.asarray(obstacles), np.asarray(coverage)
    pos = np.asarray(position_ne_m, dtype=np.float64)
    mask = np.asarray(action_mask)
    _check_batch("obstacles", obst, b.shape)
    _check_batch("coverage", cov, b.shape)
    _check_batch("position_ne_m", pos, (n, 2))
    if mask.ndim != 2 or mask.shape[0] != n or mask.shape[1] < 1:
        raise ValueError(f"action_mask must have shape (N={n}, A), got {mask.shape}")
    if config.coverage_mode == "seen":
        cov_map: np.ndarray = cov > 0
    else:
        cov_map = np.minimum(cov, config.coverage_count_max) / np.float32(config.coverage_count_max)
    by_name = {"belief": b, "obstacle": obst, "coverage": cov_map}
    raw = _windows(config, [by_name[c] for c in config.channels], _vehicle_cells(grid, pos))
    origin = np.asarray(grid.origin_ne_m, dtype=np.float64)
    size = np.asarray(grid.size_m, dtype=np.float64)
    obs = {
        "maps": _pool(config, raw),
        "position": ((pos - origin) / size).astype(np.float32),
        "previous_action": _one_hot(np.asarray(previous_action, dtype=np.int64).reshape(n), mask.shape[1],
                                    "previous_action"),
        "vertex": _one_hot(np.asarray(vertex, dtype=np.int64).reshape(n), n_vertices, "vertex"),
    }
    if config.budget_scale_j is not None:
        obs["budget"] = _budget(config.budget_scale_j, search_left_j, n)
    obs["action_mask"] = mask.astype(np.float32)
    return obs


def _budget(scale_j: float, search_left_j: npt.ArrayLike | None, n: int) -> Float32Array:
    """(N, 1) the ``budget`` entry: search energy left / scale_j, clipped into [0, 1]."""
    if search_left_j is None:
        raise ValueError("this observation has a budget entry (budget_scale_j is set): pass search_left_j")
    left = np.asarray(search_left_j, dtype=np.float64)
    if left.shape != (n,):
        raise ValueError(f"search_left_j must have shape ({n},), got {left.shape}")
    if np.isnan(left).any():
        raise ValueError(f"search_left_j must be numbers of joules, got {left.tolist()}")
    return np.clip(left / scale_j, 0.0, 1.0).astype(np.float32).reshape(n, 1)


class ObservationSource(Protocol):
    """What ``observation_from_context`` reads (``companion.planners.PlanningContext`` has it all)."""

    @property
    def grid(self) -> GridSpec: ...
    @property
    def belief(self) -> FloatArray: ...
    @property
    def obstacles(self) -> npt.NDArray[np.bool_]: ...
    @property
    def coverage(self) -> npt.NDArray[np.int64]: ...
    @property
    def position_ne_m(self) -> FloatArray: ...
    @property
    def vertex(self) -> int: ...
    @property
    def previous_action(self) -> int: ...
    @property
    def budget_left_j(self) -> float: ...
    @property
    def reserve_j(self) -> float: ...
    @property
    def valid(self) -> npt.NDArray[np.bool_]: ...
    @property
    def table(self) -> EdgeTable: ...


def observation_from_context(ctx: ObservationSource,
                             config: ObservationConfig | None = None) -> dict[str, Float32Array]:
    """The observation of one planning context, unbatched: maps (C, w, w), position (2,),
    previous_action (A,), vertex (V,), [budget (1,),] action_mask (A,) with A = len(ctx.valid)
    and V the vertex count of ctx.table's lattice; config defaults to the paper's. The search
    energy left is ``ctx.budget_left_j - ctx.reserve_j``."""
    config = config or ObservationConfig()
    n_vertices = ctx.table.lattice.n_vertices
    obs = build_observation(config, ctx.grid, np.asarray(ctx.belief)[None], np.asarray(ctx.obstacles)[None],
                            np.asarray(ctx.coverage)[None], np.asarray(ctx.position_ne_m).reshape(1, 2),
                            [ctx.vertex], [ctx.previous_action], np.asarray(ctx.valid)[None], n_vertices,
                            search_left_j=[float(ctx.budget_left_j) - float(ctx.reserve_j)])
    return {k: v[0] for k, v in obs.items()}
