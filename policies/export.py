"""Export a training checkpoint as a flyable policy folder: ``companion export CHECKPOINT -o DIR``.

Writes (read back by ``companion.planners.learned.load_policy``, which documents the checks):

* ``policy.pt``: ``torch.jit.script`` of a thin deterministic module around the trained
  network: the argmax over the logits with invalid actions masked (-1 where a row has none).
  Feed-forward: ``forward(obs, mask) -> action``; recurrent: ``forward(obs, mask, state) ->
  (action, state')``; ``obs`` is a ``Dict[str, Tensor]`` of the network inputs (B, ...).
  A second method, ``policy(obs, mask, state) -> (log_probs, state')``, gives the masked
  distribution, so that the flight planner can also sample from it with a seeded generator
  (``LearnedPlanner(sample=True)``): still reproducible, and it breaks the limit cycles an
  under-trained argmax policy can fall into (the same observation, the same action, forever).
* ``golden.pt``: one observation from a seeded episode (a few decisions in, so a recurrent
  state is non-zero), its mask, state, and the action and next state the module gave; chosen
  where the best action leads the second by a margin, so a faithful load reproduces it exactly.
* ``manifest.json``: format and version, variant and state size, the observation layout
  (``companion.core.observation.observation_layout``), n_actions / n_vertices, the lattice
  signature (identity, graph hash, states in tile units, durations: how scaled twins are
  recognised), the cell size trained on, the torch version, the SHA-256 of both files, the
  golden action, how it was trained (``training``: run, trainer (a3c / ppo), the resolved
  training config, the training code's git commit, env steps, updates, episodes, wall time in
  seconds and the machine's cores, from the checkpoint; ``companion.planners.policy_files.
  TrainingRecord`` reads them back, "unknown" where an older checkpoint did not record them)
  and the environment config.

The export loads the folder back through the flight loader before returning, so a folder that
``export_policy`` wrote is one the companion accepts.
"""

from __future__ import annotations

import datetime
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from companion.planners.learned import (
    GOLDEN_FILE,
    MANIFEST_FILE,
    MODULE_FILE,
    POLICY_FORMAT,
    POLICY_VERSION,
    lattice_signature,
    load_policy,
    sha256_file,
)
from companion.worlds import load_world
from policies.env import SearchEnv
from policies.losses import MASKED_LOGIT
from policies.networks import PolicyNet, obs_to_tensors
from policies.train.checkpoint import Checkpoint, layout_for, load_checkpoint, model_from_checkpoint
from policies.train.config import TrainConfig
from primitives.lattice import Lattice

GOLDEN_MIN_MARGIN = 1e-3  # logit lead of the golden action over the runner-up
GOLDEN_FIRST_STEP = 4


def _greedy(logits: Tensor, mask: Tensor) -> Tensor:
    valid = mask > 0.5
    action = logits.masked_fill(~valid, -1.0e9).argmax(dim=1)  # -1e9 = policies.losses.MASKED_LOGIT
    return torch.where(valid.any(dim=1), action, torch.full_like(action, -1))


def _log_probs(logits: Tensor, mask: Tensor) -> Tensor:
    return torch.log_softmax(logits.masked_fill(mask <= 0.5, -1.0e9), dim=1)


