"""``companion demo`` prints the exact ``companion watch`` command that follows it: the watcher's flags parse,
its endpoint is the daemon's listen endpoint, and its ground-station certificate is one the daemon's ACL
lets read the status; -q / --progress-s on run and demo."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

import pytest

from companion.cli import UsageError, demo, watch
from companion.cli.run import progress_printer
from companion.mission.config.mission_config import load_mission
from companion.net.keys import peer_files


def _args(tmp_path: Path, *argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    demo.build_parser(parser)
    return parser.parse_args(["--out", str(tmp_path), *argv])


def _watch_args(command: str) -> argparse.Namespace:
    words = shlex.split(command)
    assert words[:2] == ["companion", "watch"]
    parser = argparse.ArgumentParser()
    watch.build_parser(parser)
    return parser.parse_args(words[2:])


def test_printed_watch_command_matches_the_demo_mission(tmp_path: Path) -> None:
    from cryptography import x509

    args = _args(tmp_path)
    (tmp_path / "world.npz").write_bytes(b"")
    path, _ = demo._write_mission(args, 17447)
    config = load_mission(path)
    w = _watch_args(demo.watch_command(args, config.vehicle_id, 17447))
    assert w.connect == list(config.zenoh.listen) and w.vehicle_id == config.vehicle_id
    ground = peer_files(w.tls, "ground")
    cert = x509.load_pem_x509_certificate(ground.certificate.read_bytes())
    cn = cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)[0].value
    security = config.zenoh_security()
    assert security is not None
    readers = [g for g in security.grants if g.flow == "egress" and "put" in g.messages
               and config.status_key in g.key_exprs]
    assert readers and cn in readers[0].common_names


def test_insecure_demo_watch_command_is_plaintext(tmp_path: Path) -> None:
    args = _args(tmp_path, "--insecure")
    w = _watch_args(demo.watch_command(args, "uav1", 17447))
    assert w.connect == ["tcp/127.0.0.1:17447"] and w.tls is None


def test_quiet_and_progress_flags(tmp_path: Path) -> None:
    assert progress_printer(_args(tmp_path, "-q")) is None
    assert callable(progress_printer(_args(tmp_path, "--progress-s", "2")))
    with pytest.raises(UsageError, match="--progress-s must be a positive"):
        progress_printer(_args(tmp_path, "--progress-s", "0"))
