"""``companion run`` (fly a mission) and ``companion validate`` (check one without flying).

    companion run --connection udpin:0.0.0.0:14540 --config mission.yaml [--log-dir DIR] [--resume] [-q]
    companion validate mission.yaml

``run`` loads and cross-checks the mission (the same checks as ``validate``), connects to the
autopilot at the pymavlink-style URL (``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
``/dev/ttyUSB0,921600``), flies it and prints a summary; everything it writes is in the log
folder (mission.jsonl, flight.tlog, detections.rec, checkpoint.npz, report.json, report.png).
During the flight a progress line (state, confirmed targets, energy left, reserve margin,
decisions) is printed every ``--progress-s`` vehicle seconds (5), ``-q`` to silence it.
Exit status: 0 when the vehicle came home and landed (outcome completed, returned on reserve
or stopped by the operator), 1 for any other outcome, 2 for a bad mission file or flag, and for
a connection that failed before the flight (refused, port in use, no such device, no vehicle
answered): one line on stderr naming the URL and the cause.
This is the flight path: it never imports training or simulation code.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
from pathlib import Path
from typing import Any

from companion.cli import UsageError


def build_parser(parser: argparse.ArgumentParser) -> None:
    if parser.prog.endswith("validate"):
        parser.add_argument("mission", type=Path, help="mission YAML file")
        parser.set_defaults(_command="validate")
        return
    parser.add_argument(
        "--connection",
        required=True,
        metavar="URL",
        help="MAVLink URL of the autopilot, e.g. udpin:0.0.0.0:14540, tcp:127.0.0.1:5760, "
        "/dev/ttyUSB0,921600",
    )
    parser.add_argument("--config", required=True, type=Path, metavar="MISSION", help="mission YAML file")
    parser.add_argument("--log-dir", type=Path, help="output folder (default: the mission's log_dir)")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue from LOG_DIR/checkpoint.npz (belief, budget, found targets)",
    )
    parser.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing key file (32 bytes or 64 hex digits)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log every transition to stderr")
    add_progress_flags(parser)
    parser.set_defaults(_command="run")


PROGRESS_INTERVAL_S = 5.0


def add_progress_flags(parser: argparse.ArgumentParser) -> None:
    """-q and --progress-s (shared by run and demo)."""
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress lines during the flight (only the summary)")
    parser.add_argument("--progress-s", type=float, default=PROGRESS_INTERVAL_S, metavar="S",
                        help=f"vehicle seconds between progress lines (default {PROGRESS_INTERVAL_S:g})")


def progress_printer(args: argparse.Namespace) -> Any:
    """print (flushed) unless -q; UsageError for a bad --progress-s."""
    import math

    if not (math.isfinite(args.progress_s) and args.progress_s > 0):
        raise UsageError(
            f"--progress-s must be a positive number of vehicle seconds, got {args.progress_s!r}"
        )
    if args.quiet:
        return None
    return lambda line: print(line, flush=True)


def load(path: Path, for_flight: bool = False) -> tuple[Any, Any]:
    """(assets, planner) of a mission file, fully checked; UsageError naming the key and path.

    ``for_flight``: the planner of a mission with ``planner.isolate`` is not made here (None): it
    is checked without being loaded (a learned policy without importing torch) and the planner
    process loads it, so the daemon's process never holds a policy it does not fly.
    """
    from companion.mission.config.mission_config import load_mission
    from companion.mission.core.assets import check_planner, feasibility_problems, load_assets, make_planner

    try:
        config = load_mission(path)
        assets = load_assets(config)
        if for_flight and config.planner.isolate:
            check_planner(assets)
            planner = None
        else:
            planner = make_planner(config, assets)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    problems = feasibility_problems(assets)
    if problems:
        raise UsageError(f"{path}: " + "; ".join(problems))
    return assets, planner


def validate(args: argparse.Namespace) -> int:
    from companion.mission.core.assets import describe

    assets, _ = load(args.mission)
    print(f"{args.mission}: ok")
    for line in describe(assets):
        print(f"  {line}")
    return 0


def _joules(value: Any) -> str:
    return "n/a" if value is None else f"{value:.0f} J"


def summary_lines(report: dict[str, Any]) -> list[str]:
    """The human summary of a mission report."""
    s, e, sp, det = report["search"], report["energy"], report["setpoints"], report["detections"]
    gap = sp.get("max_gap_s")
    return [
        f"outcome: {report['outcome']} ({report['reason']})",
        f"targets found: {s['targets_found']} ({s['found_ever']} cells reached the found belief at some "
        "point)",
        f"coverage: {s['coverage_pct']:.1f} % (cells seen {s['cells_seen_pct']:.1f} %), entropy reduction "
        f"{s['entropy_reduction_pct']:.1f} %",
        f"energy used: {e['spent_j']:.0f} J of {e['budget_j']:.0f} J (predicted {e['predicted_j']:.0f} J, "
        f"measured {e['measured_j']:.0f} J), reserve {e['reserve_j']:.0f} J held on the ground: "
        f"{e['reserve_held']} ({_joules(e.get('left_on_ground_j'))} left after the landing)",
        f"decisions: {report['decisions']}; setpoints {sp['sent']}, largest gap "
        f"{'n/a' if gap is None else f'{gap * 1000:.0f} ms'} (vehicle time)",
        f"detections: {det['fused']} fused, {det['gated']} gated, {det['rejected_total']} rejected "
        f"{ {k: v for k, v in det['rejected'].items() if v} }",
        f"vehicle: landed {report['vehicle']['landed']}, armed {report['vehicle']['armed']}",
    ]


def fly(
    assets: Any,
    planner: Any,
    connection: str,
    log_dir: Path,
    resume: bool = False,
    signing_key: Path | None = None,
    progress: Any = None,
    progress_interval_s: float = PROGRESS_INTERVAL_S,
) -> dict[str, Any]:
    """Fly one mission to its end (asyncio.run); the report. UsageError (one line) when the link could
    not be opened or no vehicle answered. progress: called with a progress line every
    progress_interval_s vehicle seconds (None: silent)."""
    from companion.mission.runtime.daemon import MissionDaemon

    isolated = assets.config.planner.isolate
    daemon = MissionDaemon(assets, None if isolated else planner, connection, log_dir, resume=resume,
                           signing_key_path=signing_key, progress=progress,
                           progress_interval_s=progress_interval_s)
    report = asyncio.run(daemon.run())
    if daemon.connection_error is not None:
        raise UsageError(daemon.connection_error)
    return report


def run(args: argparse.Namespace) -> int:
    if args._command == "validate":
        return validate(args)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s: %(message)s",
    )
    progress = progress_printer(args)
    assets, planner = load(args.config, for_flight=True)
    log_dir = args.log_dir or assets.config.log_dir
    if args.resume and not (Path(log_dir) / "checkpoint.npz").is_file():
        raise UsageError(f"--resume: no checkpoint in {log_dir}")
    try:
        from companion.mavlink.transport import parse_url

        parse_url(args.connection)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    report = fly(assets, planner, args.connection, Path(log_dir), args.resume, args.signing_key,
                 progress, args.progress_s)
    for line in summary_lines(report):
        print(line)
    print(f"report: {Path(log_dir) / 'report.json'}")
    from companion.mission.core.state_machine import MissionOutcome

    outcome = report.get("outcome")
    return 0 if outcome is not None and MissionOutcome(outcome).landed_normally else 1
