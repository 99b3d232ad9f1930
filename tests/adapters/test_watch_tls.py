"""wss:// and https:// with the daemon's own self-signed certificate.

``tls_self_signed`` makes the certificate with ``cryptography``: no openssl.
A client that trusts it (as a phone that installed it does) verifies the
listener by its IP address, with hostname checking on.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import ssl
import stat
from pathlib import Path

import pytest
from cryptography import x509

from tests.adapters.watchlink import TOKEN, WatchInbox, next_samples, registry, still
from wristlinkd.adapters.tls import certificate_names, ensure_self_signed
from wristlinkd.adapters.watch_client import stream
from wristlinkd.adapters.watch_http import WatchHttpServer
from wristlinkd.adapters.watch_ws import WatchWebSocketServer
from wristlinkd.core.protocol import Role

NAMES = ("127.0.0.1", "192.168.1.10", "::1", "localhost", "pilot-laptop")


@pytest.fixture(scope="module")
def tls(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[ssl.SSLContext, ssl.SSLContext]:
    """Return (server, client) contexts for the daemon's self-signed certificate."""
    made = ensure_self_signed(tmp_path_factory.mktemp("tls"), NAMES)
    server = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    server.load_cert_chain(made.cert_file, made.key_file)
    client = ssl.create_default_context(cafile=str(made.cert_file))
    return server, client


def test_the_certificate_is_kept_and_made_anew_when_the_addresses_change(
    tmp_path: Path,
) -> None:
    """Made once (key 0600), reused on restart, remade for a new address or age."""
    first = ensure_self_signed(tmp_path, NAMES)
    assert first.created
    assert stat.S_IMODE(first.key_file.stat().st_mode) == 0o600
    assert set(first.names) == set(NAMES)
    assert first.lan_addresses == ("192.168.1.10",)
    again = ensure_self_signed(tmp_path, NAMES)
    assert not again.created
    assert again.fingerprint_sha256 == first.fingerprint_sha256
    fewer = ensure_self_signed(tmp_path, NAMES[:2])  # still covered: reused
    assert not fewer.created
    moved = ensure_self_signed(tmp_path, (*NAMES[:1], "10.0.0.7"))
    assert moved.created
    assert "10.0.0.7" in moved.names
    later = dt.datetime.now(dt.UTC) + dt.timedelta(days=800)
    assert ensure_self_signed(tmp_path, moved.names, now=later).created
    (tmp_path / "key.pem").write_text("not a key")
    assert ensure_self_signed(tmp_path, moved.names).created


def test_what_a_phone_needs_of_the_certificate(tmp_path: Path) -> None:
    """SAN IPs and names, serverAuth, a root it can trust, within Apple's 825 days."""
    made = ensure_self_signed(tmp_path, NAMES)
    cert = x509.load_der_x509_certificate(made.der)
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(ip) for ip in san.get_values_for_type(x509.IPAddress)} == {
        "127.0.0.1",
        "192.168.1.10",
        "::1",
    }
    assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "pilot-laptop"}
    eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert x509.oid.ExtendedKeyUsageOID.SERVER_AUTH in list(eku)
    basic = cert.extensions.get_extension_for_class(x509.BasicConstraints)
    assert basic.critical
    assert basic.value.ca
    assert cert.extensions.get_extension_for_class(x509.KeyUsage).value.key_cert_sign
    days = (cert.not_valid_after_utc - cert.not_valid_before_utc).days
    assert days <= 825
    assert made.fingerprint_sha256.count(":") == 31


def test_the_names_of_a_listener() -> None:
    """Every interface for 0.0.0.0, one address otherwise; loopback and mDNS always."""
    one = certificate_names("192.168.1.10", hostname="pilot-laptop")
    assert one == (
        "127.0.0.1",
        "192.168.1.10",
        "::1",
        "localhost",
        "pilot-laptop",
        "pilot-laptop.local",
    )
    every = certificate_names("0.0.0.0", hostname="localhost")
    assert "127.0.0.1" in every
    assert every[-1] == "localhost"
    assert all("%" not in n for n in every)  # no link-local scope ids


async def test_wss_and_https(tls: tuple[ssl.SSLContext, ssl.SSLContext]) -> None:
    """A watch streams over wss:// and https:// when the listeners have a cert."""
    server_ctx, client_ctx = tls
    reg, inbox = registry(), WatchInbox()
    clock = asyncio.get_running_loop().time
    ws = WatchWebSocketServer(
        "127.0.0.1", 0, registry=reg, sink=inbox, clock=clock, ssl_context=server_ctx
    )
    http = WatchHttpServer(
        "127.0.0.1", 0, registry=reg, sink=inbox, clock=clock, ssl_context=server_ctx
    )
    await ws.start()
    await http.start()
    try:
        samples = [still(i * 10.0) for i in range(5)]
        await stream(
            samples,
            f"wss://127.0.0.1:{ws.bound_port}/v1/watch",
            TOKEN,
            speed=50.0,
            ssl_context=client_ctx,
        )
        got = 0
        while got < 5:
            got += len((await next_samples(inbox)).samples)
        await stream(
            samples,
            f"https://127.0.0.1:{http.bound_port}/v1/watch",
            TOKEN,
            watch_id="w-https",
            speed=50.0,
            http_period_s=0.0,
            ssl_context=client_ctx,
            role=Role.OBSERVER,
        )
        assert reg.status().samples_ignored == 5
    finally:
        await ws.close()
        await http.close()
