"""The mission core: the pure state of one mission, as one object (no I/O, no clock, no asyncio).

It owns the state machine, the ONE belief map, the energy monitor, the search session and the
detection intake -- the session and the intake are given that belief when the core is built, and
nothing re-points it afterwards. A fresh mission builds it with :meth:`MissionCore.fresh`; a resumed
one with :meth:`MissionCore.from_checkpoint` (the checkpoint's belief, found targets and decision
count), and the daemon replaces its core with that one object.

Time is passed in (vehicle seconds); the callbacks the core is given (``on_transition``, and
``on_fused`` for every fused detection payload) are where the daemon's logs and record hang on.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from companion.core.belief import BeliefMap
from companion.mission.core.assets import MissionAssets
from companion.mission.core.checkpoint import Checkpoint
from companion.mission.core.detections_intake import DetectionIntake
from companion.mission.core.energy_monitor import EnergyMonitor, resumed_spend_j
from companion.mission.core.search_loop import SearchSession
from companion.mission.core.state_machine import MissionStateMachine, Transition

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


class MissionCore:
    """State machine, belief, energy monitor, search session and intake of one mission.

    Build with :meth:`fresh` or :meth:`from_checkpoint`. Attributes: ``sm``, ``belief``,
    ``monitor``, ``session``, ``intake``; ``resumed_from`` (the checkpoint, or None);
    ``search_started`` (checkpoints are written from then on); ``spent_high_j`` (the spend the
    status stream and the report give: the monitor's figure's high mark, never decreasing).
    """

    def __init__(self, assets: MissionAssets, belief: BeliefMap,
                 on_transition: Callable[[Transition], None] | None,
                 on_fused: Callable[[bytes], None] | None,
                 resumed_from: Checkpoint | None = None) -> None:
        config = assets.config
        self.assets = assets
        self.config = config
        self.sm = MissionStateMachine(on_transition)
        self.belief = belief
        self.monitor = EnergyMonitor(config.energy, assets.table, assets.grid, altitude_m=config.altitude_m)
        self.session = SearchSession(assets, belief, self.monitor)
        self.intake = DetectionIntake(
            belief, config.vehicle_id, config.detections, on_fused, sensor=config.sensor_config()
        )
        self.resumed_from = resumed_from
        self.search_started = False
        self.spent_high_j = 0.0

    @classmethod
    def fresh(cls, assets: MissionAssets, on_transition: Callable[[Transition], None] | None = None,
              on_fused: Callable[[bytes], None] | None = None) -> MissionCore:
        """A new mission: the prior belief, nothing found, no decision taken."""
        belief = BeliefMap(assets.grid, assets.prior, assets.config.search.found_threshold, assets.obstacles)
        return cls(assets, belief, on_transition, on_fused)

    @classmethod
    def from_checkpoint(cls, assets: MissionAssets, ckpt: Checkpoint, decisions_after: int = 0,
                        on_transition: Callable[[Transition], None] | None = None,
                        on_fused: Callable[[bytes], None] | None = None) -> MissionCore:
        """A resumed mission: the checkpoint's belief and found targets, its decisions plus the
        decisions_after it that the mission log holds (the numbering continues, never repeats)."""
        core = cls(assets, ckpt.belief, on_transition, on_fused, resumed_from=ckpt)
        core.intake.restore_found(ckpt.found_cells, ckpt.found_t_s)
        core.session.decisions = ckpt.decisions + int(decisions_after)
        return core

    # ------------------------------------------------------------------ energy
    def carried_j(self, consumed_now_j: float) -> float:
        """Spend carried into this run at arming (J): 0, or a resumed mission's (see resumed_spend_j)."""
        c = self.resumed_from
        if c is None:
            return 0.0
        return resumed_spend_j(c.spent_j, c.battery_baseline_j, c.carried_j, consumed_now_j)

    def start_energy(self, consumed_now_j: float) -> None:
        """Arming (or taking over a flying vehicle): the battery's consumed energy now is the zero."""
        self.monitor.start(consumed_now_j, self.carried_j(consumed_now_j))

    def energy_figures(self) -> tuple[float, float, float]:
        """(spent_j, left_j, reserve_margin_j) as the status stream and the report give them: the spend
        is the high mark of the monitor's figure, so it never decreases."""
        self.spent_high_j = max(self.spent_high_j, self.monitor.spent_j)
        left_j = self.config.energy.budget_j - self.spent_high_j
        return self.spent_high_j, left_j, left_j - self.config.energy.reserve_j

    # ------------------------------------------------------------------ targets
    def found(self) -> tuple[IntArray, FloatArray]:
        """Found cells (K, 2) and their first-found vehicle times (K,) s."""
        return self.intake.found_arrays()

    def confirmed_targets(self) -> int:
        """Found cells whose belief is still at or above the found threshold (the report's targets_found)."""
        cells, _ = self.found()
        if not cells.size:
            return 0
        prob = self.belief.prob
        return int(np.count_nonzero(prob[cells[:, 0], cells[:, 1]] >= self.belief.found_threshold))

    # ------------------------------------------------------------------ checkpoint
    def snapshot(self, t_vehicle_s: float, record_start_bytes: int, record_end_bytes: int,
                 record_count: int) -> Checkpoint:
        """What a checkpoint holds now (the belief copied), with where it stands in the detection record."""
        cells, times = self.found()
        return Checkpoint(
            self.belief.copy(),
            self.assets.lattice.identity,
            self.monitor.spent_j,
            self.session.vertex,
            self.session.node_ne_m.copy(),
            cells,
            times,
            self.session.decisions,
            t_vehicle_s,
            self.monitor.baseline_j,
            self.monitor.carried_j,
            record_start_bytes,
            record_end_bytes,
            record_count,
        )
