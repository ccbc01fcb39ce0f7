"""What each action of a lattice node senses and needs, relative to the node's cell: the planners'
lookahead tables.

Flying edge ``e`` from a node at position ``x`` visits cells ``floor((x - origin) / cell_m +
offsets_m[e] / cell_m)`` (the sensing rule of ``companion.core.search``). Writing the node position in
cell units as ``cell0 + frac`` (``cell0`` integer, ``frac`` in [0, 1)^2), everything an action
senses, where it ends and which cells it must keep clear are fixed offsets from ``cell0`` that
depend only on the vertex and ``frac``. On the paper's lattice (tile 3 m, cells 1 m) the start
node sits at a cell centre, so ``frac`` is a function of the vertex alone and a whole search
needs only one pattern per vertex; ``PatternBank`` builds them on first use and caches them.

A pattern holds, for every action of the vertex (padded to the lattice's A):

* the footprint cells seen along the edge (unique, so a cell seen from several frame centres of
  one primitive appears once) and how many readings each gets per sensor error level;
* the bounding box of its sensing samples and of every braking edge from its end node, and the
  (consecutively de-duplicated) sample cells of both for the no-fly check: together these give
  exactly ``companion.core.search.valid_actions`` for any node of this (vertex, frac);
* its end node (cell offset, frac, vertex) and energy.

Relative cells that do not exist are padded with ``PAD`` (far outside any grid).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.core.frames import GridSpec
from companion.core.search import EdgeTable
from companion.core.sensor import Footprint

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

PAD = 1 << 20  # relative offset of padding cells: outside every grid
_FRAC_DIGITS = 9
_MAX_PATTERNS = 4096


@dataclass(frozen=True, eq=False)
class VertexPattern:
    """Relative tables of the A actions of one vertex from nodes at one in-cell offset.

    Attributes:
        vertex: the lattice vertex; frac: (2,) node position inside its cell, in cells.
        edges: (A,) edge id per action, -1 padded; energy_j: (A,) edge energy (inf for padding).
        end_vertex: (A,) vertex reached; end_cell: (A, 2) end node cell minus start node cell;
            end_frac: (A, 2) end node position inside its cell (cells).
        box: (A, 4) [row_lo, col_lo, row_hi, col_hi] of the sensing sample cells (relative).
        brake_box: (A, B, 4) the same for each braking edge from the end node, relative to the
            start node's cell like everything here (PAD if none).
        samples: (A, S, 2) sample cells of the edge; brake_samples: (A, B, U, 2) of the braking
            edges (relative, consecutive repeats dropped, padded by repeating a real cell).
        reads: (A, C, 2) unique footprint cells seen along the edge (relative, PAD padded).
        counts: (A, C, L) readings per error level of each of those cells.
    """

    vertex: int
    frac: tuple[float, float]
    edges: IntArray
    energy_j: FloatArray
    end_vertex: IntArray
    end_cell: IntArray
    end_frac: FloatArray
    box: IntArray
    brake_box: IntArray
    samples: IntArray
    brake_samples: IntArray
    reads: IntArray
    counts: FloatArray


def frac_key(frac: npt.ArrayLike) -> tuple[float, float]:
    """Hashable in-cell offset (rounded to 1e-9 cells, far below any sensing resolution)."""
    f = np.asarray(frac, dtype=np.float64).reshape(2)
    return (round(float(f[0]), _FRAC_DIGITS) % 1.0, round(float(f[1]), _FRAC_DIGITS) % 1.0)


def split_position(grid: GridSpec, position_ne_m: npt.ArrayLike) -> tuple[IntArray, FloatArray]:
    """Node position(s) (..., 2) m -> (cell (..., 2) int, in-cell offset (..., 2) in cells)."""
    u = (np.asarray(position_ne_m, dtype=np.float64) - np.asarray(grid.origin_ne_m)) / grid.cell_m
    cell = np.floor(u)
    return cell.astype(np.int64), u - cell


def _dedupe_consecutive(cells: IntArray, real: BoolArray) -> IntArray:
    """(..., S, 2) cells -> (..., U, 2): consecutive repeats and padding dropped, rows padded by
    repeating their first cell (harmless for "is any of these blocked" checks)."""
    prev = np.concatenate([np.full_like(cells[..., :1, :], PAD), cells[..., :-1, :]], axis=-2)
    keep = real & np.any(cells != prev, axis=-1)
    keep[..., 0] = True
    rank = np.cumsum(keep, axis=-1) - 1
    width = int(rank.max()) + 1
    out = np.broadcast_to(cells[..., :1, :], (*cells.shape[:-2], width, 2)).copy()
    idx = np.nonzero(keep)
    out[(*idx[:-1], rank[keep])] = cells[keep]
    return out


def _sample_cells(table: EdgeTable, edges: IntArray, start: FloatArray,
                  cell_m: float) -> tuple[IntArray, BoolArray]:
    """Relative sample cells (..., S, 2) of edges (...) from in-cell starts (..., 2), and which
    samples are real."""
    safe = np.maximum(edges, 0)
    pos = start[..., None, :] + table.offsets_m[safe] / cell_m
    real = (np.arange(table.offsets_m.shape[1]) < table.n_samples[safe][..., None]) & (edges >= 0)[..., None]
    return np.floor(pos).astype(np.int64), real


def _boxes(cells: IntArray, real: BoolArray) -> IntArray:
    """(..., 4) [row_lo, col_lo, row_hi, col_hi] over real samples; PAD where there are none."""
    lo = np.where(real[..., None], cells, PAD).min(axis=-2)
    hi = np.where(real[..., None], cells, -PAD).max(axis=-2)
    box = np.concatenate([lo, hi], axis=-1)
    any_real = np.asarray(real.any(axis=-1))
    return np.where(any_real[..., None], box, PAD)


def _reads(centres: list[IntArray], footprint: Footprint,
           levels: FloatArray) -> tuple[IntArray, FloatArray]:
    """Union of footprints around each edge's frame centres: (A, C, 2) cells and (A, C, L) counts."""
    level_of = np.searchsorted(levels, np.asarray(footprint.error_rate))
    per_edge = []
    for cen in centres:
        if cen.shape[0] == 0:
            per_edge.append((np.zeros((0, 2), np.int64), np.zeros((0, levels.size))))
            continue
        cells = (cen[:, None, :] + footprint.offsets[None, :, :]).reshape(-1, 2)
        uniq, inv = np.unique(cells, axis=0, return_inverse=True)
        counts = np.zeros((uniq.shape[0], levels.size))
        np.add.at(counts, (inv.reshape(-1), np.tile(level_of, cen.shape[0])), 1.0)
        per_edge.append((uniq, counts))
    width = max(1, max(c.shape[0] for c, _ in per_edge))
    reads = np.full((len(centres), width, 2), PAD, dtype=np.int64)
    counts = np.zeros((len(centres), width, levels.size))
    for a, (c, n) in enumerate(per_edge):
        reads[a, : c.shape[0]] = c
        counts[a, : c.shape[0]] = n
    return reads, counts


