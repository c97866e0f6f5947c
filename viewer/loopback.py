"""The one loopback rule: which host names are this machine's own, for every port we serve.

A server bound to a loopback address answers only requests whose Host is a loopback name, so a
DNS-rebinding page (which sends its own name) gets nothing. The API (`TrustedHostMiddleware` in
viewer/app.py), the Rerun routes (viewer/routers/rerun.py) and viser's listener
(viewer/viser_guard.py) all ask this module, so the three can never disagree.

This module imports nothing heavy: viser's guard runs in its listener's thread.
"""

from __future__ import annotations

from urllib.parse import urlsplit

LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})  # bare names, IPv6 without []
# how a browser writes them in a Host header or an origin (IPv6 in brackets)
HOST_FORMS = ("127.0.0.1", "localhost", "[::1]")
SHOWN = "127.0.0.1, localhost, [::1]"  # the names, as a refusal lists them


def is_loopback(host: str) -> bool:
    """True for a loopback name, bare or bracketed (`::1`, `[::1]`), any case."""
    return host.strip().strip("[]").lower() in LOOPBACK_NAMES


def host_name(header: str) -> str:
    """The host name of a Host header (`[::1]:8000` -> `::1`), lower case; "" when it has none."""
    try:
        return (urlsplit(f"//{header}").hostname or "").lower()
    except ValueError:  # e.g. an unclosed "[": no host at all
        return ""


def is_loopback_host_header(header: str) -> bool:
    """True when a request's Host header names this machine (its port aside)."""
    return host_name(header) in LOOPBACK_NAMES


def trusted_hosts() -> list[str]:
    """The Host values starlette's TrustedHostMiddleware allows for a loopback server."""
    return sorted({*LOOPBACK_NAMES, *HOST_FORMS})


def loopback_origins(port: int) -> tuple[str, ...]:
    """The origins a page served on this loopback port can have."""
    return tuple(f"http://{name}:{port}" for name in HOST_FORMS)


__all__ = [
    "HOST_FORMS",
    "LOOPBACK_NAMES",
    "SHOWN",
    "host_name",
    "is_loopback",
    "is_loopback_host_header",
    "loopback_origins",
    "trusted_hosts",
]
