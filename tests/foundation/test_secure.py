"""shared/secure.py: the throw-away TLS material of `mobman run --secure`."""

from __future__ import annotations

import json
import stat

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from shared import acl, secure


def _cert(path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_every_identity_gets_a_certificate_of_the_run_ca_with_its_name(tmp_path):
    run = secure.make(("sim", "coordinator", acl.MONITOR), extra_names=("robot.local", "10.0.0.5"), parent=str(tmp_path))
    try:
        assert stat.S_IMODE(run.folder.stat().st_mode) == 0o700
        ca = _cert(run.ca)
        for name in ("router", "sim", "coordinator", acl.MONITOR):
            cert = _cert(run.folder / name / "cert.pem")
            assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
            assert cert.issuer == ca.subject
            ca.public_key().verify(cert.signature, cert.tbs_certificate_bytes, ec.ECDSA(cert.signature_hash_algorithm))
            assert stat.S_IMODE((run.folder / name / "key.pem").stat().st_mode) == 0o600
        sans = _cert(run.folder / "router" / "cert.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert {"localhost", "robot.local"} <= set(sans.get_values_for_type(x509.DNSName))
        assert {"127.0.0.1", "10.0.0.5"} <= {str(a) for a in sans.get_values_for_type(x509.IPAddress)}
        router = json.loads(run.config("router").read_text())
        assert router["access_control"] == acl.acl_config() and router["transport"]["link"]["protocols"] == ["tls"]
        client = json.loads(run.config("sim").read_text())["transport"]["link"]["tls"]
        assert client["connect_certificate"] == str(run.folder / "sim" / "cert.pem") and client["enable_mtls"]
        with pytest.raises(KeyError, match="perception"):
            run.config("perception")
        exported = run.export(tmp_path / "join", acl.MONITOR)
        assert json.loads(exported.read_text())["transport"]["link"]["tls"]["root_ca_certificate"] == str(tmp_path / "join" / "ca.pem")
        assert stat.S_IMODE((tmp_path / "join" / acl.MONITOR / "key.pem").stat().st_mode) == 0o600
        assert not (tmp_path / "join" / "sim").exists()  # only the identity asked for leaves the run's folder
    finally:
        run.remove()
    assert not run.folder.exists()


def test_a_second_run_has_another_ca():
    a, b = secure.make(("sim",)), secure.make(("sim",))
    try:
        assert a.ca.read_bytes() != b.ca.read_bytes()
    finally:
        a.remove()
        b.remove()


def test_an_unknown_identity_is_refused():
    with pytest.raises(ValueError, match="intruder"):
        secure.make(("intruder",))
