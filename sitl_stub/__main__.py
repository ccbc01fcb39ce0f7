"""``python -m sitl_stub``: a MAVLink quadrotor (PX4 or ArduPilot flavoured) with a downward camera.

Flags override the vehicle file (``--vehicle-config``), which overrides the built-in defaults.
SIGINT / SIGTERM stop it gracefully (the Zenoh session is always closed); a second SIGINT
forces the exit. Exit status: 0 after a clean stop, 2 for bad flags or files, 1 if the
simulation loop failed.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import math
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from companion.configs import load_config, replace_config
from sitl_stub.autopilot import BatteryAction, LossAction
from sitl_stub.config import DEFAULT_HOME, SitlConfig, VehicleModels, load_vehicle_file
from sitl_stub.telemetry import DEFAULT_RATES_HZ

PROG = "python -m sitl_stub"


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != n:
        raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated numbers, got {text!r}")
    return values


def _rate(text: str) -> tuple[str, float]:
    name, sep, hz = text.partition("=")
    try:
        value = float(hz)
    except ValueError:
        value = float("nan")
    if not sep or name not in DEFAULT_RATES_HZ or not 0 <= value <= 500:
        raise argparse.ArgumentTypeError(
            f"--rate wants MESSAGE=HZ with HZ in [0, 500] and MESSAGE one of {', '.join(DEFAULT_RATES_HZ)}; "
            f"got {text!r}"
        )
    return name, value


def _add_link_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("MAVLink link")
    g.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14540",
        metavar="URL",
        help="udpout:HOST:PORT sends to a client listening there (MAVSDK udpin://HOST:PORT); "
        "udpin:HOST:PORT binds there and answers the last sender (udp:HOST:PORT and udpin::PORT too); "
        "udpbcast:HOST:PORT broadcasts until answered; the companion's URL grammar, UDP kinds only "
        "(default: %(default)s)",
    )
    g.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default="px4",
        help="flavour: mode numbers, HEARTBEAT.autopilot and command semantics (default: %(default)s)",
    )
    g.add_argument(
        "--system-id",
        type=int,
        default=1,
        metavar="ID",
        help="MAVLink system id, 1-255 (default: %(default)s)",
    )
    g.add_argument(
        "--component-id",
        type=int,
        default=1,
        metavar="ID",
        help="MAVLink component id, 0-255 (default: %(default)s)",
    )
    g.add_argument(
        "--signing-key",
        metavar="FILE",
        help="enable MAVLink 2 signing with the 32-byte key in FILE (32 raw bytes or 64 hex digits): "
        "unsigned or wrongly signed input is rejected and counted (default: off)",
    )


def _add_sim_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("simulated time")
    g.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        metavar="K",
        help="run simulated time K times faster than the wall clock; every message is stamped "
        "with simulated time (default: %(default)s = real time)",
    )
    g.add_argument(
        "--physics-rate-hz",
        type=float,
        metavar="HZ",
        default=250.0,
        help="fixed physics rate in steps per simulated second, 200-2000 (default: %(default)s)",
    )
    g.add_argument(
        "--max-catchup-s",
        type=float,
        default=0.25,
        metavar="S",
        help="simulated s the loop may fall behind (a descheduled process) and catch up in a burst; "
        "beyond, simulated time pauses (a counted slip), so a client following vehicle time never "
        "misses more than this; smaller is more faithful, larger holds high K on a loaded machine "
        "(default: %(default)s, well under the offboard-loss timeout)",
    )
    g.add_argument(
        "--duration-s",
        type=float,
        metavar="S",
        default=0.0,
        help="stop after this many simulated seconds; 0 runs until SIGINT/SIGTERM (default: %(default)s)",
    )
    g.add_argument(
        "--status-interval-s",
        type=float,
        metavar="S",
        default=0.0,
        help="print a status line to stderr every this many wall seconds; 0 = never (default: %(default)s)",
    )


def _add_setup_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("vehicle setup")
    g.add_argument(
        "--home",
        type=lambda s: _floats(s, 3, "--home"),
        default=DEFAULT_HOME,
        metavar="LAT,LON,ALT",
        help="home = local NED origin: latitude deg, longitude deg, altitude m AMSL "
        f"(default: {','.join(f'{v:g}' for v in DEFAULT_HOME)})",
    )
    g.add_argument(
        "--seed",
        type=int,
        metavar="N",
        default=0,
        help="seed of wind gusts, sensor noise and camera readings (default: %(default)s)",
    )
    g.add_argument(
        "--rate",
        type=_rate,
        action="append",
        default=[],
        metavar="MESSAGE=HZ",
        help="telemetry rate in messages per simulated second, repeatable, 0 disables; defaults: "
        + ", ".join(f"{k}={v:g}" for k, v in DEFAULT_RATES_HZ.items()),
    )
    g.add_argument(
        "--vehicle-config",
        metavar="FILE",
        help="YAML file tuning dynamics, battery, power, autopilot, wind, noise and camera "
        "(sections documented in sitl_stub/config.py); the flags below override it",
    )


# flag -> (section of VehicleModels, field, type, metavar, help); the defaults come from the models
# fmt: off
_MODEL_FLAGS: tuple[tuple[str, str, str, Any, str | None, str], ...] = (
    ("--offboard-loss-timeout-s", "autopilot", "offboard_loss_timeout_s", float, "S",
     "setpoint silence in offboard (PX4 OFFBOARD, ArduPilot GUIDED) that starts the failsafe, simulated s"),
    ("--offboard-loss-action", "autopilot", "offboard_loss_action", LossAction, None,
     "what the offboard-loss failsafe does"),
    ("--battery-low-action", "autopilot", "battery_low_action", BatteryAction, None,
     "action at the low battery threshold"),
    ("--battery-critical-action", "autopilot", "battery_critical_action", BatteryAction, None,
     "action at the critical battery threshold (return or land)"),
    ("--takeoff-alt-m", "autopilot", "takeoff_alt_m", float, "M", "default takeoff altitude above home, m"),
    ("--return-alt-m", "autopilot", "return_alt_m", float, "M", "lowest return altitude above home, m"),
    ("--gps-delay-s", "autopilot", "gps_ready_after_s", float, "S",
     "simulated s after boot until the GPS has a fix; arming is refused before"),
    ("--battery-capacity-wh", "battery", "capacity_wh", float, "WH", "usable pack energy, Wh"),
    ("--battery-start-pct", "battery", "start_pct", float, "PCT", "charge at power-on, %%"),
    ("--wind", "wind", "mean_ned_m_s", lambda s: _floats(s, 3, "--wind"), "N,E,D",
     "steady wind velocity (where the air goes), m/s NED"),
    ("--wind-gust-sigma-m-s", "wind", "gust_sigma_m_s", float, "M_S", "gust standard deviation, m/s"),
    ("--pos-noise-m", "noise", "pos_sigma_m", float, "M", "1-sigma noise on published positions, m"),
    ("--vel-noise-m-s", "noise", "vel_sigma_m_s", float, "M_S", "1-sigma noise on published velocities, m/s"),
    ("--camera-rate-hz", "camera", "rate_hz", float, "HZ", "camera frames per simulated second"),
    ("--camera-id", "camera", "camera_id", str, "ID", "camera id in the detection messages"),
)
# fmt: on


def _add_model_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("vehicle, failsafes and camera (each overrides the vehicle file)")
    defaults = VehicleModels()
    for flag, section, field, kind, metavar, text in _MODEL_FLAGS:
        default = getattr(getattr(defaults, section), field)
        if isinstance(kind, type) and issubclass(kind, enum.Enum):
            g.add_argument(flag, choices=[m.value for m in kind], help=f"{text} (built-in: {default.value})")
        else:
            shown = ",".join(f"{v:g}" for v in default) if isinstance(default, tuple) else default
            g.add_argument(flag, type=kind, metavar=metavar, help=f"{text} (built-in: {shown})")


def _add_camera_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera (active with --world and a Zenoh endpoint)")
    g.add_argument("--world", metavar="FILE", help="world file (companion worlds format) the camera looks at")
    g.add_argument(
        "--sensor-config",
        metavar="FILE",
        help="YAML SensorConfig of the camera's nominal model, whose error rates the messages "
        "carry (default: companion's built-in sensor)",
    )
    g.add_argument(
        "--true-sensor-config",
        metavar="FILE",
        help="YAML SensorConfig that actually draws the readings (model mismatch; default: nominal)",
    )
    g.add_argument(
        "--vehicle-id",
        default="uav1",
        metavar="ID",
        help="vehicle id; detections go to key uav/<vehicle-id>/detections (default: %(default)s)",
    )
    g.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447, repeatable (peer mode, scouting off)",
    )
    g.add_argument(
        "--zenoh-connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint of a peer to connect to, repeatable",
    )
    g.add_argument(
        "--zenoh-ca",
        metavar="FILE",
        help="CA certificate (PEM) of Zenoh mutual TLS (with --zenoh-cert, --zenoh-key)",
    )
    g.add_argument(
        "--zenoh-cert", metavar="FILE", help="the camera's certificate (PEM); its CN is its ACL identity"
    )
    g.add_argument("--zenoh-key", metavar="FILE", help="the camera's private key (PEM)")
    g.add_argument(
        "--zenoh-allow-subscriber",
        action="append",
        default=[],
        metavar="CN",
        help="with TLS: certificate CN allowed to receive detections, repeatable "
        "(default: <vehicle-id>-daemon and <vehicle-id>-ground)",
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1], epilog=__doc__.split("\n\n", 1)[1]
    )
    _add_link_flags(p)
    _add_sim_flags(p)
    _add_setup_flags(p)
    _add_model_flags(p)
    _add_camera_flags(p)
    return p


def _models(args: argparse.Namespace) -> VehicleModels:
    """The vehicle file's models (or the built-in ones) with every given model flag applied."""
    models = load_vehicle_file(args.vehicle_config) if args.vehicle_config else VehicleModels()
    sections: dict[str, Any] = {}
    for flag, section, field, kind, _, _ in _MODEL_FLAGS:
        value = getattr(args, flag[2:].replace("-", "_"))
        if value is not None:
            is_enum = isinstance(kind, type) and issubclass(kind, enum.Enum)
            # one flag at a time, so a refused value is one line naming its flag and field
            current = sections.get(section, getattr(models, section))
            sections[section] = replace_config(current, flag, **{field: kind(value) if is_enum else value})
    return dataclasses.replace(models, **sections)


