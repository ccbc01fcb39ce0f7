"""``companion watch``: a live one-line view of a vehicle's mission, from its Zenoh status stream.

    companion watch --vehicle-id uav1 --connect tls/127.0.0.1:7447 --tls out/demo/keys

Subscribes to ``uav/<id>/mission/status`` (a Zenoh peer, scouting off, connecting to the
daemon's endpoint) and prints one line per message: vehicle time, state, confirmed targets,
energy spent / left, reserve margin, decisions, battery, link. On a terminal the line is
redrawn in place; otherwise one line per message. The daemon's last message (``final``) ends
the watch with the outcome (exit 0). With ``--tls DIR`` (a ``companion keys init`` folder, as
the demo writes to its ``keys/``) the session is mutual TLS with the ground-station
certificate (``ground.pem``), whose CN the daemon's ACL allows to read the status. A message
that does not decode is reported on stderr in one line and skipped.
"""

from __future__ import annotations

import argparse
import contextlib
import queue
import sys
from pathlib import Path
from typing import Any, TextIO

from companion.mission.outputs.status import MissionStatus, decode_status


def status_line(st: MissionStatus) -> str:
    """One line of the view (units in the text)."""
    battery = f"{st.battery_pct:.0f} %" if st.battery_pct is not None else "?"
    n, e, up = (round(v) for v in (st.position_ned_m[0], st.position_ned_m[1], -st.position_ned_m[2]))
    head = f"{st.vehicle_id} t={st.t_vehicle_s:7.1f} s  {st.state:<16}"
    if st.final:
        head += f" outcome {st.outcome}" + (f" ({st.reason})" if st.reason else "")
    return (
        f"{head}  targets {st.targets_found} (found ever {st.found_ever})  "
        f"energy spent {st.energy_spent_j:.0f} J, left {st.energy_left_j:.0f} J, reserve margin "
        f"{st.reserve_margin_j:.0f} J  decisions {st.decisions}  pos ({n}, {e}, {up} up) m  "
        f"battery {battery}  link {st.link}"
    )


def build_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicle-id", default="uav1", help="the vehicle (mission file's vehicle_id)")
    parser.add_argument("--connect", action="append", required=True, metavar="ENDPOINT",
                        help="the daemon's Zenoh endpoint, e.g. tls/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--tls", type=Path, metavar="DIR",
                        help="keys folder (companion keys init): mutual TLS as the ground station")
    parser.add_argument("--status-key", default="", help='status key ("" = uav/<id>/mission/status)')
    parser.add_argument("--timeout-s", type=float, default=0.0,
                        help="give up (exit 1) after this many wall seconds without a message; 0 = never")
    parser.add_argument("--count", type=int, default=0, help="stop after this many messages; 0 = until final")


def _security(args: argparse.Namespace, status_key: str) -> Any:
    from companion.cli import UsageError
    from companion.net.keys import common_name, peer_files
    from companion.net.zenoh_session import TlsFiles, ZenohSecurity, ground_grants

    if args.tls is None:
        return None
    f = peer_files(args.tls, "ground")
    try:
        tls = TlsFiles(f.ca_certificate, f.certificate, f.private_key)
    except ValueError as exc:
        raise UsageError(f"--tls {args.tls}: {exc}") from None
    vid = args.vehicle_id
    grants = ground_grants(f"uav/{vid}/detections", status_key, (common_name(vid, "daemon"),),
                           (common_name(vid, "camera"),))
    return ZenohSecurity(tls, grants)


def watch(inbox: queue.Queue[bytes], out: TextIO, err: TextIO, timeout_s: float = 0.0,
          count: int = 0, redraw: bool = False) -> int:
    """Print the status lines of payloads from inbox until the final one (0), count lines (0) or a
    silence of timeout_s wall seconds (1). Bad payloads: one line on err, skipped."""
    shown = 0
    while True:
        try:
            payload = inbox.get(timeout=timeout_s if timeout_s > 0 else None)
        except queue.Empty:
            if redraw and shown:
                out.write("\n")
            err.write(f"companion watch: no status for {timeout_s:g} s\n")
            return 1
        try:
            st = decode_status(payload)
        except ValueError as exc:
            err.write(f"companion watch: skipped a message: {exc}\n")
            continue
        line = status_line(st)
        if redraw:
            out.write(f"\r\x1b[2K{line}" + ("\n" if st.final else ""))
        else:
            out.write(line + "\n")
        out.flush()
        shown += 1
        if st.final or (count and shown >= count):
            if redraw and not st.final:
                out.write("\n")
            return 0


def run(args: argparse.Namespace) -> int:
    from companion.cli import UsageError
    from companion.net.zenoh_session import EndpointError, open_session

    status_key = args.status_key or f"uav/{args.vehicle_id}/mission/status"
    security = _security(args, status_key)
    if security is not None and not all(e.startswith("tls/") for e in args.connect):
        raise UsageError(
            "--tls needs tls/ endpoints (the daemon's zenoh.listen), got " + ", ".join(args.connect)
        )
    inbox: queue.Queue[bytes] = queue.Queue(maxsize=1024)

    def on_sample(sample: Any) -> None:
        with contextlib.suppress(queue.Full):  # the printer is behind: newer messages follow
            inbox.put_nowait(sample.payload.to_bytes())

    try:
        session = open_session(connect=args.connect, security=security)
    except EndpointError as exc:
        raise UsageError(str(exc)) from None
    except Exception as exc:  # zenoh's own error: a bad certificate, an unreachable config
        raise UsageError(f"Zenoh session not opened: {exc}") from None
    try:
        sub = session.declare_subscriber(status_key, on_sample)
        print(f"watching {status_key} on {', '.join(args.connect)}"
              + (" (mutual TLS as the ground station)" if security is not None else ""), file=sys.stderr)
        rc = watch(inbox, sys.stdout, sys.stderr, args.timeout_s, args.count, redraw=sys.stdout.isatty())
        sub.undeclare()
        return rc
    finally:
        session.close()
