"""The training run's settings: ``companion train policies/configs/train_lstm.yaml``.

A training YAML has top-level scalars and five sections, each loaded into its typed config
(unknown keys are errors naming the section and the key)::

    name: train_lstm
    seed: 0                     # seeds the network's initialisation, every worker's worlds and samples
    run_dir: runs/train_lstm    # TensorBoard logs, checkpoints, episodes.csv (relative: to the cwd)
    workers: 2                  # asynchronous workers (processes, or Ray actors)
    envs_per_worker: 16         # environments each worker steps at once (one BatchedSearchEnv)
    rollout_steps: 32           # decisions per environment per update
    total_env_steps: 3600000    # stop after this many environment steps (all workers together)
    max_episodes: null          # optional: stop after this many finished episodes
    checkpoint_every_updates: 500
    keep_checkpoints: 3
    log_every_s: 10.0           # TensorBoard scalars of the losses are averaged over this period
    a3c_validation_every_updates: 0  # A3C: validate the greedy network every this many updates (0: never)
    ray_address: null           # null: torch.multiprocessing; "local", "auto" or an address: Ray actors
    init_weights: null          # optional: a checkpoint (or exported policy folder) starting a new run
    init_widen: false           # true: init_weights may be a narrower network (policies.train.widen)
    env: {...}                  # policies.env_config.EnvConfig, inline, or a path to an env YAML
    network: {...}              # policies.networks.NetworkConfig
    loss: {...}                 # policies.losses.LossConfig
    optim: {...}                # OptimConfig below
    algo: a3c                   # a3c (the paper's, policies.train.a3c) or ppo (policies.train.ppo)
    ppo: {...}                  # PPOConfig below (used with algo: ppo; workers is then ignored)

``a3c_validation_every_updates`` (A3C only; the PPO trainer validates every
``ppo.validation_every_updates``): the driver validates the greedy global network on
``ppo.validation_worlds`` worlds from ``ppo.validation_seed`` (``policies.train.validation``)
every this many global updates and at the end, into ``RUN_DIR/validation.csv``, the training
curve ``companion train`` draws; 0 (the default) never, as before.

Relative paths inside ``env`` (and an ``env`` path itself) are resolved against the YAML file's
folder; ``run_dir`` and ``init_weights`` against the working directory, so runs land where the
command is run.

``init_weights`` warm-starts a new run (not a resumed one, which restores its own checkpoint):
every tensor of the network whose name and shape match one in that checkpoint is copied, the
others keep their fresh initialisation; the optimizer, the counters and the LR schedule start
from zero. Its environment section must equal this run's, but for the reward (which changes no
input or output of the network). Made for a recurrent ``ff_gru`` network started from a trained
feed-forward one (``policies.networks``), or a policy fine-tuned on another reward. It may also
name an exported policy folder (``companion export``, e.g. ``policies/ours-lstm``): its network's
weights and its manifest's environment stand in for a checkpoint's, so a shipped policy can be
fine-tuned without the run it came from. With ``init_widen: true`` the source may also be a
narrower network (a smaller ``core_size`` or ``action_hidden``, the rest alike): each of its
tensors is embedded in this network's so that the wider network starts out computing exactly
the source's outputs (``policies.train.widen``).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.configs import config_from_dict, load_yaml_mapping
from policies.env_config import EnvConfig
from policies.losses import LossConfig
from policies.networks import NetworkConfig
from policies.train.schedule import SCHEDULES

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


@dataclass(frozen=True)
class OptimConfig:
    """Adam and the learning-rate schedule (``policies.train.schedule``).

    Attributes:
        lr: the peak learning rate.
        lr_final: the rate at the end of the run (0 < lr_final <= lr).
        schedule: "linear", "cosine" or "constant" decay from lr to lr_final.
        warmup_env_steps: environment steps of linear warm-up from lr_final to lr.
        betas: Adam's (beta1, beta2) (the reference: (0.9, 0.99)).
        eps: Adam's epsilon.
        grad_clip_norm: each worker's gradient is clipped to this global L2 norm (the reference: 50).
    """

    lr: float = 2e-4
    lr_final: float = 2e-5
    schedule: str = "linear"
    warmup_env_steps: int = 0
    betas: tuple[float, float] = (0.9, 0.99)
    eps: float = 1e-8
    grad_clip_norm: float = 50.0

    def __post_init__(self) -> None:
        betas = self.betas
        if not (isinstance(betas, list | tuple) and len(betas) == 2
                and all(isinstance(b, int | float) and 0.0 <= b < 1.0 for b in betas)):
            raise ValueError(f"OptimConfig.betas must be two numbers in [0, 1), got {betas!r}")
        object.__setattr__(self, "betas", (float(betas[0]), float(betas[1])))
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"OptimConfig.lr must be > 0, got {self.lr!r}")
        if not (math.isfinite(self.lr_final) and 0 < self.lr_final <= self.lr):
            raise ValueError(f"OptimConfig.lr_final must be in (0, lr = {self.lr}], got {self.lr_final!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"OptimConfig.schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.warmup_env_steps < 0:
            raise ValueError(f"OptimConfig.warmup_env_steps must be >= 0, got {self.warmup_env_steps!r}")
        for name in ("eps", "grad_clip_norm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"OptimConfig.{name} must be > 0, got {v!r}")

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "") -> OptimConfig:
        return config_from_dict(cls, data, where)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d


ALGOS = ("a3c", "ppo")


@dataclass(frozen=True)
class PPOConfig:
    """The synchronous batched PPO trainer (``policies.train.ppo``).

    Attributes:
        num_envs: N, worlds stepped at once in one BatchedSearchEnv (one forward pass per step).
        epochs: passes over each rollout; minibatches: minibatches of rows per pass.
        clip_eps: the surrogate's ratio clip.
        validation_every_updates: validate the greedy policy every this many updates.
        validation_worlds: validation worlds (seeds validation_seed, validation_seed + 1, ...).
        validation_seed: first validation seed (default far from the benchmark's seeds 0..).
        scenario_every_updates: with env.scenario enabled, draw a new scenario this often.
        world_pool_size: > 0: without scenarios or world files, training plays a pool of this
            many pre-generated worlds (companion.worlds.world.WorldPool); 0: a new world per episode.
    """

    num_envs: int = 64
    epochs: int = 4
    minibatches: int = 4
    clip_eps: float = 0.2
    validation_every_updates: int = 20
    validation_worlds: int = 32
    validation_seed: int = 900_000
    scenario_every_updates: int = 4
    world_pool_size: int = 0

    def __post_init__(self) -> None:
        for name, low in (("num_envs", 1), ("epochs", 1), ("minibatches", 1), ("validation_every_updates", 1),
                          ("validation_worlds", 1), ("validation_seed", 0), ("scenario_every_updates", 1),
                          ("world_pool_size", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"PPOConfig.{name} must be an integer >= {low}, got {v!r}")
        if self.minibatches > self.num_envs:
            raise ValueError(f"PPOConfig.minibatches ({self.minibatches}) must not exceed num_envs "
                             f"({self.num_envs}): a minibatch is a set of rows")
        c = self.clip_eps
        if isinstance(c, bool) or not isinstance(c, int | float) or not (math.isfinite(c) and 0 < c < 1):
            raise ValueError(f"PPOConfig.clip_eps must be in (0, 1), got {c!r}")

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "") -> PPOConfig:
        return config_from_dict(cls, data, where)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TrainConfig:
    """One training run (module docstring for every field)."""

    name: str = "train"
    seed: int = 0
    run_dir: str = "runs/train"
    workers: int = 2
    envs_per_worker: int = 16
    rollout_steps: int = 32
    total_env_steps: int = 3_600_000
    max_episodes: int | None = None
    checkpoint_every_updates: int = 500
    keep_checkpoints: int = 3
    log_every_s: float = 10.0
    a3c_validation_every_updates: int = 0
    ray_address: str | None = None
    init_weights: str | None = None
    init_widen: bool = False
    env: EnvConfig = field(default_factory=EnvConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    algo: str = "a3c"
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"TrainConfig.algo must be one of {ALGOS}, got {self.algo!r}")
        if self.algo != "ppo" and isinstance(self.env, EnvConfig) and self.env.scenario.enabled:
            raise ValueError("env.scenario.enabled: only the PPO trainer (algo: ppo) draws scenarios; "
                             "the A3C workers would train on the fixed environment")
        if self.algo == "ppo" and self.ray_address is not None:
            raise ValueError("TrainConfig.ray_address: the PPO trainer runs in one process "
                             "(no Ray workers yet)")
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"TrainConfig.name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.run_dir, str) or not self.run_dir:
            raise ValueError(f"TrainConfig.run_dir must be a path, got {self.run_dir!r}")
        for name, low in (("seed", 0), ("workers", 1), ("envs_per_worker", 1), ("rollout_steps", 1),
                          ("total_env_steps", 1), ("checkpoint_every_updates", 1), ("keep_checkpoints", 1),
                          ("a3c_validation_every_updates", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"TrainConfig.{name} must be an integer >= {low}, got {v!r}")
        m = self.max_episodes
        if m is not None and (isinstance(m, bool) or not isinstance(m, int) or m < 1):
            raise ValueError(f"TrainConfig.max_episodes must be null or an integer >= 1, got {m!r}")
        if not (isinstance(self.log_every_s, int | float) and self.log_every_s > 0):
            raise ValueError(f"TrainConfig.log_every_s must be > 0 seconds, got {self.log_every_s!r}")
        if self.ray_address is not None and (not isinstance(self.ray_address, str) or not self.ray_address):
            raise ValueError(f"TrainConfig.ray_address must be null or an address, got {self.ray_address!r}")
        init = self.init_weights
        if init is not None and (not isinstance(init, str) or not init):
            raise ValueError("TrainConfig.init_weights must be null or a checkpoint or policy folder path, "
                             f"got {init!r}")
        if not isinstance(self.init_widen, bool):
            raise ValueError(f"TrainConfig.init_widen must be true or false, got {self.init_widen!r}")
        if self.init_widen and init is None:
            raise ValueError("TrainConfig.init_widen needs init_weights (the narrower network to widen)")
        if self.optim.warmup_env_steps >= self.total_env_steps:
            raise ValueError(f"optim.warmup_env_steps ({self.optim.warmup_env_steps}) must be below "
                             f"total_env_steps ({self.total_env_steps})")
        for name, kind in _SECTIONS.items():
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"TrainConfig.{name} must be a {kind.__name__}, "
                                 f"got {type(getattr(self, name)).__name__}")

    @property
    def env_steps_per_update(self) -> int:
        if self.algo == "ppo":
            return self.ppo.num_envs * self.rollout_steps
        return self.envs_per_worker * self.rollout_steps

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "",
                  base_dir: Path | None = None) -> TrainConfig:
        """From a parsed YAML mapping; ``env`` paths are resolved against base_dir."""
        prefix = f"{where}: " if where else ""
        if not isinstance(data, typing.Mapping):
            raise ValueError(f"{prefix}TrainConfig config must be a mapping, got {type(data).__name__}")
        values = dict(data)
        if "env" in values:
            values["env"] = _env_section(values["env"], f"{prefix}env", base_dir)
        for name in ("network", "loss", "optim", "ppo"):
            if name in values:
                section = values[name]
                if section is None:
                    raise ValueError(f"{prefix}TrainConfig.{name} must be a mapping, got null")
                values[name] = _SECTIONS[name].from_dict(section, f"{prefix}{name}")  # type: ignore[attr-defined]
        return config_from_dict(cls, values, where)

    @classmethod
    def from_yaml(cls, path: Path | str) -> TrainConfig:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"no training config at {path}")
        return cls.from_dict(load_yaml_mapping(path), where=str(path), base_dir=path.resolve().parent)

    def to_dict(self) -> dict[str, Any]:
        """JSON/YAML-ready mapping that from_dict reads back (env inline, paths absolute)."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                               if f.name not in _SECTIONS}
        for name in _SECTIONS:
            out[name] = getattr(self, name).to_dict()
        return out


_SECTIONS: dict[str, type] = {"env": EnvConfig, "network": NetworkConfig, "loss": LossConfig,
                              "optim": OptimConfig, "ppo": PPOConfig}


def _env_section(value: Any, where: str, base_dir: Path | None) -> EnvConfig:
    if isinstance(value, str):
        path = Path(value).expanduser()
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not path.is_file():
            raise ValueError(f"{where}: no environment config at {path}")
        return EnvConfig.from_yaml(path)
    if isinstance(value, typing.Mapping):
        return EnvConfig.from_dict(value, where=where, base_dir=base_dir)
    raise ValueError(f"{where}: must be an environment config mapping or a path to one, got {value!r}")


def shipped_config_names() -> list[str]:
    """Names of the training configs shipped in policies/configs (``train_*.yaml``), sorted."""
    return sorted(p.stem for p in CONFIG_DIR.glob("train_*.yaml"))


def shipped_config(name: str) -> Path:
    """Path of a shipped training config, e.g. ``shipped_config("train_lstm")``."""
    path = CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"no shipped training config {name!r} (shipped: {shipped_config_names()})")
    return path
