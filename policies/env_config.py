"""Settings of the search environment (single and batched), loaded from ``policies/configs/env.yaml``.

The YAML has top-level scalars and one section per part, each loaded into that part's typed
config (unknown keys are rejected naming the section and the key)::

    lattice: paper             # a shipped lattice (primitives/data/NAME.json) or a path
    sample_dt_s: 0.1           # sensing sample spacing along a primitive (s)
    max_steps: null            # truncate episodes after this many steps (null = never)
    invalid_action: noop       # "noop" or "raise" (see policies.env)
    world_files: []            # world files to cycle through; empty = generate worlds
    search: {...}              # companion.simulate.SearchConfig (budget, altitude, found threshold)
    observation: {...}         # companion.observation.ObservationConfig
    reward: {...}              # policies.reward.RewardConfig
    world: {...}               # companion.worlds.WorldConfig for generated worlds
    sensor: {...}              # companion.sensor.SensorConfig the belief assumes
    true_sensor: null          # the simulated camera when it differs (model mismatch)

Relative paths in a YAML file are resolved against the file's directory.
"""

from __future__ import annotations

import functools
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.configs import config_from_dict, load_yaml_mapping
from companion.observation import ObservationConfig
from companion.search import EdgeTable, build_edge_table
from companion.sensor import SensorConfig
from companion.simulate import SearchConfig
from companion.worlds import WorldConfig
from policies.reward import RewardConfig
from primitives.lattice import Lattice

INVALID_ACTIONS = ("noop", "raise")
DEFAULT_ENV_CONFIG = Path(__file__).resolve().parent / "configs" / "env.yaml"
SHIPPED_LATTICES = Path(__file__).resolve().parents[1] / "primitives" / "data"


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an environment's episodes (module docstring for the fields)."""

    lattice: str = "paper"
    sample_dt_s: float = 0.1
    max_steps: int | None = None
    invalid_action: str = "noop"
    world_files: tuple[str, ...] = ()
    search: SearchConfig = field(default_factory=SearchConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    true_sensor: SensorConfig | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.lattice, str) or not self.lattice:
            raise ValueError(f"EnvConfig.lattice must be a lattice name or path, got {self.lattice!r}")
        if not (isinstance(self.sample_dt_s, int | float) and math.isfinite(self.sample_dt_s)
                and self.sample_dt_s > 0):
            raise ValueError(f"EnvConfig.sample_dt_s must be a positive number of seconds, "
                             f"got {self.sample_dt_s!r}")
        steps = self.max_steps
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise ValueError(f"EnvConfig.max_steps must be null or an integer >= 1, got {self.max_steps!r}")
        if self.invalid_action not in INVALID_ACTIONS:
            raise ValueError(f"EnvConfig.invalid_action must be one of {INVALID_ACTIONS}, "
                             f"got {self.invalid_action!r}")
        files = self.world_files
        if not isinstance(files, list | tuple) or not all(isinstance(f, str | Path) for f in files):
            raise ValueError(f"EnvConfig.world_files must be a list of paths, got {files!r}")
        object.__setattr__(self, "world_files", tuple(str(f) for f in files))
        for name, kind in _SECTIONS.items():
            value = getattr(self, name)
            if not (isinstance(value, kind) or (name == "true_sensor" and value is None)):
                raise ValueError(f"EnvConfig.{name} must be a {kind.__name__}, got {type(value).__name__}")

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "",
                  base_dir: Path | None = None) -> EnvConfig:
        """From a parsed YAML mapping; relative paths are resolved against base_dir (default: as given)."""
        prefix = f"{where}: " if where else ""
        if not isinstance(data, typing.Mapping):
            raise ValueError(f"{prefix}EnvConfig config must be a mapping, got {type(data).__name__}")
        values = dict(data)
        for name in _SECTIONS:
            if name in values and values[name] is not None:
                values[name] = _load_section(name, values[name], f"{prefix}{name}")
            elif name in values and name != "true_sensor":
                raise ValueError(f"{prefix}EnvConfig.{name} must be a mapping, got null")
        if base_dir is not None:
            if isinstance(values.get("world_files"), list):
                values["world_files"] = [str(_resolve(base_dir, f)) for f in values["world_files"]]
            lat = values.get("lattice")
            if isinstance(lat, str) and _is_path(lat):
                values["lattice"] = str(_resolve(base_dir, lat))
        return config_from_dict(cls, values, where)

    @classmethod
    def from_yaml(cls, path: Path | str = DEFAULT_ENV_CONFIG) -> EnvConfig:
        """From a YAML file (default: the shipped policies/configs/env.yaml)."""
        path = Path(path)
        return cls.from_dict(load_yaml_mapping(path), where=str(path), base_dir=path.resolve().parent)

    def to_dict(self) -> dict[str, Any]:
        """YAML/JSON-ready mapping that from_dict reads back."""
        out: dict[str, Any] = {"lattice": self.lattice, "sample_dt_s": self.sample_dt_s,
                               "max_steps": self.max_steps, "invalid_action": self.invalid_action,
                               "world_files": list(self.world_files)}
        out["search"] = {"budget_j": self.search.budget_j, "altitude_m": self.search.altitude_m,
                         "found_threshold": self.search.found_threshold}
        for name in ("observation", "reward", "world", "sensor"):
            out[name] = getattr(self, name).to_dict()
        out["true_sensor"] = None if self.true_sensor is None else self.true_sensor.to_dict()
        return out

    def lattice_path(self) -> Path:
        """The lattice file: a shipped name (primitives/data/NAME.json) or a path."""
        if not _is_path(self.lattice):
            path = SHIPPED_LATTICES / f"{self.lattice}.json"
            if not path.is_file():
                names = sorted(p.stem for p in SHIPPED_LATTICES.glob("*.json"))
                raise ValueError(f"EnvConfig.lattice: no shipped lattice named {self.lattice!r} "
                                 f"(shipped: {names})")
            return path
        path = Path(self.lattice)
        if not path.is_file():
            raise ValueError(f"EnvConfig.lattice: no lattice file at {path}")
        return path

    def edge_table(self) -> EdgeTable:
        """The lattice's edge table (built once per process per file and sample spacing)."""
        path = self.lattice_path().resolve()
        return _edge_table(str(path), path.stat().st_mtime_ns, float(self.sample_dt_s))


