"""The trainers' workers as Ray actors: the same trainers scaled out over a Ray cluster (optional
extra ``ray``).

Set ``ray_address`` in the training config (or ``companion train CONFIG --ray-address ADDR``):

* ``local``: start a private Ray instance on this machine with one CPU per actor (for tests and
  for trying the path out; the process trainer is lighter on one machine);
* ``auto`` or ``HOST:PORT`` / ``ray://HOST:PORT``: join a running cluster (``ray start --head``
  on the head node, ``ray start --address=...`` on the others). Every node needs this package
  installed (``pip install -e '.[ray]'``).

``ray_session`` attaches (or starts) the session for a run and ends it when the run ends.

A3C (``RayWorker``, ``run_ray``): each actor (one CPU, one torch thread) owns a ``RolloutRunner``
-- exactly the worker of the process trainer. The driver holds the global network and Adam's
state (``Session``): it sends an actor the current weights, the actor plays one rollout and
returns its gradient, and the driver applies each gradient as soon as it arrives (``ray.wait``,
first come first served) and hands that actor the new weights -- asynchronous A3C over the
network instead of shared memory.

PPO (``PPORolloutActor``, ``RayRollouts``): ``ppo.rollout_workers`` actors (one CPU, one torch
thread each), each a ``policies.train.ppo_rollout.PPOCollector`` over its share of
``ppo.num_envs`` worlds -- exactly the collector the PPO trainer runs in its own process without
Ray. Each update the learner puts its weights into the object store once, every actor loads them
and plays one rollout, and the learner concatenates the rollouts (synchronous PPO).

Weights and gradients travel as numpy arrays, PPO's rollouts as the tensors they are.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch

from policies.env_config import EnvConfig
from policies.networks import PolicyNet
from policies.train.checkpoint import build_model
from policies.train.config import TrainConfig
from policies.train.ppo_rollout import PPOCollector, PPORollout, concat_rollouts
from policies.train.rollout import UpdateStats
from policies.train.session import Session, TrainResult, budget_reached, current_lr
from policies.train.shared_adam import adam_step


class RayWorker:
    """One A3C worker (wrapped with ``ray.remote`` by ``run_ray``; importable without Ray)."""

    def __init__(self, config_dict: dict[str, Any], index: int, seed: int) -> None:
        from policies.batched_env import BatchedSearchEnv
        from policies.train.checkpoint import build_model
        from policies.train.config import TrainConfig
        from policies.train.rollout import RolloutRunner

        torch.set_num_threads(1)
        torch.manual_seed(seed)
        config = TrainConfig.from_dict(config_dict)
        self.index = index
        self.model = build_model(config)
        env = BatchedSearchEnv(config.envs_per_worker, config.env)
        self.runner = RolloutRunner(env, self.model, config.loss, config.rollout_steps, seed,
                                    config.optim.grad_clip_norm)

    def gradients(self, weights: dict[str, np.ndarray]) -> tuple[list[np.ndarray], UpdateStats]:
        """Load the global weights, play one rollout; returns its gradient and statistics."""
        _load(self.model, weights)
        grads, stats = self.runner.gradients()
        return [g.detach().numpy().copy() for g in grads], stats


def import_ray() -> Any:
    """The ray module, or ValueError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError("ray_address is set but Ray is not installed: pip install -e '.[ray]' "
                         "(or leave ray_address null to train with local processes)") from None
    return ray


def _weights(model: PolicyNet) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in model.state_dict().items()}


def _load(model: PolicyNet, weights: dict[str, np.ndarray]) -> None:
    model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in weights.items()})


@contextmanager
def ray_session(address: str | None, num_cpus: int) -> Iterator[Any]:
    """The ray module with a session attached for the block (None and nothing else for address
    None): a private instance of ``num_cpus`` CPUs for "local", else the cluster at ``address``;
    shut down when the block ends, however it ends, unless it was attached before."""
    if address is None:
        yield None
        return
    ray = import_ray()
    started_here = not ray.is_initialized()
    try:
        if started_here:
            if address == "local":  # always a new instance, never a cluster `ray start` runs here
                ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
        yield ray
    finally:
        if started_here:
            ray.shutdown()


