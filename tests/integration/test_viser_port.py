"""The viser port answers only the workbench: a real viser server (ViserScene), real HTTP and
WebSocket clients. A foreign Host (DNS rebinding) or a foreign Origin (another local page) is
refused with 403 and a reason, for the client files and the scene's WebSocket alike; viser's
own client (its origin) and the API's page still get the scene; the running server's viser
port does the same (issue 19 item 4)."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from urllib.parse import urlsplit

import httpx
import pytest
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from tests.integration.conftest import Server
from viewer.viser_guard import GuardError, PortGuard, guarding
from viewer.viser_view import ViserScene

API = "http://127.0.0.1:8765"  # the page's origin the scene is told to trust
SUBPROTOCOL = [f"viser-v{viser.__version__}"]  # what viser's own client offers


@pytest.fixture(scope="module")
def scene() -> Iterator[ViserScene]:
    with ViserScene(origins=[API, "http://localhost:8765"]) as s:
        yield s


def scene_messages(url: str, origin: str | None, host: str | None = None) -> bytes:
    """The first message the scene's WebSocket sends to a client from `origin`; `host`: the
    name the client believes it reached (a DNS-rebinding page's), connected to `url`."""
    port = urlsplit(url).port
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    with connect(f"ws://{host or f'127.0.0.1:{port}'}/", sock=sock, subprotocols=SUBPROTOCOL,
                 origin=origin, open_timeout=10) as ws:
        return ws.recv(timeout=10)


@pytest.mark.parametrize("headers", [
    {"Host": "evil.example"},
    {"Host": "evil.example:8768"},
    {"Host": "127.0.0.1.nip.io"},
    {"Origin": "http://127.0.0.1:9999"},
    {"Origin": "http://localhost:1"},
    {"Origin": "null"},
])
def test_foreign_host_or_origin_gets_no_files(scene: ViserScene, headers: dict) -> None:
    r = httpx.get(scene.url, headers=headers, timeout=10)
    assert r.status_code == 403
    assert "refused" in r.text and "<html" not in r.text.lower()


def test_own_client_and_the_api_page_get_files_and_scene(scene: ViserScene) -> None:
    r = httpx.get(scene.url, timeout=10)
    assert r.status_code == 200 and b"<html" in r.content[:4096].lower()
    policy = r.headers["content-security-policy"]
    assert policy.startswith("frame-ancestors 'self'") and API in policy
    r = httpx.get(scene.url, headers={"Host": "localhost"}, timeout=10)
    assert r.status_code == 200
    for origin in (scene.url, API, None):
        assert isinstance(scene_messages(scene.url, origin), bytes), origin


@pytest.mark.parametrize("origin,host", [
    ("http://127.0.0.1:9999", None),  # a page on another local port
    ("http://evil.example:8768", "evil.example:8768"),  # DNS rebinding: same "origin"
    (None, "evil.example"),
])
def test_foreign_websocket_is_refused_before_the_scene(scene: ViserScene, origin, host) -> None:  # noqa: ANN001
    with pytest.raises(InvalidStatus) as e:
        scene_messages(scene.url, origin, host)
    assert e.value.response.status_code == 403
    assert b"refused" in e.value.response.body


def test_a_repeated_host_header_is_refused_not_a_500(scene: ViserScene) -> None:
    port = urlsplit(scene.url).port
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nHost: evil.example\r\n"
                     "Connection: close\r\n\r\n".encode())
        answer = b""
        while chunk := sock.recv(65536):
            answer += chunk
    assert answer.startswith(b"HTTP/1.1 403") and b"malformed" in answer


def test_a_listener_that_cannot_be_guarded_is_not_served() -> None:
    import websockets.asyncio.server as ws_server

    real = ws_server.serve
    with pytest.raises(GuardError, match="cannot be guarded"), guarding(PortGuard()):
        pass  # a viser that no longer starts its listener through serve()
    assert ws_server.serve is real  # the wrap lasts only while viser starts


def test_guard_rules() -> None:
    g = PortGuard.for_server("127.0.0.1", [API])
    assert g.refusal({"Host": "127.0.0.1:5"}) is None
    assert g.refusal({"Host": "[::1]:5", "Origin": "http://[::1]:5"}) is None
    assert g.refusal({"Host": "127.0.0.1:5", "Origin": API}) is None
    assert "Origin" in g.refusal({"Host": "127.0.0.1:5", "Origin": "http://127.0.0.1:6"})
    assert "Host" in g.refusal({"Host": "example.com"})
    assert "Host" in g.refusal({})
    lan = PortGuard.for_server("0.0.0.0")  # asked to listen on the network: names not checked
    assert lan.refusal({"Host": "my-laptop:5"}) is None
    assert lan.refusal({"Host": "my-laptop:5", "Origin": "http://evil.example"}) is not None


def test_the_servers_viser_port_is_guarded(server: Server, client: httpx.Client) -> None:
    import time

    deadline = time.monotonic() + 60
    while (viser_view := client.get("/api/v1/views").json()["viser"])["reason"] == "starting":
        assert time.monotonic() < deadline
        time.sleep(0.2)
    url = viser_view["url"]
    assert httpx.get(url, timeout=10).status_code == 200
    assert httpx.get(url, headers={"Host": "evil.example"}, timeout=10).status_code == 403
    with pytest.raises(InvalidStatus):
        scene_messages(url, "http://127.0.0.1:1")
    assert isinstance(scene_messages(url, server.url), bytes)  # the API's own page
    r = httpx.get(url, timeout=10)
    assert server.url in r.headers["content-security-policy"]