def _search_config(data: Any, where: str) -> SearchConfig:
    if isinstance(data, typing.Mapping) and "altitude_m" in data:
        alt = data["altitude_m"]
        if alt is not None and (isinstance(alt, bool) or not isinstance(alt, int | float)):
            raise ValueError(f"{where}: SearchConfig.altitude_m must be a number of metres or null, "
                             f"got {alt!r}")
    return config_from_dict(SearchConfig, data, where)


_LOADERS: dict[str, typing.Callable[[Any, str], Any]] = {
    "search": _search_config,
    "observation": ObservationConfig.from_dict,
    "reward": RewardConfig.from_dict,
    "world": WorldConfig.from_dict,
    "sensor": SensorConfig.from_dict,
    "true_sensor": SensorConfig.from_dict,
}
_SECTIONS: dict[str, type] = {"search": SearchConfig, "observation": ObservationConfig,
                              "reward": RewardConfig, "world": WorldConfig, "sensor": SensorConfig,
                              "true_sensor": SensorConfig}


def _load_section(name: str, data: Any, where: str) -> Any:
    return _LOADERS[name](data, where)


def _is_path(ref: str) -> bool:
    return "/" in ref or "\\" in ref or ref.endswith(".json")


def _resolve(base_dir: Path, ref: Any) -> Any:
    if not isinstance(ref, str | Path):
        return ref  # rejected by EnvConfig with the field's name
    p = Path(ref).expanduser()
    return p if p.is_absolute() else base_dir / p


@functools.lru_cache(maxsize=8)
def _edge_table(path: str, mtime_ns: int, sample_dt_s: float) -> EdgeTable:
    del mtime_ns  # part of the cache key: a rebuilt file is loaded again
    return build_edge_table(Lattice.load(path), sample_dt_s)
