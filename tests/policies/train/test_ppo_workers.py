"""PPO's rollout workers (policies.train.ppo_rollout, policies.ray_workers.RayRollouts), without Ray:
one worker in the learner's process is the run from before the collection was factored out, a Ray
actor's class collects exactly what the in-process collector does, and the learner's K-actor path
(driven through an in-process stand-in for the ray module) concatenates every worker's rows and
rebuilds every worker on the scenario it draws. The run on a real local Ray instance is in
test_ray.py."""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch

from policies.env_config import ScenarioConfig
from policies.ray_workers import PPORolloutActor, _weights
from policies.train.checkpoint import build_model, load_checkpoint
from policies.train.config import TrainConfig, shipped_config
from policies.train.ppo import PPOTrainer, train_ppo
from policies.train.ppo_rollout import SEED_STRIDE, PPOCollector, PPORollout, concat_rollouts
from policies.train.session import Session, worker_seed

SCENARIO = ScenarioConfig(enabled=True, rows_min=20, rows_max=28, cols_min=20, cols_max=36, no_fly_max=2,
                          altitude_min_m=9.0, altitude_max_m=11.0, coverage_min=0.1, coverage_max=0.15)


def ppo_smoke(run_dir: Path, **changes: Any) -> TrainConfig:
    config = TrainConfig.from_yaml(shipped_config("train_ppo_smoke"))
    return dataclasses.replace(config, run_dir=str(run_dir), **changes)


def with_ppo(config: TrainConfig, **changes: Any) -> TrainConfig:
    return dataclasses.replace(config, ppo=dataclasses.replace(config.ppo, **changes))


def with_scenarios(config: TrainConfig) -> TrainConfig:
    config = dataclasses.replace(config, env=dataclasses.replace(config.env, scenario=SCENARIO))
    return with_ppo(config, scenario_every_updates=1)


@pytest.fixture
def torch_threads() -> Iterator[None]:
    """An actor sets one torch thread for its process: give the test process its count back."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


# Recorded with the PPO trainer as it was before the rollout collection was factored out into
# PPOCollector (commit 3deb4b9): the smoke config, 3 updates of 8 x 8 steps, validated after each.
# Per run: the validation rows (search efficiency %, coverage %), the episodes finished, and the
# sums of Adam's first moments' magnitudes and of its second moments after the last update. On the
# machine that recorded them the factored trainer reproduces them bit for bit (the checkpoints'
# tensors compared with torch.equal); the tolerance only admits another CPU's rounding.
BEFORE = {
    "plain": ([("9.87", "15.81"), ("5.45", "12.36"), ("9.96", "16.33")], 17,
              1207.4325205137807, 39.82060451368559),
    "scenario": ([("10.39", "14.44"), ("7.44", "11.47"), ("10.39", "10.44")], 33,
                 1346.112878268941, 49.57203251629686),
}


@pytest.mark.parametrize("variant", sorted(BEFORE))
def test_one_worker_in_process_is_the_run_from_before_the_workers(tmp_path: Path, variant: str) -> None:
    config = with_ppo(ppo_smoke(tmp_path / "run", total_env_steps=192), validation_every_updates=1)
    if variant == "scenario":  # the learner draws each scenario, the collector rebuilds on it
        config = with_scenarios(config)
    result = train_ppo(config, progress=False)
    ckpt = load_checkpoint(result.checkpoint)
    with (tmp_path / "run" / "validation.csv").open(newline="") as f:
        curve = [(r["search_efficiency_pct"], r["coverage_pct"]) for r in csv.DictReader(f)]
    rows, episodes, first, second = BEFORE[variant]
    assert curve == rows and ckpt.counters.episodes == episodes and ckpt.counters.env_steps == 192
    assert sum(float(m.double().abs().sum()) for m in ckpt.adam["exp_avg"]) == pytest.approx(first, rel=1e-5)
    assert sum(float(v.double().sum()) for v in ckpt.adam["exp_avg_sq"]) == pytest.approx(second, rel=1e-5)


def _same(a: PPORollout, b: PPORollout) -> None:
    assert a.obs.keys() == b.obs.keys() and all(torch.equal(a.obs[k], b.obs[k]) for k in a.obs)
    for name in PPORollout._fields:
        if name not in ("obs", "episodes"):
            assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert a.episodes == b.episodes


def test_a_ray_actor_collects_what_the_in_process_collector_does(tmp_path: Path, torch_threads: None) -> None:
    """The actor class (plain Python here) and the collector the learner runs in its process give
    the same rollouts from the same seed and weights, the weights changed between rollouts."""
    config = ppo_smoke(tmp_path / "run", rollout_steps=12)  # episodes of ~8 decisions end inside
    seed = worker_seed(config, 1, 0)
    actor = PPORolloutActor(config.to_dict(), 4, seed)
    actor.start(None)
    model = build_model(config)
    collector = PPOCollector(config, model, 4, seed, torch.Generator().manual_seed(seed))
    collector.start(None)
    for _ in range(2):
        with torch.no_grad():
            for p in model.parameters():
                p.add_(0.01 * torch.randn_like(p))
        mine = collector.collect()
        theirs = actor.collect(_weights(model))
        _same(mine, theirs)
    assert mine.episodes and float(mine.state0.abs().sum()) > 0.0  # episodes ended, a state was carried
    assert mine.actions.shape == (12, 4) and mine.state0.shape[0] == 4 and mine.bootstrap.shape == (4,)


def test_concatenated_rollouts_keep_each_workers_rows_in_order(tmp_path: Path) -> None:
    config = ppo_smoke(tmp_path / "run")
    model = build_model(config)
    parts = []
    for worker in range(2):
        seed = worker_seed(config, worker, 0)
        c = PPOCollector(config, model, 3, seed, torch.Generator().manual_seed(seed))
        c.start(None)
        parts.append(c.collect())
    whole = concat_rollouts(parts)
    assert whole.actions.shape == (config.rollout_steps, 6) and whole.state0.shape[0] == 6
    assert torch.equal(whole.values[:, 3:], parts[1].values)
    assert torch.equal(whole.bootstrap[:3], parts[0].bootstrap)
    assert all(torch.equal(whole.obs[k][:, :3], parts[0].obs[k]) for k in whole.obs)
    assert whole.episodes == parts[0].episodes + parts[1].episodes
    assert concat_rollouts(parts[:1]) is parts[0]


class _Remote:
    """An actor method's ``.remote``: called at once, its result is the "object ref"."""

    def __init__(self, method: Any) -> None:
        self.remote = method


