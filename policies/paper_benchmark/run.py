"""The planner benchmark: every planner flies the same seeded suite of worlds; Table 1 and Fig. 3-4.

Each (planner, world) episode starts at the world's start cell on lattice vertex 0 with the
full budget, draws its camera readings from a generator seeded by the world's seed (the same for
every planner), asks the planner for a primitive at every node until no valid primitive is left,
and records the paper's three metrics, the targets found (latched when their belief first
reaches the found threshold, as the simulator reports them), the planning time of every
decision (``time.perf_counter`` around ``choose``), the energy used, the path, and where the
targets it missed were (``MissedTargets``: never seen, or seen but not confirmed; and how it
did in the band along the area's boundary).

Episodes are spread over worker processes (``multiprocessing`` spawn context; each worker
builds the edge table once and keeps one planner instance per name, ``reset(seed)`` per world).
Results come back in a fixed order whatever the scheduling, so a run is reproducible: identical
seeds give identical metrics and paths (planning times aside).
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.core.metrics import episode_metrics
from companion.core.search import EdgeTable, build_edge_table
from companion.core.sensor import SensorConfig, SensorModel
from companion.core.simulate import SearchBatch, SearchConfig
from companion.planners.base import Planner
from companion.planners.config import PlannersConfig
from companion.planners.context import batch_context
from companion.planners.oracle import GroundTruthPlanner
from companion.planners.policy_files import LEARNED_ROW_DISPLAY
from companion.planners.registry import display_name, make_planner
from companion.worlds import World, WorldConfig, generate_world
from primitives.lattice import Lattice

FloatArray = npt.NDArray[np.float64]

DEFAULT_LATTICE = Path(__file__).resolve().parents[2] / "primitives" / "data" / "paper.json"
SNAPSHOT_FRACTIONS: tuple[float, ...] = (0.7, 0.3, 0.0)
READINGS_STREAM = 0x5EED  # spawn key of the readings generator (same for every planner)
EDGE_BAND_CELLS = 2  # the boundary band MissedTargets reports on: the footprint radius at the defaults
# planners whose decisions take longest go first, so the pool's tail is short
_COST_ORDER = ("cmaes", "oracle", "dp", "coverage", "prioritised_coverage", "greedy", "lawnmower", "random")


@dataclass(frozen=True)
class BenchmarkSpec:
    """What to run.

    Attributes:
        planners: planner names (registry names or package.module:factory).
        world_seeds: the worlds, by seed (generate_world(seed, world_config)).
        planner_config: the planners' parameters.
        world_config, sensor_config, search: worlds, camera model and episode settings.
        lattice_path: the primitive library file.
        snapshot_seed: the world whose belief snapshots (Fig. 3) are kept (None = none).
        learned_params: the ``learned`` row's parameters ({policy: DIR, sample: bool}).
        suite: the suite the worlds come from (``policies.paper_benchmark.suites``; "" = none named).
        row_labels: planner name -> the label its row goes by, where that is not the name: a
            learned row is named after the network it flies (``companion.planners.policy_files.
            row_label``: a GRU core flown by ``ours-lstm`` is the row ``ours-gru``).
    """

    planners: tuple[str, ...]
    world_seeds: tuple[int, ...]
    planner_config: PlannersConfig = field(default_factory=PlannersConfig)
    world_config: WorldConfig = field(default_factory=WorldConfig)
    sensor_config: SensorConfig = field(default_factory=SensorConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    lattice_path: str = str(DEFAULT_LATTICE)
    snapshot_seed: int | None = None
    learned_params: Mapping[str, Any] | None = None
    suite: str = ""
    row_labels: Mapping[str, str] = field(default_factory=dict)

    def row_label(self, name: str) -> str:
        """The label of planner ``name``'s row (its name unless ``row_labels`` says otherwise)."""
        return self.row_labels.get(name, name)

    def row_display(self, name: str) -> str:
        """How tables and figures print planner ``name``'s row."""
        label = self.row_label(name)
        return LEARNED_ROW_DISPLAY.get(label) or display_name(label)


