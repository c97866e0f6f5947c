"""The viser port's guard: only loopback Host names, only our own pages' Origins.

viser serves its client files and the scene's WebSocket from one `websockets` listener, and
by itself answers any Host and any Origin: a page on another local port (or a DNS-rebinding
page) could open the WebSocket and read the scene. WebSockets are not covered by CORS, so the
listener itself must refuse, as the API does (`TrustedHostMiddleware`, the drive socket's
same-origin check). A checking proxy in front would leave viser's own port open to any local
page, so the check goes into viser's listener: `websockets.asyncio.server.serve` takes a
`process_request` hook, which viser already uses to serve its files; while viser starts, the
guard wraps that hook (`guarding`), so every request, file or WebSocket upgrade, is checked
before viser sees it. If viser stops calling `serve`, `guarding` says so and the scene is not
served at all: the guard fails closed.

Allowed: a request whose Host is a loopback name (when the server binds loopback) and whose
Origin, when it has one, is the request's own origin (viser's client in the page's iframe
connects from the viser port's origin) or the API's page. Responses say which pages may frame
the scene (`Content-Security-Policy: frame-ancestors`).
"""

from __future__ import annotations

import http
import logging
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from viewer.loopback import SHOWN, host_name, is_loopback, is_loopback_host_header

log = logging.getLogger("multinet_view.viser_guard")
_SERVE_LOCK = threading.Lock()  # one viser start at a time wraps `serve`

ProcessRequest = Callable[[Any, Any], Any]


@dataclass(frozen=True)
class PortGuard:
    """Which requests a viewer port answers.

    `check_host`: refuse Host names that are not loopback (on when the server binds
    loopback: a DNS-rebinding page sends its own name). `origins`: pages besides the port's
    own origin that may talk to it (the API's page).
    """

    check_host: bool = True
    origins: frozenset[str] = frozenset()

    @staticmethod
    def for_server(host: str, origins: Iterable[str] = ()) -> PortGuard:
        return PortGuard(check_host=is_loopback(host), origins=frozenset(origins))

    def refusal(self, headers: Any) -> str | None:
        """Why a request with these headers is refused, or None when it is allowed."""
        host = headers.get("Host")
        if not host:
            return "a request without a Host header is refused"
        if not host_name(host):
            return f"Host {host[:80]!r} is not a host name"
        if self.check_host and not is_loopback_host_header(host):
            return (f"Host {host[:80]!r} refused: this viewer answers loopback names only "
                    f"({SHOWN})")
        origin = headers.get("Origin")
        if origin is None:  # not a cross-origin browser request (a navigation, a script)
            return None
        if urlsplit(origin).netloc == host or origin in self.origins:
            return None
        return (f"Origin {origin[:80]!r} refused: only the workbench's own page may use "
                "this viewer")

    def frame_ancestors(self) -> str | None:
        """The pages that may embed the viewer (None: no API origin known, leave it open)."""
        allowed = sorted(o for o in self.origins if "[" not in o)  # CSP has no IPv6 literals
        if not allowed:
            return None
        return "frame-ancestors 'self' " + " ".join(allowed)

    def wrap(self, inner: ProcessRequest | None) -> ProcessRequest:
        """A `process_request` that refuses with 403 first, then asks `inner` (viser's)."""
        ancestors = self.frame_ancestors()

        def process_request(connection: Any, request: Any) -> Any:
            try:
                reason = self.refusal(request.headers)
            except Exception:  # noqa: BLE001 - e.g. two Host headers: refuse, never a 500
                reason = "malformed request headers (a repeated Host or Origin?) refused"
            if reason is not None:
                log.info("viser refused %s: %s", request.path[:80], reason)
                return connection.respond(http.HTTPStatus.FORBIDDEN, reason + "\n")
            response = inner(connection, request) if inner is not None else None
            if response is not None and ancestors is not None:
                response.headers["Content-Security-Policy"] = ancestors
                response.headers["X-Content-Type-Options"] = "nosniff"
            return response

        return process_request


class GuardError(RuntimeError):
    """The guard could not be put into the listener; the viewer must not be served."""


@contextmanager
def guarding(guard: PortGuard) -> Iterator[None]:
    """Within this block, `websockets.asyncio.server.serve` checks every request with `guard`.

    Wrap only the start of one viser server: it calls `serve` from its thread before its
    constructor returns. Raises GuardError when `serve` was not called (the listener would be
    unguarded); the caller then stops the viewer.
    """
    import websockets.asyncio.server as ws_server

    calls: list[int] = []
    real = ws_server.serve

    def serve(handler: Any, *args: Any, process_request: ProcessRequest | None = None,
              **kwargs: Any) -> Any:
        calls.append(1)
        return real(handler, *args, process_request=guard.wrap(process_request), **kwargs)

    with _SERVE_LOCK:
        ws_server.serve = serve  # type: ignore[assignment, misc]
        try:
            yield
        finally:
            ws_server.serve = real  # type: ignore[misc]
    if not calls:
        raise GuardError("viser did not start its listener through websockets' serve(); its "
                         "port cannot be guarded, so the 3D scene is not served")


__all__ = ["GuardError", "PortGuard", "guarding"]