class DeployedFF(nn.Module):
    """The feed-forward policy as flown: (obs, mask) -> action (B,) int64."""

    def __init__(self, net: PolicyNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, obs: dict[str, Tensor], mask: Tensor) -> Tensor:
        state = torch.zeros(mask.shape[0], 0)
        out = self.net(obs["maps"], obs["position"], obs["previous_action"], obs["vertex"], state,
                       obs.get("budget"))
        return _greedy(out[0], mask)

    @torch.jit.export
    def policy(self, obs: dict[str, Tensor], mask: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """Masked log-probabilities (B, A) and the (empty) state, for seeded sampling in flight."""
        out = self.net(obs["maps"], obs["position"], obs["previous_action"], obs["vertex"], state,
                       obs.get("budget"))
        return _log_probs(out[0], mask), state


class DeployedRecurrent(nn.Module):
    """The recurrent policy as flown: (obs, mask, state) -> (action (B,) int64, state')."""

    def __init__(self, net: PolicyNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, obs: dict[str, Tensor], mask: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        out = self.net(obs["maps"], obs["position"], obs["previous_action"], obs["vertex"], state,
                       obs.get("budget"))
        return _greedy(out[0], mask), out[3]

    @torch.jit.export
    def policy(self, obs: dict[str, Tensor], mask: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """Masked log-probabilities (B, A) and the next state, for seeded sampling in flight."""
        out = self.net(obs["maps"], obs["position"], obs["previous_action"], obs["vertex"], state,
                       obs.get("budget"))
        return _log_probs(out[0], mask), out[3]


def script_policy(net: PolicyNet) -> torch.jit.ScriptModule:
    """The TorchScript module of a trained network (eval mode)."""
    net = net.eval()
    deployed = DeployedRecurrent(net) if net.config.recurrent else DeployedFF(net)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch 2.13 deprecates torch.jit; it works
        return torch.jit.script(deployed)


def _margin(net: PolicyNet, x: dict[str, Tensor], state: Tensor) -> float:
    logits = net.forward_obs(x, state).logits[0].masked_fill(x["action_mask"][0] < 0.5, MASKED_LOGIT)
    if int((x["action_mask"][0] > 0.5).sum()) < 2:
        return float("inf")
    top = torch.topk(logits, 2).values
    return float(top[0] - top[1])


@torch.no_grad()
def golden_record(net: PolicyNet, config: TrainConfig, seed: int, max_steps: int = 40) -> dict[str, Any]:
    """Play the deterministic policy in a seeded episode; record the first observation at or after
    GOLDEN_FIRST_STEP where its choice leads by GOLDEN_MIN_MARGIN (module docstring)."""
    net = net.eval()
    env = SearchEnv(config.env)
    obs, _ = env.reset(seed=seed)
    state = net.initial_state(1)
    for step in range(max_steps):
        x = obs_to_tensors({k: v[None] for k, v in obs.items()})
        out = net.forward_obs(x, state)
        action = _greedy(out.logits, x["action_mask"])
        if step >= GOLDEN_FIRST_STEP and _margin(net, x, state) >= GOLDEN_MIN_MARGIN:
            inputs = {k: v.clone() for k, v in x.items() if k != "action_mask"}
            return {"obs": inputs, "mask": x["action_mask"].clone(), "state": state.clone(),
                    "action": action.clone(), "next_state": out.state.clone(), "seed": seed, "step": step}
        obs, _, terminated, truncated, _ = env.step(int(action[0]))
        state = out.state
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + step + 1)
            state = net.initial_state(1)
    raise ValueError(f"no decision with a logit margin >= {GOLDEN_MIN_MARGIN} in {max_steps} steps of "
                     f"the seed-{seed} episode: the policy is (near) uniform; train it first or pick "
                     "another seed")


def training_cell_m(config: TrainConfig) -> float:
    """Cell size (m) of the worlds the run trained on."""
    if config.env.world_files:
        return float(load_world(config.env.world_files[0]).grid.cell_m)
    return float(config.env.world.grid.cell_m)


def build_manifest(ckpt: Checkpoint, net: PolicyNet, golden: dict[str, Any],
                   files: dict[str, str]) -> dict[str, Any]:
    """The manifest.json contents (module docstring)."""
    config = ckpt.config
    lattice = Lattice.load(config.env.lattice_path())
    layout = layout_for(config)
    c = ckpt.counters
    return {
        "format": POLICY_FORMAT, "version": POLICY_VERSION,
        "variant": "recurrent" if net.config.recurrent else "ff", "core": net.config.core,
        "state_size": net.state_size, "n_actions": layout.n_actions, "n_vertices": layout.n_vertices,
        "signature": ("forward(obs: Dict[str, Tensor], mask: Tensor, state: Tensor) -> (action, state)"
                      if net.config.recurrent else "forward(obs: Dict[str, Tensor], mask: Tensor) -> action"),
        "methods": ["forward", "policy"],
        "observation_layout": layout.to_dict(), "lattice": lattice_signature(lattice),
        "cell_m": training_cell_m(config), "torch_version": str(torch.__version__),
        "exported_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "files": files,
        "golden": {"action": int(golden["action"][0]), "seed": golden["seed"], "step": golden["step"]},
        "training": {"run": config.name, "trainer": config.algo, "checkpoint": str(ckpt.path),
                     "seed": config.seed, "env_steps": c.env_steps, "updates": c.updates,
                     "episodes": c.episodes, "wall_time_s": round(c.wall_time_s, 1),
                     "git_commit": ckpt.provenance.git_commit, "machine_cores": ckpt.provenance.machine_cores,
                     "network": net.config.to_dict(), "config": config.to_dict()},
        "env": config.env.to_dict(),
    }


def export_policy(checkpoint: Path | str, out_dir: Path | str, golden_seed: int = 0,
                  overwrite: bool = False) -> dict[str, Any]:
    """Write the policy folder (module docstring) and return its manifest.

    Raises ValueError naming the problem (nothing written) for a bad checkpoint or an out_dir
    that already holds a policy (unless ``overwrite``).
    """
    ckpt = load_checkpoint(checkpoint)
    out = Path(out_dir)
    if (out / MANIFEST_FILE).exists() and not overwrite:
        raise ValueError(f"{out} already holds an exported policy; pass overwrite (--force) to replace it")
    net = model_from_checkpoint(ckpt).eval()
    scripted = script_policy(net)
    golden = golden_record(net, ckpt.config, golden_seed)
    out.mkdir(parents=True, exist_ok=True)
    for name in (MANIFEST_FILE, MODULE_FILE, GOLDEN_FILE):
        (out / name).unlink(missing_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        scripted.save(str(out / MODULE_FILE))
    torch.save({k: golden[k] for k in ("obs", "mask", "state", "action", "next_state")}, out / GOLDEN_FILE)
    files = {name: sha256_file(out / name) for name in (MODULE_FILE, GOLDEN_FILE)}
    manifest = build_manifest(ckpt, net, golden, files)
    (out / MANIFEST_FILE).write_text(json.dumps(manifest, indent=1, default=_json_default) + "\n")
    load_policy(out)  # the flight loader's checks, golden included
    return manifest


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
