"""A self-signed certificate for the daemon's LAN addresses, made and kept on request.

Browsers give motion sensors only to secure pages, so a phone on the LAN
needs the watch page over ``https://`` (README, "Any phone or watch
browser"). With ``[watch] tls_self_signed = true`` the daemon makes its own
certificate with ``cryptography`` (no openssl, no hand-written crypto) and
keeps it in the state directory (``$STATE_DIRECTORY/tls`` under systemd):

* ``cert.pem`` and ``key.pem`` (the key written with mode 0600);
* reused on restart while it names every address the listener serves and
  is more than ``renew_before_days`` from expiring; made anew otherwise
  (the Wi-Fi gave the machine another address, or it is old), and the log
  says which;
* what it is: an ECDSA P-256 key, SHA-256, valid 825 days (the longest
  Apple's iOS 13 rules accept for a TLS server certificate), its
  ``subjectAltName`` every address (IP) and the machine's names (DNS:
  the hostname, ``HOSTNAME.local`` for mDNS, ``localhost``), the
  ``serverAuth`` extended key usage, and ``basicConstraints CA:TRUE,
  pathlen:0`` with ``keyCertSign``, so a phone can install it as its own
  root (iOS lists only roots under Certificate Trust Settings) and then
  trust the page and its ``wss://`` without a warning.

The addresses come from the machine's interfaces (psutil) when the
listener is on ``0.0.0.0`` or ``::``; a listener on one address gets that
one (and loopback).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import ipaddress
import logging
import os
import secrets
import socket
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import psutil
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

__all__ = ["CertificateFiles", "certificate_names", "ensure_self_signed"]

log = logging.getLogger(__name__)

VALIDITY_DAYS = 825
RENEW_BEFORE_DAYS = 30
_ANY = ("0.0.0.0", "::", "")


@dataclass(frozen=True, slots=True)
class CertificateFiles:
    """The certificate the listeners use.

    Attributes:
        cert_file: PEM certificate.
        key_file: PEM private key (mode 0600).
        names: what it is valid for (IP addresses, then DNS names).
        created: made now (False: reused from an earlier run).
        fingerprint_sha256: of the DER certificate, colon-separated hex (a
            phone shows it before it trusts the certificate).
        der: the certificate in DER, as a phone downloads it.
    """

    cert_file: Path
    key_file: Path
    names: tuple[str, ...]
    created: bool
    fingerprint_sha256: str
    der: bytes

    @property
    def lan_addresses(self) -> tuple[str, ...]:
        """Return the addresses a phone can reach (not loopback), IPv4 first."""
        return tuple(
            n
            for n in self.names
            if _is_ip(n) and not ipaddress.ip_address(n).is_loopback
        )


def _interface_addresses() -> list[str]:
    out: list[str] = []
    for addresses in psutil.net_if_addrs().values():
        for a in addresses:
            if a.family in (socket.AF_INET, socket.AF_INET6):
                address = a.address.split("%")[0]  # fe80::1%eth0
                ip = ipaddress.ip_address(address)
                if not ip.is_link_local:
                    out.append(str(ip))
    return out


def certificate_names(listen_host: str, hostname: str | None = None) -> tuple[str, ...]:
    """Return the IP addresses and DNS names a listener on ``listen_host`` serves.

    Loopback is always included (the dashboard and tests use it).
    """
    if listen_host in _ANY:
        ips = _interface_addresses()
    else:
        ips = [str(ipaddress.ip_address(listen_host.strip("[]")))]
    ips += ["127.0.0.1", "::1"]
    host = (hostname if hostname is not None else socket.gethostname()).strip(".")
    dns = ["localhost"]
    if host and host != "localhost":
        dns += [host, f"{host.split('.')[0]}.local"]
    ordered_ips = sorted(set(ips), key=lambda s: (":" in s, s))
    ordered_dns = list(dict.fromkeys(d.lower() for d in dns))
    return (*ordered_ips, *ordered_dns)


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def _fingerprint(cert: x509.Certificate) -> str:
    return cert.fingerprint(hashes.SHA256()).hex(":").upper()


def _covered(cert: x509.Certificate) -> set[str]:
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)
    except x509.ExtensionNotFound:
        return set()
    ips = {str(ip) for ip in san.value.get_values_for_type(x509.IPAddress)}
    dns = {d.lower() for d in san.value.get_values_for_type(x509.DNSName)}
    return ips | dns


def _reusable(
    cert_file: Path, key_file: Path, names: Iterable[str], now: dt.datetime
) -> x509.Certificate | None:
    """Return the kept certificate if it still serves ``names``, else None."""
    try:
        cert = x509.load_pem_x509_certificate(cert_file.read_bytes())
        key = serialization.load_pem_private_key(key_file.read_bytes(), password=None)
    except (OSError, ValueError, TypeError):
        return None
    if key.public_key() != cert.public_key():
        return None
    if not set(names) <= _covered(cert):
        return None
    if cert.not_valid_after_utc - now < dt.timedelta(days=RENEW_BEFORE_DAYS):
        return None
    return cert


def _write(path: Path, data: bytes, mode: int) -> None:
    """Write ``data`` to ``path`` atomically, created with ``mode``."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _make(names: Sequence[str], now: dt.datetime) -> tuple[x509.Certificate, bytes]:
    key = ec.generate_private_key(ec.SECP256R1())
    dns = [n for n in names if not _is_ip(n)]
    host = next((d for d in dns if d != "localhost"), "localhost")
    subject = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "wristlinkd"),
            x509.NameAttribute(NameOID.COMMON_NAME, f"wristlinkd on {host}"[:64]),
        ]
    )
    public = key.public_key()
    alt: list[x509.GeneralName] = [
        x509.IPAddress(ipaddress.ip_address(n)) for n in names if _is_ip(n)
    ]
    alt += [x509.DNSName(d) for d in dns]
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(public)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(days=1))
        .not_valid_after(now + dt.timedelta(days=VALIDITY_DAYS - 1))
        .add_extension(x509.SubjectAlternativeName(alt), critical=False)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(public), False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(public), False
        )
        .sign(key, hashes.SHA256())
    )
    pem_key = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    return cert, pem_key


def ensure_self_signed(
    directory: Path, names: Sequence[str], now: dt.datetime | None = None
) -> CertificateFiles:
    """Return the kept certificate for ``names``, making one when needed.

    Raises:
        OSError: the directory cannot be created or written.
    """
    now = now or dt.datetime.now(dt.UTC)
    directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    cert_file, key_file = directory / "cert.pem", directory / "key.pem"
    cert = _reusable(cert_file, key_file, names, now)
    created = cert is None
    if cert is None:
        cert, pem_key = _make(names, now)
        _write(key_file, pem_key, 0o600)
        _write(cert_file, cert.public_bytes(serialization.Encoding.PEM), 0o644)
    files = CertificateFiles(
        cert_file,
        key_file,
        tuple(sorted(_covered(cert), key=lambda s: (not _is_ip(s), ":" in s, s))),
        created,
        _fingerprint(cert),
        cert.public_bytes(serialization.Encoding.DER),
    )
    log.info(
        "%s the self-signed certificate %s for %s (SHA-256 %s)",
        "made" if created else "reusing",
        cert_file,
        ", ".join(files.names),
        files.fingerprint_sha256,
    )
    return files
