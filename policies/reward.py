"""The search reward (the paper's "Rewards"), computed from what one step did (a StepResult).

Per world and step, with every coefficient in ``RewardConfig``::

    reward = entropy_weight * (H_before - H_after) / n_cells          (bits per cell)
           + coverage_weight * footprint_mass / initial_mass          (share of the prior mass)
           - cost_weight * primitive_cost - energy_weight_per_j * energy_j
           + target_bonus_total / n_targets * newly_found
           - invalid_action_penalty * invalid

* ``H`` is the total binary entropy of the belief in bits (so the first term is the entropy
  reduction averaged over the map's cells); the paper's weight is 10.
* ``footprint_mass`` is the belief mass, just before this step's readings, of the cells this
  primitive's frames see (each cell once); ``initial_mass`` is the prior's total mass
  (``SearchBatch.prior_mass``); weight 15. With ``coverage_counts_found: false`` it leaves out
  the cells whose belief already reached the found threshold (``StepResult.footprint_open_mass``):
  the paper's term pays as much for flying over a target already found as for looking again at
  a detection not yet confirmed, and only the second can still raise the search efficiency.
* ``primitive_cost`` is the lattice's edge cost (jerk integral + rho * duration), scaled by
  1e-4 as the reference does; ``energy_weight_per_j`` (default 0) optionally charges the power
  model's energy of the edge instead or as well.
* The target bonus splits ``target_bonus_total`` (the paper's 100; the reference code used 35)
  equally across the map's targets and pays it once per target, when it is first found.
* Invalid actions are masked, so no penalty is needed by default; when the environment is told
  to treat an invalid action as a no-op, ``invalid_action_penalty`` is charged for it.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import pydantic.dataclasses

from companion.configs import CONFIG, Finite, Flag, NonNegative, load_config, load_config_file
from companion.core.simulate import StepResult

FloatArray = npt.NDArray[np.float64]


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class RewardConfig:
    """Reward coefficients (module docstring); defaults = the paper.

    Attributes:
        entropy_weight: per bit of entropy reduction per cell.
        coverage_weight: per unit share of the initial belief mass seen.
        cost_weight: per unit of lattice edge cost (penalty).
        energy_weight_per_j: per joule of edge energy (penalty), 0 = off.
        target_bonus_total: bonus for finding every target of a map, split equally.
        invalid_action_penalty: charged for an invalid action treated as a no-op (>= 0).
        coverage_counts_found: true (the paper): the coverage term counts the belief of every
            cell seen; false: only of cells below the found threshold (module docstring).
    """

    entropy_weight: Finite = 10.0
    coverage_weight: Finite = 15.0
    cost_weight: NonNegative = 1e-4
    energy_weight_per_j: NonNegative = 0.0
    target_bonus_total: Finite = 100.0
    invalid_action_penalty: NonNegative = 0.0
    coverage_counts_found: Flag = True

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "") -> RewardConfig:
        """From a mapping (parsed YAML); unknown keys raise ValueError naming the key."""
        return load_config(cls, data, where)

    @classmethod
    def from_yaml(cls, path: Path) -> RewardConfig:
        return load_config_file(cls, path)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class RewardTerms(NamedTuple):
    """The reward of N worlds for one step (each (N,), weighted, signs included: total = sum)."""

    entropy: FloatArray
    coverage: FloatArray
    cost: FloatArray
    target: FloatArray
    invalid: FloatArray
    total: FloatArray


def compute_reward(config: RewardConfig, result: StepResult, n_cells: int, initial_mass: npt.ArrayLike,
                   n_targets: npt.ArrayLike, invalid: npt.ArrayLike | None = None) -> RewardTerms:
    """The weighted reward terms of one step (module docstring).

    Args:
        result: what the step did to each of N worlds.
        n_cells: cells of the map (H * W).
        initial_mass: (N,) total prior belief mass of each world (> 0).
        n_targets: (N,) targets in each world (> 0).
        invalid: optional (N,) bool, True where the action was invalid and treated as a no-op.
    """
    mass = np.asarray(initial_mass, dtype=np.float64)
    targets = np.asarray(n_targets, dtype=np.float64)
    n = result.edge_id.shape[0]
    if n_cells < 1:
        raise ValueError(f"n_cells must be >= 1, got {n_cells!r}")
    if mass.shape != (n,) or not np.all(mass > 0):
        raise ValueError(f"initial_mass must be ({n},) positive belief masses, got {mass!r}")
    if targets.shape != (n,) or not np.all(targets > 0):
        raise ValueError(f"n_targets must be ({n},) positive counts, got {targets!r}")
    bad = np.zeros(n, dtype=bool) if invalid is None else np.asarray(invalid, dtype=bool).reshape(n)
    entropy = config.entropy_weight * (result.entropy_before_bits - result.entropy_after_bits) / n_cells
    if config.coverage_counts_found:
        seen_mass = result.footprint_prior_mass
    elif result.footprint_open_mass is None:
        raise ValueError("coverage_counts_found: false needs the step's footprint_open_mass, which this "
                         "StepResult does not carry")
    else:
        seen_mass = result.footprint_open_mass
    coverage = config.coverage_weight * seen_mass / mass
    cost = -(config.cost_weight * result.cost + config.energy_weight_per_j * result.energy_j)
    target = config.target_bonus_total / targets * result.newly_found
    penalty = np.where(bad, -config.invalid_action_penalty, 0.0)
    total = entropy + coverage + cost + target + penalty
    return RewardTerms(entropy, coverage, cost, np.asarray(target, dtype=np.float64), penalty, total)
