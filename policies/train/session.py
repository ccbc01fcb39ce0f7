"""One start of a training run, whatever the trainer: the state and bookkeeping A3C (processes
or Ray actors, ``policies.train.a3c`` / ``policies.ray_workers``) and PPO (``policies.train.ppo``)
share.

``Session`` holds the global network, Adam's state, the counters, the logs (``Monitor``) and the
checkpoints of one start; ``resume_checkpoint`` picks the checkpoint a start resumes from;
``worker_seed``, ``current_lr`` and ``budget_reached`` are the seeding, schedule and stopping
rules every trainer applies; ``stop_on_sigterm`` makes SIGTERM stop a run like Ctrl-C.

A session records where it ran (``policies.train.checkpoint.Provenance``: git commit of this
code, the machine's cores) in every checkpoint it writes, so an exported policy's manifest says
how it was trained.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from policies.networks import PolicyNet
from policies.train.checkpoint import (
    UNKNOWN,
    Counters,
    Provenance,
    build_model,
    check_resumable,
    init_from_checkpoint,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from policies.train.config import TrainConfig
from policies.train.monitor import Monitor, curves_markdown
from policies.train.rollout import UpdateStats
from policies.train.schedule import lr_at
from policies.train.shared_adam import AdamState
from policies.train.validation import Validation, append_validation, validate

REPO_ROOT = Path(__file__).resolve().parents[2]


def git_commit(repo: Path = REPO_ROOT) -> str:
    """The commit checked out in ``repo`` (``+dirty`` appended when tracked files differ from it),
    or ``UNKNOWN`` when it is not a git checkout or git is missing."""
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return UNKNOWN
    return f"{head}+dirty" if dirty else head


def this_machine() -> Provenance:
    """Where a start runs: this code's git commit and ``os.cpu_count()``."""
    return Provenance(git_commit(), os.cpu_count() or UNKNOWN)


@dataclass(frozen=True)
class TrainResult:
    """What a finished (or interrupted) start of a run left: its last checkpoint and counters."""

    run_dir: Path
    checkpoint: Path
    counters: Counters
    summary: dict[str, Any]


def worker_seed(config: TrainConfig, worker: int, start: int) -> int:
    """The seed of worker ``worker`` in the run's ``start``-th start (0-based)."""
    return int(np.random.SeedSequence([config.seed, worker, start]).generate_state(1, dtype=np.uint32)[0])


def current_lr(config: TrainConfig, env_steps: int) -> float:
    o = config.optim
    return lr_at(o.schedule, o.lr, o.lr_final, o.warmup_env_steps, config.total_env_steps, env_steps)


def budget_reached(config: TrainConfig, env_steps: int, episodes: int) -> bool:
    return env_steps >= config.total_env_steps or (config.max_episodes is not None
                                                  and episodes >= config.max_episodes)


