"""The planner interface, used unchanged by the environment, the benchmark and the flight daemon.

A planner looks at a ``PlanningContext`` -- the belief, coverage and obstacle maps, the
vehicle's lattice node, the energy left, the mask of valid actions and the primitive library --
and returns the index of the next primitive among the actions of the current vertex
(``ctx.table.action_table[ctx.vertex, action]`` is its edge id). It must return a valid action
(``ctx.valid[action]``); callers treat anything else as a planner bug.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from companion.core.frames import GridSpec
from companion.core.search import EdgeTable
from companion.core.sensor import SensorModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


class NoValidActionError(Exception):
    """Raised by ``choose`` when the context has no valid action (the search is over)."""


@dataclass(frozen=True, eq=False)
class PlanningContext:
    """Everything a planner may look at for one decision (arrays must not be modified).

    Attributes:
        grid: the search area.
        belief: (H, W) current target belief in (0, 1).
        prior: (H, W) the belief the search started from.
        coverage: (H, W) int readings received per cell so far.
        obstacles: (H, W) bool obstacle / no-fly cells.
        vertex: current lattice vertex; position_ne_m: (2,) current node position (m).
        budget_left_j: energy left (J), the budget every valid action fits.
        valid: (A,) bool valid actions at this node (computed by the caller: edge exists, stays
            in the area and out of no-fly cells, energy fits -- incl. the flight reserve).
        table: the primitive library with per-edge sensing samples and energies.
        sensor: the belief's sensor model; altitude_m: search altitude (None = reference).
        step: decisions taken so far in this search; previous_action: last action (-1 = none).
        reserve_j: energy that must still be left if the search ended at this node (in flight the
            return home from it plus the reserve; 0 in simulation, where the search just ends).
    """

    grid: GridSpec
    belief: FloatArray
    prior: FloatArray
    coverage: IntArray
    obstacles: BoolArray
    vertex: int
    position_ne_m: FloatArray
    budget_left_j: float
    valid: BoolArray
    table: EdgeTable
    sensor: SensorModel
    altitude_m: float | None = None
    step: int = 0
    previous_action: int = -1
    reserve_j: float = 0.0

    def valid_actions(self) -> IntArray:
        """Indices of the valid actions; raises NoValidActionError when there is none."""
        idx = np.flatnonzero(self.valid).astype(np.int64)
        if idx.size == 0:
            raise NoValidActionError(f"no valid primitive at vertex {self.vertex}")
        return idx


@runtime_checkable
class Planner(Protocol):
    """Anything with ``choose(ctx) -> action``; ``reset`` starts a new search."""

    name: str

    def reset(self, seed: int | None = None) -> None: ...

    def choose(self, ctx: PlanningContext) -> int: ...
