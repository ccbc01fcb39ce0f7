"""The search on the lattice in flight: the vehicle's node, planning contexts and committed decisions (pure).

The daemon asks :meth:`SearchSession.context` for a :class:`PlanningContext` at the node the
current primitive will end at (a snapshot: the planner may run in another thread while the
belief keeps changing), runs the planner on it, and hands the answer to :meth:`commit`, which
checks it is still valid *now* (the node is the same, the energy still fits -- measured spend
may have grown meanwhile), charges its predicted energy and moves the node to the primitive's
end. Valid means ``companion.core.search.valid_actions`` with the energy monitor's return-home
energy + reserve as ``extra_energy_j``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from companion.core.belief import BeliefMap
from companion.core.search import valid_actions
from companion.mission.core.assets import MissionAssets
from companion.mission.core.energy_monitor import EnergyMonitor
from companion.planners.base import PlanningContext

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class StaleDecisionError(Exception):
    """A decision that no longer applies (made for another node, or no longer valid); names why."""


class Decision(NamedTuple):
    """A committed primitive: its action index, edge id, start node, predicted energy and margin."""

    number: int
    action: int
    edge_id: int
    start_vertex: int
    start_ne_m: FloatArray
    energy_j: float
    margin_j: float
    n_valid: int


class SearchSession:
    """Node, decisions and planning contexts of one search (see the module docstring)."""

    def __init__(self, assets: MissionAssets, belief: BeliefMap, monitor: EnergyMonitor) -> None:
        self.assets = assets
        self.belief = belief
        self.monitor = monitor
        self.vertex = 0
        self.node_ne_m = np.zeros(2)
        self.decisions = 0
        self.previous_action = -1
        self._prior = belief.prior_prob

    def set_node(self, vertex: int, ne_m: npt.ArrayLike) -> None:
        self.vertex = int(vertex)
        self.node_ne_m = np.asarray(ne_m, dtype=np.float64).reshape(2).copy()

    def valid_mask(self, budget_left_j: float | None = None) -> tuple[BoolArray, FloatArray]:
        """(A,) valid actions at the node and (A,) energy each must leave (return + reserve)."""
        a = self.assets
        extra = self.monitor.extra_energy_j(self.vertex, self.node_ne_m)
        left = self.monitor.left_j if budget_left_j is None else budget_left_j
        mask = valid_actions(
            a.table, a.grid, [self.vertex], self.node_ne_m.reshape(1, 2), [left], a.obstacles, extra[None, :]
        )[0]
        return np.asarray(mask, dtype=bool), extra

    def energy_limited(self) -> bool:
        """Whether actions exist that only the energy rules out (the reserve is reached)."""
        mask, _ = self.valid_mask(budget_left_j=np.inf)
        return bool(mask.any())

    def context(self) -> PlanningContext | None:
        """A snapshot context at the node, or None when no primitive is valid there."""
        mask, _ = self.valid_mask()
        if not mask.any():
            return None
        a = self.assets
        mask.flags.writeable = False
        return PlanningContext(
            grid=a.grid,
            belief=self.belief.prob,
            prior=self._prior,
            coverage=np.array(self.belief.coverage),
            obstacles=a.obstacles,
            vertex=self.vertex,
            position_ne_m=self.node_ne_m.copy(),
            budget_left_j=self.monitor.left_j,
            valid=mask,
            table=a.table,
            sensor=a.sensor,
            altitude_m=a.config.altitude_m,
            step=self.decisions,
            previous_action=self.previous_action,
            reserve_j=self.reserve_here_j(),
        )

    def reserve_here_j(self) -> float:
        """Energy that must be left if the search ended at the node: the return home + reserve."""
        ret, _ = self.monitor.return_from([self.vertex], self.node_ne_m)
        return float(ret[0]) + float(self.monitor.config.reserve_j)

    def commit(self, ctx: PlanningContext, action: int, start_s: float) -> Decision:
        """Accept the planner's action for ctx, to be flown from vehicle time start_s: re-checked now,
        energy charged, node advanced.

        Raises StaleDecisionError (nothing changes) when ctx was for another node or the action is
        not valid any more; ValueError when the planner returned an action that was never valid.
        """
        if ctx.vertex != self.vertex or not np.array_equal(ctx.position_ne_m, self.node_ne_m):
            raise StaleDecisionError(
                f"decision was for vertex {ctx.vertex} at {ctx.position_ne_m.tolist()}, "
                f"the node is vertex {self.vertex} at {self.node_ne_m.tolist()}"
            )
        if not (
            isinstance(action, int | np.integer) and 0 <= action < ctx.valid.shape[0] and ctx.valid[action]
        ):
            raise ValueError(
                f"planner returned action {action!r}, not a valid action at vertex {self.vertex}"
            )
        mask, extra = self.valid_mask()
        if not mask[action]:
            raise StaleDecisionError(f"action {action} at vertex {self.vertex} no longer fits the budget")
        edge = int(self.assets.table.action_table[self.vertex, action])
        return self._advance(int(action), edge, float(extra[action]), int(mask.sum()), start_s)

    def commit_edge(self, edge_id: int, start_s: float) -> Decision:
        """Fly a given edge from the node (the brake fallback); charged and advanced like commit."""
        t = self.assets.table
        if int(t.lattice.edge_from[edge_id]) != self.vertex:
            raise ValueError(f"edge {edge_id} does not leave vertex {self.vertex}")
        action = int(np.flatnonzero(t.action_table[self.vertex] == edge_id)[0])
        end_v = int(t.lattice.edge_to[edge_id])
        ret, _ = self.monitor.return_from([end_v], self.node_ne_m + t.displacement_m[edge_id])
        return self._advance(action, int(edge_id), float(ret[0]) + self.monitor.config.reserve_j, 0, start_s)

    def _advance(self, action: int, edge: int, extra_j: float, n_valid: int, start_s: float) -> Decision:
        t = self.assets.table
        energy = float(t.energy_j[edge])
        margin = self.monitor.note_commit(energy, extra_j)
        self.monitor.charge(energy, start_s + float(t.lattice.duration_s[edge]))
        decision = Decision(
            self.decisions, action, edge, self.vertex, self.node_ne_m.copy(), energy, margin, n_valid
        )
        self.set_node(int(t.lattice.edge_to[edge]), self.node_ne_m + t.displacement_m[edge])
        self.decisions += 1
        self.previous_action = action
        return decision

    def brake_edge(self) -> int:
        """The cheapest way home starts with this edge (-1: the node is already at hover)."""
        _, edge = self.monitor.return_from([self.vertex], self.node_ne_m.reshape(1, 2))
        return int(edge[0])
