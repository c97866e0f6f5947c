"""Who may frame our pages: nobody, except our own page framing the Rerun viewer's host page.

Without it any site could load the workbench in an invisible frame and have a person click
label edits, a training or a drive (clickjacking). Every response of the API's port says
`Content-Security-Policy: frame-ancestors 'none'` (merged into a policy the response already
has, such as the `sandbox` of served files) and `X-Frame-Options: DENY` (for browsers that
predate frame-ancestors). The one page our own page frames, the Rerun viewer's host page under
`/rerun/` (web/rerun/), may be framed by its own origin only (`'self'`, `SAMEORIGIN`): a page on
another port is another origin and is refused as well. viser's port sets its own
frame-ancestors (viewer/viser_guard.py).
"""

from __future__ import annotations

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

SAME_ORIGIN_FRAMED = ("/rerun/",)  # paths our own page shows in an iframe


def frame_rules(path: str) -> tuple[str, str]:
    """(frame-ancestors source list, X-Frame-Options value) for a request path."""
    if path.startswith(SAME_ORIGIN_FRAMED):
        return "'self'", "SAMEORIGIN"
    return "'none'", "DENY"


def merged_policy(existing: str | None, ancestors: str) -> str:
    """`existing` with `frame-ancestors <ancestors>` in place of any frame-ancestors it had."""
    kept = [d.strip() for d in (existing or "").split(";")
            if d.strip() and not d.strip().lower().startswith("frame-ancestors")]
    return "; ".join([*kept, f"frame-ancestors {ancestors}"])


class NoFramingMiddleware:
    """Adds the frame rules to every HTTP response, whatever route or error made it."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        ancestors, xfo = frame_rules(scope.get("path", ""))

        async def send_framed(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                headers["Content-Security-Policy"] = merged_policy(
                    headers.get("content-security-policy"), ancestors)
                headers["X-Frame-Options"] = xfo
            await send(message)

        await self.app(scope, receive, send_framed)


__all__ = ["NoFramingMiddleware", "frame_rules", "merged_policy"]
