"""Typed parameters of the baseline planners, loaded from ``companion/configs/planners.yaml``.

The YAML file has one mapping per planner name (``greedy``, ``dp``, ``cmaes``, ``coverage``,
``prioritised_coverage``, ``lawnmower``, ``random``); a missing planner or key takes the
default below. Unknown planner names and unknown keys are errors naming them.

Utility units: "bits" of expected entropy reduction, belief mass (sum of cell beliefs) and
cells; ``cost_per_kj`` converts a primitive's energy into the same units (utility lost per kJ).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import field
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic.dataclasses
from pydantic import Field, Strict, model_validator

from companion.configs import (
    CONFIG,
    Finite,
    NonNegative,
    Positive,
    Section,
    default_config_path,
    load_config,
    load_config_file,
)

Depth = Annotated[int, Strict(), Field(ge=1, le=6)]
AtLeastOne = Annotated[int, Strict(), Field(ge=1)]


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class GreedyParams:
    """One-step utility ``belief_weight * belief + entropy_weight * expected entropy reduction``
    over the footprint cells of the primitive, minus ``cost_per_kj`` per kJ of its energy.

    Attributes:
        belief_weight: f1, weight of the belief of every cell seen.
        entropy_weight: f2, weight of the expected entropy reduction (bits).
        cost_per_kj: utility lost per kJ of primitive energy.
    """

    belief_weight: NonNegative = 1.0
    entropy_weight: NonNegative = 1.0
    cost_per_kj: NonNegative = 0.5


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class DPParams:
    """Receding-horizon search: the best sequence of ``depth`` primitives, execute its first.

    Attributes:
        depth: primitives per sequence (1 = greedy with these weights).
        exhaustive_depth: levels expanded in full; deeper levels keep only the
            ``beam_per_action`` best continuations of every first action.
        beam_per_action: continuations kept per first action beyond exhaustive_depth.
        belief_weight, entropy_weight, cost_per_kj: the utility, as for greedy.
        discount: weight of step t's utility is discount**t.
    """

    depth: Depth = 3
    exhaustive_depth: AtLeastOne = 2
    beam_per_action: AtLeastOne = 2
    belief_weight: NonNegative = 0.0
    entropy_weight: NonNegative = 1.0
    cost_per_kj: NonNegative = 0.5
    discount: Annotated[float, Strict(), Field(gt=0, le=1)] = 1.0

    @model_validator(mode="after")
    def _exhaustive_within_depth(self) -> DPParams:
        _within_depth(self.exhaustive_depth, self.depth)
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class CoverageParams:
    """Online coverage over a ``depth``-primitive horizon: cells not yet covered that the
    sequence would newly cover (each once), or their belief mass (prioritised coverage).

    Attributes:
        depth: primitives per sequence (the paper: 2); exhaustive_depth / beam_per_action as
            for DP.
        cost_per_kj: utility lost per kJ of primitive energy.
        frontier_weight: utility lost per cell of distance from the sequence's end to the
            nearest uncovered cell: breaks the ties of sequences that cover nothing new, so the
            vehicle heads for uncovered ground instead of wandering (0 = off).
    """

    depth: Depth = 2
    exhaustive_depth: AtLeastOne = 2
    beam_per_action: AtLeastOne = 2
    cost_per_kj: NonNegative = 0.0
    frontier_weight: NonNegative = 0.01

    @model_validator(mode="after")
    def _exhaustive_within_depth(self) -> CoverageParams:
        _within_depth(self.exhaustive_depth, self.depth)
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class CMAESParams:
    """CMA-ES over a sequence of ``horizon`` primitives (the ``cma`` package).

    A candidate is ``horizon`` desired displacements (north, east), in units of the lattice's
    longest primitive; each decodes to the valid primitive from the node reached so far whose
    displacement is nearest. The best sequence evaluated in the whole run is executed.

    Attributes:
        horizon: primitives per plan (the paper: 5).
        population: CMA-ES population size (the paper: ~200).
        max_generations: generation limit (the paper: up to 100).
        sigma0: initial step size (in units of the longest primitive).
        tol_generations: stop after this many generations without improving the best plan.
        execute_steps: primitives of a plan executed before replanning (1..horizon).
        belief_weight, entropy_weight, cost_per_kj: the utility, as for greedy.
    """

    horizon: Annotated[int, Strict(), Field(ge=1, le=20)] = 5
    population: Annotated[int, Strict(), Field(ge=4)] = 200
    max_generations: AtLeastOne = 100
    sigma0: Positive = 0.5
    tol_generations: AtLeastOne = 10
    execute_steps: AtLeastOne = 5
    belief_weight: NonNegative = 0.0
    entropy_weight: NonNegative = 1.0
    cost_per_kj: NonNegative = 0.5

    @model_validator(mode="after")
    def _steps_within_horizon(self) -> CMAESParams:
        if not self.execute_steps <= self.horizon:
            raise ValueError(f"execute_steps must be in [1, horizon], got {self.execute_steps!r}")
        return self


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class LawnmowerParams:
    """Boustrophedon sweep: parallel lanes, flown by chasing a carrot point along the path.

    Attributes:
        lane_axis: "east" (lanes run east-west, stepping north) or "north".
        lane_spacing_m: distance between lanes (m); 0 = the footprint's width.
        inset_m: distance of the outer lanes / lane ends from the area's edge (m); negative =
            the footprint's half-width.
        lookahead_m: how far ahead along the path the carrot is (m).
        speed_m_s: the speed wanted along the path at the end of each primitive (m/s).
        velocity_weight_s: weight (s) of the end-velocity error against the distance to the
            carrot (m): keeps the vehicle flying along the lane instead of weaving.
    """

    lane_axis: Literal["east", "north"] = "east"
    lane_spacing_m: NonNegative = 0.0
    inset_m: Finite = -1.0
    lookahead_m: Positive = 4.0
    speed_m_s: NonNegative = 1.0
    velocity_weight_s: NonNegative = 0.5


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class RandomParams:
    """Uniform choice among the valid primitives (no parameters)."""


PARAM_TYPES: dict[str, type] = {
    "greedy": GreedyParams, "dp": DPParams, "cmaes": CMAESParams, "coverage": CoverageParams,
    "prioritised_coverage": CoverageParams, "lawnmower": LawnmowerParams, "random": RandomParams,
}


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class PlannersConfig:
    """Parameters of every baseline, one field per planner name (see PARAM_TYPES)."""

    greedy: Section[GreedyParams] = field(default_factory=GreedyParams)
    dp: Section[DPParams] = field(default_factory=DPParams)
    cmaes: Section[CMAESParams] = field(default_factory=CMAESParams)
    coverage: Section[CoverageParams] = field(default_factory=CoverageParams)
    prioritised_coverage: Section[CoverageParams] = field(default_factory=CoverageParams)
    lawnmower: Section[LawnmowerParams] = field(default_factory=LawnmowerParams)
    random: Section[RandomParams] = field(default_factory=RandomParams)

    @property
    def params(self) -> Mapping[str, Any]:
        """Planner name -> its parameters."""
        return {name: getattr(self, name) for name in PARAM_TYPES}

    def for_planner(self, name: str) -> Any:
        """The parameters of planner ``name``."""
        if name not in PARAM_TYPES:
            raise ValueError(f"no parameters for planner {name!r} (known: {', '.join(PARAM_TYPES)})")
        return getattr(self, name)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "") -> PlannersConfig:
        """From a mapping of planner name -> parameter mapping; unknown names / keys raise."""
        return load_config(cls, data, where)

    @classmethod
    def from_yaml(cls, path: Path | None = None) -> PlannersConfig:
        """From a YAML file (default: the shipped companion/configs/planners.yaml)."""
        return load_config_file(cls, default_config_path("planners") if path is None else path)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {name: dataclasses.asdict(p) for name, p in self.params.items()}


def _within_depth(exhaustive_depth: int, depth: int) -> None:
    if not exhaustive_depth <= depth:
        raise ValueError(f"exhaustive_depth must be in [1, depth], got {exhaustive_depth!r}")
