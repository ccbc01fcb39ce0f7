"""Planning contexts from a simulated search (``companion.core.simulate.SearchBatch``).

The benchmark, tests and tools build a planner's view of world ``k`` of a batch here; every
array handed out is a read-only copy or view, so a planner that tried to write into the
simulation's state would fail loudly instead of corrupting it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from companion.core.simulate import SearchBatch
from companion.planners.base import PlanningContext


def _readonly(a: npt.ArrayLike) -> np.ndarray:
    view = np.asarray(a).view()
    view.flags.writeable = False
    return view


def batch_context(batch: SearchBatch, k: int = 0, valid: npt.ArrayLike | None = None, step: int = 0,
                  previous_action: int = -1) -> PlanningContext:
    """The context of world ``k`` of ``batch`` at its current node.

    Args:
        batch: the simulated searches; k: which world.
        valid: (A,) valid-action mask if already computed (default: ``batch.valid_mask()[k]``).
        step: decisions taken so far; previous_action: the last action (-1 = none).
    """
    if not 0 <= k < batch.n:
        raise ValueError(f"world index {k} is outside the batch of {batch.n}")
    mask = batch.valid_mask()[k] if valid is None else np.asarray(valid, dtype=bool)
    if mask.shape != (batch.table.n_actions,):
        raise ValueError(f"valid must have shape ({batch.table.n_actions},), got {mask.shape}")
    belief = 1.0 / (1.0 + np.exp(-batch.log_odds[k]))
    return PlanningContext(
        grid=batch.grid, belief=_readonly(belief), prior=_readonly(batch.worlds[k].prior),
        coverage=_readonly(batch.coverage[k]), obstacles=_readonly(batch.blocked[k]),
        vertex=int(batch.vertex[k]), position_ne_m=_readonly(batch.position_ne_m[k].copy()),
        budget_left_j=float(batch.budget_left_j[k]), valid=_readonly(mask.copy()), table=batch.table,
        sensor=batch.sensor, altitude_m=batch.config.altitude_m, step=int(step),
        previous_action=int(previous_action),
    )
