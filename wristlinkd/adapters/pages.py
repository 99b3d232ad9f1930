"""Response headers of the pages the daemon serves (dashboard, watch page).

Both listeners that answer plain GETs (the status listener and the watch
WebSocket listener) send these, so the pages are never cached stale, never
content-sniffed, leak no referrer, and load or contact nothing but their own
origin ('self' covers ws:// and wss:// of the same host and port).
"""

from __future__ import annotations

__all__ = ["PAGE_POLICY", "page_headers"]

PAGE_POLICY = (
    "default-src 'self'; connect-src 'self'; img-src 'self' data:; "
    "object-src 'none'; base-uri 'none'; frame-ancestors 'none'"
)


def page_headers(content_type: str, length: int) -> list[tuple[str, str]]:
    """Return the headers of a response with a body of ``length`` bytes."""
    return [
        ("Content-Type", content_type),
        ("Content-Length", str(length)),
        ("Cache-Control", "no-store"),
        ("X-Content-Type-Options", "nosniff"),
        ("Referrer-Policy", "no-referrer"),
        ("Content-Security-Policy", PAGE_POLICY),
    ]
