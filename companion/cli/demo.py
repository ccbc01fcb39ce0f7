"""``companion demo``: the README's main job -- a whole simulated search mission, end to end.

1. Writes a seeded world (ground truth, targets, prior) on the default mission's search area.
2. Starts the SITL stub (``python -m sitl_stub``) as a separate process: a PX4-flavoured
   quadrotor on UDP MAVLink, running ``--speedup`` times faster than real time, with its
   downward camera looking at that world and publishing detections over Zenoh.
3. Flies the mission with the real daemon (the same code as ``companion run``): preflight,
   arm, takeoff, offboard, the search with the default planner, return, land, disarm.
4. Prints a summary -- targets found (and how many of them are real, from the world's ground
   truth, which the daemon never sees), coverage, energy used -- and writes the report.

Everything goes to ``--out`` (default out/demo): world.npz, mission.yaml, sitl.log, keys/ and
the mission's log folder (report.json, report.png, mission.jsonl, flight.tlog, ...).

Zenoh is secured by default: a fresh demo CA and certificates (``companion keys init``) go to
``keys/``; the camera and the daemon talk mutual TLS, and the daemon's ACL takes detections only
from the camera's certificate. ``--insecure`` flies plaintext TCP instead.

The MAVLink link is signed (MAVLink 2 signing): a fresh key per demo in ``mavlink.key`` (mode
0600), given to the stub and to the daemon; ``--unsigned`` flies without it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from companion.configs import default_config_path, load_yaml_mapping

DEFAULT_SPEEDUP = 5.0  # at 8x a ~125 ms freeze of a busy machine trips the 1 s offboard-loss failsafe
REALTIME_PRIORITY = 10


def build_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", type=Path, default=Path("out/demo"), help="output folder (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=9, help="world seed (default: %(default)s)")
    parser.add_argument(
        "--speedup",
        type=float,
        default=DEFAULT_SPEEDUP,
        help="simulated seconds per wall second (default: %(default)s)",
    )
    parser.add_argument("--planner", default=None, help="planner name (default: the mission's, ours-lstm)")
    parser.add_argument(
        "--budget-j", type=float, default=None, help="energy budget, J (default: the mission's)"
    )
    parser.add_argument(
        "--unsigned", action="store_true", help="fly the MAVLink link unsigned (default: signed, a fresh key)"
    )
    parser.add_argument(
        "--mission",
        type=Path,
        default=default_config_path("mission"),
        help="mission file to start from (default: the shipped companion/configs/mission.yaml)",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="plaintext Zenoh (no TLS, no ACL): anyone on the network can publish detections",
    )
    from companion.cli.run import add_progress_flags

    add_progress_flags(parser)


def watch_command(args: argparse.Namespace, vehicle_id: str, zenoh_port: int) -> str:
    """The exact ``companion watch`` command line that follows this demo's vehicle live."""
    tls = "" if args.insecure else f" --tls {(args.out / 'keys').resolve()}"
    return (f"companion watch --vehicle-id {vehicle_id} --connect {_zenoh_endpoint(args, zenoh_port)}{tls}")


def _realtime_allowed() -> bool:
    """Whether this process may use SCHED_RR (tried on this thread, then given back)."""
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(REALTIME_PRIORITY))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        return False
    return True


def _sitl_realtime() -> None:
    """preexec_fn of the SITL: the simulated vehicle must not fall behind (an autopilot has its own CPU)."""
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(REALTIME_PRIORITY))


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _write_world(out: Path, mission: dict[str, Any], seed: int) -> Any:
    from companion.worlds import WorldConfig, generate_world, save_world

    area = mission["area"]
    cfg = WorldConfig(
        rows=int(area["size_cells"][0]),
        cols=int(area["size_cells"][1]),
        cell_m=float(area["cell_m"]),
        origin_n_m=float(area["origin_ne_m"][0]),
        origin_e_m=float(area["origin_ne_m"][1]),
    )
    world = generate_world(seed, cfg)
    save_world(world, out / "world.npz")
    return world


def _zenoh_tls(args: argparse.Namespace, vehicle_id: str) -> dict[str, Any]:
    """Fresh demo keys in out/keys; the mission's zenoh.tls section ({} with --insecure)."""
    if args.insecure:
        return {}
    from companion.net.keys import init_keys

    daemon = init_keys(args.out / "keys", vehicle_id, force=True)["daemon"]
    files = (("ca_certificate", daemon.ca_certificate), ("certificate", daemon.certificate),
             ("private_key", daemon.private_key))
    return {"tls": {key: str(path.resolve()) for key, path in files}}


def _camera_tls_flags(args: argparse.Namespace) -> list[str]:
    """The stub's flags for the camera's certificate ([] with --insecure)."""
    if args.insecure:
        return []
    from companion.net.keys import peer_files

    f = peer_files(args.out / "keys", "camera")
    return ["--zenoh-ca", str(f.ca_certificate), "--zenoh-cert", str(f.certificate),
            "--zenoh-key", str(f.private_key)]


