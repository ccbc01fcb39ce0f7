"""``companion replay LOGDIR``: rebuild a flown mission's belief from its detection record and redraw
the report, without a vehicle.

    companion replay runs/mission [--config mission.yaml] [--out DIR]

Reads the mission file (``--config``, else the one named in ``LOGDIR/report.json``), starts from
its prior, fuses every intact frame of ``LOGDIR/detections.rec`` with the daemon's own fusion
rule (``DetectionIntake.fuse``, the same as ``--resume``), takes the flown path from the
vehicle's LOCAL_POSITION_NED in ``LOGDIR/flight.tlog``, and writes ``replay.json`` (the search
figures) and ``replay.png`` (belief, path, found targets) to ``--out`` (default LOGDIR; the
daemon's own report files are not touched). It prints the replayed figures beside the report's
and whether the rebuilt belief equals the final checkpoint's. A torn last record is named in one
line and the intact frames before it are replayed. Exit 0, or 2 for a missing or bad input.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from companion.cli import UsageError


def build_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log_dir", type=Path, metavar="LOGDIR", help="a mission's log folder")
    parser.add_argument("--config", type=Path, metavar="MISSION",
                        help="mission file (default: the one named in LOGDIR/report.json)")
    parser.add_argument("--out", type=Path, help="where replay.json / replay.png go (default: LOGDIR)")


def _mission_path(args: argparse.Namespace) -> Path:
    if args.config is not None:
        return Path(args.config)
    report = args.log_dir / "report.json"
    try:
        source = json.loads(report.read_text())["mission"]["source"]
    except FileNotFoundError:
        raise UsageError(f"{report}: no such file; name the mission with --config") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(
            f"{report}: no mission source in it ({exc}); name the mission with --config"
        ) from None
    if not isinstance(source, str) or not source:
        raise UsageError(f"{report}: no mission source in it; name the mission with --config")
    return Path(source)


def flown_path_ne_m(tlog: Path, system_id: int | None = None) -> np.ndarray:
    """(N, 2) north/east of the vehicle's LOCAL_POSITION_NED in a .tlog (empty when there is none)."""
    from pymavlink import mavutil

    if not tlog.is_file():
        return np.zeros((0, 2))
    conn = mavutil.mavlink_connection(str(tlog))
    points = []
    try:
        while (m := conn.recv_match(type="LOCAL_POSITION_NED")) is not None:
            if system_id is None or m.get_srcSystem() == system_id:
                points.append((float(m.x), float(m.y)))
    finally:
        conn.close()
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


def replay(log_dir: Path, mission: Path, out_dir: Path) -> dict[str, Any]:
    """Rebuild and write (see the module docstring); the replay's summary."""
    from companion.core.belief import BeliefMap
    from companion.mission.config.mission_config import load_mission
    from companion.mission.core.assets import load_assets
    from companion.mission.core.checkpoint import CheckpointError, load_checkpoint
    from companion.mission.core.detections_intake import DetectionIntake
    from companion.mission.core.resume import replay_frames, scan_record_file
    from companion.mission.outputs.report import jsonable, plot_report, search_metrics, write_json_atomic

    if not log_dir.is_dir():
        raise UsageError(f"{log_dir}: no such folder")
    record = log_dir / "detections.rec"
    if not record.is_file():
        raise UsageError(f"{record}: no such file (nothing to replay)")
    try:
        config = load_mission(mission)
        assets = load_assets(config)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    belief = BeliefMap(assets.grid, assets.prior, config.search.found_threshold, assets.obstacles)
    intake = DetectionIntake(belief, config.vehicle_id, config.detections, sensor=config.sensor_config())
    scan = scan_record_file(record)
    result = replay_frames(intake, scan.payloads)
    cells, times = intake.found_arrays()
    metrics = search_metrics(belief, belief.prior_prob, cells, times)
    path_ne_m = flown_path_ne_m(log_dir / "flight.tlog")
    same_as_checkpoint: bool | None = None
    ckpt_path = log_dir / "checkpoint.npz"
    if ckpt_path.is_file():
        try:
            ckpt = load_checkpoint(ckpt_path)
            same_as_checkpoint = bool(np.array_equal(ckpt.belief.log_odds, belief.log_odds))
        except CheckpointError:
            same_as_checkpoint = None
    summary = {
        "log_dir": log_dir,
        "mission": mission,
        "frames_fused": result.fused,
        "frames_skipped": result.skipped,
        "skipped": result.problems,
        "record_problem": scan.problem,
        "belief_equals_checkpoint": same_as_checkpoint,
        "path_points": int(path_ne_m.shape[0]),
        "search": metrics,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "replay.json", jsonable(summary))
    title = (f"replay: {metrics['targets_found']} found, coverage {metrics['coverage_pct']:.0f} % "
             f"({result.fused} frames)")
    plot_report(out_dir / "replay.png", assets.grid, belief.prob, path_ne_m, cells, title,
                found_threshold=belief.found_threshold)
    return summary


def run(args: argparse.Namespace) -> int:
    log_dir = Path(args.log_dir)
    out_dir = Path(args.out) if args.out is not None else log_dir
    summary = replay(log_dir, _mission_path(args), out_dir)
    s = summary["search"]
    if summary["record_problem"]:
        print(f"warning: {log_dir / 'detections.rec'}: {summary['record_problem']}")
    for line in summary["skipped"]:
        print(f"warning: {line}")
    print(f"replayed {summary['frames_fused']} frames ({summary['frames_skipped']} skipped) of "
          f"{log_dir / 'detections.rec'} onto the prior of {summary['mission']}")
    reported: dict[str, Any] = {}
    report = log_dir / "report.json"
    if report.is_file():
        try:
            reported = json.loads(report.read_text()).get("search", {}) or {}
        except ValueError:
            reported = {}

    def vs(key: str, fmt: str = "{}") -> str:
        have = fmt.format(s[key])
        return have + (f" (report: {fmt.format(reported[key])})" if key in reported else "")

    print(f"targets found: {vs('targets_found')}, found ever {vs('found_ever')}; coverage "
          f"{vs('coverage_pct', '{:.1f}')} %, entropy reduction {vs('entropy_reduction_pct', '{:.1f}')} %")
    eq = summary["belief_equals_checkpoint"]
    print("belief equals the final checkpoint's: " + ("n/a (no checkpoint)" if eq is None else str(eq)))
    print(f"written: {out_dir / 'replay.json'} and {out_dir / 'replay.png'}")
    return 0
