"""The runtime motion primitive lattice: edges from a vertex, evaluation, application.

A lattice is a finite set of vertex states (``vertex_states`` (V, q*dims), ordered
``[p.., v.., (a..)]``) repeated with period ``tile_size_m`` on every axis, and directed edges
``e: edge_from[e] -> (edge_to[e], edge_tile[e])``. Axis 0 is north, 1 east, (2 down), as in
:mod:`companion.core.frames`.

A *node* is a vertex at a position. Flying edge e from a node of vertex ``edge_from[e]`` at
position x ends at the node of vertex ``edge_to[e]`` at ``x + displacement_m(e)``, where
``displacement_m(e) = (p[to] + tile * tile_size_m) - p[from]``. Vertex positions of built
lattices are multiples of 2^-16 m, so these sums are exact in float64: a chain of applied edges
lands exactly (bit for bit) on lattice states. Trajectories are stored relative to the start
position (``p(0) = 0``), so ``x + p_e(t)`` is the flown path.

``edges_from(v)`` lists the edge ids leaving v in file order; the position in that list is the
action index of a policy, and ``action_table`` is the same as a (V, max_edges_per_vertex)
table padded with -1.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from primitives import fileformat, poly, validate
from primitives.dispersion import edge_displacement
from primitives.fileformat import LatticeData

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Times this far outside [0, T_e] are treated as rounding and clipped silently.
TIME_TOL_S = 1e-9


class EdgeEval(NamedTuple):
    """Edge trajectories at requested times, each (E', T, dims): position relative to the edge
    start (m), velocity (m/s), acceleration (m/s^2), jerk (m/s^3)."""

    p_m: FloatArray
    v_m_s: FloatArray
    a_m_s2: FloatArray
    j_m_s3: FloatArray


def _frozen(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    out = np.array(a, copy=True)
    out.setflags(write=False)
    return out


class Lattice:
    """A validated, immutable motion primitive lattice (see the module docstring)."""

    def __init__(self, data: LatticeData) -> None:
        """Validate data (every rule of primitives/FORMAT.md) and wrap it; raises LatticeFormatError."""
        validate.check_lattice(data)
        self._data = data
        self.name, self.dims, self.q = data.name, data.dims, data.q
        self.rho, self.t_max_s = data.rho, data.t_max_s
        self.v_max_m_s, self.a_max_m_s2 = data.v_max_m_s, data.a_max_m_s2
        self.tiling, self.max_edges_per_vertex = data.tiling, data.max_edges_per_vertex
        self.tile_size_m: FloatArray = _frozen(data.tile_size_m)
        self.dispersion_history: FloatArray = _frozen(data.dispersion_history)
        self.vertex_states: FloatArray = _frozen(data.vertex_states)
        self.edge_from: IntArray = _frozen(data.edge_from)
        self.edge_to: IntArray = _frozen(data.edge_to)
        self.edge_tile: IntArray = _frozen(data.edge_tile)
        self.duration_s: FloatArray = _frozen(data.duration_s)
        self.cost: FloatArray = _frozen(data.cost)
        self.coeffs: FloatArray = _frozen(data.coeffs)
        self.build_info: dict[str, Any] = json.loads(json.dumps(data.build))
        self._disp = _frozen(edge_displacement(self.vertex_positions_m, self.edge_from, self.edge_to,
                                               self.edge_tile, self.tile_size_m))
        self._deriv = np.stack([poly.derivative(self.coeffs, k) for k in range(4)])  # (4, E, dims, 6)
        counts = np.bincount(self.edge_from, minlength=self.n_vertices)
        self._start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    # ---- construction and files -------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> Lattice:
        """Read and validate a lattice file; errors name the path, the field and the edge."""
        data = fileformat.read(path)
        try:
            return cls(data)
        except fileformat.LatticeFormatError as exc:
            raise fileformat.LatticeFormatError(f"{path}: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write the lattice as a version-1 file (see primitives/FORMAT.md)."""
        fileformat.write(path, self._data)

    def to_document(self) -> dict[str, Any]:
        return fileformat.to_document(self._data)

    @property
    def data(self) -> LatticeData:
        return self._data

    # ---- sizes and topology -----------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        return int(self.vertex_states.shape[0])

    @property
    def n_edges(self) -> int:
        return int(self.edge_from.shape[0])

    @property
    def vertex_positions_m(self) -> FloatArray:
        """(V, dims) positions of the vertices inside the base tile, m."""
        return self.vertex_states[:, : self.dims]

    def edges_from(self, vertex: int) -> IntArray:
        """Edge ids (k,) leaving vertex, in the fixed order whose position is the action index."""
        if isinstance(vertex, bool) or not isinstance(vertex, int | np.integer) or not (
                0 <= vertex < self.n_vertices):
            raise ValueError(f"vertex must be an integer in [0, {self.n_vertices - 1}], got {vertex!r}")
        return np.arange(self._start[vertex], self._start[vertex + 1], dtype=np.int64)

    @functools.cached_property
    def action_table(self) -> IntArray:
        """(V, max_edges_per_vertex) edge ids per vertex by action index, padded with -1."""
        table = np.full((self.n_vertices, self.max_edges_per_vertex), -1, dtype=np.int64)
        for v in range(self.n_vertices):
            ids = self.edges_from(v)
            table[v, : ids.size] = ids
        table.setflags(write=False)
        return table

    @functools.cached_property
    def identity(self) -> str:
        """SHA-256 hex digest of the lattice content (dynamics, limits, vertices, edges; not the
        name or build provenance). Stable across save/load."""
        doc = fileformat.content_document(self._data)
        blob = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()

    def strongly_connected(self) -> bool:
        """Whether every vertex can reach every other one (ignoring tiles)."""
        from scipy.sparse import coo_matrix  # lazily: the flight path never needs scipy.sparse
        from scipy.sparse.csgraph import connected_components

        V = self.n_vertices
        graph = coo_matrix((np.ones(self.n_edges), (self.edge_from, self.edge_to)), shape=(V, V))
        n, _ = connected_components(graph, directed=True, connection="strong")
        return bool(n == 1)

    # ---- evaluation ---------------------------------------------------------------------------
    def _ids(self, edge_ids: npt.ArrayLike) -> IntArray:
        ids = np.atleast_1d(np.asarray(edge_ids))
        if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"edge ids must be an integer or a 1-D integer array, "
                             f"got {ids.dtype} {ids.shape}")
        bad = (ids < 0) | (ids >= self.n_edges)
        if np.any(bad):
            raise ValueError(f"edge id {int(ids[np.argmax(bad)])} is not in [0, {self.n_edges - 1}]")
        return ids.astype(np.int64)

    def _times(self, ids: IntArray, t_s: npt.ArrayLike, clip: bool) -> FloatArray:
        t = np.asarray(t_s, dtype=np.float64)
        if t.ndim == 1:
            t = np.broadcast_to(t, (ids.size, t.size))
        if t.ndim != 2 or t.shape[0] != ids.size:
            raise ValueError(f"t_s must have shape (T,) or ({ids.size}, T), got {np.shape(t_s)}")
        T = self.duration_s[ids][:, None]
        if not clip:
            bad = (t < -TIME_TOL_S) | (t > T + TIME_TOL_S) | ~np.isfinite(t)
            if np.any(bad):
                r, c = np.unravel_index(int(np.argmax(bad)), bad.shape)
                raise ValueError(f"t_s = {t[r, c]!r} is outside edge {int(ids[r])}'s [0, {T[r, 0]!r}] s "
                                 "(pass clip=True to clamp)")
        return np.asarray(np.clip(t, 0.0, T), dtype=np.float64)

    def evaluate(self, edge_ids: npt.ArrayLike, t_s: npt.ArrayLike, clip: bool = False) -> EdgeEval:
        """Position (relative to the start), velocity, acceleration, jerk of edges at times.

        edge_ids (E',); t_s (T,) shared or (E', T) per edge, seconds since the edge start.
        Times outside [0, duration_s] raise ValueError, or with clip=True are clamped to it
        (the state then holds the end point's values). Returns EdgeEval of (E', T, dims).
        """
        ids = self._ids(edge_ids)
        t = self._times(ids, t_s, clip)
        c = self._deriv[:, ids]  # (4, E', dims, 6)
        vals = poly.polyval(c, t[None, :, None, :])  # (4, E', dims, T)
        p, v, a, j = np.swapaxes(vals, 2, 3)
        return EdgeEval(p, v, a, j)

    def sample_positions(self, edge_id: int, dt_s: float) -> FloatArray:
        """Positions (n, dims) relative to the start at t = 0, dt, 2 dt, ..., and exactly T."""
        if not (np.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be a positive finite number, got {dt_s!r}")
        ids = self._ids(edge_id)
        if ids.size != 1:
            raise ValueError("sample_positions takes a single edge id")
        T = float(self.duration_s[ids[0]])
        n = int(np.floor(T / dt_s + 1e-9))
        t = dt_s * np.arange(n + 1)
        t = np.append(t[: -1], T) if T - t[-1] <= TIME_TOL_S else np.append(t, T)
        return self.evaluate(ids, t).p_m[0]

    def displacement_m(self, edge_ids: npt.ArrayLike) -> FloatArray:
        """End minus start position (E', dims) m of edges (exact, from the vertex table)."""
        return np.asarray(self._disp[self._ids(edge_ids)], dtype=np.float64)

    def apply(self, edge_id: npt.ArrayLike, start_pos_m: npt.ArrayLike) -> FloatArray:
        """End position of flying edge(s) from start_pos_m: (dims,) for one id, else (E', dims)."""
        start = np.asarray(start_pos_m, dtype=np.float64)
        if start.shape[-1:] != (self.dims,):
            raise ValueError(f"start_pos_m must have a last axis of {self.dims}, got shape {start.shape}")
        d = self.displacement_m(edge_id)
        return np.asarray(start + (d[0] if np.ndim(edge_id) == 0 else d), dtype=np.float64)

    # ---- reporting ----------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Sizes, edge statistics, dispersion and limits (what `primitives info` prints)."""
        counts = np.bincount(self.edge_from, minlength=self.n_vertices)
        dist = np.linalg.norm(self._disp, axis=1)

        def stats(x: FloatArray) -> dict[str, float]:
            if x.size == 0:
                return {"min": float("nan"), "mean": float("nan"), "max": float("nan")}
            return {"min": float(x.min()), "mean": float(x.mean()), "max": float(x.max())}

        return {
            "name": self.name, "identity": self.identity, "dims": self.dims, "q": self.q,
            "n_vertices": self.n_vertices, "n_edges": self.n_edges,
            "max_edges_per_vertex": self.max_edges_per_vertex,
            "edges_per_vertex": {"min": int(counts.min()), "median": float(np.median(counts)),
                                 "max": int(counts.max())},
            "strongly_connected": self.strongly_connected(),
            "duration_s": stats(self.duration_s), "cost": stats(self.cost), "displacement_m": stats(dist),
            "dispersion": {"final": float(self.dispersion_history[-1]),
                           "history": [float(x) for x in self.dispersion_history]},
            "limits": {"v_max_m_s": self.v_max_m_s, "a_max_m_s2": self.a_max_m_s2, "t_max_s": self.t_max_s},
            "rho": self.rho, "tiling": self.tiling, "tile_size_m": [float(x) for x in self.tile_size_m],
        }


def load_lattice(path: str | Path) -> Lattice:
    """Alias of Lattice.load."""
    return Lattice.load(path)
