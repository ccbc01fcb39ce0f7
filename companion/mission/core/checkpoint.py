"""Atomic checkpoints of what a mission has learned: belief, budget, node, found targets (pure file I/O).

A checkpoint is one ``.npz`` file: the belief's ``to_arrays()`` fields prefixed ``belief_``,
plus ``version``, ``lattice_identity`` (the primitive library it was flown with), ``spent_j``
(energy spent so far), ``vertex`` / ``node_ne_m`` (the lattice node), ``found_cells`` (K, 2) /
``found_t_s`` (K,), ``decisions``, ``t_vehicle_s``, and ``battery_baseline_j`` / ``carried_j``
(the battery's consumed-energy reading at arming and the spend carried into it, so that a
resumed mission also counts what the battery drew after the checkpoint), and where its belief
stands in the detection record: ``record_start_bytes`` (where the mission's first fused frame
begins in ``detections.rec``), ``record_end_bytes`` (the byte offset just after the last frame
fused into this belief; -1: unknown, a checkpoint of an older version) and ``record_count`` (the
mission's fused frames in this belief). ``--resume`` replays every record after
``record_end_bytes`` (:mod:`companion.mission.core.resume`), so a crash between two checkpoints loses
no fused frame.

It is written to a temporary file in the same folder, flushed to disk and renamed over the old
one (``os.replace``), so a crash at any moment leaves either the previous or the new
checkpoint, never a torn one. ``companion run --resume`` loads it and continues without losing
what was learned.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.atomic_write import write_atomic
from companion.core.belief import BeliefMap
from companion.core.frames import GridSpec

CHECKPOINT_FORMAT_VERSION = 1
FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or does not fit the mission; names the path and field."""


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """What a resumed mission needs (see the module docstring)."""

    belief: BeliefMap
    lattice_identity: str
    spent_j: float
    vertex: int
    node_ne_m: FloatArray
    found_cells: IntArray
    found_t_s: FloatArray
    decisions: int
    t_vehicle_s: float
    battery_baseline_j: float = math.nan
    carried_j: float = 0.0
    record_start_bytes: int = 0
    record_end_bytes: int = -1
    record_count: int = 0

    def to_arrays(self) -> dict[str, Any]:
        arrays: dict[str, Any] = {f"belief_{k}": v for k, v in self.belief.to_arrays().items()}
        arrays.update(
            version=np.array(CHECKPOINT_FORMAT_VERSION, dtype=np.int64),
            lattice_identity=np.array(self.lattice_identity),
            spent_j=np.array(self.spent_j, dtype=np.float64),
            vertex=np.array(self.vertex, dtype=np.int64),
            node_ne_m=np.asarray(self.node_ne_m, dtype=np.float64),
            found_cells=np.asarray(self.found_cells, dtype=np.int64).reshape(-1, 2),
            found_t_s=np.asarray(self.found_t_s, dtype=np.float64).reshape(-1),
            decisions=np.array(self.decisions, dtype=np.int64),
            t_vehicle_s=np.array(self.t_vehicle_s),
            battery_baseline_j=np.array(self.battery_baseline_j, dtype=np.float64),
            carried_j=np.array(self.carried_j, dtype=np.float64),
            record_start_bytes=np.array(self.record_start_bytes, dtype=np.int64),
            record_end_bytes=np.array(self.record_end_bytes, dtype=np.int64),
            record_count=np.array(self.record_count, dtype=np.int64),
        )
        return arrays


def save_checkpoint(path: Path, ckpt: Checkpoint) -> None:
    """Write ckpt to path atomically (companion.atomic_write: same-folder tmp file, fsync, os.replace)."""
    path = Path(path)
    buf = io.BytesIO()
    np.savez(buf, **ckpt.to_arrays())
    write_atomic(path, buf.getvalue())


def _field(data: Any, name: str, path: Path) -> np.ndarray:
    try:
        return np.asarray(data[name])
    except KeyError:
        raise CheckpointError(f"checkpoint {path}: missing field {name!r}") from None


def load_checkpoint(path: Path) -> Checkpoint:
    """Read a checkpoint; CheckpointError naming the path and the field."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file (nothing to resume)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in data.files}
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path}: not a readable .npz file ({exc})") from None
    version = int(_field(arrays, "version", path))
    if version != CHECKPOINT_FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path}: field 'version' is {version}, this code reads {CHECKPOINT_FORMAT_VERSION}"
        )
    try:
        belief = BeliefMap.from_arrays(
            {k[len("belief_") :]: v for k, v in arrays.items() if k.startswith("belief_")}
        )
    except ValueError as exc:
        raise CheckpointError(f"checkpoint {path}: {exc}") from None
    cells = _field(arrays, "found_cells", path)
    times = _field(arrays, "found_t_s", path)
    node = _field(arrays, "node_ne_m", path)
    if cells.ndim != 2 or cells.shape[1] != 2 or times.shape != (cells.shape[0],) or node.shape != (2,):
        raise CheckpointError(
            f"checkpoint {path}: fields 'found_cells' (K, 2), 'found_t_s' (K,) and "
            f"'node_ne_m' (2,) have shapes {cells.shape}, {times.shape}, {node.shape}"
        )
    spent = float(_field(arrays, "spent_j", path))
    if not np.isfinite(spent) or spent < 0:
        raise CheckpointError(f"checkpoint {path}: field 'spent_j' = {spent!r} must be finite and >= 0")
    return Checkpoint(
        belief,
        str(_field(arrays, "lattice_identity", path)),
        spent,
        int(_field(arrays, "vertex", path)),
        node.astype(np.float64),
        cells.astype(np.int64),
        times.astype(np.float64),
        int(_field(arrays, "decisions", path)),
        float(_field(arrays, "t_vehicle_s", path)),
        float(arrays.get("battery_baseline_j", math.nan)),
        float(arrays.get("carried_j", 0.0)),
        *_record_fields(arrays, path),
    )


def _record_fields(arrays: dict[str, Any], path: Path) -> tuple[int, int, int]:
    """(record_start_bytes, record_end_bytes, record_count); (0, -1, 0) in checkpoints without them."""
    start = int(arrays.get("record_start_bytes", 0))
    end = int(arrays.get("record_end_bytes", -1))
    count = int(arrays.get("record_count", 0))
    if start < 0 or count < 0 or (end >= 0 and end < start):
        raise CheckpointError(
            f"checkpoint {path}: fields 'record_start_bytes' = {start}, 'record_end_bytes' = {end}, "
            f"'record_count' = {count} are inconsistent"
        )
    return start, end, count


def check_fits(ckpt: Checkpoint, grid: GridSpec, lattice_identity: str, n_vertices: int, path: Path) -> None:
    """Refuse to resume a checkpoint of another area or primitive library (CheckpointError)."""
    if ckpt.belief.grid != grid:
        raise CheckpointError(f"checkpoint {path}: its area {ckpt.belief.grid} is not the mission's {grid}")
    if ckpt.lattice_identity != lattice_identity:
        raise CheckpointError(f"checkpoint {path}: field 'lattice_identity' is another primitive library")
    if not 0 <= ckpt.vertex < n_vertices:
        raise CheckpointError(f"checkpoint {path}: field 'vertex' = {ckpt.vertex} is not a lattice vertex")
    if ckpt.found_cells.size and not np.all(grid.contains_cells(ckpt.found_cells)):
        raise CheckpointError(f"checkpoint {path}: field 'found_cells' has cells outside the area")
