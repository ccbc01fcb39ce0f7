"""What a training run shows and writes as it goes: progress bar, TensorBoard, episodes.csv.

Runs in the trainer's main process (the workers only compute) and is fed one ``UpdateStats``
per global update. Writes, under the run directory:

* ``tb/``: TensorBoard events (``tensorboard --logdir RUN_DIR/tb``), x axis = environment
  steps: ``episode/return``, ``episode/search_efficiency_pct``, ``episode/coverage_pct``,
  ``episode/entropy_reduction_pct``, ``episode/steps`` per finished episode;
  ``loss/{total,policy,value,entropy,valid}``, ``train/grad_norm``, ``train/advantage_mean``,
  ``train/return_mean`` averaged over ``log_every_s``; ``train/lr`` and
  ``throughput/env_steps_per_s``.
* ``episodes.csv``: one row per finished episode (for curves without TensorBoard), appended
  across resumes; ``curves_markdown`` bins it into the table a training note quotes
  (``curves.md``, written when a start ends).

The progress bar counts environment steps toward ``total_env_steps`` and shows the mean
return and search efficiency of the last ``window`` episodes.
"""

from __future__ import annotations

import csv
import time
from collections import deque
from pathlib import Path
from typing import Any

from tqdm import tqdm

from policies.train.checkpoint import Counters
from policies.train.rollout import EpisodeStats, UpdateStats

EPISODE_FIELDS = ("env_steps", "worker", *EpisodeStats._fields)
_LOSS_TAGS = {"loss": "loss/total", "policy_loss": "loss/policy", "value_loss": "loss/value",
              "entropy": "loss/entropy", "valid_loss": "loss/valid", "grad_norm": "train/grad_norm",
              "advantage_mean": "train/advantage_mean", "return_mean": "train/return_mean"}


def curves_markdown(csv_path: Path, bins: int = 10) -> str:
    """A markdown table of the training curves: episodes binned by environment steps, the mean
    return, search efficiency, coverage, entropy reduction and episode length per bin."""
    with csv_path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return "no finished episodes yet\n"
    steps = [int(r["env_steps"]) for r in rows]
    top = max(steps)
    width = max(1, -(-top // bins))
    lines = ["| env steps | episodes | return | search efficiency (%) | coverage (%) | entropy reduction (%) "
             "| steps / episode |", "|---|---|---|---|---|---|---|"]
    keys = ("episode_return", "search_efficiency_pct", "coverage_pct", "entropy_reduction_pct", "steps")
    for b in range(bins):
        lo, hi = b * width, (b + 1) * width
        sel = [r for r, s in zip(rows, steps, strict=True) if lo < s <= hi or (b == 0 and s == 0)]
        if not sel:
            continue
        mean = {k: sum(float(r[k]) for r in sel) / len(sel) for k in keys}
        lines.append(f"| {b * width}-{(b + 1) * width} | {len(sel)} | {mean['episode_return']:.2f} | "
                     f"{mean['search_efficiency_pct']:.1f} | {mean['coverage_pct']:.1f} | "
                     f"{mean['entropy_reduction_pct']:.1f} | {mean['steps']:.1f} |")
    return "\n".join(lines) + "\n"


class Monitor:
    """Progress bar + TensorBoard + CSV for one start of a run (module docstring).

    Args:
        run_dir: the run's folder; total_env_steps: the bar's total.
        counters: the counters at this start (a resumed run continues the bar and the curves).
        progress: show the bar (stderr); log_every_s: loss averaging period; window: episodes
            averaged on the bar.
    """

    def __init__(self, run_dir: Path, total_env_steps: int, counters: Counters, progress: bool,
                 log_every_s: float, window: int = 100) -> None:
        from torch.utils.tensorboard import SummaryWriter  # imported here: tensorboard is slow to import

        run_dir.mkdir(parents=True, exist_ok=True)
        self.writer = SummaryWriter(str(run_dir / "tb"))
        csv_path = run_dir / "episodes.csv"
        new = not csv_path.exists()
        self.csv_path = csv_path
        self._csv_file = csv_path.open("a", newline="")
        self._csv = csv.writer(self._csv_file)
        if new:
            self._csv.writerow(EPISODE_FIELDS)
        self.bar = tqdm(total=total_env_steps, initial=counters.env_steps, unit="step", disable=not progress,
                        dynamic_ncols=True, smoothing=0.05)
        self.recent: deque[EpisodeStats] = deque(maxlen=window)
        self.log_every_s = float(log_every_s)
        self._acc: dict[str, float] = dict.fromkeys(_LOSS_TAGS, 0.0)
        self._n_acc = 0
        self._t0 = self._last_flush = time.monotonic()
        self._steps_at_flush = counters.env_steps
        self._env_steps = counters.env_steps

    def record(self, worker: int, stats: UpdateStats, counters: Counters, lr: float) -> None:
        """Log one global update (``counters`` as they are after it)."""
        step = counters.env_steps
        self._env_steps = step
        for ep in stats.episodes:
            self.recent.append(ep)
            for name in ("episode_return", "search_efficiency_pct", "coverage_pct", "entropy_reduction_pct",
                         "steps"):
                tag = "episode/return" if name == "episode_return" else f"episode/{name}"
                self.writer.add_scalar(tag, getattr(ep, name), step)
            self._csv.writerow([step, worker, *ep])
        for key in _LOSS_TAGS:
            self._acc[key] += float(getattr(stats, key))
        self._n_acc += 1
        now = time.monotonic()
        if now - self._last_flush >= self.log_every_s:
            self._flush(now, step, lr)
        self.bar.update(stats.env_steps)
        mean = self.recent_means()
        if mean:
            self.bar.set_postfix(ret=f"{mean['episode_return']:.1f}",
                                 eff=f"{mean['search_efficiency_pct']:.1f}%", eps=counters.episodes,
                                 lr=f"{lr:.1e}", refresh=False)

    def _flush(self, now: float, step: int, lr: float) -> None:
        if self._n_acc:
            for key, tag in _LOSS_TAGS.items():
                self.writer.add_scalar(tag, self._acc[key] / self._n_acc, step)
        self.writer.add_scalar("train/lr", lr, step)
        dt = now - self._last_flush
        if dt > 0:
            self.writer.add_scalar("throughput/env_steps_per_s", (step - self._steps_at_flush) / dt, step)
        self._acc = dict.fromkeys(_LOSS_TAGS, 0.0)
        self._n_acc = 0
        self._last_flush, self._steps_at_flush = now, step
        self._csv_file.flush()
        self.writer.flush()

    def recent_means(self) -> dict[str, float]:
        """Means over the last ``window`` episodes (empty before the first one ends)."""
        if not self.recent:
            return {}
        return {f: sum(getattr(e, f) for e in self.recent) / len(self.recent) for f in EpisodeStats._fields}

    def close(self, lr: float) -> dict[str, Any]:
        """Flush everything; returns the closing summary (recent means, this start's throughput)."""
        now = time.monotonic()
        self._flush(now, self._env_steps, lr)
        self.writer.close()
        self._csv_file.close()
        self.bar.close()
        means = {f"recent_{k}": v for k, v in self.recent_means().items()}
        return {"recent_episodes": len(self.recent), **means}
