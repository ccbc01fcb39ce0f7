"""Config -> lattice: Sobol dense set, greedy dispersion, pruned edges, validated Lattice."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from primitives import dispersion
from primitives.config import LatticeConfig
from primitives.fileformat import LatticeData
from primitives.lattice import Lattice

GENERATOR = "primitives.build v1"


def build_lattice(config: LatticeConfig, on_vertex: Callable[[int, float], None] | None = None) -> Lattice:
    """Build the lattice a config describes (deterministic: same config, same lattice).

    on_vertex(k, dispersion) is called after each of the greedy steps (k = vertices so far),
    e.g. to drive a progress bar.
    """
    space = config.state_space()
    if space.tile_size_m % dispersion.POSITION_QUANTUM_M:
        raise ValueError(f"config key 'half_tile_m' must be a multiple of 2^-17 m, "
                         f"got {config.half_tile_m!r}")
    samples = dispersion.sobol_dense_set(space, config.n_dense, config.seed)
    greedy = dispersion.greedy_dispersion(samples, space, config.n_vertices, config.dispersion_threshold,
                                          on_vertex)
    max_cost = config.edge_cost_factor * float(greedy.dispersion_history[-1])
    edges = dispersion.lattice_edges(greedy.vertex_states, space, max_cost, config.max_edges_per_vertex)
    counts = np.bincount(edges.from_, minlength=greedy.vertex_states.shape[0])
    cap = config.max_edges_per_vertex
    if cap is None:
        cap = max(1, int(counts.max()))
    data = LatticeData(
        name=config.name, dims=config.dims, q=config.q, rho=config.rho, v_max_m_s=config.v_max_m_s,
        a_max_m_s2=config.a_max_m_s2, t_max_s=config.t_max_s, tiling=config.tiling,
        tile_size_m=np.full(config.dims, space.tile_size_m), max_edges_per_vertex=cap,
        dispersion_history=greedy.dispersion_history, vertex_states=greedy.vertex_states,
        edge_from=edges.from_, edge_to=edges.to, edge_tile=edges.tile, duration_s=edges.duration_s,
        cost=edges.cost, coeffs=edges.coeffs,
        build={"generator": GENERATOR, "config": config.to_dict(), "n_dense_kept": greedy.n_dense,
               "edge_max_cost": max_cost},
    )
    return Lattice(data)