class Session:
    """The global state of one start of a run and its bookkeeping (shared by the process and the
    Ray trainers): network, Adam state, counters, monitor, checkpoints."""

    def __init__(self, config: TrainConfig, resume: Path | None, progress: bool) -> None:
        self.config = config
        self.run_dir = Path(config.run_dir)
        torch.manual_seed(config.seed)
        self.model: PolicyNet = build_model(config)
        self.adam = AdamState.zeros_like(list(self.model.parameters()))
        self.counters = Counters()
        if resume is not None:
            self._restore(resume)
        elif latest_checkpoint(self.run_dir) is not None:
            raise ValueError(f"{self.run_dir} already holds a run's checkpoints: resume it (--resume) "
                             "or choose another run_dir")
        elif config.init_weights is not None:
            copied, fresh = init_from_checkpoint(self.model, config, config.init_weights)
            print(f"{config.name}: {len(copied)} tensors from {config.init_weights}, "
                  f"{len(fresh)} freshly initialised {fresh}", file=sys.stderr)
        self.provenance = this_machine()
        self.start_index = self.counters.starts
        self.counters.starts += 1
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "config.yaml").write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))
        self.progress = progress
        self._monitor: Monitor | None = None
        self._t0 = time.monotonic()
        self._wall0 = self.counters.wall_time_s
        self._last_ckpt = self.counters.updates
        self.lr = current_lr(config, self.counters.env_steps)
        self._validated: tuple[int, Validation] | None = None
        self._start_updates = self.counters.updates

    def _restore(self, path: Path) -> None:
        ckpt = load_checkpoint(path)
        check_resumable(self.config, ckpt.config, ckpt.path)
        try:
            self.model.load_state_dict(ckpt.model)
        except RuntimeError as exc:
            raise ValueError(f"{ckpt.path}: weights do not fit the network: {exc}") from None
        self.adam.load_state_dict(ckpt.adam)
        self.counters = ckpt.counters

    @property
    def monitor(self) -> Monitor:
        """The progress bar and logs, opened on first use (after the workers have been started:
        importing TensorBoard takes seconds)."""
        if self._monitor is None:
            self._monitor = Monitor(self.run_dir, self.config.total_env_steps, self.counters, self.progress,
                                    self.config.log_every_s)
        return self._monitor

    def seed_of(self, worker: int) -> int:
        return worker_seed(self.config, worker, self.start_index)

    def on_update(self, worker: int, stats: UpdateStats, env_steps: int, updates: int, episodes: int,
                  lr: float) -> None:
        """Account one applied update (counters as they are after it). Updates from different
        workers can arrive out of order (each worker's messages reach the queue through its own
        feeder thread), so the counters keep the newest snapshot: an older one arriving last
        must not roll back the step count the checkpoint is saved with."""
        c = self.counters
        if updates > c.updates:
            c.env_steps, c.updates, c.episodes = env_steps, updates, episodes
            self.lr = lr
        c.wall_time_s = self._wall0 + (time.monotonic() - self._t0)
        self.monitor.record(worker, stats, c, lr)

    def validate_and_log(self, model: PolicyNet) -> Validation:
        """The greedy ``model`` on the run's validation worlds (``ppo.validation_worlds`` from
        ``ppo.validation_seed``), appended to validation.csv with the counters as they are now;
        once per update count (a second call at the same count returns the first's result)."""
        c = self.counters
        if self._validated is not None and self._validated[0] == c.updates:
            return self._validated[1]
        p = self.config.ppo
        result = validate(model, self.config.env, p.validation_worlds, p.validation_seed)
        c.wall_time_s = self._wall0 + (time.monotonic() - self._t0)
        append_validation(self.run_dir, c.env_steps, c.wall_time_s, result)
        self._validated = (c.updates, result)
        return result

    def validation_due(self) -> bool:
        """Whether the A3C driver should validate now (``a3c_validation_every_updates`` updates
        since the last validation of this start; never when it is 0)."""
        every = self.config.a3c_validation_every_updates
        last = self._validated[0] if self._validated is not None else self._start_updates
        return every > 0 and self.counters.updates - last >= every

    def checkpoint_due(self) -> bool:
        return self.counters.updates - self._last_ckpt >= self.config.checkpoint_every_updates

    def save(self) -> Path:
        """Checkpoint now (the caller holds whatever lock guards the global state)."""
        self.counters.wall_time_s = self._wall0 + (time.monotonic() - self._t0)
        self._last_ckpt = self.counters.updates
        return save_checkpoint(self.run_dir, self.config, self.model, self.adam, self.counters,
                               self.config.keep_checkpoints, self.provenance)

    def _actors(self) -> str:
        if self.config.algo == "ppo":
            p = self.config.ppo
            if self.config.ray_address is None:
                return f"PPO, {p.num_envs} worlds at once"
            return f"PPO, {p.num_envs} worlds at once in {p.rollout_workers} Ray rollout workers"
        return f"{self.config.workers} workers"

    def finish(self, checkpoint: Path) -> TrainResult:
        summary = {"env_steps": self.counters.env_steps, "updates": self.counters.updates,
                   "episodes": self.counters.episodes, "wall_time_s": self.counters.wall_time_s,
                   **self.monitor.close(self.lr)}
        (self.run_dir / "summary.yaml").write_text(yaml.safe_dump(summary, sort_keys=False))
        c = self.counters
        title = (f"# {self.config.name}: {c.env_steps} environment steps, {c.episodes} episodes, "
                 f"{c.wall_time_s:.0f} s of training (sampled policy, {self._actors()})\n\n")
        (self.run_dir / "curves.md").write_text(title + curves_markdown(self.monitor.csv_path))
        return TrainResult(self.run_dir, checkpoint, self.counters, summary)


def resume_checkpoint(config: TrainConfig, resume: Path | str | bool | None) -> Path | None:
    """The checkpoint a run resumes from: None (fresh), the run's latest (resume=True; ValueError
    when it has none) or the path given."""
    if resume is True:
        path = latest_checkpoint(config.run_dir)
        if path is None:
            raise ValueError(f"nothing to resume: no checkpoint in {Path(config.run_dir) / 'checkpoints'}")
        return path
    return Path(str(resume)) if resume else None



def stop_on_sigterm() -> Any:
    """Make SIGTERM stop the run like Ctrl-C (workers stopped, checkpoint saved) instead of
    killing the main process and orphaning its workers; returns the previous handler (None when
    not on the main thread, where handlers cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    return signal.signal(signal.SIGTERM, handler)
