"""The training-curve figure of a run: validation search efficiency against env steps and wall time.

``write_training_curve(run_dir)`` reads ``RUN_DIR/validation.csv`` (``policies.train.validation``)
and writes ``RUN_DIR/training_curve.png``: two panels, the greedy policy's mean search
efficiency on the validation worlds against environment steps (left) and against wall time in
minutes (right), with DP's search efficiency on the same kind of worlds drawn as a horizontal
line when it is known (``dp_level_pct``, e.g. from ``companion benchmark``). ``companion train``
calls it when a run ends. matplotlib is imported only when a figure is drawn (training never
needs it otherwise).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from policies.train.validation import VALIDATION_FILE, ValidationPoint, read_validation

CURVE_FILE = "training_curve.png"


def training_curve_figure(points: Sequence[ValidationPoint], title: str = "",
                          dp_level_pct: float | None = None) -> Any:
    """The two-panel figure (a ``matplotlib.figure.Figure``; the caller saves it)."""
    if not points:
        raise ValueError("no validation points to draw")
    from matplotlib.figure import Figure  # lazily: only drawing needs matplotlib

    fig = Figure(figsize=(10.0, 3.8))
    axes = fig.subplots(1, 2, sharey=True)
    eff = [p.search_efficiency_pct for p in points]
    minutes = points[-1].wall_time_s >= 120.0
    scale, unit = (60.0, "min") if minutes else (1.0, "s")
    xs = ([p.env_steps for p in points], [p.wall_time_s / scale for p in points])
    labels = ("environment steps", f"wall time ({unit})")
    for ax, x, label in zip(axes, xs, labels, strict=True):
        ax.plot(x, eff, "o-", ms=3, lw=1.2, label=f"greedy policy ({points[-1].worlds} validation worlds)")
        if dp_level_pct is not None:
            ax.axhline(dp_level_pct, color="tab:red", ls="--", lw=1.0, label=f"DP {dp_level_pct:.1f} %")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("search efficiency (%)")
    axes[0].set_ylim(0.0, 100.0)
    axes[0].legend(fontsize=8, loc="best")
    last = points[-1]
    fig.suptitle(f"{title}{': ' if title else ''}{last.search_efficiency_pct:.1f} % after {last.env_steps} "
                 f"steps, {last.wall_time_s / scale:.1f} {unit}", fontsize=10)
    fig.tight_layout()
    return fig


def write_training_curve(run_dir: Path | str, title: str = "", dp_level_pct: float | None = None,
                         out: Path | None = None) -> Path | None:
    """Draw RUN_DIR/validation.csv into ``out`` (default RUN_DIR/training_curve.png); returns the
    path, or None when the run has no validation rows (nothing is written then)."""
    run_dir = Path(run_dir)
    log = run_dir / VALIDATION_FILE
    if not log.is_file():
        return None
    points = read_validation(log)
    if not points:
        return None
    path = out or run_dir / CURVE_FILE
    training_curve_figure(points, title, dp_level_pct).savefig(path, dpi=110)
    return path
