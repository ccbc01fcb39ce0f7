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
    ray_address: null           # null: torch.multiprocessing (PPO: one process); "local", "auto" or an
                                # address: Ray actors (A3C's workers, PPO's ppo.rollout_workers)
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
import typing
from dataclasses import field
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic.dataclasses
from pydantic import BeforeValidator, Field, Strict, ValidationInfo, model_validator

from companion.configs import CONFIG, Flag, Positive, load_config, load_yaml_mapping
from policies.env_config import EnvConfig
from policies.losses import LossConfig
from policies.networks import NetworkConfig
from policies.train.schedule import SCHEDULES

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


Schedule = Literal["linear", "cosine", "constant"]
assert typing.get_args(Schedule) == SCHEDULES  # the schedules policies.train.schedule knows
Beta = Annotated[float, Strict(), Field(ge=0, lt=1)]
AtLeastOne = Annotated[int, Strict(), Field(ge=1)]
AtLeastZero = Annotated[int, Strict(), Field(ge=0)]


def _env_file(value: Any, info: ValidationInfo) -> Any:
    """``env: PATH`` (relative to the training config's folder) -> that file's EnvConfig."""
    if not isinstance(value, str):
        return value  # a mapping: validated here, its paths taken from the same base_dir
    base_dir = (info.context or {}).get("base_dir")
    path = Path(value).expanduser()
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not path.is_file():
        raise ValueError(f"no environment config at {path}")
    return EnvConfig.from_yaml(path)


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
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

    lr: Positive = 2e-4
    lr_final: Positive = 2e-5
    schedule: Schedule = "linear"
    warmup_env_steps: Annotated[int, Strict(), Field(ge=0)] = 0
    betas: tuple[Beta, Beta] = (0.9, 0.99)
    eps: Positive = 1e-8
    grad_clip_norm: Positive = 50.0

    @model_validator(mode="after")
    def _final_below_peak(self) -> OptimConfig:
        if not self.lr_final <= self.lr:
            raise ValueError(f"lr_final must be in (0, lr = {self.lr}], got {self.lr_final!r}")
        return self

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d


Algo = Literal["a3c", "ppo"]
ALGOS: tuple[str, ...] = typing.get_args(Algo)


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class PPOConfig:
    """The synchronous batched PPO trainer (``policies.train.ppo``).

    Attributes:
        num_envs: N, worlds stepped at once in one BatchedSearchEnv (one forward pass per step).
        epochs: passes over each rollout; minibatches: minibatches of rows per pass.
        clip_eps: the surrogate's ratio clip.
        validation_every_updates: validate the greedy policy every this many updates.
        validation_worlds: validation worlds (seeds validation_seed, validation_seed + 1, ...).
        validation_seed: first validation seed (default far from the benchmark's seeds 0..).
        scenario_every_updates: with env.scenario enabled, draw a new scenario this often (an
            episode running at the change is cut: keep this x rollout_steps above the longest
            episodes, README "Scenario randomisation").
        world_pool_size: > 0: without scenarios or world files, training plays a pool of this
            many pre-generated worlds (companion.worlds.world.WorldPool; one per rollout worker);
            0: a new world per episode.
        rollout_workers: K, the rollout workers collecting each rollout, each over num_envs / K
            of the worlds (K must divide num_envs): 1 in this process without ray_address; with
            ray_address set, K Ray actors (policies.ray_workers.RayRollouts).
    """

    num_envs: AtLeastOne = 64
    epochs: AtLeastOne = 4
    minibatches: AtLeastOne = 4
    clip_eps: Annotated[float, Strict(), Field(gt=0, lt=1)] = 0.2
    validation_every_updates: AtLeastOne = 20
    validation_worlds: AtLeastOne = 32
    validation_seed: AtLeastZero = 900_000
    scenario_every_updates: AtLeastOne = 8
    world_pool_size: AtLeastZero = 0
    rollout_workers: AtLeastOne = 1

    @model_validator(mode="after")
    def _rows_split(self) -> PPOConfig:
        if self.minibatches > self.num_envs:
            raise ValueError(f"minibatches ({self.minibatches}) must not exceed num_envs "
                             f"({self.num_envs}): a minibatch is a set of rows")
        if self.num_envs % self.rollout_workers:
            raise ValueError(f"rollout_workers ({self.rollout_workers}) must divide num_envs "
                             f"({self.num_envs}): each worker steps num_envs / rollout_workers worlds")
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class TrainConfig:
    """One training run (module docstring for every field)."""

    name: Annotated[str, Strict(), Field(min_length=1)] = "train"
    seed: AtLeastZero = 0
    run_dir: Annotated[str, Strict(), Field(min_length=1)] = "runs/train"
    workers: AtLeastOne = 2
    envs_per_worker: AtLeastOne = 16
    rollout_steps: AtLeastOne = 32
    total_env_steps: AtLeastOne = 3_600_000
    max_episodes: AtLeastOne | None = None
    checkpoint_every_updates: AtLeastOne = 500
    keep_checkpoints: AtLeastOne = 3
    log_every_s: Positive = 10.0
    a3c_validation_every_updates: AtLeastZero = 0
    ray_address: Annotated[str, Strict(), Field(min_length=1)] | None = None
    init_weights: Annotated[str, Strict(), Field(min_length=1)] | None = None
    init_widen: Flag = False
    env: Annotated[EnvConfig, BeforeValidator(_env_file)] = field(default_factory=EnvConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    algo: Algo = "a3c"
    ppo: PPOConfig = field(default_factory=PPOConfig)

    @model_validator(mode="after")
    def _fields_agree(self) -> TrainConfig:
        if self.algo != "ppo" and self.env.scenario.enabled:
            raise ValueError("env.scenario.enabled: only the PPO trainer (algo: ppo) draws scenarios; "
                             "the A3C workers would train on the fixed environment")
        if self.algo == "ppo" and self.ppo.rollout_workers > 1 and self.ray_address is None:
            raise ValueError(f"ppo.rollout_workers: {self.ppo.rollout_workers} rollout workers are Ray "
                             "actors: set ray_address (local, auto or HOST:PORT), or rollout_workers: 1 "
                             "to collect in this process")
        if self.init_widen and self.init_weights is None:
            raise ValueError("init_widen needs init_weights (the narrower network to widen)")
        if self.optim.warmup_env_steps >= self.total_env_steps:
            raise ValueError(f"optim.warmup_env_steps ({self.optim.warmup_env_steps}) must be below "
                             f"total_env_steps ({self.total_env_steps})")
        return self

    @property
    def env_steps_per_update(self) -> int:
        if self.algo == "ppo":
            return self.ppo.num_envs * self.rollout_steps
        return self.envs_per_worker * self.rollout_steps

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "",
                  base_dir: Path | None = None) -> TrainConfig:
        """From a parsed YAML mapping; ``env`` paths are resolved against base_dir."""
        return load_config(cls, data, where, context={"base_dir": base_dir})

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


def shipped_config_names() -> list[str]:
    """Names of the training configs shipped in policies/configs (``train_*.yaml``), sorted."""
    return sorted(p.stem for p in CONFIG_DIR.glob("train_*.yaml"))


def shipped_config(name: str) -> Path:
    """Path of a shipped training config, e.g. ``shipped_config("train_lstm")``."""
    path = CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"no shipped training config {name!r} (shipped: {shipped_config_names()})")
    return path
