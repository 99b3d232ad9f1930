"""The status endpoint: JSON status, Prometheus metrics, the dashboard, live updates.

One listener (``[status] listen``, loopback by default), served with the
``websockets`` library: plain HTTP GETs are answered in ``process_request``,
and ``/v1/live`` upgrades to a WebSocket that pushes the status JSON ten times
a second to the dashboard.

=================  ====================================================
GET /status        the status snapshot (JSON)
GET /metrics       Prometheus text exposition
GET /healthz       ``ok`` while the control loop ticks, 503 otherwise
GET /latency       exact latencies of the newest samples and acks (JSON);
                   ``?samples=N&acks=M`` reads on from those cursors
GET / and pages    the dashboard and its static files (when configured)
WS  /v1/live       status pushes; accepts ``{"type": "hold", "token": T}``
=================  ====================================================

The dashboard is read-only. Its one control, the emergency hold, needs the
pairing token (compared in constant time); a wrong token is answered with an
error and counted.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import logging
import mimetypes
import urllib.parse
from collections.abc import Callable, Mapping
from http import HTTPStatus
from typing import Any

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from wristlinkd.adapters.pages import page_headers

__all__ = ["StatusServer", "guess_type"]

log = logging.getLogger(__name__)

Snapshot = Callable[[], Mapping[str, Any]]
#: Latency records from two cursors (pilot samples, acks) on.
LatencyReader = Callable[[int, int], Mapping[str, Any]]


def _cursor(query: Mapping[str, list[str]], name: str) -> int:
    """Return a non-negative integer query parameter (0 when absent or bad)."""
    values = query.get(name)
    if not values or not values[0].isdigit():
        return 0
    return min(int(values[0]), 1 << 62)


def _response(status: HTTPStatus, body: bytes, content_type: str) -> Response:
    headers = Headers(page_headers(content_type, len(body)))
    return Response(status.value, status.phrase, headers, body)


class StatusServer:
    """Serve status, metrics, pages and live pushes on one listener."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        snapshot: Snapshot,
        metrics: Callable[[], bytes],
        healthy: Callable[[], bool],
        token: str,
        on_hold: Callable[[str], None],
        pages: Mapping[str, tuple[bytes, str]] | None = None,
        latency: LatencyReader | None = None,
        push_period_s: float = 0.1,
        ssl: Any = None,
    ) -> None:
        self._host, self._port = host, port
        self._snapshot = snapshot
        self._metrics = metrics
        self._healthy = healthy
        self._token = token.encode()
        self._on_hold = on_hold
        self._pages = dict(pages or {})
        self._latency = latency
        self._push_period_s = push_period_s
        self._ssl = ssl
        self._server: Server | None = None
        self.requests = 0
        self.bad_tokens = 0
        self.live_clients = 0

    @property
    def port(self) -> int:
        """Return the bound port."""
        assert self._server is not None
        port: int = next(iter(self._server.sockets)).getsockname()[1]
        return port

    async def start(self) -> None:
        """Bind the listener.

        Raises:
            OSError: the address cannot be bound.
        """
        self._server = await serve(
            self._live,
            self._host,
            self._port,
            process_request=self._http,
            ssl=self._ssl,
            max_size=4096,
            server_header="wristlinkd",
        )

    async def close(self) -> None:
        """Close the listener and every live client (1001, going away)."""
        if self._server is not None:
            self._server.close(close_connections=True)
            await self._server.wait_closed()

    def _http(self, connection: ServerConnection, request: Request) -> Response | None:
        self.requests += 1
        path, _, query = request.path.partition("?")
        if path == "/v1/live":
            return None  # upgrade to a WebSocket
        if path == "/status":
            body = json.dumps(self._snapshot(), allow_nan=False, default=str).encode()
            return _response(HTTPStatus.OK, body, "application/json")
        if path == "/metrics":
            return _response(
                HTTPStatus.OK,
                self._metrics(),
                "text/plain; version=0.0.4; charset=utf-8",
            )
        if path == "/latency" and self._latency is not None:
            q = urllib.parse.parse_qs(query, max_num_fields=4)
            records = self._latency(_cursor(q, "samples"), _cursor(q, "acks"))
            body = json.dumps(records, allow_nan=False).encode()
            return _response(HTTPStatus.OK, body, "application/json")
        if path == "/healthz":
            if self._healthy():
                return _response(HTTPStatus.OK, b"ok\n", "text/plain")
            return _response(
                HTTPStatus.SERVICE_UNAVAILABLE, b"control loop stalled\n", "text/plain"
            )
        page = self._pages.get("/index.html" if path == "/" else path)
        if page is not None:
            body, content_type = page
            return _response(HTTPStatus.OK, body, content_type)
        return _response(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")

    async def _live(self, connection: ServerConnection) -> None:
        self.live_clients += 1
        pusher = asyncio.create_task(self._push(connection))
        try:
            async for message in connection:
                await self._command(connection, message)
        except ConnectionClosed:
            pass
        except Exception:  # one client's trouble never reaches the others
            log.exception("status client %s failed", connection.remote_address)
        finally:
            pusher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pusher
            self.live_clients -= 1

    async def _push(self, connection: ServerConnection) -> None:
        with contextlib.suppress(ConnectionClosed):
            while True:
                await connection.send(
                    json.dumps(
                        {"type": "status", **self._snapshot()},
                        allow_nan=False,
                        default=str,
                    )
                )
                await asyncio.sleep(self._push_period_s)

    async def _command(
        self, connection: ServerConnection, message: str | bytes
    ) -> None:
        try:
            data = json.loads(message)
        except ValueError:
            await connection.send(json.dumps({"type": "error", "code": "malformed"}))
            return
        if not isinstance(data, dict) or data.get("type") != "hold":
            await connection.send(json.dumps({"type": "error", "code": "unknown_type"}))
            return
        token = data.get("token")
        if not isinstance(token, str) or not hmac.compare_digest(
            token.encode(), self._token
        ):
            self.bad_tokens += 1
            log.warning(
                "dashboard hold with a wrong token from %s", connection.remote_address
            )
            await connection.send(json.dumps({"type": "error", "code": "bad_token"}))
            return
        log.warning(
            "emergency hold requested from the dashboard (%s)",
            connection.remote_address,
        )
        self._on_hold("dashboard emergency hold")
        await connection.send(json.dumps({"type": "hold", "accepted": True}))


def guess_type(name: str) -> str:
    """Return a Content-Type for a static file name."""
    kind = mimetypes.guess_type(name)[0] or "application/octet-stream"
    return (
        f"{kind}; charset=utf-8"
        if kind.startswith("text/") or kind.endswith("javascript")
        else kind
    )
