"""The observation builder: windows against a per-cell reference, layout, encodings, bad input."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from companion.core.frames import GridSpec
from companion.core.observation import (
    Float32Array,
    ObservationConfig,
    build_observation,
    observation_from_context,
    observation_layout,
)
from companion.core.search import EdgeTable
from companion.core.sensor import SensorModel
from companion.planners.base import PlanningContext

GRID = GridSpec((30, 30))
OUTSIDE = {"belief": 0.0, "obstacle": 1.0, "coverage": 0.0}


def reference_maps(cfg: ObservationConfig, belief: np.ndarray, obst: np.ndarray, cov: np.ndarray,
                   cell: tuple[int, int]) -> np.ndarray:
    """Per-cell loops: for block (bi, bj) of scale s, pool the cells
    (cell - (w//2)*s + b*s + d) for d in [0, s) on both axes."""
    w = cfg.window_cells
    rows, cols = belief.shape
    if cfg.coverage_mode == "seen":
        cov_map = (cov > 0).astype(float)
    else:
        cov_map = np.minimum(cov, cfg.coverage_count_max) / cfg.coverage_count_max
    src = {"belief": belief, "obstacle": obst.astype(float), "coverage": cov_map}
    out = []
    for s in cfg.scales:
        for ch in cfg.channels:
            win = np.zeros((w, w))
            for bi in range(w):
                for bj in range(w):
                    vals = []
                    for di in range(s):
                        for dj in range(s):
                            i = cell[0] - (w // 2) * s + bi * s + di
                            j = cell[1] - (w // 2) * s + bj * s + dj
                            inside = 0 <= i < rows and 0 <= j < cols
                            vals.append(src[ch][i, j] if inside else OUTSIDE[ch])
                    win[bi, bj] = max(vals) if cfg.pool == "max" else float(np.mean(vals))
            out.append(win)
    return np.stack(out).astype(np.float32)


def random_state(rng: np.random.Generator, n: int, grid: GridSpec = GRID) -> dict[str, Any]:
    shape = (n, *grid.shape)
    return {"belief": rng.random(shape), "obstacles": rng.random(shape) < 0.1,
            "coverage": rng.integers(0, 7, shape) * (rng.random(shape) < 0.4),
            "position_ne_m": rng.uniform(0.0, 30.0, (n, 2)), "vertex": rng.integers(0, 20, n),
            "previous_action": rng.integers(-1, 80, n), "action_mask": rng.random((n, 80)) < 0.5}


CONFIGS = [
    ObservationConfig(),
    ObservationConfig(window_cells=5, scales=(3, 1), pool="mean"),
    ObservationConfig(window_cells=8, scales=(2,), channels=("coverage", "belief"), coverage_mode="count",
                      coverage_count_max=3),
]


@pytest.mark.parametrize("cfg", CONFIGS, ids=["paper", "odd-mean", "count-subset"])
def test_windows_match_a_per_cell_reference(cfg: ObservationConfig) -> None:
    rng = np.random.default_rng(4)
    st = random_state(rng, 4)
    st["position_ne_m"][0] = (0.2, 0.3)  # corner
    st["position_ne_m"][1] = (29.9, 15.0)  # north edge
    st["position_ne_m"][2] = (30.0, 30.0)  # exactly on the far corner: belongs to cell (29, 29)
    obs = build_observation(cfg, GRID, n_vertices=20, **st)
    cells = np.clip(np.floor(st["position_ne_m"]).astype(int), 0, 29)
    for k in range(4):
        ref = reference_maps(cfg, st["belief"][k], st["obstacles"][k], st["coverage"][k], tuple(cells[k]))
        np.testing.assert_allclose(obs["maps"][k], ref, rtol=1e-6, atol=1e-7)
    assert obs["maps"].shape == (4, cfg.n_map_channels, cfg.window_cells, cfg.window_cells)


def test_vehicle_cell_is_the_centre_block_and_rows_grow_north() -> None:
    cfg = ObservationConfig()
    st = random_state(np.random.default_rng(0), 1)
    st["belief"][:] = 0.0
    st["belief"][0, 10, 12] = 1.0  # under the vehicle
    st["belief"][0, 13, 12] = 0.5  # 3 cells north of it
    st["position_ne_m"][0] = (10.5, 12.5)
    maps = build_observation(cfg, GRID, n_vertices=20, **st)["maps"][0]
    for k in range(3):  # belief channel of each scale
        assert maps[3 * k, 8, 8] == 1.0
    assert maps[0, 11, 8] == 0.5 and maps[0, 5, 8] == 0.0  # north = higher row
    assert maps[3, 9, 8] == 0.5  # scale 2: rows 10 + 2*1 .. +3 -> block 9


def test_outside_the_area_counts_as_obstacle_with_no_belief() -> None:
    cfg = ObservationConfig()
    st = random_state(np.random.default_rng(1), 1)
    st["obstacles"][:] = False
    st["coverage"][:] = 5
    st["position_ne_m"][0] = (0.5, 0.5)
    maps = build_observation(cfg, GRID, n_vertices=20, **st)["maps"][0]
    # scale 1: blocks 0..7 on both axes are cells -8..-1: outside
    assert np.all(maps[1, :8, :] == 1.0) and np.all(maps[1, :, :8] == 1.0)
    assert np.all(maps[1, 8:, 8:] == 0.0)
    assert np.all(maps[0, :8, :] == 0.0) and np.all(maps[2, :8, :] == 0.0)
    assert np.all(maps[2, 8:, 8:] == 1.0)  # seen everywhere inside


def test_vectors_and_dtypes() -> None:
    st = random_state(np.random.default_rng(2), 3)
    st["previous_action"] = np.array([-1, 0, 79])
    st["vertex"] = np.array([0, 5, 19])
    st["position_ne_m"] = np.array([[0.0, 0.0], [15.0, 7.5], [30.0, 30.0]])
    obs = build_observation(ObservationConfig(), GRID, n_vertices=20, **st)
    assert all(v.dtype == np.float32 for v in obs.values())
    np.testing.assert_array_equal(obs["previous_action"].sum(axis=1), [0, 1, 1])
    assert obs["previous_action"][1, 0] == 1 and obs["previous_action"][2, 79] == 1
    np.testing.assert_array_equal(obs["vertex"].argmax(axis=1), [0, 5, 19])
    np.testing.assert_array_equal(obs["vertex"].sum(axis=1), [1, 1, 1])
    np.testing.assert_allclose(obs["position"], [[0, 0], [0.5, 0.25], [1, 1]])
    np.testing.assert_array_equal(obs["action_mask"], st["action_mask"].astype(np.float32))
    offset = GridSpec((30, 30), 2.0, (100.0, -50.0))  # origin and cell size enter the position
    st["position_ne_m"] = np.array([[100.0, -50.0], [130.0, -20.0], [160.0, 10.0]])
    pos = build_observation(ObservationConfig(), offset, n_vertices=20, **st)["position"]
    np.testing.assert_allclose(pos, [[0, 0], [0.5, 0.5], [1, 1]])


def test_batch_rows_equal_single_observations() -> None:
    st = random_state(np.random.default_rng(3), 5)
    batch = build_observation(ObservationConfig(), GRID, n_vertices=20, **st)
    for k in range(5):
        one = build_observation(ObservationConfig(), GRID, n_vertices=20,
                                **{name: v[k:k + 1] for name, v in st.items()})
        for key in batch:
            np.testing.assert_array_equal(batch[key][k], one[key][0])


def test_observation_from_a_planning_context(table: EdgeTable) -> None:
    st = random_state(np.random.default_rng(5), 1, GRID)
    st["action_mask"] = np.random.default_rng(6).random((1, table.n_actions)) < 0.5
    st["vertex"] = np.array([3])
    ctx = PlanningContext(GRID, st["belief"][0], st["belief"][0], st["coverage"][0], st["obstacles"][0],
                          3, st["position_ne_m"][0], 1000.0, st["action_mask"][0], table, SensorModel(),
                          previous_action=int(st["previous_action"][0]))
    obs = observation_from_context(ctx)
    ref = build_observation(ObservationConfig(), GRID, n_vertices=table.lattice.n_vertices, **st)
    for key in ref:
        np.testing.assert_array_equal(obs[key], ref[key][0])


def test_layout_names_shapes_and_order() -> None:
    cfg = ObservationConfig()
    layout = observation_layout(cfg, 80, 20)
    names = [e.name for e in layout.entries]
    assert names == ["maps", "position", "previous_action", "vertex", "action_mask"]
    assert layout.shapes() == {"maps": (9, 16, 16), "position": (2,), "previous_action": (80,),
                               "vertex": (20,), "action_mask": (80,)}
    assert layout.map_channels[:4] == ("belief@1x", "obstacle@1x", "coverage@1x", "belief@2x")
    doc = json.loads(json.dumps(layout.to_dict()))
    assert doc["config"] == cfg.to_dict() and ObservationConfig.from_dict(doc["config"]) == cfg
    st = random_state(np.random.default_rng(7), 2)
    obs = build_observation(cfg, GRID, n_vertices=20, **st)
    assert {k: v.shape[1:] for k, v in obs.items()} == layout.shapes()
    with pytest.raises(ValueError, match="n_vertices"):
        observation_layout(cfg, 80, 0)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"window_cells": 0}, "window_cells"),
    ({"window_cells": 2.5}, "window_cells"),
    ({"scales": (1, 1)}, "scales"),
    ({"scales": ()}, "scales"),
    ({"scales": (0, 2)}, "scales"),
    ({"scales": "124"}, "scales"),
    ({"channels": ("belief", "heat")}, "channels"),
    ({"channels": ()}, "channels"),
    ({"coverage_mode": "often"}, "coverage_mode"),
    ({"coverage_count_max": 0}, "coverage_count_max"),
    ({"pool": "min"}, "pool"),
    ({"budget_scale_j": 0.0}, "budget_scale_j"),
    ({"budget_scale_j": float("inf")}, "budget_scale_j"),
    ({"budget_scale_j": "40 kJ"}, "budget_scale_j"),
])
def test_config_rejects_bad_values(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ObservationConfig(**kwargs)


def test_config_from_dict_rejects_unknown_keys_and_wrong_types() -> None:
    with pytest.raises(ValueError, match=r"unknown key 'scale' \(known: window_cells, scales"):
        ObservationConfig.from_dict({"scale": [1, 2]})
    with pytest.raises(ValueError, match="window_cells: must be an integer, got '16'"):
        ObservationConfig.from_dict({"window_cells": "16"})
    assert ObservationConfig.from_dict({"scales": [1, 2]}).scales == (1, 2)


@pytest.mark.parametrize(("name", "value", "match"), [
    ("belief", np.zeros((2, 30, 29)), "belief must have shape"),
    ("obstacles", np.zeros((2, 30, 30, 1), dtype=bool), "obstacles must have shape"),
    ("coverage", np.zeros((1, 30, 30)), "coverage must have shape"),
    ("position_ne_m", np.zeros((2, 3)), "position_ne_m must have shape"),
    ("action_mask", np.zeros(80, dtype=bool), "action_mask must have shape"),
    ("vertex", np.array([0, 20]), "vertex must be in"),
    ("previous_action", np.array([0, -2]), "previous_action must be in"),
])
def test_bad_arrays_are_named(name: str, value: np.ndarray, match: str) -> None:
    st = random_state(np.random.default_rng(8), 2)
    st[name] = value
    with pytest.raises(ValueError, match=match):
        build_observation(ObservationConfig(), GRID, n_vertices=20, **st)


def test_the_budget_entry_is_the_search_energy_left_scaled_and_capped(table: EdgeTable) -> None:
    plain = ObservationConfig()
    cfg = ObservationConfig(budget_scale_j=8000.0)
    assert "budget_scale_j" not in plain.to_dict(), "layouts from before the entry compare equal"
    assert ObservationConfig.from_dict(cfg.to_dict()) == cfg
    layout = observation_layout(cfg, 80, 20)
    assert [e.name for e in layout.entries] == ["maps", "position", "previous_action", "vertex", "budget",
                                               "action_mask"]
    assert layout.shapes()["budget"] == (1,)
    st = random_state(np.random.default_rng(9), 4)
    obs = build_observation(cfg, GRID, n_vertices=20, **st, search_left_j=[16000.0, 8000.0, 2000.0, -5.0])
    np.testing.assert_array_equal(obs["budget"], np.array([[1.0], [1.0], [0.25], [0.0]], dtype=np.float32))
    assert {k: v.shape[1:] for k, v in obs.items()} == layout.shapes()
    assert "budget" not in build_observation(plain, GRID, n_vertices=20, **st, search_left_j=[1.0] * 4)
    with pytest.raises(ValueError, match=r"budget entry .*pass search_left_j"):
        build_observation(cfg, GRID, n_vertices=20, **st)
    with pytest.raises(ValueError, match=r"search_left_j must have shape \(4,\)"):
        build_observation(cfg, GRID, n_vertices=20, **st, search_left_j=[1.0, 2.0])
    with pytest.raises(ValueError, match="search_left_j must be numbers"):
        build_observation(cfg, GRID, n_vertices=20, **st, search_left_j=[1.0, np.nan, 2.0, 3.0])
    # from a planning context: the budget left minus what must remain (the flight's return + reserve)
    one = random_state(np.random.default_rng(10), 1)
    mask = np.ones(table.n_actions, dtype=bool)
    ctx = PlanningContext(GRID, one["belief"][0], one["belief"][0], one["coverage"][0], one["obstacles"][0],
                          3, one["position_ne_m"][0], 5000.0, mask, table, SensorModel(), reserve_j=3000.0)
    assert observation_from_context(ctx, cfg)["budget"].tolist() == [0.25]


CONFIGS_FOR_RAW = [*CONFIGS, ObservationConfig(window_cells=1, scales=(1, 2, 5), pool="mean"),
                   ObservationConfig(window_cells=7, scales=(3, 2), pool="max")]


# A reference builder written the plain way: copy each world's extent x extent window, then pool it
# with numpy's reductions (the builder stacks the channels and pools in strided passes instead).
def _raw_windows(config: ObservationConfig, sources: list[np.ndarray],
             cells: npt.NDArray[np.int64]) -> Float32Array:
    """(N, C, E, E) raw windows (E = extent_cells) of the C source maps (each (N, H, W)) around cells."""
    n = cells.shape[0]
    ext, half = config.extent_cells, (config.window_cells // 2) * max(config.scales)
    out = np.empty((n, len(sources), ext, ext), dtype=np.float32)
    out[:] = np.asarray([OUTSIDE[c] for c in config.channels], dtype=np.float32)[None, :, None, None]
    rows, cols = sources[0].shape[1:]
    r0, c0 = cells[:, 0] - half, cells[:, 1] - half
    i0, i1 = np.maximum(r0, 0), np.minimum(r0 + ext, rows)
    j0, j1 = np.maximum(c0, 0), np.minimum(c0 + ext, cols)
    for k in range(n):
        dst = (slice(i0[k] - r0[k], i1[k] - r0[k]), slice(j0[k] - c0[k], j1[k] - c0[k]))
        src = (k, slice(i0[k], i1[k]), slice(j0[k], j1[k]))
        for ch, m in enumerate(sources):
            out[(k, ch, *dst)] = m[src]
    return out


def _raw_pool(config: ObservationConfig, raw: Float32Array) -> np.ndarray:
    """(N, len(scales) * C, w, w) pooled maps from raw windows (N, C, E, E), in float64: each scale's
    centred crop of w*s cells cut into s x s blocks by a reshape and reduced by numpy's own max or mean
    (written independently of the builder's strided passes)."""
    n, c = raw.shape[:2]
    w, smax = config.window_cells, max(config.scales)
    out = np.empty((n, len(config.scales), c, w, w), dtype=np.float64)
    for k, s in enumerate(config.scales):
        off = (w // 2) * (smax - s)
        blocks = raw[:, :, off:off + w * s, off:off + w * s].astype(np.float64).reshape(n, c, w, s, w, s)
        out[:, k] = blocks.max(axis=(3, 5)) if config.pool == "max" else blocks.mean(axis=(3, 5))
    return out.reshape(n, len(config.scales) * c, w, w)


@pytest.mark.parametrize("cfg", CONFIGS_FOR_RAW, ids=["paper", "odd-mean", "count", "w1-mean", "w7-max"])
def test_maps_equal_the_reference_builder(cfg: ObservationConfig) -> None:
    rng = np.random.default_rng(9)
    grid = GridSpec((23, 37))  # not square, not a multiple of any scale
    st = random_state(rng, 40, grid)
    st["position_ne_m"] = rng.uniform(-0.5, 37.5, (40, 2)) * [23 / 37, 1.0]
    st["position_ne_m"][:4] = [(0.0, 0.0), (22.99, 36.99), (23.0, 37.0), (11.5, 0.2)]
    obs = build_observation(cfg, grid, n_vertices=20, **st)
    cov = st["coverage"] > 0 if cfg.coverage_mode == "seen" else \
        np.minimum(st["coverage"], cfg.coverage_count_max) / np.float32(cfg.coverage_count_max)
    by_name = {"belief": st["belief"], "obstacle": st["obstacles"], "coverage": cov}
    cells = np.clip(np.floor(st["position_ne_m"]).astype(np.int64), 0, np.asarray(grid.shape) - 1)
    raw = _raw_windows(cfg, [by_name[c] for c in cfg.channels], cells)
    want = _raw_pool(cfg, raw)
    if cfg.pool == "max":  # a maximum is one of the values: exact
        np.testing.assert_array_equal(obs["maps"], want.astype(np.float32))
    else:  # a float32 mean of mean: within its rounding of the exact mean
        np.testing.assert_allclose(obs["maps"], want, rtol=1e-6, atol=1e-7)
