"""The benchmark runner, its summary table and its figures."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from companion.core.search import EdgeTable, build_edge_table
from companion.core.sensor import SensorModel
from companion.core.simulate import SearchConfig
from companion.planners.base import PlanningContext
from companion.planners.registry import make_planner
from companion.worlds import WorldConfig, generate_world
from policies.paper_benchmark.figures import (
    NO_FLY_GID,
    NO_FLY_RGBA,
    draw_trajectories,
    kl_bin_index,
    kl_boxplot,
    trajectory_figure,
)
from policies.paper_benchmark.report import PlannerRow, markdown_table, paper_row, summarise, write_csv
from policies.paper_benchmark.run import BenchmarkSpec, MissedTargets, run_benchmark, run_episode, tasks
from primitives.lattice import Lattice

PAPER = Path(__file__).resolve().parents[3] / "primitives" / "data" / "paper.json"
SMALL = WorldConfig(rows=16, cols=16, targets_min=3, targets_max=6)
SEARCH = SearchConfig(budget_j=10_000.0)


@pytest.fixture(scope="module")
def table() -> EdgeTable:
    return build_edge_table(Lattice.load(PAPER))


def _episode(name: str, seed: int, table: EdgeTable, keep: bool = False):  # type: ignore[no-untyped-def]
    planner = make_planner(name)
    planner.reset(seed)
    return run_episode(planner, generate_world(seed, SMALL), table, SensorModel(), SEARCH, keep)


def test_episodes_are_reproducible_and_share_the_world(table: EdgeTable) -> None:
    a, b = _episode("greedy", 3, table), _episode("greedy", 3, table)
    ja, jb = a.to_json(), b.to_json()
    ja.pop("plan_time_ms"), jb.pop("plan_time_ms")
    assert ja == jb
    c = _episode("random", 3, table)
    assert c.path_ne_m[0] == a.path_ne_m[0] and c.kl == a.kl and c.n_targets == a.n_targets
    world = generate_world(3, SMALL)
    assert a.path_ne_m[0] == world.grid.center_of(np.array(world.start_cell)).tolist()
    assert a.decisions == len(a.edges) == len(a.plan_time_ms) == len(a.path_ne_m) - 1
    assert 0 <= a.found <= a.n_targets
    assert a.search_efficiency_pct == pytest.approx(100 * a.found / a.n_targets)
    assert a.energy_used_j <= SEARCH.budget_j


def test_snapshots_are_taken_when_the_budget_left_crosses_70_30_and_0_percent(table: EdgeTable) -> None:
    r = _episode("lawnmower", 4, table, keep=True)
    assert set(r.snapshots) == {0.7, 0.3, 0.0}
    left = r.budget_left_frac
    for frac in (0.7, 0.3):
        step, belief = r.snapshots[frac]
        assert left[step] <= frac < left[step - 1]
        assert belief.shape == SMALL.grid.shape
    assert r.snapshots[0.0][0] == r.decisions
    assert not _episode("lawnmower", 4, table).snapshots


class _Cheat:
    name = "cheat"

    def reset(self, seed: int | None = None) -> None: ...

    def choose(self, ctx: PlanningContext) -> int:
        return int(np.flatnonzero(~ctx.valid)[0])


def test_an_invalid_choice_stops_the_benchmark_naming_the_planner(table: EdgeTable) -> None:
    with pytest.raises(RuntimeError, match="planner 'cheat' chose invalid action"):
        run_episode(_Cheat(), generate_world(0, SMALL), table, SensorModel(), SEARCH)


def test_summary_table_and_csv(table: EdgeTable, tmp_path: Path) -> None:
    results = [_episode(n, s, table) for n in ("greedy", "random") for s in (0, 1)]
    spec = BenchmarkSpec(("greedy", "random"), (0, 1), world_config=SMALL, search=SEARCH)
    rows = summarise(results, spec.planners)
    assert [r.planner for r in rows] == ["greedy", "random"]
    g = [r for r in results if r.planner == "greedy"]
    assert rows[0].coverage_mean == pytest.approx(np.mean([r.coverage_pct for r in g]))
    assert rows[0].search_efficiency_std == pytest.approx(np.std([r.search_efficiency_pct for r in g]))
    times = np.concatenate([r.plan_time_ms for r in g])
    assert rows[0].plan_p99_ms == pytest.approx(np.percentile(times, 99))
    md = markdown_table(rows, spec)
    assert "| Greedy |" in md and "| Random |" in md and "Beside the paper's Table 1" in md
    assert "66.7" in md  # the paper's greedy coverage, next to ours
    write_csv(rows, tmp_path / "t.csv")
    with (tmp_path / "t.csv").open() as fh:
        got = list(csv.DictReader(fh))
    assert [r["planner"] for r in got] == ["greedy", "random"]
    assert float(got[1]["coverage_mean"]) == pytest.approx(rows[1].coverage_mean, abs=1e-4)


def test_missed_targets_are_split_by_whether_they_were_seen_and_by_the_boundary_band() -> None:
    t = np.zeros((8, 8), dtype=bool)
    t[0, 3] = t[1, 6] = t[2, 2] = t[4, 4] = t[5, 1] = True  # three in the 2-cell band, two inside
    found = np.zeros_like(t)
    found[1, 6] = found[4, 4] = True
    cov = np.zeros((8, 8), dtype=np.int64)
    cov[2, 2] = 3  # seen, never confirmed
    cov[4, 4] = 5
    m = MissedTargets.of(t, found, cov)
    assert (m.unseen, m.unconfirmed, m.edge_band, m.edge_band_found) == (2, 1, 3, 1)
    with pytest.raises(ValueError, match=r"three \(H, W\) maps"):
        MissedTargets.of(t, found[:4], cov)


def test_the_report_says_where_targets_were_missed(table: EdgeTable) -> None:
    results = [_episode("lawnmower", s, table) for s in (0, 1, 2)]
    for r in results:
        assert r.missed is not None and r.found + r.missed.unseen + r.missed.unconfirmed == r.n_targets
        assert r.to_json()["missed"]["edge_band"] == r.missed.edge_band
    spec = BenchmarkSpec(("lawnmower",), (0, 1, 2), world_config=SMALL, search=SEARCH)
    (row,) = summarise(results, spec.planners)
    total = sum(r.n_targets for r in results)
    assert row.missed_unseen_pct == pytest.approx(100 * sum(r.missed.unseen for r in results) / total)
    band = sum(r.missed.edge_band for r in results)
    band_found = sum(r.missed.edge_band_found for r in results)
    assert row.edge_band_found_pct == pytest.approx(100 * band_found / band)
    found = sum(r.found for r in results)
    assert row.inner_found_pct == pytest.approx(100 * (found - band_found) / (total - band))
    md = markdown_table([row], spec)
    assert "## Where the targets were missed" in md
    assert f"| Lawnmower | {100 * found / total:.1f} | {row.missed_unseen_pct:.1f} |" in md


def test_shipped_policies_sit_beside_the_papers_rows() -> None:
    assert paper_row("ours-lstm") == paper_row("companion.planners.learned:ours_lstm") is not None
    assert paper_row("ours-nolstm") is not None and paper_row("learned") is None
    row = PlannerRow("ours-lstm", 3, 89.0, 3.0, 81.0, 4.0, 86.0, 9.0, 0.7, 2.0, 43.0, 39.8)
    md = markdown_table([row], BenchmarkSpec(("ours-lstm",), (0, 1, 2), world_config=SMALL, search=SEARCH))
    assert "| Ours-LSTM | 89.0 / 76.3 (+12.7) | 81.0 / 81.2 (-0.2) | 86.0 / 90.4 (-4.4) |" in md


def test_figures_are_written(table: EdgeTable, tmp_path: Path) -> None:
    results = [_episode(n, 2, table, keep=True) for n in ("greedy", "lawnmower")]
    kl_boxplot(results, ["greedy", "lawnmower"], tmp_path / "box.png")
    trajectory_figure(results, generate_world(2, SMALL), table, tmp_path / "traj.png")
    for name in ("box.png", "traj.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no result of world 3 has belief snapshots"):
        trajectory_figure(results, generate_world(3, SMALL), table, tmp_path / "x.png")


def test_trajectory_title_clears_the_panels(table: EdgeTable) -> None:
    # Nine rows, as many as the benchmark's full table: plain tight_layout overlapped them.
    results = [_episode(n, 2, table, keep=True) for n in ("greedy", "lawnmower", "random") * 3]
    fig = draw_trajectories(results, generate_world(2, SMALL), table)
    try:
        renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        (suptitle,) = fig.texts
        title = suptitle.get_window_extent(renderer)
        boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]
        top = max(b.y1 for b in boxes if b is not None)
        assert title.y0 > top, f"title bottom {title.y0:.0f} px overlaps the panels' top {top:.0f} px"
        assert "70%, 30%, 0% budget left" in suptitle.get_text()
    finally:
        plt.close(fig)


def _no_fly_images(fig: plt.Figure) -> list[list[object]]:
    return [[im for im in ax.get_images() if im.get_gid() == NO_FLY_GID] for ax in fig.axes]


def test_trajectory_figure_draws_no_fly_zones(table: EdgeTable, tmp_path: Path) -> None:
    cfg = WorldConfig(rows=16, cols=16, targets_min=3, targets_max=6, random_no_fly=2,
                      targets_avoid_no_fly=True)
    world = generate_world(5, cfg)
    assert world.no_fly.any()
    planner = make_planner("greedy")
    planner.reset(5)
    result = run_episode(planner, world, table, SensorModel(), SEARCH, keep_snapshots=True)
    fig = draw_trajectories([result], world, table)
    try:
        assert all(len(ims) == 1 for ims in _no_fly_images(fig))  # every panel has the overlay
        assert "grey: no-fly zones" in fig.texts[0].get_text()
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())  # type: ignore[attr-defined]
        height = rgba.shape[0]
        blocked, free = np.argwhere(world.no_fly)[0], np.argwhere(~world.no_fly)[0]
        grey = np.round(np.asarray(NO_FLY_RGBA[:3]) * 255)
        for ax in fig.axes:
            for (i, j), want in ((blocked, True), (free, False)):
                x, y = ax.transData.transform((j + 0.5, i + 0.5))  # east, north of the cell's centre
                pixel = rgba[height - round(y), round(x), :3].astype(float)
                assert np.allclose(pixel, grey, atol=3) == want, (ax.get_title(), (i, j), pixel)
    finally:
        plt.close(fig)
    trajectory_figure([result], world, table, tmp_path / "traj.png")
    assert (tmp_path / "traj.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    plain = generate_world(2, SMALL)
    planner.reset(2)
    fig = draw_trajectories([run_episode(planner, plain, table, SensorModel(), SEARCH, True)], plain, table)
    try:
        assert not any(_no_fly_images(fig)) and "no-fly" not in fig.texts[0].get_text()
    finally:
        plt.close(fig)


def test_kl_bins_are_right_closed() -> None:
    assert [kl_bin_index(k) for k in (0.0, 0.3, 0.31, 0.9, 1.5, 1.51, 9.0)] == [0, 0, 1, 2, 4, 5, 5]


def test_tasks_cover_every_planner_and_world_once() -> None:
    spec = BenchmarkSpec(("a", "b", "c"), (5, 6))
    t = tasks(spec)
    assert [i for i, _, _ in t] == list(range(6))
    assert {(n, s) for _, n, s in t} == {(n, s) for n in "abc" for s in (5, 6)}


@pytest.mark.slow
@pytest.mark.integration
def test_worker_processes_give_the_same_results_as_one_process() -> None:
    spec = BenchmarkSpec(("greedy", "random"), (0, 1, 2), world_config=SMALL, search=SEARCH, snapshot_seed=1)
    one = run_benchmark(spec, workers=1)
    two = run_benchmark(spec, workers=2)
    assert [(r.planner, r.map_seed) for r in two] == [(n, s) for n in spec.planners for s in spec.world_seeds]
    for a, b in zip(one, two, strict=True):
        ja, jb = a.to_json(), b.to_json()
        ja.pop("plan_time_ms"), jb.pop("plan_time_ms")
        assert ja == jb
    assert [bool(r.snapshots) for r in two] == [s == 1 for _ in spec.planners for s in spec.world_seeds]
