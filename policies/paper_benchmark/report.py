"""Tables and the results file of a benchmark run (Table 1's shape, plus planning times).

``summarise`` turns per-map results into one row per planner: mean and standard deviation over
the worlds of coverage %, entropy reduction % and search efficiency %, and the 50th / 99th
percentiles of the planning time over every decision of every world; and, pooled over every
target of every world, where the missed ones were (never seen / seen but below the found
threshold) and the share found in the band of ``EDGE_BAND_CELLS`` along the boundary and inside it.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.planners.registry import LEARNED_PLANNERS, is_reference
from policies.paper_benchmark.run import EDGE_BAND_CELLS, BenchmarkSpec, EpisodeResult

# The paper's Table 1 (coverage, entropy reduction, search efficiency; mean, std over its maps).
PAPER_TABLE1: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "greedy": ((66.73, 19.17), (69.49, 19.77), (68.67, 29.11)),
    "dp": ((75.77, 14.33), (79.42, 14.08), (79.81, 19.82)),
    "cmaes": ((68.95, 5.25), (73.03, 5.28), (78.49, 16.87)),
    "coverage": ((79.46, 11.99), (78.68, 13.31), (78.14, 20.93)),
    "prioritised_coverage": ((66.76, 9.47), (68.29, 9.45), (81.81, 16.98)),
    # the paper's learned planners, matched by factory name (companion.planners.learned:ours_lstm)
    "ours_nolstm": ((74.39, 4.92), (79.49, 4.28), (88.91, 9.33)),
    "ours_lstm": ((76.31, 4.04), (81.16, 3.83), (90.38, 8.31)),
}


def paper_row(name: str) -> tuple[tuple[float, float], ...] | None:
    """The paper's Table 1 row of a planner's row label (a plug-in or a shipped policy by its
    factory's name), if it has one: a learned row labelled ``ours-gru`` has none (the paper's
    row is an LSTM's)."""
    factory = LEARNED_PLANNERS.get(name, name)
    return PAPER_TABLE1.get(name) or PAPER_TABLE1.get(factory.rpartition(":")[2])


METRICS = ("coverage_pct", "entropy_reduction_pct", "search_efficiency_pct")


@dataclass(frozen=True)
class PlannerRow:
    """One planner's summary over n worlds (percentages; times in ms; energy in kJ)."""

    planner: str
    n_maps: int
    coverage_mean: float
    coverage_std: float
    entropy_reduction_mean: float
    entropy_reduction_std: float
    search_efficiency_mean: float
    search_efficiency_std: float
    plan_p50_ms: float
    plan_p99_ms: float
    decisions_mean: float
    energy_used_mean_kj: float
    missed_unseen_pct: float = math.nan
    missed_unconfirmed_pct: float = math.nan
    edge_band_found_pct: float = math.nan
    inner_found_pct: float = math.nan


def summarise(results: Sequence[EpisodeResult], planners: Sequence[str]) -> list[PlannerRow]:
    """One row per planner, in ``planners`` order (planners without results are skipped)."""
    rows = []
    for name in planners:
        rs = [r for r in results if r.planner == name]
        if not rs:
            continue
        stats = [(float(np.mean(v)), float(np.std(v))) for v in
                 ([getattr(r, m) for r in rs] for m in METRICS)]
        times = np.concatenate([np.asarray(r.plan_time_ms, dtype=np.float64) for r in rs] + [np.zeros(0)])
        p50, p99 = (float(np.percentile(times, q)) for q in (50, 99)) if times.size else (math.nan, math.nan)
        rows.append(PlannerRow(name, len(rs), *stats[0], *stats[1], *stats[2], p50, p99,
                               float(np.mean([r.decisions for r in rs])),
                               float(np.mean([r.energy_used_j for r in rs])) / 1e3, *_missed(rs)))
    return rows


def _missed(results: Sequence[EpisodeResult]) -> tuple[float, float, float, float]:
    """Pooled over the targets of every world: % missed unseen, % missed unconfirmed, % found in
    the boundary band and inside it (nan without the breakdown or without such targets)."""
    ms = [r.missed for r in results if r.missed is not None]
    if len(ms) != len(results) or not results:
        return (math.nan,) * 4
    total = sum(r.n_targets for r in results)
    found = sum(r.found for r in results)
    band = sum(m.edge_band for m in ms)
    band_found = sum(m.edge_band_found for m in ms)

    def pct(a: int, b: int) -> float:
        return 100.0 * a / b if b else math.nan

    return (pct(sum(m.unseen for m in ms), total), pct(sum(m.unconfirmed for m in ms), total),
            pct(band_found, band), pct(found - band_found, total - band))


def _pm(mean: float, std: float) -> str:
    return f"{mean:.1f} ± {std:.1f}"


def markdown_table(rows: Sequence[PlannerRow], spec: BenchmarkSpec, wall_s: float | None = None) -> str:
    """Table 1 as markdown, with the paper's figures beside ours where the paper has the row (on the
    paper's suite, or worlds of no named suite: its figures are of its setting)."""
    seeds = spec.world_seeds
    suite = f" (suite {spec.suite})" if spec.suite else ""
    lines = [
        f"# Planner benchmark{suite}: {len(seeds)} worlds (seeds {seeds[0]}..{seeds[-1]}), "
        f"budget {spec.search.budget_j / 1e3:g} kJ",
        "",
        "Mean ± std over the worlds; planning time per decision over all decisions of all worlds.",
        "",
        "| Planner | Coverage (%) | Entropy reduction (%) | Search efficiency (%) | Plan p50 (ms) "
        "| Plan p99 (ms) | Decisions | Energy (kJ) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {spec.row_display(r.planner)} | {_pm(r.coverage_mean, r.coverage_std)} "
            f"| {_pm(r.entropy_reduction_mean, r.entropy_reduction_std)} "
            f"| {_pm(r.search_efficiency_mean, r.search_efficiency_std)} | {r.plan_p50_ms:.2f} "
            f"| {r.plan_p99_ms:.1f} | {r.decisions_mean:.1f} | {r.energy_used_mean_kj:.1f} |")
    lines += _reference_note(rows, spec)
    on_paper = spec.suite in ("", "paper")  # the paper's figures are of its setting only
    paper = [r for r in rows if on_paper and paper_row(spec.row_label(r.planner)) is not None]
    if paper:
        lines += ["", "## Beside the paper's Table 1 (ours / paper, difference in points)", "",
                  "| Planner | Coverage | Entropy reduction | Search efficiency |", "|---|---|---|---|"]
        for r in paper:
            ours = (r.coverage_mean, r.entropy_reduction_mean, r.search_efficiency_mean)
            ref = paper_row(spec.row_label(r.planner)) or ()
            cells = [f"{o:.1f} / {p[0]:.1f} ({o - p[0]:+.1f})" for o, p in zip(ours, ref, strict=True)]
            lines.append(f"| {spec.row_display(r.planner)} | " + " | ".join(cells) + " |")
    missed = [r for r in rows if not math.isnan(r.missed_unseen_pct)]
    if missed:
        lines += ["", "## Where the targets were missed (pooled over every target of every world)", "",
                  "| Planner | Found (%) | Missed, never seen (%) | Missed, seen but unconfirmed (%) "
                  f"| Found within {EDGE_BAND_CELLS} cells of the boundary (%) | Found further in (%) |",
                  "|---|---|---|---|---|---|"]
        for r in missed:
            found = 100.0 - r.missed_unseen_pct - r.missed_unconfirmed_pct
            lines.append(f"| {spec.row_display(r.planner)} | {found:.1f} | {r.missed_unseen_pct:.1f} "
                         f"| {r.missed_unconfirmed_pct:.1f} | {r.edge_band_found_pct:.1f} "
                         f"| {r.inner_found_pct:.1f} |")
    if wall_s is not None:
        lines += ["", f"Wall time {wall_s:.0f} s."]
    return "\n".join(lines) + "\n"


def _reference_note(rows: Sequence[PlannerRow], spec: BenchmarkSpec) -> list[str]:
    """Below the table: what the reference rows are, and the headroom above the best real planner."""
    refs = [r for r in rows if is_reference(r.planner)]
    if not refs:
        return []
    names = ", ".join(spec.row_display(r.planner) for r in refs)
    out = ["", f"{names}: plans on the ground truth (it is told "
           "where the targets are). An upper reference of what this budget and sensor allow, not a "
           "competitor."]
    real = [r for r in rows if not is_reference(r.planner)]
    if real:
        best = max(real, key=lambda r: r.search_efficiency_mean)
        for ref in refs:
            out.append(f"Headroom: {spec.row_display(ref.planner)} {ref.search_efficiency_mean:.1f} % search "
                       f"efficiency against the best planner, {spec.row_display(best.planner)}, "
                       f"{best.search_efficiency_mean:.1f} % "
                       f"({ref.search_efficiency_mean - best.search_efficiency_mean:+.1f} points).")
    return out


def write_csv(rows: Sequence[PlannerRow], path: Path, labels: Mapping[str, str] | None = None) -> None:
    """The table as CSV, one row per planner: the field names of PlannerRow, then ``row`` (the
    row's label, ``BenchmarkSpec.row_label``)."""
    labels = labels or {}
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=[*PlannerRow.__dataclass_fields__, "row"])
        writer.writeheader()
        for r in rows:
            cells = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(r).items()}
            writer.writerow({**cells, "row": labels.get(r.planner, r.planner)})


def write_results(results: Sequence[EpisodeResult], rows: Sequence[PlannerRow], spec: BenchmarkSpec,
                  path: Path, extra: dict[str, Any] | None = None) -> None:
    """Every per-map result plus the run's settings and the summary rows, as JSON."""
    doc = {
        "suite": spec.suite, "planners": list(spec.planners),
        "row_labels": {name: spec.row_label(name) for name in spec.planners},
        "world_seeds": list(spec.world_seeds),
        "planner_config": spec.planner_config.to_dict(), "world_config": spec.world_config.to_dict(),
        "sensor_config": spec.sensor_config.to_dict(), "search": asdict(spec.search),
        "lattice": spec.lattice_path, "summary": [asdict(r) for r in rows],
        "results": [r.to_json() for r in results], **(extra or {}),
    }
    path.write_text(json.dumps(doc, indent=1) + "\n")
