"""The world file format (read by the benchmark, the training environment and the SITL camera),
and the validation of a World's fields.

A world file is a zip archive (``.npz``, so ``numpy.load`` can open it too) holding:

* ``header.json``: ``{"format": "uav-active-search/world", "version": 1, "seed", "kl", "tau",
  "start_cell", "grid": {"shape", "cell_m", "origin_ne_m"}, "config": {WorldConfig keys}}``;
* ``truth_density.npy`` (H, W) float64, ``prior.npy`` (H, W) float64, ``targets.npy`` (K, 2)
  int64, ``no_fly.npy`` (H, W) bool.

Files are byte-identical for identical worlds (fixed zip timestamps, sorted JSON keys) and are
written atomically (a temporary file renamed over the target). Loading checks every field and
raises ``WorldFileError`` naming the path and the field.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from companion.atomic_write import write_atomic
from companion.core.frames import GridSpec
from companion.worlds.world import World, WorldConfig, prior_truth_kl

WORLD_FORMAT = "uav-active-search/world"
WORLD_FORMAT_VERSION = 1
_ARRAYS = {"truth_density": np.float64, "prior": np.float64, "targets": np.int64, "no_fly": np.bool_}
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_KL_RTOL = 1e-9


class WorldFileError(ValueError):
    """A world file that cannot be read or fails validation (the message names path and field)."""


def _header(world: World) -> dict[str, Any]:
    g = world.grid
    return {
        "format": WORLD_FORMAT, "version": WORLD_FORMAT_VERSION, "seed": world.seed, "kl": world.kl,
        "tau": world.tau, "start_cell": list(world.start_cell),
        "grid": {"shape": list(g.shape), "cell_m": g.cell_m, "origin_ne_m": list(g.origin_ne_m)},
        "config": world.config.to_dict(),
    }


def world_bytes(world: World) -> bytes:
    """The file content of ``world`` (deterministic: same world, same bytes)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        entries = [("header.json", json.dumps(_header(world), sort_keys=True, indent=1).encode())]
        for name in _ARRAYS:
            arr_buf = io.BytesIO()
            np.lib.format.write_array(arr_buf, np.ascontiguousarray(getattr(world, name)), allow_pickle=False)
            entries.append((f"{name}.npy", arr_buf.getvalue()))
        for name, data in entries:
            info = zipfile.ZipInfo(name, date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, data)
    return buf.getvalue()


def save_world(world: World, path: Path | str) -> Path:
    """Write atomically to ``path`` (parent folders created); returns the path."""
    path = Path(path)
    data = world_bytes(world)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, data)
    return path


def load_world(path: Path | str) -> World:
    """Read and validate a world file written by save_world."""
    path = Path(path)
    if not path.is_file():
        raise WorldFileError(f"{path}: no such world file")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            header = _read_header(zf, names, path)
            arrays = {name: _read_array(zf, names, name, dtype, path) for name, dtype in _ARRAYS.items()}
    except zipfile.BadZipFile:
        raise WorldFileError(f"{path}: not a world file (not a zip archive)") from None
    try:
        config = WorldConfig.from_dict(_field(header, "config", dict, path), where=f"{path}: field 'config'")
        grid = _grid(_field(header, "grid", dict, path), path)
    except ValueError as exc:
        raise WorldFileError(str(exc)) from None
    targets = arrays["targets"]
    target_mask = _target_mask(arrays, grid, path)
    start = _field(header, "start_cell", list, path)
    if len(start) != 2 or not all(isinstance(v, int) for v in start):
        raise WorldFileError(f"{path}: field 'start_cell' must be two integers, got {start!r}")
    kl = float(_field(header, "kl", (int, float), path))
    try:
        world = World(grid, arrays["truth_density"], targets, target_mask, arrays["prior"], arrays["no_fly"],
                      int(_field(header, "seed", int, path)), config, kl,
                      float(_field(header, "tau", (int, float), path)), (start[0], start[1]))
        recomputed = prior_truth_kl(world.truth_density, world.prior, config)
    except ValueError as exc:
        raise WorldFileError(f"{path}: {exc}") from None
    if not math.isclose(recomputed, kl, rel_tol=_KL_RTOL, abs_tol=1e-12):
        raise WorldFileError(f"{path}: field 'kl' = {kl!r} does not match the maps' KL {recomputed!r}")
    return world


def _target_mask(arrays: dict[str, np.ndarray], grid: GridSpec, path: Path) -> np.ndarray:
    """Check the array shapes against the grid; the (H, W) mask of the in-grid targets."""
    targets = arrays["targets"]
    if targets.ndim != 2 or targets.shape[1:] != (2,):
        raise WorldFileError(f"{path}: field 'targets' must have shape (K, 2), got {targets.shape}")
    for name in ("truth_density", "prior", "no_fly"):
        if arrays[name].shape != grid.shape:
            raise WorldFileError(
                f"{path}: field {name!r} must have shape {grid.shape}, got {arrays[name].shape}"
            )
    mask = np.zeros(grid.shape, dtype=bool)
    inside = grid.contains_cells(targets)
    mask[targets[inside, 0], targets[inside, 1]] = True
    return mask


def _read_header(zf: zipfile.ZipFile, names: set[str], path: Path) -> dict[str, Any]:
    if "header.json" not in names:
        raise WorldFileError(f"{path}: not a world file (no header.json)")
    try:
        header = json.loads(zf.read("header.json"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise WorldFileError(f"{path}: field 'header.json' is not valid JSON: {exc}") from None
    if not isinstance(header, dict):
        raise WorldFileError(f"{path}: field 'header.json' must be a JSON object")
    if header.get("format") != WORLD_FORMAT:
        raise WorldFileError(f"{path}: field 'format' is {header.get('format')!r}, expected {WORLD_FORMAT!r}")
    if header.get("version") != WORLD_FORMAT_VERSION:
        raise WorldFileError(f"{path}: field 'version' is {header.get('version')!r}; this code reads "
                             f"version {WORLD_FORMAT_VERSION}")
    return header


def _read_array(zf: zipfile.ZipFile, names: set[str], name: str, dtype: type, path: Path) -> np.ndarray:
    entry = f"{name}.npy"
    if entry not in names:
        raise WorldFileError(f"{path}: field {name!r} is missing")
    try:
        arr = np.lib.format.read_array(io.BytesIO(zf.read(entry)), allow_pickle=False)
    except ValueError as exc:
        raise WorldFileError(f"{path}: field {name!r} is not a readable array: {exc}") from None
    if arr.dtype != dtype:
        raise WorldFileError(f"{path}: field {name!r} must have dtype {np.dtype(dtype)}, got {arr.dtype}")
    return arr


def _field(header: dict[str, Any], key: str, kind: type | tuple[type, ...], path: Path) -> Any:
    if key not in header:
        raise WorldFileError(f"{path}: field {key!r} is missing from header.json")
    value = header[key]
    if isinstance(value, bool) or not isinstance(value, kind):
        raise WorldFileError(f"{path}: field {key!r} has the wrong type: {value!r}")
    return value


def _grid(g: dict[str, Any], path: Path) -> GridSpec:
    try:
        shape, cell_m, origin = g["shape"], g["cell_m"], g["origin_ne_m"]
        return GridSpec((int(shape[0]), int(shape[1])), float(cell_m), (float(origin[0]), float(origin[1])))
    except (KeyError, TypeError, IndexError, ValueError) as exc:
        raise WorldFileError(f"{path}: field 'grid' is invalid: {exc!r}") from None