class _Handle:
    def __init__(self, instance: Any) -> None:
        self.instance = instance

    def __getattr__(self, name: str) -> _Remote:
        return _Remote(getattr(self.instance, name))


class InProcessRay:
    """The few calls of the ray module RayRollouts makes, run in this process (a test double)."""

    class exceptions:  # noqa: N801 (the module's name)
        RayError = RuntimeError

    def __init__(self) -> None:
        self.handles: list[_Handle] = []
        self.puts = 0
        self.killed = 0

    def remote(self, **_: Any) -> Any:
        def wrap(cls: type) -> Any:
            ray = self

            class Actor:
                @staticmethod
                def remote(*args: Any) -> _Handle:
                    handle = _Handle(cls(*args))
                    ray.handles.append(handle)
                    return handle
            return Actor
        return wrap

    def put(self, value: Any) -> Any:
        self.puts += 1
        return value

    def get(self, ref: Any) -> Any:
        return ref

    def kill(self, handle: _Handle) -> None:
        self.killed += 1


def _grids(ray: InProcessRay) -> set[tuple[int, ...]]:
    return {h.instance.collector.env.rows.prior.shape for h in ray.handles}


def test_the_learner_concatenates_every_workers_rows(tmp_path: Path, torch_threads: None) -> None:
    config = with_ppo(ppo_smoke(tmp_path / "run", total_env_steps=128, ray_address="local"), num_envs=4,
                      rollout_workers=2)
    session = Session(config, None, progress=False)
    ray = InProcessRay()
    trainer = PPOTrainer(session, ray)
    assert [h.instance.collector.n for h in ray.handles] == [2, 2]
    # each worker's own seed stream (worker_seed of its index), advanced past its first batch
    assert [h.instance.collector.env_seed for h in ray.handles] == [
        worker_seed(config, i, 0) + 2 * SEED_STRIDE for i in range(2)]
    r, _ = trainer.collect()
    assert r.actions.shape == (config.rollout_steps, 4) and ray.puts == 1  # one broadcast per rollout
    trainer.run()
    trainer.close()
    c = session.counters
    assert c.env_steps == 128 and c.updates == 128 // (4 * config.rollout_steps)  # 32 steps per update
    assert int(session.adam.step) == c.updates * config.ppo.epochs * config.ppo.minibatches
    assert ray.puts == 1 + c.updates and ray.killed == 2


def test_every_worker_rebuilds_on_the_scenario_the_learner_draws(tmp_path: Path, torch_threads: None) -> None:
    config = with_scenarios(with_ppo(ppo_smoke(tmp_path / "run", total_env_steps=192, ray_address="local"),
                                     num_envs=4, rollout_workers=2))
    ray = InProcessRay()
    trainer = PPOTrainer(Session(config, None, progress=False), ray)
    first = _grids(ray)
    assert len(first) == 1, "both workers play the first drawn area"
    trainer.run()
    last = _grids(ray)
    assert len(last) == 1 and last != first, "both moved to the same new area"


def test_rollout_workers_config() -> None:
    base = {"algo": "ppo", "ppo": {"num_envs": 8, "minibatches": 2}}
    with pytest.raises(ValueError, match=r"^ppo: rollout_workers \(3\) must divide num_envs \(8\)[^\n]*$"):
        TrainConfig.from_dict({**base, "ray_address": "local", "ppo": {**base["ppo"], "rollout_workers": 3}})
    with pytest.raises(ValueError, match=r"^ppo\.rollout_workers: 2 rollout workers are Ray actors: set "
                                         r"ray_address[^\n]*$"):
        TrainConfig.from_dict({**base, "ppo": {**base["ppo"], "rollout_workers": 2}})
    with pytest.raises(ValueError, match=r"ppo\.rollout_workers: must be >= 1, got 0"):
        TrainConfig.from_dict({**base, "ppo": {**base["ppo"], "rollout_workers": 0}})
    config = TrainConfig.from_dict({**base, "ray_address": "auto",
                                    "ppo": {**base["ppo"], "rollout_workers": 4}})
    assert config.ppo.rollout_workers == 4 and TrainConfig.from_dict(config.to_dict()) == config
    assert TrainConfig.from_dict({**base, "ray_address": "local"}).ppo.rollout_workers == 1  # one actor
    # A3C ignores the ppo section's workers (its own are `workers`)
    assert TrainConfig.from_dict({"ppo": {"rollout_workers": 2}}).algo == "a3c"
