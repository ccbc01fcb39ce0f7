"""Training checkpoints: network, optimizer state, counters and the run's config in one file.

A checkpoint is a ``torch.save`` of plain data (tensors, lists, numbers, strings), read back with
``torch.load(weights_only=True)``, so loading one never runs pickled code::

    {"format": CHECKPOINT_FORMAT, "version": 1, "torch_version": "2.13.0+cpu",
     "config": TrainConfig.to_dict(), "model": state_dict, "adam": AdamState.state_dict(),
     "counters": {"env_steps", "updates", "episodes", "wall_time_s", "starts"},
     "provenance": {"git_commit", "machine_cores"}}

``provenance`` (where the start that wrote it ran) came later: a checkpoint without it reads as
``Provenance()``, every field ``"unknown"``.

Files are ``RUN_DIR/checkpoints/ckpt_UPDATES.pt`` (the newest ``keep_checkpoints`` are kept) and
``RUN_DIR/checkpoints/latest.pt``, each written to a temporary file and renamed, so a crash
mid-write never leaves a truncated checkpoint behind. Resuming restores the network, Adam's
moments and step count, and the counters, so the LR schedule (a function of the environment-step
counter) continues where it stopped; environments start fresh episodes (their in-flight
episodes are not saved), with seeds derived from the counters so that they do not replay the
worlds of the first start.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from companion.atomic_write import atomic_open
from companion.core.observation import ObservationLayout, observation_layout
from companion.core.sensor import SensorModel
from companion.planners.learned import PolicyError, load_policy
from policies.env_config import EnvConfig
from policies.networks import PolicyNet
from policies.train.config import TrainConfig
from policies.train.shared_adam import AdamState
from policies.train.widen import cell_gates, embed, fits_inside
from primitives.lattice import Lattice

CHECKPOINT_FORMAT = "uav-active-search/a3c-checkpoint"
CHECKPOINT_VERSION = 1


@dataclass
class Counters:
    """Progress of a run, kept across resumes.

    Attributes:
        env_steps: environment steps of all workers; updates: global network updates;
        episodes: finished training episodes; wall_time_s: training time of all starts (s);
        starts: how many times the run was started (1 + resumes).
    """

    env_steps: int = 0
    updates: int = 0
    episodes: int = 0
    wall_time_s: float = 0.0
    starts: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


UNKNOWN = "unknown"  # a provenance field nobody recorded


@dataclass(frozen=True)
class Provenance:
    """Where a run's start ran: ``git_commit`` of the training code (``+dirty`` when tracked files
    differed from it) and ``machine_cores`` (``os.cpu_count()``); ``"unknown"`` where not recorded."""

    git_commit: str = UNKNOWN
    machine_cores: int | str = UNKNOWN

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str) -> Provenance:
        """From a checkpoint's mapping (missing keys: unknown); ValueError naming a bad value."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: provenance must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - {"git_commit", "machine_cores"})
        if unknown:
            raise ValueError(f"{where}: unknown provenance keys {unknown}")
        commit, cores = data.get("git_commit", UNKNOWN), data.get("machine_cores", UNKNOWN)
        if not isinstance(commit, str) or not commit:
            raise ValueError(f"{where}: provenance git_commit must be a non-empty string, got {commit!r}")
        if cores != UNKNOWN and (isinstance(cores, bool) or not isinstance(cores, int) or cores < 1):
            raise ValueError(f"{where}: provenance machine_cores must be an integer >= 1 or "
                             f"{UNKNOWN!r}, got {cores!r}")
        return cls(commit, cores)


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint (module docstring); ``config`` is the run's TrainConfig."""

    path: Path
    config: TrainConfig
    model: dict[str, torch.Tensor]
    adam: dict[str, Any]
    counters: Counters
    torch_version: str
    provenance: Provenance = Provenance()


def layout_for(config: TrainConfig) -> ObservationLayout:
    """The observation layout of the run's environment (its lattice's action and vertex counts)."""
    lattice = Lattice.load(config.env.lattice_path())
    return observation_layout(config.env.observation, lattice.max_edges_per_vertex, lattice.n_vertices)


def build_model(config: TrainConfig) -> PolicyNet:
    """A freshly initialised network for the run (seeded by the caller); the edge head's action
    features come from the run's lattice, sensor footprint and cell size."""
    env = config.env
    table = env.edge_table() if config.network.action_head == "edge" else None
    radius = SensorModel(env.sensor).radius_cells(env.search.altitude_m, env.world.cell_m)
    return PolicyNet.for_layout(config.network, layout_for(config), table, radius, env.world.cell_m)


def checkpoint_dir(run_dir: Path | str) -> Path:
    return Path(run_dir) / "checkpoints"


def save_checkpoint(run_dir: Path | str, config: TrainConfig, model: PolicyNet, adam: AdamState,
                    counters: Counters, keep: int, provenance: Provenance | None = None) -> Path:
    """Write ``ckpt_UPDATES.pt`` and ``latest.pt`` atomically, prune old ones; returns the path."""
    folder = checkpoint_dir(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    weights = {k: v.detach().clone() for k, v in model.state_dict().items()}
    data = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
            "torch_version": str(torch.__version__), "config": config.to_dict(), "model": weights,
            "adam": adam.state_dict(), "counters": counters.to_dict(),
            "provenance": (provenance or Provenance()).to_dict()}
    path = folder / f"ckpt_{counters.updates:09d}.pt"
    for target in (path, folder / "latest.pt"):
        with atomic_open(target, "wb") as fh:
            torch.save(data, fh)
    for old in sorted(folder.glob("ckpt_*.pt"))[:-keep]:
        old.unlink()
    return path


