"""The oracle: an informed upper reference for the benchmark table. It cheats, and is no competitor.

It is told the ground truth of the world it searches (``set_truth``, the target cells) and plans
with the DP baseline's receding-horizon lookahead on it: only the targets not yet confirmed
(belief below the found threshold) are worth anything, each by the expected entropy reduction
of the readings that would see it plus a bonus for seeing it at all, and a sequence that ends
far from every unconfirmed target loses ``distance_weight`` per cell of that distance, so the
vehicle heads for the next target beyond its horizon. Everything else is what the other
planners get: the same lattice, valid actions, budget, sensor and readings. Its row in a
benchmark therefore shows what this budget and sensor allow a planner that knows where to look,
the headroom left above the best real planner.

Only the benchmark can fly it (it hands over the truth; ``companion.planners.registry`` keeps it
out of ``all``); ``choose`` without a truth raises ``RuntimeError``, and a mission that names it
is refused before takeoff (``check_compatible``, which the daemon calls on its planner).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
from scipy.ndimage import distance_transform_edt

from companion.planners.base import PlanningContext
from companion.planners.horizon import BankHolder, HorizonSpec, plan_sequences
from companion.planners.lookahead import CellValues, Lookahead, information_values

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@runtime_checkable
class GroundTruthPlanner(Protocol):
    """A reference planner that must be told the world's targets before each search."""

    def check_compatible(self, lattice: Any, grid: Any) -> None:
        """The flight daemon's pre-takeoff check: the oracle never flies a mission (ValueError)."""
        raise ValueError("planner 'oracle' plans on the ground truth: it is a benchmark reference and "
                         "cannot fly a mission")

    def set_truth(self, target_mask: npt.ArrayLike) -> None: ...


@dataclass(frozen=True)
class OracleParams:
    """The oracle's lookahead (module docstring); the horizon settings are DP's defaults.

    Attributes:
        depth, exhaustive_depth, beam_per_action: as DPParams.
        target_weight: value of seeing an unconfirmed target cell at least once in a sequence.
        entropy_weight: weight of the expected entropy reduction (bits) at unconfirmed targets.
        cost_per_kj: utility lost per kJ of primitive energy.
        distance_weight: utility lost per cell between a sequence's end and the nearest
            unconfirmed target.
        found_threshold: belief at which a target counts as confirmed (the benchmark's 0.95).
    """

    depth: int = 3
    exhaustive_depth: int = 2
    beam_per_action: int = 2
    target_weight: float = 1.0
    entropy_weight: float = 1.0
    cost_per_kj: float = 0.05
    distance_weight: float = 0.02
    found_threshold: float = 0.95

    def __post_init__(self) -> None:
        if not 1 <= self.exhaustive_depth <= self.depth <= 6:
            raise ValueError(f"OracleParams needs 1 <= exhaustive_depth <= depth <= 6, got "
                             f"{self.exhaustive_depth}, {self.depth}")
        for name in ("target_weight", "entropy_weight", "cost_per_kj", "distance_weight"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"OracleParams.{name} must be finite and >= 0, got {value!r}")
        if not 0 < self.found_threshold < 1:
            raise ValueError(f"OracleParams.found_threshold must be in (0, 1), got {self.found_threshold!r}")


class OraclePlanner(BankHolder):
    """Receding-horizon planning on the ground truth (module docstring)."""

    name = "oracle"

    def __init__(self, params: OracleParams | None = None) -> None:
        self.params = params or OracleParams()
        p = self.params
        self.spec = HorizonSpec(p.depth, p.exhaustive_depth, p.beam_per_action, p.cost_per_kj)
        self._targets: BoolArray | None = None

    def reset(self, seed: int | None = None) -> None:
        """Forget the last world's truth: a new search needs ``set_truth`` again."""
        self._targets = None

    def check_compatible(self, lattice: Any, grid: Any) -> None:
        """The flight daemon's pre-takeoff check: the oracle never flies a mission (ValueError)."""
        raise ValueError("planner 'oracle' plans on the ground truth: it is a benchmark reference and "
                         "cannot fly a mission")

    def set_truth(self, target_mask: npt.ArrayLike) -> None:
        """The (H, W) bool target cells of the world about to be searched."""
        mask = np.asarray(target_mask)
        if mask.ndim != 2 or mask.dtype != np.bool_:
            raise ValueError(f"the oracle's truth must be an (H, W) bool target mask, got {mask.dtype} "
                             f"{mask.shape}")
        self._targets = mask.copy()

    def _open_targets(self, ctx: PlanningContext) -> BoolArray:
        if self._targets is None:
            raise RuntimeError("the oracle plans on the ground truth: call set_truth(world.target_mask) "
                               "first (only the benchmark can fly it)")
        if self._targets.shape != ctx.grid.shape:
            raise RuntimeError(f"the oracle was given a {self._targets.shape} truth for a "
                               f"{ctx.grid.shape} area")
        return self._targets & (np.asarray(ctx.belief) < self.params.found_threshold)

    def scores(self, ctx: PlanningContext) -> FloatArray:
        """Best sequence utility (A,) starting with each action (-inf where invalid)."""
        open_targets = self._open_targets(ctx)
        bank = self.bank_for(ctx)
        look = Lookahead(bank, ctx, self._values(ctx, open_targets, bank.levels))
        terminal = self._distance(open_targets) if open_targets.any() else None
        return plan_sequences(look, ctx, self.spec, terminal)

    def choose(self, ctx: PlanningContext) -> int:
        valid = ctx.valid_actions()  # raises NoValidActionError when there is none
        s = self.scores(ctx)
        return int(valid[int(np.argmax(s[valid]))])

    def _values(self, ctx: PlanningContext, open_targets: BoolArray, levels: FloatArray) -> CellValues:
        """Information values on a belief that is the real one at unconfirmed targets, 0 elsewhere."""
        truth_ctx = dataclasses.replace(ctx, belief=np.where(open_targets, np.asarray(ctx.belief), 0.0))
        info = information_values(truth_ctx, levels, self.params.entropy_weight, 0.0)
        seen = np.append(self.params.target_weight * open_targets.reshape(-1).astype(np.float64), 0.0)
        return dataclasses.replace(info, seen_value=seen)

    def _distance(self, open_targets: BoolArray) -> Any:
        """-distance_weight x cells from an end cell to the nearest unconfirmed target."""
        dist = distance_transform_edt(~open_targets)
        rows, cols = open_targets.shape
        w = self.params.distance_weight

        def bonus(cells: IntArray) -> FloatArray:
            i = np.clip(cells[:, 0], 0, rows - 1)
            j = np.clip(cells[:, 1], 0, cols - 1)
            return np.asarray(-w * dist[i, j], dtype=np.float64)

        return bonus


def oracle_planner(params: Any = None) -> OraclePlanner:
    """Registry factory: ``OracleParams``, a mapping of its fields, or None / a PlannersConfig
    (the baselines' file has no oracle section: defaults)."""
    if isinstance(params, OracleParams):
        return OraclePlanner(params)
    if isinstance(params, dict):
        try:
            return OraclePlanner(OracleParams(**params))
        except TypeError as exc:
            raise ValueError(f"planner 'oracle': {exc}") from None
    return OraclePlanner()
