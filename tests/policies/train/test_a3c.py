"""A3C end to end: a tiny 2-worker run (checkpoint, TensorBoard), resumed through the CLI, exported,
and the refusals that protect a run directory."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

from companion.cli import main
from companion.planners.learned import load_policy
from policies.train.a3c import train
from policies.train.checkpoint import load_checkpoint
from policies.train.monitor import EPISODE_FIELDS, curves_markdown
from policies.train.rollout import UpdateStats
from policies.train.session import Session, current_lr, worker_seed
from tests.policies.train.conftest import REPO, smoke_config


def _companion(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "companion", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=240)


def _tb_tags(folder: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return set(acc.Tags()["scalars"])


@pytest.mark.slow
@pytest.mark.integration
def test_tiny_run_checkpoints_logs_resumes_and_exports(tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = train(smoke_config(run), progress=False)
    first = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert result.checkpoint.parent == first.path.parent and result.counters == first.counters
    assert first.counters.env_steps >= 256 and first.counters.updates == first.counters.env_steps // 32
    assert first.counters.starts == 1 and int(first.adam["step"]) == first.counters.updates
    tags = {"episode/return", "episode/search_efficiency_pct", "loss/total", "loss/valid", "train/lr"}
    assert tags <= _tb_tags(run / "tb")
    assert (run / "episodes.csv").read_text().count("\n") > 1
    assert yaml.safe_load((run / "summary.yaml").read_text())["updates"] == first.counters.updates
    assert "| env steps | episodes | return |" in (run / "curves.md").read_text()

    out = _companion("train", "train_smoke", "--run-dir", str(run), "--no-progress", "--resume",
                     "--total-env-steps", "512")
    assert out.returncode == 0, out.stderr
    assert "checkpoint:" in out.stdout and "export it:" in out.stdout
    second = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert second.counters.starts == 2
    assert second.counters.env_steps >= 512 and second.counters.updates > first.counters.updates
    assert int(second.adam["step"]) == second.counters.updates, "Adam's state continued across the resume"
    assert second.counters.wall_time_s > first.counters.wall_time_s

    assert main(["export", str(run), "-o", str(tmp_path / "policy")]) == 0
    policy = load_policy(tmp_path / "policy")
    assert policy.recurrent and policy.manifest.data["training"]["updates"] == second.counters.updates


def test_resume_restores_weights_optimizer_counters_and_lr(gru_checkpoint: Path, tmp_path: Path) -> None:
    ckpt = load_checkpoint(gru_checkpoint)
    config = dataclasses.replace(ckpt.config, run_dir=str(tmp_path / "resumed"), total_env_steps=10_000)
    session = Session(config, gru_checkpoint, progress=False)
    assert session.counters.env_steps == ckpt.counters.env_steps > 0 and session.counters.starts == 2
    assert session.lr == pytest.approx(current_lr(config, ckpt.counters.env_steps))
    assert session.lr < config.optim.lr, "the schedule continues from the saved step count, not from 0"
    assert all(torch.equal(session.model.state_dict()[k], v) for k, v in ckpt.model.items())
    assert int(session.adam.step) == int(ckpt.adam["step"]) == ckpt.counters.updates
    assert session.seed_of(0) != worker_seed(config, 0, 0), "a resumed start draws fresh worlds"


def test_updates_arriving_out_of_order_do_not_roll_the_counters_back(tmp_path: Path) -> None:
    """Two workers' messages reach the main process through separate feeder threads: worker 1's
    update 8 can be read before worker 0's update 7. The counters the final checkpoint is saved
    with stay at the newest update (CI once saved 224 steps / 7 updates after 8 were applied)."""
    session = Session(smoke_config(tmp_path / "run"), None, progress=False)
    try:
        stats = UpdateStats(32, (), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        session.on_update(1, stats, 256, 8, 23, 1e-4)
        session.on_update(0, stats, 224, 7, 21, 2e-4)
        c = session.counters
        assert (c.env_steps, c.updates, c.episodes) == (256, 8, 23) and session.lr == 1e-4
        session.on_update(0, stats, 288, 9, 25, 5e-5)
        assert (c.env_steps, c.updates, c.episodes) == (288, 9, 25) and session.lr == 5e-5
    finally:
        session.monitor.close(session.lr)


def test_curves_table_bins_the_episodes(tmp_path: Path) -> None:
    path = tmp_path / "episodes.csv"
    header = ",".join(EPISODE_FIELDS)
    data = ((100, 1.0, 10.0), (150, 3.0, 30.0), (1000, 9.0, 90.0))
    rows = [f"{s},0,{r},{e},10.0,20.0,5,1,10" for s, r, e in data]
    path.write_text("\n".join([header, *rows]) + "\n")
    table = curves_markdown(path, bins=2)
    assert "| 0-500 | 2 | 2.00 | 20.0 |" in table and "| 500-1000 | 1 | 9.00 | 90.0 |" in table


def test_a_run_dir_with_checkpoints_is_not_overwritten(gru_checkpoint: Path) -> None:
    config = smoke_config(gru_checkpoint.parents[1])
    with pytest.raises(ValueError, match="already holds a run's checkpoints"):
        Session(config, None, progress=False)


def test_resume_refuses_another_network_or_environment(gru_checkpoint: Path, tmp_path: Path) -> None:
    config = smoke_config(tmp_path / "new")
    other = dataclasses.replace(config, network=dataclasses.replace(config.network, core_size=48))
    with pytest.raises(ValueError, match=r"network section differs .*core_size"):
        train(other, resume=gru_checkpoint, progress=False)
    other_env = dataclasses.replace(config, env=dataclasses.replace(config.env, sample_dt_s=0.2))
    with pytest.raises(ValueError, match=r"env section differs .*sample_dt_s"):
        train(other_env, resume=gru_checkpoint, progress=False)
    with pytest.raises(ValueError, match="nothing to resume"):
        train(config, resume=True, progress=False)
    assert not (tmp_path / "new").exists()


def test_cli_errors_name_the_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", str(tmp_path / "missing.yaml")]) == 2
    assert "no training config" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("workers: 2\noptim: {lr: -1.0}\n")
    assert main(["train", str(bad)]) == 2
    assert "bad.yaml: optim.lr: must be > 0, got -1.0" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "none.pt"), "-o", str(tmp_path / "out")]) == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_cli_overrides_are_validated(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "train_smoke", "--workers", "0"]) == 2
    assert "workers" in capsys.readouterr().err


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


@pytest.mark.slow
@pytest.mark.integration
def test_sigterm_stops_the_workers_and_saves_a_checkpoint(tmp_path: Path) -> None:
    """`kill PID` of a training run: it used to kill only the main process and leave its workers
    training on, orphaned; now the run stops like Ctrl-C, saves, and its workers exit."""
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "companion", "train", "train_smoke", "--run-dir", str(run),
                             "--no-progress", "--total-env-steps", "100000000"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        csv = run / "episodes.csv"
        while time.monotonic() < deadline and proc.poll() is None:
            if csv.exists() and csv.read_text().count("\n") > 2:
                break
            time.sleep(0.5)
        workers = _children(proc.pid)
        assert proc.poll() is None and workers, "the run should be training"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0, "an interrupted run does not claim success"
    assert (run / "checkpoints" / "latest.pt").exists(), err
    time.sleep(1.0)
    alive = []
    for pid in workers:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(pid)
    assert not alive, f"workers {alive} outlived the run"
    assert load_checkpoint(run / "checkpoints" / "latest.pt").counters.env_steps > 0
