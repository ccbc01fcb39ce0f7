"""What an exported policy folder is, checked without torch: manifest, file hashes, lattice fit.

``companion.planners.learned`` loads and flies a policy (it needs torch, the ``learned`` extra);
this module holds the part of its checks that reads only JSON and hashes files, so a process that
never runs the policy (the mission daemon while the planner runs in its own process, ``planner.isolate``)
can refuse a wrong policy before takeoff without importing torch. ``preflight`` is that check.
The folder layout and the checks are documented in ``companion.planners.learned``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.core.frames import GridSpec
from companion.core.observation import ObservationConfig, observation_layout
from primitives.lattice import Lattice

POLICY_FORMAT = "uav-active-search/policy"
POLICY_VERSION = 1
MANIFEST_FILE, MODULE_FILE, GOLDEN_FILE = "manifest.json", "policy.pt", "golden.pt"
VARIANTS = ("ff", "recurrent")
SHIPPED_POLICIES = Path(__file__).resolve().parents[2] / "policies"  # installed beside companion/
VERTEX_STATE_TOL = 1e-3  # of the tile width: the paper / agile twins differ by ~3e-6
DURATION_TOL_S = 1e-3  # the twins' edge durations differ by ~5e-5 s
CELLS_PER_TILE_RTOL = 1e-6
MANIFEST_KEYS = ("format", "version", "variant", "state_size", "n_actions", "n_vertices",
                 "observation_layout", "lattice", "cell_m", "torch_version", "files", "golden")

LEARNED_EXTRA_HINT = "pip install '.[learned]'"  # the extra that brings torch

UNKNOWN = "unknown"  # a training record's field an older export did not write
TRAINERS = ("a3c", "ppo")
# A learned row is named after the network it flies (the manifest's ``core``), not the planner
# name that loaded it: a folder flying an ``ff_gru`` core is row ``ours-gru`` whatever its planner name.
CORE_ROW_LABELS: dict[str, str] = {"ff": "ours-nolstm", "lstm": "ours-lstm", "gru": "ours-gru",
                                   "ff_gru": "ours-gru", "ff_lstm": "ours-lstm"}
LEARNED_ROW_DISPLAY: dict[str, str] = {"ours-nolstm": "Ours-noLSTM", "ours-lstm": "Ours-LSTM",
                                       "ours-gru": "Ours-GRU"}


class TorchMissingError(ValueError):
    """A planner that needs torch was chosen where torch is not installed (names the extra)."""


class PolicyError(ValueError):
    """An exported policy that cannot be flown here; the message names the file and the problem."""


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def lattice_signature(lattice: Lattice) -> dict[str, Any]:
    """What a manifest pins of a lattice (module docstring): exact identity, graph hash, states in
    tile units, durations; JSON-ready."""
    unit = float(lattice.tile_size_m[0])
    graph = {"dims": lattice.dims, "q": lattice.q, "tiling": bool(lattice.tiling),
             "max_edges_per_vertex": int(lattice.max_edges_per_vertex), "n_vertices": lattice.n_vertices,
             "from": lattice.edge_from.tolist(), "to": lattice.edge_to.tolist(),
             "tile": lattice.edge_tile.tolist(),
             "tile_aspect": [float(t) / unit for t in lattice.tile_size_m]}
    blob = json.dumps(graph, sort_keys=True, separators=(",", ":")).encode()
    return {"name": lattice.name, "identity": lattice.identity,
            "graph_sha256": hashlib.sha256(blob).hexdigest(), "tile_m": unit,
            "vertex_states_per_tile": np.round(lattice.vertex_states / unit, 9).tolist(),
            "duration_s": np.round(lattice.duration_s, 9).tolist()}


def check_lattice(signature: typing.Mapping[str, Any], trained_cell_m: float, lattice: Lattice,
                  cell_m: float) -> float:
    """The spatial scale of ``lattice`` on cells of ``cell_m`` relative to the trained one;
    PolicyError naming what differs if it is not the same lattice in cells."""
    mine = lattice_signature(lattice)
    trained = f"the policy's lattice {signature['name']!r}"
    if mine["graph_sha256"] != signature["graph_sha256"]:
        raise PolicyError(f"lattice {lattice.name!r} is not {trained} up to scale: its vertices, edges "
                          f"or tiles differ (graph {mine['graph_sha256'][:12]} vs "
                          f"{signature['graph_sha256'][:12]})")
    if mine["identity"] != signature["identity"]:
        states = np.asarray(signature["vertex_states_per_tile"])
        dv = np.abs(np.asarray(mine["vertex_states_per_tile"]) - states)
        if dv.max() > VERTEX_STATE_TOL:
            v = int(np.unravel_index(np.argmax(dv), dv.shape)[0])
            raise PolicyError(f"lattice {lattice.name!r} is not {trained} scaled: vertex {v}'s state differs "
                              f"by {dv.max():.2g} tile widths (tolerance {VERTEX_STATE_TOL})")
        dt = np.abs(np.asarray(mine["duration_s"]) - np.asarray(signature["duration_s"]))
        if dt.max() > DURATION_TOL_S:
            raise PolicyError(f"lattice {lattice.name!r} is not {trained} scaled in space: edge "
                              f"{int(np.argmax(dt))}'s duration differs by {dt.max():.2g} s")
    want = float(signature["tile_m"]) / float(trained_cell_m)
    have = mine["tile_m"] / float(cell_m)
    if not math.isclose(have, want, rel_tol=CELLS_PER_TILE_RTOL):
        raise PolicyError(f"map cells of {cell_m:g} m make the tile of lattice {lattice.name!r} "
                          f"{have:.6g} cells wide; the policy was trained with {want:.6g} cells per tile: "
                          f"fly this lattice on cells of {mine['tile_m'] / want:.6g} m")
    return float(mine["tile_m"]) / float(signature["tile_m"])


@dataclass(frozen=True)
class TrainingRecord:
    """How a policy was trained (the manifest's ``training``); ``"unknown"`` where an older export
    did not record it.

    Attributes:
        trainer: "a3c" or "ppo"; config: the run's resolved TrainConfig mapping;
        git_commit: the training code's commit (``+dirty``: with uncommitted changes);
        env_steps: environment steps trained; wall_time_s: training wall time of all starts (s);
        machine_cores: ``os.cpu_count()`` of the machine the last start ran on.
    """

    trainer: str = UNKNOWN
    config: dict[str, Any] | str = UNKNOWN
    git_commit: str = UNKNOWN
    env_steps: int | str = UNKNOWN
    wall_time_s: float | str = UNKNOWN
    machine_cores: int | str = UNKNOWN


def training_record(data: typing.Mapping[str, Any], where: str) -> TrainingRecord:
    """The training record of a manifest mapping; PolicyError naming a field of the wrong type."""
    raw = data.get("training", {})
    if not isinstance(raw, dict):
        raise PolicyError(f"{where}: training must be a mapping, got {type(raw).__name__}")

    def field_(key: str, ok: typing.Callable[[Any], bool], what: str) -> Any:
        value = raw.get(key, UNKNOWN)
        if value != UNKNOWN and not ok(value):
            raise PolicyError(f"{where}: training.{key} must be {what} (or {UNKNOWN!r}), got {value!r}")
        return value

    def count(low: int) -> typing.Callable[[Any], bool]:
        return lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= low

    wall = field_("wall_time_s", lambda v: isinstance(v, int | float) and not isinstance(v, bool)
                  and math.isfinite(v) and v >= 0, "seconds >= 0")
    return TrainingRecord(
        trainer=field_("trainer", lambda v: v in TRAINERS, f"one of {TRAINERS}"),
        config=field_("config", lambda v: isinstance(v, dict), "the training config mapping"),
        git_commit=field_("git_commit", lambda v: isinstance(v, str) and bool(v), "a commit id"),
        env_steps=field_("env_steps", count(0), "an integer >= 0"),
        wall_time_s=wall if wall == UNKNOWN else float(wall),
        machine_cores=field_("machine_cores", count(1), "an integer >= 1"))


@dataclass(frozen=True)
class PolicyManifest:
    """A policy's manifest.json (see ``policies.export`` for how it is written)."""

    path: Path
    data: dict[str, Any]

    @property
    def core(self) -> str:
        """The network's core (``policies.networks.CORES``); an older manifest without it: "ff" for
        a feed-forward policy, "unknown" for a recurrent one."""
        core = self.data.get("core")
        if isinstance(core, str):
            return core
        return "ff" if self.data["variant"] == "ff" else UNKNOWN

    @property
    def row_label(self) -> str | None:
        """The benchmark row this policy is: ``CORE_ROW_LABELS`` of its core (None: unknown core)."""
        return CORE_ROW_LABELS.get(self.core)

    @property
    def training(self) -> TrainingRecord:
        return training_record(self.data, str(self.path))

    @property
    def recurrent(self) -> bool:
        return bool(self.data["variant"] == "recurrent")

    @property
    def state_size(self) -> int:
        return int(self.data["state_size"])

    @property
    def observation_config(self) -> ObservationConfig:
        return ObservationConfig.from_dict(self.data["observation_layout"]["config"], where=f"{self.path}")


def read_manifest(folder: Path) -> PolicyManifest:
    """Read and check a policy folder's manifest (format, version, keys, layout)."""
    path = folder / MANIFEST_FILE
    if not path.is_file():
        raise PolicyError(f"{folder}: no {MANIFEST_FILE}: not an exported policy folder (companion export)")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyError(f"{path}: corrupt manifest, not JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise PolicyError(f"{path}: not a policy manifest (format must be {POLICY_FORMAT!r})")
    if data.get("version") != POLICY_VERSION:
        raise PolicyError(f"{path}: manifest version {data.get('version')!r}, this software reads "
                          f"{POLICY_VERSION}")
    missing = [k for k in MANIFEST_KEYS if k not in data]
    if missing:
        raise PolicyError(f"{path}: manifest lacks {missing}")
    if data["variant"] not in VARIANTS:
        raise PolicyError(f"{path}: variant must be one of {VARIANTS}, got {data['variant']!r}")
    if "core" in data and not isinstance(data["core"], str):
        raise PolicyError(f"{path}: core must be a string, got {data['core']!r}")
    manifest = PolicyManifest(path, data)
    training_record(data, str(path))  # a training record of the wrong shape is refused on load
    check_layout(manifest)
    return manifest


def check_layout(manifest: PolicyManifest) -> None:
    d = manifest.data
    try:
        config = manifest.observation_config
        mine = observation_layout(config, int(d["n_actions"]), int(d["n_vertices"])).to_dict()
    except (TypeError, ValueError, KeyError) as exc:
        raise PolicyError(f"{manifest.path}: bad observation_layout: {exc}") from None
    if mine != d["observation_layout"]:
        keys = sorted(k for k in mine if mine.get(k) != d["observation_layout"].get(k))
        raise PolicyError(f"{manifest.path}: the policy's observation layout differs from the one this "
                          f"software builds (in {keys}, layout version "
                          f"{d['observation_layout'].get('version')} vs {mine['version']}): "
                          "re-export or retrain it")


def check_file(manifest: PolicyManifest, name: str) -> Path:
    path = manifest.path.parent / name
    files = manifest.data["files"]
    want = files.get(name) if isinstance(files, dict) else None  # a hostile manifest: not a mapping
    if not path.is_file():
        raise PolicyError(f"{path}: missing (the manifest lists it)")
    if want != sha256_file(path):
        raise PolicyError(f"{path}: SHA-256 differs from the manifest's: the file is corrupt or was replaced")
    return path


def resolve_policy_path(ref: str | Path) -> Path:
    """A policy folder: a path, or the name of a policy shipped in ``policies/`` (e.g. ours-lstm)."""
    path = Path(ref).expanduser()
    if path.is_dir() or "/" in str(ref) or "\\" in str(ref):
        return path
    shipped = SHIPPED_POLICIES / str(ref)
    if (shipped / MANIFEST_FILE).is_file():
        return shipped
    names = sorted(p.parent.name for p in SHIPPED_POLICIES.glob(f"*/{MANIFEST_FILE}"))
    raise PolicyError(f"no policy folder {str(ref)!r} and no shipped policy of that name (shipped: {names}); "
                      "train one (companion train) and export it (companion export CHECKPOINT -o DIR)")


def torch_available() -> bool:
    """Whether torch can be imported here, found without importing it."""
    try:
        return importlib.util.find_spec("torch") is not None
    except (ImportError, ValueError):  # a finder that refuses it; a torch entry of None in sys.modules
        return False


def require_torch(what: str) -> None:
    """TorchMissingError naming the extra to install unless torch is installed."""
    if not torch_available():
        raise TorchMissingError(f"{what} needs torch, which is not installed: {LEARNED_EXTRA_HINT} "
                                "(after pip install torch==2.13.0)")


def check_manifest_fits(manifest: PolicyManifest, lattice: Lattice, grid: GridSpec) -> float:
    """PolicyError (naming the folder) unless the lattice flown on ``grid`` is the policy's lattice in
    cells (``companion.planners.learned``'s docstring); returns the spatial scale relative to the
    training lattice."""
    folder, d = manifest.path.parent, manifest.data
    n_actions, n_vertices = int(d["n_actions"]), int(d["n_vertices"])
    if lattice.max_edges_per_vertex != n_actions or lattice.n_vertices != n_vertices:
        raise PolicyError(f"{folder}: the policy has {n_actions} actions and {n_vertices} "
                          f"vertices, lattice {lattice.name!r} has {lattice.max_edges_per_vertex} and "
                          f"{lattice.n_vertices}")
    try:
        return check_lattice(d["lattice"], float(d["cell_m"]), lattice, grid.cell_m)
    except PolicyError as exc:
        raise PolicyError(f"{folder}: {exc}") from None


@dataclass(frozen=True)
class LearnedParams:
    """A learned planner's parameters: ``policy`` (a folder or a shipped name) and ``sample``."""

    policy: str | Path
    sample: bool = False


def parse_learned_params(params: typing.Mapping[str, Any] | None,
                         default_policy: str | None = None) -> LearnedParams:
    """The learned planner's params ``{policy: PATH_OR_SHIPPED_NAME, sample: false}`` checked
    (ValueError naming the key; unknown keys are errors)."""
    params = dict(params or {})
    unknown = sorted(set(params) - {"policy", "sample"})
    if unknown:
        raise ValueError(f"learned planner: unknown parameter(s) {unknown} "
                         "(known: ['policy', 'sample'])")
    sample = params.get("sample", False)
    if not isinstance(sample, bool):
        raise ValueError(f"learned planner: params.sample must be true or false, got {sample!r}")
    ref = params.get("policy", default_policy)
    if ref is None:
        raise ValueError("learned planner: give params.policy, the exported policy folder (companion export)")
    if not isinstance(ref, str | Path):
        raise ValueError(f"learned planner: params.policy must be a folder path, got {ref!r}")
    return LearnedParams(ref, sample)


def preflight(params: typing.Mapping[str, Any] | None, default_policy: str | None, lattice: Lattice,
              grid: GridSpec) -> PolicyManifest:
    """Every check of a learned planner that needs no torch, for a process that will not load it:
    torch is installed (TorchMissingError naming the extra), the params, the folder, its manifest,
    the SHA-256 of its module and golden files and the fit to the lattice and map (PolicyError). What is
    left for the process that loads it: that torch loads the module and it reproduces its golden
    output."""
    parsed = parse_learned_params(params, default_policy)
    require_torch("the learned planner")
    folder = resolve_policy_path(parsed.policy)
    if not folder.is_dir():
        raise PolicyError(f"{folder}: no such policy folder")
    manifest = read_manifest(folder)
    for name in (MODULE_FILE, GOLDEN_FILE):
        check_file(manifest, name)
    check_manifest_fits(manifest, lattice, grid)
    return manifest
