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
