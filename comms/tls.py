"""Throwaway certificates for ``run --secure certs`` and the tests: a CA, and one certificate per
process whose common name is that process's Zenoh ACL subject (``agent-<id>``, ``world``,
``viewer``, ``router``), made with the ``cryptography`` package (no openssl shelled out).

Each process gets one JSON overlay for its Zenoh config (``--access FILE``) that carries its
certificate, key and the CA *inline* (Zenoh's ``*_base64`` TLS keys), so the file is the only
thing to copy to another host. Both sides of every link set ``enable_mtls: true``: a client
without it is refused with ``received fatal alert: CertificateRequired``.

The keys are EC P-256; the CA signs for 30 days. They are for one run or one test; for a lab,
make them once (``python -m comms.tls DIR --hosts ... --ids ...``) and keep ``DIR`` private.
"""

from __future__ import annotations

import argparse
import base64
import datetime
import ipaddress
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

VALID_DAYS = 30  # [days] a throwaway CA's and its certificates' lifetime
WORLD_CN = "world"
ROUTER_CN = "router"
VIEWER_CN = "viewer"


@dataclass(frozen=True)
class Issued:
    """One certificate: its PEM text and its private key's (PKCS#8, unencrypted)."""

    common_name: str
    cert_pem: bytes
    key_pem: bytes


@dataclass(frozen=True)
class Authority:
    """A CA that can issue certificates (kept in memory; only its certificate is written)."""

    cert: x509.Certificate
    key: ec.EllipticCurvePrivateKey

    @property
    def pem(self) -> bytes:
        return self.cert.public_bytes(serialization.Encoding.PEM)


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def new_authority(cn: str = "rasteirinho-ca") -> Authority:
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(_name(cn))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return Authority(cert, key)


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def issue(ca: Authority, cn: str, hosts: Sequence[str] = ()) -> Issued:
    """A certificate for ``cn``, usable to serve (for ``hosts``: DNS names or IP addresses in the
    subject alternative name, which a client checks) and to authenticate as a client."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(ca.cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key.public_key()), critical=False
        )
    )
    # a client-only certificate still names something: rustls wants a well-formed SAN list
    names = [_san(h) for h in hosts] or [x509.DNSName(cn)]
    builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
    cert = builder.sign(ca.key, hashes.SHA256())
    return Issued(cn, cert.public_bytes(serialization.Encoding.PEM), _key_pem(key))


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def tls_overlay(ca: Authority, me: Issued, listens: bool) -> dict[str, Any]:
    """The ``transport/link/tls`` section for a process holding ``me``: mutual TLS on both sides;
    a listener presents ``me`` to whoever connects, a connector presents it when asked."""
    tls: dict[str, Any] = {"root_ca_certificate_base64": _b64(ca.pem), "enable_mtls": True}
    tls["connect_certificate_base64"] = _b64(me.cert_pem)
    tls["connect_private_key_base64"] = _b64(me.key_pem)
    if listens:
        tls["listen_certificate_base64"] = _b64(me.cert_pem)
        tls["listen_private_key_base64"] = _b64(me.key_pem)
    return {"transport": {"link": {"tls": tls}}}


def agent_cn(agent: str) -> str:
    return f"agent-{agent}"


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


@dataclass(frozen=True)
class CertFiles:
    """What :func:`write_certificates` wrote: one Zenoh overlay (JSON) per process, and the CA."""

    directory: Path
    ca: Path
    overlays: dict[str, Path]  # common name -> its overlay (``agent-<id>``, ``world``, ...)


def write_certificates(
    directory: Path,
    hosts: Sequence[str],
    agents: Sequence[str],
    extra: Sequence[str] = (VIEWER_CN, ROUTER_CN),
    acls: dict[str, dict[str, Any]] | None = None,
    serves: dict[str, Sequence[str]] | None = None,
) -> CertFiles:
    """A fresh CA and a certificate per process in ``directory`` (mode 0700, files 0600). The
    world serves for ``hosts``; a router for the loopback (its agents reach it there) and
    ``hosts``; ``serves`` overrides which common names listen and for which hosts. ``acls`` maps a
    common name to the ``access_control`` section laid into its overlay."""
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    ca = new_authority()
    ca_path = directory / "ca.pem"
    _write_private(ca_path, ca.pem)
    if serves is None:
        serves = {WORLD_CN: list(hosts), ROUTER_CN: ["localhost", "127.0.0.1", *hosts]}
    names = [WORLD_CN, *(agent_cn(a) for a in agents), *extra]
    overlays = {}
    for cn in names:
        listens = cn in serves
        me = issue(ca, cn, serves.get(cn, ()))
        tree = tls_overlay(ca, me, listens)
        if acls and cn in acls:
            tree["access_control"] = acls[cn]
        overlays[cn] = directory / f"{cn}.json"
        _write_private(overlays[cn], json.dumps(tree, indent=1).encode())
    return CertFiles(directory, ca_path, overlays)


def run_acls(run: str, agents: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The world's and the router's ACLs for one run, by certificate common name: each enforces
    the per-agent rules on the links where agents reach it; the world trusts the router (whose
    own ACL did the checking) and the router trusts the world."""
    from comms.keys import Keys
    from comms.session import access_control

    keys = Keys(run)
    return {
        WORLD_CN: access_control(keys, agents, by="certs", trusted=(ROUTER_CN,)),
        ROUTER_CN: access_control(keys, agents, by="certs", trusted=(WORLD_CN,)),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m comms.tls DIR --hosts world.lab,10.0.0.5 --ids a,b --run lab1``."""
    ap = argparse.ArgumentParser(prog="python -m comms.tls", description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", type=Path)
    ap.add_argument(
        "--hosts", required=True, help="the world's (and router's) DNS names or IPs, comma-separated"
    )
    ap.add_argument("--ids", required=True, help="agent ids, comma-separated")
    ap.add_argument("--run", help="with a run id, the world's and router's overlays carry the ACL")
    args = ap.parse_args(argv)
    ids = [i for i in args.ids.split(",") if i]
    acls = run_acls(args.run, ids) if args.run else None
    files = write_certificates(args.directory, args.hosts.split(","), ids, acls=acls)
    for cn, path in files.overlays.items():
        print(f"{cn}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
