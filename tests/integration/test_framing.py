"""No site may frame the workbench (clickjacking), through a real server and real Chromium.

Every response of the API's port carries `Content-Security-Policy: frame-ancestors 'none'`
(merged into a policy it already had) and `X-Frame-Options: DENY`; only the Rerun viewer's host
page, which our own page frames, allows its own origin. A page served on another 127.0.0.1 port
that frames the workbench gets Chromium's error page instead of ours, while our own page still
frames the Rerun host page.
"""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from tests.integration.conftest import Server, make_workspace, start_server, stop_server
from tests.other_origin import other_page


@pytest.fixture(scope="module")
def frame_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = make_workspace(tmp_path_factory.mktemp("framing") / "workspace")
    (root / "recordings" / "shown.rrd").write_bytes(b"RRF2 not really")
    s = start_server(root, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


def _policy(response: httpx.Response) -> str:
    return response.headers.get("content-security-policy", "")


@pytest.mark.parametrize("path", [
    "/", "/index.html", "/app.js", "/api/v1/health", "/api/v1/runs", "/api/v1/openapi.json",
    "/api/v1/runs/no-such-run", "/no-such-file.html", "/api/v1/recordings/shown.rrd",
])
def test_every_response_refuses_to_be_framed(frame_server: Server, path: str) -> None:
    r = httpx.get(frame_server.url + path, timeout=30)
    assert r.headers.get("x-frame-options") == "DENY", (path, r.status_code, dict(r.headers))
    assert "frame-ancestors 'none'" in _policy(r), (path, r.headers)


def test_refusals_and_errors_carry_the_headers_too(frame_server: Server) -> None:
    """A foreign Host (400 from TrustedHostMiddleware), a too large body (413), a 422."""
    answers = [
        httpx.get(frame_server.url + "/", headers={"Host": "evil.example"}, timeout=30),
        httpx.post(frame_server.url + "/api/v1/jobs", content=b"x" * (4 << 20),
                   headers={"Content-Type": "application/json"}, timeout=60),
        httpx.post(frame_server.url + "/api/v1/jobs", json={"kind": 3}, timeout=30),
    ]
    assert [r.status_code for r in answers] == [400, 413, 422]
    for r in answers:
        assert r.headers.get("x-frame-options") == "DENY", r.headers
        assert "frame-ancestors 'none'" in _policy(r), r.headers


def test_a_policy_already_there_is_kept_and_merged(frame_server: Server) -> None:
    """A served file's `sandbox` stays, with frame-ancestors beside it (one header, not two)."""
    r = httpx.get(frame_server.url + "/api/v1/recordings/shown.rrd", timeout=30)
    assert r.status_code == 200
    directives = [d.strip() for d in _policy(r).split(";")]
    assert "sandbox" in directives and "frame-ancestors 'none'" in directives, directives
    assert len(r.headers.get_list("content-security-policy")) == 1


def test_the_rerun_host_page_may_be_framed_by_its_own_origin_only(frame_server: Server) -> None:
    r = httpx.get(frame_server.url + "/rerun/", timeout=30)
    assert r.status_code == 200
    assert r.headers.get("x-frame-options") == "SAMEORIGIN"
    assert "frame-ancestors 'self'" in _policy(r)


@pytest.fixture
def attacker(frame_server: Server) -> Iterator[str]:
    """A page on another 127.0.0.1 port that frames the workbench (its URL in the path)."""
    with other_page(lambda path: f'<!doctype html><iframe id="victim" src="{frame_server.url}'
                                 f'{path}" width="800" height="600"></iframe>') as url:
        yield url


def _frame_reached(page, own_url: str) -> bool:  # noqa: ANN001 - a playwright Page
    """True when a child frame holds a document of our server (not Chromium's error page)."""
    for frame in page.frames[1:]:
        if frame.url.startswith(own_url):
            try:
                return frame.evaluate("document.body && document.body.children.length > 0")
            except Exception:  # noqa: BLE001 - a blocked frame has no script context
                return False
    return False
