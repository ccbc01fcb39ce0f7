"""The learned planner in flight: an exported policy loaded with ``torch.jit.load`` only.

A policy folder (written by ``companion export``; never imports ``policies/`` to be read)::

    manifest.json   what the policy is and what it needs (below)
    policy.pt       the TorchScript module: argmax over the masked logits, deterministic
    golden.pt       one recorded observation, mask, state and the action / state it must give

The module's signature: feed-forward ``forward(obs: Dict[str, Tensor], mask) -> action`` and
recurrent ``forward(obs, mask, state) -> (action, state')``, batched (B, ...): ``obs`` holds
``maps``, ``position``, ``previous_action``, ``vertex`` as ``companion.observation`` builds
them, ``mask`` (B, A) is 1 where an action is valid, ``state`` (B, state_size).

Loading (``load_policy``) refuses, with a ``PolicyError`` naming the problem: a missing file, a
manifest of another format or version or with missing keys, a file whose SHA-256 differs from
the manifest's (corrupt or swapped), a file torch cannot load, an observation layout this
software builds differently, and a policy that does not reproduce its golden output on this
torch. Before the first decision of a search, ``check_compatible`` compares the manifest with
the lattice and the map being flown.

Scaled twins (the flight lattice ``agile`` is the training lattice ``paper`` scaled by 10/3 in
space): a policy sees the world in cells, so what must match is the lattice *in cells*. The
manifest pins the lattice's graph exactly (vertex count, action table width, each edge's start,
end and tile: ``graph_sha256``), its vertex states in units of the tile width (positions,
velocities and accelerations all scale with length when time is kept) and its edge durations;
and the map's tile width in cells (tile / cell_m). A lattice that matches up to a uniform
spatial scale, flown on cells scaled by the same factor, is accepted (the planner reports the
scale); anything else is refused naming what differs. So one exported policy flies
``paper.json`` on 1 m cells and ``agile.json`` on cells of 10/3 m.
"""

from __future__ import annotations

import hashlib
import json
import math
import typing
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from companion.frames import GridSpec
from companion.observation import ObservationConfig, observation_from_context, observation_layout
from companion.planners.base import NoValidActionError, PlanningContext
from primitives.lattice import Lattice

POLICY_FORMAT = "uav-active-search/policy"
POLICY_VERSION = 1
MANIFEST_FILE, MODULE_FILE, GOLDEN_FILE = "manifest.json", "policy.pt", "golden.pt"
VARIANTS = ("ff", "recurrent")
SHIPPED_POLICIES = Path(__file__).resolve().parents[2] / "policies"
VERTEX_STATE_TOL = 1e-3  # of the tile width: the paper / agile twins differ by ~3e-6
DURATION_TOL_S = 1e-3  # the twins' edge durations differ by ~5e-5 s
CELLS_PER_TILE_RTOL = 1e-6
GOLDEN_STATE_ATOL = 1e-4
GOLDEN_WARMUP_CALLS = 2
_MANIFEST_KEYS = ("format", "version", "variant", "state_size", "n_actions", "n_vertices",
                  "observation_layout", "lattice", "cell_m", "torch_version", "files", "golden")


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
class PolicyManifest:
    """A policy's manifest.json (see ``policies.export`` for how it is written)."""

    path: Path
    data: dict[str, Any]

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
    missing = [k for k in _MANIFEST_KEYS if k not in data]
    if missing:
        raise PolicyError(f"{path}: manifest lacks {missing}")
    if data["variant"] not in VARIANTS:
        raise PolicyError(f"{path}: variant must be one of {VARIANTS}, got {data['variant']!r}")
    manifest = PolicyManifest(path, data)
    _check_layout(manifest)
    return manifest


def _check_layout(manifest: PolicyManifest) -> None:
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


def _check_file(manifest: PolicyManifest, name: str) -> Path:
    path = manifest.path.parent / name
    want = manifest.data["files"].get(name)
    if not path.is_file():
        raise PolicyError(f"{path}: missing (the manifest lists it)")
    if want != sha256_file(path):
        raise PolicyError(f"{path}: SHA-256 differs from the manifest's: the file is corrupt or was replaced")
    return path