def run_ray(session: Session) -> TrainResult:
    """Train ``session`` with ``config.workers`` Ray actors (module docstring)."""
    config = session.config
    with ray_session(config.ray_address, config.workers) as ray:
        actor_cls = ray.remote(num_cpus=1)(RayWorker)
        actors = [actor_cls.remote(config.to_dict(), i, session.seed_of(i)) for i in range(config.workers)]
        try:
            session.monitor  # noqa: B018 (opens the logs while the actors start up)
            _drive(ray, session, actors)
            if config.a3c_validation_every_updates > 0:
                session.validate_and_log(session.model)
        except BaseException:
            session.finish(session.save())
            raise
        return session.finish(session.save())


def _drive(ray: Any, session: Session, actors: list[Any]) -> None:
    """Apply the actors' gradients as they arrive until the budget is reached."""
    config, o = session.config, session.config.optim
    params = list(session.model.parameters())
    weights = ray.put(_weights(session.model))
    pending = {actors[i].gradients.remote(weights): i for i in range(len(actors))}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        worker = pending.pop(ready[0])
        try:
            grads, stats = ray.get(ready[0])
        except Exception as exc:
            raise RuntimeError(f"A3C Ray worker {worker} failed: {exc}") from None
        c = session.counters
        if budget_reached(config, c.env_steps, c.episodes):
            continue
        lr = current_lr(config, c.env_steps)
        adam_step(params, [torch.from_numpy(np.array(g)) for g in grads], session.adam, lr, o.betas, o.eps)
        session.on_update(worker, stats, c.env_steps + stats.env_steps, c.updates + 1,
                          c.episodes + len(stats.episodes), lr)
        if session.checkpoint_due():
            session.save()
        if session.validation_due():
            session.validate_and_log(session.model)  # the driver owns the global network
        if not budget_reached(config, c.env_steps, c.episodes):
            weights = ray.put(_weights(session.model))
            pending[actors[worker].gradients.remote(weights)] = worker


class PPORolloutActor:
    """One PPO rollout worker (wrapped with ``ray.remote`` by ``RayRollouts``; importable without
    Ray): a ``PPOCollector`` of ``num_envs`` worlds with its own network, seed and generator."""

    def __init__(self, config_dict: dict[str, Any], num_envs: int, seed: int) -> None:
        torch.set_num_threads(1)
        torch.manual_seed(seed)
        config = TrainConfig.from_dict(config_dict)
        self.model = build_model(config)
        self.collector = PPOCollector(config, self.model, num_envs, seed, torch.Generator().manual_seed(seed))

    def start(self, env: EnvConfig | None) -> None:
        """A fresh batch in ``env`` (a drawn scenario) or the run's environment."""
        self.collector.start(env)

    def collect(self, weights: dict[str, np.ndarray]) -> PPORollout:
        """Load the learner's weights, play one rollout."""
        _load(self.model, weights)
        return self.collector.collect()


class RayRollouts:
    """A PPO run's rollout workers as Ray actors (module docstring): worker i gets
    ``num_envs / len(seeds)`` worlds and ``seeds[i]``; ``model`` is the learner's network, whose
    weights each ``collect`` broadcasts."""

    def __init__(self, ray: Any, config: TrainConfig, model: PolicyNet, seeds: list[int]) -> None:
        self.ray, self.model = ray, model
        actor_cls = ray.remote(num_cpus=1)(PPORolloutActor)
        rows = config.ppo.num_envs // len(seeds)
        self.actors = [actor_cls.remote(config.to_dict(), rows, seed) for seed in seeds]

    def _get(self, refs: list[Any]) -> list[Any]:
        out = []
        for i, ref in enumerate(refs):
            try:
                out.append(self.ray.get(ref))
            except self.ray.exceptions.RayError as exc:
                raise RuntimeError(f"PPO Ray rollout worker {i} failed: {exc}") from None
        return out

    def start(self, env: EnvConfig | None) -> None:
        self._get([a.start.remote(env) for a in self.actors])

    def collect(self) -> PPORollout:
        weights = self.ray.put(_weights(self.model))
        return concat_rollouts(self._get([a.collect.remote(weights) for a in self.actors]))

    def close(self) -> None:
        for actor in self.actors:
            self.ray.kill(actor)
        self.actors = []
