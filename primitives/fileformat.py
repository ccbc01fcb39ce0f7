"""The lattice file format, version 1: a JSON document, header plus a sparse edge list.

See ``primitives/FORMAT.md`` for the field-by-field description. This module turns a document
into typed arrays (:class:`LatticeData`) and back, checking structure: every field present,
no unknown field, every value of the right type and shape. Errors name the field and, for edge
fields, the edge id. Semantic checks (end states, limits, costs) are in
:mod:`primitives.validate`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

FORMAT_NAME = "uav-active-search/motion-primitive-lattice"
FORMAT_VERSION = 1
N_COEFFS = 6

HEADER_FIELDS = (
    "format", "version", "name", "dims", "q", "rho", "v_max_m_s", "a_max_m_s2", "t_max_s", "tiling",
    "tile_size_m", "max_edges_per_vertex", "dispersion_history", "vertex_states", "build", "edges",
)
EDGE_FIELDS = ("from", "to", "tile", "duration_s", "cost", "coeffs")


class LatticeFormatError(ValueError):
    """A lattice document or file that cannot be used; the message names the field and edge."""


@dataclass(frozen=True, eq=False)
class LatticeData:
    """The content of a lattice file as arrays (shapes: V vertices, E edges, D = dims).

    vertex_states (V, q*D) [p.., v.., (a..)]; dispersion_history (V',) non-increasing;
    tile_size_m (D,); edge_from, edge_to (E,) int64; edge_tile (E, D) int64;
    duration_s, cost (E,); coeffs (E, D, 6) ascending powers, position relative to start.
    build: provenance (the config that produced it), not part of the lattice identity.
    """

    name: str
    dims: int
    q: int
    rho: float
    v_max_m_s: float
    a_max_m_s2: float
    t_max_s: float
    tiling: bool
    tile_size_m: FloatArray
    max_edges_per_vertex: int
    dispersion_history: FloatArray
    vertex_states: FloatArray
    edge_from: IntArray
    edge_to: IntArray
    edge_tile: IntArray
    duration_s: FloatArray
    cost: FloatArray
    coeffs: FloatArray
    build: dict[str, Any] = field(default_factory=dict)


def _get(doc: dict[str, Any], key: str, where: str) -> Any:
    if key not in doc:
        raise LatticeFormatError(f"{where}missing field '{key}'")
    return doc[key]


def _check_keys(doc: object, known: tuple[str, ...], where: str) -> dict[str, Any]:
    if not isinstance(doc, dict):
        raise LatticeFormatError(f"{where}must be a JSON object, got {type(doc).__name__}")
    for key in doc:
        if key not in known:
            raise LatticeFormatError(f"{where}unknown field '{key}'")
    for key in known:
        _get(doc, key, where)
    return doc


def _int(value: object, key: str, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise LatticeFormatError(f"{where}field '{key}' must be an integer, got {value!r}")
    return value


def _number(value: object, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise LatticeFormatError(f"{where}field '{key}' must be a finite number, got {value!r}")
    return float(value)


def _array(value: object, key: str, shape: tuple[int | None, ...], where: str, integer: bool = False,
           ) -> npt.NDArray[Any]:
    """A finite numeric array of the given shape (None: any length) from nested JSON lists."""
    want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise LatticeFormatError(f"{where}field '{key}' must be a {want} array of numbers") from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        raise LatticeFormatError(f"{where}field '{key}' must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise LatticeFormatError(f"{where}field '{key}' must contain only finite numbers")
    if integer:
        if np.any(arr != np.round(arr)):
            raise LatticeFormatError(f"{where}field '{key}' must contain integers")
        return arr.astype(np.int64)
    return arr


def _parse_edges(raw: object, dims: int) -> tuple[npt.NDArray[Any], ...]:
    if not isinstance(raw, list):
        raise LatticeFormatError(f"field 'edges' must be a list, got {type(raw).__name__}")
    E = len(raw)
    fr, to = np.zeros(E, np.int64), np.zeros(E, np.int64)
    tile = np.zeros((E, dims), np.int64)
    dur, cost = np.zeros(E), np.zeros(E)
    coeffs = np.zeros((E, dims, N_COEFFS))
    for i, edge in enumerate(raw):
        where = f"edge {i}: "
        e = _check_keys(edge, EDGE_FIELDS, where)
        fr[i], to[i] = _int(e["from"], "from", where), _int(e["to"], "to", where)
        tile[i] = _array(e["tile"], "tile", (dims,), where, integer=True)
        dur[i], cost[i] = _number(e["duration_s"], "duration_s", where), _number(e["cost"], "cost", where)
        coeffs[i] = _array(e["coeffs"], "coeffs", (dims, N_COEFFS), where)
    return fr, to, tile, dur, cost, coeffs


def from_document(doc: object) -> LatticeData:
    """Structural parse of a version-1 document (a dict from JSON) into LatticeData."""
    if isinstance(doc, dict):
        if doc.get("format", FORMAT_NAME) != FORMAT_NAME:
            raise LatticeFormatError(f"field 'format' must be {FORMAT_NAME!r}, got {doc['format']!r}")
        if "version" in doc and doc["version"] != FORMAT_VERSION:
            raise LatticeFormatError(
                f"unknown lattice file version {doc['version']!r} in field 'version' "
                f"(this software reads version {FORMAT_VERSION})")
    d = _check_keys(doc, HEADER_FIELDS, "")
    dims, q = _int(d["dims"], "dims", ""), _int(d["q"], "q", "")
    if dims not in (2, 3) or q not in (2, 3):
        raise LatticeFormatError(f"fields 'dims' and 'q' must each be 2 or 3, got dims={dims}, q={q}")
    kinds = (("tiling", bool, "a boolean"), ("name", str, "a string"), ("build", dict, "an object"))
    for key, kind, name in kinds:
        if not isinstance(d[key], kind):
            raise LatticeFormatError(f"field '{key}' must be {name}, got {d[key]!r}")
    fr, to, tile, dur, cost, coeffs = _parse_edges(d["edges"], dims)
    return LatticeData(
        name=d["name"], dims=dims, q=q, rho=_number(d["rho"], "rho", ""),
        v_max_m_s=_number(d["v_max_m_s"], "v_max_m_s", ""),
        a_max_m_s2=_number(d["a_max_m_s2"], "a_max_m_s2", ""),
        t_max_s=_number(d["t_max_s"], "t_max_s", ""), tiling=d["tiling"],
        tile_size_m=_array(d["tile_size_m"], "tile_size_m", (dims,), ""),
        max_edges_per_vertex=_int(d["max_edges_per_vertex"], "max_edges_per_vertex", ""),
        dispersion_history=_array(d["dispersion_history"], "dispersion_history", (None,), ""),
        vertex_states=_array(d["vertex_states"], "vertex_states", (None, q * dims), ""),
        edge_from=fr, edge_to=to, edge_tile=tile, duration_s=dur, cost=cost, coeffs=coeffs,
        build=dict(d["build"]),
    )


def content_document(data: LatticeData) -> dict[str, Any]:
    """The document without 'name' and 'build': what the lattice identity is computed over."""
    edges = [
        {"from": int(data.edge_from[i]), "to": int(data.edge_to[i]), "tile": data.edge_tile[i].tolist(),
         "duration_s": float(data.duration_s[i]), "cost": float(data.cost[i]),
         "coeffs": data.coeffs[i].tolist()}
        for i in range(data.edge_from.shape[0])
    ]
    return {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "dims": data.dims, "q": data.q,
        "rho": data.rho, "v_max_m_s": data.v_max_m_s, "a_max_m_s2": data.a_max_m_s2, "t_max_s": data.t_max_s,
        "tiling": data.tiling, "tile_size_m": data.tile_size_m.tolist(),
        "max_edges_per_vertex": data.max_edges_per_vertex,
        "dispersion_history": data.dispersion_history.tolist(), "vertex_states": data.vertex_states.tolist(),
        "edges": edges,
    }


def to_document(data: LatticeData) -> dict[str, Any]:
    """The full version-1 document (JSON-ready; floats round-trip exactly)."""
    doc = content_document(data)
    doc["name"], doc["build"] = data.name, data.build
    return {key: doc[key] for key in HEADER_FIELDS}


def write(path: str | Path, data: LatticeData) -> None:
    """Write the document as JSON: header fields one per line, one edge per line."""
    doc = to_document(data)
    lines = ["{"]
    for key in HEADER_FIELDS[:-1]:
        lines.append(f"  {json.dumps(key)}: {json.dumps(doc[key])},")
    edge_lines = ",\n".join("    " + json.dumps(e) for e in doc["edges"])
    lines.append('  "edges": [\n' + edge_lines + "\n  ]" if doc["edges"] else '  "edges": []')
    lines.append("}")
    Path(path).write_text("\n".join(lines) + "\n")


def read(path: str | Path) -> LatticeData:
    """Read and structurally parse a lattice file (errors name the path, field and edge)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except OSError as exc:
        raise LatticeFormatError(f"{p}: cannot read lattice file: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise LatticeFormatError(f"{p}: not valid JSON: {exc}") from None
    try:
        return from_document(doc)
    except LatticeFormatError as exc:
        raise LatticeFormatError(f"{p}: {exc}") from None
