"""Assemble the final report dictionary from a finished daemon (what ``report.json`` holds).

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

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from companion.mission.outputs.report import search_metrics

if TYPE_CHECKING:
    from companion.mission.runtime.daemon_core import DaemonCore


def _planner_stats(flight: Any) -> dict[str, Any]:
    if flight is None:
        return {}
    wall = np.asarray(flight.planner_wall_s, dtype=np.float64)
    return {
        "late": flight.planner_late,
        "errors": flight.planner_errors,
        "answers": int(wall.size),
        "plan_ms_mean": float(wall.mean() * 1000) if wall.size else None,
        "plan_ms_max": float(wall.max() * 1000) if wall.size else None,
    }


def _energy(d: DaemonCore) -> dict[str, Any]:
    """The monitor's summary, and the reserve where a pilot reads it: on the ground after the landing.

    ``left_on_ground_j``: budget left after touchdown and disarm; ``reserve_held``: whether that is at
    least the reserve (None when the vehicle never landed under the daemon); ``left_at_home_j`` /
    ``reserve_held_over_home``: the same over home before the descent (what ``reserve_held`` meant
    before the landing was priced in); ``reserve_held_at_end``: at the end of the mission."""
    reserve = d.config.energy.reserve_j
    out: dict[str, Any] = dict(d.monitor.summary())
    out["model_spent_j"] = out["spent_j"]  # the monitor's figure now (it can fall; see status)
    out["spent_j"], out["left_j"], out["reserve_margin_j"] = d.energy_figures()
    left_home = getattr(d.flight, "left_at_home_j", None) if d.flight is not None else None
    on_ground = getattr(d.flight, "left_on_ground_j", None) if d.flight is not None else None
    out["left_at_home_j"] = left_home
    out["left_on_ground_j"] = on_ground
    out["reserve_held"] = None if on_ground is None else bool(on_ground >= reserve)
    out["reserve_held_over_home"] = None if left_home is None else bool(left_home >= reserve)
    out["reserve_held_at_end"] = bool(d.monitor.left_j >= reserve)
    return out


def build_report(d: DaemonCore) -> dict[str, Any]:
    """The report of daemon d (see the module docstring)."""
    c, a = d.config, d.assets
    cells, times = d.found()
    st = d.link.state if d.link is not None else None
    flight = d.flight
    search_t0 = getattr(flight, "search_t0", None)
    return {
        "mission": {
            "source": c.source,
            "vehicle_id": c.vehicle_id,
            "connection": d.connection,
            "autopilot": d.link.autopilot.value if d.link is not None and d.link.autopilot else None,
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
            "resumed": d.resume,
        },
        "resume": dict(d.resume_summary) if d.resume else None,
        "outcome": d.sm.outcome.value if d.sm.outcome else None,
        "reason": d.sm.outcome_reason,
        "vehicle": {
            "landed": st.landed if st else None,
            "armed": st.armed if st else None,
            "mode": st.mode_name if st else None,
            "battery_pct": st.battery_remaining_pct if st else None,
            "position_ned_m": list(st.position_ned_m) if st else None,
        },
        "transitions": [t.as_dict() for t in d.sm.transitions],
        "search": search_metrics(d.belief, d.belief.prior_prob, cells, times),
        "decisions": d.session.decisions,
        "planner": _planner_stats(flight),
        "energy": _energy(d),
        "setpoints": {
            **d.gaps.summary(),
            "geofence_clamps": d.streamer.clamps,
            "starved_s": d.streamer.starved_s,
            "realtime": d.realtime,
        },
        "detections": {
            **d.intake.counters.as_dict(),
            "bridge_received": d.bridge.received if d.bridge else 0,
            "bridge_dropped": d.bridge.dropped if d.bridge else 0,
            "fused_mission": d.record_count,  # this mission's fused frames in the belief, all runs
        },
        "link": d.link.counters.as_dict() if d.link is not None else {},
        "times": {
            "t_end_vehicle_s": d.t,
            "search_start_vehicle_s": search_t0,
            "wall_s": time.monotonic() - d._wall_start,
        },
        "files": {
            name: d.log_dir / name
            for name in (
                "mission.jsonl",
                "flight.tlog",
                "detections.rec",
                "checkpoint.npz",
                "report.json",
                "report.png",
            )
        },
    }
