"""Training curves: validation.csv written by both trainers, read back, drawn by ``companion train``
into training_curve.png (DP's level as a line), matplotlib never imported by training itself."""

from __future__ import annotations

import dataclasses
import itertools
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from companion.cli import main
from companion.cli.train import DP_FILE, dp_on_validation_worlds
from companion.planners.policy_files import read_manifest
from companion.planners.registry import make_planner
from policies.train.a3c import train
from policies.train.config import TrainConfig, shipped_config
from policies.train.curves import CURVE_FILE, training_curve_figure, write_training_curve
from policies.train.validation import (
    VALIDATION_FILE,
    Validation,
    ValidationPoint,
    append_validation,
    read_validation,
    validate_planner,
)
from tests.policies.train.conftest import REPO, smoke_config

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_validation_rows_round_trip_and_a_foreign_file_is_refused(tmp_path: Path) -> None:
    append_validation(tmp_path, 128, 3.52, Validation(41.234, 50.0, 4))
    path = append_validation(tmp_path, 256, 7.0, Validation(55.0, 61.5, 4))
    assert read_validation(path) == [ValidationPoint(128, 3.5, 41.23, 50.0, 4),
                                     ValidationPoint(256, 7.0, 55.0, 61.5, 4)]
    other = tmp_path / "other.csv"
    other.write_text("env_steps,worker\n1,0\n")
    with pytest.raises(ValueError, match=r"other\.csv: not a validation log"):
        read_validation(other)
    path.write_text(path.read_text() + "384,x,1,1,4\n")
    with pytest.raises(ValueError, match=f"{VALIDATION_FILE}:4: bad validation row"):
        read_validation(path)


def test_the_figure_has_both_axes_and_dp_only_when_known() -> None:
    points = [ValidationPoint(100 * k, 30.0 * k, 10.0 * k, 20.0, 8) for k in range(1, 6)]
    fig = training_curve_figure(points, "run", dp_level_pct=62.5)
    left, right = fig.axes
    assert left.get_xlabel() == "environment steps" and right.get_xlabel() == "wall time (min)"
    assert list(left.lines[0].get_xdata()) == [100, 200, 300, 400, 500]
    assert list(right.lines[0].get_xdata()) == [0.5, 1.0, 1.5, 2.0, 2.5]
    assert all(list(ax.lines[1].get_ydata()) == [62.5, 62.5] for ax in (left, right))  # DP's level
    assert [len(ax.lines) for ax in training_curve_figure(points).axes] == [1, 1]
    with pytest.raises(ValueError, match="no validation points"):
        training_curve_figure([])


def test_no_validation_log_no_figure(tmp_path: Path) -> None:
    assert write_training_curve(tmp_path) is None and not (tmp_path / CURVE_FILE).exists()


@pytest.mark.slow  # a tiny PPO run through the CLI (~15 s)
def test_companion_train_writes_the_curve_and_exports_a_ppo_smoke_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    args = ["train", "train_ppo_smoke", "--run-dir", str(run), "--no-progress", "--dp-level", "auto"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"training curve: {run / CURVE_FILE}" in out and "DP on the 4 validation worlds: " in out
    assert (run / CURVE_FILE).read_bytes()[:8] == PNG_MAGIC
    saved = yaml.safe_load((run / DP_FILE).read_text())
    assert (saved["validation_seed"], saved["validation_worlds"]) == (900_000, 4)
    assert f"{saved['search_efficiency_pct']:.1f} %" in out
    # --export: the policy folder, its manifest's training record, the curve beside it
    policy = tmp_path / "policy"
    args = ["train", "train_ppo_smoke", "--run-dir", str(tmp_path / "run2"), "--no-progress",
            "--total-env-steps", "128", "--export", str(policy)]
    assert main(args) == 0
    out = capsys.readouterr().out
    t = read_manifest(policy).training
    assert t.trainer == "ppo" and t.env_steps == 128 and "trained by ppo for 128 steps" in out
    assert (policy / CURVE_FILE).read_bytes()[:8] == PNG_MAGIC
    assert main([*args[:4], "--export", str(policy)]) == 2  # refused before training: it holds a policy
    assert "already holds an exported policy" in capsys.readouterr().err
    points = read_validation(run / VALIDATION_FILE)
    assert [p.env_steps for p in points] == [128, 256]  # every 2 updates of 64 steps
    assert 0 < points[0].wall_time_s < points[1].wall_time_s


def test_a_dp_level_outside_0_100_is_a_usage_error(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "train_ppo_smoke", "--run-dir", str(tmp_path), "--dp-level", "140"]) == 2
    assert "--dp-level must be a search efficiency in [0, 100] % or auto, got 140" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # refused before anything is written


def test_dp_on_the_validation_worlds_is_flown_once_per_set_of_worlds(tmp_path: Path) -> None:
    config = TrainConfig.from_yaml(shipped_config("train_ppo_smoke"))
    config = dataclasses.replace(config, run_dir=str(tmp_path),
                                 ppo=dataclasses.replace(config.ppo, validation_worlds=2))
    level = dp_on_validation_worlds(config)
    dp = validate_planner(lambda: make_planner("dp"), config.env, 2, 900_000)
    assert level == dp.search_efficiency_pct  # the same worlds and readings, deterministic
    rand = validate_planner(lambda: make_planner("random"), config.env, 2, 900_000)
    assert rand.worlds == 2 and 0.0 <= rand.search_efficiency_pct <= 100.0
    saved = yaml.safe_load((tmp_path / DP_FILE).read_text())
    (tmp_path / DP_FILE).write_text(yaml.safe_dump({**saved, "search_efficiency_pct": 12.5}))
    assert dp_on_validation_worlds(config) == 12.5  # kept for these worlds, not flown again
    other = {**saved, "validation_seed": 1, "search_efficiency_pct": 12.5}
    (tmp_path / DP_FILE).write_text(yaml.safe_dump(other))
    assert dp_on_validation_worlds(config) == level  # other worlds: flown again


@pytest.mark.slow  # one A3C worker process
def test_a3c_validates_when_asked_and_the_curve_is_drawn(tmp_path: Path) -> None:
    config = smoke_config(tmp_path / "run", workers=1, a3c_validation_every_updates=2)
    config = dataclasses.replace(config, ppo=dataclasses.replace(config.ppo, validation_worlds=3))
    result = train(config, progress=False)
    points = read_validation(tmp_path / "run" / VALIDATION_FILE)
    per_update = config.envs_per_worker * config.rollout_steps
    assert len(points) >= 2 and points[-1].env_steps == result.counters.env_steps  # ... and the end
    # every 2 updates, then the final network (possibly sooner after the last)
    assert all(b.env_steps - a.env_steps >= 2 * per_update for a, b in itertools.pairwise(points[:-1]))
    assert all(p.worlds == 3 for p in points)
    assert write_training_curve(tmp_path / "run") == tmp_path / "run" / CURVE_FILE


def test_training_imports_no_matplotlib() -> None:
    code = ("import sys, policies.train.a3c, policies.train.ppo, policies.train.curves; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