def build_pattern(table: EdgeTable, footprint: Footprint, levels: FloatArray, cell_m: float, vertex: int,
                  frac: tuple[float, float]) -> VertexPattern:
    """The pattern of ``vertex`` from nodes at in-cell offset ``frac`` (see the module docstring)."""
    edges = np.asarray(table.action_table[vertex], dtype=np.int64)
    start = np.broadcast_to(np.asarray(frac, dtype=np.float64), (edges.size, 2))
    cells, real = _sample_cells(table, edges, start, cell_m)
    centres = []
    for a in range(edges.size):  # frame centres: the sample cells, each once (sensing rule)
        c = cells[a][real[a]]
        centres.append(np.unique(c, axis=0) if c.size else c)
    reads, counts = _reads(centres, footprint, levels)
    safe = np.maximum(edges, 0)
    end = start + table.displacement_m[safe] / cell_m
    end_cell = np.floor(end).astype(np.int64)
    end_frac = end - end_cell
    end_vertex = np.where(edges >= 0, np.asarray(table.lattice.edge_to, dtype=np.int64)[safe], 0)
    brakes = table.brake_table[end_vertex]  # (A, B)
    brakes = np.where((edges >= 0)[:, None], brakes, -1)
    b_start = np.broadcast_to(end[:, None, :], (*brakes.shape, 2))
    b_cells, b_real = _sample_cells(table, brakes, b_start, cell_m)
    return VertexPattern(
        vertex=int(vertex), frac=frac, edges=edges,
        energy_j=np.where(edges >= 0, table.energy_j[safe], np.inf),
        end_vertex=end_vertex, end_cell=end_cell, end_frac=end_frac,
        box=_boxes(cells, real), brake_box=_boxes(b_cells, b_real),
        samples=_dedupe_consecutive(cells, real), brake_samples=_dedupe_consecutive(b_cells, b_real),
        reads=reads, counts=counts,
    )


