"""Learned planner speed: decision latency against the baselines' planning time, and training throughput.

    .venv/bin/python -m benchmarks.policy [--policy DIR] [--worlds 3] [--decisions 40]
        [--planners greedy dp cmaes coverage prioritised_coverage lawnmower random]
        [--train-seconds 10] [--trainer-steps 16384] [--json out/bench/policy.json]

Decision latency (one run, same worlds): every planner flies its own searches in the same
seeded paper-setting worlds (30 x 30 cells, paper lattice, train_lstm.yaml's 40 kJ budget) and
each ``choose`` is timed: for the exported policy that is building the observation from the PlanningContext
plus the TorchScript forward pass (also reported separately), for a baseline its planning time
per decision (a planner that plans several primitives at once, like CMA-ES, is charged the plan
at the decision that made it, so its mean is the fair figure). Printed: p50 / p99 / mean per
decision, and each baseline's p50 and mean over the policy's (how many times slower it
decides). ``--policy`` defaults to the shipped ``policies/ours-lstm``; without one, a network
of ``train_lstm.yaml``'s shape with random weights is exported to a temporary folder (latency
does not depend on the weights).

Training throughput (environment steps per second): the baseline is the batched environment
alone with random valid actions (the same N worlds a worker steps); candidates are one worker's
rollout-and-gradient loop in this process (the A3C work per step: forward, sampling, backward)
and the full trainer (``workers`` processes, shared Adam, logging) over ``--trainer-steps``
steps, its rate counted from start to finish (process start-up included). For scale: the
reference implementation's training loop ran ~26 steps/s on this kind of machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks._common import Timing, report, time_call
from companion.core.observation import observation_from_context
from companion.core.sensor import SensorModel
from companion.core.simulate import SearchBatch
from companion.planners.base import Planner
from companion.planners.context import batch_context
from companion.planners.learned import LearnedPlanner, load_policy, resolve_policy_path
from companion.planners.registry import make_planner
from companion.worlds import generate_world
from policies.batched_env import BatchedSearchEnv
from policies.train.config import TrainConfig, shipped_config

BASELINES = ("greedy", "dp", "cmaes", "coverage", "prioritised_coverage", "lawnmower", "random")


def random_weights_policy(folder: Path) -> Path:
    """Export a train_lstm-shaped network with random weights (a sharpened policy head so the golden
    record finds a clear argmax) to ``folder``."""
    from policies.export import export_policy
    from policies.train.checkpoint import Counters, build_model, save_checkpoint
    from policies.train.shared_adam import AdamState

    config = TrainConfig.from_yaml(shipped_config("train_lstm"))
    config = dataclasses.replace(config, run_dir=str(folder / "run"))
    torch.manual_seed(0)
    model = build_model(config)
    with torch.no_grad():
        model.policy_head.weight.mul_(100.0)
    ckpt = save_checkpoint(folder / "run", config, model, AdamState.zeros_like(list(model.parameters())),
                           Counters(), keep=1)
    export_policy(ckpt, folder / "policy")
    return folder / "policy"


def fly_timed(planner: Planner, config: TrainConfig, seed: int, decisions: int,
              parts: dict[str, list[float]] | None = None) -> list[float]:
    """Seconds of each ``choose`` over up to ``decisions`` decisions of one search in world ``seed``;
    for the learned planner, ``parts`` also collects observation-build and forward times."""
    world = generate_world(seed, config.env.world)
    batch = SearchBatch([world], config.env.edge_table(), SensorModel(config.env.sensor),
                        [np.random.default_rng(seed)], config.env.search)
    planner.reset(seed)
    times: list[float] = []
    previous = -1
    for step in range(decisions):
        mask = batch.valid_mask()[0]
        if not mask.any():
            break
        ctx = batch_context(batch, 0, mask, step=step, previous_action=previous)
        if parts is not None and isinstance(planner, LearnedPlanner):
            _time_parts(planner, ctx, parts)
        t0 = time.perf_counter()
        previous = planner.choose(ctx)
        times.append(time.perf_counter() - t0)
        batch.step([previous])
    return times


def _time_parts(planner: LearnedPlanner, ctx: Any, parts: dict[str, list[float]]) -> None:
    """Observation build and forward pass of one decision, timed apart (the state is not advanced)."""
    t0 = time.perf_counter()
    obs = observation_from_context(ctx, planner.policy.observation_config)
    t1 = time.perf_counter()
    planner.policy.act(obs, planner._state)
    t2 = time.perf_counter()
    parts.setdefault("observation", []).append(t1 - t0)
    parts.setdefault("forward", []).append(t2 - t1)


def _pct(times: list[float]) -> tuple[float, float]:
    p50, p99 = np.percentile(np.asarray(times) * 1e3, [50, 99])
    return float(p50), float(p99)


def latency(policy_dir: Path, planners: list[str], worlds: int, decisions: int) -> list[dict[str, Any]]:
    """Rows {name, decisions, p50_ms, p99_ms, ratio} of the policy, its parts and each baseline."""
    config = TrainConfig.from_yaml(shipped_config("train_lstm"))
    ours = LearnedPlanner(load_policy(policy_dir), name="ours")
    parts: dict[str, list[float]] = {}
    ours_times = [t for s in range(worlds) for t in fly_timed(ours, config, s, decisions, parts)]
    base_p50 = _pct(ours_times)[0]
    base_mean = float(np.mean(ours_times)) * 1e3
    rows: list[tuple[str, list[float]]] = [("ours (observation + forward)", ours_times),
                                           ("  observation build", parts["observation"]),
                                           ("  forward pass (TorchScript)", parts["forward"])]
    for name in planners:
        planner = make_planner(name)
        limit = max(5, decisions // 4) if name == "cmaes" else decisions
        rows.append((name, [t for s in range(worlds) for t in fly_timed(planner, config, s, limit)]))
    out = []
    for name, times in rows:
        p50, p99 = _pct(times)
        mean = float(np.mean(times)) * 1e3
        out.append({"name": name, "decisions": len(times), "p50_ms": p50, "p99_ms": p99, "mean_ms": mean,
                    "p50_vs_ours": p50 / base_p50, "mean_vs_ours": mean / base_mean})
    return out


class RandomStep:
    """Baseline call: one batched step of N worlds with random valid actions (N env-steps)."""

    def __init__(self, config: TrainConfig) -> None:
        self.env = BatchedSearchEnv(config.envs_per_worker, config.env)
        self.rng = np.random.default_rng(0)
        _, self.info = self.env.reset(seed=0)

    def __call__(self) -> None:
        mask = self.info["action_mask"]
        _, _, _, _, self.info = self.env.step((self.rng.random(mask.shape) * mask).argmax(axis=1))


def throughput(config: TrainConfig, seconds: float) -> tuple[Timing, Timing]:
    """(candidate, baseline) timings: one worker update (rollout_steps batched steps, forward,
    sampling, backward) and one random batched step."""
    from policies.train.checkpoint import build_model
    from policies.train.rollout import RolloutRunner

    env = BatchedSearchEnv(config.envs_per_worker, config.env)
    runner = RolloutRunner(env, build_model(config), config.loss, config.rollout_steps, 0,
                           config.optim.grad_clip_norm)
    base = time_call("random batched step", RandomStep(config), min_time_s=seconds / 2)
    cand = time_call("A3C worker update", runner.gradients, min_time_s=seconds, repeats=3)
    return cand, base


def trainer_rate(config: TrainConfig, steps: int) -> tuple[float, float]:
    """Candidate: (steps/s, wall s) of the full trainer over ``steps`` environment steps."""
    from policies.train.a3c import train

    with tempfile.TemporaryDirectory() as tmp:
        # from fresh weights: the rate does not depend on them, and the warm start's checkpoint
        # (train_lstm's init_weights, a train_ff run) need not exist on this machine
        run = dataclasses.replace(config, run_dir=str(Path(tmp) / "run"), total_env_steps=steps,
                                  checkpoint_every_updates=10**6, init_weights=None,
                                  optim=dataclasses.replace(config.optim, warmup_env_steps=0))
        t0 = time.perf_counter()
        result = train(run, progress=False)
        wall = time.perf_counter() - t0
    return result.counters.env_steps / wall, wall


def print_latency(rows: list[dict[str, Any]]) -> None:
    print(f"{'planner':<30} {'decisions':>9} {'p50 ms':>9} {'p99 ms':>9} {'mean ms':>9} {'p50/ours':>9} "
          f"{'mean/ours':>9}")
    for r in rows:
        print(f"{r['name']:<30} {r['decisions']:>9} {r['p50_ms']:>9.3f} {r['p99_ms']:>9.3f} "
              f"{r['mean_ms']:>9.3f} {r['p50_vs_ours']:>8.1f}x {r['mean_vs_ours']:>8.1f}x")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default=None, help="exported policy folder (default: shipped ours-lstm)")
    p.add_argument("--worlds", type=int, default=3)
    p.add_argument("--decisions", type=int, default=40, help="decisions per search (CMA-ES: a quarter)")
    p.add_argument("--planners", nargs="*", default=list(BASELINES))
    p.add_argument("--train-seconds", type=float, default=10.0)
    p.add_argument("--trainer-steps", type=int, default=16384, help="0 = skip the full-trainer run")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        try:
            folder = resolve_policy_path(args.policy or "ours-lstm")
            note = str(folder)
        except ValueError:
            folder, note = random_weights_policy(Path(tmp)), "random weights (no shipped ours-lstm)"
        print(f"decision latency: policy {note}; {args.worlds} worlds x up to {args.decisions} decisions")
        rows = latency(folder, args.planners, args.worlds, args.decisions)
    print_latency(rows)
    config = TrainConfig.from_yaml(shipped_config("train_lstm"))
    n, T = config.envs_per_worker, config.rollout_steps
    print(f"\ntraining throughput (train_lstm.yaml: {n} worlds per worker, {T}-step rollouts); "
          "rates in batched steps/s:")
    cand, base = throughput(config, args.train_seconds)
    report([("one A3C worker vs environment alone", cand, base, float(T))])
    base_rate, worker = base.per_s * n, cand.per_s * n * T
    print(f"{'environment alone, random actions (baseline)':<52} {base_rate:>9.0f} env-steps/s")
    print(f"{'one A3C worker (rollout + gradient), 1 thread':<52} {worker:>9.0f} env-steps/s")
    result: dict[str, Any] = {"latency": rows, "env_steps_per_s": base_rate, "worker_steps_per_s": worker}
    if args.trainer_steps:
        rate, wall = trainer_rate(config, args.trainer_steps)
        label = f"full trainer, {config.workers} workers ({args.trainer_steps} steps, {wall:.0f} s)"
        print(f"{label:<52} {rate:>9.0f} env-steps/s  ({rate / base_rate:.2f}x the environment alone)")
        result["trainer_steps_per_s"], result["trainer_wall_s"] = rate, wall
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
