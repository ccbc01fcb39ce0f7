"""The mission's final report: a JSON summary and a PNG of the path over the final belief.

``search_metrics`` computes what the belief says (coverage %, entropy reduction %, found
targets in cells and metres). A cell is *found* when its belief first reaches the found
threshold (latched, with the time, as in training); ``targets_found`` counts the found cells
whose final belief is still at or above it (*confirmed*), ``found_ever`` all of them.
``write_report`` writes ``report.json`` (atomically) and ``report.png`` (matplotlib, Agg
backend: no display needed) into the mission's log folder.
The JSON is the machine-readable record the demo's summary and the end-to-end test read.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.atomic_write import write_atomic
from companion.core.belief import BeliefMap
from companion.core.frames import GridSpec
from companion.core.metrics import coverage_pct, entropy_reduction_pct

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def search_metrics(
    belief: BeliefMap, start_prob: npt.ArrayLike, found_cells: IntArray, found_t_s: FloatArray
) -> dict[str, Any]:
    """Coverage, entropy and found targets of a final belief vs the belief the mission started from."""
    prob = belief.prob
    start = np.asarray(start_prob, dtype=np.float64)
    h0 = float(np.sum(_entropy(start)))
    centres = belief.grid.center_of(found_cells) if found_cells.size else np.zeros((0, 2))
    confirmed = [bool(prob[c[0], c[1]] >= belief.found_threshold) for c in found_cells]
    return {
        "coverage_pct": float(coverage_pct(start, prob)),
        "cells_seen_pct": float(100.0 * belief.covered_mask.mean()),
        "readings": int(belief.coverage.sum()),
        "entropy_start_bits": h0,
        "entropy_final_bits": belief.entropy_bits(),
        "entropy_reduction_pct": float(entropy_reduction_pct(h0, belief.entropy_bits())) if h0 > 0 else 0.0,
        "targets_found": int(sum(confirmed)),
        "found_ever": int(found_cells.shape[0]),
        "found": [
            {
                "cell": [int(c[0]), int(c[1])],
                "ne_m": [float(p[0]), float(p[1])],
                "t_vehicle_s": float(t),
                "belief": float(prob[c[0], c[1]]),
                "confirmed": ok,
            }
            for c, p, t, ok in zip(found_cells, centres, found_t_s, confirmed, strict=True)
        ],
    }


def _entropy(p: FloatArray) -> FloatArray:
    q = np.clip(p, 1e-300, 1.0)
    r = np.clip(1.0 - p, 1e-300, 1.0)
    return np.asarray(-(p * np.log2(q) + (1.0 - p) * np.log2(r)))


def jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def write_json_atomic(path: Path, data: Any) -> None:
    """JSON to path atomically (companion.atomic_write; NaN/inf written as null)."""
    text = json.dumps(jsonable(data), indent=2, sort_keys=False)
    write_atomic(path, text + "\n")


def plot_report(
    path: Path,
    grid: GridSpec,
    prob: FloatArray,
    path_ne_m: FloatArray,
    found_cells: IntArray,
    title: str,
    home_ne_m: tuple[float, float] = (0.0, 0.0),
    found_threshold: float = 0.95,
) -> None:
    """PNG of the final belief (east right, north up), the flown path and the found targets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    o_n, o_e = grid.origin_ne_m
    s_n, s_e = grid.size_m
    fig, ax = plt.subplots(figsize=(7, 6.8), dpi=110)
    try:
        img = ax.imshow(
            prob,
            origin="lower",
            extent=(o_e, o_e + s_e, o_n, o_n + s_n),
            cmap="viridis",
            vmin=0.0,
            vmax=1.0,
            interpolation="nearest",
        )
        fig.colorbar(img, ax=ax, label="belief (target in cell)")
        if path_ne_m.size:
            ax.plot(path_ne_m[:, 1], path_ne_m[:, 0], color="white", lw=1.2, label="flown path")
        if found_cells.size:
            c = grid.center_of(found_cells)
            ok = prob[found_cells[:, 0], found_cells[:, 1]] >= found_threshold
            ax.scatter(
                c[ok, 1],
                c[ok, 0],
                marker="o",
                s=60,
                facecolors="none",
                edgecolors="red",
                lw=1.5,
                label=f"found ({int(ok.sum())})",
            )
            if (~ok).any():
                ax.scatter(
                    c[~ok, 1],
                    c[~ok, 0],
                    marker="x",
                    s=25,
                    color="silver",
                    lw=1.0,
                    label=f"found, later disproved ({int((~ok).sum())})",
                )
        ax.scatter([home_ne_m[1]], [home_ne_m[0]], marker="^", color="orange", s=60, label="home")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_title(title)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=8, facecolor="0.6")
        ax.set_aspect("equal")
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)


def write_report(
    log_dir: Path, report: dict[str, Any], belief: BeliefMap, path_ne_m: FloatArray, found_cells: IntArray
) -> tuple[Path, Path]:
    """report.json and report.png in log_dir; returns both paths."""
    json_path = log_dir / "report.json"
    png_path = log_dir / "report.png"
    write_json_atomic(json_path, report)
    outcome = report.get("outcome", "?")
    metrics = report.get("search", {})
    title = (
        f"{outcome}: {metrics.get('targets_found', 0)} found, "
        f"coverage {metrics.get('coverage_pct', 0.0):.0f} %"
    )
    plot_report(
        png_path,
        belief.grid,
        belief.prob,
        np.asarray(path_ne_m, dtype=np.float64).reshape(-1, 2),
        found_cells,
        title,
        found_threshold=belief.found_threshold,
    )
    return json_path, png_path