def _jit_load(path: Path) -> torch.jit.ScriptModule:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch 2.13 deprecates torch.jit, still loads it
        try:
            module = torch.jit.load(str(path), map_location="cpu")
        except Exception as exc:  # torch raises RuntimeError and others for a bad archive
            raise PolicyError(f"{path}: not a loadable TorchScript module ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    module.eval()
    return module


class LoadedPolicy:
    """An exported policy ready to decide (see ``load_policy``)."""

    def __init__(self, folder: Path, manifest: PolicyManifest, module: torch.jit.ScriptModule) -> None:
        self.folder, self.manifest, self.module = folder, manifest, module
        self.recurrent, self.state_size = manifest.recurrent, manifest.state_size
        self.observation_config = manifest.observation_config
        self.n_actions, self.n_vertices = int(manifest.data["n_actions"]), int(manifest.data["n_vertices"])
        names = [e["name"] for e in manifest.data["observation_layout"]["entries"]]
        self.input_keys = tuple(n for n in names if n != "action_mask")  # the layout's, in order

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        """The state (batch, state_size) a search starts from: zeros."""
        return torch.zeros(batch, self.state_size)

    @torch.no_grad()
    def act_batch(self, obs: typing.Mapping[str, torch.Tensor], mask: torch.Tensor,
                  state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,) actions and the next state (B, state_size) for a batch of observations."""
        inputs = {k: obs[k] for k in self.input_keys}
        if self.recurrent:
            action, new_state = self.module(inputs, mask, state)
            return action, new_state
        return self.module(inputs, mask), state

    @torch.no_grad()
    def log_probs_batch(self, obs: typing.Mapping[str, torch.Tensor], mask: torch.Tensor,
                        state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Masked log-probabilities (B, A) and the next state (the module's ``policy`` method)."""
        if not hasattr(self.module, "policy"):
            raise PolicyError(f"{self.folder}: this export has no 'policy' method (sampling): re-export it")
        log_probs, new_state = self.module.policy({k: obs[k] for k in self.input_keys}, mask, state)
        return log_probs, new_state

    def act(self, obs: typing.Mapping[str, np.ndarray], state: torch.Tensor,
            generator: torch.Generator | None = None) -> tuple[int, torch.Tensor]:
        """The action for one unbatched observation (with its ``action_mask``) and the next state:
        the argmax, or a draw from the masked policy with ``generator``."""
        batch = {k: torch.from_numpy(np.asarray(obs[k], dtype=np.float32)[None]) for k in self.input_keys}
        mask = torch.from_numpy(np.asarray(obs["action_mask"], dtype=np.float32)[None])
        if generator is None:
            action, new_state = self.act_batch(batch, mask, state)
            return int(action[0]), new_state
        log_probs, new_state = self.log_probs_batch(batch, mask, state)
        return int(torch.multinomial(log_probs[0].exp(), 1, generator=generator)[0]), new_state

    def check_compatible(self, lattice: Lattice, grid: GridSpec) -> float:
        """PolicyError unless the lattice flown on ``grid`` is the policy's lattice in cells (module
        docstring); returns the spatial scale relative to the training lattice."""
        if lattice.max_edges_per_vertex != self.n_actions or lattice.n_vertices != self.n_vertices:
            raise PolicyError(f"{self.folder}: the policy has {self.n_actions} actions and {self.n_vertices} "
                              f"vertices, lattice {lattice.name!r} has {lattice.max_edges_per_vertex} and "
                              f"{lattice.n_vertices}")
        try:
            return check_lattice(self.manifest.data["lattice"], float(self.manifest.data["cell_m"]), lattice,
                                 grid.cell_m)
        except PolicyError as exc:
            raise PolicyError(f"{self.folder}: {exc}") from None


def _check_golden(policy: LoadedPolicy) -> None:
    path = _check_file(policy.manifest, GOLDEN_FILE)
    try:
        golden = torch.load(path, map_location="cpu", weights_only=True)
        obs, mask, state = golden["obs"], golden["mask"], golden["state"]
        want_action, want_state = golden["action"], golden["next_state"]
    except Exception as exc:
        raise PolicyError(f"{path}: unreadable golden record ({type(exc).__name__}: {exc})") from None
    try:
        action, new_state = policy.act_batch(obs, mask, state)
    except Exception as exc:
        raise PolicyError(f"{policy.folder}: the policy fails on its golden input ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if not torch.equal(action.to(torch.int64), want_action.to(torch.int64)):
        raise PolicyError(f"{policy.folder}: golden mismatch: the policy chose {action.tolist()} where it "
                          f"was exported choosing {want_action.tolist()} (torch {torch.__version__} here, "
                          f"{policy.manifest.data['torch_version']} at export)")
    if hasattr(policy.module, "policy"):
        log_probs, _ = policy.log_probs_batch(obs, mask, state)
        if not torch.equal(log_probs.argmax(dim=1), want_action.to(torch.int64)):
            raise PolicyError(f"{policy.folder}: golden mismatch: the module's policy() disagrees with "
                              "forward()")
    same_shape = new_state.shape == want_state.shape
    if not same_shape or not torch.allclose(new_state, want_state, atol=GOLDEN_STATE_ATOL):
        raise PolicyError(f"{policy.folder}: golden mismatch: the recurrent state differs from the "
                          "exported one")


def load_policy(folder: Path | str, threads: int | None = 1) -> LoadedPolicy:
    """Load an exported policy folder with every check of the module docstring (PolicyError).

    ``threads``: torch's intra-op thread count for this process (None: leave it). One decision
    is a batch-1 forward pass of a small network, fastest on one thread: measured 0.8 ms on one
    thread vs 12 ms on two on a loaded 2-core machine, where the threads fight other processes.
    """
    if threads is not None:
        torch.set_num_threads(int(threads))
    folder = Path(folder)
    if not folder.is_dir():
        raise PolicyError(f"{folder}: no such policy folder")
    manifest = read_manifest(folder)
    module = _jit_load(_check_file(manifest, MODULE_FILE))
    policy = LoadedPolicy(folder, manifest, module)
    _check_golden(policy)
    for _ in range(GOLDEN_WARMUP_CALLS):  # TorchScript optimises a module over its first calls:
        _check_golden(policy)  # do it now, not during the first decisions of a flight
    return policy


class LearnedPlanner:
    """``Planner`` over an exported policy (module docstring).

    The recurrent state is carried from one ``choose`` to the next and reset by ``reset``: call
    ``reset`` at the start of every search. By default the planner flies the argmax of the
    masked policy; with ``sample=True`` it draws from it with a generator seeded by
    ``reset(seed)`` (reproducible for a given seed; breaks the limit cycles an under-trained
    argmax policy can fall into). Compatibility with the lattice and map is checked
    on the first decision (and whenever the lattice or grid changes; ``check_compatible`` does it
    before flight); a mismatch raises PolicyError before any action is returned.
    """

    def __init__(self, policy: LoadedPolicy, name: str = "learned", sample: bool = False) -> None:
        self.policy, self.name, self.sample = policy, name, bool(sample)
        if self.sample and not hasattr(policy.module, "policy"):
            raise PolicyError(f"{policy.folder}: this export cannot sample (no 'policy' method): "
                              "re-export it")
        self._generator: torch.Generator | None = torch.Generator() if self.sample else None
        self.scale: float | None = None
        self._checked: tuple[Lattice, GridSpec] | None = None
        self._state = policy.initial_state()

    def reset(self, seed: int | None = None) -> None:
        """Start a new search: zero the recurrent state; with sampling, seed its generator (None:
        fresh entropy)."""
        self._state = self.policy.initial_state()
        if self._generator is not None:
            if seed is None:
                self._generator.seed()
            else:
                self._generator.manual_seed(int(seed))

    def check_compatible(self, lattice: Lattice, grid: GridSpec) -> float:
        """Pre-flight check (PolicyError naming the mismatch); returns the lattice's scale."""
        self.scale = self.policy.check_compatible(lattice, grid)
        self._checked = (lattice, grid)
        return self.scale

    def choose(self, ctx: PlanningContext) -> int:
        if self._checked is None or self._checked[0] is not ctx.table.lattice or self._checked[1] != ctx.grid:
            self.check_compatible(ctx.table.lattice, ctx.grid)
        ctx.valid_actions()  # raises NoValidActionError when the search is over
        obs = observation_from_context(ctx, self.policy.observation_config)
        action, self._state = self.policy.act(obs, self._state, self._generator)
        if not (0 <= action < len(ctx.valid) and ctx.valid[action]):
            raise NoValidActionError(f"policy {self.policy.folder} returned action {action}, not valid at "
                                     f"vertex {ctx.vertex}")
        return action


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


def learned_planner(params: typing.Mapping[str, Any] | None = None, *, default_policy: str | None = None,
                    name: str = "learned") -> LearnedPlanner:
    """Registry factory: params ``{policy: PATH_OR_SHIPPED_NAME, sample: false}`` (unknown keys are
    errors; ``sample``: draw from the policy with the seed of ``reset`` instead of the argmax)."""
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
    return LearnedPlanner(load_policy(resolve_policy_path(ref)), name=name, sample=sample)


def ours_lstm(params: typing.Mapping[str, Any] | None = None) -> LearnedPlanner:
    """The shipped recurrent policy (policies/ours-lstm), the benchmark's Ours-LSTM row."""
    return learned_planner(params, default_policy="ours-lstm", name="ours-lstm")


def ours_nolstm(params: typing.Mapping[str, Any] | None = None) -> LearnedPlanner:
    """The shipped feed-forward policy (policies/ours-nolstm), the benchmark's Ours-noLSTM row."""
    return learned_planner(params, default_policy="ours-nolstm", name="ours-nolstm")
