"""``companion demo`` secures Zenoh by default: the mission it writes and the camera flags it passes."""

from __future__ import annotations

import argparse
from pathlib import Path

from companion.cli import demo
from companion.mission.config.mission_config import load_mission
from sitl_stub import __main__ as stub_cli


def _args(tmp_path: Path, *argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    demo.build_parser(parser)
    return parser.parse_args(["--out", str(tmp_path), *argv])


def test_the_demo_mission_is_mutual_tls_and_the_camera_gets_its_certificate(tmp_path: Path) -> None:
    args = _args(tmp_path)
    (tmp_path / "world.npz").write_bytes(b"")  # only checked to exist
    path, _ = demo._write_mission(args, 17447)
    config = load_mission(path)
    assert config.zenoh.listen == ("tls/127.0.0.1:17447",)
    security = config.zenoh_security()
    assert security is not None and security.tls.certificate == (tmp_path / "keys" / "daemon.pem").resolve()
    flags = demo._camera_tls_flags(args)
    stub_args = stub_cli.build_parser().parse_args(
        ["--zenoh-connect", demo._zenoh_endpoint(args, 17447), *flags]
    )
    sitl = stub_cli.config_from_args(stub_args)
    assert sitl.zenoh_tls is not None and sitl.zenoh_tls.certificate.name == "camera.pem"


def test_insecure_flies_plaintext(tmp_path: Path) -> None:
    args = _args(tmp_path, "--insecure")
    (tmp_path / "world.npz").write_bytes(b"")
    config = load_mission(demo._write_mission(args, 17447)[0])
    assert config.zenoh.listen == ("tcp/127.0.0.1:17447",) and config.zenoh_security() is None
    assert demo._camera_tls_flags(args) == [] and not (tmp_path / "keys").exists()