def _displacements(table: EdgeTable, edges: IntArray) -> FloatArray:
    """(A, 2) displacement of each action's edge (m), inf for padding."""
    return np.where((edges >= 0)[:, None], table.displacement_m[np.maximum(edges, 0)], np.inf)


def _pad_to(arrays: Sequence[np.ndarray], axis: int, fill: float) -> np.ndarray:
    """Stack arrays, padding ``axis`` (of each array) to the widest with ``fill``."""
    width = max(a.shape[axis] for a in arrays)
    out = []
    for a in arrays:
        pad = [(0, 0)] * a.ndim
        pad[axis] = (0, width - a.shape[axis])
        out.append(np.pad(a, pad, constant_values=fill))
    return np.stack(out)


class PatternBank:
    """Patterns of one (edge table, sensor footprint, cell size), built on demand, with the
    stacked arrays (P, A, ...) the vectorized lookahead indexes by pattern id."""

    def __init__(self, table: EdgeTable, footprint: Footprint, cell_m: float) -> None:
        if not (math.isfinite(cell_m) and cell_m > 0):
            raise ValueError(f"cell_m must be a positive number of metres, got {cell_m!r}")
        self.table = table
        self.footprint = footprint
        self.cell_m = float(cell_m)
        self.levels = np.unique(np.asarray(footprint.error_rate, dtype=np.float64))
        self._ids: dict[tuple[int, tuple[float, float]], int] = {}
        self._patterns: list[VertexPattern] = []
        self._stack: dict[str, np.ndarray] | None = None
        self._end_id = np.zeros((0, table.n_actions), dtype=np.int64)
        self._memo: ValidityMemo | None = None

    def validity_memo(self, grid: GridSpec, blocked: BoolArray) -> ValidityMemo:
        """The memo of node validity for this grid and these blocked cells (kept while they
        stay the same, e.g. across the maps of a benchmark that have no no-fly zones)."""
        key = (grid, np.asarray(blocked, dtype=bool).tobytes())
        if self._memo is None or self._memo.key != key:
            self._memo = ValidityMemo(key, grid.n_cells, self.table.n_actions)
        return self._memo

    def matches(self, table: EdgeTable, footprint: Footprint, cell_m: float) -> bool:
        """Whether this bank serves searches with these tables (same objects / values)."""
        return (table is self.table and cell_m == self.cell_m
                and np.array_equal(footprint.offsets, self.footprint.offsets)
                and np.array_equal(footprint.error_rate, self.footprint.error_rate))

    def __len__(self) -> int:
        return len(self._patterns)

    def pattern(self, pid: int) -> VertexPattern:
        return self._patterns[pid]

    def id_of(self, vertex: int, frac: npt.ArrayLike) -> int:
        """Pattern id of (vertex, in-cell offset), building the pattern on first use."""
        key = (int(vertex), frac_key(frac))
        pid = self._ids.get(key)
        if pid is not None:
            return pid
        if len(self._patterns) >= _MAX_PATTERNS:
            raise RuntimeError(f"more than {_MAX_PATTERNS} distinct node offsets: positions are not on the "
                               "lattice (planners expect lattice node positions)")
        f = np.asarray(frac, dtype=np.float64).reshape(2)  # built from the exact offset, not the key
        self._patterns.append(build_pattern(self.table, self.footprint, self.levels, self.cell_m, int(vertex),
                                            (float(f[0]), float(f[1]))))
        self._ids[key] = len(self._patterns) - 1
        self._stack = None
        self._end_id = np.vstack([self._end_id, np.full((1, self.table.n_actions), -1, dtype=np.int64)])
        return len(self._patterns) - 1

    def end_ids(self, pids: IntArray, actions: IntArray) -> IntArray:
        """Pattern ids (...) of the end nodes of actions (...) taken from patterns pids (...)."""
        ids = self._end_id[pids, actions]
        todo = np.flatnonzero((ids < 0).reshape(-1))
        if todo.size:
            flat_p, flat_a = pids.reshape(-1), np.broadcast_to(actions, pids.shape).reshape(-1)
            for k in todo:
                p, a = int(flat_p[k]), int(flat_a[k])
                pat = self._patterns[p]
                self._end_id[p, a] = self.id_of(int(pat.end_vertex[a]), pat.end_frac[a])
            ids = self._end_id[pids, actions]
        return ids

    def stacked(self) -> dict[str, np.ndarray]:
        """Arrays (P, A, ...) of every pattern so far, keyed by VertexPattern field name."""
        if self._stack is None:
            pats = self._patterns
            self._stack = {
                "energy_j": np.stack([p.energy_j for p in pats]),
                "displacement_m": np.stack([_displacements(self.table, p.edges) for p in pats]),
                "end_cell": np.stack([p.end_cell for p in pats]),
                "box": np.stack([p.box for p in pats]),
                "brake_box": _pad_to([p.brake_box for p in pats], 1, PAD),
                "samples": _pad_to([p.samples for p in pats], 1, PAD),
                "brake_samples": _pad_to([p.brake_samples for p in pats], 2, PAD),
                "reads": _pad_to([p.reads for p in pats], 1, PAD),
                "counts": _pad_to([p.counts for p in pats], 1, 0.0),
            }
        return self._stack


