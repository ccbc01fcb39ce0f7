"""The one config loader: a parsed YAML mapping -> a frozen, typed config (pydantic v2 dataclasses).

Every config class in the tree is a ``pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)``
(unknown keys are errors, schemas are built on first use). Its field types say what a value may
be; the scalar aliases below are strict (a number is an int or a float but never a bool or a
string, an integer is never 1.0, a flag is only true/false), ranges are ``Field`` constraints, and
checks that need several fields are ``model_validator(mode="after")`` methods.

``load_config(cls, data, where)`` validates and raises one line naming ``where`` (the file),
the key path and the problem, e.g. ``mission.yaml: planner.params.horizon: must be >= 1, got 0``;
``format_validation_error`` is that formatter, for callers that build a config themselves.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Annotated, Any, TypeVar

from pydantic import BeforeValidator, ConfigDict, Field, Strict, TypeAdapter, ValidationError

C = TypeVar("C")
T = TypeVar("T")

CONFIG = ConfigDict(extra="forbid", defer_build=True)
"""The pydantic config of every config class: unknown keys rejected, schema built on first use."""

Number = Annotated[float, Strict()]
"""An int or a float (stored as float); not a bool, not a string."""
Finite = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Positive = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
"""A positive finite number."""
NonNegative = Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False)]
"""A finite number >= 0."""
Integer = Annotated[int, Strict()]
"""An integer (not a bool, not 1.0)."""
Flag = Annotated[bool, Strict()]
"""true or false only."""
Text = Annotated[str, Strict()]


def _empty_if_none(value: Any) -> Any:
    return {} if value is None else value


Section = Annotated[T, BeforeValidator(_empty_if_none)]
"""A nested config section (or a free mapping); given with no keys (YAML null), it takes its defaults."""


_ADAPTERS: dict[Any, TypeAdapter[Any]] = {}


def _adapter(cls: Any) -> TypeAdapter[Any]:
    """The validator of ``cls``, built once (on first use: schemas are deferred, see CONFIG)."""
    adapter = _ADAPTERS.get(cls)
    if adapter is None:
        adapter = _ADAPTERS[cls] = TypeAdapter(cls)
    return adapter


def load_config(
    cls: type[C],
    data: Any,
    where: str = "",
    *,
    context: Mapping[str, Any] | None = None,
    error: type[ValueError] = ValueError,
) -> C:
    """Validate ``data`` (a mapping) into ``cls``; ``error`` (one line, see the module) on bad input.

    ``context`` reaches the field validators (e.g. the folder relative paths are taken from).
    """
    try:
        return typing.cast(C, _adapter(cls).validate_python(data, context=dict(context or {})))
    except ValidationError as exc:
        raise error(format_validation_error(exc, where, cls)) from None


def replace_config(config: C, where: str = "", **changes: Any) -> C:
    """``dataclasses.replace`` through the loader: the changed config, or one-line ``ValueError``."""
    values = {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.init}  # type: ignore[arg-type]
    return load_config(type(config), {**values, **changes}, where)


def format_validation_error(exc: ValidationError, where: str = "", root: Any = None) -> str:
    """One line: ``WHERE: KEY.PATH: problem`` of the first error (and how many more there are)."""
    errors = exc.errors(include_url=False)
    # an unknown key first: a misspelt key also shows up as a missing one, the typo is the news
    errors.sort(key=lambda e: e["type"] not in _UNKNOWN_KEY)
    first = errors[0]
    loc = tuple(first["loc"])
    key = _dotted(loc)
    kind = first["type"]
    if kind in _UNKNOWN_KEY:
        parent = _dotted(loc[:-1])
        known = _known_keys(root, loc[:-1])
        where_known = f" in {parent}" if parent else ""
        text = f"unknown key {key!r}" + (f" (known{where_known}: {', '.join(known)})" if known else "")
    elif kind in ("missing", "missing_argument") and loc and isinstance(loc[-1], int):
        n = _fixed_length(root, loc[:-1])
        got = len(first["input"]) if isinstance(first["input"], list | tuple) else first["input"]
        want = str(n) if n is not None else f"more than {loc[-1]}"
        text = f"{_dotted(loc[:-1])}: must have {want} values, got {got}"
    elif kind in ("missing", "missing_argument"):
        text = f"missing required key {key!r}"
    elif kind == "too_long" and _fixed_length(root, loc) is not None:
        got = (first.get("ctx") or {}).get("actual_length")
        text = f"{key}: must have {_fixed_length(root, loc)} values, got {got}"
    else:
        problem = _problem(first)
        text = f"{key}: {problem}" if key else problem
    if len(errors) > 1:
        text += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
    return f"{where}: {text}" if where else text


_UNKNOWN_KEY = ("extra_forbidden", "unexpected_keyword_argument")


def _dotted(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


_TYPE_WORDS = {
    "float_type": "a number", "float_parsing": "a number",
    "int_type": "an integer", "int_parsing": "an integer", "int_from_float": "an integer",
    "bool_type": "true or false", "bool_parsing": "true or false",
    "string_type": "a string", "tuple_type": "a list", "list_type": "a list",
    "path_type": "a path", "finite_number": "a finite number",
}
_BOUNDS = {"greater_than": (">", "gt"), "greater_than_equal": (">=", "ge"),
           "less_than": ("<", "lt"), "less_than_equal": ("<=", "le")}
_MAPPING_TYPES = {"dataclass_type", "dict_type", "model_type", "mapping_type", "model_attributes_type"}


def _problem(err: Any) -> str:
    kind, value, ctx = err["type"], err.get("input"), err.get("ctx") or {}
    if kind in ("value_error", "assertion_error"):
        return str(ctx.get("error", err["msg"]))
    if kind in _TYPE_WORDS:
        return f"must be {_TYPE_WORDS[kind]}, got {value!r}"
    if kind in _BOUNDS:
        op, name = _BOUNDS[kind]
        bound = ctx[name]
        bound = int(bound) if isinstance(bound, float) and bound.is_integer() else bound
        return f"must be {op} {bound}, got {value!r}"
    if kind in ("literal_error", "enum"):
        return f"must be one of {ctx.get('expected')}, got {value!r}"
    if kind in ("too_short", "too_long"):
        bound = "at least" if kind == "too_short" else "at most"
        n = ctx.get("min_length" if kind == "too_short" else "max_length")
        return f"must have {bound} {n} value{'s' if n != 1 else ''}, got {ctx.get('actual_length')}"
    if kind == "string_too_short":
        return f"must have at least {ctx.get('min_length')} character(s), got {value!r}"
    if kind in _MAPPING_TYPES:
        return f"must be a mapping, got {'null' if value is None else type(value).__name__}"
    msg = str(err["msg"])
    return f"{msg[:1].lower()}{msg[1:]}, got {value!r}"


def _hint_at(root: Any, loc: tuple[Any, ...]) -> Any:
    """The (unwrapped) type found at ``loc`` below the config class ``root`` (None if unknown)."""
    hint = _unwrap(root)
    for part in loc:
        if isinstance(hint, type) and dataclasses.is_dataclass(hint) and isinstance(part, str):
            hint = typing.get_type_hints(hint).get(part)
        elif typing.get_origin(hint) in (dict, Mapping) and isinstance(part, str):
            hint = typing.get_args(hint)[-1] if typing.get_args(hint) else None
        elif typing.get_origin(hint) is tuple and isinstance(part, int):
            args = typing.get_args(hint)
            if len(args) == 2 and args[1] is Ellipsis:
                hint = args[0]
            else:
                hint = args[part] if part < len(args) else None
        else:
            return None
        hint = _unwrap(hint)
    return hint


def _known_keys(root: Any, loc: tuple[Any, ...]) -> list[str]:
    """The field names of the config class found at ``loc`` below ``root`` (empty if none)."""
    hint = _hint_at(root, loc)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return [f.name for f in dataclasses.fields(hint) if f.init]
    return []


def _fixed_length(root: Any, loc: tuple[Any, ...]) -> int | None:
    """How many values the fixed-length tuple at ``loc`` takes (None: not one)."""
    hint = _hint_at(root, loc)
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if not (len(args) == 2 and args[1] is Ellipsis):
            return len(args)
    return None


def _unwrap(hint: Any) -> Any:
    """Annotated[X, ...] -> X; X | None -> X."""
    while True:
        if typing.get_origin(hint) is Annotated:
            hint = typing.get_args(hint)[0]
            continue
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(hint) if a is not type(None)]
            if len(args) == 1:
                hint = args[0]
                continue
        return hint
