"""What each action *is*, for the edge-conditioned policy head (``NetworkConfig.action_head: edge``).

An action index means a different primitive at every lattice vertex (action 7 at vertex 0 is
not action 7 at vertex 3), so a head that maps features to 80 fixed logits must learn the
lattice's whole action table from rewards. The edge head instead scores every action from
what the action does, so what it learns about one primitive carries over to similar ones:

* static features of the edge behind action a at vertex v (``EdgeGeometry.static`` (V, A, F)):
  whether the slot holds an edge, its displacement in cells, its end velocity and acceleration
  (over the lattice's limits), its duration and its energy;
* the sweep of the edge (``EdgeGeometry.sweep`` (V, A, w*w)): the cells of the observation's
  1x window (w = ``window_cells``, the vehicle in cell (w//2, w//2)) that the sensor footprint
  (radius ``radius_cells``) covers along the edge, started from the centre of the vehicle's
  cell. The network sums observation channels over the sweep (unseen cells, their belief, the
  belief and its entropy, obstacles), a fixed linear read-out of the observation; cells of a
  sweep beyond the window are dropped (about 1 % of the paper lattice's edges reach past it).

* the reach of the edge (``EdgeGeometry.reach`` (V, A, w*w)): the window's cells within
  ``REACH_CELLS`` (Chebyshev) of the cell the edge ends in, what the next primitives can look
  at (read by the head's optional seen features, ``NetworkConfig.edge_seen_features``).

All are fixed by the lattice, the sensor radius and the cell size, so they are buffers of the
network and travel inside the exported TorchScript module; the policy manifest's lattice check
guarantees that a flight lattice has the same actions (a scaled twin on proportionally larger
cells has the same geometry in cells).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from companion.core.frames import GridSpec
from companion.core.search import EdgeTable, sample_cells

STATIC_FEATURES = ("exists", "disp_n_cells", "disp_e_cells", "end_v_n", "end_v_e", "end_a_n", "end_a_e",
                   "duration", "energy", "sweep_cells")
DYNAMIC_FEATURES = ("unseen", "unseen_belief", "belief", "entropy_bits", "obstacle")
DISP_SCALE_CELLS = 8.0
DURATION_SCALE_S = 5.0
ENERGY_SCALE_J = 1000.0
CELLS_SCALE = 25.0  # one 5 x 5 footprint
REACH_CELLS = 4


@dataclass(frozen=True)
class EdgeGeometry:
    """static (V, A, len(STATIC_FEATURES)), sweep (V, A, w*w) and reach (V, A, w*w), float32;
    zeros in empty slots."""

    static: npt.NDArray[np.float32]
    sweep: npt.NDArray[np.float32]
    window_cells: int
    reach: npt.NDArray[np.float32]


def _sweeps(table: EdgeTable, w: int, r: int, cell_m: float) -> npt.NDArray[np.float32]:
    """(V, A, w*w) footprint sweeps of every action in the 1x window, by the search core's own
    sampling rule (``companion.core.search.sample_cells``) from the centre of the vehicle's cell, on a
    grid r cells wider than the window on every side so that frames just outside it count."""
    g = w + 2 * r
    grid = GridSpec((g, g), cell_m, (0.0, 0.0))
    start = np.full(2, (w // 2 + r + 0.5) * cell_m)
    flat, _ = sample_cells(table, grid, table.action_table, start)  # (V, A, S), -1 = none
    n_v, n_a, n_s = flat.shape
    owner = np.repeat(np.arange(n_v * n_a), n_s)
    cells = flat.reshape(-1)
    keep = cells >= 0
    owner, (rows, cols) = owner[keep], np.divmod(cells[keep], g)
    mask = np.zeros((n_v * n_a, g, g), dtype=bool)
    for dr in range(-r, r + 1):
        for dc in range(-r, r + 1):
            rr, cc = rows + dr, cols + dc
            ok = (rr >= 0) & (rr < g) & (cc >= 0) & (cc < g)
            mask[owner[ok], rr[ok], cc[ok]] = True
    return mask[:, r: r + w, r: r + w].reshape(n_v, n_a, w * w).astype(np.float32)


def edge_geometry(table: EdgeTable, window_cells: int, radius_cells: int, cell_m: float) -> EdgeGeometry:
    """The action features of ``table``'s lattice for windows of ``window_cells`` cells of
    ``cell_m`` metres and a footprint of radius ``radius_cells`` (module docstring)."""
    if window_cells < 1 or radius_cells < 0 or not cell_m > 0:
        raise ValueError(f"need window_cells >= 1, radius_cells >= 0, cell_m > 0; got {window_cells}, "
                         f"{radius_cells}, {cell_m}")
    lattice = table.lattice
    if lattice.dims != 2:
        raise ValueError(f"the edge head needs a 2-D lattice, got dims={lattice.dims}")
    actions = table.action_table
    n_v, n_a = actions.shape
    w = int(window_cells)
    static = np.zeros((n_v, n_a, len(STATIC_FEATURES)), dtype=np.float32)
    states = lattice.vertex_states
    v_max = max(float(lattice.v_max_m_s), 1e-9)
    a_max = max(float(lattice.a_max_m_s2), 1e-9)
    r = int(radius_cells)
    sweep = _sweeps(table, w, r, cell_m)
    reach = np.zeros((n_v, n_a, w, w), dtype=np.float32)
    for v in range(n_v):
        for a in range(n_a):
            e = int(actions[v, a])
            if e < 0:
                continue
            end = states[int(lattice.edge_to[e])]
            disp = table.displacement_m[e] / cell_m
            end_r, end_c = (int(np.floor(w // 2 + 0.5 + d)) for d in disp)
            rows = slice(max(end_r - REACH_CELLS, 0), max(min(end_r + REACH_CELLS + 1, w), 0))
            cols = slice(max(end_c - REACH_CELLS, 0), max(min(end_c + REACH_CELLS + 1, w), 0))
            reach[v, a, rows, cols] = 1.0
            static[v, a] = (1.0, disp[0] / DISP_SCALE_CELLS, disp[1] / DISP_SCALE_CELLS,
                            end[2] / v_max, end[3] / v_max,
                            (end[4] / a_max) if end.shape[0] > 4 else 0.0,
                            (end[5] / a_max) if end.shape[0] > 5 else 0.0,
                            float(lattice.duration_s[e]) / DURATION_SCALE_S,
                            float(table.energy_j[e]) / ENERGY_SCALE_J,
                            float(sweep[v, a].sum()) / CELLS_SCALE)
    return EdgeGeometry(static, sweep, w, reach.reshape(n_v, n_a, w * w))
