"""Search dynamics on the lattice: what flying one primitive does to belief, coverage and budget.

One implementation serves the training environment (single and batched), the benchmark, the
planners' lookahead and the flight daemon's validity checks, so a policy sees in flight what it
saw in training.

Sensing along a primitive (the reference implementation's rule, kept)
--------------------------------------------------------------------
The vehicle's position is sampled every ``sample_dt_s`` after the primitive starts
(t = dt, 2 dt, ..., and t = T; t = 0 is the previous primitive's end and is not sensed twice),
each sample is rounded to its cell, repeated cells within the primitive are dropped, and one
camera frame (a sensor footprint) is taken centred on each remaining cell. In flight the daemon
applies the same rule to the camera frames it receives (one frame per newly entered centre cell
per primitive), so that the belief sees the same number of readings as in training.

A primitive is valid from a node when the edge exists, every sensing sample stays inside the
search area and outside obstacle / no-fly cells, the vehicle can still brake to a hover inside
the area from the primitive's end (one of the end vertex's edges to the hover vertex 0 is itself
inside and clear -- without this rule a vehicle flying fast toward the boundary is trapped with
no valid primitive left), and its energy (plus any extra energy the caller must keep, e.g. the
flight daemon's return-home reserve) fits the remaining budget.

Everything here is pure and vectorized over a batch of N maps (N = 1 for a single map).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.core.energy import PowerModel
from companion.core.frames import GridSpec
from primitives.lattice import Lattice

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

DEFAULT_SAMPLE_DT_S = 0.1
DEFAULT_ENERGY_DT_S = 0.02


@dataclass(frozen=True, eq=False)
class EdgeTable:
    """Per-edge data a search needs, precomputed once per lattice (arrays read-only).

    Attributes:
        lattice: the lattice the table was built from.
        sample_dt_s: spacing of the sensing samples along an edge (s).
        offsets_m: (E, S, 2) sensing sample positions (north, east) relative to the edge start,
            padded past each edge's own samples by repeating its end position.
        n_samples: (E,) number of real samples of each edge (<= S).
        displacement_m: (E, 2) end position minus start position.
        energy_j: (E,) energy of flying each edge under the power model (J).
        action_table: (V, A) edge id of action a at vertex v, -1 where there is none.
        brake_table: (V, B) edge ids from vertex v to the hover vertex 0, -1 padded.
        bbox_m: (E, 2, 2) [min, max] over each edge's sensing samples of the offsets (north,
            east): an edge stays inside the (rectangular) area iff both corners do.
    """

    lattice: Lattice
    sample_dt_s: float
    offsets_m: FloatArray
    n_samples: IntArray
    displacement_m: FloatArray
    energy_j: FloatArray
    action_table: IntArray
    brake_table: IntArray
    bbox_m: FloatArray

    @property
    def n_actions(self) -> int:
        return int(self.action_table.shape[1])

    def edges_at(self, vertices: npt.ArrayLike) -> IntArray:
        """(N, A) edge ids of the actions at each of N vertices, -1 padded."""
        return self.action_table[np.asarray(vertices, dtype=np.int64)]


def build_edge_table(lattice: Lattice, sample_dt_s: float = DEFAULT_SAMPLE_DT_S,
                     power: PowerModel | None = None,
                     energy_dt_s: float = DEFAULT_ENERGY_DT_S) -> EdgeTable:
    """Sample every edge of a 2-D lattice for sensing and integrate its energy.

    Args:
        lattice: a 2-D lattice (axis 0 north, axis 1 east).
        sample_dt_s: sensing sample spacing (s), > 0.
        power: the power model for the edge energies (default: PowerModel()).
        energy_dt_s: integration step for the energies (s), > 0.
    """
    if lattice.dims != 2:
        raise ValueError(f"the search runs on a 2-D lattice, got a {lattice.dims}-D one")
    for name, value in (("sample_dt_s", sample_dt_s), ("energy_dt_s", energy_dt_s)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
    power = power or PowerModel()
    duration = np.asarray(lattice.duration_s, dtype=np.float64)
    edge_ids = np.arange(lattice.n_edges, dtype=np.int64)
    n_samples = np.maximum(np.ceil(duration / sample_dt_s - 1e-9).astype(np.int64), 1)
    steps = np.arange(1, int(n_samples.max()) + 1, dtype=np.float64)
    t_sense = np.minimum(steps[None, :] * sample_dt_s, duration[:, None])
    offsets, _, _, _ = lattice.evaluate(edge_ids, t_sense)
    n_energy = int(np.ceil(duration.max() / energy_dt_s)) + 1
    frac = np.linspace(0.0, 1.0, n_energy)
    t_energy = frac[None, :] * duration[:, None]
    _, vel, acc, _ = lattice.evaluate(edge_ids, t_energy)
    # Trapezoid over a per-edge grid of n_energy points spanning [0, T_e].
    power_w = power.power_w(vel, acc)
    energy = np.trapezoid(power_w, x=t_energy, axis=1)
    table = EdgeTable(
        lattice=lattice, sample_dt_s=float(sample_dt_s),
        offsets_m=np.ascontiguousarray(offsets[..., :2], dtype=np.float64),
        n_samples=n_samples, displacement_m=np.asarray(lattice.displacement_m(edge_ids), dtype=np.float64),
        energy_j=np.asarray(energy, dtype=np.float64),
        action_table=np.asarray(lattice.action_table, dtype=np.int64),
        brake_table=_brake_table(lattice),
        bbox_m=_bbox(offsets[..., :2], n_samples),
    )
    for arr in (table.offsets_m, table.n_samples, table.displacement_m, table.energy_j, table.action_table,
                table.brake_table, table.bbox_m):
        arr.flags.writeable = False
    return table


def _bbox(offsets: FloatArray, n_samples: IntArray) -> FloatArray:
    """(E, 2, 2) min / max of each edge's real sensing samples (E, S, 2)."""
    real = np.arange(offsets.shape[1])[None, :] < n_samples[:, None]
    lo = np.where(real[..., None], offsets, np.inf).min(axis=1)
    hi = np.where(real[..., None], offsets, -np.inf).max(axis=1)
    return np.ascontiguousarray(np.stack([lo, hi], axis=1), dtype=np.float64)


