"""The learning-rate schedule: a pure function of the global environment-step counter.

Given ``lr``, ``lr_final``, ``warmup_env_steps`` = W and the run's ``total_env_steps`` = S::

    s < W:   lr_final + (lr - lr_final) * s / W                    (linear warm-up)
    s >= W:  p = min(1, (s - W) / (S - W))
             linear:   lr + (lr_final - lr) * p
             cosine:   lr_final + (lr - lr_final) * (1 + cos(pi * p)) / 2
             constant: lr

so the rate never leaves [lr_final, lr] and reaches lr_final exactly at the end of the run (and
stays there if the run is extended). Because it depends only on the step counter, which a
checkpoint stores, a resumed run continues the same curve. (The reference implementation's
schedule collapsed to ~2e-8 after one episode.)
"""

from __future__ import annotations

import math

SCHEDULES = ("linear", "cosine", "constant")


def lr_at(schedule: str, lr: float, lr_final: float, warmup_env_steps: int, total_env_steps: int,
          env_steps: int) -> float:
    """The learning rate after ``env_steps`` environment steps (module docstring)."""
    if schedule not in SCHEDULES:
        raise ValueError(f"unknown lr schedule {schedule!r} (known: {', '.join(SCHEDULES)})")
    if not 0 <= warmup_env_steps < total_env_steps:
        raise ValueError(f"need 0 <= warmup_env_steps ({warmup_env_steps}) < total_env_steps "
                         f"({total_env_steps})")
    s = max(int(env_steps), 0)
    if s < warmup_env_steps:
        return lr_final + (lr - lr_final) * s / warmup_env_steps
    p = min(1.0, (s - warmup_env_steps) / (total_env_steps - warmup_env_steps))
    if schedule == "linear":
        return lr + (lr_final - lr) * p
    if schedule == "cosine":
        return lr_final + (lr - lr_final) * 0.5 * (1.0 + math.cos(math.pi * p))
    return lr