@dataclass(frozen=True)
class MissedTargets:
    """Where one search's targets were left (counts): ``unseen`` never had a reading,
    ``unconfirmed`` had readings but never reached the found threshold; ``edge_band`` targets lie
    within ``EDGE_BAND_CELLS`` of the area's boundary, ``edge_band_found`` of them were found."""

    unseen: int
    unconfirmed: int
    edge_band: int
    edge_band_found: int

    @classmethod
    def of(cls, target_mask: npt.ArrayLike, found: npt.ArrayLike, coverage: npt.ArrayLike) -> MissedTargets:
        """From the true targets, the latched found cells and the readings per cell (H, W)."""
        t, f, c = (np.asarray(x) for x in (target_mask, found, coverage))
        if not t.shape == f.shape == c.shape or t.ndim != 2:
            raise ValueError(f"need three (H, W) maps, got {t.shape}, {f.shape}, {c.shape}")
        t, f = t.astype(bool), f.astype(bool)
        rows, cols = np.indices(t.shape)
        depth = np.minimum.reduce([rows, cols, t.shape[0] - 1 - rows, t.shape[1] - 1 - cols])
        band = t & (depth < EDGE_BAND_CELLS)
        missed = t & ~f
        return cls(int((missed & (c == 0)).sum()), int((missed & (c > 0)).sum()), int(band.sum()),
                   int((band & f).sum()))


@dataclass
class EpisodeResult:
    """One planner on one world. Times in ms; ``path_ne_m`` holds the node positions (K+1, 2)
    and ``edges`` the K primitives flown; ``budget_left_frac`` (K+1,) the budget left at each
    node. ``snapshots`` (only for the snapshot world): fraction -> (step index, belief (H, W))."""

    planner: str
    map_seed: int
    kl: float
    n_targets: int
    found: int
    found_final: int
    false_alarms: int
    coverage_pct: float
    entropy_reduction_pct: float
    search_efficiency_pct: float
    decisions: int
    energy_used_j: float
    plan_time_ms: list[float]
    path_ne_m: list[list[float]]
    edges: list[int]
    budget_left_frac: list[float]
    snapshots: dict[float, tuple[int, FloatArray]] = field(default_factory=dict)
    missed: MissedTargets | None = None

    def to_json(self) -> dict[str, Any]:
        """Per-map record for results.json (planning times summarised, snapshots left out)."""
        t = np.asarray(self.plan_time_ms) if self.plan_time_ms else np.zeros(1)
        return {
            "planner": self.planner, "map_seed": self.map_seed, "kl": self.kl, "n_targets": self.n_targets,
            "found": self.found, "found_final_belief": self.found_final, "false_alarms": self.false_alarms,
            "coverage_pct": self.coverage_pct, "entropy_reduction_pct": self.entropy_reduction_pct,
            "search_efficiency_pct": self.search_efficiency_pct, "decisions": self.decisions,
            "energy_used_j": self.energy_used_j,
            "plan_time_ms": {"p50": float(np.percentile(t, 50)), "p99": float(np.percentile(t, 99)),
                             "mean": float(t.mean()), "max": float(t.max())},
            "path_ne_m": self.path_ne_m, "edges": self.edges, "budget_left_frac": self.budget_left_frac,
            "missed": None if self.missed is None else asdict(self.missed),
        }


def readings_rng(map_seed: int) -> np.random.Generator:
    """The camera-readings generator of a world: the same for every planner."""
    return np.random.default_rng(np.random.SeedSequence(map_seed, spawn_key=(READINGS_STREAM,)))


def run_episode(planner: Planner, world: World, table: EdgeTable, sensor: SensorModel,
                search: SearchConfig, keep_snapshots: bool = False,
                clock: Callable[[], float] = time.perf_counter) -> EpisodeResult:
    """Fly one search with ``planner`` (already reset) in ``world``; see the module docstring."""
    batch = SearchBatch([world], table, sensor, [readings_rng(world.seed)], search)
    times: list[float] = []
    path = [batch.position_ne_m[0].tolist()]
    edges: list[int] = []
    left = [1.0]
    snaps: dict[float, tuple[int, FloatArray]] = {}
    pending = list(SNAPSHOT_FRACTIONS) if keep_snapshots else []
    action = -1
    while True:
        valid = batch.valid_mask()[0]
        if not valid.any():
            break
        ctx = batch_context(batch, 0, valid, step=len(edges), previous_action=action)
        t0 = clock()
        action = int(planner.choose(ctx))
        times.append(1e3 * (clock() - t0))
        if not (0 <= action < valid.size and valid[action]):
            raise RuntimeError(f"planner {planner.name!r} chose invalid action {action} at step {len(edges)} "
                               f"of world {world.seed}")
        res = batch.step([action])
        edges.append(int(res.edge_id[0]))
        path.append(batch.position_ne_m[0].tolist())
        left.append(float(batch.budget_left_j[0] / search.budget_j))
        while pending and pending[0] > 0 and left[-1] <= pending[0]:
            snaps[pending.pop(0)] = (len(edges), batch.prob[0].copy())
    for frac in pending:  # the rest (incl. 0 %) at the end of the search
        snaps[frac] = (len(edges), batch.prob[0].copy())
    m = episode_metrics(world.prior, batch.prob[0], world.target_mask, search.found_threshold)
    found = int(batch.n_found()[0])
    return EpisodeResult(
        planner=planner.name, map_seed=world.seed, kl=float(world.kl), n_targets=world.n_targets, found=found,
        found_final=m.found, false_alarms=m.false_alarms, coverage_pct=m.coverage_pct,
        entropy_reduction_pct=m.entropy_reduction_pct,
        search_efficiency_pct=100.0 * found / world.n_targets, decisions=len(edges),
        energy_used_j=float(batch.energy_used_j[0]), plan_time_ms=times, path_ne_m=path, edges=edges,
        budget_left_frac=left, snapshots=snaps,
        missed=MissedTargets.of(world.target_mask, batch.found[0], batch.coverage[0]),
    )


