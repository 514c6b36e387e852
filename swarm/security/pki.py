"""The profile's certificate authority and certificates (``cryptography``; ``swarm secure`` only).

One CA per profile (ECDSA P-256, self-signed, path length 0) signs one certificate per identity,
whose subject common name is the identity (:mod:`swarm.security.acl`). The router's certificate
also names the hosts clients reach it by (subject alternative names: ``localhost``,
``127.0.0.1``, ``::1`` and every ``--host``), which each client checks on connect. Private keys
are written readable by their owner only (mode 0600).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

LOCAL_HOSTS = ("localhost", "127.0.0.1", "::1")
"""Names every router certificate carries, for runs on one machine."""

BACKDATE = dt.timedelta(minutes=5)
"""Certificates are valid from this long before they are made (clocks that lag a little)."""


class PkiError(ValueError):
    """A CA or certificate that cannot be made or read; the message names the file."""


@dataclass(frozen=True)
class CertInfo:
    """What ``swarm secure show`` prints of one certificate."""

    common_name: str
    not_after: dt.datetime
    """End of validity (UTC)."""
    issuer: str
    hosts: tuple[str, ...]
    """Subject alternative names (the router's)."""

    def days_left(self, now: dt.datetime | None = None) -> float:
        """Days until the certificate expires (negative once expired)."""
        now = now or dt.datetime.now(dt.UTC)
        return (self.not_after - now).total_seconds() / 86400.0


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def new_key() -> ec.EllipticCurvePrivateKey:
    """A fresh ECDSA P-256 private key."""
    return ec.generate_private_key(ec.SECP256R1())


def make_ca(name: str, days: int) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A self-signed CA valid for ``days`` days, named ``name``."""
    key = new_key()
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - BACKDATE)
        .not_valid_after(now + dt.timedelta(days=days))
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
    return cert, key


def issue(
    ca_cert: x509.Certificate,
    ca_key: ec.EllipticCurvePrivateKey,
    identity: str,
    days: int,
    hosts: tuple[str, ...] = (),
) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A certificate for ``identity`` (its common name) signed by the CA, valid ``days`` days.

    ``hosts`` (DNS names or IP addresses) become subject alternative names and make it a server
    certificate too (the router's); every certificate authenticates a client.
    """
    key = new_key()
    now = _now()
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    builder = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, identity)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - BACKDATE)
        .not_valid_after(min(now + dt.timedelta(days=days), ca_cert.not_valid_after_utc))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
    )
    if hosts:
        usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
        builder = builder.add_extension(
            x509.SubjectAlternativeName([_general_name(h) for h in hosts]), critical=False
        )
    builder = builder.add_extension(x509.ExtendedKeyUsage(usages), critical=False)
    return builder.sign(ca_key, hashes.SHA256()), key


def _general_name(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def check_host(host: str) -> str:
    """``host`` if it is an IP address or a DNS name; PkiError naming ``--host`` otherwise."""
    try:
        ipaddress.ip_address(host)
        return host
    except ValueError:
        pass
    labels = host.rstrip(".").split(".")
    ok = all(
        0 < len(p) <= 63 and p.replace("-", "").isalnum() and not p.startswith("-") for p in labels
    )
    if not ok or len(host) > 253:
        raise PkiError(f"--host must be an IP address or a DNS name, got {host!r}")
    return host


def write_cert(path: Path, cert: x509.Certificate) -> None:
    """Write ``cert`` as PEM."""
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    """Write ``key`` as unencrypted PKCS#8 PEM, readable by its owner only (0600)."""
    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)  # an existing file keeps its mode through O_CREAT


def read_cert(path: Path) -> x509.Certificate:
    """The PEM certificate at ``path``; PkiError naming the file otherwise."""
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except (OSError, ValueError) as exc:
        raise PkiError(f"{path}: not a readable PEM certificate ({exc})") from None


def read_key(path: Path) -> ec.EllipticCurvePrivateKey:
    """The PEM EC private key at ``path``; PkiError naming the file otherwise."""
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise PkiError(f"{path}: not a readable PEM private key ({exc})") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise PkiError(f"{path}: not an EC private key")
    return key


def info(cert: x509.Certificate) -> CertInfo:
    """Common name, expiry, issuer and host names of ``cert``."""
    cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    issuer = cert.issuer.get_attributes_for_oid(NameOID.COMMON_NAME)
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        hosts = tuple(
            [str(n) for n in san.get_values_for_type(x509.DNSName)]
            + [str(n) for n in san.get_values_for_type(x509.IPAddress)]
        )
    except x509.ExtensionNotFound:
        hosts = ()
    return CertInfo(
        common_name=str(cn[0].value) if cn else "",
        not_after=cert.not_valid_after_utc,
        issuer=str(issuer[0].value) if issuer else "",
        hosts=hosts,
    )


def fingerprint(cert: x509.Certificate) -> str:
    """SHA-256 fingerprint of ``cert``, hex."""
    return cert.fingerprint(hashes.SHA256()).hex()
