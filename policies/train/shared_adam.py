"""Adam whose state lives in tensors that several processes can share (A3C's global optimizer).

``torch.optim.Adam`` keeps its moments in per-process Python state keyed by parameter objects,
which does not survive being handed to spawned worker processes. ``AdamState`` is the same
state as plain tensors (moved to shared memory with ``share_memory()``), and ``adam_step`` is
Adam's update (Kingma & Ba, with bias correction, no weight decay: exactly what
``torch.optim.Adam`` computes, tested against it) applied in place to the global parameters.
Callers serialise steps with a lock; the workers compute their gradients without it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor


@dataclass
class AdamState:
    """Adam's moments per parameter and the step count (a 1-element int64 tensor)."""

    exp_avg: list[Tensor]
    exp_avg_sq: list[Tensor]
    step: Tensor

    @classmethod
    def zeros_like(cls, params: Sequence[Tensor]) -> AdamState:
        return cls([torch.zeros_like(p) for p in params], [torch.zeros_like(p) for p in params],
                   torch.zeros(1, dtype=torch.int64))

    def share_memory(self) -> AdamState:
        for t in (*self.exp_avg, *self.exp_avg_sq, self.step):
            t.share_memory_()
        return self

    def state_dict(self) -> dict[str, Any]:
        return {"step": int(self.step.item()), "exp_avg": [t.clone() for t in self.exp_avg],
                "exp_avg_sq": [t.clone() for t in self.exp_avg_sq]}

    def load_state_dict(self, data: dict[str, Any]) -> None:
        """Copy a saved state in place (ValueError naming the mismatch; nothing changed then)."""
        for key in ("exp_avg", "exp_avg_sq"):
            saved = data[key]
            if len(saved) != len(self.exp_avg) or any(
                    s.shape != t.shape for s, t in zip(saved, self.exp_avg, strict=True)):
                raise ValueError(f"optimizer state {key} does not match the network's parameters")
        for key in ("exp_avg", "exp_avg_sq"):
            for dst, src in zip(getattr(self, key), data[key], strict=True):
                dst.copy_(src)
        self.step.fill_(int(data["step"]))


@torch.no_grad()
def adam_step(params: Sequence[Tensor], grads: Sequence[Tensor], state: AdamState, lr: float,
              betas: tuple[float, float], eps: float) -> None:
    """One Adam update of ``params`` in place with ``grads`` (same order and shapes)."""
    if len(params) != len(grads):
        raise ValueError(f"got {len(grads)} gradients for {len(params)} parameters")
    b1, b2 = betas
    state.step += 1
    t = int(state.step.item())
    bias1 = 1.0 - b1**t
    bias2_sqrt = math.sqrt(1.0 - b2**t)
    for p, g, m, v in zip(params, grads, state.exp_avg, state.exp_avg_sq, strict=True):
        m.mul_(b1).add_(g, alpha=1.0 - b1)
        v.mul_(b2).addcmul_(g, g, value=1.0 - b2)
        denom = (v.sqrt() / bias2_sqrt).add_(eps)
        p.addcdiv_(m, denom, value=-lr / bias1)
