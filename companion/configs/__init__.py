"""Default YAML configs (``mission.yaml``, ``sensor.yaml``, ...) and the one loader of every typed config.

Every config is a frozen pydantic dataclass (``companion.configs.loader``); ``load_config`` builds
one from a parsed YAML mapping, ``load_config_file`` from a YAML file, ``replace_config`` changes
fields of one (CLI overrides); a bad value is one line naming the file, the key path and the problem.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml

from companion.configs.loader import (
    CONFIG,
    Finite,
    Flag,
    Integer,
    NonNegative,
    Number,
    Positive,
    Section,
    Text,
    format_validation_error,
    load_config,
    replace_config,
)

__all__ = [
    "CONFIG", "CONFIG_DIR", "Finite", "Flag", "Integer", "NonNegative", "Number", "Positive", "Section",
    "Text", "default_config_path", "format_validation_error", "load_config", "load_config_file",
    "load_yaml_mapping", "replace_config",
]

C = TypeVar("C")

CONFIG_DIR = Path(__file__).resolve().parent


def default_config_path(name: str) -> Path:
    """Path of a shipped default config, e.g. ``default_config_path("worlds")``."""
    path = CONFIG_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"no shipped config named {name!r} in {CONFIG_DIR}")
    return path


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


def load_config_file(cls: type[C], path: Path | str, *, error: type[ValueError] = ValueError) -> C:
    """``load_config`` of a YAML file of ``cls`` keys; errors name the file."""
    p = Path(path)
    try:
        data = load_yaml_mapping(p)
    except OSError as exc:
        raise error(f"{p}: cannot read config: {exc.strerror}") from None
    except ValueError as exc:
        raise error(str(exc)) from None
    return load_config(cls, data, str(p), error=error)