def _zenoh_endpoint(args: argparse.Namespace, zenoh_port: int) -> str:
    return f"{'tcp' if args.insecure else 'tls'}/127.0.0.1:{zenoh_port}"


def _write_mission(args: argparse.Namespace, zenoh_port: int) -> tuple[Path, dict[str, Any]]:
    mission = load_yaml_mapping(args.mission)
    mission["prior"] = {"world": "world.npz"}
    mission["zenoh"] = {**mission.get("zenoh", {}), "listen": [_zenoh_endpoint(args, zenoh_port)],
                        "connect": [], **_zenoh_tls(args, str(mission.get("vehicle_id", "uav1")))}
    mission["log_dir"] = str(args.out.resolve() / "mission")
    if args.planner:
        mission["planner"] = {"name": args.planner, "params": {}}
    if _realtime_allowed():  # on a machine that allows it, keep other load from delaying the stream
        mission.setdefault("stream", {})["realtime_priority"] = REALTIME_PRIORITY
    if args.budget_j:
        mission.setdefault("energy", {})["budget_j"] = args.budget_j
    path = args.out / "mission.yaml"
    path.write_text(yaml.safe_dump(mission, sort_keys=False))
    # the simulated camera uses the mission's camera model, so both sides agree on the error rates
    (args.out / "sensor.yaml").write_text(yaml.safe_dump(dict(mission.get("sensor") or {})))
    return path, mission


def _write_signing_key(out: Path) -> Path:
    """A fresh 32-byte MAVLink signing key, as 64 hex digits in out/mavlink.key (readable by us only)."""
    path = out / "mavlink.key"
    with contextlib.suppress(FileNotFoundError):
        path.unlink()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(os.urandom(32).hex() + "\n")
    return path


def _start_sitl(
    args: argparse.Namespace, mav_port: int, zenoh_port: int, log_path: Path, signing_key: Path | None = None
) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "sitl_stub", "--mavlink", f"udpout:127.0.0.1:{mav_port}",
           "--autopilot", "px4", "--speedup", f"{args.speedup:g}", "--world", str(args.out / "world.npz"),
           "--zenoh-connect", _zenoh_endpoint(args, zenoh_port), "--seed", str(args.seed),
           "--status-interval-s", "5", "--sensor-config", str(args.out / "sensor.yaml"),
           *_camera_tls_flags(args)]
    if signing_key is not None:
        cmd += ["--signing-key", str(signing_key)]
    with open(log_path, "wb") as log:
        log.write((" ".join(cmd) + "\n").encode())
        log.flush()
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                preexec_fn=_sitl_realtime if _realtime_allowed() else None)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _ground_truth_lines(report: dict[str, Any], world: Any) -> list[str]:
    cells = np.asarray(
        [f["cell"] for f in report["search"]["found"] if f["confirmed"]], dtype=np.int64
    ).reshape(-1, 2)
    real = int(world.target_mask[cells[:, 0], cells[:, 1]].sum()) if cells.size else 0
    return [
        f"ground truth (never seen by the daemon): {world.n_targets} targets in the world; "
        f"{real} of the {cells.shape[0]} found cells are real targets, {cells.shape[0] - real} false alarms"
    ]


def run(args: argparse.Namespace) -> int:
    from companion.cli.run import fly, load, progress_printer, summary_lines

    progress = progress_printer(args)

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    mav_port, zenoh_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    mission_path, mission = _write_mission(args, zenoh_port)
    world = _write_world(out, mission, args.seed)
    assets, planner = load(mission_path, for_flight=True)
    print(
        f"demo: world seed {args.seed} ({world.n_targets} targets) on a {assets.grid.size_m[0]:.0f} m x "
        f"{assets.grid.size_m[1]:.0f} m area; SITL at {args.speedup:g}x; planner "
        f"{assets.config.planner.name}; budget {assets.config.energy.budget_j:.0f} J; Zenoh "
        + ("PLAINTEXT (--insecure)" if args.insecure else f"mutual TLS + ACL (keys in {out / 'keys'})")
    )
    print(f"watch it live from another terminal: {watch_command(args, assets.config.vehicle_id, zenoh_port)}",
          flush=True)
    key = None if args.unsigned else _write_signing_key(out)
    sitl = _start_sitl(args, mav_port, zenoh_port, out / "sitl.log", key)
    t0 = time.monotonic()
    try:
        report = fly(assets, planner, f"udpin:127.0.0.1:{mav_port}", assets.config.log_dir, signing_key=key,
                     progress=progress, progress_interval_s=args.progress_s)
    finally:
        _stop(sitl)
    for line in summary_lines(report) + _ground_truth_lines(report, world):
        print(line)
    log_dir = Path(assets.config.log_dir)
    print(
        f"flew {report['times']['t_end_vehicle_s']:.0f} s of vehicle time in {time.monotonic() - t0:.0f} s; "
        f"report: {log_dir / 'report.json'} and {log_dir / 'report.png'}"
    )
    from companion.mission.core.state_machine import MissionOutcome

    outcome = report.get("outcome")
    return 0 if outcome is not None and MissionOutcome(outcome).landed_normally else 1
