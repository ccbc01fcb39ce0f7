"""Default YAML configs (``sensor.yaml``, ``worlds.yaml``) and the loader shared by the typed configs.

Every config is a frozen dataclass; ``config_from_dict`` builds one from a parsed YAML mapping,
rejecting unknown keys and values of the wrong type with the key's name.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

C = TypeVar("C")

CONFIG_DIR = Path(__file__).resolve().parent


def default_config_path(name: str) -> Path:
    """Path of a shipped default config, e.g. ``default_config_path("worlds")``."""
    path = CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"no shipped config named {name!r} in {CONFIG_DIR}")
    return path


def config_from_dict(cls: type[C], data: typing.Mapping[str, Any], where: str = "") -> C:
    """Build the frozen config dataclass ``cls`` from a mapping, checking keys and scalar types.

    Unknown keys and values of the wrong type raise ``ValueError`` naming the key (and
    ``where``, e.g. the YAML path). Missing keys take the dataclass defaults.
    """
    prefix = f"{where}: " if where else ""
    if not isinstance(data, typing.Mapping):
        raise ValueError(f"{prefix}{cls.__name__} config must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in names:
            known = ", ".join(sorted(names))
            raise ValueError(f"{prefix}unknown {cls.__name__} key {key!r} (known: {known})")
        kwargs[key] = _coerce(hints[key], value, f"{prefix}{cls.__name__}.{key}")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ValueError(f"{prefix}{exc}") from None


def _coerce(hint: Any, value: Any, name: str) -> Any:
    """Check/convert a scalar config value against its annotation (float, int, bool, str)."""
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{name} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{name} must be a string, got {value!r}")
        return value
    return value  # structured values are normalised and checked by the dataclass itself


def load_yaml_mapping(path: Path) -> dict[str, Any]:
    """Read a YAML file holding one mapping (an empty file is an empty mapping)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data
