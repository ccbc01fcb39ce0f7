"""A3C (Mnih et al. 2016) for the learned planner: asynchronous workers, one shared global network.

``train(config)`` is ``companion train CONFIG``. It reads top to bottom:

1. Seeding: ``torch.manual_seed(config.seed)`` initialises the global network; worker i seeds
   its environments and its action sampling with a seed derived from (seed, i, start number).
2. The global network and Adam's moments (``policies.train.shared_adam``) are put in shared
   memory; ``workers`` processes (``torch.multiprocessing``, spawn, one torch thread each) each
   own a ``BatchedSearchEnv`` of ``envs_per_worker`` worlds and a local copy of the network.
3. Each worker loops: copy the global weights, play ``rollout_steps`` decisions in its worlds,
   compute the gradient of the A3C loss on its own rollout (``policies.train.rollout``), then,
   holding the optimizer lock, apply one Adam step of that gradient to the global network at the
   learning rate the schedule gives for the global step count, and advance the counters.
4. The main process only logs (``policies.train.monitor``), checkpoints
   (``policies.train.checkpoint``) and, with ``a3c_validation_every_updates`` set, validates a
   copy of the global network (``policies.train.validation``, into validation.csv) until
   ``total_env_steps`` (or ``max_episodes``) is reached.

With ``ray_address`` set, the same workers run as Ray actors (``policies.ray_workers``) and the
driver applies their gradients. The state both drivers (and the PPO trainer) share, ``Session``,
lives in ``policies.train.session``.

Determinism: with one worker a run is exactly reproducible from its seed. With several, each
worker's worlds and samples are still fixed by the seed, but the order in which their updates
reach the global network depends on timing, so runs agree statistically, not bit for bit.
The lock makes each update (and each weight copy) atomic; a worker's gradient may be a few
updates stale, as in A3C.
"""

from __future__ import annotations

import os
import queue
import signal
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import torch
import torch.multiprocessing as mp

from policies.networks import PolicyNet
from policies.ray_workers import import_ray, run_ray
from policies.train.checkpoint import Counters, build_model
from policies.train.config import TrainConfig
from policies.train.session import (
    Session,
    TrainResult,
    budget_reached,
    current_lr,
    resume_checkpoint,
    stop_on_sigterm,
)
from policies.train.shared_adam import AdamState, adam_step


def train(config: TrainConfig, resume: Path | str | bool | None = None, progress: bool = True) -> TrainResult:
    """Run (or resume) training; resume = a checkpoint path, or True for the run_dir's latest.

    Raises ValueError (nothing written) when resuming is impossible or the run_dir already holds
    another run; RuntimeError naming the worker if a worker fails. Ctrl-C stops the workers,
    saves a checkpoint and re-raises KeyboardInterrupt.
    """
    path = resume_checkpoint(config, resume)
    if config.ray_address is not None:
        import_ray()  # fails before anything is written when Ray is missing
        return run_ray(Session(config, path, progress))
    return _run_processes(Session(config, path, progress))


class _Shared:
    """Counters in shared memory (guarded by the optimizer lock)."""

    def __init__(self, ctx: Any, counters: Counters) -> None:
        self.env_steps = ctx.Value("q", counters.env_steps, lock=False)
        self.updates = ctx.Value("q", counters.updates, lock=False)
        self.episodes = ctx.Value("q", counters.episodes, lock=False)


def _run_processes(session: Session) -> TrainResult:
    config = session.config
    ctx = mp.get_context("spawn")
    session.model.share_memory()
    session.adam.share_memory()
    lock, stop, messages = ctx.Lock(), ctx.Event(), ctx.Queue()
    shared = _Shared(ctx, session.counters)
    procs = [ctx.Process(target=_worker_main, name=f"a3c-worker-{i}", daemon=True,
                         args=(i, config.to_dict(), session.model, session.adam, lock, shared, messages, stop,
                               session.seed_of(i)))
             for i in range(config.workers)]
    for p in procs:
        p.start()
    previous = stop_on_sigterm()
    try:
        session.monitor  # noqa: B018 (opens the logs while the workers start up)
        _drain(session, procs, messages, lock)
    except BaseException:
        stop.set()
        _join(procs)
        _save_locked(session, lock)
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    _join(procs)
    if session.config.a3c_validation_every_updates > 0:
        _validate_snapshot(session, lock)  # the curve's last point: the final network
    return _save_locked(session, lock)


