"""The headers every served page carries."""

from __future__ import annotations

from wristlinkd.adapters.pages import PAGE_POLICY, page_headers


def test_page_headers_forbid_caching_sniffing_and_other_origins() -> None:
    """Type and length as given, no-store, nosniff, no referrer, same-origin CSP."""
    headers = dict(page_headers("text/html; charset=utf-8", 12))
    assert headers["Content-Type"] == "text/html; charset=utf-8"
    assert headers["Content-Length"] == "12"
    assert headers["Cache-Control"] == "no-store"
    assert headers["X-Content-Type-Options"] == "nosniff"
    assert headers["Referrer-Policy"] == "no-referrer"
    assert headers["Content-Security-Policy"] == PAGE_POLICY
    assert "connect-src 'self'" in PAGE_POLICY
    assert "http" not in PAGE_POLICY  # no other origin is allowed anywhere
