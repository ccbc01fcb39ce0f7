"""``companion keys``: a demo certificate authority and one certificate per Zenoh peer.

Zenoh's mutual TLS needs, on every peer, the CA certificate that signs all peers, the peer's
own certificate and its private key. The access-control list then names peers by their
certificate's common name (``cert_common_names``), so every certificate here has a CN that
says who it is::

    <vehicle_id>-camera   the camera (the only identity allowed to put detections)
    <vehicle_id>-daemon   the companion daemon (the only identity allowed to put mission status)
    <vehicle_id>-ground   a ground-station peer (may watch the status, may put nothing)

``companion keys init DIR --vehicle-id uav1`` writes ``ca.pem`` + ``ca-key.pem`` and, per role,
``<role>.pem`` + ``<role>-key.pem`` (keys mode 0600). ``companion keys issue DIR --name CN``
signs one more certificate with that CA (another ground station, a second camera). The
certificates carry the hosts peers dial (default ``localhost`` and ``127.0.0.1``) as subject
alternative names, because a TLS client checks the name it connected to. This is a demo CA:
on a real vehicle network keep the CA key off the vehicles (see the README's Zenoh section).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROLES = ("camera", "daemon", "ground")
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
DEFAULT_DAYS = 365
CA_CERT, CA_KEY = "ca.pem", "ca-key.pem"
_CN_RE = re.compile(r"[A-Za-z0-9_\-.]{1,64}")


class KeysError(ValueError):
    """A key folder or certificate request that cannot be honoured; the message names it."""


def common_name(vehicle_id: str, role: str) -> str:
    """The certificate common name of one role of one vehicle (e.g. ``uav1-camera``)."""
    if role not in ROLES:
        raise KeysError(f"role {role!r} is not one of {ROLES}")
    return f"{vehicle_id}-{role}"


@dataclass(frozen=True)
class PeerFiles:
    """One peer's TLS files: the CA certificate, its certificate and its private key (PEM)."""

    ca_certificate: Path
    certificate: Path
    private_key: Path


