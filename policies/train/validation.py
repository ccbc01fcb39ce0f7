"""The greedy policy on validation worlds, logged against env steps and wall time: the training curve.

``validate`` plays the deterministic (argmax) policy's first episode on each of N worlds of
seeds ``seed, seed + 1, ...`` in the run's environment with its scenario randomisation off;
``append_validation`` adds one row to ``RUN_DIR/validation.csv``::

    env_steps, wall_time_s, search_efficiency_pct, coverage_pct, worlds

and ``read_validation`` reads the file back (``policies.train.curves`` draws it).
``validate_planner`` flies a baseline (DP, say) on the same worlds with the same readings, the
level a training curve is drawn against (``companion train --dp-level auto``). The PPO trainer
validates every ``ppo.validation_every_updates`` updates, the A3C driver every
``a3c_validation_every_updates`` global updates when that is set (both on ``ppo.validation_worlds``
worlds from ``ppo.validation_seed``: seeds no benchmark suite uses,
``policies.paper_benchmark.suites``), and both once more at the end.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from companion.planners.base import Planner
from companion.planners.context import batch_context
from policies.batched_env import BatchedSearchEnv
from policies.env_config import EnvConfig
from policies.losses import greedy_actions
from policies.networks import PolicyNet, obs_to_tensors

VALIDATION_FILE = "validation.csv"
VALIDATION_FIELDS = ("env_steps", "wall_time_s", "search_efficiency_pct", "coverage_pct", "worlds")


@dataclass(frozen=True)
class Validation:
    """The greedy policy on the validation worlds: means over the worlds."""

    search_efficiency_pct: float
    coverage_pct: float
    worlds: int


@dataclass(frozen=True)
class ValidationPoint:
    """One row of validation.csv: a validation after ``env_steps`` steps and ``wall_time_s`` s."""

    env_steps: int
    wall_time_s: float
    search_efficiency_pct: float
    coverage_pct: float
    worlds: int


def append_validation(run_dir: Path | str, env_steps: int, wall_time_s: float, result: Validation) -> Path:
    """Append one row to RUN_DIR/validation.csv (the header first if the file is new); its path."""
    path = Path(run_dir) / VALIDATION_FILE
    new = not path.is_file()
    with path.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(VALIDATION_FIELDS)
        writer.writerow([env_steps, f"{wall_time_s:.1f}", f"{result.search_efficiency_pct:.2f}",
                         f"{result.coverage_pct:.2f}", result.worlds])
    return path


def read_validation(path: Path | str) -> list[ValidationPoint]:
    """The rows of a validation.csv, in file order; ValueError naming the file and the line."""
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != VALIDATION_FIELDS:
            raise ValueError(f"{path}: not a validation log (header {reader.fieldnames}, expected "
                             f"{list(VALIDATION_FIELDS)})")
        points = []
        for line, row in enumerate(reader, start=2):
            try:
                points.append(ValidationPoint(int(row["env_steps"]), float(row["wall_time_s"]),
                                              float(row["search_efficiency_pct"]), float(row["coverage_pct"]),
                                              int(row["worlds"])))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{path}:{line}: bad validation row ({exc})") from None
    return points


@torch.no_grad()
def validate(model: PolicyNet, env_config: EnvConfig, worlds: int, seed: int,
             max_decisions: int = 100_000) -> Validation:
    """The greedy policy's first episode on each of ``worlds`` worlds of seeds ``seed, seed + 1, ...``
    in ``env_config`` with its scenario randomisation off."""
    cfg = dataclasses.replace(env_config, scenario=dataclasses.replace(env_config.scenario, enabled=False))
    env = BatchedSearchEnv(worlds, cfg)
    obs, _ = env.reset(seed=seed)
    state = model.initial_state(worlds)
    finished = np.zeros(worlds, dtype=bool)
    eff, cov = np.zeros(worlds), np.zeros(worlds)
    for _ in range(max_decisions):
        x = obs_to_tensors(obs)
        out = model.forward_obs(x, state)
        obs, _, terminated, truncated, infos = env.step(greedy_actions(out.logits, x["action_mask"]).numpy())
        done = terminated | truncated
        first = done & ~finished
        if first.any():
            eff[first] = infos["final_info"]["search_efficiency_pct"][first]
            cov[first] = infos["final_info"]["coverage_pct"][first]
            finished |= first
            if finished.all():
                break
        state = out.state * torch.from_numpy((~done).astype(np.float32)).unsqueeze(1)
    if not finished.all():
        raise RuntimeError(f"validation: {int((~finished).sum())} episodes did not end in {max_decisions} "
                           "decisions")
    return Validation(float(eff.mean()), float(cov.mean()), worlds)


def validate_planner(make: Callable[[], Planner], env_config: EnvConfig, worlds: int, seed: int,
                     max_decisions: int = 100_000) -> Validation:
    """What ``validate`` measures, for a planner: the first episode on each of the same worlds
    (same seeds, same readings), one fresh planner from ``make`` per world (reset with its row)."""
    cfg = dataclasses.replace(env_config, scenario=dataclasses.replace(env_config.scenario, enabled=False))
    env = BatchedSearchEnv(worlds, cfg)
    env.reset(seed=seed)
    planners = [make() for _ in range(worlds)]
    for k, planner in enumerate(planners):
        planner.reset(seed + k)
    finished = np.zeros(worlds, dtype=bool)
    eff, cov = np.zeros(worlds), np.zeros(worlds)
    steps, previous = np.zeros(worlds, dtype=np.int64), np.full(worlds, -1, dtype=np.int64)
    for _ in range(max_decisions):
        masks = env.action_masks()
        actions = np.zeros(worlds, dtype=np.int64)
        for k in range(worlds):
            if finished[k]:  # a row after its first episode: any valid action, never scored
                actions[k] = int(np.flatnonzero(masks[k])[0])
                continue
            ctx = batch_context(env.rows.batch, k, masks[k], step=int(steps[k]),
                                previous_action=int(previous[k]))
            actions[k] = int(planners[k].choose(ctx))
        _, _, terminated, truncated, infos = env.step(actions)
        steps += 1
        previous = actions
        first = (terminated | truncated) & ~finished
        if first.any():
            eff[first] = infos["final_info"]["search_efficiency_pct"][first]
            cov[first] = infos["final_info"]["coverage_pct"][first]
            finished |= first
            if finished.all():
                return Validation(float(eff.mean()), float(cov.mean()), worlds)
    raise RuntimeError(f"validation: {int((~finished).sum())} episodes did not end in {max_decisions} "
                       "decisions")
