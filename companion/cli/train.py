"""``companion train CONFIG``: train the learned planner (policies/train), with the config's ``algo``:
A3C (``a3c``, the paper's, the default) or the synchronous batched PPO (``ppo``, policies/train/ppo.py).

    companion train policies/configs/train_lstm.yaml              # the recurrent policy (Ours-LSTM)
    companion train train_ff                                      # a shipped config by name
    companion train CONFIG --resume                               # continue the run_dir's latest checkpoint
    companion train CONFIG --resume runs/x/checkpoints/ckpt_000001000.pt
    companion train CONFIG --run-dir runs/try2 --total-env-steps 200000 --workers 2
    companion train CONFIG --ray-address local                    # A3C workers as Ray actors (extra 'ray')
    companion train train_ppo_30min                               # PPO over 64 worlds at once, one process
    companion train train_ppo_ray                                 # ... its rollout over 4 Ray actors
                                                                  #     (ray start --head first; README)

    companion train train_ppo_30min --dp-level 78.4                # DP's level drawn on the curve
    companion train train_ppo_30min --dp-level auto                # ... DP flown on the validation worlds
    companion train train_ppo_30min --export policies/mine         # and export the final checkpoint

The run directory gets TensorBoard events (``tensorboard --logdir RUN_DIR/tb``), checkpoints,
``episodes.csv``, ``config.yaml`` and ``summary.yaml``. A run that validates (PPO always, A3C with
``a3c_validation_every_updates``) adds ``validation.csv`` (the greedy policy's search efficiency on
validation worlds against env steps and wall time) and, when it ends, ``training_curve.png``
(``policies.train.curves``: that curve against env steps and against wall time, with DP's search
efficiency as a horizontal line when ``--dp-level`` gives it: a percentage, or ``auto`` to fly DP on
the run's validation worlds when the run ends, ``policies.train.validation.validate_planner``; its
result is kept in ``RUN_DIR/dp_validation.yaml`` and reused while the validation worlds stay).
Every checkpoint records the git commit and the machine's cores, which ``companion export`` writes
into the manifest (with the trainer, the resolved config, env steps and wall time). ``--export DIR``
exports the run's last checkpoint there when it ends (``policies.export``), the training curve
beside the policy. Ctrl-C stops cleanly with a checkpoint.
"""

from __future__ import annotations

import argparse
import shutil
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
    parser.add_argument("--dp-level", default=None, metavar="PCT|auto",
                        help="DP's search efficiency (%%) on worlds like the validation worlds, drawn as a "
                             "line on training_curve.png; auto: fly DP on the validation worlds")
    parser.add_argument("--export", type=Path, default=None, metavar="DIR",
                        help="export the final checkpoint as a policy folder (companion export) when "
                             "the run ends")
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

    dp_level = _dp_level(args.dp_level)
    if args.export is not None and (args.export / "manifest.json").exists():
        raise UsageError(f"--export {args.export} already holds an exported policy: choose another folder")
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
    if dp_level == "auto":
        dp_level = dp_on_validation_worlds(config)
        print(f"DP on the {config.ppo.validation_worlds} validation worlds: {dp_level:.1f} % "
              "search efficiency")
    curve = _write_curve(result.run_dir, config.name, dp_level)
    if curve is not None:
        print(f"training curve: {curve}")
    print(f"checkpoint: {result.checkpoint}")
    if args.export is None:
        print(f"export it:  companion export {result.checkpoint} -o DIR")
        return 0
    from policies.export import export_policy

    try:
        manifest = export_policy(result.checkpoint, args.export)
    except ValueError as exc:
        raise UsageError(f"--export: {exc}") from None
    if curve is not None:
        shutil.copyfile(curve, args.export / curve.name)
    t = manifest["training"]
    print(f"exported to {args.export}: {manifest['core']} core, trained by {t['trainer']} for "
          f"{t['env_steps']} steps in {t['wall_time_s']:g} s on {t['machine_cores']} cores, "
          f"commit {t['git_commit']}")
    return 0


def _write_curve(run_dir: Path, name: str, dp_level: float | str | None) -> Path | None:
    """RUN_DIR/training_curve.png from the run's validation.csv (None when it has none)."""
    from policies.train.curves import write_training_curve

    try:
        return write_training_curve(run_dir, name, dp_level if isinstance(dp_level, float) else None)
    except ValueError as exc:  # a validation.csv of something else
        raise UsageError(str(exc)) from None


def _dp_level(text: str | None) -> float | str | None:
    """--dp-level: None, "auto" or a percentage in [0, 100] (UsageError otherwise)."""
    if text is None or text == "auto":
        return text
    try:
        level = float(text)
    except ValueError:
        level = float("nan")
    if not 0.0 <= level <= 100.0:
        raise UsageError(f"--dp-level must be a search efficiency in [0, 100] % or auto, got {text}")
    return level


DP_FILE = "dp_validation.yaml"


def dp_on_validation_worlds(config: Any) -> float:
    """DP's mean search efficiency on the run's validation worlds, from RUN_DIR/dp_validation.yaml
    when it holds these worlds' result, else flown now and written there."""
    import yaml

    from companion.planners.registry import make_planner
    from policies.train.validation import validate_planner

    p = config.ppo
    key = {"validation_seed": p.validation_seed, "validation_worlds": p.validation_worlds,
           "env": config.env.to_dict()}
    path = Path(config.run_dir) / DP_FILE
    if path.is_file():
        saved = yaml.safe_load(path.read_text()) or {}
        if isinstance(saved, dict) and {k: saved.get(k) for k in key} == key:
            return float(saved["search_efficiency_pct"])
    result = validate_planner(lambda: make_planner("dp"), config.env, p.validation_worlds, p.validation_seed)
    path.write_text(yaml.safe_dump({**key, "search_efficiency_pct": result.search_efficiency_pct,
                                    "coverage_pct": result.coverage_pct}, sort_keys=False))
    return result.search_efficiency_pct
