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

Unknown keys, missing required keys and out-of-range values are errors naming the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from primitives import lqmt
from primitives.dispersion import StateSpace


class ConfigError(ValueError):
    """A lattice config that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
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

    name: str
    dims: int
    q: int
    half_tile_m: float
    v_max_m_s: float
    a_max_m_s2: float
    rho: float
    n_vertices: int
    n_dense: int
    seed: int = 0
    tiling: bool = True
    max_edges_per_vertex: int | None = None
    edge_cost_factor: float = 2.0
    t_max_s: float = 10.0
    stretch: float = 1.1
    dispersion_threshold: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        _check(self.dims in (2, 3), "dims", "must be 2 or 3", self.dims)
        _check(self.q in (2, 3), "q", "must be 2 or 3", self.q)
        for key in ("half_tile_m", "v_max_m_s", "a_max_m_s2", "rho", "edge_cost_factor", "t_max_s"):
            value = getattr(self, key)
            _check(_is_number(value) and math.isfinite(value) and value > 0, key,
                   "must be a positive finite number", value)
        _check(_is_number(self.stretch) and math.isfinite(self.stretch) and self.stretch > 1, "stretch",
               "must be a finite number > 1", self.stretch)
        _check(_is_int(self.n_vertices) and self.n_vertices >= 1, "n_vertices", "must be an integer >= 1",
               self.n_vertices)
        n = self.n_dense
        _check(_is_int(n) and n >= 2 and not n & (n - 1), "n_dense", "must be a power of two >= 2", n)
        _check(_is_int(self.seed) and self.seed >= 0, "seed", "must be an integer >= 0", self.seed)
        _check(isinstance(self.tiling, bool), "tiling", "must be true or false", self.tiling)
        cap = self.max_edges_per_vertex
        _check(cap is None or (_is_int(cap) and cap >= 1), "max_edges_per_vertex",
               "must be an integer >= 1 or null", cap)
        thr = self.dispersion_threshold
        _check(thr is None or (_is_number(thr) and thr > 0), "dispersion_threshold",
               "must be a positive number or null", thr)
        _check(isinstance(self.name, str) and bool(self.name), "name", "must be a non-empty string",
               self.name)
        _check(isinstance(self.description, str), "description", "must be a string", self.description)

    def state_space(self) -> StateSpace:
        """The sampled state box, dynamics and cost this config describes."""
        limits = lqmt.EdgeLimits(self.v_max_m_s, self.a_max_m_s2, self.t_max_s, self.stretch)
        return StateSpace(self.dims, self.q, self.half_tile_m, self.rho, limits, self.tiling)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check(ok: bool, key: str, what: str, value: object) -> None:
    if not ok:
        raise ConfigError(f"config key '{key}' {what}, got {value!r}")


def config_from_dict(data: object, source: str = "<dict>") -> LatticeConfig:
    """Validate a mapping into a LatticeConfig; errors name the source and the key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a lattice config must be a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(LatticeConfig)}
    for key in data:
        if key not in fields:
            raise ConfigError(f"{source}: unknown config key '{key}' (known: {', '.join(fields)})")
    for name, f in fields.items():
        if f.default is dataclasses.MISSING and name not in data:
            raise ConfigError(f"{source}: missing required config key '{name}'")
    values = dict(data)
    for key in ("half_tile_m", "v_max_m_s", "a_max_m_s2", "rho", "edge_cost_factor", "t_max_s", "stretch"):
        if _is_int(values.get(key)):
            values[key] = float(values[key])
    try:
        return LatticeConfig(**values)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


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
