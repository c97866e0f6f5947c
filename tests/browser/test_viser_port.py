"""A page on another loopback port cannot read the 3D scene: real Chromium, the real server.

The foreign page (served here on its own 127.0.0.1 port) opens viser's WebSocket with the
subprotocol viser's client uses, fetches viser's page and embeds it in an iframe: the socket
is refused at the handshake (no scene message arrives), the fetch fails and the frame is not
allowed (`frame-ancestors`). viser's own client, opened from the viser port, still gets the
scene (issue 19 item 4).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import viser

from tests.browser.conftest import Server, new_context
from tests.other_origin import other_page

FOREIGN_PAGE = """<!doctype html><html><body><script>
window.result = {opened: false, messages: 0, closed: null, fetched: null, fetchError: null};
const ws = new WebSocket("ws://127.0.0.1:%(port)d/", ["%(protocol)s"]);
ws.onopen = () => { result.opened = true; };
ws.onmessage = () => { result.messages += 1; };
ws.onclose = (e) => { result.closed = e.code; };
fetch("http://127.0.0.1:%(port)d/").then(r => r.text()).then(t => { result.fetched = t.length; })
  .catch(e => { result.fetchError = String(e); });
</script><iframe src="http://127.0.0.1:%(port)d/"></iframe></body></html>"""


def viser_url(server: Server) -> str:
    deadline = time.monotonic() + 60
    with server.api() as api:
        while (view := api.get("/views").json()["viser"])["reason"] == "starting":
            assert time.monotonic() < deadline, "viser did not start"
            time.sleep(0.2)
    assert view["available"], view
    return view["url"]


@pytest.fixture
def foreign_site(server: Server) -> Iterator[str]:
    """Another local web site: one page that tries to read the scene."""
    port = int(viser_url(server).rsplit(":", 1)[1])
    body = FOREIGN_PAGE % {"port": port, "protocol": f"viser-v{viser.__version__}"}

    with other_page(lambda _: body) as origin:
        yield f"{origin}/"


def scene_frames(page, url_part: str) -> list[int]:  # noqa: ANN001
    """Counts of frames received, one per WebSocket the page (or its frames) opens to url_part."""
    counts: list[int] = []

    def on_socket(ws) -> None:  # noqa: ANN001 - playwright WebSocket
        if url_part in ws.url:
            counts.append(0)
            i = len(counts) - 1
            ws.on("framereceived", lambda _: counts.__setitem__(i, counts[i] + 1))

    page.on("websocket", on_socket)
    return counts


def test_a_page_on_another_port_cannot_read_the_scene(browser, server: Server,
                                                      foreign_site: str) -> None:  # noqa: ANN001
    url = viser_url(server)
    context = new_context(browser)
    try:
        page = context.new_page()
        frames = scene_frames(page, url.split("//")[1])
        page.goto(foreign_site)
        page.wait_for_function("() => result.closed !== null && "
                               "(result.fetched !== null || result.fetchError !== null)")
        result = page.evaluate("result")
        assert result["opened"] is False and result["messages"] == 0, result
        assert result["fetched"] is None and result["fetchError"], result
        assert frames and sum(frames) == 0, frames  # no scene byte reached the page or its iframe
        # viser's own client, from its own origin, still gets the scene
        own = context.new_page()
        own_frames = scene_frames(own, url.split("//")[1])
        own.goto(url)
        own.wait_for_function("() => document.querySelector('canvas') !== null")
        deadline = time.monotonic() + 30
        while not (own_frames and own_frames[0] > 0):
            assert time.monotonic() < deadline, "viser's own client got no scene"
            own.wait_for_timeout(100)
    finally:
        context.close()
