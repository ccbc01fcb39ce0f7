"""Assemble the final report dictionary of a finished mission (what ``report.json`` holds).

Top-level keys: ``mission`` (what was flown), ``outcome`` / ``reason``, ``vehicle`` (landed,
armed, mode at the end), ``transitions``, ``search`` (coverage, entropy, found targets:
``companion.mission.outputs.report.search_metrics``), ``decisions``, ``planner`` (late answers,
errors, planning wall times), ``energy`` (budget, reserve, predicted / measured / used spend,
smallest margin, predicted landing energy, energy left back over home and on the ground after
the landing, whether the reserve held on the ground), ``setpoints`` (count
and vehicle-time period statistics, geofence clamps, starved time), ``detections`` (intake
counters by reason, bridge drops), ``resume`` (a resumed mission: what was recovered beyond the
checkpoint: decisions and fused frames after it, replayed from the logs; None otherwise),
``link`` (MAVLink counters), ``times`` and ``files``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.mavlink.values import VehicleState
from companion.mission.core.mission_core import MissionCore
from companion.mission.flight.stats import FlightStats
from companion.mission.flight.streamer import GapStats, SetpointStreamer
from companion.mission.outputs.report import search_metrics

REPORT_FILES = (
    "mission.jsonl", "flight.tlog", "detections.rec", "checkpoint.npz", "report.json", "report.png"
)


@dataclass(frozen=True)
class LinkFacts:
    """What the report says of the link: the last telemetry, the autopilot's name, the counters."""

    state: VehicleState
    autopilot: str | None
    counters: dict[str, Any]


@dataclass(frozen=True)
class RunFacts:
    """What the daemon knows beyond the core and the flight (see ``build_report``)."""

    connection: str
    resumed: bool
    resume_summary: dict[str, Any]
    link: LinkFacts | None
    realtime: bool
    bridge_received: int
    bridge_dropped: int
    fused_mission: int  # this mission's fused frames in the belief, all runs
    t_end_vehicle_s: float
    wall_s: float
    log_dir: Path


def _planner_stats(stats: FlightStats | None) -> dict[str, Any]:
    if stats is None:
        return {}
    wall = np.asarray(stats.planner_wall_s, dtype=np.float64)
    return {
        "late": stats.planner_late,
        "errors": stats.planner_errors,
        "answers": int(wall.size),
        "plan_ms_mean": float(wall.mean() * 1000) if wall.size else None,
        "plan_ms_max": float(wall.max() * 1000) if wall.size else None,
    }


def _energy(core: MissionCore, stats: FlightStats | None) -> dict[str, Any]:
    """The monitor's summary, and the reserve where a pilot reads it: on the ground after the landing.

    ``left_on_ground_j``: budget left after touchdown and disarm; ``reserve_held``: whether that is at
    least the reserve (None when the vehicle never landed under the daemon); ``left_at_home_j`` /
    ``reserve_held_over_home``: the same over home before the descent (what ``reserve_held`` meant
    before the landing was priced in); ``reserve_held_at_end``: at the end of the mission."""
    reserve = core.config.energy.reserve_j
    out: dict[str, Any] = dict(core.monitor.summary())
    out["model_spent_j"] = out["spent_j"]  # the monitor's figure now (it can fall; see status)
    out["spent_j"], out["left_j"], out["reserve_margin_j"] = core.energy_figures()
    left_home = stats.left_at_home_j if stats is not None else None
    on_ground = stats.left_on_ground_j if stats is not None else None
    out["left_at_home_j"] = left_home
    out["left_on_ground_j"] = on_ground
    out["reserve_held"] = None if on_ground is None else bool(on_ground >= reserve)
    out["reserve_held_over_home"] = None if left_home is None else bool(left_home >= reserve)
    out["reserve_held_at_end"] = bool(core.monitor.left_j >= reserve)
    return out


def build_report(core: MissionCore, stats: FlightStats | None, streamer: SetpointStreamer, gaps: GapStats,
                 run: RunFacts) -> dict[str, Any]:
    """The report of a mission (see the module docstring); stats is None when it never flew."""
    c, a = core.config, core.assets
    cells, times = core.found()
    st = run.link.state if run.link is not None else None
    return {
        "mission": {
            "source": c.source,
            "vehicle_id": c.vehicle_id,
            "connection": run.connection,
            "autopilot": run.link.autopilot if run.link is not None else None,
            "planner": c.planner.name,
            "planner_params": dict(c.planner.params),
            "lattice": a.lattice.name,
            "lattice_identity": a.lattice.identity,
            "area": {
                "origin_ne_m": list(a.grid.origin_ne_m),
                "shape": list(a.grid.shape),
                "cell_m": a.grid.cell_m,
            },
            "altitude_m": c.altitude_m,
            "world_seed": a.world_seed,
            "resumed": run.resumed,
        },
        "resume": dict(run.resume_summary) if run.resumed else None,
        "outcome": core.sm.outcome.value if core.sm.outcome else None,
        "reason": core.sm.outcome_reason,
        "vehicle": {
            "landed": st.landed if st else None,
            "armed": st.armed if st else None,
            "mode": st.mode_name if st else None,
            "battery_pct": st.battery_remaining_pct if st else None,
            "position_ned_m": list(st.position_ned_m) if st else None,
        },
        "transitions": [t.as_dict() for t in core.sm.transitions],
        "search": search_metrics(core.belief, core.belief.prior_prob, cells, times),
        "decisions": core.session.decisions,
        "planner": _planner_stats(stats),
        "energy": _energy(core, stats),
        "setpoints": {
            **gaps.summary(),
            "geofence_clamps": streamer.clamps,
            "starved_s": streamer.starved_s,
            "realtime": run.realtime,
        },
        "detections": {
            **core.intake.counters.as_dict(),
            "bridge_received": run.bridge_received,
            "bridge_dropped": run.bridge_dropped,
            "fused_mission": run.fused_mission,
        },
        "link": dict(run.link.counters) if run.link is not None else {},
        "times": {
            "t_end_vehicle_s": run.t_end_vehicle_s,
            "search_start_vehicle_s": stats.search_t0 if stats is not None else None,
            "wall_s": run.wall_s,
        },
        "files": {name: run.log_dir / name for name in REPORT_FILES},
    }
