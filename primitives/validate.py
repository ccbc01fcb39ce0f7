"""Semantic checks of a lattice: every rule a loaded or built lattice must satisfy.

Each check is vectorized over all edges and reports the first offender by id, e.g.
``edge 17 (3 -> 5, tile [1, 0]): end state does not match vertex 5: velocity off by 0.2``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from primitives import lqmt, poly
from primitives.dispersion import edge_displacement
from primitives.fileformat import LatticeData, LatticeFormatError

# Boundary states are reproduced by the stored coefficients to about 1e-12 m; a file whose
# edges are off by more than this (relative to the state's scale) does not describe its lattice.
STATE_ATOL = 1e-6
COST_RTOL = 1e-6


def _edge_name(d: LatticeData, i: int) -> str:
    return f"edge {i} ({d.edge_from[i]} -> {d.edge_to[i]}, tile {d.edge_tile[i].tolist()})"


def _fail_first(bad: npt.NDArray[np.bool_], d: LatticeData, what: str) -> None:
    if np.any(bad):
        i = int(np.argmax(bad))
        raise LatticeFormatError(f"{_edge_name(d, i)}: {what}")


def check_header(d: LatticeData) -> None:
    """Scalars, vertex table and dispersion history."""
    for key in ("rho", "v_max_m_s", "a_max_m_s2", "t_max_s"):
        if not getattr(d, key) > 0:
            raise LatticeFormatError(f"field '{key}' must be > 0, got {getattr(d, key)!r}")
    if not np.all(d.tile_size_m > 0):
        raise LatticeFormatError(f"field 'tile_size_m' must be > 0, got {d.tile_size_m.tolist()}")
    if d.vertex_states.shape[0] < 1:
        raise LatticeFormatError("field 'vertex_states' must hold at least one vertex")
    if d.max_edges_per_vertex < 1:
        raise LatticeFormatError(f"field 'max_edges_per_vertex' must be >= 1, got {d.max_edges_per_vertex}")
    h = d.dispersion_history
    if h.size < 1 or np.any(h < 0) or np.any(np.diff(h) > 1e-9 * max(1.0, float(h.max(initial=0.0)))):
        raise LatticeFormatError("field 'dispersion_history' must be a non-empty, non-negative, "
                                 "non-increasing list")
    if h.size > d.vertex_states.shape[0]:
        raise LatticeFormatError(f"field 'dispersion_history' has {h.size} entries for "
                                 f"{d.vertex_states.shape[0]} vertices")
    v, a = _vertex_vel_acc(d)
    if np.any(np.abs(v) > d.v_max_m_s * (1 + lqmt.LIMIT_RTOL)) or np.any(np.abs(a) > d.a_max_m_s2 * (
            1 + lqmt.LIMIT_RTOL)):
        raise LatticeFormatError("field 'vertex_states' has a vertex outside the "
                                 "velocity/acceleration limits")


def _vertex_vel_acc(d: LatticeData) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    D = d.dims
    v = d.vertex_states[:, D : 2 * D]
    a = d.vertex_states[:, 2 * D : 3 * D] if d.q == 3 else np.zeros_like(v)
    return v, a


def check_topology(d: LatticeData) -> None:
    """Vertex ids in range, edges grouped by start vertex, per-vertex cap, tiles, no null edge."""
    V = d.vertex_states.shape[0]
    E = d.edge_from.shape[0]
    for key, ids in (("from", d.edge_from), ("to", d.edge_to)):
        bad = (ids < 0) | (ids >= V)
        _fail_first(bad, d, f"field '{key}' is not a vertex id (0..{V - 1})")
    if E:
        _fail_first(np.r_[False, np.diff(d.edge_from) < 0], d,
                    "field 'from' is out of order (edges must be grouped by start vertex, ascending)")
    counts = np.bincount(d.edge_from, minlength=V)
    if counts.max(initial=0) > d.max_edges_per_vertex:
        v = int(np.argmax(counts))
        raise LatticeFormatError(f"vertex {v} has {counts[v]} edges, more than field "
                                 f"'max_edges_per_vertex' = {d.max_edges_per_vertex}")
    if not d.tiling:
        _fail_first(np.any(d.edge_tile != 0, axis=1), d, "field 'tile' must be zero when 'tiling' is false")
    else:
        _fail_first(np.any(np.abs(d.edge_tile) > 1, axis=1), d, "field 'tile' entries must be -1, 0 or 1")
    _fail_first((d.edge_from == d.edge_to) & np.all(d.edge_tile == 0, axis=1), d,
                "a zero-tile self loop is not an edge (it does not move)")


def _state_at(coeffs: npt.NDArray[np.float64], t: npt.NDArray[np.float64], q: int) -> npt.NDArray[np.float64]:
    """[p, v, (a)] (E, q, D) of edges at times t (E,)."""
    return np.stack([poly.polyval(poly.derivative(coeffs, k), t[:, None, None])[..., 0] for k in range(q)],
                    axis=1)


def check_edges(d: LatticeData) -> None:
    """Durations, boundary states, limits and costs of every edge."""
    T = d.duration_s
    if T.size == 0:
        return
    _fail_first(~(T > 0), d, "field 'duration_s' must be > 0")
    _fail_first(d.t_max_s * (1 + 1e-9) < T, d, f"field 'duration_s' exceeds 't_max_s' = {d.t_max_s}")
    if d.q == 2:
        _fail_first(np.any(d.coeffs[:, :, 4:] != 0, axis=(1, 2)), d,
                    "field 'coeffs' must be a cubic (powers 4 and 5 zero) for q = 2")
    D = d.dims
    vs = d.vertex_states.reshape(-1, d.q, D)
    start_want = vs[d.edge_from].copy()
    start_want[:, 0] = 0.0
    end_want = vs[d.edge_to].copy()
    end_want[:, 0] = edge_displacement(d.vertex_states[:, :D], d.edge_from, d.edge_to, d.edge_tile,
                                       d.tile_size_m)
    names = ("position", "velocity", "acceleration")
    for label, t, want, vertex in (("start", np.zeros_like(T), start_want, d.edge_from),
                                   ("end", T, end_want, d.edge_to)):
        err = np.abs(_state_at(d.coeffs, t, d.q) - want).max(axis=2)  # (E, q)
        scale = 1.0 + np.abs(want).max(axis=2)
        bad = np.any(err > STATE_ATOL * scale, axis=1)
        if np.any(bad):
            i = int(np.argmax(bad))
            k = int(np.argmax(err[i] / scale[i]))
            raise LatticeFormatError(f"{_edge_name(d, i)}: {label} state does not match vertex {vertex[i]}: "
                                     f"{names[k]} off by {err[i, k]:.3g}")
    _check_limits(d)
    effort = lqmt.control_effort(d.coeffs, T, d.q)
    expect = d.rho * T + effort
    _fail_first(np.abs(d.cost - expect) > COST_RTOL * np.abs(expect), d,
                "field 'cost' does not match rho * duration_s + the control effort of 'coeffs'")


def _check_limits(d: LatticeData) -> None:
    for order, key, bound in ((1, "v_max_m_s", d.v_max_m_s), (2, "a_max_m_s2", d.a_max_m_s2)):
        peak = lqmt.max_abs_derivative(d.coeffs, d.duration_s, order).max(axis=1, initial=0.0)
        bad = peak > bound * (1 + lqmt.LIMIT_RTOL)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise LatticeFormatError(f"{_edge_name(d, i)}: exceeds '{key}' ({peak[i]:.6g} > {bound:.6g})")


def check_lattice(d: LatticeData) -> None:
    """All semantic checks, cheapest first."""
    check_header(d)
    check_topology(d)
    check_edges(d)
