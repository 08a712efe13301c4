"""``mobman run --secure``: throw-away TLS material and one Zenoh configuration per identity.

A run under ``--secure`` gets its own certificate authority, made when the run starts and
forgotten when it ends (the private keys live in a 0700 temporary folder that the run deletes):
one server certificate for the router (SAN ``localhost`` and ``127.0.0.1``) and one client
certificate per identity, with the common name the router's access control matches
(shared/acl.py, the same rules as deploy/zenoh/tls-acl/router.json5). The router listens on
TLS only (``protocols: ["tls"]``, mutual TLS), so a plain ``tcp/`` client, a TLS client
without a certificate or with one from another CA cannot even connect, and each child may
publish, declare tokens and answer queries only as the service it is.

EC P-256 keys and X.509 v3 certificates with ``cryptography`` (a dependency of mobman, so a
bare machine with pip has it), the same profile as deploy/zenoh/tls-acl/gen-certs.sh makes
with openssl.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from shared import acl

ROUTER = "router"
VALID_DAYS = 2  # a run's certificates outlive it by far; nothing else ever trusts their CA
LEASE_MS = 2000  # as deploy/zenoh/*.json5 and shared/bus.py
BLOCK_WAIT_US = 500_000  # deploy/zenoh/router.json5: bound the stall behind a reader that stopped


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


class Authority:
    """A throw-away CA that issues the run's certificates."""

    def __init__(self, cn: str = "mobman run CA"):
        self.key = _key()
        now = datetime.datetime.now(datetime.UTC)
        self.cert = (
            x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(_name(cn)).public_key(self.key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(self.key.public_key()), critical=False)
            .sign(self.key, hashes.SHA256())
        )

    def issue(self, cn: str, dns: tuple[str, ...] = (), ips: tuple[str, ...] = ()) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
        """A key and a certificate with common name ``cn`` (server and client use), signed by this CA."""
        key = _key()
        now = datetime.datetime.now(datetime.UTC)
        sans: list[x509.GeneralName] = [x509.DNSName(d) for d in (dns or (cn,))]
        sans += [x509.IPAddress(ipaddress.ip_address(i)) for i in ips]
        cert = (
            x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(self.cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()), critical=False)
            .sign(self.key, hashes.SHA256())
        )
        return key, cert

    def write_identity(self, folder: Path, cn: str, dns: tuple[str, ...] = (), ips: tuple[str, ...] = ()) -> Path:
        """``folder/<cn>/{cert,key}.pem``; returns ``folder/<cn>``."""
        key, cert = self.issue(cn, dns, ips)
        where = folder / cn
        where.mkdir(mode=0o700, parents=True, exist_ok=True)
        _write_cert(where / "cert.pem", cert)
        _write_key(where / "key.pem", key)
        return where


def _link(tls: dict) -> dict:
    return {"protocols": ["tls"], "tx": {"lease": LEASE_MS, "queue": {"congestion_control": {"block": {"wait_before_close": BLOCK_WAIT_US}}}},
            "tls": tls}


def router_config(ca: Path, identity: Path) -> dict:
    """The router: TLS only, mutual TLS, the generated access control (shared/acl.py)."""
    tls = {"root_ca_certificate": str(ca), "listen_certificate": str(identity / "cert.pem"),
           "listen_private_key": str(identity / "key.pem"), "enable_mtls": True}
    return {"mode": "router", "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
            "transport": {"link": _link(tls)}, "access_control": acl.acl_config()}


def client_config(ca: Path, identity: Path) -> dict:
    """A client session with its own certificate (the endpoint comes from ``--connect``/``ZENOH_CONNECT``)."""
    tls = {"root_ca_certificate": str(ca), "connect_certificate": str(identity / "cert.pem"),
           "connect_private_key": str(identity / "key.pem"), "enable_mtls": True}
    return {"mode": "client", "scouting": {"multicast": {"enabled": False}}, "transport": {"link": _link(tls)}}


@dataclass
class SecureRun:
    """The run's TLS material: ``config(identity)`` is the Zenoh config file of that identity."""

    folder: Path
    identities: tuple[str, ...]

    @property
    def ca(self) -> Path:
        return self.folder / "ca.pem"

    def config(self, identity: str) -> Path:
        if identity != ROUTER and identity not in self.identities:
            raise KeyError(f"no certificate for {identity!r}; made: {', '.join(self.identities)}")
        return self.folder / f"{identity}.json5"

    def export(self, dest: Path, identity: str) -> Path:
        """Copy the CA and one identity (with its key, 0600) to ``dest``, with a config that points there:
        how a user joins a running secure run (``mobman monitor --zenoh-config DEST/monitor.json5``)."""
        dest.mkdir(mode=0o700, parents=True, exist_ok=True)
        shutil.copyfile(self.ca, dest / "ca.pem")
        (dest / identity).mkdir(mode=0o700, exist_ok=True)
        shutil.copyfile(self.folder / identity / "cert.pem", dest / identity / "cert.pem")
        fd = os.open(dest / identity / "key.pem", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write((self.folder / identity / "key.pem").read_bytes())
        path = dest / f"{identity}.json5"
        path.write_text(json.dumps(client_config(dest / "ca.pem", dest / identity), indent=1))
        return path

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def make(identities: tuple[str, ...], extra_names: tuple[str, ...] = (), parent: str | None = None) -> SecureRun:
    """A fresh CA, the router's certificate and one per identity, with their Zenoh configs, in a new
    0700 temporary folder (under ``parent``, else the system's temporary folder). The router's
    certificate names ``localhost``, ``127.0.0.1``, ``::1`` and ``extra_names`` (host names or addresses
    it is reached by)."""
    unknown = [i for i in identities if i not in acl.IDENTITIES]
    if unknown:
        raise ValueError(f"no access-control identity {', '.join(unknown)}; known: {', '.join(acl.IDENTITIES)}")
    folder = Path(tempfile.mkdtemp(prefix="mobman-secure-", dir=parent))
    ca = Authority()
    _write_cert(folder / "ca.pem", ca.cert)
    dns, ips = [ROUTER, "localhost"], ["127.0.0.1", "::1"]
    for name in extra_names:
        try:
            ipaddress.ip_address(name)
            ips.append(name)
        except ValueError:
            dns.append(name)
    router = ca.write_identity(folder, ROUTER, dns=tuple(dict.fromkeys(dns)), ips=tuple(dict.fromkeys(ips)))
    (folder / f"{ROUTER}.json5").write_text(json.dumps(router_config(folder / "ca.pem", router), indent=1))
    for identity in identities:
        where = ca.write_identity(folder, identity)
        (folder / f"{identity}.json5").write_text(json.dumps(client_config(folder / "ca.pem", where), indent=1))
    return SecureRun(folder, tuple(identities))
