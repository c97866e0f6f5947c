"""Rerun's data is for the workbench's own page only: a page served from another loopback port
(browsers reach every 127.x port, so any local web page could be one) cannot read the web
viewer's files, the shown run or a live stream, and a foreign Host is refused on every route."""

from __future__ import annotations

import time
from collections.abc import Iterator
from urllib.parse import urlsplit

import httpx
import pytest

from tests.browser.conftest import Server, new_context
from tests.other_origin import other_page

ATTACK = """async (target) => {
  const out = {};
  for (const path of target.paths) {
    try {
      const r = await fetch(target.api + path, { credentials: 'include' });
      out[path] = 'read ' + (await r.arrayBuffer()).byteLength + ' bytes';
    } catch (err) {
      out[path] = 'refused';
    }
    const opaque = await fetch(target.api + path, { mode: 'no-cors' });
    out[path + ' no-cors'] = (await opaque.arrayBuffer()).byteLength;
  }
  return out;
}"""


@pytest.fixture
def other_origin() -> Iterator[str]:
    """A web page on another loopback port, as any local program could serve."""
    with other_page(lambda _: "<!doctype html><title>another local page</title><p>hello") as url:
        yield url


def _shown_generation(server: Server) -> int:
    with server.api() as api:
        deadline = time.monotonic() + 90
        while api.get("/views").json()["rerun"]["reason"] == "starting":
            assert time.monotonic() < deadline
            time.sleep(0.2)
        api.post("/views/select", json={"run": "sidewalk_000", "frame": 3, "models": []})
        while not (g := api.get("/views").json()["rerun"]["generation"]):
            assert time.monotonic() < deadline, "no run was shown in Rerun"
            time.sleep(0.2)
        return int(g)


def test_a_page_on_another_local_port_cannot_read_rerun(browser, server: Server,
                                                        other_origin: str) -> None:
    generation = _shown_generation(server)
    version = httpx.get(f"{server.url}/api/v1/rerun/viewer").json()["version"]
    paths = ["/api/v1/rerun/viewer", f"/api/v1/rerun/recordings/{generation}.rrd",
             f"/api/v1/rerun/viewer/{version}/re_viewer.js"]
    # from this machine's own tools, with the page's Host, the data is there
    assert httpx.get(server.url + paths[1]).content[:4] == b"RRF2"
    context = new_context(browser)
    page = context.new_page()
    statuses: dict[str, int] = {}
    page.on("response", lambda r: statuses.__setitem__(r.url, r.status))
    try:
        page.goto(other_origin)
        result = page.evaluate(ATTACK, {"api": server.url, "paths": paths})
    finally:
        context.close()
    for path in paths:
        assert result[path] == "refused", result
        assert result[path + " no-cors"] == 0, result  # opaque: nothing readable
        assert statuses[server.url + path] == 403, statuses  # refused by the server too


def test_a_foreign_host_is_refused_on_every_rerun_route(server: Server) -> None:
    generation = _shown_generation(server)
    version = httpx.get(f"{server.url}/api/v1/rerun/viewer").json()["version"]
    for path in ("/rerun/", "/api/v1/rerun/viewer", f"/api/v1/rerun/viewer/{version}/re_viewer.js",
                 f"/api/v1/rerun/recordings/{generation}.rrd", "/api/v1/rerun/live/abc.rrd"):
        r = httpx.get(server.url + path, headers={"Host": "evil.example"})
        assert r.status_code in (400, 403), (path, r.status_code)
        assert b"RRF2" not in r.content and b"WebHandle" not in r.content
        if path == "/rerun/":  # the viewer's static page: code, no data
            continue
        port = urlsplit(server.url).port
        # another port, another name for this port, a port out of range, a broken host: all 403
        for origin in ("http://127.0.0.1:1", "http://localhost:9", "http://evil.example",
                       f"http://localhost:{port}", "http://127.0.0.1:99999", "http://[::1"):
            r = httpx.get(server.url + path, headers={"Origin": origin})
            assert r.status_code == 403, (path, origin, r.status_code)
        r = httpx.get(server.url + path, headers={"Sec-Fetch-Site": "same-site"})
        assert r.status_code == 403, (path, r.status_code)