def _save_locked(session: Session, lock: Any) -> TrainResult:
    """Final checkpoint and summary (the lock is normally free once the workers have exited)."""
    got = lock.acquire(timeout=10.0)
    try:
        path = session.save()
    finally:
        if got:
            lock.release()
    return session.finish(path)


def _drain(session: Session, procs: list[Any], messages: Any, lock: Any) -> None:
    """Consume worker messages until every worker is done; RuntimeError if one fails."""
    done: set[int] = set()
    while len(done) < len(procs):
        try:
            msg = messages.get(timeout=1.0)
        except queue.Empty:
            dead = [i for i, p in enumerate(procs) if i not in done and not p.is_alive()]
            if dead and messages.empty():
                raise RuntimeError(f"A3C worker {dead[0]} exited (code {procs[dead[0]].exitcode}) "
                                   "without reporting") from None
            continue
        kind, worker = msg[0], msg[1]
        if kind == "error":
            raise RuntimeError(f"A3C worker {worker} failed:\n{msg[2]}")
        if kind == "done":
            done.add(worker)
            continue
        _, _, stats, (env_steps, updates, episodes), lr = msg
        session.on_update(worker, stats, env_steps, updates, episodes, lr)
        if session.checkpoint_due():
            with lock:
                session.save()
        if session.validation_due():
            _validate_snapshot(session, lock)


def _validate_snapshot(session: Session, lock: Any) -> None:
    """Validate a copy of the global network taken under the lock (the workers go on training)."""
    snapshot = build_model(session.config)
    with lock:
        snapshot.load_state_dict(session.model.state_dict())
    session.validate_and_log(snapshot)


def _join(procs: list[Any], timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.terminate()
            p.join(5.0)


def _worker_main(index: int, config_dict: dict[str, Any], global_model: PolicyNet, adam: AdamState, lock: Any,
                 shared: _Shared, messages: Any, stop: Any, seed: int) -> None:
    """A worker process: rollouts, gradients, locked updates of the global network (module docstring)."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process stops the workers on Ctrl-C
        _exit_with_parent()
        torch.set_num_threads(1)
        _worker_loop(index, TrainConfig.from_dict(config_dict), global_model, adam, lock, shared, messages,
                     stop, seed)
        messages.put(("done", index))
    except BaseException:
        messages.put(("error", index, traceback.format_exc()))


def _exit_with_parent(poll_s: float = 2.0) -> None:
    """A daemon thread that ends this worker when the main process is gone (killed with SIGKILL,
    say): a worker left running would go on training into a shared network nobody reads."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(3)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _worker_loop(index: int, config: TrainConfig, global_model: PolicyNet, adam: AdamState, lock: Any,
                 shared: _Shared, messages: Any, stop: Any, seed: int) -> None:
    from policies.batched_env import BatchedSearchEnv
    from policies.train.rollout import RolloutRunner

    torch.manual_seed(seed)
    env = BatchedSearchEnv(config.envs_per_worker, config.env)
    local = build_model(config)
    runner = RolloutRunner(env, local, config.loss, config.rollout_steps, seed, config.optim.grad_clip_norm)
    params = list(global_model.parameters())
    o = config.optim
    while not stop.is_set():
        with lock:
            local.load_state_dict(global_model.state_dict())
        grads, stats = runner.gradients()
        with lock:
            if budget_reached(config, shared.env_steps.value, shared.episodes.value):
                break
            lr = current_lr(config, shared.env_steps.value)
            adam_step(params, grads, adam, lr, o.betas, o.eps)
            shared.env_steps.value += stats.env_steps
            shared.updates.value += 1
            shared.episodes.value += len(stats.episodes)
            after = (shared.env_steps.value, shared.updates.value, shared.episodes.value)
        messages.put(("update", index, stats, after, lr))
        if budget_reached(config, after[0], after[2]):
            stop.set()