def peer_files(folder: Path, name: str) -> PeerFiles:
    """The paths ``init`` / ``issue`` use for the certificate named name (a role or a CN)."""
    return PeerFiles(folder / CA_CERT, folder / f"{name}.pem", folder / f"{name}-key.pem")


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _san(hosts: Sequence[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def make_ca(cn: str, days: int = DEFAULT_DAYS) -> tuple[bytes, bytes]:
    """A self-signed CA: (certificate PEM, private key PEM)."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(_name(cn))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return cert.public_bytes(serialization.Encoding.PEM), _pem_key(key)


def make_peer(
    cn: str, ca_cert_pem: bytes, ca_key_pem: bytes, hosts: Sequence[str] = DEFAULT_HOSTS,
    days: int = DEFAULT_DAYS,
) -> tuple[bytes, bytes]:
    """A peer certificate signed by the CA, usable as TLS server and client: (cert PEM, key PEM)."""
    if not hosts:
        raise KeysError("a peer certificate needs at least one host name or address")
    ca_cert = x509.load_pem_x509_certificate(ca_cert_pem)
    ca_key = serialization.load_pem_private_key(ca_key_pem, password=None)
    if not isinstance(ca_key, ec.EllipticCurvePrivateKey):
        raise KeysError("the CA key is not an EC private key")
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(True, False, False, False, True, False, False, False, False), critical=True
        )
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .add_extension(_san(hosts), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    return cert.public_bytes(serialization.Encoding.PEM), _pem_key(key)


def _write(path: Path, data: bytes, secret: bool) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def init_keys(
    folder: Path, vehicle_id: str, hosts: Sequence[str] = DEFAULT_HOSTS, days: int = DEFAULT_DAYS,
    force: bool = False,
) -> dict[str, PeerFiles]:
    """Write a new CA and the camera / daemon / ground certificates of vehicle_id into folder.

    Returns each role's files. Refuses (KeysError) to overwrite an existing CA unless force.
    """
    from companion.core.detections import detections_key

    try:
        detections_key(vehicle_id)
    except ValueError:
        raise KeysError(f"--vehicle-id {vehicle_id!r}: must be 1-64 characters of A-Z a-z 0-9 _ -") from None
    folder.mkdir(parents=True, exist_ok=True)
    if (folder / CA_CERT).exists() and not force:
        raise KeysError(f"{folder / CA_CERT} exists (use --force to replace the whole key set)")
    ca_pem, ca_key_pem = make_ca(f"{vehicle_id} demo CA", days)
    _write(folder / CA_CERT, ca_pem, secret=False)
    _write(folder / CA_KEY, ca_key_pem, secret=True)
    return {role: issue(folder, common_name(vehicle_id, role), hosts, days, file_name=role) for role in ROLES}


def issue(
    folder: Path, cn: str, hosts: Sequence[str] = DEFAULT_HOSTS, days: int = DEFAULT_DAYS,
    file_name: str | None = None,
) -> PeerFiles:
    """Sign one more peer certificate (common name cn) with folder's CA; files named file_name or cn."""
    if not _CN_RE.fullmatch(cn):
        raise KeysError(f"common name {cn!r} must be 1-64 characters of A-Z a-z 0-9 _ - .")
    ca_cert, ca_key = folder / CA_CERT, folder / CA_KEY
    for p in (ca_cert, ca_key):
        if not p.is_file():
            raise KeysError(f"{p}: no such file (run `companion keys init {folder}` first)")
    cert_pem, key_pem = make_peer(cn, ca_cert.read_bytes(), ca_key.read_bytes(), hosts, days)
    files = peer_files(folder, file_name or cn)
    _write(files.certificate, cert_pem, secret=False)
    _write(files.private_key, key_pem, secret=True)
    return files


def certificate_common_name(path: Path) -> str:
    """The subject common name of a PEM certificate file."""
    cert = x509.load_pem_x509_certificate(path.read_bytes())
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""


# ------------------------------------------------------------------------------------- CLI
def build_parser(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    init = sub.add_parser(
        "init", help="create a demo CA and the camera, daemon and ground-station certificates"
    )
    init.add_argument("dir", type=Path, help="folder to write the PEM files into")
    init.add_argument(
        "--vehicle-id", default="uav1", help="vehicle id; CNs are <id>-<role> (default: %(default)s)"
    )
    init.add_argument("--force", action="store_true", help="replace an existing key set in DIR")
    issue_p = sub.add_parser("issue", help="sign one more peer certificate with DIR's CA")
    issue_p.add_argument("dir", type=Path, help="folder holding ca.pem and ca-key.pem")
    issue_p.add_argument("--name", required=True, help="the peer's common name (the identity the ACL names)")
    for p in (init, issue_p):
        p.add_argument(
            "--host", action="append", default=None, metavar="HOST",
            help="host name or IP the peer is dialled at (SAN), repeatable (default: localhost, 127.0.0.1)",
        )
        p.add_argument("--days", type=int, default=DEFAULT_DAYS, help="validity, days (default: %(default)s)")


def run(args: argparse.Namespace) -> int:
    from companion.cli import UsageError

    hosts = tuple(args.host) if args.host else DEFAULT_HOSTS
    if args.days < 1:
        raise UsageError(f"--days must be >= 1, got {args.days}")
    try:
        if args.action == "init":
            made = init_keys(args.dir, args.vehicle_id, hosts, args.days, args.force)
            print(f"keys: CA {args.dir / CA_CERT} (its key {args.dir / CA_KEY} signs new peers)")
            for role, files in made.items():
                cn = common_name(args.vehicle_id, role)
                print(f"keys: {role:<6} CN={cn:<20} {files.certificate}  {files.private_key}")
        else:
            files = issue(args.dir, args.name, hosts, args.days)
            print(f"keys: CN={args.name} {files.certificate}  {files.private_key}")
    except (KeysError, OSError) as exc:
        raise UsageError(str(exc)) from None
    return 0