def config_from_args(args: argparse.Namespace) -> SitlConfig:
    """The SitlConfig the flags describe (ValueError naming the bad flag or file)."""
    if not 200 <= args.physics_rate_hz <= 2000:
        raise ValueError(f"--physics-rate-hz must be in [200, 2000], got {args.physics_rate_hz!r}")
    if args.duration_s < 0 or args.status_interval_s < 0:
        raise ValueError("--duration-s and --status-interval-s must be >= 0")
    return load_config(SitlConfig, dict(
        mavlink=args.mavlink,
        autopilot=args.autopilot,
        system_id=args.system_id,
        component_id=args.component_id,
        speedup=args.speedup,
        physics_dt_s=1.0 / args.physics_rate_hz,
        home=tuple(args.home),
        seed=args.seed,
        rates_hz=tuple(args.rate),
        models=_models(args),
        vehicle_id=args.vehicle_id,
        zenoh_listen=tuple(args.zenoh_listen),
        zenoh_connect=tuple(args.zenoh_connect),
        zenoh_tls=_zenoh_tls(args),
        zenoh_subscriber_cns=tuple(args.zenoh_allow_subscriber),
        max_catchup_s=args.max_catchup_s,
    ))


def _zenoh_tls(args: argparse.Namespace) -> Any:
    """The camera's TlsFiles from --zenoh-ca/--zenoh-cert/--zenoh-key (all or none), or None."""
    from companion.net.zenoh_session import TlsFiles

    given = {f: getattr(args, f"zenoh_{f}") for f in ("ca", "cert", "key")}
    if not any(given.values()):
        if args.zenoh_allow_subscriber:
            raise ValueError("--zenoh-allow-subscriber needs TLS (--zenoh-ca, --zenoh-cert, --zenoh-key)")
        return None
    missing = [f"--zenoh-{f}" for f, v in given.items() if not v]
    if missing:
        raise ValueError(
            f"Zenoh TLS needs --zenoh-ca, --zenoh-cert and --zenoh-key; missing {', '.join(missing)}"
        )
    try:
        return TlsFiles(Path(given["ca"]), Path(given["cert"]), Path(given["key"]))
    except ValueError as exc:
        flag = {"ca_certificate": "--zenoh-ca", "certificate": "--zenoh-cert", "private_key": "--zenoh-key"}
        name = str(exc).split(" ", 1)[0]
        raise ValueError(f"{flag.get(name, '--zenoh-*')}: {exc}") from None


