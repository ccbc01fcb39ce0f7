"""Classic search-and-rescue references: a boustrophedon (lawnmower) sweep and uniform random.

Lawnmower: parallel lanes ``lane_spacing_m`` apart (default: the footprint's width, so
neighbouring lanes' footprints just touch), ``inset_m`` from the area's edges (default: the
footprint's half-width, so the outer lanes see the border cells), joined end to end into one
path that starts at the corner nearest the vehicle. At each node the planner tracks its
progress along the path (the farthest point it has come close to) and takes the valid primitive
whose end lies nearest a carrot point ``lookahead_m`` further along. When a sweep is done, the
next one runs across the first (lanes along the other axis), starting at the nearest corner.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from companion.core.frames import GridSpec
from companion.planners.base import PlanningContext
from companion.planners.config import LawnmowerParams

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def sweep_path(grid: GridSpec, lane_axis: str, spacing_m: float, inset_m: float,
               start_ne_m: FloatArray) -> FloatArray:
    """Waypoints (K, 2) (north, east) m of a boustrophedon over the grid, lanes along ``lane_axis``
    ("east": lanes run east-west), starting at the end nearest ``start_ne_m``."""
    (n0, e0), (size_n, size_e) = grid.origin_ne_m, grid.size_m
    across, along = (0, 1) if lane_axis == "east" else (1, 0)
    lo = np.array([n0, e0]) + inset_m
    hi = np.array([n0 + size_n, e0 + size_e]) - inset_m
    lo, hi = np.minimum(lo, (lo + hi) / 2), np.maximum(hi, (lo + hi) / 2)
    span = hi[across] - lo[across]
    n_lanes = int(np.floor(span / spacing_m + 1e-9)) + 1
    offsets = lo[across] + spacing_m * np.arange(n_lanes)
    if hi[across] - offsets[-1] > 0.5 * spacing_m:  # a last lane at the far edge
        offsets = np.append(offsets, hi[across])
    points = []
    for k, c in enumerate(offsets):
        ends = (lo[along], hi[along]) if k % 2 == 0 else (hi[along], lo[along])
        for v in ends:
            p = np.zeros(2)
            p[across], p[along] = c, v
            points.append(p)
    path = np.array(points)
    candidates = [path, path[::-1]]
    mirror = path.copy()
    mirror[:, along] = lo[along] + hi[along] - mirror[:, along]
    candidates += [mirror, mirror[::-1]]
    start = np.asarray(start_ne_m, dtype=np.float64)
    return min(candidates, key=lambda c: float(np.linalg.norm(c[0] - start)))


class _Polyline:
    """Arc-length parametrised polyline."""

    def __init__(self, points: FloatArray) -> None:
        self.points = points
        seg = np.diff(points, axis=0)
        self.seg_len = np.linalg.norm(seg, axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.length = float(self.cum[-1])

    def at(self, s: float) -> FloatArray:
        s = float(np.clip(s, 0.0, self.length))
        k = int(np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, len(self.seg_len) - 1))
        frac = (s - self.cum[k]) / self.seg_len[k] if self.seg_len[k] > 0 else 0.0
        return np.asarray(self.points[k] + frac * (self.points[k + 1] - self.points[k]))

    def direction(self, s: float) -> FloatArray:
        """Unit tangent (2,) of the segment at arc length s."""
        s = float(np.clip(s, 0.0, self.length))
        k = int(np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, len(self.seg_len) - 1))
        d = self.points[k + 1] - self.points[k]
        return np.asarray(d / max(float(np.linalg.norm(d)), 1e-12))

    def project(self, p: FloatArray, s_min: float, s_max: float) -> tuple[float, float]:
        """Arc length and distance of the point of the path nearest p with s in [s_min, s_max]."""
        a, b = self.points[:-1], self.points[1:]
        d = b - a
        t = np.clip(np.einsum("ki,ki->k", p - a, d) / np.maximum(self.seg_len ** 2, 1e-12), 0.0, 1.0)
        s = np.clip(self.cum[:-1] + t * self.seg_len, s_min, s_max)
        pts = np.array([self.at(v) for v in s])
        dist = np.linalg.norm(pts - p, axis=1)
        k = int(np.argmin(dist))
        return float(s[k]), float(dist[k])


class LawnmowerPlanner:
    """Boustrophedon sweep by carrot chasing; see the module docstring."""

    name = "lawnmower"

    def __init__(self, params: LawnmowerParams | None = None) -> None:
        self.params = params or LawnmowerParams()
        self._path: _Polyline | None = None
        self._axis = self.params.lane_axis
        self._s = 0.0
        self.sweeps_done = 0

    def reset(self, seed: int | None = None) -> None:
        self._path, self._axis, self._s, self.sweeps_done = None, self.params.lane_axis, 0.0, 0

    def _new_sweep(self, ctx: PlanningContext) -> _Polyline:
        fp = ctx.sensor.footprint(ctx.altitude_m, ctx.grid.cell_m)
        radius_cells = int(np.max(np.abs(fp.offsets)))
        p = self.params
        spacing = p.lane_spacing_m or (2 * radius_cells + 1) * ctx.grid.cell_m
        inset = p.inset_m if p.inset_m >= 0 else (radius_cells + 0.5) * ctx.grid.cell_m
        return _Polyline(sweep_path(ctx.grid, self._axis, spacing, inset, np.asarray(ctx.position_ne_m)))

    def carrot(self, ctx: PlanningContext) -> tuple[FloatArray, FloatArray]:
        """Advance the progress along the sweep and return the point to head for (2,) m and the
        path's unit direction there (2,)."""
        pos = np.asarray(ctx.position_ne_m, dtype=np.float64)
        look = self.params.lookahead_m
        if self._path is None:
            self._path, self._s = self._new_sweep(ctx), 0.0
        s, dist = self._path.project(pos, self._s, self._s + 2.0 * look)
        if dist <= look:
            self._s = max(self._s, s)
        if self._s >= self._path.length - 0.5 * look:
            self.sweeps_done += 1
            self._axis = "north" if self._axis == "east" else "east"
            self._path, self._s = self._new_sweep(ctx), 0.0
        ahead = self._s + look
        return self._path.at(ahead), self._path.direction(ahead)

    def choose(self, ctx: PlanningContext) -> int:
        valid = ctx.valid_actions()  # raises NoValidActionError when there is none
        target, direction = self.carrot(ctx)
        table = ctx.table
        edges = table.action_table[ctx.vertex, valid]
        ends = np.asarray(ctx.position_ne_m) + table.displacement_m[edges]
        lat = table.lattice
        v_end = lat.vertex_states[lat.edge_to[edges], lat.dims: 2 * lat.dims]
        v_want = direction * self.params.speed_m_s
        score = np.linalg.norm(ends - target, axis=1) + self.params.velocity_weight_s * np.linalg.norm(
            v_end - v_want, axis=1)
        return int(valid[int(np.argmin(score))])


class RandomPlanner:
    """Uniformly random valid primitive (seeded by ``reset``)."""

    name = "random"

    def __init__(self, params: object | None = None) -> None:
        self._rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def choose(self, ctx: PlanningContext) -> int:
        valid = ctx.valid_actions()
        return int(self._rng.choice(valid))
