"""Lattice build configuration: a YAML file loaded into a frozen, validated dataclass.

Example (primitives/configs/paper.yaml)::

    name: paper
    dims: 2
    q: 3
    half_tile_m: 1.5
    v_max_m_s: 1.5
    a_max_m_s2: 1.5
    rho: 1000
    n_vertices: 20
    max_edges_per_vertex: 80
    n_dense: 2048

Unknown keys, missing required keys and out-of-range values are errors naming the key (the one
config loader, ``companion.configs.load_config``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic.dataclasses
import yaml
from pydantic import Field, Strict, model_validator

from companion import configs
from companion.configs import CONFIG, Flag, Positive, Text
from primitives import lqmt
from primitives.dispersion import StateSpace

AtLeastOne = Annotated[int, Strict(), Field(ge=1)]


class ConfigError(ValueError):
    """A lattice config that cannot be used; the message names the file and the key."""


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class LatticeConfig:
    """Everything that determines a lattice build (the build is deterministic given this).

    Attributes:
        name: short identifier written into the lattice file.
        dims: spatial axes, 2 (north, east) or 3 (north, east, down).
        q: 2 (acceleration input, states p, v) or 3 (jerk input, states p, v, a).
        half_tile_m: P, m; dense positions lie in [-P, P] and the lattice period is 2P.
        v_max_m_s: |v| limit per axis, m/s.
        a_max_m_s2: |a| limit per axis, m/s^2.
        rho: time weight of the edge cost J = rho T + integral |u|^2 dt.
        n_vertices: vertices to pick (fewer if dispersion_threshold is reached first).
        n_dense: Sobol dense-set size, a power of two.
        seed: Sobol scrambling seed.
        tiling: edges may end in neighbouring tiles (a periodic lattice).
        max_edges_per_vertex: keep at most this many cheapest edges per vertex (None: all);
            this is also the width of the lattice's action table.
        edge_cost_factor: keep edges with cost <= factor * final dispersion (2: completeness).
        t_max_s: longest admissible edge, s.
        stretch: factor by which an edge's duration grows while it breaks a limit.
        dispersion_threshold: stop adding vertices once the dispersion is at most this.
        description: free text: why these numbers.
    """

    name: Annotated[str, Strict(), Field(min_length=1)]
    dims: Literal[2, 3]
    q: Literal[2, 3]
    half_tile_m: Positive
    v_max_m_s: Positive
    a_max_m_s2: Positive
    rho: Positive
    n_vertices: AtLeastOne
    n_dense: Annotated[int, Strict(), Field(ge=2)]
    seed: Annotated[int, Strict(), Field(ge=0)] = 0
    tiling: Flag = True
    max_edges_per_vertex: AtLeastOne | None = None
    edge_cost_factor: Positive = 2.0
    t_max_s: Positive = 10.0
    stretch: Annotated[float, Strict(), Field(gt=1, allow_inf_nan=False)] = 1.1
    dispersion_threshold: Positive | None = None
    description: Text = ""

    @model_validator(mode="after")
    def _dense_set_is_a_power_of_two(self) -> LatticeConfig:
        if self.n_dense & (self.n_dense - 1):
            raise ValueError(f"n_dense must be a power of two >= 2, got {self.n_dense!r}")
        return self

    def state_space(self) -> StateSpace:
        """The sampled state box, dynamics and cost this config describes."""
        limits = lqmt.EdgeLimits(self.v_max_m_s, self.a_max_m_s2, self.t_max_s, self.stretch)
        return StateSpace(self.dims, self.q, self.half_tile_m, self.rho, limits, self.tiling)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def config_from_dict(data: object, source: str = "<dict>") -> LatticeConfig:
    """Validate a mapping into a LatticeConfig; errors name the source and the key."""
    return configs.load_config(LatticeConfig, data, source, error=ConfigError)


def load_config(path: str | Path) -> LatticeConfig:
    """Read and validate a YAML lattice config."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    return config_from_dict(data, str(p))
