"""The same trainer with its workers as Ray actors (optional extra ``ray``): a tiny local run."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import pytest

from policies.train.a3c import train
from policies.train.checkpoint import load_checkpoint
from tests.policies.train.conftest import smoke_config

HAS_RAY = importlib.util.find_spec("ray") is not None


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.skipif(not HAS_RAY, reason="ray is not installed (optional extra: pip install -e '.[ray]')")
def test_tiny_run_on_local_ray_actors(tmp_path: Path) -> None:
    config = smoke_config(tmp_path / "run", ray_address="local")
    result = train(config, progress=False)
    ckpt = load_checkpoint(result.checkpoint)
    assert ckpt.counters.env_steps >= config.total_env_steps
    assert ckpt.counters.updates == ckpt.counters.env_steps // config.env_steps_per_update
    assert int(ckpt.adam["step"]) == ckpt.counters.updates
    assert (tmp_path / "run" / "episodes.csv").read_text().count("\n") > 1
    resumed = train(dataclasses.replace(config, total_env_steps=2 * config.total_env_steps), resume=True,
                    progress=False)
    assert resumed.counters.starts == 2 and resumed.counters.updates > ckpt.counters.updates


@pytest.mark.skipif(HAS_RAY, reason="ray is installed: the missing-ray message cannot be shown")
def test_ray_address_without_ray_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"Ray is not installed: pip install -e '\.\[ray\]'"):
        train(smoke_config(tmp_path / "run", ray_address="local"), progress=False)
    assert not (tmp_path / "run").exists()