class _Worker:
    """Per-process state: the edge table, the sensor and one planner per name."""

    def __init__(self, spec: BenchmarkSpec) -> None:
        self.spec = spec
        self.table = build_edge_table(Lattice.load(spec.lattice_path))
        self.sensor = SensorModel(spec.sensor_config)
        self.planners: dict[str, Planner] = {}

    def run(self, task: tuple[int, str, int]) -> tuple[int, EpisodeResult]:
        index, name, seed = task
        planner = self.planners.get(name)
        if planner is None:
            planner = self.planners[name] = make_planner(name, _planner_params(self.spec, name))
        planner.reset(seed)
        world = generate_world(seed, self.spec.world_config)
        if isinstance(planner, GroundTruthPlanner):  # the oracle: an upper reference that cheats
            planner.set_truth(world.target_mask)
        keep = seed == self.spec.snapshot_seed
        result = run_episode(planner, world, self.table, self.sensor, self.spec.search, keep)
        result.planner = name  # the name it was asked for (plug-ins may name themselves otherwise)
        return index, result


def _planner_params(spec: BenchmarkSpec, name: str) -> Any:
    if name == "learned":
        return dict(spec.learned_params or {})
    return None if ":" in name else spec.planner_config


_WORKER: _Worker | None = None


def _init_worker(spec: BenchmarkSpec) -> None:
    global _WORKER
    _WORKER = _Worker(spec)


def _run_task(task: tuple[int, str, int]) -> tuple[int, EpisodeResult]:
    assert _WORKER is not None, "worker not initialised"
    return _WORKER.run(task)


def tasks(spec: BenchmarkSpec) -> list[tuple[int, str, int]]:
    """(index, planner, world seed) for every episode, in result order (planner-major)."""
    return [(i * len(spec.world_seeds) + j, name, seed) for i, name in enumerate(spec.planners)
            for j, seed in enumerate(spec.world_seeds)]


def _schedule(all_tasks: list[tuple[int, str, int]]) -> list[tuple[int, str, int]]:
    """Slowest planners first (unknown / plug-in planners are assumed slow)."""
    def rank(t: tuple[int, str, int]) -> tuple[int, int]:
        name = t[1]
        return (_COST_ORDER.index(name) if name in _COST_ORDER else -1, t[0])
    return sorted(all_tasks, key=rank)


def iter_benchmark(spec: BenchmarkSpec, workers: int) -> Iterator[tuple[int, EpisodeResult]]:
    """Run every episode of ``spec``; yields (index, result) as episodes finish."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    todo = _schedule(tasks(spec))
    if workers == 1:
        worker = _Worker(spec)
        for t in todo:
            yield worker.run(t)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(min(workers, len(todo)), initializer=_init_worker, initargs=(spec,)) as pool:
        yield from pool.imap_unordered(_run_task, todo, chunksize=1)


def run_benchmark(spec: BenchmarkSpec, workers: int = 1,
                  on_result: Callable[[EpisodeResult], None] | None = None) -> list[EpisodeResult]:
    """All episodes of ``spec``, planner-major in ``spec.planners`` order, then world order."""
    out: list[EpisodeResult | None] = [None] * (len(spec.planners) * len(spec.world_seeds))
    for index, result in iter_benchmark(spec, workers):
        out[index] = result
        if on_result is not None:
            on_result(result)
    return [r for r in out if r is not None]