def _brake_table(lattice: Lattice) -> IntArray:
    """(V, B) edges from each vertex to vertex 0 (the hover state), -1 padded."""
    rows = [[int(e) for e in lattice.edges_from(v) if int(lattice.edge_to[e]) == 0]
            for v in range(lattice.n_vertices)]
    width = max(1, max(len(r) for r in rows))
    table = np.full((lattice.n_vertices, width), -1, dtype=np.int64)
    for v, r in enumerate(rows):
        table[v, : len(r)] = r
    return table


def _clear(table: EdgeTable, grid: GridSpec, edges: IntArray, start_ne_m: FloatArray,
           blk_flat: BoolArray, sat: IntArray | None) -> BoolArray:
    """(N, ...) edges (N, ...) flown from starts (N, ..., 2) stay inside and out of blocked cells
    (blk_flat (N, H*W); ``sat``, its ``blocked_table``, None when no cell is blocked). The inside
    test uses the edges' sample bounding boxes (exact for a rectangular area); sample cells are
    only looked at for the edges whose bounding box holds a blocked cell (every sample lies in
    its edge's box, so the others cannot hit one), found with a summed-area table."""
    safe = np.maximum(edges, 0)
    box = np.asarray(start_ne_m)[..., None, :] + table.bbox_m[safe]  # (..., 2 corners, 2)
    box_cells = grid.cell_of(box)
    inside = np.all(grid.contains_cells(box_cells), axis=-1) & (edges >= 0)
    if sat is None:
        return np.asarray(inside)
    rows = np.arange(edges.shape[0]).reshape((-1,) + (1,) * (edges.ndim - 1))
    lo = np.clip(box_cells[..., 0, :], 0, np.asarray(grid.shape) - 1)
    hi = np.clip(box_cells[..., 1, :], 0, np.asarray(grid.shape) - 1) + 1
    in_box = (sat[rows, hi[..., 0], hi[..., 1]] - sat[rows, lo[..., 0], hi[..., 1]]
              - sat[rows, hi[..., 0], lo[..., 1]] + sat[rows, lo[..., 0], lo[..., 1]])
    idx = np.nonzero(inside & (in_box > 0))  # only these can hit a blocked cell
    if idx[0].size == 0:
        return np.asarray(inside)
    starts = np.broadcast_to(start_ne_m, (*edges.shape, 2))[idx]
    flat, _ = _samples(table, grid, edges[idx], starts)
    hits = np.any(np.where(flat >= 0, blk_flat[idx[0][:, None], np.maximum(flat, 0)], False), axis=-1)
    out = inside.copy()
    out[idx] &= ~hits
    return np.asarray(out)