def _server(args: argparse.Namespace) -> Any:
    from companion.core.sensor import SensorConfig, SensorModel
    from companion.mavlink.signing import load_signing_key
    from companion.worlds import load_world
    from sitl_stub.server import SitlServer

    config = config_from_args(args)
    world = load_world(args.world) if args.world else None
    if (world is not None) != bool(config.zenoh_listen or config.zenoh_connect):
        raise ValueError(
            "the camera needs both --world and a Zenoh endpoint (--zenoh-listen / --zenoh-connect)"
        )
    sensor = SensorModel(SensorConfig.from_yaml(args.sensor_config)) if args.sensor_config else None
    true_sensor = (
        SensorModel(SensorConfig.from_yaml(args.true_sensor_config)) if args.true_sensor_config else None
    )
    key = load_signing_key(args.signing_key) if args.signing_key else None
    return SitlServer(config, world, sensor, true_sensor, key)


def _status_line(server: Any) -> str:
    st = server.status()
    p = st.vehicle.pos_ned_m
    link = st.link
    rejected = sum(link[k] for k in ("bad_data", "truncated", "bad_signature", "replayed", "stale_stream",
                                     "reflected", "unsigned_rejected"))
    return (
        f"sitl_stub: t={st.t_s:.1f}s x{st.achieved_speedup:.2f} slips={st.slips} mode={st.mode} "
        f"armed={st.armed} failsafe={st.failsafe} ned=({p[0]:.1f},{p[1]:.1f},{p[2]:.1f}) "
        f"battery={st.battery.remaining_pct:.1f}% in={link['received']} rejected={rejected} "
        f"detections={st.detections_published}"
    )


