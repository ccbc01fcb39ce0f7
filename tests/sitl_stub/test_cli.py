"""``python -m sitl_stub``: documented flags, clear errors, a real process and its graceful shutdown."""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from sitl_stub import __main__ as cli
from tests.sitl_stub.helpers import UdpClient


def test_help_documents_every_flag() -> None:
    parser = cli.build_parser()
    text = parser.format_help()
    flags = [a for a in parser._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]
    assert len(flags) >= 30
    for action in flags:
        assert action.help and action.help != argparse.SUPPRESS, action.option_strings
        for opt in action.option_strings:
            assert opt in text
    for word in (
        "--speedup",
        "--mavlink",
        "--world",
        "--zenoh-listen",
        "--signing-key",
        "--offboard-loss-action",
    ):
        assert word in text


def test_help_runs_as_a_module() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sitl_stub", "--help"], capture_output=True, text=True, check=True
    )
    assert "--camera-rate-hz" in out.stdout and "SIGTERM" in out.stdout


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--speedup", "0"], "speedup"),
        (["--physics-rate-hz", "100"], "--physics-rate-hz"),
        (["--mavlink", "tcp:1.2.3.4:5"], "udpout:HOST:PORT"),
        (["--home", "95,0,0"], "home"),
        (["--offboard-loss-timeout-s", "-1"], "offboard_loss_timeout_s"),
        (["--world", "/no/such.world"], "no/such"),
        (["--signing-key", "/no/such.key"], "such.key"),
        (["--vehicle-id", "a/b"], "vehicle_id"),
        (["--zenoh-listen", "tcp/1.2.3.4:x"], "not an integer"),
        (["--zenoh-connect", "tcp/127.0.0.1:7447"], "--world"),
        (["--battery-start-pct", "0"], "start_pct"),
    ],
)
def test_bad_values_exit_2_naming_the_problem(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["--mavlink", "udpout:127.0.0.1:9", *argv]) == 2  # the last --mavlink wins
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv", [["--rate", "NOPE=3"], ["--rate", "ATTITUDE=fast"], ["--wind", "1,2"], ["--autopilot", "inav"]]
)
def test_malformed_flags_are_argparse_errors(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2 and argv[0] in capsys.readouterr().err


def test_a_world_needs_a_zenoh_endpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from companion.worlds import generate_world, save_world

    path = save_world(generate_world(1), tmp_path / "w.world")
    assert cli.main(["--mavlink", "udpout:127.0.0.1:9", "--world", str(path)]) == 2
    assert "Zenoh endpoint" in capsys.readouterr().err


def test_the_vehicle_file_is_checked_and_flags_override_it(tmp_path: Path) -> None:
    good = tmp_path / "v.yaml"
    good.write_text(
        "autopilot: {takeoff_alt_m: 12, offboard_loss_action: land}\nwind: {mean_ned_m_s: [1, 2, 0]}\n"
        "power: {hover_w: 250}\n"
    )
    args = cli.build_parser().parse_args(["--vehicle-config", str(good), "--takeoff-alt-m", "7"])
    models = cli.config_from_args(args).models
    assert models.autopilot.takeoff_alt_m == 7.0 and models.autopilot.offboard_loss_action.value == "land"
    assert models.wind.mean_ned_m_s == (1.0, 2.0, 0.0) and models.battery.power.hover_w == 250.0
    for body, message in (
        ("dynamcs: {}\n", "unknown key 'dynamcs' \\(known: dynamics, battery, power"),
        ("battery: {capacity: 3}\n", "unknown key 'battery.capacity'"),
        ("autopilot: {offboard_loss_action: spin}\n", "offboard_loss_action"),
        ("wind: {mean_ned_m_s: fast}\n", "mean_ned_m_s"),
    ):
        bad = tmp_path / "bad.yaml"
        bad.write_text(body)
        with pytest.raises(ValueError, match=message):
            cli.config_from_args(cli.build_parser().parse_args(["--vehicle-config", str(bad)]))


# (vehicle file body, the one line after "<file>: "); a number is never a bool or a string, ranges
# and cross-field checks are the section classes' own, an unknown key lists the section's keys
_BAD_VEHICLE_FILES = [
    ("dynamics: {max_speed_h_m_s: true}", "dynamics.max_speed_h_m_s: must be a number, got True"),
    ("dynamics: {max_speed_h_m_s: 0}", "dynamics.max_speed_h_m_s: must be > 0, got 0"),
    ("dynamics: {max_tilt_deg: 95}", "dynamics.max_tilt_deg: must be <= 80, got 95"),
    ("dynamics: {max_speed_m_s: 5}", "unknown key 'dynamics.max_speed_m_s' (known in dynamics: max_tilt_deg"),
    ("battery: {capacity_wh: '90'}", "battery.capacity_wh: must be a number, got '90'"),
    ("battery: {cells: 4.0}", "battery.cells: must be an integer, got 4.0"),
    ("battery: {cells: 11}", "battery.cells: must be <= 10, got 11"),
    ("battery: {low_pct: 5, critical_pct: 7}", "battery: thresholds need emergency_pct <= critical_pct"),
    ("battery: {capacity: 3}", "unknown key 'battery.capacity' (known in battery: capacity_wh, cells,"),
    ("power: {hover_w: false}", "power.hover_w: must be a number, got False"),
    ("power: {hover_w: -1}", "power.hover_w: must be >= 0, got -1"),
    ("power: {hover: 200}", "unknown key 'power.hover' (known in power: hover_w, accel_w_per_m_s2,"),
    ("autopilot: {takeoff_alt_m: '1.5'}", "autopilot.takeoff_alt_m: must be a number, got '1.5'"),
    ("autopilot: {takeoff_alt_m: 0}", "autopilot.takeoff_alt_m: must be > 0, got 0"),
    ("autopilot: {fence_enabled: 1}", "autopilot.fence_enabled: must be true or false, got 1"),
    ("autopilot: {battery_critical_action: warn}", "autopilot: battery_critical_action must be"),
    ("autopilot: {takeoff_alt: 5}", "unknown key 'autopilot.takeoff_alt' (known in autopilot: takeoff_alt_m"),
    ("wind: {gust_tau_s: true}", "wind.gust_tau_s: must be a number, got True"),
    ("wind: {mean_ned_m_s: [1, '2', 0]}", "wind.mean_ned_m_s[1]: must be a number, got '2'"),
    ("wind: {gust_sigma_m_s: -0.5}", "wind.gust_sigma_m_s: must be >= 0, got -0.5"),
    ("wind: {gust_sigma: 1}", "unknown key 'wind.gust_sigma' (known in wind: mean_ned_m_s, gust_sigma_m_s,"),
    ("noise: {pos_sigma_m: '0.1'}", "noise.pos_sigma_m: must be a number, got '0.1'"),
    ("noise: {att_sigma_deg: .nan}", "noise.att_sigma_deg: must be a finite number, got nan"),
    ("noise: {pos_sigma: 1}", "unknown key 'noise.pos_sigma' (known in noise: pos_sigma_m, vel_sigma_m_s,"),
    ("camera: {rate_hz: false}", "camera.rate_hz: must be a number, got False"),
    ("camera: {rate_hz: 1000}", "camera.rate_hz: must be <= 100, got 1000"),
    ("camera: {camera_id: 3}", "camera.camera_id: must be a string, got 3"),
    ("camera: {rate: 2}", "unknown key 'camera.rate' (known in camera: camera_id, rate_hz,"),
]


@pytest.mark.parametrize(("body", "line"), _BAD_VEHICLE_FILES, ids=[b for b, _ in _BAD_VEHICLE_FILES])
def test_a_bad_vehicle_file_value_is_one_line_naming_the_file_and_key(
    body: str, line: str, tmp_path: Path
) -> None:
    from sitl_stub.config import load_vehicle_file

    path = tmp_path / "vehicle.yaml"
    path.write_text(body + "\n")
    with pytest.raises(ValueError) as err:
        load_vehicle_file(path)
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{path}: {line}"), text


def test_a_bad_model_flag_is_one_line_naming_the_flag_and_field(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--mavlink", "udpout:127.0.0.1:9", "--takeoff-alt-m", "3", "--offboard-loss-timeout-s", "-1"]
    assert cli.main(argv) == 2
    line = "--offboard-loss-timeout-s: offboard_loss_timeout_s: must be > 0, got -1.0"
    assert capsys.readouterr().err == f"{cli.PROG}: error: {line}\n"


@pytest.mark.integration
def test_a_real_process_flies_in_simulated_time_and_stops_on_sigterm(gcs_port: int) -> None:
    gcs = UdpClient(gcs_port)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_stub",
            "--mavlink",
            f"udpout:127.0.0.1:{gcs_port}",
            "--speedup",
            "10",
            "--status-interval-s",
            "0.2",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = gcs.wait_for("HEARTBEAT", timeout_s=15.0)
        assert first is not None
        late = gcs.wait_for("LOCAL_POSITION_NED", 30.0, lambda m: m.time_boot_ms >= 5000)
        assert late is not None  # vehicle time runs (how fast is the benchmark's business)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    finally:
        gcs.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    last = err.strip().splitlines()[-1]
    assert last.startswith("sitl_stub: t=") and " slips=" in last and " mode=AUTO.LOITER " in last