class ValidityMemo:
    """Which actions are valid from a node, energy aside, memoised per (pattern id, node cell):
    for one grid and one set of blocked cells that never changes during a search."""

    def __init__(self, key: object, n_cells: int, n_actions: int) -> None:
        self.key = key
        self._n_cells = n_cells
        self._n_actions = n_actions
        self._known = np.zeros((0, n_cells), dtype=bool)
        self._mask = np.zeros((0, n_cells, n_actions), dtype=bool)

    def lookup(self, pids: IntArray, flat_cells: IntArray) -> tuple[BoolArray, IntArray]:
        """Masks (N, A) for pattern ids (N,) at flat node cells (N,) (inside the grid), and the
        indices of the rows not known yet (to be computed and stored)."""
        grow = int(pids.max()) + 1 - self._known.shape[0] if pids.size else 0
        if grow > 0:
            self._known = np.vstack([self._known, np.zeros((grow, self._n_cells), dtype=bool)])
            self._mask = np.concatenate([self._mask, np.zeros((grow, self._n_cells, self._n_actions), bool)])
        return self._mask[pids, flat_cells], np.flatnonzero(~self._known[pids, flat_cells])

    def store(self, pids: IntArray, flat_cells: IntArray, masks: BoolArray) -> None:
        self._mask[pids, flat_cells] = masks
        self._known[pids, flat_cells] = True
