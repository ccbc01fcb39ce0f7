"""Typed parameters of the baseline planners, loaded from ``companion/configs/planners.yaml``.

The YAML file has one mapping per planner name (``greedy``, ``dp``, ``cmaes``, ``coverage``,
``prioritised_coverage``, ``lawnmower``, ``random``); a missing planner or key takes the
default below. Unknown planner names and unknown keys are errors naming them.

Utility units: "bits" of expected entropy reduction, belief mass (sum of cell beliefs) and
cells; ``cost_per_kj`` converts a primitive's energy into the same units (utility lost per kJ).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.configs import config_from_dict, default_config_path, load_yaml_mapping


def _check(ok: bool, cls: object, name: str, value: object, rule: str) -> None:
    if not ok:
        raise ValueError(f"{type(cls).__name__}.{name} {rule}, got {value!r}")


def _finite(params: object, *names: str, nonneg: bool = True) -> None:
    for name in names:
        v = getattr(params, name)
        _check(math.isfinite(v) and (v >= 0 or not nonneg), params, name, v,
               "must be finite and >= 0" if nonneg else "must be finite")


@dataclass(frozen=True)
class GreedyParams:
    """One-step utility ``belief_weight * belief + entropy_weight * expected entropy reduction``
    over the footprint cells of the primitive, minus ``cost_per_kj`` per kJ of its energy.

    Attributes:
        belief_weight: f1, weight of the belief of every cell seen.
        entropy_weight: f2, weight of the expected entropy reduction (bits).
        cost_per_kj: utility lost per kJ of primitive energy.
    """

    belief_weight: float = 1.0
    entropy_weight: float = 1.0
    cost_per_kj: float = 0.5

    def __post_init__(self) -> None:
        _finite(self, "belief_weight", "entropy_weight", "cost_per_kj")


@dataclass(frozen=True)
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

    depth: int = 3
    exhaustive_depth: int = 2
    beam_per_action: int = 2
    belief_weight: float = 0.0
    entropy_weight: float = 1.0
    cost_per_kj: float = 0.5
    discount: float = 1.0

    def __post_init__(self) -> None:
        _check(1 <= self.depth <= 6, self, "depth", self.depth, "must be in [1, 6]")
        _check(1 <= self.exhaustive_depth <= self.depth, self, "exhaustive_depth", self.exhaustive_depth,
               "must be in [1, depth]")
        _check(self.beam_per_action >= 1, self, "beam_per_action", self.beam_per_action, "must be >= 1")
        _finite(self, "belief_weight", "entropy_weight", "cost_per_kj")
        _check(0 < self.discount <= 1, self, "discount", self.discount, "must be in (0, 1]")


@dataclass(frozen=True)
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

    depth: int = 2
    exhaustive_depth: int = 2
    beam_per_action: int = 2
    cost_per_kj: float = 0.0
    frontier_weight: float = 0.01

    def __post_init__(self) -> None:
        _check(1 <= self.depth <= 6, self, "depth", self.depth, "must be in [1, 6]")
        _check(1 <= self.exhaustive_depth <= self.depth, self, "exhaustive_depth", self.exhaustive_depth,
               "must be in [1, depth]")
        _check(self.beam_per_action >= 1, self, "beam_per_action", self.beam_per_action, "must be >= 1")
        _finite(self, "cost_per_kj", "frontier_weight")


@dataclass(frozen=True)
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

    horizon: int = 5
    population: int = 200
    max_generations: int = 100
    sigma0: float = 0.5
    tol_generations: int = 10
    execute_steps: int = 5
    belief_weight: float = 0.0
    entropy_weight: float = 1.0
    cost_per_kj: float = 0.5

    def __post_init__(self) -> None:
        _check(1 <= self.horizon <= 20, self, "horizon", self.horizon, "must be in [1, 20]")
        _check(self.population >= 4, self, "population", self.population, "must be >= 4")
        _check(self.max_generations >= 1, self, "max_generations", self.max_generations, "must be >= 1")
        _check(math.isfinite(self.sigma0) and self.sigma0 > 0, self, "sigma0", self.sigma0, "must be > 0")
        _check(self.tol_generations >= 1, self, "tol_generations", self.tol_generations, "must be >= 1")
        _check(1 <= self.execute_steps <= self.horizon, self, "execute_steps", self.execute_steps,
               "must be in [1, horizon]")
        _finite(self, "belief_weight", "entropy_weight", "cost_per_kj")


@dataclass(frozen=True)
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

    lane_axis: str = "east"
    lane_spacing_m: float = 0.0
    inset_m: float = -1.0
    lookahead_m: float = 4.0
    speed_m_s: float = 1.0
    velocity_weight_s: float = 0.5

    def __post_init__(self) -> None:
        _check(self.lane_axis in ("east", "north"), self, "lane_axis", self.lane_axis,
               "must be 'east' or 'north'")
        _finite(self, "lane_spacing_m", "lookahead_m", "speed_m_s", "velocity_weight_s")
        _finite(self, "inset_m", nonneg=False)
        _check(self.lookahead_m > 0, self, "lookahead_m", self.lookahead_m, "must be > 0")


@dataclass(frozen=True)
class RandomParams:
    """Uniform choice among the valid primitives (no parameters)."""


PARAM_TYPES: dict[str, type] = {
    "greedy": GreedyParams, "dp": DPParams, "cmaes": CMAESParams, "coverage": CoverageParams,
    "prioritised_coverage": CoverageParams, "lawnmower": LawnmowerParams, "random": RandomParams,
}


@dataclass(frozen=True)
class PlannersConfig:
    """Parameters of every baseline, by planner name (see PARAM_TYPES)."""

    params: Mapping[str, Any] = field(default_factory=lambda: {k: t() for k, t in PARAM_TYPES.items()})

    def for_planner(self, name: str) -> Any:
        """The parameters of planner ``name`` (defaults if the config does not mention it)."""
        if name not in PARAM_TYPES:
            raise ValueError(f"no parameters for planner {name!r} (known: {', '.join(PARAM_TYPES)})")
        return self.params.get(name, PARAM_TYPES[name]())

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "") -> PlannersConfig:
        """From a mapping of planner name -> parameter mapping; unknown names / keys raise."""
        prefix = f"{where}: " if where else ""
        if not isinstance(data, Mapping):
            raise ValueError(f"{prefix}planner config must be a mapping of planner names, got {data!r}")
        params = {k: t() for k, t in PARAM_TYPES.items()}
        for name, section in data.items():
            if name not in PARAM_TYPES:
                raise ValueError(f"{prefix}unknown planner {name!r} (known: {', '.join(PARAM_TYPES)})")
            params[name] = config_from_dict(PARAM_TYPES[name], section or {},
                                            where=f"{where or 'config'}: {name}")
        return cls(params)

    @classmethod
    def from_yaml(cls, path: Path | None = None) -> PlannersConfig:
        """From a YAML file (default: the shipped companion/configs/planners.yaml)."""
        p = default_config_path("planners") if path is None else Path(path)
        return cls.from_dict(load_yaml_mapping(p), where=str(p))

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {name: dataclasses.asdict(p) for name, p in self.params.items()}
