"""Benchmark figures (matplotlib, Agg backend): Fig. 4's box plot and Fig. 3's trajectories.

* ``kl_boxplot``: search efficiency per KL bin of the prior vs the ground truth (the paper's
  bins (0, .3], ..., (1.2, 1.5] plus an overflow bin), one box per planner in each bin.
* ``trajectory_figure``: for one world, one row per planner: the ground truth with its
  targets, the prior, and the belief with the path flown at 70 %, 30 % and 0 % budget left
  (start: green dot, current position: red dot). The path is drawn through every sensing sample
  of every primitive, so it shows the curves actually flown. No-fly cells are drawn grey on
  every panel (``NO_FLY_GID`` on their image).

Maps are drawn north up, east right, in metres (``companion.core.frames`` conventions).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

from companion.core.metrics import KL_BIN_EDGES
from companion.core.search import EdgeTable
from companion.planners.registry import display_name
from companion.worlds import World
from policies.paper_benchmark.run import SNAPSHOT_FRACTIONS, EpisodeResult

FloatArray = npt.NDArray[np.float64]

NO_FLY_GID = "no-fly"  # the gid of the no-fly overlay image on a trajectory panel
NO_FLY_RGBA = (0.55, 0.55, 0.55, 1.0)


def kl_bin_labels(edges: Sequence[float] = KL_BIN_EDGES) -> list[str]:
    return [f"({lo:.1f}, {hi:.1f}]" for lo, hi in itertools.pairwise(edges)] + [f"> {edges[-1]:.1f}"]


def kl_bin_index(kl: float, edges: Sequence[float] = KL_BIN_EDGES) -> int:
    """Bin of a KL value: k for (edges[k], edges[k+1]] (0 also in bin 0), len(edges)-1 above."""
    for k in range(len(edges) - 1):
        if kl <= edges[k + 1]:
            return k
    return len(edges) - 1


def kl_boxplot(results: Sequence[EpisodeResult], planners: Sequence[str], path: Path,
               names: Callable[[str], str] = display_name) -> None:
    """Fig. 4: search efficiency (%) per KL bin, one box per planner (labelled ``names(planner)``)."""
    labels = kl_bin_labels()
    n_bins, n_pl = len(labels), max(1, len(planners))
    fig, ax = plt.subplots(figsize=(max(8.0, 0.25 * n_bins * n_pl + 2.0), 4.8))
    width = 0.8 / n_pl
    colors = plt.get_cmap("tab10")
    counts = [0] * n_bins
    for i, name in enumerate(planners):
        per_bin: list[list[float]] = [[] for _ in range(n_bins)]
        for r in results:
            if r.planner == name:
                per_bin[kl_bin_index(r.kl)].append(r.search_efficiency_pct)
        if i == 0:
            counts = [len(b) for b in per_bin]
        pos = [k + (i - (n_pl - 1) / 2) * width for k in range(n_bins) if per_bin[k]]
        data = [b for b in per_bin if b]
        if not data:
            continue
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, manage_ticks=False)
        for box in bp["boxes"]:
            box.set(facecolor=colors(i % 10), alpha=0.6)
        ax.plot([], [], color=colors(i % 10), lw=6, alpha=0.6, label=names(name))
    ax.set_xticks(range(n_bins), [f"{lab}\nn={c}" for lab, c in zip(labels, counts, strict=True)])
    ax.set_xlim(-0.6, n_bins - 0.4)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("symmetric KL divergence of the prior from the ground truth")
    ax.set_ylabel("search efficiency (%)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, ncol=min(4, n_pl), loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def flown_path(result: EpisodeResult, table: EdgeTable, steps: int) -> FloatArray:
    """(K, 2) north/east m through every sensing sample of the first ``steps`` primitives."""
    pts = [np.asarray(result.path_ne_m[0], dtype=np.float64)[None, :]]
    for k, e in enumerate(result.edges[:steps]):
        start = np.asarray(result.path_ne_m[k], dtype=np.float64)
        pts.append(start + table.offsets_m[e, : int(table.n_samples[e])])
    return np.concatenate(pts)


def _show(ax: plt.Axes, world: World, img: FloatArray, title: str, vmax: float | None = None) -> None:
    (n0, e0), (sn, se) = world.grid.origin_ne_m, world.grid.size_m
    extent = (e0, e0 + se, n0, n0 + sn)
    ax.imshow(img, origin="lower", extent=extent, cmap="viridis", vmin=0.0, vmax=vmax)
    if world.no_fly.any():
        overlay = np.zeros((*world.no_fly.shape, 4))
        overlay[world.no_fly] = NO_FLY_RGBA
        ax.imshow(overlay, origin="lower", extent=extent, interpolation="nearest", gid=NO_FLY_GID)
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def trajectory_figure(results: Sequence[EpisodeResult], world: World, table: EdgeTable, path: Path,
                      names: Callable[[str], str] = display_name) -> None:
    """Fig. 3 for one world, written to ``path``: one row per result that holds belief snapshots
    (labelled ``names(planner)``)."""
    fig = draw_trajectories(results, world, table, names)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw_trajectories(results: Sequence[EpisodeResult], world: World, table: EdgeTable,
                      names: Callable[[str], str] = display_name) -> Figure:
    """The figure of ``trajectory_figure`` (open: the caller saves and closes it)."""
    rows = [r for r in results if r.snapshots and r.map_seed == world.seed]
    if not rows:
        raise ValueError(f"no result of world {world.seed} has belief snapshots to draw")
    cols = 2 + len(SNAPSHOT_FRACTIONS)
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.2 * cols, 2.3 * len(rows)), squeeze=False)
    cell = world.grid.cell_m
    (n0, e0) = world.grid.origin_ne_m
    tn = n0 + (world.targets[:, 0] + 0.5) * cell
    te = e0 + (world.targets[:, 1] + 0.5) * cell
    for i, r in enumerate(rows):
        ax = axes[i]
        _show(ax[0], world, world.truth_density, f"ground truth, {world.n_targets} targets",
              float(world.truth_density.max()))
        ax[0].scatter(te, tn, s=8, c="red", marker="x", linewidths=0.8)
        _show(ax[1], world, world.prior, f"prior (KL {world.kl:.2f})", 1.0)
        ax[0].set_ylabel(names(r.planner), fontsize=9)
        for j, frac in enumerate(SNAPSHOT_FRACTIONS):
            steps, belief = r.snapshots[frac]
            _show(ax[2 + j], world, belief, f"{frac:.0%} budget left (step {steps})", 1.0)
            pts = flown_path(r, table, steps)
            ax[2 + j].plot(pts[:, 1], pts[:, 0], color="white", lw=0.8)
            ax[2 + j].plot(pts[0, 1], pts[0, 0], "o", color="lime", ms=4)
            ax[2 + j].plot(pts[-1, 1], pts[-1, 0], "o", color="red", ms=4)
        ax[-1].set_xlabel(f"found {r.found}/{r.n_targets}", fontsize=8)
    left = ", ".join(f"{frac:.0%}" for frac in SNAPSHOT_FRACTIONS)
    no_fly = "; grey: no-fly zones" if world.no_fly.any() else ""
    fig.suptitle(f"world {world.seed}: belief and path at {left} budget left{no_fly}", fontsize=10)
    # Keep 0.4 inch above the panels for the title (tight_layout alone lets the two overlap).
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.4 / fig.get_figheight()))
    return fig
