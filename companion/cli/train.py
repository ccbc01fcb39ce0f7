"""``companion train CONFIG``: train the learned planner (policies/train), with the config's ``algo``:
A3C (``a3c``, the paper's, the default) or the synchronous batched PPO (``ppo``, policies/train/ppo.py).

    companion train policies/configs/train_lstm.yaml              # the recurrent policy (Ours-LSTM)
    companion train train_ff                                      # a shipped config by name
    companion train CONFIG --resume                               # continue the run_dir's latest checkpoint
    companion train CONFIG --resume runs/x/checkpoints/ckpt_000001000.pt
    companion train CONFIG --run-dir runs/try2 --total-env-steps 200000 --workers 2
    companion train CONFIG --ray-address local                    # A3C workers as Ray actors (extra 'ray')
    companion train train_ppo_30min                               # PPO over 64 worlds at once, one process

The run directory gets TensorBoard events (``tensorboard --logdir RUN_DIR/tb``), checkpoints,
``episodes.csv``, ``config.yaml`` and ``summary.yaml`` (PPO adds ``validation.csv``: the greedy policy's
search efficiency on validation worlds against env steps and wall time). Ctrl-C stops cleanly with a
checkpoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from companion.cli import UsageError


def build_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="training YAML, or the name of one shipped in policies/configs "
                                       "(e.g. train_ff, train_lstm_long; an unknown name lists them)")
    parser.add_argument("--resume", nargs="?", const=True, default=None, metavar="CHECKPOINT",
                        help="continue a run: its latest checkpoint, or the CHECKPOINT given")
    parser.add_argument("--run-dir", default=None, help="override run_dir")
    parser.add_argument("--total-env-steps", type=int, default=None, help="override total_env_steps")
    parser.add_argument("--workers", type=int, default=None, help="override workers")
    parser.add_argument("--seed", type=int, default=None, help="override seed")
    parser.add_argument("--ray-address", default=None, help="override ray_address (local, auto, HOST:PORT)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def load_config(ref: str, overrides: dict[str, Any]) -> Any:
    """The TrainConfig of a path or shipped name with CLI overrides (UsageError naming the problem)."""
    from companion.configs import replace_config
    from policies.train.config import TrainConfig, shipped_config

    path = Path(ref)
    try:
        if not path.is_file() and "/" not in ref and not ref.endswith((".yaml", ".yml")):
            path = shipped_config(ref)
        config = TrainConfig.from_yaml(path)
        changes = {k: v for k, v in overrides.items() if v is not None}
        return replace_config(config, "overrides", **changes) if changes else config
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from policies.train.a3c import train
    from policies.train.ppo import train_ppo

    config = load_config(args.config, {"run_dir": args.run_dir, "total_env_steps": args.total_env_steps,
                                       "workers": args.workers, "seed": args.seed,
                                       "ray_address": args.ray_address})
    try:
        trainer = train_ppo if config.algo == "ppo" else train
        result = trainer(config, resume=args.resume, progress=not args.no_progress)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    s = result.summary
    print(f"trained {s['env_steps']} environment steps, {s['episodes']} episodes, {s['updates']} updates "
          f"in {s['wall_time_s']:.0f} s")
    if s.get("recent_episodes"):
        print(f"last {s['recent_episodes']} episodes: return {s['recent_episode_return']:.2f}, "
              f"search efficiency {s['recent_search_efficiency_pct']:.1f} %, "
              f"coverage {s['recent_coverage_pct']:.1f} %")
    print(f"checkpoint: {result.checkpoint}")
    print(f"export it:  companion export {result.checkpoint} -o DIR")
    return 0