def latest_checkpoint(run_dir: Path | str) -> Path | None:
    path = checkpoint_dir(run_dir) / "latest.pt"
    return path if path.is_file() else None


def load_checkpoint(path: Path | str) -> Checkpoint:
    """Read a checkpoint; ValueError naming the path and the problem if it is not a valid one."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt file
        raise ValueError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: not an A3C checkpoint (format {found!r}, expected {CHECKPOINT_FORMAT!r})")
    if data.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: checkpoint version {data.get('version')!r} is not {CHECKPOINT_VERSION}")
    missing = [k for k in ("config", "model", "adam", "counters", "torch_version") if k not in data]
    if missing:
        raise ValueError(f"{path}: checkpoint lacks {missing}")
    try:
        config = TrainConfig.from_dict(data["config"], where=f"{path}: config")
        counters = Counters(**data["counters"])
        provenance = Provenance.from_dict(data.get("provenance", {}), f"{path}")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: bad checkpoint contents: {exc}") from None
    return Checkpoint(path, config, data["model"], data["adam"], counters, str(data["torch_version"]),
                      provenance)


def model_from_checkpoint(ckpt: Checkpoint) -> PolicyNet:
    """The checkpoint's network with its weights (ValueError if they do not fit its config)."""
    model = build_model(ckpt.config)
    try:
        model.load_state_dict(ckpt.model)
    except RuntimeError as exc:
        raise ValueError(f"{ckpt.path}: weights do not match the network config: {exc}") from None
    return model


def init_from_checkpoint(model: PolicyNet, config: TrainConfig,
                         path: Path | str) -> tuple[list[str], list[str]]:
    """Copy into ``model`` every tensor of the checkpoint at ``path`` whose name and shape match
    (``TrainConfig.init_weights``); returns (copied, kept fresh) tensor names. ``path`` may also
    be an exported policy folder (``companion export``: the weights of its network, the
    environment of its manifest), so that a shipped policy can be fine-tuned without the run it
    came from. ValueError naming the problem, with ``model`` untouched, when the source is
    unreadable, was trained on another environment (the reward may differ: it changes no input
    or output of the network), has a same-named tensor of another shape, or shares no tensor.
    One input may be added: a source without the observation's ``budget`` entry can start a
    network with it (its budget path starts at zero, ``policies.networks``). With
    ``config.init_widen`` a narrower source's tensors are embedded (``policies.train.widen``)."""
    where, env, weights = _init_source(Path(path))
    new = config.env.to_dict()
    new.pop("reward"), env.pop("reward", None)
    if "budget_scale_j" not in env.get("observation", {}):
        new.get("observation", {}).pop("budget_scale_j", None)
    keys = differing_keys(new, env)
    if keys:
        raise ValueError(f"init_weights {where}: trained on another environment (env keys {keys} differ)")
    own = model.state_dict()
    widen = config.init_widen
    clash = [f"{k} {tuple(v.shape)} vs {tuple(own[k].shape)}" for k, v in weights.items()
             if k in own and tuple(v.shape) != tuple(own[k].shape)
             and not (widen and fits_inside(tuple(v.shape), tuple(own[k].shape)))]
    if clash:
        hint = "larger than this network's" if widen else "init_widen: true embeds a narrower network"
        raise ValueError(f"init_weights {where}: tensors of other shapes than this network's: {clash} "
                         f"({hint})")
    copied = [k for k in own if k in weights]
    if not copied:
        raise ValueError(f"init_weights {where}: shares no tensor with this network")
    gates = cell_gates(own)
    model.load_state_dict({**own, **{k: weights[k] if weights[k].shape == own[k].shape
                                     else embed(k, weights[k], own[k], gates) for k in copied}})
    return copied, [k for k in own if k not in weights]


EXPORTED_NET_PREFIX = "net."  # policies.export wraps the trained network as the module's ``net``


def _init_source(path: Path) -> tuple[Path, dict[str, Any], dict[str, torch.Tensor]]:
    """(where, environment config mapping, network weights) of a checkpoint or a policy folder."""
    if path.is_dir():
        try:
            policy = load_policy(path, threads=None)  # every check of the flight loader
            env = EnvConfig.from_dict(policy.manifest.data["env"], where=f"{path}: manifest env").to_dict()
        except (PolicyError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"init_weights: {path} is not a loadable policy folder ({exc})") from None
        weights = {k[len(EXPORTED_NET_PREFIX):]: v.detach().clone()
                   for k, v in policy.module.state_dict().items() if k.startswith(EXPORTED_NET_PREFIX)}
        return path, env, weights
    try:
        ckpt = load_checkpoint(path)
    except ValueError as exc:
        raise ValueError(f"init_weights: {exc} (the run this one starts from must have finished "
                         "first)") from None
    return ckpt.path, ckpt.config.env.to_dict(), ckpt.model


def check_resumable(config: TrainConfig, saved: TrainConfig, where: Path) -> None:
    """ValueError naming the first section that differs in a way a resumed run cannot absorb
    (the environment, the network); budgets, loss and optimizer settings may change."""
    for name in ("env", "network"):
        keys = differing_keys(getattr(config, name).to_dict(), getattr(saved, name).to_dict())
        if keys:
            raise ValueError(f"cannot resume from {where}: the config's {name} section differs from the "
                             f"checkpoint's (keys {keys}); start a new run_dir instead")


def differing_keys(new: dict[str, Any], old: dict[str, Any]) -> list[str]:
    """Sorted keys whose values differ between two config mappings (present in only one counts)."""
    return sorted(k for k in set(new) | set(old) if new.get(k) != old.get(k))
