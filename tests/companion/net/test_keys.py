"""``companion keys``: a demo CA and one certificate per peer, each CN naming its role."""

from __future__ import annotations

import ipaddress
import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec

from companion.cli import main
from companion.net.keys import KeysError, certificate_common_name, init_keys, issue


def test_init_makes_a_ca_and_three_role_certificates(tmp_path: Path) -> None:
    made = init_keys(tmp_path, "uav4", hosts=("localhost", "10.0.0.7"))
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert set(made) == {"camera", "daemon", "ground"}
    for role, files in made.items():
        cert = x509.load_pem_x509_certificate(files.certificate.read_bytes())
        cert.verify_directly_issued_by(ca)  # raises if not signed by this CA
        assert certificate_common_name(files.certificate) == f"uav4-{role}"
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert san.get_values_for_type(x509.DNSName) == ["localhost"]
        assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.0.0.7")]
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        assert stat.S_IMODE(files.private_key.stat().st_mode) == 0o600
        assert files.ca_certificate == tmp_path / "ca.pem"
    assert stat.S_IMODE((tmp_path / "ca-key.pem").stat().st_mode) == 0o600


def test_init_refuses_to_overwrite_and_issue_adds_a_peer(tmp_path: Path) -> None:
    init_keys(tmp_path, "uav1")
    ca_before = (tmp_path / "ca.pem").read_bytes()
    with pytest.raises(KeysError, match="exists"):
        init_keys(tmp_path, "uav1")
    assert (tmp_path / "ca.pem").read_bytes() == ca_before  # nothing lost
    files = issue(tmp_path, "uav1-ground2")
    assert certificate_common_name(files.certificate) == "uav1-ground2"
    ca = x509.load_pem_x509_certificate(ca_before)
    x509.load_pem_x509_certificate(files.certificate.read_bytes()).verify_directly_issued_by(ca)
    with pytest.raises(KeysError, match="common name"):
        issue(tmp_path, "two words")
    with pytest.raises(KeysError, match="no such file"):
        issue(tmp_path / "empty", "x")
    replaced = init_keys(tmp_path, "uav1", force=True)
    assert (tmp_path / "ca.pem").read_bytes() != ca_before
    key = replaced["camera"].private_key.read_bytes()
    from cryptography.hazmat.primitives import serialization

    assert isinstance(serialization.load_pem_private_key(key, None), ec.EllipticCurvePrivateKey)


def test_the_cli_prints_the_identities_and_errors_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["keys", "init", str(tmp_path), "--vehicle-id", "uav9"]) == 0
    out = capsys.readouterr().out
    assert "CN=uav9-camera" in out and "CN=uav9-daemon" in out and "CN=uav9-ground" in out
    assert main(["keys", "init", str(tmp_path), "--vehicle-id", "uav9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    assert main(["keys", "init", str(tmp_path / "b"), "--vehicle-id", "no/slash"]) == 2
    assert "--vehicle-id" in capsys.readouterr().err
    assert main(["keys", "issue", str(tmp_path), "--name", "uav9-gs2", "--host", "gs.local"]) == 0
    assert (tmp_path / "uav9-gs2.pem").is_file()