def blocked_table(grid: GridSpec, blk_flat: BoolArray) -> IntArray:
    """Summed-area table (N, H+1, W+1) of blocked cells (N, H*W): entry [n, i, j] counts world n's
    blocked cells in rows < i and columns < j."""
    n = blk_flat.shape[0]
    sat = np.zeros((n, grid.shape[0] + 1, grid.shape[1] + 1), dtype=np.int64)
    sat[:, 1:, 1:] = blk_flat.reshape(n, *grid.shape).cumsum(axis=1, dtype=np.int64).cumsum(axis=2)
    return sat


def _samples(table: EdgeTable, grid: GridSpec, edge_ids: IntArray,
             start_ne_m: npt.ArrayLike) -> tuple[IntArray, BoolArray]:
    """Flat cells (..., S) of every sensing sample (-1 for padding and samples off the grid) and
    whether all samples are on the grid (...,); repeats kept."""
    safe = np.where(edge_ids >= 0, edge_ids, 0)
    pos = np.asarray(start_ne_m, dtype=np.float64)[..., None, :] + table.offsets_m[safe]
    cells = grid.cell_of(pos)
    s_idx = np.arange(table.offsets_m.shape[1])
    real = (s_idx < table.n_samples[safe][..., None]) & (edge_ids >= 0)[..., None]
    in_grid = grid.contains_cells(cells)
    inside = np.all(in_grid | ~real, axis=-1) & (edge_ids >= 0)
    flat = np.where(real & in_grid, cells[..., 0] * grid.shape[1] + cells[..., 1], -1)
    return flat.astype(np.int64), np.asarray(inside)


def sample_cells(table: EdgeTable, grid: GridSpec, edge_ids: npt.ArrayLike,
                 start_ne_m: npt.ArrayLike) -> tuple[IntArray, BoolArray]:
    """Cells visited by edges flown from start positions, as the sensing rule counts them.

    Args:
        edge_ids: (...,) edge ids; negative entries (padding) give no cells.
        start_ne_m: (..., 2) start positions (north, east) in metres, broadcast against edge_ids.

    Returns:
        flat: (..., S) row-major cell indices of the frame centres in visiting order, -1 for
            padding, repeats within the edge, and samples outside the grid;
        inside: (...,) True where every sample of the edge lies inside the grid.
    """
    flat, inside = _samples(table, grid, np.asarray(edge_ids, dtype=np.int64), start_ne_m)
    return drop_repeats(flat), inside


