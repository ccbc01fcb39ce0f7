"""A picture of a lattice: one vertex's edges, all edge end points, durations, dispersion."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from primitives.lattice import Lattice


def _ne_axes(ax: Any, title: str) -> None:
    ax.set_title(title)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)


def _draw_edges(ax: Any, lattice: Lattice, vertex: int, dt_s: float) -> None:
    ids = lattice.edges_from(vertex)
    for e in ids:
        p = lattice.sample_positions(int(e), dt_s)
        ax.plot(p[:, 1], p[:, 0], lw=0.8)
    ax.plot(0, 0, "k*", ms=10)
    _ne_axes(ax, f"{len(ids)} edges from vertex {vertex} (relative to start)")


def _draw_displacements(ax: Any, lattice: Lattice) -> None:
    d = lattice.displacement_m(np.arange(lattice.n_edges))
    ax.scatter(d[:, 1], d[:, 0], s=6, c=lattice.duration_s, cmap="viridis")
    _ne_axes(ax, "edge displacements (colour: duration)")


def plot_lattice(lattice: Lattice, path: str | Path, vertex: int = 0, dt_s: float = 0.05) -> None:
    """Write a 2x2 PNG: edges from `vertex` (north up, east right; 3-D lattices projected),
    every edge's displacement, the duration histogram and the dispersion history."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 10))
    _draw_edges(axes[0, 0], lattice, vertex, dt_s)
    _draw_displacements(axes[0, 1], lattice)
    axes[1, 0].hist(lattice.duration_s, bins=30)
    axes[1, 0].set_title("edge durations")
    axes[1, 0].set_xlabel("duration [s]")
    h = lattice.dispersion_history
    axes[1, 1].plot(np.arange(1, h.size + 1), h, "o-", ms=3)
    axes[1, 1].set_title("dispersion after k vertices")
    axes[1, 1].set_xlabel("vertices")
    axes[1, 1].set_ylabel("dispersion (cost)")
    axes[1, 1].grid(alpha=0.3)
    fig.suptitle(f"lattice {lattice.name}: {lattice.n_vertices} vertices, {lattice.n_edges} edges, "
                 f"q={lattice.q}, rho={lattice.rho:g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
