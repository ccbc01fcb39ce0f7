"""Greedy dispersion minimisation over a Sobol dense set, on a tiled (periodic) state lattice.

A vertex at position p stands for every p + 2P k (k an integer vector, P the half tile), so the
lattice is translation invariant and edges may end in a neighbouring tile. The distance of a
state x to the vertex set is ``min over vertices v, tiles t of max(J(x -> v+t), J(v+t -> x))``
(the asymmetric LQMT cost made symmetric). Starting from the all-zero state, the dense sample
farthest from the set is added, one at a time; the largest distance after k vertices is the
dispersion d_k, which never increases. Edges are then every feasible (i -> j, tile) whose cost
is at most ``edge_cost_factor * d_final``, optionally capped to the cheapest per vertex.

Every distance update prunes with two exact lower bounds before solving an edge:
``J >= rho * T_lb`` and ``J >= J(T_opt)`` (stretching only raises the cost), so only pairs
that could shorten a distance pay for the feasibility search.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from primitives import lqmt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class StateSpace:
    """The sampled state box, the dynamics and the edge cost.

    Attributes:
        dims: 2 or 3 spatial axes. q: 2 (p, v) or 3 (p, v, a) states per axis.
        half_tile_m: P; positions are sampled in [-P, P], the lattice period is 2P (m).
        rho: time weight of the edge cost (cost units per second).
        limits: velocity / acceleration box limits, t_max_s and the stretch factor.
        tiling: whether edges may end in the 3^dims - 1 neighbouring tiles.
    """

    dims: int
    q: int
    half_tile_m: float
    rho: float
    limits: lqmt.EdgeLimits
    tiling: bool = True

    @property
    def state_dim(self) -> int:
        return self.q * self.dims

    @property
    def tile_size_m(self) -> float:
        return 2.0 * self.half_tile_m

    def box(self) -> FloatArray:
        """Half-widths (q*dims,) of the sampled state box: [P.., v_max.., (a_max..)]."""
        per = [self.half_tile_m, self.limits.v_max_m_s, self.limits.a_max_m_s2][: self.q]
        return np.repeat(np.asarray(per, dtype=np.float64), self.dims)

    def tiles(self) -> IntArray:
        """Tile offsets (K, dims), the zero tile first: K = 3^dims with tiling, else 1."""
        if not self.tiling:
            return np.zeros((1, self.dims), dtype=np.int64)
        offs = sorted(itertools.product((-1, 0, 1), repeat=self.dims), key=lambda k: (any(k), k))
        return np.asarray(offs, dtype=np.int64)

    def solve(self, x0: FloatArray, x1: FloatArray, t_opt_s: FloatArray | None = None) -> lqmt.EdgeBatch:
        """Feasible LQMT edges x0 -> x1 (N, q*dims) in this space (see lqmt.solve_edges)."""
        return lqmt.solve_edges(x0, x1, self.q, self.dims, self.rho, self.limits, t_opt_s)


class GreedyResult(NamedTuple):
    """vertex_states (V, q*dims); dispersion_history (V,) d_k after k+1 vertices;
    n_dense (the samples kept, reachable both ways from the origin)."""

    vertex_states: FloatArray
    dispersion_history: FloatArray
    n_dense: int


# Vertex positions are rounded to multiples of this (2^-16 m, ~15 um). Then every vertex
# position, tile offset and their sums are exact in float64 (for |p| < 2^36 m), so applying
# edges moves a node *exactly* from lattice state to lattice state, however many are chained.
POSITION_QUANTUM_M = 2.0**-16


def sobol_dense_set(space: StateSpace, n_samples: int, seed: int) -> FloatArray:
    """n_samples (a power of two) scrambled-Sobol states (n, q*dims) filling the state box.

    Positions are rounded to POSITION_QUANTUM_M (the tile size should be a multiple of it).
    """
    if n_samples < 2 or n_samples & (n_samples - 1):
        raise ValueError(f"n_samples must be a power of two >= 2, got {n_samples}")
    from scipy.stats import qmc  # imported here: the runtime lattice never needs scipy.stats

    unit = qmc.Sobol(d=space.state_dim, scramble=True, seed=seed).random(n_samples)
    x = (2.0 * unit - 1.0) * space.box()
    x[:, : space.dims] = np.round(x[:, : space.dims] / POSITION_QUANTUM_M) * POSITION_QUANTUM_M
    return np.asarray(x, dtype=np.float64)


def edge_displacement(vertex_pos_m: FloatArray, from_: IntArray, to: IntArray, tile: IntArray,
                      tile_size_m: FloatArray) -> FloatArray:
    """End minus start position (E, dims) m of edges: ``(p[to] + tile * tile_size) - p[from]``.

    The one place this sum is formed, so the builder and the runtime round it identically.
    """
    return np.asarray((vertex_pos_m[to] + tile * tile_size_m) - vertex_pos_m[from_], dtype=np.float64)


def _shifted(w: FloatArray, tiles: IntArray, space: StateSpace) -> FloatArray:
    """The state w (S,) translated by every tile offset -> (K, S)."""
    out = np.repeat(w[None, :], tiles.shape[0], axis=0)
    out[:, : space.dims] += tiles * space.tile_size_m
    return out


def distance_to_state(samples: FloatArray, w: FloatArray, space: StateSpace, bound: FloatArray) -> FloatArray:
    """min over tiles t of max(J(x -> w+t), J(w+t -> x)) for samples x (N, S) -> (N,).

    Pairs whose lower bound is already >= bound (N,) are not solved (their entry is inf), so the
    result is exact wherever it is below bound. A sample equal to w has distance 0.
    """
    targets = _shifted(w, space.tiles(), space)
    n, k = samples.shape[0], targets.shape[0]
    xs = np.repeat(samples, k, axis=0)
    ws = np.tile(targets, (n, 1))
    lim = np.repeat(bound, k)
    t_lb = lqmt.min_feasible_duration(xs, ws, space.q, space.dims, space.limits)
    rows = np.nonzero(space.rho * t_lb < lim)[0]
    t_opt, lower = [], np.zeros(rows.size)
    for a, b in ((xs[rows], ws[rows]), (ws[rows], xs[rows])):
        T = lqmt.optimal_duration(a, b, space.q, space.dims, space.rho, space.limits)
        with np.errstate(invalid="ignore"):
            J = lqmt.cost_closed_form(a, b, np.where(np.isfinite(T), T, 1.0), space.q, space.dims, space.rho)
        lower = np.maximum(lower, np.where(np.isfinite(T), J, np.inf))
        t_opt.append(T)
    sel = lower < lim[rows]
    rows = rows[sel]
    d = np.full(n * k, np.inf)
    fwd = space.solve(xs[rows], ws[rows], t_opt[0][sel]).cost
    bwd = space.solve(ws[rows], xs[rows], t_opt[1][sel]).cost
    d[rows] = np.maximum(fwd, bwd)
    d[np.all(xs == ws, axis=1)] = 0.0  # a state's distance to itself
    return np.asarray(d.reshape(n, k).min(axis=1), dtype=np.float64)


def greedy_dispersion(
    samples: FloatArray, space: StateSpace, n_vertices: int, dispersion_threshold: float | None = None,
    on_vertex: Callable[[int, float], None] | None = None,
) -> GreedyResult:
    """Pick up to n_vertices states (the origin first, then dense samples) minimising dispersion.

    Stops early when the dispersion drops to dispersion_threshold. on_vertex(k, d_k) is called
    after each vertex (for progress reporting). Samples not connected both ways to the origin
    (infinite distance) are dropped first.
    """
    if n_vertices < 1:
        raise ValueError(f"n_vertices must be >= 1, got {n_vertices}")
    origin = np.zeros(space.state_dim)
    dist = distance_to_state(samples, origin, space, np.full(samples.shape[0], np.inf))
    keep = np.isfinite(dist)
    samples, dist = samples[keep], dist[keep]
    vertices, history = [origin], [float(dist.max(initial=0.0))]
    if on_vertex is not None:
        on_vertex(1, history[-1])
    while len(vertices) < n_vertices and samples.size and history[-1] > 0.0:
        if dispersion_threshold is not None and history[-1] <= dispersion_threshold:
            break
        best = int(np.argmax(dist))
        vertices.append(samples[best].copy())
        dist[best] = 0.0
        dist = np.minimum(dist, distance_to_state(samples, samples[best], space, dist))
        history.append(float(dist.max()))
        if on_vertex is not None:
            on_vertex(len(vertices), history[-1])
    return GreedyResult(np.asarray(vertices), np.asarray(history), int(samples.shape[0]))


class EdgeSet(NamedTuple):
    """Edges sorted by (from, to, tile): from_ (E,), to (E,), tile (E, dims) int,
    duration_s (E,), cost (E,), coeffs (E, dims, 6) relative to the start position."""

    from_: IntArray
    to: IntArray
    tile: IntArray
    duration_s: FloatArray
    cost: FloatArray
    coeffs: FloatArray


def lattice_edges(vertex_states: FloatArray, space: StateSpace, max_cost: float,
                  max_per_vertex: int | None = None) -> EdgeSet:
    """All feasible edges (i -> j, tile) with cost <= max_cost, the cheapest max_per_vertex per i.

    Start states have position zero: coefficients are relative to the start position, and the
    end position is ``p_j + tile * 2P - p_i``. The zero-tile self loop (no motion) is excluded.
    """
    V, tiles = vertex_states.shape[0], space.tiles()
    K = tiles.shape[0]
    fr, to, kk = (a.ravel() for a in np.meshgrid(np.arange(V), np.arange(V), np.arange(K), indexing="ij"))
    x0 = vertex_states[fr].copy()
    x1 = vertex_states[to].copy()
    tile_size = np.full(space.dims, space.tile_size_m)
    x1[:, : space.dims] = edge_displacement(vertex_states[:, : space.dims], fr, to, tiles[kk], tile_size)
    x0[:, : space.dims] = 0.0
    sol = space.solve(x0, x1)
    keep = sol.feasible & (sol.cost <= max_cost) & ~((fr == to) & np.all(tiles[kk] == 0, axis=1))
    idx = np.nonzero(keep)[0]
    if max_per_vertex is not None:
        by_cost = idx[np.lexsort((sol.cost[idx], fr[idx]))]
        rank = np.arange(by_cost.size) - np.searchsorted(fr[by_cost], fr[by_cost], side="left")
        idx = np.sort(by_cost[rank < max_per_vertex])
    return EdgeSet(fr[idx].astype(np.int64), to[idx].astype(np.int64), tiles[kk[idx]],
                   sol.duration_s[idx], sol.cost[idx], sol.coeffs[idx])