def _install_signals(server: Any) -> None:
    """SIGINT / SIGTERM stop the loop gracefully; a second SIGINT forces the exit."""
    stopping = threading.Event()

    def handler(signum: int, _frame: FrameType | None) -> None:
        if stopping.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        stopping.set()
        server.request_stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _serve(server: Any, args: argparse.Namespace) -> int:
    """Run the loop in this (the main) thread: no second Python thread competes for the GIL."""

    def status() -> None:
        print(_status_line(server), file=sys.stderr, flush=True)

    try:
        server.run(
            until_sim_s=args.duration_s or math.inf,
            every_wall_s=args.status_interval_s,
            on_tick=status if args.status_interval_s else None,
        )
    except Exception as exc:
        print(f"{PROG}: simulation failed: {exc!r}", file=sys.stderr)
        return 1
    finally:
        server.close()
    status()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        server = _server(args)
    except (ValueError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    _install_signals(server)
    print(
        f"{PROG}: {args.autopilot} vehicle on {args.mavlink} (local {server.mavlink_address[0]}:"
        f"{server.mavlink_address[1]}), speedup {args.speedup:g}",
        file=sys.stderr,
        flush=True,
    )
    try:
        return _serve(server, args)
    except KeyboardInterrupt:
        print(f"{PROG}: forced exit", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
