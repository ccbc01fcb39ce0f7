"""The learned planner in flight: an exported policy loaded with ``torch.jit.load`` only.

A policy folder (written by ``companion export``; never imports ``policies/`` to be read; its
torch-free checks live in ``companion.planners.policy_files``)::

    manifest.json   what the policy is and what it needs (below)
    policy.pt       the TorchScript module: argmax over the masked logits, deterministic
    golden.pt       one recorded observation, mask, state and the action / state it must give

The module's signature: feed-forward ``forward(obs: Dict[str, Tensor], mask) -> action`` and
recurrent ``forward(obs, mask, state) -> (action, state')``, batched (B, ...): ``obs`` holds
``maps``, ``position``, ``previous_action``, ``vertex`` as ``companion.core.observation`` builds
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

import typing
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from companion.core.frames import GridSpec
from companion.core.observation import observation_from_context
from companion.planners.base import NoValidActionError, PlanningContext
from companion.planners.policy_files import (
    CELLS_PER_TILE_RTOL,
    DURATION_TOL_S,
    GOLDEN_FILE,
    MANIFEST_FILE,
    MODULE_FILE,
    POLICY_FORMAT,
    POLICY_VERSION,
    SHIPPED_POLICIES,
    VARIANTS,
    VERTEX_STATE_TOL,
    PolicyError,
    PolicyManifest,
    check_file,
    check_lattice,
    check_manifest_fits,
    lattice_signature,
    parse_learned_params,
    read_manifest,
    resolve_policy_path,
    sha256_file,
)
from primitives.lattice import Lattice

__all__ = [
    "CELLS_PER_TILE_RTOL", "DURATION_TOL_S", "GOLDEN_FILE", "MANIFEST_FILE", "MODULE_FILE", "POLICY_FORMAT",
    "POLICY_VERSION", "SHIPPED_POLICIES", "VARIANTS", "VERTEX_STATE_TOL", "LearnedPlanner", "LoadedPolicy",
    "PolicyError", "PolicyManifest", "check_lattice", "lattice_signature", "learned_planner", "load_policy",
    "ours_lstm", "ours_nolstm", "read_manifest", "resolve_policy_path", "sha256_file",
]

GOLDEN_STATE_ATOL = 1e-4
GOLDEN_WARMUP_CALLS = 2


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
        return check_manifest_fits(self.manifest, lattice, grid)


def _check_golden(policy: LoadedPolicy) -> None:
    path = check_file(policy.manifest, GOLDEN_FILE)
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
    module = _jit_load(check_file(manifest, MODULE_FILE))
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


def learned_planner(params: typing.Mapping[str, Any] | None = None, *, default_policy: str | None = None,
                    name: str = "learned") -> LearnedPlanner:
    """Registry factory: params ``{policy: PATH_OR_SHIPPED_NAME, sample: false}`` (unknown keys are
    errors; ``sample``: draw from the policy with the seed of ``reset`` instead of the argmax)."""
    parsed = parse_learned_params(params, default_policy)
    return LearnedPlanner(load_policy(resolve_policy_path(parsed.policy)), name=name, sample=parsed.sample)


def ours_lstm(params: typing.Mapping[str, Any] | None = None) -> LearnedPlanner:
    """The shipped recurrent policy (policies/ours-lstm), the benchmark's Ours-LSTM row."""
    return learned_planner(params, default_policy="ours-lstm", name="ours-lstm")


def ours_nolstm(params: typing.Mapping[str, Any] | None = None) -> LearnedPlanner:
    """The shipped feed-forward policy (policies/ours-nolstm), the benchmark's Ours-noLSTM row."""
    return learned_planner(params, default_policy="ours-nolstm", name="ours-nolstm")