def drop_repeats(flat: IntArray) -> IntArray:
    """``flat`` (..., S) with every entry equal to an earlier one of its row replaced by -1.

    A stable sort of each row puts equal cells next to each other in visiting order, so every
    entry but the first of each run is a repeat (O(S log S) per row instead of comparing all
    S^2 pairs: the paper's lattice has up to 97 samples per edge)."""
    if flat.shape[-1] < 2:
        return flat.astype(np.int64)
    order = np.argsort(flat, axis=-1, kind="stable")
    ranked = np.take_along_axis(flat, order, axis=-1)
    repeat_ranked = np.zeros(flat.shape, dtype=bool)
    repeat_ranked[..., 1:] = ranked[..., 1:] == ranked[..., :-1]
    repeat = np.empty(flat.shape, dtype=bool)
    np.put_along_axis(repeat, order, repeat_ranked, axis=-1)
    return np.where(repeat, -1, flat).astype(np.int64)


def valid_actions(table: EdgeTable, grid: GridSpec, vertices: npt.ArrayLike, positions_ne_m: npt.ArrayLike,
                  budget_left_j: npt.ArrayLike, blocked: npt.ArrayLike,
                  extra_energy_j: npt.ArrayLike | None = None) -> BoolArray:
    """Mask (N, A) of valid actions for N vehicles (see the module docstring).

    Args:
        vertices: (N,) lattice vertex of each vehicle; positions_ne_m: (N, 2) metres.
        budget_left_j: (N,) energy left (J).
        blocked: (H, W) or (N, H, W) bool obstacle / no-fly cells.
        extra_energy_j: optional (N, A) energy that must remain after each action (J).
    """
    v = np.atleast_1d(np.asarray(vertices, dtype=np.int64))
    clear = clear_actions(table, grid, v, positions_ne_m, blocked)
    return clear & affordable_actions(table, v, budget_left_j, extra_energy_j)


def clear_actions(table: EdgeTable, grid: GridSpec, vertices: npt.ArrayLike, positions_ne_m: npt.ArrayLike,
                  blocked: npt.ArrayLike) -> BoolArray:
    """The geometric part of ``valid_actions`` (N, A): the edge exists, its samples stay inside and
    clear, and the vehicle can brake to a hover inside and clear from its end. A pure function of
    (vertex, position, blocked cells): the batched environment memoises it."""
    v = np.atleast_1d(np.asarray(vertices, dtype=np.int64))
    pos = np.asarray(positions_ne_m, dtype=np.float64).reshape(-1, 2)
    edges = table.edges_at(v)
    blk = np.asarray(blocked, dtype=bool)
    blk_flat = np.broadcast_to(blk, (v.shape[0], *grid.shape)).reshape(v.shape[0], -1)
    sat = blocked_table(grid, blk_flat) if blk_flat.any() else None
    clear = _clear(table, grid, edges, pos[:, None, :], blk_flat, sat)
    # Braking check from each candidate's end node: (N, A, B) brake edges.
    safe = np.maximum(edges, 0)
    end_pos = pos[:, None, :] + table.displacement_m[safe]
    end_vertex = np.asarray(table.lattice.edge_to, dtype=np.int64)[safe]
    brakes = table.brake_table[end_vertex]
    can_brake = np.any(_clear(table, grid, brakes, end_pos[:, :, None, :], blk_flat, sat) & (brakes >= 0),
                       axis=-1)
    return np.asarray((edges >= 0) & clear & can_brake)


def affordable_actions(table: EdgeTable, vertices: npt.ArrayLike, budget_left_j: npt.ArrayLike,
                       extra_energy_j: npt.ArrayLike | None = None) -> BoolArray:
    """The energy part of ``valid_actions`` (N, A): the edge exists and its energy (plus
    ``extra_energy_j``, (N, A) J) fits the budget left (N,) J."""
    edges = table.edges_at(np.atleast_1d(np.asarray(vertices, dtype=np.int64)))
    need = np.where(edges >= 0, table.energy_j[np.maximum(edges, 0)], np.inf)
    if extra_energy_j is not None:
        need = need + np.asarray(extra_energy_j, dtype=np.float64)
    budget = np.asarray(budget_left_j, dtype=np.float64).reshape(-1, 1)
    return np.asarray((edges >= 0) & (need <= budget))
