"""A3C's workers as Ray actors: the same trainer scaled out over a Ray cluster (optional extra ``ray``).

Set ``ray_address`` in the training config (or ``companion train CONFIG --ray-address ADDR``):

* ``local``: start a private Ray instance on this machine with ``workers`` CPUs (for tests and
  for trying the path out; the process trainer is lighter on one machine);
* ``auto`` or ``HOST:PORT`` / ``ray://HOST:PORT``: join a running cluster (``ray start --head``
  on the head node, ``ray start --address=...`` on the others). Every node needs this package
  installed (``pip install -e '.[ray]'``).

Each actor (one CPU, one torch thread) owns a ``RolloutRunner`` -- exactly the worker of the
process trainer. The driver holds the global network and Adam's state (``Session``): it sends
an actor the current weights, the actor plays one rollout and returns its gradient, and the
driver applies each gradient as soon as it arrives (``ray.wait``, first come first served) and
hands that actor the new weights -- asynchronous A3C over the network instead of shared memory.
Weights and gradients travel as numpy arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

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
        self.model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in weights.items()})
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


def _weights(session: Session) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in session.model.state_dict().items()}


def run_ray(session: Session) -> TrainResult:
    """Train ``session`` with ``config.workers`` Ray actors (module docstring)."""
    ray = import_ray()
    config = session.config
    started_here = not ray.is_initialized()
    if started_here:
        if config.ray_address == "local":
            ray.init(num_cpus=config.workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=config.ray_address, log_to_driver=False)
    try:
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
    finally:
        if started_here:
            ray.shutdown()


def _drive(ray: Any, session: Session, actors: list[Any]) -> None:
    """Apply the actors' gradients as they arrive until the budget is reached."""
    config, o = session.config, session.config.optim
    params = list(session.model.parameters())
    weights = ray.put(_weights(session))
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
            weights = ray.put(_weights(session))
            pending[actors[worker].gradients.remote(weights)] = worker
